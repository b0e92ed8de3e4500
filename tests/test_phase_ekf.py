"""The phase EKF and the phase-portrait baseline: the kernel against an independent plain-numpy EKF
written here, step by step; a hand-made sine gait whose phase is known exactly; the measured
targets of issue 20 with the sensors of examples/scenarios/walk-knee-free.toml (every draw seeded);
wrap invariance; input errors."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from kneelab import ConfigError
from kneelab.phase import PARAMS, PhaseEKF, PhasePortrait, phase_ekf_kernel, phase_error
from kneelab.references.gait import SPEEDS, Cycle, to_absolute
from kneelab.references.gait_model import GaitModel, fit_gait_model

from phase_walks import constant_speed_error, cycle_walk, estimate, model_walk, ramp_error, sense, step_errors, walk_sensors

CONSTANT_TARGET_PCT = 3.0  #: issue 20: RMS phase error after the first stride at each constant speed
RAMP_TARGET_PCT = 5.0  #: ... during a ramp from slow to fast over 10 s
EXACT_TOL = 2e-4  #: [cycles] the noise-free sine gait's phase error after three strides (a sample is 2e-3)


# -- an independent EKF: matrices, numpy, the model summed over its basis --------------------------

def numpy_model(model, s, v):
    """theta1 and its d/ds, d2/ds2, d/dv, d2/(ds dv) at one (s, v) from the coefficients."""
    H, D = model.harmonics, model.order
    lo, hi = model.speed_range
    inside = lo <= v <= hi
    v = min(max(v, lo), hi)
    k = np.arange(1, H + 1)
    w = 2 * np.pi * k
    F = np.concatenate([[1.0], np.column_stack([np.cos(w * s), np.sin(w * s)]).ravel()])
    Fs = np.concatenate([[0.0], np.column_stack([-w * np.sin(w * s), w * np.cos(w * s)]).ravel()])
    Fss = np.concatenate([[0.0], np.column_stack([-w**2 * np.cos(w * s), -w**2 * np.sin(w * s)]).ravel()])
    a, b = model.speed_map
    u = a * v + b
    U = u ** np.arange(D + 1)
    Uv = np.array([d * u ** (d - 1) * a if d else 0.0 for d in range(D + 1)]) * inside
    c = model.coef[0]
    return F @ c @ U, Fs @ c @ U, Fss @ c @ U, F @ c @ Uv, Fs @ c @ Uv


class NumpyEKF:
    """The EKF of kneelab.phase's docstring, written again with matrices."""

    def __init__(self, ekf: PhaseEKF):
        self.m = ekf.model
        self.n = ekf.n_states
        self.q = np.array([ekf.phase_noise, ekf.rate_noise, ekf.speed_noise][: self.n]) ** 2
        self.R = np.diag([ekf.angle_noise**2, ekf.velocity_noise**2])
        self.rate_range = ekf.rate_range

    def step(self, x, P, dt, y):
        n = self.n
        F = np.eye(n)
        F[0, 1] = dt
        x = F @ x
        x[0] %= 1.0
        P = F @ P @ F.T + np.diag(self.q) * dt
        v = x[2] if n == 3 else self.m.speed_range[0]
        th, ths, thss, thv, thsv = numpy_model(self.m, x[0], v)
        h = np.array([th, ths * x[1]])
        Hm = np.zeros((2, n))
        Hm[0, 0], Hm[1, 0], Hm[1, 1] = ths, thss * x[1], ths
        if n == 3:
            Hm[0, 2], Hm[1, 2] = thv, thsv * x[1]
        S = Hm @ P @ Hm.T + self.R
        K = P @ Hm.T @ np.linalg.inv(S)
        x = x + K @ (np.asarray(y) - h)
        P = (np.eye(n) - K @ Hm) @ P
        x[0] %= 1.0
        x[1] = min(max(x[1], self.rate_range[0]), self.rate_range[1])
        if n == 3:
            x[2] = min(max(x[2], self.m.speed_range[0]), self.m.speed_range[1])
        return x, P


def compare_stepwise(ekf, x0, dt, y_kernel, y_reference, tol=1e-12):
    """Run the kernel on y_kernel and the numpy EKF on y_reference from x0; the largest difference of
    state and covariance over all steps (the phase compared on the circle)."""
    p = ekf.pack()
    n = ekf.n_states
    xk = x0.copy()
    x, P = x0[:n].copy(), x0[n:].reshape(n, n).copy()
    ref = NumpyEKF(ekf)
    worst = 0.0
    for k in range(y_kernel.shape[0]):
        out = phase_ekf_kernel(p, xk, dt, y_kernel[k, 0], y_kernel[k, 1])
        x, P = ref.step(x, P, dt, y_reference[k])
        d = np.abs(xk[:n] - x)
        d[0] = abs(phase_error(xk[0], x[0]))
        worst = max(worst, float(d.max()), float(np.abs(xk[n:] - P.ravel()).max()))
        assert out[0] == xk[0] and out[1] == xk[1]
    return worst


@pytest.fixture(scope="module")
def model():
    return fit_gait_model()


@pytest.fixture(scope="module")
def walk(model):
    """A noisy ramp walk (seeded): measurements (N, 2) and the sensors' period."""
    sensors, period = walk_sensors()
    vs, vf = model.speed("slow"), model.speed("fast")
    t, s, v, x = model_walk(model, lambda t: vs + (vf - vs) * np.clip(t / 4, 0, 1), 4.0, 0.2, period)
    return sense(sensors, period, x, seed=11), period


def test_kernel_is_the_numpy_ekf_step_by_step(model, walk):
    y, dt = walk
    ekf = PhaseEKF(model)
    x0 = ekf.start(y[0, 0], y[0, 1])
    assert compare_stepwise(ekf, x0, dt, y[1:], y[1:]) <= 1e-12


def test_fixed_cycle_kernel_is_the_numpy_ekf_step_by_step(model, walk):
    y, dt = walk
    ekf = PhaseEKF(model.at_speed("free"))
    assert ekf.n_states == 2
    x0 = ekf.initial_state(0.3)
    assert compare_stepwise(ekf, x0, dt, y[1:], y[1:]) <= 1e-12


def test_a_one_sample_shift_fails_the_stepwise_comparison(model, walk):
    y, dt = walk
    ekf = PhaseEKF(model)
    x0 = ekf.start(y[0, 0], y[0, 1])
    assert compare_stepwise(ekf, x0, dt, y[2:], y[1:-1]) > 1e-6


def test_the_projection_onto_the_bounds_is_exercised(model, walk):
    """The numpy EKF's bounds are compared too: a start at the rate's lower bound and far off."""
    y, dt = walk
    ekf = PhaseEKF(model, rate_range=(0.8, 1.0))
    x0 = ekf.initial_state(0.7, speed="very-fast", rate=0.8)
    est, _ = ekf.run(x0, dt, y[1:])
    assert np.any(est[:, 1] == 0.8) and np.any(est[:, 1] == 1.0)
    assert compare_stepwise(ekf, x0, dt, y[1:], y[1:]) <= 1e-12


# -- a hand-made gait with a known answer ----------------------------------------------------------

SINE_PERIOD = 1.0
SINE_THIGH = (8.0, 22.0)  # [deg] mean and amplitude: theta1 = 8 + 22 cos(2 pi s)


def sine_model():
    pct = np.arange(0, 100, 2.0)
    hip = SINE_THIGH[0] + SINE_THIGH[1] * np.cos(2 * np.pi * pct / 100)
    knee = 30.0 - 25.0 * np.cos(2 * np.pi * pct / 100 - 1.0)
    cyc = Cycle("sine", pct, to_absolute(hip, knee), None, None, None, SINE_PERIOD, "hand-made")
    return GaitModel.from_cycle(cyc, SINE_PERIOD)


def sine_measurements(phase0, n, dt):
    """The thigh of the sine gait, by hand: s = phase0 + t / T, theta = A0 + A cos 2 pi s, omega its
    derivative; exact (no noise)."""
    t = np.arange(n + 1) * dt
    s = phase0 + t / SINE_PERIOD
    a0, a = np.radians(SINE_THIGH)
    y = np.column_stack([a0 + a * np.cos(2 * np.pi * s), -a * 2 * np.pi / SINE_PERIOD * np.sin(2 * np.pi * s)])
    return t, s, y


def sine_errors(y, s, dt, start=0.0):
    ekf = PhaseEKF(sine_model())
    est, _ = ekf.run(ekf.initial_state(start, rate=0.8), dt, y[1:])
    return phase_error(est[:, 0], s[1:]), est


def test_sine_gait_converges_to_the_exact_phase():
    dt = 0.002
    t, s, y = sine_measurements(0.37, 3000, dt)
    err, est = sine_errors(y, s, dt, start=0.2)  # started 17 % of a cycle off and 20 % slow
    tt = t[1:]
    assert 100 * np.sqrt(np.mean(err[tt > SINE_PERIOD] ** 2)) <= CONSTANT_TARGET_PCT
    assert np.max(np.abs(err[tt > 3 * SINE_PERIOD])) <= EXACT_TOL
    assert np.max(np.abs(est[tt > 3 * SINE_PERIOD, 1] - 1 / SINE_PERIOD)) <= 1e-3


def test_a_one_sample_shift_of_the_sine_measurements_fails_the_exact_comparison():
    dt = 0.002
    t, s, y = sine_measurements(0.37, 3000, dt)
    shifted = np.vstack([y[:1], y[:-1]])  # each measurement one sample late
    err, _ = sine_errors(shifted, s, dt, start=0.2)
    late = np.max(np.abs(err[t[1:] > 3 * SINE_PERIOD]))
    assert late > EXACT_TOL
    assert late == pytest.approx(dt / SINE_PERIOD, rel=0.1)  # it lags by the sample


def test_the_phase_portrait_is_exact_on_the_sine_gait():
    t, s, y = sine_measurements(0.37, 1000, 0.002)
    pp = PhasePortrait.from_model(sine_model(), samples=4000)
    err = phase_error(pp.phase(y[:, 0], y[:, 1]), s)
    assert np.max(np.abs(err)) <= 1e-6
    shifted = phase_error(pp.phase(y[:-1, 0], y[:-1, 1]), s[1:])
    assert np.max(np.abs(shifted)) > 1e-3


# -- the measured targets, with the walk-knee-free sensors -----------------------------------------

@pytest.mark.parametrize("speed", SPEEDS)
def test_constant_speed_phase_error_after_the_first_stride(model, speed):
    ekf = PhaseEKF(model)
    for seed in (1, 2):  # the truth: the class's own cycle and stride time, started at a seeded phase
        assert constant_speed_error(ekf, speed, seed) <= CONSTANT_TARGET_PCT


@pytest.mark.parametrize("speed", ["slow", "free", "fast"])
def test_a_middle_speed_the_model_was_not_fitted_on(speed):
    """The model fitted without the walker's class (its leave-one-speed-out model) still tracks it."""
    unseen = PhaseEKF(fit_gait_model(classes=tuple(c for c in SPEEDS if c != speed)))
    assert constant_speed_error(unseen, speed, seed=6) <= CONSTANT_TARGET_PCT


@pytest.mark.parametrize("phase0", [0.0, 0.25, 0.5, 0.75])
def test_very_slow_walk_started_anywhere_converges(model, phase0):
    """The hardest start measured (the filter starts at mid-range speed, 2.5 times too fast)."""
    assert constant_speed_error(PhaseEKF(model), "very-slow", seed=5, phase0=phase0) <= CONSTANT_TARGET_PCT


def test_ramp_from_slow_to_fast_over_ten_seconds(model):
    assert ramp_error(PhaseEKF(model), seed=3) <= RAMP_TARGET_PCT


def test_reconverges_within_two_strides_after_a_twenty_percent_speed_step(model):
    per_stride, before = step_errors(PhaseEKF(model), seed=4)
    assert before <= CONSTANT_TARGET_PCT
    assert max(per_stride[2:]) <= CONSTANT_TARGET_PCT


def test_the_ekf_beats_the_phase_portrait_baseline(model):
    sensors, period = walk_sensors()
    t, s, x = cycle_walk("free", 6.0, 0.4, period)
    y = sense(sensors, period, x, seed=8)
    m = t[1:] > 1.0
    ekf_err = phase_error(estimate(PhaseEKF(model), y, period)[:, 0], s[1:])[m]
    pp_err = phase_error(PhasePortrait.from_model(model, "free").phase(y[1:, 0], y[1:, 1]), s[1:])[m]
    ekf_rms, pp_rms = np.sqrt(np.mean(ekf_err**2)), np.sqrt(np.mean(pp_err**2))
    assert pp_rms <= 0.10  # the baseline is a phase estimate: within 10 % of the cycle RMS
    assert ekf_rms < pp_rms / 3


# -- properties and errors -------------------------------------------------------------------------

@given(st.floats(0.0, 1.0, exclude_max=True), st.integers(-3, 3), st.floats(-0.3, 0.3), st.floats(-2.0, 2.0))
def test_wrap_invariance(s, k, dtheta, domega):
    """A state whose phase differs by whole cycles gives the same step (up to rounding)."""
    m = fit_gait_model()
    ekf = PhaseEKF(m)
    p = ekf.pack()
    x = ekf.initial_state(0.0, speed="free")
    x[0] = s
    y = m.angles(s, "free")[0] + dtheta, domega
    a, b = x.copy(), x.copy()
    b[0] = s + k
    ra, rb = phase_ekf_kernel(p, a, 0.002, *y), phase_ekf_kernel(p, b, 0.002, *y)
    assert abs(phase_error(ra[0], rb[0])) <= 1e-9
    assert 0.0 <= rb[0] < 1.0
    np.testing.assert_allclose(a[1:], b[1:], rtol=1e-7, atol=1e-9)


def test_step_and_run_agree_and_leave_their_input_alone(model, walk):
    y, dt = walk
    ekf = PhaseEKF(model)
    x0 = ekf.start(y[0, 0], y[0, 1])
    keep = x0.copy()
    est, xN = ekf.run(x0, dt, y[1:50])
    x = x0
    for k in range(1, 50):
        e, x = ekf.step(x, dt, y[k, 0], y[k, 1])
    np.testing.assert_array_equal(x0, keep)
    np.testing.assert_array_equal(x, xN)
    assert e == tuple(est[-1])


def test_fixed_cycle_returns_the_cycle_speed_and_the_layout(model):
    f = PhaseEKF(model.at_speed("fast"))
    x = f.initial_state(0.1)
    assert x.shape == (6,) and f.pack()[PARAMS:].tolist() == model.at_speed("fast").pack().tolist()
    out = phase_ekf_kernel(f.pack(), x, 0.002, 0.1, 0.0)
    assert out[2] == model.speed("fast")
    assert PhaseEKF(model).initial_state(0.1).shape == (12,)


def test_bad_input_is_one_sentence(model):
    with pytest.raises(ConfigError, match="rate_noise = -1.0 is not a positive number"):
        PhaseEKF(model, rate_noise=-1.0)
    with pytest.raises(ConfigError, match="model = str is not a GaitModel"):
        PhaseEKF("schwartz")
    with pytest.raises(ConfigError, match=r"rate_range = \(2.0, 1.0\) is empty"):
        PhaseEKF(model, rate_range=(2.0, 1.0))
    ekf = PhaseEKF(model)
    with pytest.raises(ConfigError, match=r"state has shape \(6,\); the 3-state filter's is \(12,\)"):
        ekf.step(np.zeros(6), 0.002, 0.0, 0.0)
    with pytest.raises(ConfigError, match=r"measurements have shape \(5,\)"):
        ekf.run(ekf.initial_state(), 0.002, np.zeros(5))
    with pytest.raises(ConfigError, match="phase = nan is not a finite number"):
        ekf.initial_state(math.nan)
    with pytest.raises(ConfigError, match="dt = 0.0 is not a positive number"):
        ekf.step(ekf.initial_state(), 0.0, 0.0, 0.0)
    bad = ekf.pack()
    bad[0] = 4.0
    with pytest.raises(ValueError, match="p\\[0\\] must be 2 or 3"):
        phase_ekf_kernel(bad, ekf.initial_state(), 0.002, 0.0, 0.0)

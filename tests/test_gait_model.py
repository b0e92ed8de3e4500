"""The speed-continuous gait model: the fit against the five Schwartz 2008 classes (in sample and
leave one speed out, recomputed here by an independent route), the kernel against a numpy
evaluation of its basis and against finite differences, the period, the speed unit, the clamp,
and the fixed-cycle models."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from kneelab import ConfigError
from kneelab.references.gait import DEG, LEG_LENGTH, SPEEDS, Gait, choose_harmonics, dataset_cycle, dataset_metadata, fourier_kernel
from kneelab.references.gait_model import (
    IN_SAMPLE_TOLERANCE_DEG, MAX_ORDER, GaitModel, fit_gait_model, fit_table, gait_model_kernel, leave_one_speed_out,
    schwartz_data, select_order,
)

LOSO_TARGET_DEG = 5.0  #: issue 20: leave-one-speed-out knee RMS at most this for the three middle speeds
MIDDLE = ("slow", "free", "fast")


@pytest.fixture(scope="module")
def model():
    return fit_gait_model()


def numpy_angles(model, s, v):
    """theta (N, 2) from the model's coefficients by a plain numpy sum over its basis."""
    s = np.atleast_1d(s)
    H = model.harmonics
    F = [np.ones_like(s)]
    for k in range(1, H + 1):
        F += [np.cos(2 * np.pi * k * s), np.sin(2 * np.pi * k * s)]
    F = np.column_stack(F)
    u = model.speed_map[0] * np.clip(v, *model.speed_range) + model.speed_map[1]
    U = np.power.outer(np.atleast_1d(u) * np.ones_like(s), np.arange(model.order + 1))
    return np.einsum("nf,jfd,nd->nj", F, model.coef, U)


def independent_loso(order):
    """Leave one speed out by another route: per-class Fourier coefficients (gait.py's fit), then a
    degree-``order`` polynomial in speed through the four others' coefficients, evaluated at the
    fifth class's speed; RMS errors [deg] (5, 2) of thigh and knee."""
    data = schwartz_data()
    H = fit_gait_model().harmonics
    coefs = np.array([choose_harmonics(c, H)[1] for c in data.cycles])  # (5, 2, 2H+1) in gait.py's order
    out = np.empty((5, 2))
    for i in range(5):
        others = [j for j in range(5) if j != i]
        pred = np.empty(coefs.shape[1:])
        for j in range(2):
            for f in range(coefs.shape[2]):
                c = np.polyfit(data.speeds[others], coefs[others, j, f], order)
                pred[j, f] = np.polyval(c, data.speeds[i])
        c = data.cycles[i]
        phi = 2 * np.pi * c.percent / 100
        A = np.column_stack([np.ones_like(phi)] + [np.cos(k * phi) for k in range(1, H + 1)] + [np.sin(k * phi) for k in range(1, H + 1)])
        th = A @ pred.T
        e = np.column_stack([th[:, 0] - c.theta[:, 0], (th[:, 0] - th[:, 1]) - (c.theta[:, 0] - c.theta[:, 1])]) / DEG
        out[i] = np.sqrt(np.mean(e**2, axis=0))
    return out


def test_leave_one_speed_out_knee_error_meets_the_target_for_the_middle_speeds(model):
    loso = leave_one_speed_out(model.order)
    # the module's numbers are what an independent route gives (the fit is separable on the shared phases)
    np.testing.assert_allclose(loso[:, :2], independent_loso(model.order), rtol=1e-9, atol=1e-9)
    for name in MIDDLE:
        i = SPEEDS.index(name)
        assert loso[i, 1] <= LOSO_TARGET_DEG, f"{name}: LOSO knee RMS {loso[i, 1]:.2f} deg"
        assert loso[i, 0] <= LOSO_TARGET_DEG, f"{name}: LOSO thigh RMS {loso[i, 0]:.2f} deg"
    # the two ends are extrapolated: worse, and reported (fit_table), not promised
    assert loso[0, 1] > max(loso[1:4, 1]) and loso[4, 1] > max(loso[1:4, 1])
    # the period's power law fitted on the four others predicts a held-out class within 2 %
    data = schwartz_data()
    for i in range(5):
        others = [j for j in range(5) if j != i]
        slope, icept = np.polyfit(np.log(data.speeds[others]), np.log(data.periods[others]), 1)
        assert loso[i, 2] == pytest.approx(np.exp(icept) * data.speeds[i] ** slope / data.periods[i] - 1, abs=1e-12)
    assert np.all(np.abs(loso[:, 2]) < 0.02)


def test_the_order_is_the_one_with_the_smallest_leave_one_speed_out_error(model):
    scores = [np.mean(leave_one_speed_out(d)[:, :2]) for d in range(MAX_ORDER + 1)]
    assert model.order == select_order() == int(np.argmin(scores))
    assert model.order == 2  # documented in gait_model.py and docs
    assert model.harmonics == 5
    with pytest.raises(ConfigError, match="cannot be fitted on 4 speeds"):
        leave_one_speed_out(4)


def test_in_sample_fit_reproduces_every_class_within_the_documented_tolerance(model):
    data = schwartz_data()
    for i, name in enumerate(SPEEDS):
        c = data.cycles[i]
        q = np.column_stack(model.angles(c.percent / 100, data.speeds[i]))
        thigh = (q[:, 0] - c.theta[:, 0]) / DEG
        knee = ((q[:, 0] - q[:, 1]) - (c.theta[:, 0] - c.theta[:, 1])) / DEG
        assert np.max(np.abs(thigh)) <= IN_SAMPLE_TOLERANCE_DEG, name
        assert np.max(np.abs(knee)) <= IN_SAMPLE_TOLERANCE_DEG, name
        assert np.sqrt(np.mean(knee**2)) <= 1.5 and np.sqrt(np.mean(thigh**2)) <= 1.0, name
    rows = fit_table(model)
    assert [r["speed"] for r in rows] == list(SPEEDS)
    for r in rows:
        assert r["fit_max_knee_deg"] <= IN_SAMPLE_TOLERANCE_DEG and r["loso_rms_knee_deg"] is not None


def test_a_model_of_some_classes_is_their_fit_on_the_five_classes_speed_range():
    m = fit_gait_model(classes=("fast", "slow", "very-fast", "very-slow"))
    assert m.order == 2 and m.speed_range == fit_gait_model().speed_range
    data = schwartz_data()
    loso = leave_one_speed_out(2)
    c = data.cycles[2]  # free, which it has not seen
    q = np.column_stack(m.angles(c.percent / 100, data.speeds[2]))
    knee = ((q[:, 0] - q[:, 1]) - (c.theta[:, 0] - c.theta[:, 1])) / DEG
    assert np.sqrt(np.mean(knee**2)) == pytest.approx(loso[2, 1], rel=1e-12)
    with pytest.raises(ConfigError, match="unknown one \\('jog'\\)"):
        fit_gait_model(classes=("jog",))
    with pytest.raises(ConfigError, match="cannot fit|can fit"):
        fit_gait_model(order=2, classes=("free", "fast"))


def test_order_four_interpolates_the_five_per_class_fits():
    """With as many speed terms as classes the joint fit is each class's own Fourier fit."""
    m4 = fit_gait_model(order=4)
    data = schwartz_data()
    for i, c in enumerate(data.cycles):
        H, coefs, _, _ = choose_harmonics(c, m4.harmonics)
        fixed = GaitModel.from_cycle(c, 1.0, harmonics=H)
        s = np.linspace(0, 1, 37)
        np.testing.assert_allclose(np.column_stack(m4.angles(s, data.speeds[i])), np.column_stack(fixed.angles(s)), atol=1e-9)


def test_kernel_is_its_basis(model):
    rng = np.random.default_rng(3)
    s = rng.uniform(-2, 3, 200)
    v = rng.uniform(*model.speed_range, 200)
    np.testing.assert_allclose(model.evaluate(s, v).q, numpy_angles(model, s, v), rtol=0, atol=1e-12)


@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_kernel_derivatives_are_the_finite_differences(a, b):
    m = fit_gait_model()
    lo, hi = m.speed_range
    s = a
    v = lo + 1e-3 + (hi - lo - 2e-3) * b
    p = m.pack()
    h, hv = 1e-5, 1e-5
    k = np.array(gait_model_kernel(p, 0, s, v))
    kp, km = np.array(gait_model_kernel(p, 0, s + h, v)), np.array(gait_model_kernel(p, 0, s - h, v))
    vp, vm = np.array(gait_model_kernel(p, 0, s, v + hv)), np.array(gait_model_kernel(p, 0, s, v - hv))
    np.testing.assert_allclose(k[2:4], (kp[0:2] - km[0:2]) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(k[4:6], (kp[2:4] - km[2:4]) / (2 * h), atol=1e-4)
    np.testing.assert_allclose(k[6:8], (vp[0:2] - vm[0:2]) / (2 * hv), atol=1e-6)
    np.testing.assert_allclose(k[8:10], (vp[2:4] - vm[2:4]) / (2 * hv), atol=1e-5)


@given(st.floats(-50.0, 50.0), st.integers(-5, 5), st.sampled_from(SPEEDS))
def test_the_model_is_periodic_in_phase(s, k, name):
    m = fit_gait_model()
    a, b = m.evaluate(s, name), m.evaluate(s + k, name)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, atol=1e-9)


@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_period_decreases_with_speed_on_the_data_range(a, b):
    m = fit_gait_model()
    lo, hi = m.speed_range
    v1, v2 = sorted((lo + (hi - lo) * a, lo + (hi - lo) * b))
    if v2 - v1 < 1e-9:
        return
    assert m.period(v2) < m.period(v1)
    assert m.rate(v2) > m.rate(v1)


def test_speed_unit_named_speeds_and_periods(model):
    files = dataset_metadata()["files"]
    for name in SPEEDS:
        d = files[f"schwartz2008_{name}"]["dimensionless"]
        assert model.speed(name) == pytest.approx(d["speed"]["mean"] * math.sqrt(9.81 * LEG_LENGTH), rel=1e-12)
        # the model's period is within 1 % of the class's stride time, gait.py's scaling of it
        assert model.period(name) == pytest.approx(Gait(speed=name).period, rel=0.01)
    assert model.speed("free") == pytest.approx(1.0709, abs=1e-3)
    assert model.speed_range == (model.speed("very-slow"), model.speed("very-fast"))
    other = fit_gait_model(leg_length=1.0)  # a longer leg walks faster at the same Froude-like speed
    assert other.speed("free") == pytest.approx(model.speed("free") * math.sqrt(1.0 / LEG_LENGTH), rel=1e-12)
    assert other.period("free") == pytest.approx(model.period("free") * math.sqrt(1.0 / LEG_LENGTH), rel=1e-12)


def test_outside_the_data_range_the_kernel_holds_the_end_and_python_refuses(model):
    p = model.pack()
    lo, hi = model.speed_range
    edge = np.array(gait_model_kernel(p, 0, 0.3, hi))
    beyond = np.array(gait_model_kernel(p, 0, 0.3, hi + 0.5))
    np.testing.assert_array_equal(beyond[:6], edge[:6])
    np.testing.assert_array_equal(beyond[6:], 0.0)
    assert np.any(edge[6:] != 0.0)
    with pytest.raises(ConfigError, match=r"speed 2\.5 m/s is outside the gait model's data range 0\.429 \.\. 1\.730 m/s"):
        model.angles(0.3, 2.5)
    with pytest.raises(ConfigError, match="'jogging' is not a named speed"):
        model.period("jogging")
    with pytest.raises(ConfigError, match="is not a number"):
        model.angles(0.3, True)
    with pytest.raises(ConfigError, match="not a speed polynomial degree"):
        fit_gait_model(order=5)


def test_the_model_is_frozen_and_checks_its_arrays(model):
    with pytest.raises(ValueError, match="read-only"):
        model.coef[0, 0, 0] = 1.0
    with pytest.raises(ConfigError, match=r"GaitModel.coef has shape \(2, 4, 1\)"):
        GaitModel(np.zeros((2, 4, 1)), (0.0, 0.0), (1.0, 1.0), (0.0, 0.0))
    with pytest.raises(ConfigError, match="speed_range = \\(2.0, 1.0\\) is not a range of speeds"):
        GaitModel(np.zeros((2, 3, 1)), (0.0, 0.0), (2.0, 1.0), (0.0, 0.0))


def test_at_speed_is_the_model_at_that_speed(model):
    v = 0.9
    f = model.at_speed(v)
    assert f.fixed and not model.fixed and f.nominal_speed == v
    s = np.linspace(0, 1, 41)
    a, b = model.evaluate(s, v), f.evaluate(s)
    for x, y in zip(a[:3], b[:3], strict=True):
        np.testing.assert_allclose(x, y, atol=1e-12)
    np.testing.assert_array_equal(b.q_v, 0.0)
    assert f.period() == pytest.approx(model.period(v), rel=1e-14)


def test_from_cycle_is_the_gait_reference():
    """A fixed cycle from a dataset cycle equals the time-based gait reference at t = s T."""
    g = Gait(speed="fast")
    f = GaitModel.from_cycle(dataset_cycle("schwartz2008", "fast"), g.period)
    p = g.pack()
    for s in np.linspace(0, 1, 23):
        q1, q2, qd1, qd2, qdd1, qdd2 = fourier_kernel(p, s * g.period)
        e = f.evaluate(s)
        np.testing.assert_allclose(e.q[0], [q1, q2], atol=1e-12)
        np.testing.assert_allclose(e.q_s[0] / g.period, [qd1, qd2], atol=1e-10)
        np.testing.assert_allclose(e.q_ss[0] / g.period**2, [qdd1, qdd2], atol=1e-8)
    assert f.period() == pytest.approx(g.period, rel=1e-14)
    with pytest.raises(ConfigError, match="period = -1.0 is not a positive number of seconds"):
        GaitModel.from_cycle(dataset_cycle("schwartz2008", "fast"), -1.0)

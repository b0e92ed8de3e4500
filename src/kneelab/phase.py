"""Where in the stride the wearer is, from the thigh alone: an extended Kalman filter over phase,
phase rate and walking speed with the gait model as its measurement model, and the thigh phase
portrait as a baseline.

The EKF (after Thatte et al. 2019, who estimate phase, phase rate and task from the thigh): state
``x = [s, r, v]``, the phase ``s`` [cycles, wrapped to [0, 1)], its rate ``r`` [cycles/s] and the
speed ``v`` [m/s, the unit of :mod:`kneelab.references.gait_model`]. Per sample of period ``dt``:

* predict: ``s += r dt`` (wrapped), ``r`` and ``v`` random walks;
  ``P = F P F' + Q dt`` with ``F = [[1, dt, 0], [0, 1, 0], [0, 0, 1]]`` and
  ``Q = diag(phase_noise^2, rate_noise^2, speed_noise^2)`` (white-noise spectral densities: a random
  walk of ``rate_noise`` [cycles/s/sqrt(s)] changes the rate by that much in a second, one SD);
* update with the measured thigh angle and angular velocity ``y = [theta1, omega1]``:
  ``h(x) = [theta1(s, v), d theta1/ds (s, v) r]``, ``H`` its Jacobian (the model's d/ds, d2/ds2,
  d/dv and d2/(ds dv)), ``R = diag(angle_noise^2, velocity_noise^2)``; ``S = H P H' + R``,
  ``K = P H' S^-1``, ``x += K (y - h(x))``, ``P -= K H P``; then the phase is wrapped and the
  estimate projected onto its bounds (D. Simon 2010, "Kalman filtering with state constraints: a
  survey", IET Control Theory Appl. 4(8): estimate projection, P unchanged): the rate onto
  ``[rate_min, rate_max]`` (a walker's phase advances: without it a filter started half a cycle
  off can lock onto the cycle run backwards, measured), the speed onto the model's data range
  (outside it the model holds the end's gait, so the measurements say nothing of the speed).

The fixed-cycle mode (a gait model with one cycle: a csv cycle or ``model.at_speed(v)``) drops the
speed: ``x = [s, r]``, the same equations without the third row and column.

Kernel form (``docs/architecture.md``'s rule: explicit state, nothing allocated):
``phase_ekf_kernel(p, x, dt, y_theta, y_omega) -> (phase, rate, speed)`` updates the flat state
``x`` in place: ``[s, r, v, P row-major (9)]`` (12 floats), or ``[s, r, P (4)]`` (6 floats) in the
fixed-cycle mode, whose returned speed is the cycle's nominal speed (0.0 for a csv cycle). ``p`` is
:meth:`PhaseEKF.pack`: ``[n_states, phase_noise, rate_noise, speed_noise, angle_noise,
velocity_noise, rate_min, rate_max]`` and then the packed gait model. ``x`` holds the estimate at the previous sample;
one call predicts to the new sample and takes its measurement.

The baseline, :class:`PhasePortrait`: the thigh's phase portrait angle
``atan2(-(omega - omega_mid) / omega_half, (theta - theta_mid) / theta_half)``, each axis shifted by
the mid-point of its range over the reference cycle and scaled by half that range, the
normalisation of Villarreal, Poonawala & Gregg (2017, IEEE TNSRE 25(3), "A robust parameterization
of human gait patterns across phase-shifting perturbations"), who use the thigh angle's integral
where this uses its velocity (no drift to remove); the angle is offset so that heel strike of the
reference cycle is phase 0, and advances with the phase (the thigh is flexed at heel strike and
extends through stance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .errors import ConfigError
from .references.gait_model import GaitModel, fit_gait_model, gait_model_kernel

PARAMS = 8  #: floats before the packed gait model in PhaseEKF.pack()
STATE_SIZE = {3: 12, 2: 6}  #: the flat state's length per number of estimated states


@njit(cache=True, error_model="numpy", inline="always")
def _gain(U0, U1, U2, W0, W1, W2, S00, S01, S11):
    """K = P H' S^-1 for the 2x2 innovation covariance S and P H' = [U W] (rows: phase, rate, speed)."""
    det = S00 * S11 - S01 * S01
    i00 = S11 / det
    i01 = -S01 / det
    i11 = S00 / det
    return (U0 * i00 + W0 * i01, U0 * i01 + W0 * i11, U1 * i00 + W1 * i01, U1 * i01 + W1 * i11,
            U2 * i00 + W2 * i01, U2 * i01 + W2 * i11)


@njit(cache=True, error_model="numpy", inline="always")
def _phase_rate(p, s, r, K00, K01, K10, K11, e0, e1):
    """The updated phase (wrapped) and rate (projected onto [p[6], p[7]])."""
    s = s + K00 * e0 + K01 * e1
    s = s - math.floor(s)
    r = r + K10 * e0 + K11 * e1
    if r < p[6]:
        r = p[6]
    elif r > p[7]:
        r = p[7]
    return s, r


@njit(cache=True, error_model="numpy")
def phase_ekf_kernel(p, x, dt, y_theta, y_omega):
    """One EKF step (module docstring): ``x`` updated in place; returns (phase, rate, speed)."""
    n = p[0]
    qs = p[1] * p[1] * dt
    qr = p[2] * p[2] * dt
    Rt = p[4] * p[4]
    Ro = p[5] * p[5]
    if n == 3.0:
        s = x[0]
        r = x[1]
        v = x[2]
        P00 = x[3]
        P01 = x[4]
        P02 = x[5]
        P11 = x[7]
        P12 = x[8]
        P22 = x[11]
        # predict
        s = s + r * dt
        s = s - math.floor(s)
        P00 = P00 + dt * (2.0 * P01 + dt * P11) + qs
        P01 = P01 + dt * P11
        P02 = P02 + dt * P12
        P11 = P11 + qr
        P22 = P22 + p[3] * p[3] * dt
        # measurement model and its Jacobian H = [[a0, 0, a2], [b0, b1, b2]]
        m = gait_model_kernel(p, PARAMS, s, v)
        th = m[0]
        ths = m[2]
        a0 = ths
        a2 = m[6]
        b0 = m[4] * r
        b1 = ths
        b2 = m[8] * r
        # PHt = P H' (3 x 2)
        U0 = P00 * a0 + P02 * a2
        U1 = P01 * a0 + P12 * a2
        U2 = P02 * a0 + P22 * a2
        W0 = P00 * b0 + P01 * b1 + P02 * b2
        W1 = P01 * b0 + P11 * b1 + P12 * b2
        W2 = P02 * b0 + P12 * b1 + P22 * b2
        S00 = a0 * U0 + a2 * U2 + Rt
        S01 = a0 * W0 + a2 * W2
        S11 = b0 * W0 + b1 * W1 + b2 * W2 + Ro
        K00, K01, K10, K11, K20, K21 = _gain(U0, U1, U2, W0, W1, W2, S00, S01, S11)
        e0 = y_theta - th
        e1 = y_omega - ths * r
        s, r = _phase_rate(p, s, r, K00, K01, K10, K11, e0, e1)
        v = v + K20 * e0 + K21 * e1
        # the projection onto the bounds (module docstring)
        lo = p[PARAMS + 4]
        hi = p[PARAMS + 5]
        if v < lo:
            v = lo
        elif v > hi:
            v = hi
        # P -= K (H P) = K PHt'
        x[0] = s
        x[1] = r
        x[2] = v
        x[3] = P00 - (K00 * U0 + K01 * W0)
        x[4] = P01 - (K00 * U1 + K01 * W1)
        x[5] = P02 - (K00 * U2 + K01 * W2)
        x[6] = x[4]
        x[7] = P11 - (K10 * U1 + K11 * W1)
        x[8] = P12 - (K10 * U2 + K11 * W2)
        x[9] = x[5]
        x[10] = x[8]
        x[11] = P22 - (K20 * U2 + K21 * W2)
        return s, r, v
    elif n == 2.0:
        s = x[0]
        r = x[1]
        P00 = x[2]
        P01 = x[3]
        P11 = x[5]
        s = s + r * dt
        s = s - math.floor(s)
        P00 = P00 + dt * (2.0 * P01 + dt * P11) + qs
        P01 = P01 + dt * P11
        P11 = P11 + qr
        m = gait_model_kernel(p, PARAMS, s, 0.0)
        th = m[0]
        ths = m[2]
        a0 = ths
        b0 = m[4] * r
        b1 = ths
        U0 = P00 * a0
        U1 = P01 * a0
        W0 = P00 * b0 + P01 * b1
        W1 = P01 * b0 + P11 * b1
        S00 = a0 * U0 + Rt
        S01 = a0 * W0
        S11 = b0 * W0 + b1 * W1 + Ro
        K00, K01, K10, K11, _, _ = _gain(U0, U1, 0.0, W0, W1, 0.0, S00, S01, S11)
        e0 = y_theta - th
        e1 = y_omega - ths * r
        s, r = _phase_rate(p, s, r, K00, K01, K10, K11, e0, e1)
        x[0] = s
        x[1] = r
        x[2] = P00 - (K00 * U0 + K01 * W0)
        x[3] = P01 - (K00 * U1 + K01 * W1)
        x[4] = x[3]
        x[5] = P11 - (K10 * U1 + K11 * W1)
        return s, r, p[PARAMS + 8]
    raise ValueError("phase_ekf_kernel: p[0] must be 2 or 3 (the number of estimated states)")


@njit(cache=True, error_model="numpy")
def _run_ekf(p, x, dt, y):
    out = np.empty((y.shape[0], 3))
    for k in range(y.shape[0]):
        e = phase_ekf_kernel(p, x, dt, y[k, 0], y[k, 1])
        out[k, 0] = e[0]
        out[k, 1] = e[1]
        out[k, 2] = e[2]
    return out


def _positive(value, name, unit):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{name} = {value!r} is not a positive number; give it in {unit}")
    return float(value)


@dataclass(frozen=True, eq=False)
class PhaseEKF:
    """The phase EKF's settings (module docstring). The noise defaults suit the sensors of
    ``examples/scenarios/walk-knee-free.toml`` at 500 Hz with the model's own mismatch to a walker:
    ``angle_noise`` 1 deg covers the model's fit error (0.3-0.8 deg RMS thigh) and the sensor's
    0.03 deg; ``velocity_noise`` 0.3 rad/s the differentiated velocity's noise (about 0.18 rad/s
    for 0.0005 rad position noise through the 40 Hz filter) and the model's. The process noises were
    chosen on a grid (phase 0.01, 0.02, 0.03, 0.05; rate 0.3, 0.5, 1; speed 0.3, 0.5) by the worst RMS
    phase error over the five speed classes each started at four phases, the slow-to-fast ramp and
    the 20 % speed step (the walks of ``tests/phase_walks.py``): every setting kept the ramp and the
    step within 0.7 %; phase noise 0.01 with speed noise 0.3 let a very-slow walk started half a
    cycle off lock onto a wrong rate (20 %), and a rate noise of 1 gave 8 % in the worst start; the
    chosen one gave 0.9 % worst, and its neighbours on the grid at most 1.3 %."""

    model: GaitModel  #: the measurement model; a fixed-cycle model gives the two-state filter
    phase_noise: float = 0.03  #: [cycles/sqrt(s)] phase process noise
    rate_noise: float = 0.3  #: [cycles/s/sqrt(s)] phase-rate random walk
    speed_noise: float = 0.5  #: [(m/s)/sqrt(s)] speed random walk (unused in the fixed-cycle mode)
    angle_noise: float = 1.0 * math.pi / 180.0  #: [rad] thigh angle measurement SD
    velocity_noise: float = 0.3  #: [rad/s] thigh velocity measurement SD
    #: [cycles/s] the bounds of the rate (default: half the model's slowest rate, twice its fastest)
    rate_range: tuple | None = None

    def __post_init__(self):
        if not isinstance(self.model, GaitModel):
            raise ConfigError(f"model = {type(self.model).__name__} is not a GaitModel; give "
                              "kneelab.references.gait_model.fit_gait_model() or GaitModel.from_cycle(...)")
        _positive(self.phase_noise, "phase_noise", "cycles/sqrt(s)")
        _positive(self.rate_noise, "rate_noise", "cycles/s/sqrt(s)")
        _positive(self.speed_noise, "speed_noise", "(m/s)/sqrt(s)")
        _positive(self.angle_noise, "angle_noise", "rad")
        _positive(self.velocity_noise, "velocity_noise", "rad/s")
        if self.rate_range is None:
            lo, hi = self.model.speed_range
            rates = (self.model.rate(lo), self.model.rate(hi))
            object.__setattr__(self, "rate_range", (0.5 * min(rates), 2.0 * max(rates)))
        rr = self.rate_range
        if not (isinstance(rr, (tuple, list)) and len(rr) == 2):
            raise ConfigError(f"rate_range = {rr!r} is not a pair (low, high); give two rates in cycles/s")
        lo, hi = _positive(rr[0], "rate_range[0]", "cycles/s"), _positive(rr[1], "rate_range[1]", "cycles/s")
        if not lo < hi:
            raise ConfigError(f"rate_range = {rr!r} is empty; give low < high in cycles/s")
        object.__setattr__(self, "rate_range", (lo, hi))

    @property
    def n_states(self) -> int:
        """3 (phase, rate, speed) or 2 (phase, rate) for a fixed-cycle model."""
        return 2 if self.model.fixed else 3

    def pack(self) -> np.ndarray:
        head = [float(self.n_states), self.phase_noise, self.rate_noise, self.speed_noise, self.angle_noise, self.velocity_noise,
                *self.rate_range]
        return np.concatenate([np.array(head, dtype=np.float64), self.model.pack()])

    def initial_state(self, phase: float = 0.0, speed=None, rate: float | None = None,
                      phase_sd: float = 0.1, rate_sd: float = 0.2, speed_sd: float = 0.3) -> np.ndarray:
        """The flat state: ``phase`` [cycles], ``speed`` (m/s or a named speed; default the model's
        mid-range; a fixed cycle's own, whatever is given), ``rate`` [cycles/s] (default 1 / period at
        that speed), and a diagonal covariance of the given SDs [cycles, cycles/s, m/s]."""
        if isinstance(phase, bool) or not isinstance(phase, (int, float, np.floating)) or not math.isfinite(phase):
            raise ConfigError(f"phase = {phase!r} is not a finite number; give the initial phase in cycles")
        for name, sd, unit in (("phase_sd", phase_sd, "cycles"), ("rate_sd", rate_sd, "cycles/s"), ("speed_sd", speed_sd, "m/s")):
            _positive(sd, name, unit)
        m = self.model
        if m.fixed:
            v = m.speed_range[0]
        elif speed is None:
            v = 0.5 * (m.speed_range[0] + m.speed_range[1])
        else:
            v = m.speed(speed)
        r = m.rate(v) if rate is None else _positive(rate, "rate", "cycles/s")
        s = float(phase) - math.floor(float(phase))
        if self.n_states == 2:
            return np.array([s, r, phase_sd**2, 0.0, 0.0, rate_sd**2])
        P = np.diag([phase_sd**2, rate_sd**2, speed_sd**2])
        return np.concatenate([[s, r, v], P.ravel()])

    def start(self, y_theta: float, y_omega: float, speed=None, **sds) -> np.ndarray:
        """The initial state from a first measurement: the phase of the thigh phase portrait of the
        model's cycle at ``speed`` (default mid-range; :class:`PhasePortrait`), the rate of that speed,
        and the covariance of :meth:`initial_state` (its SDs may be given). Started half a cycle off,
        the filter can settle on a wrong phase; the portrait's phase is within its basin."""
        m = self.model
        v = m.speed_range[0] if m.fixed else (0.5 * (m.speed_range[0] + m.speed_range[1]) if speed is None else m.speed(speed))
        portrait = PhasePortrait.from_model(m, v)
        return self.initial_state(float(portrait.phase(y_theta, y_omega)), None if m.fixed else v, **sds)

    def _check_state(self, x):
        x = np.asarray(x, dtype=np.float64)
        n = STATE_SIZE[self.n_states]
        if x.shape != (n,):
            raise ConfigError(f"state has shape {x.shape}; the {self.n_states}-state filter's is ({n},): use initial_state()")
        return x

    def step(self, x, dt: float, y_theta: float, y_omega: float):
        """One step from Python: ``((phase, rate, speed), next state)``; ``x`` is not changed."""
        x = self._check_state(x).copy()
        dt = _positive(dt, "dt", "s")
        est = phase_ekf_kernel(self.pack(), x, dt, float(y_theta), float(y_omega))
        return est, x

    def run(self, x, dt: float, y) -> tuple:
        """The filter over a measurement stream ``y`` (N, 2) = [theta1, omega1] sampled every ``dt``
        [s] (the first sample ``dt`` after the state ``x``): ``(estimates (N, 3) = [phase, rate,
        speed], final state)``."""
        x = self._check_state(x).copy()
        dt = _positive(dt, "dt", "s")
        y = np.asarray(y, dtype=np.float64)
        if y.ndim != 2 or y.shape[1] != 2:
            raise ConfigError(f"measurements have shape {y.shape}; give (N, 2) = [thigh angle, thigh velocity]")
        return _run_ekf(self.pack(), x, dt, np.ascontiguousarray(y)), x


@njit(cache=True, error_model="numpy")
def phase_portrait_kernel(p, y_theta, y_omega):
    """The phase portrait's phase [cycles, [0, 1)]; ``p = [theta_mid, theta_half, omega_mid, omega_half,
    offset]`` (:meth:`PhasePortrait.pack`)."""
    a = math.atan2(-(y_omega - p[2]) / p[3], (y_theta - p[0]) / p[1]) / (2.0 * math.pi) - p[4]
    return a - math.floor(a)


@dataclass(frozen=True)
class PhasePortrait:
    """The thigh phase-portrait estimator (module docstring): the normalisation of one cycle."""

    theta_mid: float  #: [rad]
    theta_half: float  #: [rad]
    omega_mid: float  #: [rad/s]
    omega_half: float  #: [rad/s]
    offset: float  #: [cycles] the portrait angle at the cycle's heel strike

    @classmethod
    def from_model(cls, model: GaitModel | None = None, speed="free", samples: int = 2000) -> "PhasePortrait":
        """The normalisation of ``model``'s cycle at ``speed`` (its rate 1 / period), from ``samples`` phases."""
        model = model or fit_gait_model()
        e = model.evaluate(np.arange(samples) / samples, speed)
        r = model.rate(speed)
        th = e.q[:, 0]
        om = e.q_s[:, 0] * r
        tmid, thalf = 0.5 * (th.max() + th.min()), 0.5 * (th.max() - th.min())
        omid, ohalf = 0.5 * (om.max() + om.min()), 0.5 * (om.max() - om.min())
        off = math.atan2(-(om[0] - omid) / ohalf, (th[0] - tmid) / thalf) / (2 * math.pi)
        return cls(float(tmid), float(thalf), float(omid), float(ohalf), float(off))

    def pack(self) -> np.ndarray:
        return np.array([self.theta_mid, self.theta_half, self.omega_mid, self.omega_half, self.offset], dtype=np.float64)

    def phase(self, y_theta, y_omega) -> np.ndarray:
        """Phases [cycles] of measured thigh angles [rad] and velocities [rad/s] (arrays of one shape)."""
        th = np.asarray(y_theta, dtype=float)
        om = np.asarray(y_omega, dtype=float)
        p = self.pack()
        return np.vectorize(lambda a, b: phase_portrait_kernel(p, a, b), otypes=[float])(th, om)


def phase_error(estimate, truth) -> np.ndarray:
    """The wrapped phase error ``estimate - truth`` in cycles, in [-0.5, 0.5)."""
    d = np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)
    return d - np.floor(d + 0.5)


__all__ = ["PhaseEKF", "PhasePortrait", "phase_ekf_kernel", "phase_error", "phase_portrait_kernel"]

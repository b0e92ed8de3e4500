"""Synthetic walks for the phase estimator's tests (and scripts/gait_model_report.py): the true phase
and speed of a walker, the thigh angle and velocity they imply, and what the sensors of
examples/scenarios/walk-knee-free.toml make of them. Used only by tests and the report script.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import kneelab
from kneelab.engine.rng import stream
from kneelab.phase import PhaseEKF, phase_error
from kneelab.references.gait import Gait
from kneelab.references.gait_model import GaitModel, fit_gait_model

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT / "examples" / "scenarios" / "walk-knee-free.toml"


def walk_sensors():
    """(the Sensors of walk-knee-free.toml, its control period [s])."""
    sc = kneelab.load_scenario(WALK)
    return sc.sensors, float(sc.control_period)


def sense(sensors, period, x, seed):
    """The sensors' thigh angle and velocity (N, 2) for true states x (N, 4), one sample per period,
    from the run's random stream seeded with ``seed`` (the engine's own sensor kernel)."""
    p = sensors.engine_pack(period)
    s = sensors.initial_state(x[0])
    rng = stream(seed)
    k = type(sensors).kernel
    y = np.empty((x.shape[0], 2))
    for i in range(x.shape[0]):
        r = k(p, s, rng, i * period, (x[i, 0], x[i, 1], x[i, 2], x[i, 3]), period)
        y[i, 0] = r[0]
        y[i, 1] = r[2]
    return y


def cycle_walk(speed: str, duration: float, phase0: float, period: float):
    """A walk at one Schwartz speed class from its own per-speed fit (the gait reference, not the
    speed-continuous model) and its own stride time: (t, true phase, x (N, 4))."""
    g = Gait(speed=speed)
    t = np.arange(int(round(duration / period)) + 1) * period
    p = g.pack()
    r = np.array([type(g).kernel(p, ti + phase0 * g.period) for ti in t])
    return t, t / g.period + phase0, r[:, :4]


def model_walk(model: GaitModel, speed, duration: float, phase0: float, period: float, sub: int = 10):
    """A walk whose speed [m/s] is ``speed(t)`` (vectorised), the phase advancing at the model's rate
    1 / T(v) (trapezoidal integral on a grid ``sub`` times finer than the period): (t, true phase,
    true speed, x (N, 4)); the thigh and shank velocities include the speed's change."""
    h = period / sub
    n = int(round(duration / period))
    tf = np.arange(n * sub + 1) * h
    vf = np.asarray(speed(tf), dtype=float)
    rate = np.exp(-(model.period_coef[0] + model.period_coef[1] * np.log(vf)))
    sf = phase0 + np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * h)])
    t, s, v, r = tf[::sub], sf[::sub], vf[::sub], rate[::sub]
    dv = np.gradient(vf, tf)[::sub]
    e = model.evaluate(s, v)
    qd = e.q_s * r[:, None] + e.q_v * dv[:, None]
    return t, s, v, np.column_stack([e.q, qd])


def estimate(ekf: PhaseEKF, y, period: float):
    """The EKF started from the first sample (PhaseEKF.start) over the rest: estimates (N-1, 3)."""
    est, _ = ekf.run(ekf.start(y[0, 0], y[0, 1]), period, y[1:])
    return est


def rms_pct(err, mask=None):
    e = err if mask is None else err[mask]
    return float(100.0 * np.sqrt(np.mean(e**2)))


def constant_speed_error(ekf, speed: str, seed: int, duration: float = 8.0, phase0: float | None = None):
    """RMS phase error [% of the cycle] after the first stride at one speed class, the truth the
    class's own cycle, the start phase drawn from ``seed`` unless given."""
    sensors, period = walk_sensors()
    if phase0 is None:
        phase0 = float(np.random.default_rng(seed).uniform())
    t, s, x = cycle_walk(speed, duration, phase0, period)
    y = sense(sensors, period, x, seed)
    err = phase_error(estimate(ekf, y, period)[:, 0], s[1:])
    return rms_pct(err, t[1:] > Gait(speed=speed).period)


def ramp_error(ekf, seed: int, truth: GaitModel | None = None, duration: float = 10.0):
    """RMS phase error [%] after the first stride of a walk ramping from "slow" to "fast" over
    ``duration`` s, the truth the speed order-3 model (not the estimator's order-2)."""
    truth = truth or fit_gait_model(order=3)
    sensors, period = walk_sensors()
    vs, vf = truth.speed("slow"), truth.speed("fast")
    t, s, v, x = model_walk(truth, lambda t: vs + (vf - vs) * np.clip(t / duration, 0.0, 1.0), duration,
                            float(np.random.default_rng(seed).uniform()), period)
    y = sense(sensors, period, x, seed)
    err = phase_error(estimate(ekf, y, period)[:, 0], s[1:])
    return rms_pct(err, t[1:] > truth.period("slow"))


def step_errors(ekf, seed: int, truth: GaitModel | None = None, at: float = 4.0, factor: float = 1.2, strides: int = 6):
    """A walk at "free" whose speed steps by ``factor`` at ``at`` s, run for ``strides`` new strides:
    (RMS phase error [%] of each new stride, RMS before the step after the first stride)."""
    truth = truth or fit_gait_model(order=3)
    sensors, period = walk_sensors()
    v0 = truth.speed("free")
    v1 = factor * v0
    T1 = truth.period(v1)
    t, s, v, x = model_walk(truth, lambda t: np.where(t < at, v0, v1), at + strides * T1,
                            float(np.random.default_rng(seed).uniform()), period)
    y = sense(sensors, period, x, seed)
    err = phase_error(estimate(ekf, y, period)[:, 0], s[1:])
    tt = t[1:]
    per = [rms_pct(err, (tt >= at + k * T1) & (tt < at + (k + 1) * T1)) for k in range(strides)]
    return per, rms_pct(err, (tt > truth.period(v0)) & (tt < at))

"""Walks whose speed changes: the ``type = "gait"`` reference with a ``speed_profile``.

The wearer's intent (``docs/phase.md``): a speed ``v(t)`` [m/s, the unit of
:mod:`kneelab.references.gait_model`] linear between the profile's points ``[[t0, v0], [t1, v1],
...]`` and held before the first and after the last; the phase ``s`` [cycles, 0 = heel strike at
t = 0] advancing at the rate the current speed implies, ``ds/dt = 1 / (T(v(t)) m_k)``, with
``T`` the gait model's period law and ``m_k = 1 + stride_variability z_k`` the stride-to-stride
variability of stride ``k = floor(s)`` (``z_k`` standard normal from
``numpy.random.default_rng(seed)``, clipped to +-3); and the angles of the gait model at that
phase and speed, ``theta(s(t), v(t))``.

The phase is integrated once, at pack time, on a grid of :data:`GRID_STEP` seconds up to
:data:`TABLE_SECONDS` past the profile's last point (the trapezoidal rule on the rate at the grid
points, a stride's multiplier taken from the phase the step predicts); between grid points the
rate is linear and the phase its exact integral (quadratic), so the table *is* the definition of
the true phase: the kernel, ``Gait.truth`` and the result's ``phase`` column all evaluate it the
same way (:func:`profile_state`). The speed is the profile sampled on that grid, linear between
grid points (so within ``|dv/dt| GRID_STEP`` of the profile next to one of its points). Past the
table the last rate and speed are held (no more variability).

Derivatives: ``qd = theta_s ds/dt + theta_v dv/dt`` and ``qdd = theta_ss (ds/dt)^2 + 2 theta_sv
(ds/dt)(dv/dt) + theta_s d2s/dt2`` (the model's ``theta_vv`` term, of order ``(dv/dt)^2``, is left
out: at most 0.06 (m/s)^2/s^2 for the suite's ramps).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..errors import ConfigError
from .gait_model import fit_gait_model, gait_model_kernel

GRID_STEP = 0.002  #: [s] the phase table's step
TABLE_SECONDS = 60.0  #: [s] the table runs this long past the profile's last point
MAX_VARIABILITY = 0.3  #: the largest stride_variability (fraction SD of the stride time)
HEAD = 4  #: floats before the gait model in the packed vector: flag (-1), n, h, model length
Z_CLIP = 3.0


@njit(cache=True, error_model="numpy")
def _integrate(tg, vg, p0, p1, m):
    """The phase s and rate r on the grid tg (speeds vg): trapezoidal, stride k's multiplier m[k]."""
    n = tg.shape[0]
    s = np.empty(n)
    r = np.empty(n)
    s[0] = 0.0
    r[0] = 1.0 / (math.exp(p0 + p1 * math.log(vg[0])) * m[0])
    nm = m.shape[0]
    for i in range(n - 1):
        h = tg[i + 1] - tg[i]
        k = int(math.floor(s[i] + h * r[i]))
        if k >= nm:
            k = nm - 1
        r[i + 1] = 1.0 / (math.exp(p0 + p1 * math.log(vg[i + 1])) * m[k])
        s[i + 1] = s[i] + 0.5 * h * (r[i] + r[i + 1])
    return s, r


def pack_profile(points, variability: float, seed: int, model=None) -> np.ndarray:
    """The packed vector of a speed profile (module docstring): ``[-1, n, h, L]``, the gait model
    (``L`` floats), then the phase, rate and speed tables (``n`` each)."""
    model = model or fit_gait_model()
    t_pts = np.array([float(t) for t, _ in points])
    v_pts = np.array([model.speed(v) for _, v in points])
    h = GRID_STEP
    n = int(math.ceil((max(t_pts[-1], 0.0) + TABLE_SECONDS) / h)) + 1
    tg = np.arange(n) * h
    vg = np.interp(tg, t_pts, v_pts)
    p0, p1 = model.period_coef
    strides = int(math.ceil(tg[-1] / model.period(model.speed_range[1]) / (1.0 - Z_CLIP * MAX_VARIABILITY))) + 2
    z = np.clip(np.random.default_rng(seed).standard_normal(strides), -Z_CLIP, Z_CLIP)
    m = 1.0 + float(variability) * z
    s, r = _integrate(tg, vg, p0, p1, m)
    mp = model.pack()
    return np.concatenate([[-1.0, float(n), h, float(mp.size)], mp, s, r, vg]).astype(np.float64)


@njit(cache=True, error_model="numpy", inline="always")
def profile_state(p, o, t):
    """(phase s [cycles, unwrapped], ds/dt, d2s/dt2, v [m/s], dv/dt) of the profile packed at p[o:], at t [s]."""
    n = int(p[o + 1])
    h = p[o + 2]
    S = o + HEAD + int(p[o + 3])
    R = S + n
    V = R + n
    if t <= 0.0:
        return p[R] * t, p[R], 0.0, p[V], 0.0
    i = int(t / h)
    if i >= n - 1:
        last = (n - 1) * h
        return p[S + n - 1] + p[R + n - 1] * (t - last), p[R + n - 1], 0.0, p[V + n - 1], 0.0
    tau = t - i * h
    r0 = p[R + i]
    dr = (p[R + i + 1] - r0) / h
    dv = (p[V + i + 1] - p[V + i]) / h
    return p[S + i] + tau * (r0 + 0.5 * dr * tau), r0 + dr * tau, dr, p[V + i] + dv * tau, dv


@njit(cache=True, error_model="numpy")
def profile_kernel(p, t):
    """The intent's angles and their derivatives at t (module docstring)."""
    s, sd, sdd, v, vd = profile_state(p, 0, t)
    m = gait_model_kernel(p, HEAD, s, v)
    a = sd * sd
    b = 2.0 * sd * vd
    return (m[0], m[1], m[2] * sd + m[6] * vd, m[3] * sd + m[7] * vd,
            m[4] * a + m[8] * b + m[2] * sdd, m[5] * a + m[9] * b + m[3] * sdd)


@njit(cache=True, error_model="numpy")
def _truth_many(p, t):
    out = np.empty((t.shape[0], 2))
    for i in range(t.shape[0]):
        st = profile_state(p, 0, t[i])
        out[i, 0] = st[0] - math.floor(st[0])
        out[i, 1] = st[3]
    return out


def profile_truth(p: np.ndarray, t) -> tuple[np.ndarray, np.ndarray]:
    """(true phase wrapped to [0, 1), true speed [m/s]) at the times ``t`` (N,) [s]."""
    out = _truth_many(p, np.ascontiguousarray(np.asarray(t, dtype=np.float64).ravel()))
    return out[:, 0], out[:, 1]


def mean_speed(points, duration: float | None = None, model=None) -> float:
    """The time-mean of the profile's speed over [0, last point] (or [0, duration]) [m/s]; one point: its speed."""
    model = model or fit_gait_model()
    t = np.array([float(a) for a, _ in points])
    v = np.array([model.speed(b) for _, b in points])
    end = t[-1] if duration is None else float(duration)
    if end <= 0.0 or len(t) == 1:
        return float(v[0])
    grid = np.linspace(0.0, end, 4001)
    return float(np.mean(np.interp(grid, t, v)))


def check_profile(value, key: str, model=None):
    """A ``speed_profile`` value as a tuple of ``(t [s], speed)`` pairs (the speed as given: a number
    in m/s or a named speed), or one ConfigError naming the key."""
    if value is None:
        return None
    if isinstance(value, np.ndarray):
        value = value.tolist()
    shape = "a list of [t, v] pairs, e.g. [[0, \"slow\"], [5, \"fast\"]], times in s increasing, speeds in m/s or named"
    if not isinstance(value, (list, tuple)) or not value:
        raise ConfigError(f"{key} = {_brief(value)} must be {shape}")
    model = model or fit_gait_model()
    names = dict(model.speeds)
    lo, hi = model.speed_range
    out = []
    for i, pt in enumerate(value):
        if not isinstance(pt, (list, tuple)) or len(pt) != 2:
            raise ConfigError(f"{key}[{i}] = {_brief(pt)} is not a [t, v] pair; {key} must be {shape}")
        t, v = pt
        if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)) or not math.isfinite(float(t)) \
                or not 0.0 <= float(t) <= 1e6:
            raise ConfigError(f"{key}[{i}][0] = {_brief(t)} is not a time; give a time in s from 0 to 1e6")
        t = float(t)
        if out and not t > out[-1][0]:
            raise ConfigError(f"{key}[{i}][0] = {t:g} s does not come after {out[-1][0]:g} s; the times must increase")
        if isinstance(v, str):
            if v not in names:
                raise ConfigError(f"{key}[{i}][1] = {v!r} is not a named speed; use one of {', '.join(map(repr, names))} "
                                  "or a number in m/s")
        elif isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(float(v)):
            raise ConfigError(f"{key}[{i}][1] = {_brief(v)} is not a speed; give a number in m/s or a named speed")
        else:
            v = float(v)
            if v < 0.0:
                raise ConfigError(f"{key}[{i}][1] = {v:g} m/s is negative; give a walking speed from {lo:.3f} to {hi:.3f} m/s")
            if not lo - 1e-9 <= v <= hi + 1e-9:
                raise ConfigError(f"{key}[{i}][1] = {v:g} m/s is outside the gait model's data range {lo:.3f} .. {hi:.3f} m/s; "
                                  "give a speed within it")
        out.append((t, v))
    return tuple(out)


def _brief(v):
    from ..text import brief

    return brief(v, 60)


__all__ = ["GRID_STEP", "TABLE_SECONDS", "check_profile", "mean_speed", "pack_profile", "profile_kernel", "profile_state",
           "profile_truth"]


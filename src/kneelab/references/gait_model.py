"""A gait model continuous in walking speed: the thigh and shank angles as functions of the phase
``s`` in the stride (cycles, [0, 1), 0 = heel strike) and the walking speed ``v``, fitted by least
squares to the five speed classes of Schwartz, Rozumalski & Trost 2008 (``docs/gait.md``), and the
stride period as a function of speed from the same data.

The basis (the Kronecker product of a periodic basis in phase and a polynomial in speed)::

    theta_j(s, v) = sum_f sum_d c[j, f, d] F_f(s) u(v)^d
    F = (1, cos 2 pi s, sin 2 pi s, ..., cos 2 pi H s, sin 2 pi H s)
    u(v) = (v - v_mid) / v_half     in [-1, 1] over the data range [v_lo, v_hi]

``j`` runs over theta1 (the thigh, ``hip - pelvic tilt``) and theta2 (the shank, ``theta1 - knee``),
the mapping of :mod:`kneelab.references.gait`. ``H`` is the fewest harmonics whose per-speed
Fourier fit is within 0.5 deg of every sample of every speed (the rule of ``gait.py``: 5 for these
data); the speed order ``D`` is the one of 0..3 with the smallest leave-one-speed-out RMS error
(fit on four speeds, predict the fifth), averaged over the five speeds and both angles: ``D = 2``
for these data (:func:`select_order` computes it). Because the five cycles share their phase
samples, the joint least-squares fit equals a per-speed Fourier fit followed by a degree-``D``
polynomial fit of each Fourier coefficient across the speeds.

Units of speed. Schwartz gives speed and cadence without dimension (Hof 1996: ``v* = v / sqrt(g l)``,
``T* = T / sqrt(l / g)``, ``l`` the leg length, which the archive does not give). This model's speed
is in **m/s for a leg of length** ``leg_length`` (default :data:`~kneelab.references.gait.LEG_LENGTH`
= L1 + L2 of the paper's Table I, 0.634 m, as ``gait.py`` scales the stride times):
``v = v* sqrt(g leg_length)``, ``T = T* sqrt(leg_length / g)``. The named speeds map to the classes'
mean speeds: very-slow 0.429, slow 0.724, free 1.071, fast 1.396, very-fast 1.730 m/s, with
periods 1.51, 1.12, 0.90, 0.77, 0.67 s.

The period: a power law, ``log T = p0 + p1 log v`` (least squares on the five classes; the fitted
exponent is -0.58, so the stride shortens monotonically with speed; leave-one-speed-out error
within 1.6 %).

Outside the data range the model holds the nearest end's gait: the kernel clamps ``v`` to
``[v_lo, v_hi]`` (the speed derivatives are then zero), and the Python methods refuse such a speed.

The kernel form: :meth:`GaitModel.pack` gives one float64 vector, :func:`gait_model_kernel` evaluates
it (``@njit``) from any offset of a larger vector, so that an estimator or a reference can carry the
model inside its own packed parameters. :meth:`GaitModel.at_speed` and :meth:`GaitModel.from_cycle`
give a *fixed-cycle* model (``D = 0``, one period): one speed, or a user's csv cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numba import njit

from ..errors import ConfigError
from .gait_data import DEG, LEG_LENGTH, SPEEDS, Cycle, choose_harmonics, dataset_cycle, dataset_metadata

G = 9.81  #: [m/s^2] the gravity of the Hof (1996) scaling, as in gait.py
MAX_ORDER = 3  #: the highest speed order the leave-one-speed-out selection tries (four speeds fit at most a cubic)
#: [deg] the in-sample fit reproduces every sample of every speed within this (measured at D = 2: at most
#: 1.80 deg thigh, 3.09 deg knee, both at "slow"; RMS per speed 0.26-0.78 deg thigh, 0.44-1.20 deg knee)
IN_SAMPLE_TOLERANCE_DEG = 3.5
#: the first floats of a packed model: H, D, the speed map u = a v + b, v_lo, v_hi, the period's p0, p1,
#: the nominal speed of a fixed cycle (0.0 when it has none)
HEADER = 9
N_OUT = 10  #: gait_model_kernel returns q1, q2, d/ds (2), d2/ds2 (2), d/dv (2), d2/(ds dv) (2)


@njit(cache=True, error_model="numpy", inline="always")
def _held_speed(p, o, v):
    """The speed ``v`` held to the data range of the model packed at ``p[o:]``, and 1.0 inside it,
    0.0 outside (where the speed derivatives are zero: the model holds the end's gait)."""
    lo = p[o + 4]
    hi = p[o + 5]
    if v < lo:
        return lo, 0.0
    if v > hi:
        return hi, 0.0
    return v, 1.0


@njit(cache=True, error_model="numpy")
def gait_model_kernel(p, o, s, v):
    """The model packed at ``p[o:]`` at phase ``s`` [cycles] and speed ``v`` [m/s]:
    ``(q1, q2, q1_s, q2_s, q1_ss, q2_ss, q1_v, q2_v, q1_sv, q2_sv)`` in rad, rad/cycle, rad/cycle^2,
    rad/(m/s), rad/(cycle m/s). ``v`` is clamped to the data range (speed derivatives zero outside)."""
    H = int(p[o])
    D = int(p[o + 1])
    a = p[o + 2]
    v, inside = _held_speed(p, o, v)
    u = a * v + p[o + 3]
    nf = 2 * H + 1
    nd = D + 1
    base1 = o + HEADER
    base2 = base1 + nf * nd
    w = 2.0 * math.pi
    c1 = math.cos(w * s)
    s1 = math.sin(w * s)
    q1 = 0.0
    q2 = 0.0
    q1s = 0.0
    q2s = 0.0
    q1ss = 0.0
    q2ss = 0.0
    q1v = 0.0
    q2v = 0.0
    q1sv = 0.0
    q2sv = 0.0
    ck = 1.0
    sk = 0.0
    for f in range(nf):
        # F_f and its phase derivatives: f = 0 the constant; f = 2k-1 cos(k w s), f = 2k sin(k w s)
        if f == 0:
            F = 1.0
            Fs = 0.0
            Fss = 0.0
        else:
            kw = ((f + 1) // 2) * w
            if f % 2 == 1:
                ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
                F = ck
                Fs = -kw * sk
            else:
                F = sk
                Fs = kw * ck
            Fss = -kw * kw * F
        # the coefficient's polynomial in u and its derivative in v (Horner)
        i1 = base1 + f * nd
        i2 = base2 + f * nd
        b1 = p[i1 + D]
        b2 = p[i2 + D]
        d1 = 0.0
        d2 = 0.0
        for d in range(D - 1, -1, -1):
            d1 = d1 * u + b1
            d2 = d2 * u + b2
            b1 = b1 * u + p[i1 + d]
            b2 = b2 * u + p[i2 + d]
        d1 *= a * inside
        d2 *= a * inside
        q1 += b1 * F
        q2 += b2 * F
        q1s += b1 * Fs
        q2s += b2 * Fs
        q1ss += b1 * Fss
        q2ss += b2 * Fss
        q1v += d1 * F
        q2v += d2 * F
        q1sv += d1 * Fs
        q2sv += d2 * Fs
    return q1, q2, q1s, q2s, q1ss, q2ss, q1v, q2v, q1sv, q2sv


@njit(cache=True, error_model="numpy")
def gait_period_kernel(p, o, v):
    """The stride period [s] of the model packed at ``p[o:]`` at speed ``v`` [m/s] (clamped to the data
    range) and its derivative dT/dv [s/(m/s)] (zero outside the range)."""
    v, inside = _held_speed(p, o, v)
    if p[o + 7] == 0.0:
        return math.exp(p[o + 6]), 0.0
    T = math.exp(p[o + 6] + p[o + 7] * math.log(v))
    return T, inside * p[o + 7] * T / v


@njit(cache=True, error_model="numpy")
def _evaluate_many(p, s, v):
    out = np.empty((s.shape[0], N_OUT))
    for i in range(s.shape[0]):
        r = gait_model_kernel(p, 0, s[i], v[i])
        for j in range(N_OUT):
            out[i, j] = r[j]
    return out


class GaitSample(NamedTuple):
    """The model at N points: each (N, 2) = [theta1, theta2]."""

    q: np.ndarray  #: angles [rad]
    q_s: np.ndarray  #: d/ds [rad/cycle]
    q_ss: np.ndarray  #: d2/ds2 [rad/cycle^2]
    q_v: np.ndarray  #: d/dv [rad/(m/s)]
    q_sv: np.ndarray  #: d2/(ds dv) [rad/(cycle m/s)]


def fourier_basis(phase, harmonics: int) -> np.ndarray:
    """(N, 2H+1) periodic basis (1, cos 2 pi s, sin 2 pi s, ...) at phases [cycles], the kernel's order."""
    s = np.asarray(phase, dtype=float)
    cols = [np.ones_like(s)]
    for k in range(1, harmonics + 1):
        cols += [np.cos(2 * np.pi * k * s), np.sin(2 * np.pi * k * s)]
    return np.column_stack(cols)


@dataclass(frozen=True, eq=False)
class GaitModel:
    """Thigh and shank angles as a function of phase and speed, and the period as one of speed.

    ``coef`` (2, 2H+1, D+1): per angle (theta1, theta2), per phase basis function, per power of
    ``u = speed_map[0] v + speed_map[1]``; ``period_coef`` (p0, p1): ``log T[s] = p0 + p1 log v``;
    ``speed_range`` (v_lo, v_hi) [m/s]; ``speeds``: the named speeds [m/s]; ``nominal_speed`` [m/s]
    of a fixed cycle (0.0 when it has none, e.g. a csv cycle); ``leg_length`` [m] of the speed unit.
    """

    coef: np.ndarray
    speed_map: tuple
    speed_range: tuple
    period_coef: tuple
    speeds: tuple = ()
    nominal_speed: float = 0.0
    leg_length: float = LEG_LENGTH
    source: str = ""

    def __post_init__(self):
        c = np.array(self.coef, dtype=np.float64)  # a copy, read-only: the model is frozen, its arrays too
        if c.ndim != 3 or c.shape[0] != 2 or c.shape[1] % 2 != 1 or c.shape[2] < 1 or not np.all(np.isfinite(c)):
            raise ConfigError(f"GaitModel.coef has shape {c.shape}; give finite coefficients (2, 2H+1, D+1): "
                              "per angle, per phase basis function, per power of the speed")
        c.flags.writeable = False
        object.__setattr__(self, "coef", c)
        for name, n in (("speed_map", 2), ("speed_range", 2), ("period_coef", 2)):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != n or not all(math.isfinite(x) for x in v):
                raise ConfigError(f"GaitModel.{name} = {getattr(self, name)!r} is not {n} finite numbers; give {n}")
            object.__setattr__(self, name, v)
        lo, hi = self.speed_range
        if lo > hi or lo < 0.0 or (self.period_coef[1] != 0.0 and lo <= 0.0):
            raise ConfigError(f"GaitModel.speed_range = {self.speed_range!r} is not a range of speeds; give 0 < low <= high in m/s")

    @property
    def harmonics(self) -> int:
        return (self.coef.shape[1] - 1) // 2

    @property
    def order(self) -> int:
        return self.coef.shape[2] - 1

    @property
    def fixed(self) -> bool:
        """True for a fixed-cycle model: one cycle, no speed dependence (``D = 0``, constant period)."""
        return self.order == 0 and self.period_coef[1] == 0.0

    def pack(self) -> np.ndarray:
        """The float64 vector :func:`gait_model_kernel` reads: ``[H, D, a, b, v_lo, v_hi, p0, p1,
        nominal_speed]`` (``HEADER`` floats; ``u = a v + b``), then theta1's coefficients (2H+1 rows of
        D+1, phase basis major, power minor), then theta2's."""
        head = [float(self.harmonics), float(self.order), *map(float, self.speed_map), *map(float, self.speed_range),
                *map(float, self.period_coef), float(self.nominal_speed)]
        return np.concatenate([np.array(head), self.coef[0].ravel(), self.coef[1].ravel()]).astype(np.float64)

    # -- speeds -------------------------------------------------------------------------------
    def speed(self, value) -> float:
        """A speed in m/s: a number within the data range, or one of the named speeds."""
        if isinstance(value, str):
            names = dict(self.speeds)
            if value not in names:
                raise ConfigError(f"speed {value!r} is not a named speed of this gait model; use one of "
                                  f"{', '.join(repr(n) for n in names) or 'none (give a number in m/s)'}")
            return float(names[value])
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ConfigError(f"speed {value!r} is not a number; give a speed in m/s or a named speed")
        v = float(value)
        lo, hi = self.speed_range
        if not math.isfinite(v) or not (lo - 1e-12 <= v <= hi + 1e-12):
            raise ConfigError(f"speed {v!r} m/s is outside the gait model's data range {lo:.3f} .. {hi:.3f} m/s; "
                              "give a speed within it")
        return v

    def _speeds(self, speed, n):
        if self.fixed:  # one cycle: the speed does not enter
            return np.full(n, self.speed_range[0])
        if isinstance(speed, str) or np.ndim(speed) == 0:
            return np.full(n, self.speed(speed))
        v = np.asarray(speed, dtype=float).ravel()
        if v.shape[0] != n:
            raise ConfigError(f"speed has {v.shape[0]} values for {n} phases; give one speed or one per phase")
        for x in v:
            self.speed(float(x))
        return v

    # -- evaluation ---------------------------------------------------------------------------
    def evaluate(self, phase, speed="free") -> GaitSample:
        """The angles and their derivatives at ``phase`` [cycles] (any real: the model is periodic) and
        ``speed`` (m/s or a named speed; one, or one per phase; ignored by a fixed-cycle model)."""
        s = np.atleast_1d(np.asarray(phase, dtype=float)).ravel()
        if not np.all(np.isfinite(s)):
            raise ConfigError("phase has a non-finite value; give phases in cycles as finite numbers")
        v = self._speeds(speed, s.shape[0])
        out = _evaluate_many(self.pack(), s, v)
        return GaitSample(out[:, 0:2], out[:, 2:4], out[:, 4:6], out[:, 6:8], out[:, 8:10])

    def angles(self, phase, speed="free"):
        """(theta1, theta2) [rad] at ``phase`` [cycles] and ``speed``: floats for a scalar phase, else
        arrays (N,)."""
        q = self.evaluate(phase, speed).q
        if np.ndim(phase) == 0:
            return float(q[0, 0]), float(q[0, 1])
        return q[:, 0], q[:, 1]

    def period(self, speed="free") -> float:
        """The stride period [s] at ``speed`` (m/s or a named speed)."""
        v = self.speed_range[0] if self.fixed else self.speed(speed)
        return float(gait_period_kernel(self.pack(), 0, v)[0])

    def rate(self, speed="free") -> float:
        """The phase rate [cycles/s] at ``speed``: 1 / period."""
        return 1.0 / self.period(speed)

    # -- derived models -----------------------------------------------------------------------
    def at_speed(self, speed) -> "GaitModel":
        """The fixed-cycle model of this one at ``speed`` (m/s or a named speed): ``D = 0``, its period."""
        v = self.speed(speed)
        u = self.speed_map[0] * v + self.speed_map[1]
        c = np.polynomial.polynomial.polyval(u, np.moveaxis(self.coef, 2, 0))  # (2, 2H+1)
        T = self.period(v)
        return GaitModel(c[:, :, None].copy(), (0.0, 0.0), (v, v), (math.log(T), 0.0), (), v, self.leg_length,
                         f"{self.source} at {v:.4g} m/s")

    @classmethod
    def from_cycle(cls, cycle: Cycle, period: float, harmonics: int | None = None, speed: float = 0.0) -> "GaitModel":
        """A fixed-cycle model of one cycle (a csv file or a dataset cycle) repeated every ``period`` [s]:
        its periodic fit (``gait.choose_harmonics``: the fewest harmonics within 0.5 deg by default)."""
        if not (isinstance(period, (int, float)) and not isinstance(period, bool) and math.isfinite(period) and period > 0):
            raise ConfigError(f"period = {period!r} is not a positive number of seconds; give the stride time in s")
        H, coefs, _, _ = choose_harmonics(cycle, harmonics)
        # gait.py orders a0, a_1..a_H, b_1..b_H; this model interleaves cos and sin per harmonic
        c = np.empty((2, 2 * H + 1))
        c[:, 0] = coefs[:, 0]
        c[:, 1::2] = coefs[:, 1:H + 1]
        c[:, 2::2] = coefs[:, H + 1:]
        return cls(c[:, :, None], (0.0, 0.0), (float(speed), float(speed)), (math.log(float(period)), 0.0), (),
                   float(speed), LEG_LENGTH, cycle.source)


# -- the fit ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SpeedData:
    """The five Schwartz 2008 classes: names, speeds [m/s], periods [s], their cycles."""

    names: tuple
    speeds: np.ndarray
    periods: np.ndarray
    cycles: tuple
    leg_length: float


@lru_cache(maxsize=None)
def schwartz_data(leg_length: float = LEG_LENGTH) -> SpeedData:
    """The vendored Schwartz 2008 speed classes with speeds and periods scaled to ``leg_length`` [m]."""
    if not (isinstance(leg_length, (int, float)) and math.isfinite(leg_length) and leg_length > 0):
        raise ConfigError(f"leg_length = {leg_length!r} is not a positive length; give the leg length in m")
    files = dataset_metadata()["files"]
    dimless = [files[f"schwartz2008_{n}"]["dimensionless"] for n in SPEEDS]
    v = np.array([d["speed"]["mean"] for d in dimless]) * math.sqrt(G * leg_length)
    T = np.array([d["stride_time"] for d in dimless]) * math.sqrt(leg_length / G)
    return SpeedData(SPEEDS, v, T, tuple(dataset_cycle("schwartz2008", n) for n in SPEEDS), float(leg_length))


def _harmonics(data: SpeedData) -> int:
    return max(choose_harmonics(c, None)[0] for c in data.cycles)


def _fit(data: SpeedData, use, H: int, D: int, v_lo: float, v_hi: float):
    """Least-squares coefficients (2, 2H+1, D+1) on the classes ``use`` with the speed map of [v_lo, v_hi]."""
    a = 2.0 / (v_hi - v_lo)
    b = -(v_hi + v_lo) / (v_hi - v_lo)
    rows, ys = [], []
    for i in use:
        c = data.cycles[i]
        F = fourier_basis(c.percent / 100.0, H)
        u = a * data.speeds[i] + b
        rows.append(np.kron(F, u ** np.arange(D + 1)[None, :]))
        ys.append(c.theta)
    A, y = np.vstack(rows), np.vstack(ys)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)  # (nf*nd, 2)
    return coef.T.reshape(2, 2 * H + 1, D + 1), (a, b)


def _fit_period(speeds, periods):
    p1, p0 = np.polyfit(np.log(speeds), np.log(periods), 1)
    return float(p0), float(p1)


def _model(data: SpeedData, use, H: int, D: int) -> GaitModel:
    v_lo, v_hi = float(data.speeds.min()), float(data.speeds.max())
    coef, smap = _fit(data, use, H, D, v_lo, v_hi)
    use = list(use)
    period = _fit_period(data.speeds[use], data.periods[use])
    names = tuple((data.names[i], float(data.speeds[i])) for i in range(len(data.names)))
    return GaitModel(coef, smap, (v_lo, v_hi), period, names, 0.0, data.leg_length,
                     f"Schwartz 2008 speed classes {', '.join(data.names[i] for i in use)} (H = {H}, D = {D})")


def _errors(model: GaitModel, data: SpeedData, i: int):
    """RMS and max |error| [deg] of thigh (theta1) and knee (theta1 - theta2) at class i, and the
    period's relative error."""
    c = data.cycles[i]
    q = _evaluate_many(model.pack(), c.percent / 100.0, np.full(len(c.percent), data.speeds[i]))[:, 0:2]
    e = np.column_stack([q[:, 0] - c.theta[:, 0], (q[:, 0] - q[:, 1]) - (c.theta[:, 0] - c.theta[:, 1])]) / DEG
    T = gait_period_kernel(model.pack(), 0, data.speeds[i])[0]
    return np.sqrt(np.mean(e**2, axis=0)), np.max(np.abs(e), axis=0), T / data.periods[i] - 1.0


def leave_one_speed_out(order: int, data: SpeedData | None = None, harmonics: int | None = None) -> np.ndarray:
    """(5, 3): per class, the thigh and knee RMS error [deg] and the period's relative error of the model
    of ``order`` fitted on the other four classes, predicting this one (the speed map stays the
    five classes' range, so a held-out end class is extrapolated, not clamped)."""
    data = data or schwartz_data()
    H = harmonics or _harmonics(data)
    n = len(data.names)
    if not (isinstance(order, int) and 0 <= order <= n - 2):
        raise ConfigError(f"order = {order!r} cannot be fitted on {n - 1} speeds; use 0 .. {n - 2}")
    out = np.empty((n, 3))
    for i in range(n):
        m = _model(data, [j for j in range(n) if j != i], H, order)  # its range: all five classes'
        rms, _, dT = _errors(m, data, i)
        out[i] = rms[0], rms[1], dT
    return out


def select_order(data: SpeedData | None = None, harmonics: int | None = None) -> int:
    """The speed order in 0 .. MAX_ORDER with the smallest leave-one-speed-out RMS error, averaged over
    the classes and both angles."""
    data = data or schwartz_data()
    scores = [float(np.mean(leave_one_speed_out(d, data, harmonics)[:, :2])) for d in range(MAX_ORDER + 1)]
    return int(np.argmin(scores))


@lru_cache(maxsize=None)
def fit_gait_model(order: int | None = None, harmonics: int | None = None, leg_length: float = LEG_LENGTH,
                   classes: tuple | None = None) -> GaitModel:
    """The speed-continuous model of the Schwartz 2008 classes (speed in m/s for ``leg_length``).
    ``order`` (speed polynomial degree) defaults to :func:`select_order`'s; ``harmonics`` to the
    fewest within 0.5 deg at every class; ``classes`` (names) to all five. The speed range is the
    five classes' whichever are fitted, so a model fitted without an end class extrapolates to it:
    this is how a walker the model has not seen is simulated (``leave_one_speed_out``)."""
    data = schwartz_data(leg_length)
    if harmonics is not None and not (isinstance(harmonics, int) and not isinstance(harmonics, bool) and 1 <= harmonics <= 20):
        raise ConfigError(f"harmonics = {harmonics!r} is not an integer in 1 .. 20; give the number of Fourier harmonics")
    H = harmonics or _harmonics(data)
    if classes is None:
        use = list(range(len(data.names)))
    else:
        bad = [c for c in classes if c not in data.names]
        if bad or not classes:
            raise ConfigError(f"classes = {classes!r} names no speed class or an unknown one ({bad[0] if bad else 'empty'!r}); "
                              f"use some of {', '.join(data.names)}")
        use = sorted({data.names.index(c) for c in classes})
    n = len(use)
    if order is None:
        order = select_order(data, H) if n == len(data.names) else min(select_order(data, H), n - 1)
    if not (isinstance(order, int) and not isinstance(order, bool) and 0 <= order <= n - 1):
        raise ConfigError(f"order = {order!r} is not a speed polynomial degree the {n} speeds can fit; use 0 .. {n - 1}")
    return _model(data, use, H, order)


def fit_table(model: GaitModel | None = None) -> list:
    """Per class (dicts): name, speed [m/s], dimensionless speed, data and model period [s], in-sample
    thigh/knee RMS and max error [deg], and the leave-one-speed-out thigh/knee RMS [deg] and period
    error [%] at the model's order."""
    model = model or fit_gait_model()
    data = schwartz_data(model.leg_length)
    loso = leave_one_speed_out(model.order, data, model.harmonics) if model.order <= len(data.names) - 2 else None
    rows = []
    for i, name in enumerate(data.names):
        rms, mx, dT = _errors(model, data, i)
        rows.append({
            "speed": name, "v_m_s": float(data.speeds[i]), "v_dimensionless": float(data.speeds[i] / math.sqrt(G * data.leg_length)),
            "period_data_s": float(data.periods[i]), "period_model_s": float(data.periods[i] * (1 + dT)),
            "fit_rms_thigh_deg": float(rms[0]), "fit_rms_knee_deg": float(rms[1]),
            "fit_max_thigh_deg": float(mx[0]), "fit_max_knee_deg": float(mx[1]),
            "loso_rms_thigh_deg": None if loso is None else float(loso[i, 0]),
            "loso_rms_knee_deg": None if loso is None else float(loso[i, 1]),
            "loso_period_pct": None if loso is None else float(100 * loso[i, 2]),
        })
    return rows


__all__ = ["GaitModel", "GaitSample", "SpeedData", "fit_gait_model", "fit_table", "fourier_basis", "gait_model_kernel",
           "gait_period_kernel", "leave_one_speed_out", "schwartz_data", "select_order"]

"""What the controller sees: ``y = measure(t, x)``, never the true state.

The sensor model (``[sensors]`` in a scenario file) gives, per joint and at every control sample:

* position: ``q + sigma_q n`` (Gaussian noise, rad), then encoder quantization to
  ``2 pi / encoder_counts`` (rounding to the nearest count) when ``encoder_counts`` is set;
* velocity: ``"true"`` (the plant's), ``"measured"`` (``qd + sigma_v n``), or
  ``"differentiated"``: the backward difference of the measured position over the control period,
  through a first-order low-pass filter with cut-off ``velocity_cutoff_hz``, discretised exactly
  (``a = 1 - exp(-2 pi f_c T)``, ``v <- v + a (raw - v)``; ``a`` is computed once per run by
  :meth:`Sensors.engine_pack`). At the first sample the filter holds
  the true initial velocity; the first difference is the one between the first two samples.

Randomness: the kernel draws standard normals from the run's random stream ``rng``
(:mod:`kneelab.engine.rng`: SFC64 and the ziggurat method), which the engine seeds once per run
from ``seed32(seed)`` (``docs/architecture.md``, "Seeds"). Per control sample it draws, in this
order, position noise for joints 1 and 2 (only if ``position_noise`` is not zero) and velocity
noise for joints 1 and 2 (only with ``velocity = "measured"`` and a non-zero ``velocity_noise``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..engine.rng import standard_normal, stream
from ..schema import Choice, Component, Integer, Vector, param, register

VELOCITY_MODES = ("true", "measured", "differentiated")


@njit(cache=True, error_model="numpy", inline="always")
def _sense(p, s, rng, t, x, Tc, pos_noise, encoder, mode, vel_noise):
    """The sensor model, once: ``sensor_kernel`` reads its four switches off ``p``; the engine's
    copies (:meth:`Sensors.engine_kernel`) have them as constants, so that its loop carries no
    branch on a setting that cannot change during a run."""
    # p = position_noise(2), encoder_counts, velocity mode, velocity_noise(2), velocity_cutoff_hz(2),
    #     then the filter's a1, a2 (Sensors.engine_pack(Tc)): the engine's sensor vector
    # s = previous measured position (2), filtered velocity (2), started flag
    # rng = the run's random stream (kneelab.engine.rng), advanced by each draw
    y1 = x[0]
    y2 = x[1]
    if pos_noise:
        y1 += p[0] * standard_normal(rng)
        y2 += p[1] * standard_normal(rng)
    if encoder:
        dq = 2.0 * math.pi / p[2]
        y1 = dq * math.floor(y1 / dq + 0.5)
        y2 = dq * math.floor(y2 / dq + 0.5)
    if mode == 0.0:
        v1 = x[2]
        v2 = x[3]
    elif mode == 1.0:
        v1 = x[2]
        v2 = x[3]
        if vel_noise:
            v1 += p[4] * standard_normal(rng)
            v2 += p[5] * standard_normal(rng)
    else:
        if s[4] != 0.0:
            # the filter's a = 1 - exp(-2 pi f_c T) per joint: the last two floats of p
            # (Sensors.engine_pack computes them once, exactly as written here)
            n = p.shape[0]
            a1 = p[n - 2]
            a2 = p[n - 1]
            s[2] += a1 * ((y1 - s[0]) / Tc - s[2])
            s[3] += a2 * ((y2 - s[1]) / Tc - s[3])
        v1 = s[2]
        v2 = s[3]
    s[4] = 1.0
    s[0] = y1
    s[1] = y2
    return y1, y2, v1, v2


@njit(cache=True, error_model="numpy", inline="always")
def switches(p):
    """The four switches of the packed vector ``p``: position noise on, encoder on, the velocity
    mode (0.0 true, 1.0 measured, 2.0 differentiated), velocity noise on (only in mode 1, the one
    that draws it). Read here once, by sensor_kernel and by Sensors."""
    mode = p[3]
    return p[0] != 0.0 or p[1] != 0.0, p[2] > 0.0, mode, mode == 1.0 and (p[4] != 0.0 or p[5] != 0.0)


@njit(cache=True, error_model="numpy")
def sensor_kernel(p, s, rng, t, x, Tc):
    a, b, m, c = switches(p)
    return _sense(p, s, rng, t, x, Tc, a, b, m, c)


_SPECIALISED: dict = {}


def specialised_kernel(encoder: bool, mode: float):
    """sensor_kernel for a model that draws nothing (no position noise, no velocity noise), with its
    encoder switch and velocity mode fixed (the same numbers for a vector with these settings): one
    numba function per combination, named after it (``sensor_kernel_quiet_<e><m>``), so that each
    is a distinct engine (``engine.codegen.kernel_key``). The velocity mode "measured" without noise
    is the true velocity (mode 0)."""
    key = (bool(encoder), 0.0 if float(mode) == 1.0 else float(mode))
    fn = _SPECIALISED.get(key)
    if fn is None:
        b, m = key

        def kernel(p, s, rng, t, x, Tc):
            return _sense(p, s, rng, t, x, Tc, False, b, m, False)

        kernel.__name__ = kernel.__qualname__ = f"sensor_kernel_quiet_{int(b)}{int(m)}"
        fn = _SPECIALISED[key] = njit(error_model="numpy")(kernel)
    return fn


#: sensor_kernel for perfect sensors (no noise, no encoder, the true velocity): y = x
perfect_kernel = specialised_kernel(False, 0.0)


@dataclass(frozen=True, eq=False)
class Sensors(Component):
    """The sensor model; the defaults are perfect sensors (y = x)."""

    position_noise: np.ndarray = param(0.0, Vector(unit="rad", nonnegative=True), "standard deviation of the position noise")
    encoder_counts: int | None = param(None, Integer(low=1, high=2**40, optional=True), "encoder counts per revolution (absent: no quantization)")
    velocity: str = param("true", Choice(options=VELOCITY_MODES), '"true", "measured" (with velocity_noise) or "differentiated" (with velocity_cutoff_hz)')
    velocity_noise: np.ndarray = param(0.0, Vector(unit="rad/s", nonnegative=True), "standard deviation of the measured velocity's noise")
    velocity_cutoff_hz: np.ndarray = param(50.0, Vector(unit="Hz", positive=True), "cut-off of the differentiated velocity's filter")

    kernel = sensor_kernel
    state_names = ("y_prev1", "y_prev2", "v_filt1", "v_filt2", "started")

    @property
    def perfect(self) -> bool:
        """True when y = x exactly: no position noise, no encoder, the true velocity (or the measured
        one without noise), read off the packed vector as sensor_kernel reads it."""
        pos, enc, mode, vel = switches(self.pack())
        return not pos and not enc and not vel and mode != 2.0  # "measured" without noise is the true velocity

    def engine_pack(self, period: float) -> np.ndarray:
        """The vector the engine hands sensor_kernel: :meth:`pack`, then the velocity filter's
        ``a_j = 1 - exp(-2 pi f_c,j T)`` for the control period ``T``, computed once here (in
        float64, in the order the kernel used to compute it every sample: the same bits)."""
        p = self.pack()
        T = float(period)
        extra = [1.0 - math.exp(-2.0 * math.pi * float(p[6 + j]) * T) for j in range(2)]
        return np.concatenate([p, np.array(extra, dtype=np.float64)])

    def engine_kernel(self):
        """The kernel the engine runs: the class's if it has its own; for sensor_kernel: for a model
        that draws random numbers, sensor_kernel itself (its switches read off the packed vector);
        for one that draws none, sensor_kernel with its encoder switch and velocity mode fixed
        (:func:`specialised_kernel`; perfect_kernel for perfect sensors). The same numbers either
        way (tested). Why only these: a loop that may draw costs about 30 % of a 10 s paper run more
        than one that cannot, and a run-time velocity mode as much, while fixing the switches of a
        model that draws buys 1.5-3 % (``benchmarks/bench_sensors.py``), too little for the engines
        that each combination would add (each compiled once per component combination)."""
        k = type(self).kernel
        if k is not sensor_kernel:
            return k
        pos, enc, mode, vel = switches(self.pack())
        if pos or vel:
            return sensor_kernel
        return specialised_kernel(enc, mode)

    @property
    def random(self) -> bool:
        """True when the model draws random numbers."""
        pos, _, _, vel = switches(self.pack())
        return bool(pos or vel)

    def initial_state(self, x0=None) -> np.ndarray:
        x0 = np.zeros(4) if x0 is None else np.asarray(x0, dtype=float)
        return np.array([x0[0], x0[1], x0[2], x0[3], 0.0], dtype=float)

    def measure(self, t, x, state, period, rng=None):
        """One sample from Python: ``(y (4,), next_state)``; the same kernel the engine runs.
        ``rng``: the random stream to draw from (``kneelab.engine.rng.stream(seed)``, advanced in
        place); without it, a new stream seeded with 0."""
        s = np.array(state, dtype=float)
        if rng is None:
            rng = stream(0)
        y = type(self).kernel(self.engine_pack(period), s, rng, float(t), tuple(float(v) for v in x), float(period))
        return np.array(y), s


register("sensors", "sensors")(Sensors)  # the built-in model: [sensors] without a type (a user's: type = "...")

__all__ = ["Sensors", "VELOCITY_MODES", "perfect_kernel", "sensor_kernel", "specialised_kernel", "switches"]

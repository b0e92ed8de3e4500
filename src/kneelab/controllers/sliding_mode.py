"""Sliding-mode control with a boundary layer, and backstepping sliding-mode control with a
nonlinear disturbance observer (the related work's Khamar 2018, Yousefi 2017).

``"sliding-mode"``: s = e_dot + lambda e (e = q - q_d),
    tau = M^(q) (qdd_d - lambda e_dot) + C^ qd + G^ - k sat(s / phi)
so that M s_dot = -k sat(s/phi) - F (exact model). Outside the layer |s| > phi, s reaches it if
k_i exceeds the bound of |F_i| (plus the model error): **k is the disturbance bound you design
for**. Inside, the law is linear, s -> -F phi / k, so a constant load leaves e = -F phi/(k lambda).
``switching = "sign"`` is the textbook discontinuous law; sampled, it chatters at the sampling
rate (the tests measure it), which is why the boundary layer is the default.
Defaults: lambda = 10 1/s, k = [10, 5] N m (about 8x / 8x the paper's fitted load), phi = 0.5 rad/s.

``"backstepping-sliding-mode"``: the backstepping law (gains c1..c4 as BC) with a sliding-mode term
on e2 and a disturbance observer's estimate F^:
    tau = M^ v + C^ qd + G^ + F^ - k sat(e2 / phi)
The nonlinear disturbance observer (Chen et al. 2000) estimates F = tau - M qdd - n without
measuring qdd: z = F^ + L M^(q) qd with z_dot = L (tau - n^ + M^_dot qd - F^), so that
F~_dot = -L F~ for a constant load. It is discretised by forward Euler at the control period with
the applied (saturated) torque; stable for L T < 2. Knee-only: the same for joint 2 with the
thigh's acceleration known (z_2 = F^_2 + L_2 M^22 qd_2). State: z1, z2, Fhat1, Fhat2 and a
start flag (z is set so that F^ = initial_estimate at the first sample). F^ = z - L M^(q) qd is a
function of the current measurement, so the estimate used at sample k is not part of the state
that enters it: the ``Fhat1, Fhat2`` columns hold the estimate of the *previous* sample
(``initial_estimate`` at t = 0), one sample behind ABC's, whose F^ is its state.
Defaults: c as BC (9, 9, 9, 9), k = [2, 1] N m, phi = 0.5 rad/s, observer_gain L = 50 1/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model._kernels import terms
from ..schema import Choice, Vector, param, register
from .backstepping import GAINS, bs_core
from .base import Controller
from ..layout import P_KNEE


@njit(cache=True, error_model="numpy", inline="always")
def sat(v):
    return min(max(v, -1.0), 1.0)


@register("controller", "sliding-mode")
@dataclass(frozen=True, eq=False)
class SlidingMode(Controller):
    """Sliding-mode control with a boundary layer (see the module docstring)."""

    lam: np.ndarray = param(10.0, Vector(unit="1/s", positive=True), "slope lambda of the surface s = e_dot + lambda e")
    k: np.ndarray = param((10.0, 5.0), Vector(unit="N m", nonnegative=True), "switching gain: the bound of |F| it rejects")
    phi: np.ndarray = param(0.5, Vector(unit="rad/s", positive=True), "boundary-layer width on s")
    switching: str = param("saturation", Choice(options=("saturation", "sign")), '"saturation" (boundary layer) or "sign"')


_S = SlidingMode.layout()
_SL, _SK, _SP, _SW = (_S[k].start for k in ("lam", "k", "phi", "switching"))


@njit(cache=True, error_model="numpy")
def sliding_mode_kernel(p, s, t, y, r, Tc, lim):
    ed1 = y[2] - r[2]
    ed2 = y[3] - r[3]
    s1 = ed1 + p[_SL] * (y[0] - r[0])
    s2 = ed2 + p[_SL + 1] * (y[1] - r[1])
    if p[_SW] == 0.0:
        # s / phi as s times 1 / phi: the reciprocal is loop-invariant, so the compiled loop computes
        # it once per run, where a division would sit on every sample's critical path (2 % of a run;
        # the same bits for a power-of-two phi such as the default, within 1 ulp otherwise)
        k1 = p[_SK] * sat(s1 * (1.0 / p[_SP]))
        k2 = p[_SK + 1] * sat(s2 * (1.0 / p[_SP + 1]))
    else:
        k1 = p[_SK] * math.copysign(1.0, s1) if s1 != 0.0 else 0.0
        k2 = p[_SK + 1] * math.copysign(1.0, s2) if s2 != 0.0 else 0.0
    v1 = r[4] - p[_SL] * ed1
    v2 = r[5] - p[_SL + 1] * ed2
    M11, M12, M22, n1, n2 = terms(p, y[0], y[1], y[2], y[3])
    if p[P_KNEE] != 0.0:
        return 0.0, M22 * v2 + M12 * r[4] + n2 - k2, 0.0, 0.0
    return M11 * v1 + M12 * v2 + n1 - k1, M12 * v1 + M22 * v2 + n2 - k2, 0.0, 0.0


SlidingMode.kernel = sliding_mode_kernel


@register("controller", "backstepping-sliding-mode")
@dataclass(frozen=True, eq=False)
class BacksteppingSlidingMode(Controller):
    """Backstepping sliding-mode control with a nonlinear disturbance observer."""

    gains: np.ndarray = param((9.0, 9.0, 9.0, 9.0), GAINS, "[c1, c2, c3, c4] as for backstepping")
    k: np.ndarray = param((2.0, 1.0), Vector(unit="N m", nonnegative=True), "sliding-mode gain on e2")
    phi: np.ndarray = param(0.5, Vector(unit="rad/s", positive=True), "boundary-layer width on e2")
    observer_gain: np.ndarray = param(50.0, Vector(unit="1/s", nonnegative=True), "observer gain L (stable for L * control_period < 2)")
    initial_estimate: np.ndarray = param(0.0, Vector(unit="N m"), "F^ at the first sample")

    state_names = ("z1", "z2", "Fhat1", "Fhat2", "started")

    def initial_state(self):
        return np.array([0.0, 0.0, self.initial_estimate[0], self.initial_estimate[1], 0.0])


_M = BacksteppingSlidingMode.layout()
_MG, _MK, _MP, _ML, _MF0 = (_M[k].start for k in ("gains", "k", "phi", "observer_gain", "initial_estimate"))


@njit(cache=True, error_model="numpy")
def backstepping_sliding_mode_kernel(p, s, t, y, r, Tc, lim):
    e21, e22, t1, t2, b12, b21, M11, M12, M22 = bs_core(p, _MG, False, y, r)
    L1 = p[_ML]
    L2 = p[_ML + 1]
    knee = p[P_KNEE] != 0.0
    # generalised momentum-like term L M^ qd (knee-only: joint 2's own part)
    if knee:
        m1 = 0.0
        m2 = L2 * M22 * y[3]
    else:
        m1 = L1 * (M11 * y[2] + M12 * y[3])
        m2 = L2 * (M12 * y[2] + M22 * y[3])
    if s[4] == 0.0:  # first sample: start the observer at F^ = initial_estimate
        s[0] = p[_MF0] + m1
        s[1] = p[_MF0 + 1] + m2
        s[4] = 1.0
    F1 = s[0] - m1
    F2 = s[1] - m2
    if knee:
        F1 = 0.0
    t1 = t1 + F1 - p[_MK] * sat(e21 * (1.0 / p[_MP]))  # e2 / phi: see sliding_mode_kernel
    t2 = t2 + F2 - p[_MK + 1] * sat(e22 * (1.0 / p[_MP + 1]))
    u1 = min(max(t1, -lim), lim)
    u2 = min(max(t2, -lim), lim)
    M11_, M12_, M22_, n1, n2 = terms(p, y[0], y[1], y[2], y[3])
    if knee:
        s[1] += Tc * L2 * (u2 - M12 * r[4] - n2 - F2)
    else:
        h = p[1] * p[4] * p[7] * math.sin(y[0] - y[1])
        md = -h * (y[2] - y[3])  # M^_dot = [[0, md], [md, 0]]
        s[0] += Tc * L1 * (u1 - n1 + md * y[3] - F1)
        s[1] += Tc * L2 * (u2 - n2 + md * y[2] - F2)
    s[2] = F1
    s[3] = F2
    if knee:
        t1 = 0.0
    return t1, t2, 0.0, 0.0


BacksteppingSlidingMode.kernel = backstepping_sliding_mode_kernel

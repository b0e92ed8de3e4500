"""Backstepping (BC) and Adaptive Backstepping (ABC), derived in ``docs/derivation.md``.

With e1 = q - q_d, alpha = qd_d - K1 e1, e2 = qd - alpha, alpha_dot = qdd_d - K1 (qd - qd_d) and
the *nominal* model M^, C^, G^ (the scenario's ``[model]``):

* ``form="vector"``:   tau = M^(q) v + C^ qd + G^ (+ F^),   v = alpha_dot - e1 - K2 e2
* ``form="per-link"``: the paper's eqs. (30)/(42), (64)/(88): each link uses its own diagonal
  inertia and the *other link's actual acceleration*, tau_i = M^_ii v_i + M^_ij qdd_j + (C^ qd + G^)_i
  (+ F^_i). That is an algebraic loop; the engine solves it exactly with the plant at each sample.
* knee-only (``[model] actuated = "knee"``, both forms): the thigh's acceleration is the
  reference's, so tau_2 = M^22 v_2 + M^21 qdd_d1 + n^_2 (+ F^_2): no loop.

K1 = diag(c1, c3), K2 = diag(c2, c4) (Table II's order: link 1 -> c1, c2; link 2 -> c3, c4).

Adaptive laws for the disturbance estimate F^ (the controller's state), from
V = 1/2|e1|^2 + 1/2|e2|^2 + 1/2 F~' Gamma^-1 F~ with F~ = F - F^:

* ``"lyapunov"`` (default): dF^/dt = -Gamma M^(q)^-1 e2 (vector form) or
  dF^_i/dt = -gamma_i e2_i / M^_ii (per-link form and knee-only). Then dV/dt = -e1'K1e1 - e2'K2e2
  for constant F.
* ``"paper"``: the paper's eqs. (66)/(90) with the sign corrected, dF^/dt = -Gamma e2.
* ``"paper-printed"``: eqs. (66)/(90) as printed, dF^/dt = +Gamma e2. It diverges; it is here
  only to show that (see the tests).

F^ is updated once per control sample by forward Euler: F^_{k+1} = F^_k + T_c dF^/dt(t_k); the
torque at t_k uses F^_k. The default gamma = [50, 50] sits well inside the sampled loop's
stability limit at 1 kHz with the Lyapunov law (about 125 on the paper's scenario).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model._kernels import terms
from ..schema import Choice, Vector, param, register
from .base import Controller
from ..layout import P_KNEE

FORMS = ("vector", "per-link")
ADAPTIVE_LAWS = ("lyapunov", "paper", "paper-printed")
GAINS = Vector(n=4, broadcast=False, positive=True, unit="1/s", names="c1, c2, c3, c4")


@njit(cache=True, error_model="numpy", inline="always")
def bs_core(p, g, per_link, y, r):
    """Backstepping signals from the gains at p[g:g+4]: e2 (2), and the torque tau0 (2) with the
    per-link acceleration gains (b12, b21); also M11, M12, M22 of the nominal model."""
    c1 = p[g]
    c2 = p[g + 1]
    c3 = p[g + 2]
    c4 = p[g + 3]
    e11 = y[0] - r[0]
    e12 = y[1] - r[1]
    ed1 = y[2] - r[2]
    ed2 = y[3] - r[3]
    e21 = ed1 + c1 * e11
    e22 = ed2 + c3 * e12
    w1 = r[4] - c1 * ed1 - e11 - c2 * e21  # alpha_dot - e1 - K2 e2
    w2 = r[5] - c3 * ed2 - e12 - c4 * e22
    M11, M12, M22, n1, n2 = terms(p, y[0], y[1], y[2], y[3])
    if p[P_KNEE] != 0.0:  # knee-only: the thigh's acceleration is the reference's
        return e21, e22, 0.0, M22 * w2 + M12 * r[4] + n2, 0.0, 0.0, M11, M12, M22
    if per_link:
        return e21, e22, M11 * w1 + n1, M22 * w2 + n2, M12, M12, M11, M12, M22
    return e21, e22, M11 * w1 + M12 * w2 + n1, M12 * w1 + M22 * w2 + n2, 0.0, 0.0, M11, M12, M22


@register("controller", "backstepping")
@dataclass(frozen=True, eq=False)
class Backstepping(Controller):
    """Backstepping controller (the paper's BC, Section III); stateless."""

    positional_keys = ("gains",)  #: Backstepping((9, 9, 9, 9)); every other key by name

    gains: np.ndarray = param((9.0, 9.0, 9.0, 9.0), GAINS, "[c1, c2, c3, c4] in Table II's order (default: Table II, BC)")
    form: str = param("vector", Choice(options=FORMS), '"vector" or "per-link" (the paper\'s eqs. 30/42; its loop is solved exactly)')

    @property
    def needs_plant_acceleration(self):
        return self.form == "per-link" and (self.model is None or self.model.actuated == "both")

    def lyapunov(self, x, ref) -> float:
        """V = 1/2 |e1|^2 + 1/2 |e2|^2."""
        K1 = np.array([self.gains[0], self.gains[2]])
        x = np.asarray(x, dtype=float)
        e1 = x[:2] - ref.q
        e2 = x[2:] - ref.qd + K1 * e1
        return 0.5 * float(e1 @ e1 + e2 @ e2)


_B = Backstepping.layout()
_BG, _BF = _B["gains"].start, _B["form"].start


@njit(cache=True, error_model="numpy")
def backstepping_kernel(p, s, t, y, r, Tc, lim):
    e21, e22, t1, t2, b12, b21, M11, M12, M22 = bs_core(p, _BG, p[_BF] == 1.0, y, r)
    return t1, t2, b12, b21


Backstepping.kernel = backstepping_kernel


@register("controller", "adaptive-backstepping")
@dataclass(frozen=True, eq=False)
class AdaptiveBackstepping(Controller):
    """Adaptive Backstepping (the paper's ABC, Section IV). State: the estimate F^ (2,) [N m]."""

    gains: np.ndarray = param((11.0, 12.0, 15.0, 20.0), GAINS, "[c1, c2, c3, c4] (default: Table II, ABC)")
    gamma: np.ndarray = param(50.0, Vector(nonnegative=True), "adaptation gains per link")
    adaptive_law: str = param("lyapunov", Choice(options=ADAPTIVE_LAWS), "the update law of F^ (see docs/derivation.md)")
    form: str = param("vector", Choice(options=FORMS), '"vector" or "per-link"')
    initial_estimate: np.ndarray = param(0.0, Vector(unit="N m"), "F^(0)")

    state_names = ("Fhat1", "Fhat2")
    positional_keys = ("gains",)  #: AdaptiveBackstepping((11, 12, 15, 20), gamma=...); every other key by name

    needs_plant_acceleration = Backstepping.needs_plant_acceleration

    def initial_state(self):
        return np.array(self.initial_estimate, dtype=float)

    def lyapunov(self, x, ref, Fhat, F) -> float:
        """V = 1/2|e1|^2 + 1/2|e2|^2 + 1/2 F~' Gamma^-1 F~ (needs the true constant F)."""
        K1 = np.array([self.gains[0], self.gains[2]])
        x = np.asarray(x, dtype=float)
        e1 = x[:2] - ref.q
        e2 = x[2:] - ref.qd + K1 * e1
        Ft = np.asarray(F) - np.asarray(Fhat)
        return 0.5 * float(e1 @ e1 + e2 @ e2 + np.sum(Ft * Ft / self.gamma))


_A = AdaptiveBackstepping.layout()
_AG, _AGM, _AL, _AF = _A["gains"].start, _A["gamma"].start, _A["adaptive_law"].start, _A["form"].start


@njit(cache=True, error_model="numpy")
def adaptive_backstepping_kernel(p, s, t, y, r, Tc, lim):
    per_link = p[_AF] == 1.0
    e21, e22, t1, t2, b12, b21, M11, M12, M22 = bs_core(p, _AG, per_link, y, r)
    g1 = p[_AGM]
    g2 = p[_AGM + 1]
    law = p[_AL]
    knee = p[P_KNEE] != 0.0
    if law == 0.0:
        if per_link or knee:
            d1 = -g1 * e21 / M11
            d2 = -g2 * e22 / M22
        else:
            det = M11 * M22 - M12 * M12
            d1 = -g1 * (M22 * e21 - M12 * e22) / det
            d2 = -g2 * (M11 * e22 - M12 * e21) / det
    elif law == 1.0:
        d1 = -g1 * e21
        d2 = -g2 * e22
    else:
        d1 = g1 * e21
        d2 = g2 * e22
    F1 = s[0]
    F2 = s[1]
    if knee:
        d1 = 0.0
    s[0] = F1 + Tc * d1
    s[1] = F2 + Tc * d2
    return t1 + F1, t2 + F2, b12, b21


AdaptiveBackstepping.kernel = adaptive_backstepping_kernel

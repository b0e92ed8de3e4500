"""Backstepping (BC) and Adaptive Backstepping (ABC), derived in ``docs/derivation.md``.

With e1 = q - q_d, alpha = qd_d - K1 e1, e2 = qd - alpha, alpha_dot = qdd_d - K1 (qd - qd_d) and
the *nominal* model M^, C^, G^ (the plant's unless given):

* ``form="vector"``:   tau = M^(q) v + C^ qd + G^ (+ F^),   v = alpha_dot - e1 - K2 e2
* ``form="per-link"``: the paper's eqs. (30)/(42), (64)/(88): each link uses its own diagonal
  inertia and the *other link's actual acceleration*, tau_i = M^_ii v_i + M^_ij qdd_j + (C^ qd + G^)_i
  (+ F^_i). That is an algebraic loop; the engine solves it exactly with the plant at each sample.

K1 = diag(c1, c3), K2 = diag(c2, c4) (Table II's order: link 1 -> c1, c2; link 2 -> c3, c4).

Adaptive laws for the disturbance estimate F^ (the controller's state), from
V = 1/2|e1|^2 + 1/2|e2|^2 + 1/2 F~' Gamma^-1 F~ with F~ = F - F^:

* ``"lyapunov"`` (default): dF^/dt = -Gamma M^(q)^-1 e2 (vector form) or
  dF^_i/dt = -gamma_i e2_i / M^_ii (per-link form). Then dV/dt = -e1'K1e1 - e2'K2e2 for constant F.
* ``"paper"``: the paper's eqs. (66)/(90) with the sign corrected, dF^/dt = -Gamma e2.
* ``"paper-printed"``: eqs. (66)/(90) as printed, dF^/dt = +Gamma e2. It diverges; it is here
  only to show that (see the tests).

F^ is updated once per control sample by forward Euler: F^_{k+1} = F^_k + T_c dF^/dt(t_k); the
torque at t_k uses F^_k.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import choice, vec2
from ..errors import ConfigError
from ..model import TwoLinkLeg
from .base import ControlOutput, gains4

FORMS = ("vector", "per-link")
ADAPTIVE_LAWS = ("lyapunov", "paper", "paper-printed")
KIND_NONE, KIND_BC, KIND_ABC = 0, 1, 2


def compiled_spec(kind, form, law, gains, gamma, model, state0):
    """The integer codes and vectors the compiled engine reads (see engine/_compiled.py)."""
    nominal = model.packed() if model is not None else np.zeros(10)
    codes = np.array([kind, FORMS.index(form), ADAPTIVE_LAWS.index(law)], dtype=np.int64)
    return codes, np.asarray(gains, dtype=float), np.asarray(gamma, dtype=float), nominal, np.asarray(state0, dtype=float)


def _errors(gains, x, ref):
    """e1 = q - q_d, its rate, and e2 = qd - alpha = e1dot + K1 e1."""
    x = np.asarray(x, dtype=float)
    K1 = np.array([gains[0], gains[2]])
    e1 = x[:2] - ref.q
    e1dot = x[2:] - ref.qd
    return e1, e1dot, e1dot + K1 * e1


def _signals(model: TwoLinkLeg, gains, x, ref):
    e1, e1dot, e2 = _errors(gains, x, ref)
    K1 = np.array([gains[0], gains[2]])
    K2 = np.array([gains[1], gains[3]])
    v = ref.qdd - K1 * e1dot - e1 - K2 * e2  # alpha_dot - e1 - K2 e2
    M = model.mass_matrix(x[:2])
    n = model.bias(x[:2], x[2:])
    return e1, e2, v, M, n


def _torque(form, M, v, n):
    if form == "vector":
        return M @ v + n, None
    tau = np.diag(M) * v + n
    B = np.array([[0.0, M[0, 1]], [M[1, 0], 0.0]])
    return tau, B


@dataclass(frozen=True, eq=False)
class Backstepping:
    """Backstepping controller (the paper's BC, Section III); stateless.

    ``model`` is the controller's nominal model; ``None`` means "the plant's" and is filled in
    when a scenario is built (:meth:`bind`).
    """

    gains: np.ndarray = field(default_factory=lambda: gains4([9, 9, 9, 9]))  #: [c1, c2, c3, c4] [1/s]
    form: str = "vector"
    model: TwoLinkLeg | None = None

    name = "backstepping"

    def __post_init__(self):
        object.__setattr__(self, "gains", gains4(self.gains))
        choice(self.form, "controller.form", FORMS)

    def bind(self, plant: TwoLinkLeg) -> "Backstepping":
        return self if self.model is not None else Backstepping(self.gains, self.form, plant)

    def initial_state(self):
        return np.zeros(0)

    def step(self, t, x, ref, state, period):
        e1, e2, v, M, n = _signals(self._model(), self.gains, x, ref)
        tau, B = _torque(self.form, M, v, n)
        return ControlOutput(tau, state, B)

    def lyapunov(self, x, ref) -> float:
        """V = 1/2 |e1|^2 + 1/2 |e2|^2."""
        e1, _, e2 = _errors(self.gains, x, ref)
        return 0.5 * float(e1 @ e1 + e2 @ e2)

    def _model(self):
        if self.model is None:
            raise ConfigError("this controller has no model yet: pass model=TwoLinkLeg(...) or use it in a Scenario")
        return self.model

    def compiled_spec(self):
        return compiled_spec(KIND_BC, self.form, "lyapunov", self.gains, np.zeros(2), self._model(), np.zeros(2))


@dataclass(frozen=True, eq=False)
class AdaptiveBackstepping:
    """Adaptive Backstepping (the paper's ABC, Section IV). State: the estimate F^ (2,) [N m]."""

    gains: np.ndarray = field(default_factory=lambda: gains4([11, 12, 15, 20]))  #: [c1..c4] [1/s]
    gamma: np.ndarray = field(default_factory=lambda: vec2(800.0, "gamma"))  #: adaptation gains
    adaptive_law: str = "lyapunov"
    form: str = "vector"
    model: TwoLinkLeg | None = None
    initial_estimate: np.ndarray = field(default_factory=lambda: vec2(0.0, "initial_estimate"))  #: [N m]

    name = "adaptive-backstepping"

    def __post_init__(self):
        object.__setattr__(self, "gains", gains4(self.gains))
        object.__setattr__(self, "gamma", vec2(self.gamma, "controller.gamma", nonnegative=True))
        object.__setattr__(self, "initial_estimate", vec2(self.initial_estimate, "controller.initial_estimate"))
        choice(self.adaptive_law, "controller.adaptive_law", ADAPTIVE_LAWS)
        choice(self.form, "controller.form", FORMS)

    def bind(self, plant):
        if self.model is not None:
            return self
        return AdaptiveBackstepping(self.gains, self.gamma, self.adaptive_law, self.form, plant, self.initial_estimate)

    def initial_state(self):
        return np.array(self.initial_estimate, dtype=float)

    def estimate_rate(self, e2, M) -> np.ndarray:
        """dF^/dt for the tracking signal e2 and nominal inertia M."""
        if self.adaptive_law == "lyapunov":
            if self.form == "vector":
                return -self.gamma * np.linalg.solve(M, e2)
            return -self.gamma * e2 / np.diag(M)
        if self.adaptive_law == "paper":
            return -self.gamma * e2
        return self.gamma * e2  # "paper-printed"

    def step(self, t, x, ref, state, period):
        Fhat = np.asarray(state, dtype=float)
        e1, e2, v, M, n = _signals(self._model(), self.gains, x, ref)
        tau, B = _torque(self.form, M, v, n)
        new_state = Fhat + period * self.estimate_rate(e2, M)
        return ControlOutput(tau + Fhat, new_state, B)

    def lyapunov(self, x, ref, Fhat, F) -> float:
        """V = 1/2|e1|^2 + 1/2|e2|^2 + 1/2 F~' Gamma^-1 F~ (needs the true constant F)."""
        e1, _, e2 = _errors(self.gains, x, ref)
        Ft = np.asarray(F) - np.asarray(Fhat)
        return 0.5 * float(e1 @ e1 + e2 @ e2 + np.sum(Ft * Ft / self.gamma))

    _model = Backstepping._model

    def compiled_spec(self):
        return compiled_spec(KIND_ABC, self.form, self.adaptive_law, self.gains, self.gamma, self._model(), self.initial_estimate)

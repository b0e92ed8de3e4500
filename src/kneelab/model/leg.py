"""The paper's 2-DOF thigh + shank model, derived by Lagrange from its eqs. (1) and (5).

Conventions (``docs/conventions.md``): ``q = [theta1, theta2]`` are *absolute* link angles
measured from the vertical (eq. 1), ``x = [q, qd]``, torques in N m, and

    M(q) qdd + C(q, qd) qd + G(q) + F = tau.

With ``k = m2 L1 r2`` and ``d = theta1 - theta2``::

    M = [[I1 + m1 r1^2 + m2 L1^2, k cos d], [k cos d, I2 + m2 r2^2]]
    C = [[0, k sin d * qd2], [-k sin d * qd1, 0]]          (Christoffel: Mdot - 2C is skew)
    G = -s g [(m1 r1 + m2 L1) sin theta1, m2 r2 sin theta2]

``gravity="up"`` (s = +1) is the paper's model: y points up and PE = +m g y, so the leg is an
inverted double pendulum balanced at q = 0 (open loop unstable). ``gravity="down"`` (s = -1)
is a hanging leg with angles from the downward vertical (open loop stable at q = 0).
"""

from __future__ import annotations

import numpy as np

from .._validate import vector
from ..errors import ConfigError
from ..schema import ArgumentError, closest
from ..text import brief
from .params import LegParams

GRAVITY_CONVENTIONS = ("up", "down")
ACTUATION = ("both", "knee")
_UNITS = {"q": "rad", "qd": "rad/s", "qdd": "rad/s^2", "tau": "N m", "disturbance": "N m"}


def _vec(v, name: str) -> np.ndarray:
    """A (2,) finite float array (real numbers: not bool, not complex) or a ConfigError naming the argument."""
    return vector(v, name, 2, "link 1, link 2", _UNITS.get(name, ""))


class TwoLinkLeg:
    """The rigid two-link leg (a plant, and a controller's nominal model).

    All methods take SI arrays ``q``, ``qd`` of shape (2,). ``actuated="both"`` drives both joints;
    ``"knee"`` is a transfemoral prosthesis: the thigh follows the reference's link-1 motion
    exactly (the wearer's hip moves it) and only the knee torque is applied
    (``docs/derivation.md``, knee-only).
    """

    def __init__(self, params: LegParams | None = None, *args, gravity: str = "up", actuated: str = "both", **unknown):
        if args:
            raise ArgumentError(f"TwoLinkLeg() takes params by position and the rest by name, got the extra positional "
                                f"argument {brief(args[0], 40)}; write TwoLinkLeg(params, gravity=..., actuated=...)")
        if unknown:
            key = sorted(unknown, key=str)[0]
            raise ArgumentError(f"TwoLinkLeg() has no key {brief(key, 40)}{closest(key, ('params', 'gravity', 'actuated'))}; "
                                "allowed keys: params, gravity, actuated (a parameter such as m2 goes in "
                                "LegParams, or use leg.replace(m2=...))")
        if params is None:
            params = LegParams.paper()
        if not isinstance(params, LegParams):
            raise ConfigError(f"params = {brief(params, 40)} must be a LegParams (e.g. LegParams.paper()), got {type(params).__name__}")
        if not isinstance(gravity, str) or gravity not in GRAVITY_CONVENTIONS:
            raise ConfigError(f"gravity = {brief(gravity, 40)} is not allowed; use 'up' (the paper's) or 'down'")
        if not isinstance(actuated, str) or actuated not in ACTUATION:
            raise ConfigError(f"actuated = {brief(actuated, 40)} is not allowed; use 'both' or 'knee' (knee-only prosthesis)")
        self.params = params
        self.gravity_convention = gravity
        self.actuated = actuated
        self._s = 1.0 if gravity == "up" else -1.0

    def __repr__(self):
        return f"TwoLinkLeg({self.params!r}, gravity={self.gravity_convention!r}, actuated={self.actuated!r})"

    def __eq__(self, other):
        return (
            isinstance(other, TwoLinkLeg)
            and self.params == other.params
            and self.gravity_convention == other.gravity_convention
            and self.actuated == other.actuated
        )

    def __hash__(self):
        return hash((self.params, self.gravity_convention, self.actuated))

    def replace(self, **changes) -> "TwoLinkLeg":
        """A copy with parameters (``m2=...``), ``gravity`` or ``actuated`` changed."""
        gravity = changes.pop("gravity", self.gravity_convention)
        actuated = changes.pop("actuated", self.actuated)
        return TwoLinkLeg(self.params.replace(**changes) if changes else self.params, gravity=gravity, actuated=actuated)

    # -- the terms of the equation of motion -------------------------------------------------
    def mass_matrix(self, q) -> np.ndarray:
        """M(q), (2, 2) [kg m^2], symmetric positive definite."""
        p = self.params
        q = _vec(q, "q")
        m12 = p.m2 * p.L1 * p.r2 * np.cos(q[0] - q[1])
        return np.array(
            [[p.I1 + p.m1 * p.r1**2 + p.m2 * p.L1**2, m12], [m12, p.I2 + p.m2 * p.r2**2]]
        )

    def coriolis(self, q, qd) -> np.ndarray:
        """Christoffel C(q, qd), (2, 2) [kg m^2/s]; C qd is the Coriolis/centripetal torque."""
        p = self.params
        q = _vec(q, "q")
        qd = _vec(qd, "qd")
        h = p.m2 * p.L1 * p.r2 * np.sin(q[0] - q[1])
        return np.array([[0.0, h * qd[1]], [-h * qd[0], 0.0]])

    def mass_matrix_dot(self, q, qd) -> np.ndarray:
        """dM/dt along the motion, (2, 2)."""
        p = self.params
        q = _vec(q, "q")
        qd = _vec(qd, "qd")
        h = p.m2 * p.L1 * p.r2 * np.sin(q[0] - q[1])
        v = -h * (qd[0] - qd[1])
        return np.array([[0.0, v], [v, 0.0]])

    def gravity(self, q) -> np.ndarray:
        """G(q) = dPE/dq, (2,) [N m]."""
        p = self.params
        q = _vec(q, "q")
        return -self._s * p.g * np.array(
            [(p.m1 * p.r1 + p.m2 * p.L1) * np.sin(q[0]), p.m2 * p.r2 * np.sin(q[1])]
        )

    def bias(self, q, qd) -> np.ndarray:
        """C(q, qd) qd + G(q), (2,) [N m]."""
        q = _vec(q, "q")
        qd = _vec(qd, "qd")
        return self.coriolis(q, qd) @ qd + self.gravity(q)

    def forward_dynamics(self, q, qd, tau, disturbance=(0.0, 0.0)) -> np.ndarray:
        """qdd (2,) [rad/s^2] from M qdd + C qd + G + F = tau."""
        q, qd = _vec(q, "q"), _vec(qd, "qd")
        rhs = _vec(tau, "tau") - _vec(disturbance, "disturbance") - self.bias(q, qd)
        return np.linalg.solve(self.mass_matrix(q), rhs)

    def inverse_dynamics(self, q, qd, qdd, disturbance=(0.0, 0.0)) -> np.ndarray:
        """tau (2,) [N m] that produces qdd."""
        q, qd = _vec(q, "q"), _vec(qd, "qd")
        return self.mass_matrix(q) @ _vec(qdd, "qdd") + self.bias(q, qd) + _vec(disturbance, "disturbance")

    # -- energy -------------------------------------------------------------------------------
    def kinetic_energy(self, q, qd) -> float:
        qd = _vec(qd, "qd")
        return 0.5 * float(qd @ self.mass_matrix(q) @ qd)

    def potential_energy(self, q) -> float:
        """+s g (m1 y1 + m2 y2) with y from eq. (1); zero at q = 0 would be s g (m1 r1 + m2 (L1 + r2))."""
        p = self.params
        q = _vec(q, "q")
        y1 = p.r1 * np.cos(q[0])
        y2 = p.L1 * np.cos(q[0]) + p.r2 * np.cos(q[1])
        return float(self._s * p.g * (p.m1 * y1 + p.m2 * y2))

    def energy(self, x) -> float:
        """Total mechanical energy [J] of the state x = [q1, q2, qd1, qd2]."""
        x = vector(x, "x", 4, "q1, q2, qd1, qd2", "rad and rad/s")
        return self.kinetic_energy(x[:2], x[2:]) + self.potential_energy(x[:2])

    def packed(self) -> np.ndarray:
        """The parameter vector used by the compiled kernels."""
        from ._kernels import pack

        return pack(self.params, self.gravity_convention, self.actuated)

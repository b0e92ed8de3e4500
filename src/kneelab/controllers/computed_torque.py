"""Computed torque: model feed-forward plus PD, tau = M^(q) (qdd_d - Kd e_dot - Kp e) + C^ qd + G^,
e = q - q_d. With the exact model and no load the error obeys e'' + Kd e' + Kp e = 0.

Knee-only: tau_2 = M^22 v_2 + M^21 qdd_d1 + n^_2 (the thigh's acceleration is the reference's).
Default gains: critically damped at 10 rad/s, Kp = w^2 = 100 1/s^2, Kd = 2 w = 20 1/s. Stateless.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model._kernels import terms
from ..schema import Vector, param, register
from .base import Controller
from ..layout import P_KNEE


@register("controller", "computed-torque")
@dataclass(frozen=True, eq=False)
class ComputedTorque(Controller):
    """Computed-torque control (see the module docstring)."""

    kp: np.ndarray = param(100.0, Vector(unit="1/s^2", positive=True), "position gains")
    kd: np.ndarray = param(20.0, Vector(unit="1/s", positive=True), "velocity gains")


_C = ComputedTorque.layout()
_CKP, _CKD = _C["kp"].start, _C["kd"].start


@njit(cache=True, error_model="numpy")
def computed_torque_kernel(p, s, t, y, r, Tc, lim):
    v1 = r[4] - p[_CKD] * (y[2] - r[2]) - p[_CKP] * (y[0] - r[0])
    v2 = r[5] - p[_CKD + 1] * (y[3] - r[3]) - p[_CKP + 1] * (y[1] - r[1])
    M11, M12, M22, n1, n2 = terms(p, y[0], y[1], y[2], y[3])
    if p[P_KNEE] != 0.0:
        return 0.0, M22 * v2 + M12 * r[4] + n2, 0.0, 0.0
    return M11 * v1 + M12 * v2 + n1, M12 * v1 + M22 * v2 + n2, 0.0, 0.0


ComputedTorque.kernel = computed_torque_kernel

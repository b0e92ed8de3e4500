"""Scalar numba kernels of the leg dynamics, used by the compiled engine.

They allocate nothing: the hot loop calls them 40 000 times per simulated 10 s. The
packed parameter vector is ``p = [m1, m2, I1, I2, L1, L2, r1, r2, g, s, knee]`` where ``s = +1``
for gravity "up" (the paper's inverted convention) and ``s = -1`` for "down", and ``knee = 1``
for a knee-only prosthesis (``actuated = "knee"``), 0 when both joints are driven. A
controller's parameter vector starts with its nominal model packed this way, so these kernels
read it directly.
They are tested against the numpy model in :mod:`kneelab.model.leg`.

They are inlined into the engine's loop, and numba's on-disk cache does not notice edits to
this file: after changing it in a development checkout, delete the ``__pycache__`` folders
(a fresh install has fresh file times, so users are not affected).
"""

import math

import numpy as np
from numba import njit


from ..layout import NPACK, PACK  # noqa: E402, F401  (the packed layout, named there)

PLANT_KEYS = PACK[:9]  #: Table I's parameters: their indices in the packed vector


def pack(params, gravity: str, actuated: str = "both") -> np.ndarray:
    s = 1.0 if gravity == "up" else -1.0
    return np.array(
        [params.m1, params.m2, params.I1, params.I2, params.L1, params.L2, params.r1, params.r2, params.g, s,
         1.0 if actuated == "knee" else 0.0]
    )


@njit(cache=True, error_model="numpy", inline="always")
def gravity(p, q1, q2):
    """G(q): :func:`terms`' bias at qd = 0, without its sine and cosine of q1 - q2 (terms adds it
    to the velocity terms; at rest the two agree up to the sign of a zero)."""
    m1 = p[0]
    m2 = p[1]
    L1 = p[4]
    r1 = p[6]
    r2 = p[7]
    g = p[8] * p[9]
    return -((m1 * r1 + m2 * L1) * g * math.sin(q1)), -(m2 * r2 * g * math.sin(q2))


@njit(cache=True, error_model="numpy", inline="always")
def terms(p, q1, q2, qd1, qd2):
    """M11, M12, M22 and n = C(q, qd) qd + G(q): the bias vector (n1, n2)."""
    m1 = p[0]
    m2 = p[1]
    L1 = p[4]
    r1 = p[6]
    r2 = p[7]
    d = q1 - q2
    k = m2 * L1 * r2
    M11 = p[2] + m1 * r1 * r1 + m2 * L1 * L1
    M22 = p[3] + m2 * r2 * r2
    M12 = k * math.cos(d)
    h = k * math.sin(d)
    G1, G2 = gravity(p, q1, q2)
    return M11, M12, M22, h * qd2 * qd2 + G1, -h * qd1 * qd1 + G2


@njit(cache=True, error_model="numpy", inline="always")
def accel(p, q1, q2, qd1, qd2, u1, u2):
    """Forward dynamics: qdd = M^-1 (u - C qd - G), where u = tau - F (net generalised force)."""
    M11, M12, M22, n1, n2 = terms(p, q1, q2, qd1, qd2)
    b1 = u1 - n1
    b2 = u2 - n2
    inv = 1.0 / (M11 * M22 - M12 * M12)  # one division: the loop calls this four times per step
    return (M22 * b1 - M12 * b2) * inv, (M11 * b2 - M12 * b1) * inv


@njit(cache=True, error_model="numpy", inline="always")
def accel_knee(p, q1, q2, qd1, qd2, u2, qdd1):
    """Knee-only plant: the shank's equation with the thigh's acceleration qdd1 prescribed,
    M22 qdd2 = u2 - n2 - M21 qdd1 (u2 = tau2 - F2). Returns qdd2."""
    M11, M12, M22, n1, n2 = terms(p, q1, q2, qd1, qd2)
    return (u2 - n2 - M12 * qdd1) / M22


@njit(cache=True, error_model="numpy", inline="always")
def hip_torque(p, q1, q2, qd1, qd2, qdd1, qdd2, f1):
    """The hip torque the wearer supplies for a prescribed thigh motion: M11 qdd1 + M12 qdd2 + n1 + F1."""
    M11, M12, M22, n1, n2 = terms(p, q1, q2, qd1, qd2)
    return M11 * qdd1 + M12 * qdd2 + n1 + f1

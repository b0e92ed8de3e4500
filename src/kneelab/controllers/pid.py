"""PID per joint, with a filtered derivative, conditional-integration anti-windup and optional
gravity compensation from the nominal model (the related work's baseline, e.g. Scandaroli 2008).

Per joint i, with the tracking error e = q_d - y (y the measured angle):

    D <- D + a (ed_raw - D),   ed_raw = qd_d - y_qd,   a = 1 - exp(-2 pi f_c T)   (filtered derivative)
    tau = kp e + ki I + kd D (+ G^(y) with gravity_compensation)
    I <- I + T e        unless the command is saturated and e pushes it further (anti-windup)

Default gains: a triple pole at -15 rad/s on each joint's own nominal inertia, ignoring the
coupling, with gravity compensated: kd = 3 J w, kp = 3 J w^2, ki = J w^3 with
J = (M11, M22) = (0.5305, 0.1127) kg m^2 of Table I (rounded to 3 digits). The derivative filter's
50 Hz cut-off is ten times the closed-loop bandwidth and a quarter of the 200 Hz control rate of
the Open Source Leg examples. State: the integrals I1, I2 [rad s] and the filtered error rates D1, D2 [rad/s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model._kernels import gravity
from ..schema import Flag, Vector, param, register
from .base import Controller


@register("controller", "pid")
@dataclass(frozen=True, eq=False)
class PID(Controller):
    """PID per joint (see the module docstring)."""

    kp: np.ndarray = param((358.0, 76.1), Vector(unit="N m/rad", nonnegative=True), "proportional gains")
    ki: np.ndarray = param((1790.0, 380.0), Vector(unit="N m/(rad s)", nonnegative=True), "integral gains")
    kd: np.ndarray = param((23.9, 5.07), Vector(unit="N m s/rad", nonnegative=True), "derivative gains")
    derivative_cutoff_hz: np.ndarray = param(50.0, Vector(unit="Hz", positive=True), "cut-off of the derivative's first-order filter")
    gravity_compensation: bool = param(True, Flag(), "add the nominal model's gravity torque G^(q)")

    state_names = ("I1", "I2", "D1", "D2")
    #: the derivative filter's a_j = 1 - exp(-2 pi f_c,j T), computed once per run (not at every sample)
    derived_names = ("a1", "a2")

    @classmethod
    def derive(cls, rows, period):
        T = float(period)
        for row in rows:
            for j in range(2):  # math.exp, in the order the kernel used to compute it at every sample: the same bits
                row[_DA + j] = 1.0 - math.exp(-2.0 * math.pi * float(row[_FC + j]) * T)


_P = PID.layout()
_KP, _KI, _KD, _FC, _GC = (_P[k].start for k in ("kp", "ki", "kd", "derivative_cutoff_hz", "gravity_compensation"))
_DA = PID.derived_start()  #: a1, a2 (derived_names)


@njit(cache=True, error_model="numpy", inline="always")
def _pid_joint(kp, ki, kd, a, e, ed, I, D, Tc, g, lim):
    D = D + a * (ed - D)
    tau = kp * e + ki * I + kd * D + g
    if not (abs(tau) >= lim and tau * e > 0.0):
        I = I + Tc * e
    return tau, I, D


@njit(cache=True, error_model="numpy")
def pid_kernel(p, s, t, y, r, Tc, lim):
    # G(q) of the nominal model. Evaluated whatever the flag: unconditional, its sines are the ones
    # the plant's first RK4 stage computes at the same angles (perfect sensors), which the compiled
    # loop then shares (computed only under the flag, they were computed twice: 10 % of a run)
    n1, n2 = gravity(p, y[0], y[1])
    gc = p[_GC] == 1.0
    g1 = n1 if gc else 0.0
    g2 = n2 if gc else 0.0
    # the filters' a1, a2 were derived once for this run (PID.derive): computed here, LLVM could
    # not hoist exp out of the loop behind the sensors' random draws (11 % of a noisy run)
    t1, s[0], s[2] = _pid_joint(p[_KP], p[_KI], p[_KD], p[_DA], r[0] - y[0], r[2] - y[2], s[0], s[2], Tc, g1, lim)
    t2, s[1], s[3] = _pid_joint(p[_KP + 1], p[_KI + 1], p[_KD + 1], p[_DA + 1], r[1] - y[1], r[3] - y[3], s[1], s[3], Tc, g2, lim)
    return t1, t2, 0.0, 0.0


PID.kernel = pid_kernel

"""Disturbance (load) torques F(t, x) (2,) [N m], entering as M qdd + C qd + G + F = tau.

Each is a registered component whose kernel ``dist(p, t, x)`` returns ``(F1, F2)`` for the state
tuple ``x = (q1, q2, qd1, qd2)``. A scenario's disturbances are a tuple; they add up.
Calling one, ``d(t, x)``, evaluates the same kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..schema import REGISTRY, Component, Real, Vector, call_kernel, param, register

TWO_PI = 2.0 * math.pi


class Disturbance(Component):
    """Base of the disturbances: ``__call__(t, x)`` evaluates the kernel."""

    kind = "disturbance"

    def __call__(self, t, x):
        """The load F (2,) [N m] at time ``t`` [s] and state ``x = [q1, q2, qd1, qd2]`` (4 finite real numbers)."""
        from .._validate import time, vector

        where = f"disturbance {self.type_name!r}"
        t = time(t, f"{where}: t")
        x = tuple(float(v) for v in vector(x, f"{where}: x", 4, "q1, q2, qd1, qd2", "rad and rad/s"))
        return np.array(call_kernel(self, self.pack(), t, x))


@njit(cache=True, error_model="numpy")
def constant_kernel(p, t, x):
    return p[0], p[1]


@register("disturbance", "constant")
@dataclass(frozen=True, eq=False)
class Constant(Disturbance):
    """``F = value`` for all t."""

    positional_keys = ("value",)  #: Constant((1.0, 0.5))

    value: np.ndarray = param(0.0, Vector(unit="N m"), "load torque per joint")

    kernel = constant_kernel


@njit(cache=True, error_model="numpy")
def sine_kernel(p, t, x):
    return (p[0] * math.sin(TWO_PI * p[2] * t + p[4]), p[1] * math.sin(TWO_PI * p[3] * t + p[5]))


@register("disturbance", "sine")
@dataclass(frozen=True, eq=False)
class Sine(Disturbance):
    """``F = amplitude * sin(2 pi frequency t + phase)`` per joint."""

    positional_keys = ("amplitude", "frequency")  #: Sine((1.0, 1.0), (0.7, 0.7)); phase by name

    amplitude: np.ndarray = param(1.0, Vector(unit="N m"), "amplitude per joint")
    frequency: np.ndarray = param(1 / (2 * np.pi), Vector(unit="Hz", nonnegative=True, high=1e4), "frequency per joint")
    phase: np.ndarray = param(0.0, Vector(unit="rad"), "phase per joint")

    kernel = sine_kernel


@njit(cache=True, error_model="numpy")
def step_kernel(p, t, x):
    f1 = p[0] if t >= p[2] else 0.0
    f2 = p[1] if t >= p[3] else 0.0
    return f1, f2


@register("disturbance", "step")
@dataclass(frozen=True, eq=False)
class Step(Disturbance):
    """``F = value`` from ``time`` on (per joint; a single time applies to both), 0 before."""

    positional_keys = ("value", "time")  #: Step((2.0, 1.0), 0.5)

    value: np.ndarray = param(1.0, Vector(unit="N m"), "load torque per joint after the step")
    time: np.ndarray = param(0.0, Vector(unit="s", nonnegative=True), "step time per joint")

    kernel = step_kernel

    def warnings(self, scenario):
        late = [i + 1 for i in range(2) if self.time[i] > scenario.duration and self.value[i] != 0]
        if late:
            return [f"disturbance step time {self.time.tolist()} s is after the end of the run ({scenario.duration:g} s) "
                    f"for joint {late}: that load never acts"]
        return []


DISTURBANCES = REGISTRY["disturbance"]


@njit(cache=True, error_model="numpy")
def knee_stops_kernel(p, t, x):
    # p = low, high [rad] (knee flexion q1 - q2), stiffness [N m/rad], damping [N m s/rad]
    phi = x[0] - x[1]
    rate = x[2] - x[3]
    k = 0.0
    if phi < p[0]:
        k = p[2] * (phi - p[0]) + p[3] * min(rate, 0.0)
    elif phi > p[1]:
        k = p[2] * (phi - p[1]) + p[3] * max(rate, 0.0)
    # the stop's torque k acts on the knee: on the shank (theta2) as -(-k) and on the thigh as -k; F
    # enters as M qdd + C qd + G + F = tau, so F = (k, -k)
    return k, -k


@register("disturbance", "knee-stops")
@dataclass(frozen=True, eq=False)
class KneeStops(Disturbance):
    """The prosthesis's mechanical hard stops: a stiff spring-damper that pushes the knee's flexion
    ``q1 - q2`` back inside ``[low, high]`` (the damping only while it moves further out)."""

    limits: np.ndarray = param((-0.0873, 2.0944), Vector(broadcast=False, unit="rad", names="low, high", increasing=True),
                               "the stops' knee flexion angles (default -5 and 120 deg)")
    stiffness: float = param(10000.0, Real(positive=True, unit="N m/rad"), "the stops' stiffness")
    damping: float = param(50.0, Real(nonnegative=True, unit="N m s/rad"), "the stops' damping while pressed further")

    kernel = knee_stops_kernel


def total(disturbances, t, x) -> np.ndarray:
    """The sum of several disturbance terms at (t, x)."""
    f = np.zeros(2)
    for d in disturbances:
        f = f + np.asarray(d(t, x), dtype=float)
    return f


from .gait_moment import GaitMoment  # noqa: E402  (registers "gait-moment")

__all__ = ["GaitMoment", "DISTURBANCES", "Constant", "Disturbance", "KneeStops", "Sine", "Step", "total"]

"""Desired trajectories: each a registered component whose kernel ``ref(p, t)`` returns the
6-tuple ``(q1, q2, qd1, qd2, qdd1, qdd2)`` in rad, rad/s, rad/s^2 (``docs/architecture.md``).

Calling a reference, ``reference(t)``, gives a :class:`RefSample` from that same kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..schema import MAX_ANGLE, REGISTRY, Component, Real, Vector, call_kernel, param, register
from ..text import numbers_brief

TWO_PI = 2.0 * math.pi


class RefSample(NamedTuple):
    q: np.ndarray  #: desired angles (2,) [rad]
    qd: np.ndarray  #: desired velocities (2,) [rad/s]
    qdd: np.ndarray  #: desired accelerations (2,) [rad/s^2]


class Reference(Component):
    """Base of the references: ``__call__(t)`` evaluates the kernel."""

    kind = "reference"

    def __call__(self, t: float) -> RefSample:
        """The desired motion at time ``t`` [s] (a finite real number; bool, complex and NaN are refused)."""
        from .._validate import time

        r = call_kernel(self, self.pack(), time(t, f"reference {self.type_name!r}: t"))
        return RefSample(np.array(r[0:2]), np.array(r[2:4]), np.array(r[4:6]))


@njit(cache=True, error_model="numpy")
def sine_kernel(p, t):
    # p = amplitude(2), frequency(2), phase(2), offset(2)
    w1 = TWO_PI * p[2]
    w2 = TWO_PI * p[3]
    a1 = w1 * t + p[4]
    a2 = w2 * t + p[5]
    s1 = math.sin(a1)
    c1 = math.cos(a1)
    if a2 == a1:  # the usual case: one sin/cos pair serves both joints
        s2 = s1
        c2 = c1
    else:
        s2 = math.sin(a2)
        c2 = math.cos(a2)
    return (p[6] + p[0] * s1, p[7] + p[1] * s2, p[0] * w1 * c1, p[1] * w2 * c2,
            -p[0] * w1 * w1 * s1, -p[1] * w2 * w2 * s2)


@register("reference", "sine")
@dataclass(frozen=True, eq=False)
class Sine(Reference):
    """``q_d = offset + amplitude * sin(2 pi frequency t + phase)`` per joint."""

    amplitude: np.ndarray = param(0.5, Vector(unit="rad", high=MAX_ANGLE), "amplitude per joint; abs(offset) + abs(amplitude) at most 4 pi (two turns)")
    frequency: np.ndarray = param(1 / (2 * np.pi), Vector(unit="Hz", nonnegative=True, high=1e4), "frequency per joint")
    phase: np.ndarray = param(0.0, Vector(unit="rad"), "phase per joint")
    offset: np.ndarray = param(0.0, Vector(unit="rad", high=MAX_ANGLE), "offset per joint (see amplitude)")

    kernel = sine_kernel

    def validate(self):
        peak = np.abs(self.offset) + np.abs(self.amplitude)
        if np.any(peak > MAX_ANGLE):
            raise ConfigError(
                f"reference: |offset| + |amplitude| = {numbers_brief(peak)} rad is beyond +-4 pi = {MAX_ANGLE:.4g} rad (two turns); "
                "give angles in rad (every pose of the leg is within +-pi), not degrees"
            )

    def warnings(self, scenario):
        nyquist = 0.5 / scenario.control_period
        f = float(np.max(self.frequency))
        if f > nyquist:
            return [f"reference.frequency = {f:g} Hz is above the control rate's Nyquist frequency ({nyquist:g} Hz): "
                    "the controller cannot follow it"]
        return []


@njit(cache=True, error_model="numpy")
def minimum_jerk_kernel(p, t):
    # p = start(2), end(2), duration, t0
    T = p[4]
    s = (t - p[5]) / T
    s = min(max(s, 0.0), 1.0)
    d1 = p[2] - p[0]
    d2 = p[3] - p[1]
    s2 = s * s
    s3 = s2 * s
    pos = s3 * (10.0 - 15.0 * s + 6.0 * s2)
    vel = s2 * (30.0 - 60.0 * s + 30.0 * s2) / T
    acc = s * (60.0 - 180.0 * s + 120.0 * s2) / (T * T)
    return p[0] + d1 * pos, p[1] + d2 * pos, d1 * vel, d2 * vel, d1 * acc, d2 * acc


@register("reference", "minimum-jerk")
@dataclass(frozen=True, eq=False)
class MinimumJerk(Reference):
    """Point-to-point minimum-jerk move from ``start`` to ``end`` (rad) over ``duration`` s
    beginning at ``t0``; it rests at ``start`` before and at ``end`` after:
    ``q = start + (end - start) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = clip((t - t0)/duration, 0, 1)``."""

    start: np.ndarray = param(0.0, Vector(unit="rad", high=MAX_ANGLE), "start angles (4 pi: two turns)")
    end: np.ndarray = param(0.5, Vector(unit="rad", high=MAX_ANGLE), "end angles")
    duration: float = param(1.0, Real(unit="s", low=1e-3, high=1e6), "duration of the move, 1 ms to 1e6 s")
    t0: float = param(0.0, Real(unit="s", nonnegative=True, high=1e9), "start time of the move")

    kernel = minimum_jerk_kernel

    def warnings(self, scenario):
        if self.t0 >= scenario.duration:
            return [f"reference.t0 = {self.t0:g} s is at or after the end of the run ({scenario.duration:g} s): the move never starts"]
        return []


REFERENCES = REGISTRY["reference"]  #: the registry's references by type name (a live view)


from .gait import CsvCycle, Gait  # noqa: E402  (registers "gait" and "csv")

__all__ = ["CsvCycle", "Gait", "REFERENCES", "MinimumJerk", "RefSample", "Reference", "Sine"]

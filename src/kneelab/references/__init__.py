"""Desired trajectories: ``reference(t) -> RefSample(q, qd, qdd)``, each (2,) in rad, rad/s, rad/s^2.

Built-in references also describe themselves to the compiled engine with ``compiled_spec()``
(a kind code and a parameter vector); a user-written reference only needs ``__call__``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .._validate import scalar, vec2
from ..errors import ConfigError

REF_SINE = 0
REF_MINJERK = 1


class RefSample(NamedTuple):
    q: np.ndarray  #: desired angles (2,) [rad]
    qd: np.ndarray  #: desired velocities (2,) [rad/s]
    qdd: np.ndarray  #: desired accelerations (2,) [rad/s^2]


@dataclass(frozen=True, eq=False)
class Sine:
    """``q_d = offset + amplitude * sin(2 pi frequency t + phase)`` per joint."""

    amplitude: np.ndarray = field(default_factory=lambda: vec2(0.5, "amplitude"))  #: [rad]
    frequency: np.ndarray = field(default_factory=lambda: vec2(1 / (2 * np.pi), "frequency"))  #: [Hz]
    phase: np.ndarray = field(default_factory=lambda: vec2(0.0, "phase"))  #: [rad]
    offset: np.ndarray = field(default_factory=lambda: vec2(0.0, "offset"))  #: [rad]

    def __post_init__(self):
        object.__setattr__(self, "amplitude", vec2(self.amplitude, "reference.amplitude"))
        object.__setattr__(self, "frequency", vec2(self.frequency, "reference.frequency", nonnegative=True))
        object.__setattr__(self, "phase", vec2(self.phase, "reference.phase"))
        object.__setattr__(self, "offset", vec2(self.offset, "reference.offset"))

    def __call__(self, t: float) -> RefSample:
        w = 2.0 * np.pi * self.frequency
        arg = w * t + self.phase
        s = np.sin(arg)
        return RefSample(self.offset + self.amplitude * s, self.amplitude * w * np.cos(arg), -self.amplitude * w * w * s)

    def compiled_spec(self):
        return REF_SINE, np.concatenate([self.amplitude, self.frequency, self.phase, self.offset])


@dataclass(frozen=True, eq=False)
class MinimumJerk:
    """Point-to-point minimum-jerk move from ``start`` to ``end`` (rad) over ``duration`` s
    beginning at ``t0``; it rests at ``start`` before and at ``end`` after:
    ``q = start + (end - start) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = clip((t - t0)/duration, 0, 1)``."""

    start: np.ndarray = field(default_factory=lambda: vec2(0.0, "start"))
    end: np.ndarray = field(default_factory=lambda: vec2(0.5, "end"))
    duration: float = 1.0  #: [s]
    t0: float = 0.0  #: [s]

    def __post_init__(self):
        object.__setattr__(self, "start", vec2(self.start, "reference.start"))
        object.__setattr__(self, "end", vec2(self.end, "reference.end"))
        object.__setattr__(self, "duration", scalar(self.duration, "reference.duration", positive=True))
        object.__setattr__(self, "t0", scalar(self.t0, "reference.t0", nonnegative=True))

    def __call__(self, t: float) -> RefSample:
        T = self.duration
        s = min(max((t - self.t0) / T, 0.0), 1.0)
        d = self.end - self.start
        pos = 10 * s**3 - 15 * s**4 + 6 * s**5
        vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
        acc = (60 * s - 180 * s**2 + 120 * s**3) / T**2
        return RefSample(self.start + d * pos, d * vel, d * acc)

    def compiled_spec(self):
        p = np.zeros(8)
        p[0:2] = self.start
        p[2:4] = self.end
        p[4] = self.duration
        p[5] = self.t0
        return REF_MINJERK, p


REFERENCES = {"sine": Sine, "minimum-jerk": MinimumJerk}


def make_reference(kind: str, **kwargs):
    if kind not in REFERENCES:
        raise ConfigError(f"reference type {kind!r} is unknown; use one of {', '.join(map(repr, REFERENCES))}")
    return REFERENCES[kind](**kwargs)


__all__ = ["REFERENCES", "MinimumJerk", "RefSample", "Sine", "make_reference"]

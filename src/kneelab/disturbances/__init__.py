"""Disturbance (load) torques F(t, x) (2,) [N m], entering as M qdd + C qd + G + F = tau.

A scenario's disturbance is a tuple of these; they add up. Built-ins describe themselves to
the compiled engine with ``compiled_spec()`` (one row per term); a user-written disturbance
only needs ``__call__(t, x)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import vec2
from ..errors import ConfigError

DIST_CONSTANT = 0
DIST_SINE = 1
DIST_STEP = 2
ROW = 7  # kind + 6 parameters


@dataclass(frozen=True, eq=False)
class Constant:
    """``F = value`` for all t."""

    value: np.ndarray  #: [N m]

    def __post_init__(self):
        object.__setattr__(self, "value", vec2(self.value, "disturbance.value"))

    def __call__(self, t, x):
        return np.array(self.value)

    def compiled_spec(self):
        return np.array([DIST_CONSTANT, *self.value, 0, 0, 0, 0], dtype=float)


@dataclass(frozen=True, eq=False)
class Sine:
    """``F = amplitude * sin(2 pi frequency t + phase)`` per joint."""

    amplitude: np.ndarray  #: [N m]
    frequency: np.ndarray  #: [Hz]
    phase: np.ndarray = (0.0, 0.0)  #: [rad]

    def __post_init__(self):
        object.__setattr__(self, "amplitude", vec2(self.amplitude, "disturbance.amplitude"))
        object.__setattr__(self, "frequency", vec2(self.frequency, "disturbance.frequency", nonnegative=True))
        object.__setattr__(self, "phase", vec2(self.phase, "disturbance.phase"))

    def __call__(self, t, x):
        return self.amplitude * np.sin(2.0 * np.pi * self.frequency * t + self.phase)

    def compiled_spec(self):
        return np.array([DIST_SINE, *self.amplitude, *self.frequency, *self.phase], dtype=float)


@dataclass(frozen=True, eq=False)
class Step:
    """``F = value`` from ``time`` on (per joint; a scalar time applies to both), 0 before."""

    value: np.ndarray  #: [N m]
    time: np.ndarray = (0.0, 0.0)  #: [s]

    def __post_init__(self):
        object.__setattr__(self, "value", vec2(self.value, "disturbance.value"))
        object.__setattr__(self, "time", vec2(self.time, "disturbance.time", nonnegative=True))

    def __call__(self, t, x):
        return np.where(t >= self.time, self.value, 0.0)

    def compiled_spec(self):
        return np.array([DIST_STEP, *self.value, *self.time, 0, 0], dtype=float)


DISTURBANCES = {"constant": Constant, "sine": Sine, "step": Step}


def make_disturbance(kind: str, **kwargs):
    if kind not in DISTURBANCES:
        raise ConfigError(f"disturbance type {kind!r} is unknown; use one of {', '.join(map(repr, DISTURBANCES))}")
    return DISTURBANCES[kind](**kwargs)


def total(disturbances, t, x) -> np.ndarray:
    """The sum of several disturbance terms at (t, x)."""
    f = np.zeros(2)
    for d in disturbances:
        f = f + np.asarray(d(t, x), dtype=float)
    return f


def compiled_rows(disturbances) -> np.ndarray:
    rows = [d.compiled_spec() for d in disturbances]
    return np.array(rows, dtype=float).reshape(len(rows), ROW)


__all__ = ["DISTURBANCES", "Constant", "Sine", "Step", "make_disturbance", "total"]

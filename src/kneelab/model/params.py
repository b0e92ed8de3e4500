"""Physical parameters of the two-link (thigh + shank) leg."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..schema import ArgumentError, CheckedCall, closest
from ..text import brief

#: The accepted range of each parameter. They are far wider than any leg (a human thigh is about
#: 7 kg, 0.1 kg m^2 and 0.4 m) and than a robot arm simulated as one, so they refuse only typos,
#: unit slips (mm for m, g for kg) and values such as 1e300 that overflow the dynamics:
#:
#: * masses 1e-6 .. 1e4 kg;
#: * inertias about the centre of mass 1e-12 .. 1e5 kg m^2 (a uniform 1e4 kg, 10 m rod has 8.3e4);
#: * lengths 1e-6 .. 10 m, centre-of-mass distances 1e-9 m .. the link's length;
#: * g 0 .. 100 m/s^2 (Jupiter's is 24.8; the direction is the model's ``gravity`` convention).
MIN_VALUE = {"m1": 1e-6, "m2": 1e-6, "I1": 1e-12, "I2": 1e-12, "L1": 1e-6, "L2": 1e-6, "r1": 1e-9, "r2": 1e-9, "g": 0.0}
MAX_VALUE = {"m1": 1e4, "m2": 1e4, "I1": 1e5, "I2": 1e5, "L1": 10.0, "L2": 10.0, "r1": 10.0, "r2": 10.0, "g": 100.0}

FIELDS_DOC = {
    "m1": "thigh mass [kg], 1e-6 to 1e4",
    "m2": "shank (+ foot) mass [kg], 1e-6 to 1e4",
    "I1": "thigh moment of inertia about its centre of mass [kg m^2], 1e-12 to 1e5",
    "I2": "shank moment of inertia about its centre of mass [kg m^2], 1e-12 to 1e5",
    "L1": "thigh length, hip to knee [m], 1e-6 to 10",
    "L2": "shank length, knee to ankle [m], 1e-6 to 10",
    "r1": "hip to thigh centre of mass [m], 1e-9 to L1",
    "r2": "knee to shank centre of mass [m], 1e-9 to L2",
    "g": "gravitational acceleration [m/s^2], 0 to 100",
}


@dataclass(frozen=True, kw_only=True)
class LegParams(metaclass=CheckedCall):
    """Frozen, validated SI parameters of the paper's 2-DOF leg (its Table I by ``paper()``).

    Every field must be finite and positive and within :data:`MIN_VALUE` .. :data:`MAX_VALUE`
    (masses up to 1e4 kg, inertias up to 1e5 kg m^2, lengths up to 10 m, g up to 100 m/s^2), and
    each centre of mass must lie on its link (``r1 <= L1``, ``r2 <= L2``). ``g`` may be zero (no
    gravity) but not negative: the direction of gravity is the model's ``gravity="up"|"down"``
    convention, not a sign here. Fields are given by name: ``LegParams(m1=5.28, ...)``.
    """

    m1: float  #: [kg]
    m2: float  #: [kg]
    I1: float  #: [kg m^2] about the centre of mass
    I2: float  #: [kg m^2] about the centre of mass
    L1: float  #: [m]
    L2: float  #: [m]
    r1: float  #: [m]
    r2: float  #: [m]
    g: float = 9.81  #: [m/s^2]

    def __post_init__(self):
        for name in FIELDS_DOC:
            value = getattr(self, name)
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ConfigError(
                    f"LegParams.{name} = {brief(value)} is not a number; give the {FIELDS_DOC[name]}"
                )
            try:
                value = float(value)
            except OverflowError:
                raise ConfigError(f"LegParams.{name} = {brief(value)} is too large; give the {FIELDS_DOC[name]}") from None
            object.__setattr__(self, name, value)
            if not math.isfinite(value):
                raise ConfigError(f"LegParams.{name} = {value} is not finite; give a finite {FIELDS_DOC[name]}")
            if name != "g" and 0 < value < MIN_VALUE[name]:
                raise ConfigError(
                    f"LegParams.{name} = {value:g} is below any leg (at least {MIN_VALUE[name]:g}); give the {FIELDS_DOC[name]}"
                )
            if value > MAX_VALUE[name]:
                raise ConfigError(
                    f"LegParams.{name} = {value:g} is beyond any leg (at most {MAX_VALUE[name]:g}); give the {FIELDS_DOC[name]}"
                )
            if name == "g":
                if value < 0:
                    raise ConfigError(
                        f"LegParams.g = {value} is negative; give g >= 0 and choose the direction "
                        "with gravity='up' or 'down'"
                    )
            elif value <= 0:
                raise ConfigError(f"LegParams.{name} = {value} must be positive ({FIELDS_DOC[name]})")
        for r, L in (("r1", "L1"), ("r2", "L2")):
            if getattr(self, r) > getattr(self, L):
                raise ConfigError(
                    f"LegParams.{r} = {getattr(self, r)} m exceeds {L} = {getattr(self, L)} m; "
                    "the centre of mass must lie on the link"
                )

    @classmethod
    def paper(cls) -> "LegParams":
        """Table I of the paper (I1 = I2 = 0.033 kg m^2 about each link's centre of mass)."""
        return cls(m1=5.28, m2=2.23, I1=0.033, I2=0.033, L1=0.302, L2=0.332, r1=0.236, r2=0.189, g=9.81)

    def replace(self, **changes) -> "LegParams":
        """A copy with some fields changed (validated again)."""
        unknown = sorted(set(changes) - set(FIELDS_DOC), key=str)
        if unknown:
            raise ArgumentError(f"LegParams has no field {brief(unknown[0], 40)}{closest(unknown[0], FIELDS_DOC)}; "
                                f"allowed: {', '.join(FIELDS_DOC)}")
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

"""Controllers: the contract (:mod:`.base`), the built-ins, and the registry by TOML type name.

Importing this package registers every built-in. ``CONTROLLERS`` is a live view of the registry,
so a user's ``@register("controller", ...)`` class appears in it too.
"""

from ..schema import REGISTRY
from .backstepping import ADAPTIVE_LAWS, FORMS, AdaptiveBackstepping, Backstepping
from .base import ControlOutput, Controller, ZeroTorque
from .computed_torque import ComputedTorque
from .impedance_fsm import ImpedanceFSM
from .pid import PID
from .sliding_mode import BacksteppingSlidingMode, SlidingMode

CONTROLLERS = REGISTRY["controller"]


__all__ = [
    "ADAPTIVE_LAWS",
    "CONTROLLERS",
    "FORMS",
    "PID",
    "AdaptiveBackstepping",
    "Backstepping",
    "BacksteppingSlidingMode",
    "ComputedTorque",
    "ControlOutput",
    "Controller",
    "ImpedanceFSM",
    "SlidingMode",
    "ZeroTorque",
]

"""Controllers: the protocol (see :mod:`.base`), the built-ins and a registry by TOML type name."""

from ..errors import ConfigError
from .backstepping import ADAPTIVE_LAWS, FORMS, AdaptiveBackstepping, Backstepping
from .base import ControlOutput, Controller, ZeroTorque

CONTROLLERS = {
    "backstepping": Backstepping,
    "adaptive-backstepping": AdaptiveBackstepping,
    "none": ZeroTorque,
}


def make_controller(kind: str, **kwargs):
    if kind not in CONTROLLERS:
        raise ConfigError(f"controller type {kind!r} is unknown; use one of {', '.join(map(repr, CONTROLLERS))}")
    return CONTROLLERS[kind](**kwargs)


__all__ = [
    "ADAPTIVE_LAWS",
    "CONTROLLERS",
    "FORMS",
    "AdaptiveBackstepping",
    "Backstepping",
    "ControlOutput",
    "Controller",
    "ZeroTorque",
    "make_controller",
]

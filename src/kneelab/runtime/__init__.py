"""Running a controller one tick at a time, behind a safety supervisor (docs/hardware.md)."""

from .core import Event, RuntimeController, load
from .supervisor import ACTIONS, EVENT_KINDS, Supervisor

__all__ = ["ACTIONS", "EVENT_KINDS", "Event", "RuntimeController", "Supervisor", "load"]

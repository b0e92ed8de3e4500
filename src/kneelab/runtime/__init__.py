"""Running a controller one tick at a time, behind a safety supervisor (docs/hardware.md).

The package's modules (``core``, ``sil``, ``tick``, ``supervisor``, ``faults``) sit below the
file reader (``kneelab.config`` builds a ``Supervisor`` and ``Fault`` for ``[supervisor]`` and
``[[fault]]``, and ``kneelab.Experiment`` runs ``sil``); this facade sits above it: :func:`load`
reads a file."""

from .core import Event, RuntimeController
from .supervisor import ACTIONS, EVENT_KINDS, Supervisor

__all__ = ["ACTIONS", "EVENT_KINDS", "Event", "RuntimeController", "Supervisor", "load"]


def load(path, **kw) -> RuntimeController:
    """A runtime controller from a scenario TOML file (its ``[supervisor]`` table, if any);
    ``kw`` go to :class:`RuntimeController` (``clock``, ``deadline_tolerance``)."""
    from ..config import load_experiment

    return RuntimeController(load_experiment(path), **kw)

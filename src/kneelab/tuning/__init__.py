"""Controller-gain tuning: ask/tell population optimizers on the unit hypercube [0, 1]^d, the
tuning problem (:mod:`.problem`), its log (:mod:`.store`) and :func:`.tune.tune` (docs/tuning.md)."""

from .optimizers import *  # noqa: F403  (the names are optimizers.__all__)
from .optimizers import __all__  # noqa: F401

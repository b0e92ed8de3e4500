"""Controller-gain tuning: ask/tell population optimizers on the unit hypercube [0, 1]^d."""

from .optimizers import (
    CMAES,
    OPTIMIZERS,
    BatAlgorithm,
    DifferentialEvolution,
    GreyWolf,
    Optimizer,
    RandomSearch,
    make_optimizer,
    minimize,
    optimizer_from_state,
    state_from_json,
    state_to_json,
)

__all__ = [
    "CMAES",
    "OPTIMIZERS",
    "BatAlgorithm",
    "DifferentialEvolution",
    "GreyWolf",
    "Optimizer",
    "RandomSearch",
    "make_optimizer",
    "minimize",
    "optimizer_from_state",
    "state_from_json",
    "state_to_json",
]

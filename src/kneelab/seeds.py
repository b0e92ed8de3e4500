"""Every seed kneelab derives from a scenario's integer ``seed``, in one place (a leaf: numpy only).

* :func:`seed32` is the 32-bit seed of the sensors' random stream of one run
  (:mod:`kneelab.engine.rng`): ``simulate`` and the tick-by-tick leg use it.
* :func:`child_seeds` are the seeds of the runs of a Monte Carlo set: run ``k`` of a scenario
  gets word ``k`` of ``numpy.random.SeedSequence(seed).generate_state(...)``. ``simulate_batch``
  (its default seeds), ``kneelab compare`` and ``kneelab tune`` (training words ``0 .. n-1``, the
  held-out ones after them) draw from this one sequence, so that the same seed gives the same
  runs everywhere.

The plants of a Monte Carlo set come from :class:`kneelab.Uncertainty`'s own seed
(``numpy.random.default_rng(uncertainty.seed)``).
"""

from __future__ import annotations

import numpy as np


def seed32(seed: int) -> int:
    """The 32-bit seed of the sensors' random stream of a run with integer ``seed``."""
    return int(np.random.SeedSequence(int(seed)).generate_state(1, np.uint32)[0])


def child_seeds(seed: int, n: int, offset: int = 0) -> np.ndarray:
    """The seeds (int64, (n,)) of runs ``offset .. offset + n - 1`` of a Monte Carlo set of the
    scenario with integer ``seed``: words of ``SeedSequence(seed).generate_state``, whose first
    words do not depend on how many are drawn."""
    return np.random.SeedSequence(int(seed)).generate_state(offset + n, np.uint32).astype(np.int64)[offset:]

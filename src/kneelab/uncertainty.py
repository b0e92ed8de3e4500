"""Monte Carlo plant uncertainty: ``[uncertainty]`` draws simulated legs around the scenario's
simulated leg (its ``[plant]`` if it has one, else the nominal ``[model]``); the controller keeps
the nominal model. ``kneelab compare`` and ``kneelab tune`` draw the same way.

Keys: ``distribution = "uniform" | "normal"``, one relative spread per parameter
(``m2 = 0.2``: a factor ``1 + 0.2 U(-1, 1)`` for uniform, ``1 + 0.2 N(0, 1)`` for normal), and
``seed`` (whole number, default 0). Draws come from ``numpy.random.default_rng(seed)``, parameter
by parameter in the order of ``LegParams`` (m1, m2, I1, I2, L1, L2, r1, r2, g), n draws each, so
the same seed gives the same plants. A normal factor below 0.05 is drawn again (a mass cannot
vanish); a centre of mass that would fall beyond its link's end is put at the end (r = L). The
draws are returned with the results (``runs.csv`` of ``kneelab compare``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError
from .model import TwoLinkLeg
from .model._kernels import PLANT_KEYS
from .schema import CheckedCall, Integer, Real
from .text import brief, kind_of, printable_key

DISTRIBUTIONS = ("uniform", "normal")


@dataclass(frozen=True)
class Uncertainty(metaclass=CheckedCall):
    distribution: str = "uniform"
    spreads: dict = field(default_factory=dict)  #: {parameter: relative spread}
    seed: int = 0

    positional_keys = ("distribution", "spreads")  #: Uncertainty("normal", {"m2": 0.2}, seed=1)

    def __post_init__(self):
        if not isinstance(self.distribution, str) or self.distribution not in DISTRIBUTIONS:
            raise ConfigError(f"uncertainty.distribution = {brief(self.distribution)} is not allowed; use one of 'uniform', 'normal'")
        if not isinstance(self.spreads, dict):
            raise ConfigError(f"uncertainty spreads = {brief(self.spreads)} must be a table (dict) of parameter = relative spread, e.g. {{'m2': 0.2}}")
        clean = {}
        for k, v in self.spreads.items():
            if k not in PLANT_KEYS:
                raise ConfigError(f"unknown key uncertainty.{printable_key(k)}; allowed keys: distribution, seed, {', '.join(PLANT_KEYS)}")
            hi = 0.999 if self.distribution == "uniform" else 0.3
            clean[k] = Real(nonnegative=True, high=hi).check(v, f"uncertainty.{k}")
        object.__setattr__(self, "spreads", clean)
        object.__setattr__(self, "seed", Integer(low=0, high=2**63 - 1).check(self.seed, "uncertainty.seed"))

    @classmethod
    def from_table(cls, t) -> "Uncertainty":
        if not isinstance(t, dict):
            raise ConfigError(f"[uncertainty] must be a table, got {kind_of(t)}")
        spreads = {k: v for k, v in t.items() if k not in ("distribution", "seed")}
        return cls(distribution=t.get("distribution", "uniform"), spreads=spreads, seed=t.get("seed", 0))

    def to_table(self) -> dict:
        return {"distribution": self.distribution, "seed": self.seed, **self.spreads}

    def draw(self, model: TwoLinkLeg, n: int) -> dict:
        """``{parameter: (n,)}`` absolute values of n plants around ``model`` (every parameter)."""
        rng = np.random.default_rng(self.seed)
        nominal = model.params.as_dict()
        out = {}
        for k in PLANT_KEYS:
            s = self.spreads.get(k, 0.0)
            if self.distribution == "uniform":
                f = 1.0 + s * rng.uniform(-1.0, 1.0, n)
            else:
                f = 1.0 + s * rng.standard_normal(n)
                bad = f < 0.05
                while np.any(bad):
                    f[bad] = 1.0 + s * rng.standard_normal(int(bad.sum()))
                    bad = f < 0.05
            out[k] = nominal[k] * f
        out["r1"] = np.minimum(out["r1"], out["L1"])
        out["r2"] = np.minimum(out["r2"], out["L2"])
        return out

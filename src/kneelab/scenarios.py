"""Named scenarios. ``paper("bc")`` / ``paper("abc")`` are the Table III reconstruction.

The paper states neither its desired trajectory, its disturbance, its adaptation gains nor its
duration or solver. These values are a *fit* to Table III (see ``kneelab.paper.fit_table3``
and ``docs/table3.md``), not facts about the paper:

* reference q_d = 0.5 sin(t) rad on both links (the example of the project's issue);
* a constant load torque F = PAPER_DISTURBANCE from t = 0, fitted so that the per-link BC
  reproduces Table III's BC column; the ratio F2/F1 = 0.482 is forced by the BC ratio
  between the links (see docs/table3.md);
* adaptation gains PAPER_GAMMA with the paper's own law (66)/(90), sign corrected, fitted to
  the ABC column;
* 10 s, RK4 at 1 ms, controller at 1 kHz, the paper's per-link form solved exactly.
"""

from __future__ import annotations

import numpy as np

from .controllers import AdaptiveBackstepping, Backstepping, ZeroTorque
from .disturbances import Constant
from .errors import ConfigError
from .model import LegParams, TwoLinkLeg
from .references import Sine
from .scenario import Scenario

BC_GAINS = (9.0, 9.0, 9.0, 9.0)  #: Table II, BC
ABC_GAINS = (11.0, 12.0, 15.0, 20.0)  #: Table II, ABC
# Fitted by kneelab.paper.fit_table3() and rounded to 4 significant digits (tests re-run the fit).
PAPER_DISTURBANCE = (1.212, 0.5843)  #: [N m]
PAPER_GAMMA = (765.1, 989.0)  #: law "paper": dF^/dt = -gamma e2
PAPER_REFERENCE = dict(amplitude=(0.5, 0.5), frequency=(1 / (2 * np.pi), 1 / (2 * np.pi)))


def paper(which: str = "abc", form: str = "per-link", disturbance=PAPER_DISTURBANCE, gamma=PAPER_GAMMA) -> Scenario:
    """The Table III scenario for ``which`` = "bc" or "abc" (or "open-loop": Fig. 3, 10 deg)."""
    leg = TwoLinkLeg(LegParams.paper(), gravity="up")
    if which == "open-loop":
        th = np.deg2rad(10.0)
        return Scenario(model=leg, controller=ZeroTorque(), reference=Sine(amplitude=(0.0, 0.0)),
                        duration=2.0, initial_state=(th, th, 0.0, 0.0), name="paper-open-loop")
    if which == "bc":
        ctrl = Backstepping(BC_GAINS, form=form)
    elif which == "abc":
        ctrl = AdaptiveBackstepping(ABC_GAINS, gamma=gamma, adaptive_law="paper", form=form)
    else:
        raise ConfigError(f"paper scenario {which!r} is unknown; use 'bc', 'abc' or 'open-loop'")
    return Scenario(model=leg, controller=ctrl, reference=Sine(**PAPER_REFERENCE),
                    disturbances=(Constant(disturbance),), duration=10.0, dt=1e-3, control_period=1e-3,
                    torque_limit=100.0, name=f"paper-{which}" + ("" if form == "per-link" else f"-{form}"))


REGISTRY = {
    "paper-bc": lambda: paper("bc"),
    "paper-abc": lambda: paper("abc"),
    "paper-bc-vector": lambda: paper("bc", form="vector"),
    "paper-abc-vector": lambda: paper("abc", form="vector"),
    "paper-open-loop": lambda: paper("open-loop"),
}


def get(name: str) -> Scenario:
    if name not in REGISTRY:
        raise ConfigError(f"scenario {name!r} is unknown; use one of {', '.join(map(repr, REGISTRY))}")
    return REGISTRY[name]()


__all__ = ["ABC_GAINS", "BC_GAINS", "PAPER_DISTURBANCE", "PAPER_GAMMA", "REGISTRY", "get", "paper"]

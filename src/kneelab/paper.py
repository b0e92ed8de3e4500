"""The paper's Table III: its printed values, the fit that reconstructs its scenario, and the
table we compute. See docs/table3.md for the reasoning and the assumptions."""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from .engine import simulate
from .metrics import enhancement_rate, rms_error
from .scenarios import PAPER_DISTURBANCE, PAPER_GAMMA, paper

#: Table III as printed [rad], [link 1, link 2].
TABLE3_BC = np.array([0.02744, 0.06229])
TABLE3_ABC = np.array([1.403e-4, 5.072e-5])
#: Table III's printed enhancement rates (link 1, link 2, both) and "both links" RMS row.
TABLE3_PRINTED_RATES = np.array([0.94887, 0.991857, 0.997871])
TABLE3_PRINTED_BOTH = (0.08974, 1.911e-4)


def fit_table3(form: str = "per-link") -> dict:
    """Fit the constant disturbance F (2,) to the BC column and the adaptation gains gamma (2,)
    (law "paper") to the ABC column, with everything else as in :func:`kneelab.scenarios.paper`.

    In the per-link form the BC error dynamics of each link are linear and decoupled,
    e_i'' + (c1 + c2) e_i' + (1 + c1 c2) e_i = -F_i / M_ii, so the BC RMS is proportional to F_i:
    one run with F = (1, 1) gives F exactly. gamma_i is then found by root finding on the ABC RMS.
    """
    unit = rms_error(simulate(paper("bc", form=form, disturbance=(1.0, 1.0))))
    F = TABLE3_BC / unit
    gamma = np.array(PAPER_GAMMA, dtype=float)
    # The links are (nearly) decoupled: alternate 1-D solves. The bracket stays below the gain
    # (about 1650 at 1 kHz) beyond which link 2's RMS rises again as the sampled adaptation
    # loop rings (it diverges from about 2400 on), so the root is unique in it.
    for _ in range(3):
        for i in range(2):
            def f(g, i=i):
                gm = gamma.copy()
                gm[i] = g
                return np.log(rms_error(simulate(paper("abc", form=form, disturbance=F, gamma=gm)))[i] / TABLE3_ABC[i])

            gamma[i] = brentq(f, 100.0, 1400.0, xtol=1e-6)
    return {"disturbance": F, "gamma": gamma, "bc_rms_per_unit_F": unit}


def table3(form: str = "per-link", disturbance=PAPER_DISTURBANCE, gamma=PAPER_GAMMA) -> dict:
    """Run BC and ABC on the reconstructed scenario; returns RMS [rad] and enhancement rates."""
    bc = simulate(paper("bc", form=form, disturbance=disturbance))
    abc = simulate(paper("abc", form=form, disturbance=disturbance, gamma=gamma))
    bc_rms = rms_error(bc)
    abc_rms = rms_error(abc)
    both_bc = float(np.sqrt(np.mean(bc.error**2)))  # RMS over both links together
    both_abc = float(np.sqrt(np.mean(abc.error**2)))
    return {
        "form": form,
        "bc_rms": bc_rms.tolist(),
        "abc_rms": abc_rms.tolist(),
        "enhancement_pct": (100 * enhancement_rate(bc_rms, abc_rms)).tolist(),
        "both_links_rms": [both_bc, both_abc],
        "both_links_enhancement_pct": float(100 * enhancement_rate(both_bc, both_abc)),
        "paper_bc_rms": TABLE3_BC.tolist(),
        "paper_abc_rms": TABLE3_ABC.tolist(),
        "relative_deviation_bc": (bc_rms / TABLE3_BC - 1).tolist(),
        "relative_deviation_abc": (abc_rms / TABLE3_ABC - 1).tolist(),
        "results": {"bc": bc, "abc": abc},
    }

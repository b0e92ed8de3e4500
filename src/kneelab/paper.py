"""The paper's Table III: its printed values, the fits that reconstruct its scenario, and the
table we compute. See docs/table3.md for the reasoning and the assumptions.

Two load shapes fit Table III equally well and are both reported: the constant load of
:func:`kneelab.scenarios.paper` (:func:`fit_table3`, one adaptation gain per link) and a
sinusoidal load with one *common* adaptation gain (:func:`fit_table3_sine`, :func:`sine_load`)."""

from __future__ import annotations

import numpy as np

from .disturbances import Sine
from .engine import simulate
from .metrics import enhancement_rate, rms_error
from .scenario import Scenario
from .scenarios import PAPER_DISTURBANCE, PAPER_GAMMA, paper

def _brentq():
    """scipy's root finder, imported when a fit runs: scipy.optimize takes about 0.2 s to import, and
    this module is imported by every report (its tables), the fits by few."""
    from scipy.optimize import brentq

    return brentq


#: Table III as printed [rad], [link 1, link 2].
TABLE3_BC = np.array([0.02744, 0.06229])
TABLE3_ABC = np.array([1.403e-4, 5.072e-5])
#: Table III's printed enhancement rates (link 1, link 2, both) and "both links" RMS row.
TABLE3_PRINTED_RATES = np.array([0.94887, 0.991857, 0.997871])
TABLE3_PRINTED_BOTH = (0.08974, 1.911e-4)

#: The sinusoidal-load alternative, F = SINE_LOAD_AMPLITUDE * sin(2 pi SINE_LOAD_FREQUENCY t) [N m]
#: (the reference's frequency, zero phase: an assumption, like the constant shape), with one
#: adaptation gain for both links. Fitted by :func:`fit_table3_sine` and rounded to 4 significant
#: digits (tests re-run the fit).
SINE_LOAD_FREQUENCY = 1 / (2 * np.pi)  #: [Hz]
SINE_LOAD_AMPLITUDE = (1.756, 0.8467)  #: [N m]
SINE_LOAD_GAMMA = 804.1  #: law "paper", gamma1 = gamma2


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

            gamma[i] = _brentq()(f, 100.0, 1400.0, xtol=1e-6)
    return {"disturbance": F, "gamma": gamma, "bc_rms_per_unit_F": unit}


def sine_load(which: str = "abc", form: str = "per-link", amplitude=SINE_LOAD_AMPLITUDE, gamma=SINE_LOAD_GAMMA,
              frequency=SINE_LOAD_FREQUENCY) -> Scenario:
    """The Table III scenario of :func:`kneelab.scenarios.paper` with the constant load replaced by
    F = amplitude sin(2 pi frequency t); ``gamma`` a scalar (common to both links) or (2,)."""
    g = np.broadcast_to(np.asarray(gamma, dtype=float), (2,))
    sc = paper(which, form=form, gamma=tuple(float(v) for v in g))
    return sc.replace(disturbances=(Sine(amplitude=tuple(float(a) for a in amplitude), frequency=frequency),),
                      name=sc.name + "-sine-load")


def fit_common_gamma(abc: Scenario, bracket=(100.0, 1400.0)) -> dict:
    """The common adaptation gain gamma1 = gamma2 that minimises the larger relative error of the
    two ABC RMS values of ``abc`` against Table III's ABC column (everything else as in ``abc``).

    Below about 1650 (see :func:`fit_table3`) each link's ABC RMS falls monotonically with its
    gain, so the two relative errors r_i = RMS_i / paper_i - 1 both decrease with the common gain:
    max(|r1|, |r2|) is smallest where r1 + r2 = 0, a unique root found by bracketing. Returns the
    gain, the relative errors there and their maximum.
    """
    def rel(g):
        sc = abc.replace(controller=abc.controller.replace(gamma=np.array([g, g], dtype=float)))
        return rms_error(simulate(sc)) / TABLE3_ABC - 1

    g = _brentq()(lambda g: float(np.sum(rel(g))), *bracket, xtol=1e-6)
    r = rel(g)
    return {"gamma": float(g), "relative_deviation_abc": r, "max_relative_deviation": float(np.max(np.abs(r)))}


def fit_table3_sine(form: str = "per-link", frequency=SINE_LOAD_FREQUENCY, bracket=(100.0, 1400.0)) -> dict:
    """Fit the amplitudes A (2,) of a sinusoidal load F = A sin(2 pi frequency t) to the BC column,
    then one *common* adaptation gain (law "paper") to the ABC column (:func:`fit_common_gamma`,
    minimax relative error), everything else as in :func:`kneelab.scenarios.paper`.

    As in :func:`fit_table3`, per-link BC is linear in the load of each link, whatever its shape:
    one run with A = (1, 1) gives A. Nothing is typed in but the search bracket for the gain.
    """
    unit = rms_error(simulate(sine_load("bc", form=form, amplitude=(1.0, 1.0), frequency=frequency)))
    A = TABLE3_BC / unit
    fit = fit_common_gamma(sine_load("abc", form=form, amplitude=A, frequency=frequency), bracket)
    return {"amplitude": A, "frequency": frequency, "bc_rms_per_unit_amplitude": unit, **fit}


def table3_sine(form: str = "per-link", amplitude=SINE_LOAD_AMPLITUDE, gamma=SINE_LOAD_GAMMA,
                frequency=SINE_LOAD_FREQUENCY) -> dict:
    """BC and ABC RMS [rad] on the sinusoidal-load scenario, against Table III."""
    bc_rms = rms_error(simulate(sine_load("bc", form=form, amplitude=amplitude, frequency=frequency)))
    abc_rms = rms_error(simulate(sine_load("abc", form=form, amplitude=amplitude, gamma=gamma, frequency=frequency)))
    return {
        "form": form,
        "amplitude_Nm": [float(a) for a in amplitude],
        "frequency_Hz": float(frequency),
        "gamma": float(gamma),
        "bc_rms": bc_rms.tolist(),
        "abc_rms": abc_rms.tolist(),
        "enhancement_pct": (100 * enhancement_rate(bc_rms, abc_rms)).tolist(),
        "relative_deviation_bc": (bc_rms / TABLE3_BC - 1).tolist(),
        "relative_deviation_abc": (abc_rms / TABLE3_ABC - 1).tolist(),
    }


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

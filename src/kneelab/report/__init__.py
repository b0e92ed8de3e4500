"""``kneelab reproduce``: the paper's Table III, its figures and a report, from one call."""

from __future__ import annotations

import csv
import io
import json

import numpy as np

from .. import provenance, scenarios
from .._io import write_all
from ..engine import simulate
from ..model import TwoLinkLeg
from ..paper import TABLE3_ABC, TABLE3_BC, TABLE3_PRINTED_BOTH, TABLE3_PRINTED_RATES, table3, table3_sine
from . import figures, html

FIGURES = {
    "fig3_open_loop.png": "Fig. 3: open-loop response from 10 deg (paper's inverted model, and the hanging leg for contrast)",
    "fig6_torque_link1.png": "Fig. 6: control torque, link 1",
    "fig7_torque_link2.png": "Fig. 7: control torque, link 2",
    "fig8_position_link1.png": "Fig. 8: position tracking, link 1",
    "fig9_position_link2.png": "Fig. 9: position tracking, link 2",
    "fig10_velocity_link1.png": "Fig. 10: velocity tracking, link 1",
    "fig11_velocity_link2.png": "Fig. 11: velocity tracking, link 2",
    "fig_disturbance_estimate.png": "Disturbance estimate F^ of the ABC against the true F",
}


def compute() -> dict:
    """Everything the reproduction reports, computed before anything is written."""
    main = table3("per-link")
    vector = table3("vector")
    sine = table3_sine("per-link")
    open_loop = scenarios.paper("open-loop")
    up = simulate(open_loop, throw=False)
    down = simulate(open_loop.replace(model=TwoLinkLeg(open_loop.model.params, gravity="down")), throw=False)
    return {"per-link": main, "vector": vector, "sine": sine, "open_loop_up": up, "open_loop_down": down}


def pct(value, digits: int = 3, sign: bool = False) -> str:
    """A percentage ``value`` (already in percent) as report text: ``digits`` decimals, a space
    before "%", and a value that rounds to zero as "0.000 %" (never "-0.000 %"); ``sign``: "+"
    before a positive value. NaN: "—"."""
    v = float(value)
    if not np.isfinite(v):
        return "—"
    text = f"{v:+.{digits}f}" if sign else f"{v:.{digits}f}"
    if float(text) == 0.0:
        text = f"{0.0:.{digits}f}"
    return f"{text} %"


def printed_pct(value) -> str:
    """One of the paper's printed percentages as it printed it (six significant digits: 94.887,
    99.1857), not padded with a digit the paper did not print."""
    return f"{float(value):.6g} %"


def _table_rows(t):
    """Rows [label, bc, abc, enhancement %, paper bc, paper abc, paper's printed rate %]."""
    bc, abc, enh = t["bc_rms"], t["abc_rms"], t["enhancement_pct"]
    nan = float("nan")
    rows = []
    for j in range(2):
        rows.append([f"link {j + 1}", bc[j], abc[j], enh[j], TABLE3_BC[j], TABLE3_ABC[j], 100 * TABLE3_PRINTED_RATES[j]])
    sb, sa = bc[0] + bc[1], abc[0] + abc[1]
    rows.append(["both links (sum of the two RMS, as the paper)", sb, sa, 100 * (sb - sa) / sb,
                 TABLE3_PRINTED_BOTH[0], TABLE3_PRINTED_BOTH[1], 100 * TABLE3_PRINTED_RATES[2]])
    rows.append(["both links (RMS over both)", t["both_links_rms"][0], t["both_links_rms"][1],
                 t["both_links_enhancement_pct"], nan, nan, nan])
    return rows


HEAD = ["row", "bc_rms_rad", "abc_rms_rad", "enhancement_pct", "paper_bc_rms_rad", "paper_abc_rms_rad", "paper_enhancement_pct"]


def _md_table(t) -> str:
    lines = ["| | BC RMS [rad] | ABC RMS [rad] | enhancement | paper BC | paper ABC | paper's printed rate |",
             "|---|---|---|---|---|---|---|"]
    for r in _table_rows(t):
        paper = ["—"] * 3 if np.isnan(r[4]) else [f"{r[4]:.5g}", f"{r[5]:.4g}", printed_pct(r[6])]
        lines.append(f"| {r[0]} | {r[1]:.5g} | {r[2]:.4g} | {pct(r[3])} | {paper[0]} | {paper[1]} | {paper[2]} |")
    return "\n".join(lines)


def _assumptions() -> str:
    F = scenarios.PAPER_DISTURBANCE
    g = scenarios.PAPER_GAMMA
    return f"""- Model: Table I, `gravity="up"` (the paper's inverted convention), I1 = I2 = 0.033 kg m^2 about the centres of mass.
- Controllers: Table II gains, BC 9/9/9/9 and ABC 11/12/15/20; the paper's **per-link** form (eqs. 30/42, 64/88),
  whose algebraic loop (each law needs the other link's actual acceleration) is solved exactly with the plant
  at every control sample.
- Desired trajectory (not stated in the paper; assumed): q_d = 0.5 sin(t) rad on both links, start on the reference.
- Disturbance (not stated; **fitted** to the BC column): constant F = [{F[0]}, {F[1]}] N m from t = 0.
- Adaptive law: the paper's (66)/(90) with its sign corrected, dF^/dt = -gamma e2, gamma = [{g[0]}, {g[1]}]
  (not stated; **fitted** to the ABC column). F^(0) = 0.
- Simulation (not stated; assumed): 10 s, fixed-step RK4 at dt = 1 ms, controller sampled at 1 kHz with
  zero-order hold, torques saturated at +-100 N m (never reached here). RMS over all 10 001 samples.
- Four numbers are fitted with four parameters, so agreement on those is by construction. What is *not* by
  construction: a single load reproduces both BC values only with F2/F1 = 0.482 (the BC ratio between the
  links fixes it, whatever the disturbance's shape). *With this constant load*, no common adaptation gain
  reproduces both ABC values (the best, about 868, misses both by about 11 %), hence the two fitted gains.
  That is a property of the constant load, not of the paper: a sinusoidal load fits all four values with
  one common gain (next section). The data do not tell which load, nor whether the gains differed per link.
  See `docs/table3.md`."""


def _sine_section(ts) -> str:
    A, g, f = ts["amplitude_Nm"], ts["gamma"], ts["frequency_Hz"]
    lines = ["| | BC RMS [rad] | paper BC | deviation | ABC RMS [rad] | paper ABC | deviation |",
             "|---|---|---|---|---|---|---|"]
    for j in range(2):
        lines.append(f"| link {j + 1} | {ts['bc_rms'][j]:.5g} | {TABLE3_BC[j]:.5g} | {pct(100 * ts['relative_deviation_bc'][j], 3, True)} "
                     f"| {ts['abc_rms'][j]:.4g} | {TABLE3_ABC[j]:.4g} | {pct(100 * ts['relative_deviation_abc'][j], 2, True)} |")
    worst = max(abs(v) for v in ts["relative_deviation_bc"] + ts["relative_deviation_abc"])
    return f"""The same scenario with the constant load replaced by F = [{A[0]}, {A[1]}] sin(2 pi {f:.4g} t) N m (the
reference's frequency, 1/(2 pi) Hz, zero phase: assumed, like the constant shape) and **one common adaptation
gain** gamma1 = gamma2 = {g}. The amplitudes are fitted to the BC column as the constant load was (per-link BC is
linear in the load); the common gain minimises the larger relative ABC error (`kneelab.paper.fit_table3_sine`).
Three parameters for four numbers, all matched within {pct(100 * worst, 2)}:

""" + "\n".join(lines) + """

So Table III does not decide between a constant load with gains per link and a sinusoidal load with one gain."""


def render(data: dict, fmt: str = "png") -> dict:
    """The output files as ``{name: bytes|str}``; the figures in format ``fmt`` (png, pdf or svg:
    :data:`kneelab.report.figures.FORMATS`), their names' stems as in :data:`FIGURES`."""
    figures.check_format(fmt)
    t, tv = data["per-link"], data["vector"]
    files = {}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["form"] + HEAD)
    for form, tt in (("per-link", t), ("vector", tv)):
        for r in _table_rows(tt):
            w.writerow([form, r[0]] + ["" if np.isnan(v) else f"{v:.10g}" for v in r[1:]])
    files["table3.csv"] = buf.getvalue()
    files["table3.md"] = (
        "# Table III, reproduced (per-link form, the paper's)\n\n" + _md_table(t)
        + "\n\n## The same scenario with the vector-form controllers\n\n" + _md_table(tv) + "\n"
    )
    strip = lambda d: {k: v for k, v in d.items() if k != "results"}  # noqa: E731
    payload = strip(t)
    payload["vector_form"] = strip(tv)
    payload["paper_printed_enhancement_pct"] = (100 * TABLE3_PRINTED_RATES).tolist()
    payload["paper_printed_both_links"] = list(TABLE3_PRINTED_BOTH)
    payload["assumptions"] = {
        "reference": "q_d = 0.5 sin(t) rad, both links",
        "disturbance_Nm": list(scenarios.PAPER_DISTURBANCE),
        "adaptive_law": "paper (sign corrected): dF^/dt = -gamma e2",
        "gamma": list(scenarios.PAPER_GAMMA),
        "duration_s": 10.0, "dt_s": 1e-3, "control_period_s": 1e-3, "torque_limit_Nm": 100.0,
        "fitted": ["disturbance_Nm", "gamma"],
    }
    sine = dict(data["sine"])
    sine["fitted"] = ["amplitude_Nm", "gamma"]
    sine["disturbance"] = "F = amplitude_Nm * sin(2 pi frequency_Hz t)"
    payload["sine_load"] = sine
    payload["units"] = {"bc_rms": "rad", "abc_rms": "rad", "enhancement_pct": "%"}
    block = provenance.provenance()
    files["table3.json"] = json.dumps(provenance.stamped(payload, block), indent=2) + "\n"

    res = {"BC (9/9/9/9)": t["results"]["bc"], "ABC (11/12/15/20)": t["results"]["abc"]}
    figs = {  # drawn and saved one at a time (each closed before the next is made)
        "fig3_open_loop.png": lambda: figures.open_loop(data["open_loop_up"], data["open_loop_down"]),
        "fig6_torque_link1.png": lambda: figures.torque(res, 0, 100.0),
        "fig7_torque_link2.png": lambda: figures.torque(res, 1, 100.0),
        "fig8_position_link1.png": lambda: figures.tracking(res, 0, "position"),
        "fig9_position_link2.png": lambda: figures.tracking(res, 1, "position"),
        "fig10_velocity_link1.png": lambda: figures.tracking(res, 0, "velocity"),
        "fig11_velocity_link2.png": lambda: figures.tracking(res, 1, "velocity"),
        "fig_disturbance_estimate.png": lambda: figures.estimate(t["results"]["abc"]),
    }
    for name, draw in figs.items():
        files[figures.figure_name(name, fmt)] = figures.save(draw(), fmt)
    files["report.md"] = provenance.with_line(_report_md(data, fmt), block)
    files["report.html"] = html.reproduce_page(data, files["report.md"], provenance=block).write
    return files


def _report_md(data, fmt: str = "png") -> str:
    t, tv = data["per-link"], data["vector"]
    up, down = data["open_loop_up"], data["open_loop_down"]
    ol_up = f"{np.degrees(np.max(np.abs(up.q))):.0f} deg" + ("" if up.success else f" before it stopped ({up.message})")
    ol_down = f"{np.degrees(np.max(np.abs(down.q))):.2f} deg"
    figs = "\n\n".join(f"### {cap}\n\n![{cap}]({figures.figure_name(name, fmt)})" for name, cap in FIGURES.items())

    def dev(which, j):
        return pct(100 * t[f"relative_deviation_{which}"][j], 3, True)
    return f"""# kneelab: reproduction of "Comparative Between Backstepping and Adaptive Backstepping Control for Controlling Prosthetic Knee"

Generated by `kneelab reproduce`. Everything here is simulated by kneelab; see `docs/table3.md`
and `docs/paper-errata.md` in the repository for the derivations and the paper's errors.

## Assumptions (the paper does not state these)

{_assumptions()}

## Table III

{_md_table(t)}

Deviation from the paper (link 1 / link 2): BC {dev('bc', 0)} / {dev('bc', 1)},
ABC {dev('abc', 0)} / {dev('abc', 1)}.

**The paper's printed rates are inconsistent with its own RMS values.** (BC - ABC)/BC from its RMS values is
{100 * (1 - TABLE3_ABC[0] / TABLE3_BC[0]):.4f} % for link 1 (printed 94.887 %) and
{100 * (1 - TABLE3_ABC[1] / TABLE3_BC[1]):.5f} % for link 2 (printed 99.1857 %): both printed rates are these values
with one "9" dropped (0.994887 printed as 0.94887, 0.9991857 as 0.991857), no digits transposed. Its "both links"
row is the *sum* of the two links' RMS values (0.02744 + 0.06229 = 0.08973, printed 0.08974; 1.403e-4 + 5.072e-5 =
1.910e-4, printed 1.911e-4), not an RMS; its 99.7871 % follows from those sums. The last row above is the RMS over
both links together, which the paper does not report. The abstract's "improvement rate 7.84 / 5.75" are differences
of its own percentages, 9 - 1.16 = 7.84 and 7.4 - 1.65 = 5.75 (percentage points), not ratios and not from
Table III; those percentages themselves ("9 % / 7.4 %" for BC, "1.16 % / 1.65 %" for ABC) do not follow from the
RMS values (BC/ABC = {TABLE3_BC[0] / TABLE3_ABC[0]:.1f} and {TABLE3_BC[1] / TABLE3_ABC[1]:.0f}), and the paper does
not say what they are percentages of.

## An equally good fit: a sinusoidal load with one adaptation gain

{_sine_section(data["sine"])}

## The same scenario in the vector form

The vector-form controllers (tau = M(q) v + C qd + G (+F^), no algebraic loop) on the identical scenario:

{_md_table(tv)}

The BC error in the vector form obeys e'' + (K1 + K2) e' + (I + K1 K2) e = -M(q)^-1 F: the full inverse inertia
couples the links, so the same load gives a different split between them than the per-link form's -F_i/M_ii.

## Open loop (Fig. 3)

From theta1 = theta2 = 10 deg with tau = 0, the paper's inverted model falls (peak |theta| {ol_up}); the hanging
leg (`gravity="down"`) stays within {ol_down}.

## Figures

{figs}
"""


def summary_lines(data) -> list[str]:
    t, tv = data["per-link"], data["vector"]
    lines = ["Table III (RMS position error, rad)        link 1        link 2",
             f"  paper   BC                          {TABLE3_BC[0]:>12.5g}  {TABLE3_BC[1]:>12.5g}",
             f"  kneelab BC  (per-link)              {t['bc_rms'][0]:>12.5g}  {t['bc_rms'][1]:>12.5g}",
             f"  paper   ABC                         {TABLE3_ABC[0]:>12.4g}  {TABLE3_ABC[1]:>12.4g}",
             f"  kneelab ABC (per-link)              {t['abc_rms'][0]:>12.4g}  {t['abc_rms'][1]:>12.4g}",
             f"  enhancement (BC-ABC)/BC [%]         {t['enhancement_pct'][0]:>12.3f}  {t['enhancement_pct'][1]:>12.3f}",
             f"  vector form BC                      {tv['bc_rms'][0]:>12.5g}  {tv['bc_rms'][1]:>12.5g}",
             f"  vector form ABC                     {tv['abc_rms'][0]:>12.4g}  {tv['abc_rms'][1]:>12.4g}"]
    return lines


def reproduce(out_dir, fmt: str = "png") -> dict:
    """Compute, render and write the reproduction into ``out_dir`` (figures in format ``fmt``:
    png, pdf or svg); returns the computed data."""
    figures.check_format(fmt)
    data = compute()
    files = render(data, fmt)
    write_all(out_dir, files)
    return data

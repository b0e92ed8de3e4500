"""Figures a reviewer accepts (issue 21): mathtext, zoom panels, honest box plots, the stability
map's units, tune's convergence figure, and PNG/PDF/SVG; and report text that neither overstates
nor repeats."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kneelab.errors import ConfigError
from kneelab.report import figures, pct, printed_pct


def _run(n=2001, T=10.0, seed=0):
    """A Result-like run: what the Table III figures read."""
    t = np.linspace(0, T, n)
    rng = np.random.default_rng(seed)
    q_ref = np.stack([0.5 * np.sin(t), 0.5 * np.sin(t)], axis=1)
    q = q_ref + 0.01 * np.exp(-10 * t)[:, None] * rng.standard_normal((1, 2))
    qd_ref = np.stack([0.5 * np.cos(t)] * 2, axis=1)
    F = np.tile([1.2, 0.58], (n, 1))
    return SimpleNamespace(t=t, q=q, qd=qd_ref + 0.001, q_ref=q_ref, qd_ref=qd_ref, tau=np.sin(t)[:, None] * [5, 2],
                           disturbance=F, estimate=F * (1 - np.exp(-20 * t))[:, None], success=True, message="")


def _texts(fig) -> list[str]:
    """Every text a figure shows: titles, axis labels, tick labels, legends, free text."""
    from matplotlib.text import Text

    fig.canvas.draw()
    return [a.get_text() for a in fig.findobj(Text) if a.get_text()]


def _ascii_math(texts):
    bad = []
    for s in texts:
        if ("theta" in s and "\\theta" not in s) or "+-" in s or "F^" in s or "dtheta" in s or "tau" in s and "\\tau" not in s:
            bad.append(s)
    return bad


def test_every_table3_figure_writes_its_mathematics_in_mathtext():
    r = {"BC": _run(seed=1), "ABC": _run(seed=2)}
    figs = [figures.open_loop(_run(), _run()), figures.torque(r, 0, 100.0), figures.tracking(r, 0, "position"),
            figures.tracking(r, 1, "velocity"), figures.estimate(r["ABC"])]
    for fig in figs:
        texts = _texts(fig)
        assert not _ascii_math(texts), _ascii_math(texts)
    ol = figs[0]
    labels = [ax.get_ylabel() for ax in ol.axes]
    assert r"$\theta_1$ [deg]" in labels and r"$\dot\theta_2$ [deg/s]" in labels
    assert r"$\pm$" in figs[1].axes[0].get_title()
    est = [ax.get_ylabel() for ax in figs[4].axes]
    assert all(r"\hat F" in y and "[N m]" in y for y in est)  # not just "[N m]"
    assert any(r"$\hat F_1$" in t for t in _texts(figs[4]))


def test_the_disturbance_figure_title_does_not_collide_with_the_panels():
    fig = figures.estimate(_run())
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    sup = fig._suptitle.get_window_extent(r)
    for ax in fig.axes:
        assert not sup.overlaps(ax.title.get_window_extent(r))
        assert not sup.overlaps(ax.get_window_extent(r))


def test_error_panels_keep_their_labels_clear_of_the_ticks():
    fig = figures.tracking({"BC": _run(), "ABC": _run(seed=3)}, 0, "position")
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    for ax in fig.axes[len(fig.axes) // 3:]:  # the error rows
        label = ax.yaxis.label.get_window_extent(r)
        for t in ax.get_yticklabels():
            if t.get_text():
                assert not label.overlaps(t.get_window_extent(r)), ax.get_ylabel()


def test_zoom_panels_show_the_first_half_second():
    r = {"BC": _run(seed=1), "ABC": _run(seed=2)}
    tor = figures.torque(r, 1, 100.0)
    assert [ax.get_xlim() for ax in tor.axes] == [tor.axes[0].get_xlim(), (0.0, 0.5)]
    assert tor.axes[0].get_xlim()[1] >= 10.0
    tr = figures.tracking(r, 0, "position")
    grid = np.array(tr.axes).reshape(3, 2)
    assert all(ax.get_xlim() == (0.0, 0.5) for ax in grid[2])
    assert all(ax.get_xlim()[1] >= 10.0 for ax in grid[1])
    est = figures.estimate(r["ABC"])
    assert [ax.get_xlim() for ax in est.axes[2:]] == [(0.0, 0.5), (0.0, 0.5)]
    # the zoom's y range is the data inside the window (a transient of 0.01 is not flattened by 10 s of data)
    z = grid[2, 0]
    lo, hi = z.get_ylim()
    e = (r["BC"].q[:, 0] - r["BC"].q_ref[:, 0]) * figures.DEG
    inside = e[r["BC"].t <= 0.5]
    assert lo <= inside.min() and inside.max() <= hi and (hi - lo) < 1.3 * (inside.max() - inside.min())
    assert len(figures.torque(r, 0, 100.0, zoom=None).axes) == 1


def _box_data():
    return {"narrow": [("A", np.array([11.0, 12.0, 14.0, 20.0, 13.0])), ("B", np.array([15.0, 16.0, 18.0]))],
            "wide": [("A", np.array([0.5, 1.0, 2.0])), ("B", np.array([30.0, 40.0]))]}


def test_box_plots_are_linear_over_a_narrow_range_with_the_runs_as_points_and_n():
    fig = figures.boxes(_box_data(), "knee RMS error [deg]")
    narrow, wide = fig.axes
    assert narrow.get_yscale() == "linear" and wide.get_yscale() == "log"  # 20/11 against 80
    pts = np.vstack([c.get_offsets() for c in narrow.collections])
    assert len(pts) == 8 and sorted(pts[:, 1]) == sorted([11.0, 12.0, 14.0, 20.0, 13.0, 15.0, 16.0, 18.0])
    xa = pts[np.isin(pts[:, 1], [11.0, 12.0, 14.0, 20.0, 13.0]), 0]
    assert np.all(np.abs(xa - 1) < 0.2) and len(set(xa)) == 5  # jittered about its box
    tops = [t.get_text() for t in narrow.child_axes[0].get_xticklabels()]
    assert tops == ["n = 5", "n = 3"]
    again = figures.boxes(_box_data(), "x")
    assert np.vstack([c.get_offsets() for c in again.axes[0].collections]).tobytes() == pts.tobytes()  # seeded
    assert figures.save(fig, "png") == figures.save(figures.boxes(_box_data(), "knee RMS error [deg]"), "png")


def test_figure_formats_keep_the_stem_and_write_what_they_say():
    assert figures.figure_name("fig8_position_link1.png", "svg") == "fig8_position_link1.svg"
    assert figures.figure_name("box_rms_knee_deg.png", "pdf") == "box_rms_knee_deg.pdf"
    svg = figures.save(figures.boxes(_box_data(), "x"), "svg")
    assert svg.lstrip().startswith(b"<?xml") and b"<svg" in svg[:1000]
    assert figures.save(figures.boxes(_box_data(), "x"), "svg") == svg  # no date, fixed ids
    assert figures.save(figures.boxes(_box_data(), "x"), "pdf").startswith(b"%PDF")
    assert figures.save(figures.boxes(_box_data(), "x"), "png").startswith(b"\x89PNG")
    with pytest.raises(ConfigError, match="'jpg'"):
        figures.save(figures.boxes(_box_data(), "x"), "jpg")


# -- report numbers -----------------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(st.floats(-1e-3, 1e-3, allow_nan=False), st.integers(1, 5), st.booleans())
def test_a_percentage_that_rounds_to_zero_has_no_sign(v, digits, sign):
    text = pct(v, digits, sign)
    assert text.endswith(" %") and not text.startswith("-0." + "0" * digits + " ")
    assert math.isclose(float(text[:-2]), round(v, digits), abs_tol=10.0 ** -digits)
    assert pct(-0.0001) == "0.000 %" and pct(-0.0001, 3, True) == "0.000 %" and pct(0.25, 2, True) == "+0.25 %"


def test_the_papers_printed_rates_print_as_printed():
    assert [printed_pct(v) for v in (94.887, 99.1857, 99.7871)] == ["94.887 %", "99.1857 %", "99.7871 %"]


def test_table3_markdown_has_no_negative_zero_and_one_format_per_column():
    from kneelab.report import _md_table

    t = {"bc_rms": [0.02744, 0.06229], "abc_rms": [1.403e-4, 5.072e-5], "enhancement_pct": [-1e-5, 99.9],
         "both_links_rms": [0.05, 1e-4], "both_links_enhancement_pct": 99.8}
    md = _md_table(t)
    assert "-0.000" not in md and "| 0.000 % |" in md
    assert "94.887 %" in md and "94.8870" not in md


# -- compare: the winner's trade-off ------------------------------------------------------------------

def _row(c, knee, rate, torque=10.0, sat=0.0, diverged=0, runs=8):
    r = {"controller": c, "scenario": "s", "runs": runs, "diverged": diverged, "rms_knee_deg_p50": knee,
         "rms_knee_deg_p95": knee, "rms_q1_deg_p50": 1.0, "rms_q1_deg_p95": 1.0, "rms_q2_deg_p50": 1.0,
         "rms_q2_deg_p95": 1.0, "max_err_q2_deg_p95": 1.0, "rms_torque_Nm_p50": torque, "rms_torque_Nm_p95": torque,
         "rms_torque_rate_Nm_s_p50": rate, "rms_torque_rate_Nm_s_p95": rate, "saturated_fraction_p50": sat,
         "saturated_fraction_p95": sat}
    for k in list(r):
        if k.endswith(("_p50", "_p95")):
            r[f"{k}_lo"], r[f"{k}_hi"] = r[k], r[k]
    return r


def _pairs(a="BC", b="BSMC"):
    # b's knee error detectably smaller: b wins
    return [{"scenario": "s", "controller_a": a, "controller_b": b, "metric": "rms_knee_deg", "diff_p50": 0.5,
             "diff_lo": 0.3, "diff_hi": 0.7, "p_value": 0.004, "p_holm": 0.008, "n": 8, "runs": 8, "diverged_a": 0,
             "diverged_b": 0}]


def test_the_winner_sentence_says_what_it_costs_in_torque_rate():
    from kneelab.compare import report_md

    rows = [_row("BC", 2.0, 374.0), _row("BSMC", 1.5, 1234.2, torque=12.5)]
    md = report_md("t", rows, 8, "plants", _pairs())
    line = next(x for x in md.splitlines() if "is the best here" in x)
    assert "**BSMC** is the best here" in line
    assert "torque rate 3.3x BC's (1.23e+03 against 374 N m/s)" in line and "RMS torque 1.2x BC's" in line
    # the same trade-off is not said again in the pair's bullet
    assert md.count("3.3x BC's") == 1
    # a winner that costs no more: said so, from the numbers
    md = report_md("t", [_row("BC", 2.0, 374.0), _row("BSMC", 1.5, 300.0)], 8, "plants", _pairs())
    line = next(x for x in md.splitlines() if "is the best here" in x)
    assert "not higher than BC on torque rate, RMS torque or saturation" in line and "x BC's" not in line
    # a flipped comparison (the ratio taken the wrong way round) would fail here
    rows = [_row("BC", 2.0, 1000.0), _row("BSMC", 1.5, 500.0)]
    assert "torque rate" not in next(x for x in report_md("t", rows, 8, "p", _pairs()).splitlines() if "best here" in x).split(
        "not higher")[0].split("controller. ")[1]


def test_a_saturating_winner_is_said_to_saturate():
    from kneelab.compare import tradeoff

    s = tradeoff(_row("A", 1.0, 10.0, sat=0.02), [_row("B", 2.0, 10.0, sat=0.0)])
    assert s == "It pays for it with a median saturated fraction of 0.02 where B's is 0."


def test_the_tracking_figure_says_which_plant():
    from kneelab import scenarios
    from kneelab.compare import plant_note

    sc = scenarios.paper("bc")
    assert "no Monte Carlo draw" in plant_note(sc) and "[model]" in plant_note(sc)
    assert "[plant]" in plant_note(sc.replace(plant=sc.model))


# -- the stability map ---------------------------------------------------------------------------------

def test_the_stability_csv_adds_the_absolute_gamma_per_joint():
    from kneelab import scenarios, stability

    sc = scenarios.paper("abc")  # gamma per link differs: the factor alone does not say the gain
    g0 = stability.scenario_gamma(sc)
    assert g0[0] != g0[1]
    rows = [(200.0, 0.25), (1000.0, 1.23456789), (1e4, float("inf"))]
    lines = stability.csv_text(rows, g0).splitlines()
    assert lines[0] == "control_rate_hz,max_stable_gamma,max_stable_gamma_link1,max_stable_gamma_link2"
    for (rate, f), line in zip(rows, lines[1:], strict=True):
        r, k, g1, g2 = (float(v) for v in line.split(","))
        assert r == rate and k == pytest.approx(f, rel=1e-5)
        assert g1 == pytest.approx(f * g0[0], rel=1e-5) and g2 == pytest.approx(f * g0[1], rel=1e-5)
    assert stability.absolute_gamma(float("inf"), [0.0, 2.0]).tolist() == [0.0, float("inf")]
    fig = stability.plot(rows[:2], "t", g0)
    y = fig.axes[0].get_ylabel()
    assert r"$\gamma$" in y and stability.gamma_text(g0) in y and r"k\,\gamma_i" in y
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["200", "1000"]  # the rates, plain


# -- tune: the convergence figure and the report -------------------------------------------------------

def test_convergence_has_a_title_the_start_cost_and_curves_told_apart():
    from kneelab.tuning.report import convergence_figure, convergence_plot

    rng = np.random.default_rng(0)
    curves = {n: np.minimum.accumulate(rng.uniform(1, 2, (3, 50)), axis=1) for n in ("bat", "gwo", "de", "cmaes", "random")}
    fig = convergence_plot(curves, 2.5, "BC: best cost")
    ax = fig.axes[0]
    assert ax.get_title() == "BC: best cost"
    start = [ln for ln in ax.lines if np.all(np.asarray(ln.get_ydata()) == 2.5)]
    assert len(start) == 1 and "start" in start[0].get_label()
    opt = [ln for ln in ax.lines if ln not in start]
    styles = [(ln.get_color(), str(ln._unscaled_dash_pattern), ln.get_marker()) for ln in opt]  # the dashes as drawn
    assert len(opt) == 5
    for i in range(3):
        assert len({s[i] for s in styles}) == 5  # colour, line style and marker each differ
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert all(any(t.startswith(n) for t in legend) for n in curves) and any("start" in t for t in legend)
    assert convergence_figure(curves, 2.5, "t", "svg").lstrip().startswith(b"<?xml")


def _summary(finals, tracking=(0.0927, 0.0914), rate=(300.0, 400.0), gains=None):
    gains = gains or {"c1": 9.0, "c2": 9.0, "c3": 9.0, "c4": 9.0}
    part = {"cost": [1.0, 1.1], "tracking": list(tracking), "torque": [5.0, 5.0], "torque_rate": list(rate),
            "saturation": [0.0, 0.0], "diverged": [0, 0]}
    return {"controller": "backstepping", "optimizers": list(finals), "budget": 300, "seeds": 3, "popsize": 20,
            "runs_per_evaluation": 1, "cost_weights": {"tracking": 1.0, "torque_rate": 1e-4},
            "bounds": [{"name": n, "low": 1, "high": 50, "scale": "log"} for n in gains],
            "start": {"gains": gains, "cost": 1.1}, "best": {"optimizer": "bat", "seed": 0, "cost": 1.0, "gains": gains,
                                                            "on_bound": []},
            "training": part, "holdout": None, "final_best_cost": finals}


@pytest.fixture(scope="module")
def paper_problem():
    from pathlib import Path

    from kneelab.tuning.problem import load_problem

    return load_problem(Path(__file__).resolve().parents[1] / "examples" / "tuning" / "paper-bc.toml")


def test_the_tune_report_says_too_few_seeds_once(paper_problem):
    from kneelab.tuning.report import report_md

    finals = {n: [1.0 + 0.01 * i, 1.1 + 0.01 * i, 1.2 + 0.01 * i] for i, n in enumerate(("bat", "gwo", "de", "cmaes"))}
    finals["random"] = [2.0, 2.1, 2.2]
    md = report_md(_summary(finals), paper_problem)
    assert md.count("cannot reach p < 0.05") == 1 and md.count("3 and 3 seeds") == 1
    assert md.count("too few seeds for a test") == 4


def test_the_tune_report_says_plainly_when_the_tuned_gains_track_worse(paper_problem):
    from kneelab.tuning.report import report_md

    finals = {"bat": [1.0, 1.0, 1.0], "random": [1.5, 1.6, 1.7]}
    md = report_md(_summary(finals), paper_problem)
    assert ("**The tuned gains track worse than the start on the training runs** (0.0927 against 0.0914 rad, +1.4 %): "
            "they win only on torque rate (300 against 400 N m/s).") in md
    better = report_md(_summary(finals, tracking=(0.09, 0.0914)), paper_problem)
    assert "track worse" not in better


def test_table_ii_is_named_only_when_the_start_gains_are_the_papers(paper_problem):
    from kneelab import AdaptiveBackstepping, Backstepping
    from kneelab.tuning.report import report_md, table2_name

    assert table2_name(Backstepping((9, 9, 9, 9))) == "BC" and table2_name(Backstepping((9, 9, 9, 10))) is None
    assert table2_name(AdaptiveBackstepping((11, 12, 15, 20))) == "ABC" and table2_name(Backstepping((11, 12, 15, 20))) is None
    finals = {"bat": [1.0], "random": [1.5]}
    assert "the paper's Table II gains for BC" in report_md(_summary(finals), paper_problem)
    other = SimpleNamespace(**{k: getattr(paper_problem, k) for k in ("path", "training", "draws", "diverged_cost")},
                            controller=Backstepping((20, 20, 20, 20)), n_runs=paper_problem.n_runs, _set=paper_problem._set)
    md = report_md(_summary(finals), other)
    assert "not the paper's Table II gains" in md and "Table II gains for" not in md


# -- --format on the figure-writing commands ------------------------------------------------------------

def test_tune_and_stability_map_write_svg_with_format_svg(tmp_path, capsys):
    from pathlib import Path

    from kneelab.cli import main

    root = Path(__file__).resolve().parents[1]
    text = (root / "examples" / "tuning" / "paper-bc.toml").read_text().replace("duration = 10.0", "duration = 0.3")
    text = text.replace("popsize = 30", "popsize = 5")
    (tmp_path / "bc.toml").write_text(text)
    assert main(["tune", str(tmp_path / "bc.toml"), "--optimizer", "random", "--budget", "5", "--seeds", "1",
                 "--out", str(tmp_path / "t"), "--format", "svg", "--quiet"]) == 0
    svg = (tmp_path / "t" / "convergence.svg").read_bytes()
    assert svg.lstrip().startswith(b"<?xml") and b"<svg" in svg[:2000] and not (tmp_path / "t" / "convergence.png").exists()
    assert "`convergence.svg`" in (tmp_path / "t" / "report.md").read_text()
    p = tmp_path / "s.toml"
    p.write_text("[controller]\ntype = 'adaptive-backstepping'\ngamma = [2, 0.5]\n[[disturbance]]\ntype = 'constant'\n"
                 "value = [1.212, 0.5843]\n[simulation]\nduration = 0.5\n")
    assert main(["stability-map", str(p), "--rates", "1000", "--out", str(tmp_path / "m"), "--format", "svg"]) == 0
    assert (tmp_path / "m" / "stability.svg").read_bytes().lstrip().startswith(b"<?xml")
    head, row = (tmp_path / "m" / "stability.csv").read_text().splitlines()
    assert head.startswith("control_rate_hz,max_stable_gamma,")
    _rate, k, g1, g2 = (float(v) for v in row.split(","))
    assert g1 == pytest.approx(2 * k, rel=1e-5) and g2 == pytest.approx(0.5 * k, rel=1e-5)
    with pytest.raises(SystemExit):
        main(["stability-map", str(p), "--out", str(tmp_path / "x"), "--format", "jpg"])


def test_convergence_is_on_a_linear_cost_axis_over_a_narrow_range():
    from kneelab.tuning.report import convergence_plot

    narrow = {"bat": np.array([[0.2, 0.1, 0.09]]), "random": np.array([[0.3, 0.15, 0.12]])}
    assert convergence_plot(narrow, 0.15).axes[0].get_yscale() == "linear"
    wide = {"bat": np.array([[50.0, 1.0, 0.09]])}
    assert convergence_plot(wide, 0.15).axes[0].get_yscale() == "log"


def test_compare_writes_its_figures_in_the_format_asked(tmp_path):
    from pathlib import Path

    from kneelab.cli import main

    root = Path(__file__).resolve().parents[1]
    text = (root / "examples" / "scenarios" / "paper-bc.toml").read_text().replace("duration = 10.0", "duration = 0.3")
    (tmp_path / "a.toml").write_text(text)
    (tmp_path / "suite.toml").write_text('[suite]\nscenarios = ["a.toml"]\nseeds = 2\n[[controller]]\nlabel = "BC"\n'
                                         'type = "backstepping"\n[[controller]]\ntype = "pid"\n[uncertainty]\nm2 = 0.2\n')
    assert main(["compare", str(tmp_path / "suite.toml"), "--out", str(tmp_path / "o"), "--format", "pdf", "--quiet"]) == 0
    names = {p.name for p in (tmp_path / "o").iterdir()}
    assert {"box_rms_knee_deg.pdf", "box_rms_torque_Nm.pdf", "box_rms_torque_rate_Nm_s.pdf", "tracking_a.pdf"} <= names
    assert not [n for n in names if n.endswith(".png")]
    assert (tmp_path / "o" / "tracking_a.pdf").read_bytes().startswith(b"%PDF")
    assert "`box_*.pdf`, `tracking_*.pdf`" in (tmp_path / "o" / "report.md").read_text()


def test_a_bad_figure_format_is_refused_before_any_work(tmp_path):
    from kneelab.compare import compare
    from kneelab.tuning.tune import tune

    with pytest.raises(ConfigError, match="'gif' is not one of png, pdf, svg"):
        compare(tmp_path / "no-such-suite.toml", tmp_path / "o", fmt="gif")
    with pytest.raises(ConfigError, match="'tiff' is not one of png, pdf, svg"):
        tune(tmp_path / "no-such-file.toml", tmp_path / "t", fmt="tiff")
    assert not (tmp_path / "o").exists() and not (tmp_path / "t").exists()

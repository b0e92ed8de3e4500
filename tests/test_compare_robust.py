"""kneelab compare reports what it cannot draw: a scenario in which every run diverges is counted in
summary.csv, pairs.csv and report.md and its figures are still written (no log scale of
non-positive data, no box for no data); and ``[uncertainty]`` perturbs the scenario's own
``[plant]``, not the paper's default leg."""

import contextlib
import csv
import io
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import kneelab
from kneelab.cli import main
from kneelab.compare import compare
from kneelab.report import figures

ROOT = Path(__file__).resolve().parents[1]
BC = ROOT / "examples" / "scenarios" / "paper-bc.toml"
PNG = b"\x89PNG\r\n\x1a\n"


def _read(path):
    return list(csv.DictReader(io.StringIO(Path(path).read_text())))


def _cli(*argv):
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        return main([*map(str, argv)]), err.getvalue()


def _scenario(path: Path, duration=0.5, torque_limit=None, max_velocity=None, plant=""):
    text = BC.read_text().replace("duration = 10.0", f"duration = {duration}")
    if torque_limit is not None:
        text = text.replace("torque_limit = 100.0", f"torque_limit = {torque_limit}")
    if max_velocity is not None:
        text = text.replace("[simulation]\n", f"[simulation]\nmax_velocity = {max_velocity}\n")
    path.write_text(text + plant)
    return path


def _diverging_suite(tmp_path, seeds=6):
    """ok.toml: the paper's scenario, every run completes; inv.toml: the inverted leg held with 2 N m,
    which falls past 5 rad/s in every run (a diverged run)."""
    _scenario(tmp_path / "ok.toml")
    _scenario(tmp_path / "inv.toml", duration=1.5, torque_limit=2.0, max_velocity=5.0)
    suite = tmp_path / "suite.toml"
    suite.write_text(f'[suite]\nname = "falls"\nscenarios = ["ok.toml", "inv.toml"]\nseeds = {seeds}\n'
                     '[[controller]]\nlabel = "BC"\ntype = "backstepping"\n[[controller]]\ntype = "pid"\n'
                     '[uncertainty]\nm2 = 0.2\nseed = 3\n')
    return suite


def test_a_scenario_where_every_run_diverges_is_a_result_not_a_crash(tmp_path):
    suite = _diverging_suite(tmp_path)
    out = tmp_path / "o"
    code, err = _cli("compare", suite, "--out", out, "--quiet")
    assert code == 0, err
    rows = {(r["scenario"], r["controller"]): r for r in _read(out / "summary.csv")}
    assert len(rows) == 4
    for c in ("BC", "pid"):
        inv, ok = rows[("inv", c)], rows[("ok", c)]
        assert (inv["runs"], inv["diverged"]) == ("6", "6")
        assert inv["rms_knee_deg_p50"] == "" and inv["rms_knee_deg_p50_lo"] == "" and inv["rms_knee_deg_p95_hi"] == ""
        assert (ok["runs"], ok["diverged"]) == ("6", "0") and float(ok["rms_knee_deg_p50"]) > 0
    runs = _read(out / "runs.csv")
    assert sum(r["status"] == "diverged" for r in runs) == 12
    assert all(r["status"] == "diverged" for r in runs if r["scenario"] == "inv")
    pairs = [p for p in _read(out / "pairs.csv") if p["scenario"] == "inv"]
    assert pairs and all(p["n"] == "0" and p["diff_p50"] == "" and p["p_holm"] == "" for p in pairs)
    assert all((p["diverged_a"], p["diverged_b"], p["runs"]) == ("6", "6", "6") for p in pairs)
    report = (out / "report.md").read_text()
    inv_part = report.split("## inv")[1].split("## Files")[0]
    assert "- BC: 6 of 6 runs diverged" in inv_part and "- pid: 6 of 6 runs diverged" in inv_part
    assert "No two controllers both completed 2 or more of the same plants here" in inv_part and "is better than" not in inv_part
    ok_part = report.split("## ok")[1].split("## inv")[0]
    # 6 plants, 2 comparisons (knee and thigh): the least Holm p is 2 x 2/64 = 0.0625, and report.md says so
    assert "least Holm-adjusted p-value the Wilcoxon test can give is 0.062" in ok_part and "at least 7 seeds" in ok_part
    for name in ("box_rms_knee_deg.png", "box_rms_torque_Nm.png", "box_rms_torque_rate_Nm_s.png", "tracking_inv.png",
                 "tracking_ok.png"):
        assert (out / name).read_bytes().startswith(PNG), name


def _panel_texts(ax):
    return [t.get_text() for t in ax.texts]


def test_boxes_draw_what_can_be_drawn():
    data = {
        "all diverged": [("A", np.array([])), ("B", np.array([np.nan, np.inf]))],
        "zeros": [("A", np.array([0.0, 0.0, 0.0])), ("B", np.array([1.0, 2.0]))],
        "negative": [("A", np.array([-1.0, 0.5])), ("B", np.array([]))],
        "positive": [("A", np.array([1.0, 3.0, np.nan])), ("B", np.array([0.1, 0.2]))],
    }
    fig = figures.boxes(data, "x", {"all diverged": {"A": (4, 4), "B": (4, 4)}, "negative": {"B": (2, 2)}})
    axes = dict(zip(data, fig.axes, strict=True))
    assert [axes[k].get_yscale() for k in data] == ["linear", "linear", "linear", "log"]
    assert _panel_texts(axes["all diverged"]) == ["all 4 runs diverged", "all 4 runs diverged"]
    assert _panel_texts(axes["negative"]) == ["all 2 runs diverged"] and _panel_texts(axes["positive"]) == []
    assert _panel_texts(figures.boxes({"s": [("A", np.array([]))]}, "x").axes[0]) == ["no finite run"]
    ticks = [t.get_text() for t in axes["all diverged"].get_xticklabels()]
    assert ticks == ["A\n4/4 diverged", "B\n4/4 diverged"]
    assert [t.get_text() for t in axes["positive"].get_xticklabels()] == ["A", "B"]
    assert figures.to_png(fig).startswith(PNG)
    # a box per controller with data, at its own position
    assert len(axes["negative"].lines) > 0 and len(axes["all diverged"].lines) == 0


def test_the_torque_figure_takes_a_diverged_run():
    t = np.linspace(0, 1, 11)
    tau = np.zeros((11, 2))
    tau[:5] = [[1.0, -2.0]]
    tau[5:] = np.nan
    fig = figures.torque({"fell": SimpleNamespace(t=t, tau=tau)}, 1, 100.0)
    lo, hi = fig.axes[0].get_ylim()
    assert math.isfinite(lo) and math.isfinite(hi) and lo < -2.0 < hi
    assert figures.to_png(fig).startswith(PNG)
    fig = figures.torque({"never": SimpleNamespace(t=t, tau=np.full((11, 2), np.nan))}, 0, 100.0)
    assert figures.to_png(fig).startswith(PNG)


@pytest.mark.parametrize("where", ["suite", "scenario"])
def test_uncertainty_perturbs_the_scenarios_own_plant(tmp_path, where):
    """A scenario whose [plant] has twice the paper's shank mass, with a zero-width [uncertainty]
    (in the suite, or in the scenario): every compare run is that plant's run, not the paper leg's."""
    unc = "[uncertainty]\nm2 = 0.0\nI2 = 0.0\nseed = 5\n"
    plant = "\n[plant]\nscale = { m2 = 2.0 }\n"
    _scenario(tmp_path / "heavy.toml", plant=plant + (unc if where == "scenario" else ""))
    suite = tmp_path / "suite.toml"
    suite.write_text('[suite]\nscenarios = ["heavy.toml"]\nseeds = 2\n[[controller]]\ntype = "backstepping"\n'
                     'gains = [9, 9, 9, 9]\nform = "per-link"\n' + (unc if where == "suite" else ""))
    out = compare(suite, tmp_path / "o")
    sc = kneelab.load_scenario(_scenario(tmp_path / "heavy-run.toml", plant=plant))
    paper = kneelab.load_scenario(_scenario(tmp_path / "paper-run.toml"))
    assert sc.true_plant.params.m2 == 2 * paper.true_plant.params.m2
    own, default = kneelab.simulate(sc), kneelab.simulate(paper)
    want = np.degrees(own.rms_error)
    assert len(out["runs"]) == 2
    for r in out["runs"]:
        assert r["plant_m2"] == sc.true_plant.params.m2 and r["plant_I2"] == sc.true_plant.params.I2
        got = np.array([r["rms_q1_deg"], r["rms_q2_deg"]])
        np.testing.assert_allclose(got, want, rtol=1e-9)
        # and not the paper plant's run (the old behaviour): the heavier shank tracks visibly worse
        assert np.all(np.abs(got / np.degrees(default.rms_error) - 1) > 0.05)

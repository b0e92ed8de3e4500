"""kneelab benchmark: every controller tuned alike (kneelab tune), then judged on held-out runs
(kneelab compare's machinery); bad input refused before anything is written; same bits, resume."""

import csv
import json
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

import kneelab
from kneelab.cli import main
from kneelab.errors import ConfigError
from kneelab.tuning.benchmark import DEFAULT_BOX, default_bounds, load_benchmark

SCENARIO = """[model]
gravity = 'down'
actuated = 'knee'
[reference]
type = 'gait'
speed = '{speed}'
[[disturbance]]
type = 'gait-moment'
speed = '{speed}'
[sensors]
position_noise = 0.0005
[simulation]
duration = 0.4
control_period = 0.002
"""

SUITE = """[suite]
name = "tiny"
scenarios = ["walk.toml"]
seeds = 2
[[controller]]
label = "PID"
type = "pid"
[[controller]]
label = "BC"
type = "backstepping"
[uncertainty]
distribution = "uniform"
m2 = 0.2
seed = 1
[tuning]
popsize = 8
holdout = ["fast.toml"]
holdout_draws = 3
{extra}
[tuning.bounds.BC]
c3 = [1.0, 60.0]
c4 = [1.0, 60.0]
"""


def suite(tmp_path, extra="", text=None):
    (tmp_path / "walk.toml").write_text(SCENARIO.format(speed="free"))
    (tmp_path / "fast.toml").write_text(SCENARIO.format(speed="fast"))
    f = tmp_path / "suite.toml"
    f.write_text(text if text is not None else SUITE.format(extra=extra))
    return f


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_same_seeds_same_bytes_and_every_controller_given_and_tuned(tmp_path, capsys):
    f = suite(tmp_path)
    for out in ("a", "b"):
        assert main(["benchmark", str(f), "--budget", "16", "--seeds", "2", "--out", str(tmp_path / out), "--quiet"]) == 0
    said = capsys.readouterr().out
    assert "total time" in said and "[2/2] tuning BC" in said
    for name in ("summary.csv", "pairs.csv", "gains.csv", "runs.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    summ = rows(tmp_path / "a" / "summary.csv")
    assert {(r["controller"], r["scenario"]) for r in summ} == {
        (c, s) for c in ("PID given", "PID tuned", "BC given", "BC tuned") for s in ("walk-other-draws", "fast")}
    assert all(r["runs"] == "3" for r in summ)
    # the tuned gains are tune's best, and the given ones the suite's
    g = rows(tmp_path / "a" / "gains.csv")
    for label in ("PID", "BC"):
        best = json.loads((tmp_path / "a" / "tune" / label / "summary.json").read_text())["best"]["gains"]
        assert {r["gain"]: float(r["tuned"]) for r in g if r["controller"] == label} == best
    assert {r["gain"] for r in g if r["controller"] == "BC"} == {"c3", "c4"}
    assert [float(r["given"]) for r in g if r["controller"] == "PID"] == [76.1, 380.0, 5.07]
    assert {r["bounds"] for r in g if r["controller"] == "PID"} == {"default"}
    # tuning pays on held-out runs for BC at Table II's gains (knee RMS ~20 deg given, a few tuned)
    med = {(r["controller"], r["scenario"]): float(r["rms_knee_deg_p50"]) for r in summ}
    assert med[("BC tuned", "fast")] < 0.5 * med[("BC given", "fast")]
    assert "How the controllers were tuned" in (tmp_path / "a" / "report.md").read_text()


def test_held_out_draws_differ_from_the_training_draws(tmp_path):
    b = load_benchmark(suite(tmp_path))
    (label, train), = b.problems[0][1].training
    held = dict(b.holdout)
    h = held["walk-other-draws"]
    assert h.seed == train.seed + 1 and h.uncertainty.seed == train.uncertainty.seed + 1
    assert held["fast"].uncertainty.seed == train.uncertainty.seed + 1
    assert [lb for lb, _ in b.holdout] == ["walk-other-draws", "fast"] and b.holdout_draws == 3


def test_default_bounds_box_each_gain_of_the_knee():
    pid = kneelab.PID()
    b = default_bounds(pid, knee_only=True)
    assert b == {k: [v / DEFAULT_BOX, v * DEFAULT_BOX] for k, v in (("kp2", 76.1), ("ki2", 380.0), ("kd2", 5.07))}
    both = default_bounds(pid, knee_only=False)
    assert set(both) == {"kp1", "kp2", "ki1", "ki2", "kd1", "kd2"}  # no derivative cut-off (a filter's, in Hz)
    assert set(default_bounds(kneelab.AdaptiveBackstepping(), True)) == {"c3", "c4", "gamma2"}
    assert set(default_bounds(kneelab.AdaptiveBackstepping(gamma=[0.0, 0.0]), True)) == {"c3", "c4"}
    fsm = default_bounds(kneelab.controllers.ImpedanceFSM(), True)
    # the four phases' stiffness and damping; not the equilibria (rad) nor the thresholds (rad, rad/s, s)
    assert set(fsm) == {f"stiffness{i}" for i in range(1, 5)} | {f"damping{i}" for i in range(1, 5)}
    assert set(default_bounds(kneelab.controllers.BacksteppingSlidingMode(), True)) == {"c3", "c4", "k2", "observer_gain2"}
    assert all(type(v) is float for lo_hi in fsm.values() for v in lo_hi)


@pytest.mark.parametrize("text, match", [
    ("[suite]\nname = 'x'\nscenarios = ['walk.toml']\n[tuning]\npopsize = 8\n", "at least one \\[\\[controller\\]\\]"),
    (SUITE.format(extra='objectives = ["tracking", "effort"]'), "names 'effort', which is not a part of the cost"),
    (SUITE.format(extra="") + "[tuning.bounds.SMC]\nk2 = [1.0, 10.0]\n", "tuning.bounds.SMC names no \\[\\[controller\\]\\] label; the labels are PID, BC"),
    (SUITE.format(extra="").replace("c4 = [1.0, 60.0]", "c9 = [1.0, 60.0]"), "has no gain 'c9'"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, text, match):
    import re

    f = suite(tmp_path, text=text)
    out = tmp_path / "out"
    assert main(["benchmark", str(f), "--budget", "16", "--seeds", "1", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(match, err), err
    assert not out.exists()


def test_a_budget_below_one_generation_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["benchmark", str(suite(tmp_path)), "--budget", "5", "--seeds", "1", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--budget 5 is below one population of 8" in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_multiple_objectives_need_nsga2(tmp_path, capsys):
    f = suite(tmp_path, extra='objectives = ["tracking", "torque"]')
    out = tmp_path / "out"
    assert main(["benchmark", str(f), "--optimizer", "cmaes", "--budget", "16", "--seeds", "1", "--out", str(out), "--quiet"]) == 2
    assert "--optimizer nsga2" in capsys.readouterr().err
    assert not out.exists()


def _evals(db):
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1) as c:
            return c.execute("SELECT COUNT(*) FROM evals").fetchone()[0]
    except sqlite3.Error:
        return 0


def test_sigkill_midway_then_resume_gives_the_same_files(tmp_path):
    """A multi-objective benchmark (NSGA-II: pareto.csv too), killed in its first tuning, resumed."""
    f = suite(tmp_path, extra='objectives = ["tracking", "torque"]')
    args = ["benchmark", str(f), "--budget", "48", "--seeds", "2", "--quiet"]
    ref = tmp_path / "ref"
    assert main([*args, "--out", str(ref)]) == 0
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "kneelab", *args, "--out", str(out)]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    db = out / "tune" / "PID" / "tuning.sqlite"
    t0 = time.monotonic()
    while _evals(db) < 24 and p.poll() is None and time.monotonic() - t0 < 300:
        time.sleep(0.02)
    if p.poll() is not None:
        pytest.fail("the benchmark finished before it could be killed; raise the budget")
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert 0 < _evals(db) < 2 * 48 and not (out / "summary.csv").exists()
    r = subprocess.run([*cmd, "--resume"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for name in ("summary.csv", "pairs.csv", "pareto.csv", "gains.csv"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    par = rows(ref / "pareto.csv")
    assert {r["controller"] for r in par} == {"PID", "BC"}
    assert [r["chosen"] for r in par if r["controller"] == "PID"].count("1") == 1
    # without --resume, a folder holding the logs is refused
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 2 and "--resume" in r.stderr


@pytest.mark.slow
def test_the_readme_benchmark_command_runs_as_written(tmp_path):
    """The README's `kneelab benchmark` line, run as written (in a scratch folder): every controller
    of paper-aim given and tuned, on every held-out scenario, with the paired comparisons."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    line = next(x for x in (root / "README.md").read_text().splitlines() if x.startswith("kneelab benchmark "))
    args = [str(root / a) if a.startswith("examples/") else a for a in line.split("#")[0].split()[1:]]
    r = subprocess.run([sys.executable, "-m", "kneelab", *args, "--quiet"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / args[args.index("--out") + 1]
    rows = list(csv.DictReader((out / "summary.csv").read_text().splitlines()))
    labels = {row["controller"] for row in rows}
    assert len(labels) == 14 and all(f"{c} tuned" in labels and f"{c} given" in labels for c in ("BC", "ABC", "PID", "FSM"))
    assert {"walk-knee-very-slow", "walk-knee-very-fast"} <= {row["scenario"] for row in rows}
    assert (out / "pairs.csv").read_text().startswith("scenario,controller_a,controller_b,metric,diff_p50,diff_lo,diff_hi,p_value,p_holm")


def test_the_figure_format_reaches_compare_and_every_tuning(tmp_path, capsys):
    """benchmark --format svg: compare's box plots and each tuning's convergence are SVG; a bad format
    is one line, exit 2, before anything is written."""
    f = suite(tmp_path)
    assert main(["benchmark", str(f), "--budget", "8", "--seeds", "1", "--out", str(tmp_path / "o"), "--quiet", "--format", "svg"]) == 0
    o = tmp_path / "o"
    assert list(o.glob("box_*.svg")) and not list(o.glob("*.png"))
    for label in ("PID", "BC"):
        assert b"<svg" in (o / "tune" / label / "convergence.svg").read_bytes()[:400]
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:  # argparse's choices: its exit code
        main(["benchmark", str(f), "--budget", "8", "--seeds", "1", "--out", str(tmp_path / "bad"), "--format", "gif"])
    assert exc.value.code == 2
    assert "gif" in capsys.readouterr().err and not (tmp_path / "bad").exists()
    from kneelab.tuning.benchmark import benchmark

    with pytest.raises(ConfigError, match="gif"):  # the API checks it too, before any work
        benchmark(f, tmp_path / "bad", budget=8, seeds=1, fmt="gif")
    assert not (tmp_path / "bad").exists()

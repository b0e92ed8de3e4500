"""Tuning: the search space, the cost against independent metrics, the log, resume after SIGKILL,
the problem's fingerprint, the dask backend, and the CLI's refusals."""

from __future__ import annotations

import contextlib
import io
import re
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import kneelab
from kneelab.engine.notice import strip_notice
from kneelab.errors import ConfigError
from kneelab.provenance import content
from kneelab.tuning.problem import load_problem
from kneelab.tuning.space import SearchSpace
from kneelab.tuning.tune import tune

ROOT = Path(__file__).resolve().parents[1]
PAPER_BC = (ROOT / "examples" / "tuning" / "paper-bc.toml").read_text()


def _deterministic(text):
    """The paper-bc tuning example without its sensor noise and plant draws (one run per evaluation)."""
    out, skip = [], False
    for line in text.splitlines():
        if line.startswith("["):
            skip = line.split("#")[0].strip() in ("[sensors]", "[uncertainty]")
        if skip or line.startswith(("draws =", "holdout_draws =")):
            continue
        out.append(line)
    return "\n".join(out) + "\n"


def short_bc(tmp_path, duration=1.0, tuning_extra="", name="bc.toml", bounds=None, cost=None):
    """The paper-bc tuning example, deterministic and shortened to ``duration`` (tests run fast)."""
    text = _deterministic(PAPER_BC).replace("duration = 10.0", f"duration = {duration}")
    if bounds is not None:
        text = text.replace("bounds = { c1 = [1.0, 50.0], c2 = [1.0, 50.0], c3 = [1.0, 50.0], c4 = [1.0, 50.0] }", f"bounds = {bounds}")
    if cost is not None:
        text = text.split("[tuning.cost]")[0] + "[tuning.cost]\n" + cost + "\n"
    text = text.replace("popsize = 30", "popsize = 10" + tuning_extra)
    p = tmp_path / name
    p.write_text(text)
    return p


# ----------------------------------------------------------------------------- the search space
def test_space_names_map_to_fields_and_back():
    ctrl = kneelab.controllers.AdaptiveBackstepping()
    sp = SearchSpace(ctrl, {"c2": [1.0, 50.0], "gamma2": [0.0, 400.0]})
    assert sp.names == ("c2", "gamma2")
    assert [c.log for c in sp.coords] == [True, False]  # a decade or more from > 0: log; from 0: linear
    V = sp.values(np.array([[0.0, 0.0], [1.0, 1.0], [0.5, 0.25]]))
    assert np.allclose(V, [[1.0, 0.0], [50.0, 400.0], [np.sqrt(50.0), 100.0]])
    p = sp.params(V)
    assert p["gains"].shape == (3, 4) and p["gamma"].shape == (3, 2)
    assert np.array_equal(p["gains"][:, 1], V[:, 0]) and np.all(p["gains"][:, [0, 2, 3]] == [11.0, 15.0, 20.0])
    assert np.array_equal(p["gamma"][:, 1], V[:, 1]) and np.all(p["gamma"][:, 0] == 50.0)
    assert np.allclose(sp.unit(V), [[0, 0], [1, 1], [0.5, 0.25]])
    c = sp.controller(V[2])
    assert c.gains[1] == V[2, 0] and c.gamma[1] == V[2, 1] and c.gains[0] == 11.0


def test_space_per_joint_bounds_of_other_controllers():
    sp = SearchSpace(kneelab.controllers.PID(), {"kp": [[10, 500], [5, 200]], "kd": [1.0, 2.0]})
    assert sp.names == ("kp1", "kp2", "kd1", "kd2")
    assert [(c.low, c.high, c.log) for c in sp.coords] == [(10, 500, True), (5, 200, True), (1, 2, False), (1, 2, False)]
    sp = SearchSpace(kneelab.controllers.Backstepping(), {"gains": [2.0, 40.0]})
    assert sp.names == ("c1", "c2", "c3", "c4")


@pytest.mark.parametrize("bounds, match", [
    ({"c1": [5.0, 5.0]}, "low must be below high"),
    ({"c1": [50.0, 1.0]}, "low must be below high"),
    ({"c9": [1.0, 2.0]}, "no gain 'c9'.*did you mean"),
    ({"kp": [1.0, 2.0]}, "no gain 'kp'"),
    ({"c1": [1.0, 2.0], "gains": [1.0, 2.0]}, "again"),
    ({"c1": [0.0, 2.0]}, "must be > 0"),
    ({"c1": [1.0]}, r"\[low, high\]"),
    ({"c1": [1.0, float("inf")]}, "finite"),
    ({}, "bounds must be a table"),
])
def test_space_refuses_bad_bounds(bounds, match):
    with pytest.raises(ConfigError, match=match):
        SearchSpace(kneelab.controllers.Backstepping(), bounds)


# ----------------------------------------------------------------------------- the cost
def _rms(a):
    return np.sqrt(np.mean(np.asarray(a) ** 2, axis=0))


def test_cost_matches_metrics_from_the_logged_run(tmp_path):
    """The cost of a gain vector, recomputed from simulate()'s logged arrays by numpy."""
    f = short_bc(tmp_path, cost="tracking = 1.0\ntorque = 0.01\ntorque_rate = 1e-3\nsaturation = 2.0")
    f.write_text(f.read_text().replace("torque_limit = 100.0", "torque_limit = 5.0"))  # the thigh saturates, the knee not
    prob = load_problem(f)
    V = np.array([[20.0, 3.0, 12.0, 40.0], [9.0, 9.0, 9.0, 9.0]])
    from kneelab.backends import Backend

    with Backend("local") as be:
        got = prob.evaluate(V, be)
    sc = prob.training[0][1].scenario
    for i, v in enumerate(V):
        r = kneelab.simulate(sc.replace(controller=prob.space.controller(v)))
        e = r.q - r.q_ref
        tracking = float(np.sum(_rms(e)))
        torque = float(np.sum(_rms(r.tau)))
        rate = np.diff(r.tau, axis=0) / sc.control_period
        torque_rate = float(np.sum(_rms(rate)))
        per_joint = np.mean(np.abs(r.tau) >= sc.torque_limit * (1 - 1e-12), axis=0)
        sat = float(np.max(per_joint))
        if i == 0:
            assert per_joint.max() > per_joint.mean() > 0  # the part is the larger joint's, not the mean
        assert got["tracking"][i] == pytest.approx(tracking, rel=1e-9)
        assert got["torque"][i] == pytest.approx(torque, rel=1e-9)
        assert got["torque_rate"][i] == pytest.approx(torque_rate, rel=1e-6)
        assert got["saturation"][i] == pytest.approx(sat, abs=1e-12)
        assert got["cost"][i] == pytest.approx(tracking + 0.01 * torque + 1e-3 * torque_rate + 2.0 * sat, rel=1e-9)


def test_a_diverged_run_costs_the_documented_penalty(tmp_path):
    """Gains far past the sampled loop's limit diverge: a finite penalty above diverged_cost, no crash."""
    text = _deterministic(PAPER_BC).replace("duration = 10.0", "duration = 1.0").replace("control_period = 0.001", "control_period = 0.02")
    text = text.replace("torque_limit = 100.0", "torque_limit = 1e5")  # no saturation to keep it bounded
    text = text.replace("c4 = [1.0, 50.0] }", "c4 = [1.0, 5000.0] }").replace("popsize = 30", "popsize = 4\ndiverged_cost = 500.0")
    p = tmp_path / "div.toml"
    p.write_text(text)
    prob = load_problem(p)
    from kneelab.backends import Backend

    with Backend("local") as be:
        got = prob.evaluate(np.array([[9.0, 9.0, 9.0, 5000.0], [9.0, 9.0, 9.0, 9.0]]), be)
    b = kneelab.simulate_batch(prob.training[0][1].scenario, params={"gains": np.array([[9.0, 9.0, 9.0, 5000.0]])})
    assert not b.success[0]
    ft = b.failure_time[0]
    assert got["diverged"].tolist() == [1, 0]
    assert got["cost"][0] == pytest.approx(500.0 * (2.0 - ft / 1.0))
    assert 500.0 < got["cost"][0] < 1000.0 and got["cost"][1] < 1.0
    assert np.isnan(got["tracking"][0])


def test_monte_carlo_draws_are_common_to_every_candidate(tmp_path):
    """A suite with plant draws and sensor noise: each candidate sees the same runs, so the cost is
    the mean over exactly those runs (checked against simulate_batch directly)."""
    suite = tmp_path / "suite.toml"
    suite.write_text(
        f'[suite]\nscenarios = ["{ROOT / "examples/scenarios/walk-knee-free.toml"}"]\nseeds = 3\n'
        '[[controller]]\ntype = "backstepping"\n'
        '[uncertainty]\nm2 = 0.2\nseed = 4\n'
        '[tuning]\nbounds = { c3 = [2.0, 60.0], c4 = [2.0, 60.0] }\npopsize = 4\nholdout_draws = 2\n'
    )
    prob = load_problem(suite)
    assert prob.draws == 3 and prob.n_runs() == 3 and prob.n_runs("holdout") == 2
    sc = prob.training[0][1].replace(duration=1.0)
    prob.training = [("walk", sc)]
    prob._runs.clear()
    V = np.array([[15.0, 20.0], [30.0, 5.0]])
    from kneelab.backends import Backend

    with Backend("local") as be:
        got = prob.evaluate(V, be)
    plants = sc.uncertainty.draw(sc.model, 3)
    seeds = np.random.SeedSequence(sc.seed).generate_state(3, np.uint32).astype(np.int64)
    for i, v in enumerate(V):
        g = np.array([[9.0, 9.0, v[0], v[1]]] * 3)
        b = kneelab.simulate_batch(sc.scenario, params={"gains": g}, plant=plants, seeds=seeds)
        assert got["tracking"][i] == pytest.approx(float(np.mean(np.sum(b.rms_error, axis=1))), rel=1e-12)
    # the held-out draws are other plants and other noise
    hold = prob._set("holdout")[0]
    assert not np.array_equal(hold[3], seeds[:2]) and hold[2]["m2"][0] != plants["m2"][0]


# ----------------------------------------------------------------------------- tune(), the log, resume
def test_tune_is_deterministic_and_logs_every_evaluation(tmp_path):
    f = short_bc(tmp_path, duration=0.5)
    a = tune(f, tmp_path / "a", optimizers="gwo,random", budget=25, seeds=2)
    b = tune(f, tmp_path / "b", optimizers="gwo,random", budget=25, seeds=2)
    ea, eb = (tmp_path / "a" / "evaluations.csv").read_bytes(), (tmp_path / "b" / "evaluations.csv").read_bytes()
    assert ea == eb and a["best"] == b["best"]
    lines = ea.decode().splitlines()
    assert lines[0] == "optimizer,seed,index,generation,c1,c2,c3,c4,cost,tracking,torque,torque_rate,saturation,diverged"
    assert len(lines) == 1 + 2 * 2 * 25  # budget exact: 25 = 2 generations of 10 and one of 5
    for name in ("best.toml", "report.md", "convergence.png", "convergence.csv", "summary.json", "tuning.sqlite"):
        assert (tmp_path / "a" / name).stat().st_size > 0
    # the best gains as a scenario: it simulates to the logged cost's tracking part
    best = kneelab.load_scenario(tmp_path / "a" / "best.toml")
    r = kneelab.simulate(best)
    assert float(np.sum(_rms(r.q - r.q_ref))) == pytest.approx(a["training"]["tracking"][0], rel=1e-9)
    assert a["training"]["cost"][0] == pytest.approx(a["best"]["cost"], rel=1e-12)
    # the convergence curve is the running minimum of the log, median and range over the seeds
    def costs(seed):
        return [float(x.split(",")[8]) for x in lines[1:] if x.startswith(f"gwo,{seed},")]

    conv = [x.split(",") for x in (tmp_path / "a" / "convergence.csv").read_text().splitlines()[1:] if x.startswith("gwo,")]
    assert len(conv) == 25 and conv[4][1] == "5"
    firsts = [min(costs(0)[:5]), min(costs(1)[:5])]
    assert float(conv[4][2]) == pytest.approx(np.median(firsts), rel=1e-15)
    assert float(conv[4][3]) == min(firsts) and float(conv[4][4]) == max(firsts)
    assert float(conv[-1][3]) == min(min(costs(0)), min(costs(1)))


def test_resume_refuses_another_problem_and_names_what_differs(tmp_path):
    f = short_bc(tmp_path, duration=0.3)
    tune(f, tmp_path / "o", optimizers="random", budget=10, seeds=1)
    before = (tmp_path / "o" / "evaluations.csv").read_bytes()
    with pytest.raises(ConfigError, match="already holds a tuning log"):
        tune(f, tmp_path / "o", optimizers="random", budget=10, seeds=1)
    g = short_bc(tmp_path, duration=0.3, name="g.toml", bounds="{ c1 = [1.0, 40.0], c2 = [1.0, 50.0] }")
    with pytest.raises(ConfigError, match=r"different problem \(bounds differ"):
        tune(g, tmp_path / "o", optimizers="random", budget=10, seeds=1, resume=True)
    with pytest.raises(ConfigError, match=r"optimizers differ"):
        tune(f, tmp_path / "o", optimizers="bat", budget=10, seeds=1, resume=True)
    with pytest.raises(ConfigError, match=r"seeds differ"):
        tune(f, tmp_path / "o", optimizers="random", budget=10, seeds=2, resume=True)
    assert (tmp_path / "o" / "evaluations.csv").read_bytes() == before
    # a resume of a finished run changes nothing
    tune(f, tmp_path / "o", optimizers="random", budget=10, seeds=1, resume=True)
    assert (tmp_path / "o" / "evaluations.csv").read_bytes() == before


RUNNER = """
import sys
from kneelab.tuning.tune import tune
tune(sys.argv[1], sys.argv[2], optimizers=sys.argv[3], budget=int(sys.argv[4]), seeds=2, resume=sys.argv[5] == "1")
"""


def _evals_in(db):
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1) as c:
            return c.execute("SELECT COUNT(*) FROM evals").fetchone()[0]
    except sqlite3.Error:
        return 0


@pytest.mark.parametrize("opt", ["bat", "cmaes"])
def test_sigkill_midway_then_resume_gives_the_same_bits(tmp_path, opt):
    f = short_bc(tmp_path, duration=0.5)
    budget = 200
    ref = tmp_path / "ref"
    tune(f, ref, optimizers=opt, budget=budget, seeds=2)
    out = tmp_path / "killed"
    script = tmp_path / "run.py"
    script.write_text(RUNNER)
    p = subprocess.Popen([sys.executable, str(script), str(f), str(out), opt, str(budget), "0"])
    db = out / "tuning.sqlite"
    t0 = time.monotonic()
    while _evals_in(db) < 40 and p.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.02)
    if p.poll() is not None:
        pytest.fail("the run finished before it could be killed; raise the budget")
    p.send_signal(signal.SIGKILL)
    p.wait()
    n_killed = _evals_in(db)
    assert 0 < n_killed < 2 * budget and n_killed % 10 == 0  # whole generations only (popsize 10)
    assert not (out / "evaluations.csv").exists()
    r = subprocess.run([sys.executable, str(script), str(f), str(out), opt, str(budget), "1"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (out / "evaluations.csv").read_bytes() == (ref / "evaluations.csv").read_bytes()
    assert content(out / "summary.json") == content(ref / "summary.json")  # the same but for its provenance
    assert (out / "best.toml").read_bytes() == (ref / "best.toml").read_bytes()


def test_dask_backend_gives_the_local_result(tmp_path):
    pytest.importorskip("dask.distributed")
    f = short_bc(tmp_path, duration=0.3)
    a = tune(f, tmp_path / "local", optimizers="de", budget=20, seeds=2)
    b = tune(f, tmp_path / "dask", optimizers="de", budget=20, seeds=2, backend="dask")
    assert (tmp_path / "local" / "evaluations.csv").read_bytes() == (tmp_path / "dask" / "evaluations.csv").read_bytes()
    assert a["best"] == b["best"]


def test_a_narrow_box_flags_the_bound_in_the_report(tmp_path):
    """Tracking only, exact model: the best gains sit on the upper bounds, and the report says so."""
    f = short_bc(tmp_path, duration=0.5, bounds="{ c1 = [1.0, 3.0], c2 = [1.0, 3.0], c3 = [1.0, 3.0], c4 = [1.0, 3.0] }",
                 cost="tracking = 1.0")
    s = tune(f, tmp_path / "o", optimizers="cmaes", budget=60, seeds=1)
    g = s["best"]["gains"]
    expect = [f"{k} (high 3)" for k in ("c1", "c2", "c3", "c4") if g[k] >= 3.0 - 0.01 * 2.0]
    assert expect and s["best"]["on_bound"] == expect  # the stiffest gains win: at least one sits on its bound
    assert "**On a bound:**" in (tmp_path / "o" / "report.md").read_text()


# ----------------------------------------------------------------------------- the command line
def _cli(*args):
    """`kneelab ARGS...` in this process, read as a finished process (returncode, stdout, stderr)."""
    from kneelab.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([*map(str, args)])
        except SystemExit as exc:  # argparse's exit
            code = exc.code
    return subprocess.CompletedProcess(["kneelab", *map(str, args)], code, out.getvalue(), err.getvalue())


def test_cli_tune_all_optimizers_then_simulate_the_best(tmp_path):
    f = short_bc(tmp_path, duration=0.3)
    r = _cli("tune", f, "--optimizer", "all", "--budget", "20", "--seeds", "2", "--out", tmp_path / "o", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "best:" in r.stdout
    report = (tmp_path / "o" / "report.md").read_text()
    for n in ("bat", "gwo", "de", "cmaes", "random"):
        assert f"| {n} |" in report
    assert "vs random search" in report
    r = _cli("simulate", tmp_path / "o" / "best.toml", "--out", tmp_path / "sim", "--quiet")
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("edit, args, match", [
    (None, ["--budget", "5"], "below one population of 10"),
    (None, ["--optimizer", "pso"], "--optimizer 'pso' is unknown"),
    (None, ["--seeds", "0"], "--seeds 0 must be"),
    (None, ["--budget", "x"], "not a whole number"),
    (("c1 = [1.0, 50.0]", "c1 = [50.0, 1.0]"), [], "low must be below high"),
    (("c1 = [1.0, 50.0]", "kp = [1.0, 50.0]"), [], "no gain 'kp'"),
    (("[tuning.cost]", "[tuning.cost]\nspeed = 1.0"), [], "unknown cost part"),
    (("popsize = 10", "popsize = 10\nbudget = 4"), [], "unknown key tuning.budget"),
    (("[tuning]", "[tuningx]"), [], "unknown key"),
    (("c1 = [1.0, 50.0]", "c1 = [1e-300, 1e300]"), [], r"c1 = \[1e-300, 1e\+300\]: high / low overflows a float; narrow the range"),
    (("c1 = [1.0, 50.0]", "c1 = [1.0, 1" + "0" * 400 + "]"), [], r"tuning.bounds.c1 = \[1.0, 10+….*too large for a float"),
    (("torque = 0.0", "torque = 1" + "0" * 400), [], r"tuning.cost.torque = 10+… must be a finite weight"),
    (("popsize = 10", "popsize = 10\ndiverged_cost = 1" + "0" * 400), [], r"tuning.diverged_cost = 10+… must be a finite number"),
    (("popsize = 10", "popsize = 10\ndraws = 1" + "0" * 400), [], r"tuning.draws = 10+… must be a whole number from 1 to 10000"),
    (("popsize = 10", "popsize = 10000\ndraws = 10000"), ["--budget", "10000"],
     r"one generation would be 500000000 simulations .*more than the 1000000 one batch holds"),
    (None, ["--budget", "3000000"], r"--budget 3000000 must be a whole number from 1 to 2000000"),
    (None, ["--budget", "1000000", "--seeds", "3"], r"is 3000000 evaluations, more than the 2000000 a tuning keeps in memory"),
])
def test_cli_bad_input_exit_2_and_nothing_written(tmp_path, edit, args, match):
    f = short_bc(tmp_path, duration=0.3)
    if edit:
        f.write_text(f.read_text().replace(*edit))
    out = tmp_path / "o"
    r = _cli("tune", f, "--out", out, "--quiet", *args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert re.search(match, r.stderr), r.stderr
    assert "Traceback" not in r.stderr and len(strip_notice(r.stderr).strip().splitlines()) == 1
    assert not out.exists()


def test_cli_tune_without_tuning_table_says_what_to_add(tmp_path):
    r = _cli("tune", ROOT / "examples" / "scenarios" / "paper-bc.toml", "--out", tmp_path / "o")
    assert r.returncode == 2 and "no [tuning] table" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_cli_interrupt_keeps_the_log_and_says_resume(tmp_path):
    f = short_bc(tmp_path, duration=0.5)
    out = tmp_path / "o"
    p = subprocess.Popen([sys.executable, "-m", "kneelab", "tune", str(f), "--optimizer", "gwo", "--budget", "400", "--seeds", "2",
                          "--out", str(out), "--quiet"], stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while _evals_in(out / "tuning.sqlite") < 20 and p.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    err = p.communicate(timeout=120)[1]
    assert p.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    n = _evals_in(out / "tuning.sqlite")
    assert n >= 20
    r = _cli("tune", f, "--optimizer", "gwo", "--budget", "400", "--seeds", "2", "--out", out, "--quiet", "--resume")
    assert r.returncode == 0, r.stderr
    assert len((out / "evaluations.csv").read_text().splitlines()) == 1 + 800


def test_examples_of_tuning_load_and_evaluate(tmp_path):
    """Every tuning example loads, and one generation of it runs (the full runs are in docs/tuning.md)."""
    for f in sorted((ROOT / "examples" / "tuning").glob("*.toml")):
        text = f.read_text()
        if "[tuning]" not in text:
            continue
        prob = load_problem(f)
        from kneelab.backends import Backend

        with Backend("local") as be:
            got = prob.evaluate(prob.space.start()[None, :], be)
        assert np.all(np.isfinite(got["cost"])) and got["diverged"][0] == 0, f.name


def test_docs_list_every_controllers_bound_names():
    from kneelab.tuning.space import bound_names_table

    text = (ROOT / "docs" / "tuning.md").read_text()
    block = text.split("<!-- bound-names -->\n")[1].split("<!-- /bound-names -->")[0]
    assert block == bound_names_table()


@pytest.mark.parametrize("name", [n for n in kneelab.schema.REGISTRY["controller"] if n != "none"])
def test_every_bound_name_of_every_controller_reaches_the_batch(name):
    """Each element name moves exactly its own element of simulate_batch's params."""
    from kneelab.tuning.space import element_names

    cls = kneelab.schema.REGISTRY["controller"][name]
    ctrl = cls()
    for key, (field, i) in element_names(cls).items():
        base = np.asarray(getattr(ctrl, field), dtype=float)
        lo = float(abs(base[i])) + 1.0
        hi = lo + 1.0
        high = getattr(next(f for f in kneelab.schema.spec_fields(cls) if f.name == field).metadata["spec"], "high", None)
        if high is not None and hi > high:  # a bounded key (the FSM's phase boundaries, in [0, 1)): a box inside its range
            lo, hi = 0.25 * high, 0.5 * high
        sp = SearchSpace(ctrl, {key: [lo, hi]})
        p = sp.params(sp.values(np.array([[0.5]])))
        got = p[field][0]
        others = np.arange(len(base)) != i
        assert list(p) == [field] and np.array_equal(got[others], base[others]), key
        assert got[i] == pytest.approx(lo + 0.5 * (hi - lo), rel=1e-14), key


def test_the_readme_tune_command_runs_as_written(tmp_path):
    """The README's `kneelab tune` line, run as written (in a scratch folder)."""
    text = (ROOT / "README.md").read_text()
    line = next(x for x in text.splitlines() if x.startswith("kneelab tune "))
    args = line.split("#")[0].split()[1:]
    args = [str(ROOT / a) if a.startswith("examples/") else a for a in args]
    r = subprocess.run([sys.executable, "-m", "kneelab", *args, "--quiet"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / args[args.index("--out") + 1]
    report = (out / "report.md").read_text()
    assert "| bat |" in report and "| gwo |" in report and "Table II" in report
    assert len((out / "evaluations.csv").read_text().splitlines()) == 1 + 5 * 3 * 300


def test_versus_random_is_a_real_test():
    from kneelab.tuning.report import versus_random

    v = versus_random({"gwo": [1.0, 1.1, 1.2, 1.3, 1.4], "bat": [5.0, 1.0, 6.0, 2.0, 7.0], "random": [3.0, 3.5, 4.0, 4.5, 5.0]})
    assert v["gwo"][1] == "beats random search" and v["gwo"][0] < 0.05
    assert v["bat"][1] == "does NOT beat random search"
    few = versus_random({"de": [1.0, 1.1, 1.2], "random": [2.0, 2.1, 2.2]})
    assert "cannot reach" in few["de"][1] and few["de"][0] == pytest.approx(0.05)
    assert versus_random({"de": [1.0]})["de"][1].startswith("random search not run")


# ----------------------------------------------------------------------------- the log is untrusted input
class _Marker:
    """Unpickling this runs ``os.system`` (touching a marker file): what a crafted log could do."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.path}",))


def _set_blobs(db, blob):
    with sqlite3.connect(db) as c:
        c.execute("UPDATE state SET blob = ?", (blob,))
    c.close()


def _log_files(out):
    return sorted(p.name for p in out.iterdir() if p.name.startswith("tuning.sqlite"))


def test_a_pickle_in_the_log_is_refused_and_never_run(tmp_path):
    import pickle

    f = short_bc(tmp_path, duration=0.3)
    out = tmp_path / "o"
    tune(f, out, optimizers="random", budget=20, seeds=1)
    probe = tmp_path / "probe"
    pickle.loads(pickle.dumps(_Marker(probe)))  # the payload is live: unpickling it does run the command
    assert probe.exists()
    marker = tmp_path / "marker"
    _set_blobs(out / "tuning.sqlite", pickle.dumps(_Marker(marker)))
    before = (out / "tuning.sqlite").read_bytes()
    with pytest.raises(ConfigError, match=r"state for random seed 0 is not a kneelab optimizer state \(it is a pickle.*"
                                          r"remove the file or choose another --out") as err:
        tune(f, out, optimizers="random", budget=20, seeds=1, resume=True)
    assert "\n" not in str(err.value)
    assert not marker.exists()
    assert (out / "tuning.sqlite").read_bytes() == before and _log_files(out) == ["tuning.sqlite"]


@pytest.mark.parametrize("edit, match", [
    (lambda st: st["algo"]["positions"].update(shape=[3, 3]), r"algo\.positions has shape \[3, 3\], expected \[10, 4\]"),
    (lambda st: st["algo"]["leader_f"].update(dtype="object"), r"algo\.leader_f has dtype 'object'"),
    (lambda st: st.update(popsize=11), r"its popsize 11 is not this run's 10"),
    (lambda st: st.update(n_evals=7), r"n_evals 7 does not follow from 2 generations of 10"),
    (lambda st: st["rng"]["state"].update(inc="os.system"), r"rng\.state\.inc = str is not a whole number"),
    (lambda st: st.update(extra=1), r"the state has keys extra it should not have"),
    (lambda st: st["best_x"]["data"].__setitem__(0, [1]), r"best_x\[0\] is list, not a number"),
])
def test_a_tampered_json_state_is_refused_in_one_line(tmp_path, edit, match):
    import json

    f = short_bc(tmp_path, duration=0.3)
    out = tmp_path / "o"
    tune(f, out, optimizers="gwo", budget=20, seeds=1)
    db = out / "tuning.sqlite"
    with sqlite3.connect(db) as c:
        st = json.loads(c.execute("SELECT blob FROM state").fetchone()[0])
    c.close()
    edit(st)
    _set_blobs(db, json.dumps(st))
    (out / "tuning.lock").unlink()  # a log copied without its lock file: the refusal leaves none either
    with pytest.raises(ConfigError, match=r"state for gwo seed 0 is not a kneelab optimizer state \(.*" + match) as err:
        tune(f, out, optimizers="gwo", budget=20, seeds=1, resume=True)
    assert "\n" not in str(err.value)
    assert not (out / "tuning.lock").exists()


def test_an_old_log_with_pickled_states_is_refused_with_rerun(tmp_path):
    f = short_bc(tmp_path, duration=0.3)
    out = tmp_path / "o"
    tune(f, out, optimizers="random", budget=10, seeds=1)
    with sqlite3.connect(out / "tuning.sqlite") as c:
        c.execute("UPDATE meta SET value = '1' WHERE key = 'schema'")
    c.close()
    with pytest.raises(ConfigError, match="older kneelab that stored optimizer states as pickles.*rerun without --resume"):
        tune(f, out, optimizers="random", budget=10, seeds=1, resume=True)


def test_evaluations_that_disagree_with_the_states_are_refused(tmp_path):
    f = short_bc(tmp_path, duration=0.3)
    out = tmp_path / "o"
    tune(f, out, optimizers="random", budget=20, seeds=1)
    with sqlite3.connect(out / "tuning.sqlite") as c:
        c.execute("DELETE FROM evals WHERE idx >= 15")
    c.close()
    with pytest.raises(ConfigError, match=r"not a consistent tuning log \(15 evaluations of random seed 0, its state says 20\)"):
        tune(f, out, optimizers="random", budget=20, seeds=1, resume=True)
    with sqlite3.connect(out / "tuning.sqlite") as c:
        c.execute("UPDATE evals SET x = X'00' WHERE idx = 3")
    c.close()
    with pytest.raises(ConfigError, match=r"1 evaluation row\(s\) are not"):
        tune(f, out, optimizers="random", budget=20, seeds=1, resume=True)


@pytest.mark.parametrize("sql, match", [
    ("UPDATE evals SET cost = -1e300 WHERE idx = 4", r"evaluation 4 of gwo seed 0 has the lowest cost -1e\+300, but the state's best is"),
    ("UPDATE evals SET cost = 1e999 WHERE idx = 2", r"evaluation 2 of gwo seed 0 has a cost that is not a finite number"),
    ("UPDATE evals SET x = ? WHERE idx = 3", r"evaluation 3 of gwo seed 0 has gains \[7\.0, 0\.5, 0\.5, 0\.5\] outside the bounds"),
    ("UPDATE evals SET generation = 99 WHERE idx = 12", r"evaluation 12 of gwo seed 0 is in generation 99, out of the order 1 \.\. 2"),
])
def test_a_forged_evaluation_row_is_refused_on_resume(tmp_path, sql, match):
    """The log is untrusted: rows that the states do not account for are refused in one line, the
    log left as it was (the issue's forgeries: a cost of -1e300, inf, gains below the bounds, a
    generation out of order)."""
    f = short_bc(tmp_path, duration=0.3)
    out = tmp_path / "o"
    tune(f, out, optimizers="gwo", budget=20, seeds=1)
    with sqlite3.connect(out / "tuning.sqlite") as c:
        c.execute(sql, (np.array([7.0, 0.5, 0.5, 0.5]).astype("<f8").tobytes(),) if "?" in sql else ())
    c.close()
    before = (out / "tuning.sqlite").read_bytes()
    with pytest.raises(ConfigError, match=match) as err:
        tune(f, out, optimizers="gwo", budget=20, seeds=1, resume=True)
    assert "\n" not in str(err.value) and (out / "tuning.sqlite").read_bytes() == before


def test_a_forged_best_is_caught_when_its_gains_are_run_again(tmp_path, monkeypatch):
    """A state and its rows forged together (the best cost lowered in both) pass the row checks;
    the report's re-run of the best gains then refuses the log."""
    import kneelab.tuning.tune as T

    f = short_bc(tmp_path, duration=0.3)
    real = T._check_evals
    monkeypatch.setattr(T, "_check_evals", lambda *a: None)  # as if the forgery were consistent
    out = tmp_path / "o"
    tune(f, out, optimizers="random", budget=10, seeds=1)
    with sqlite3.connect(out / "tuning.sqlite") as c:
        c.execute("UPDATE evals SET cost = cost / 2")
    c.close()
    with pytest.raises(ConfigError, match=r"costs [\d.e+-]+ by the log but [\d.e+-]+ run again: the log was altered"):
        tune(f, out, optimizers="random", budget=10, seeds=1, resume=True)
    assert real is not None


@pytest.mark.parametrize("opt", ["bat", "gwo", "de", "cmaes", "random"])
def test_an_interrupted_run_resumes_to_the_same_bits(tmp_path, opt, monkeypatch):
    """Interrupted after its second generation (in the process), then resumed from the JSON states."""
    from kneelab.tuning import store as store_mod

    f = short_bc(tmp_path, duration=0.3)
    tune(f, tmp_path / "ref", optimizers=opt, budget=45, seeds=2)
    save, calls = store_mod.Store.save_generation, []

    def interrupted(self, rows, states):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(1)
        save(self, rows, states)

    monkeypatch.setattr(store_mod.Store, "save_generation", interrupted)
    with pytest.raises(KeyboardInterrupt):
        tune(f, tmp_path / "o", optimizers=opt, budget=45, seeds=2)
    monkeypatch.setattr(store_mod.Store, "save_generation", save)
    assert _evals_in(tmp_path / "o" / "tuning.sqlite") == 2 * 2 * 10
    tune(f, tmp_path / "o", optimizers=opt, budget=45, seeds=2, resume=True)
    for name in ("evaluations.csv", "summary.json", "best.toml"):
        assert content(tmp_path / "o" / name) == content(tmp_path / "ref" / name), name


def test_a_foreign_sqlite_file_is_refused_and_left_as_it_was(tmp_path):
    f = short_bc(tmp_path, duration=0.3)
    out = tmp_path / "o"
    out.mkdir()
    db = out / "tuning.sqlite"
    with sqlite3.connect(db) as c:
        c.execute("CREATE TABLE notes (t TEXT)")
        c.execute("INSERT INTO notes VALUES ('mine')")
    c.close()
    before = db.read_bytes()
    r = _cli("tune", f, "--optimizer", "random", "--budget", "10", "--seeds", "1", "--out", out, "--quiet", "--resume")
    assert r.returncode == 2 and "is not a readable kneelab tuning log" in r.stderr, r.stderr
    assert len(strip_notice(r.stderr).strip().splitlines()) == 1
    assert db.read_bytes() == before and _log_files(out) == ["tuning.sqlite"]
    assert before[18:20] == b"\x01\x01"  # still a rollback-journal database, not switched to WAL


def test_a_refused_resume_leaves_the_log_byte_for_byte(tmp_path):
    f = short_bc(tmp_path, duration=0.3)
    out = tmp_path / "o"
    tune(f, out, optimizers="random", budget=10, seeds=1)
    before = (out / "tuning.sqlite").read_bytes()
    with pytest.raises(ConfigError, match="seeds differ"):
        tune(f, out, optimizers="random", budget=10, seeds=2, resume=True)
    assert (out / "tuning.sqlite").read_bytes() == before and _log_files(out) == ["tuning.sqlite"]


def test_a_second_tune_into_a_locked_folder_is_refused(tmp_path):
    import fcntl
    import os

    f = short_bc(tmp_path, duration=0.3)
    out = tmp_path / "o"
    out.mkdir()
    fd = os.open(out / "tuning.lock", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # as a running tune holds it
        r = _cli("tune", f, "--optimizer", "random", "--budget", "10", "--seeds", "1", "--out", out, "--quiet")
        assert r.returncode == 2, r.stderr
        assert "another kneelab tune is writing to" in r.stderr and len(strip_notice(r.stderr).strip().splitlines()) == 1
        assert sorted(p.name for p in out.iterdir()) == ["tuning.lock"]
        with pytest.raises(ConfigError, match="another kneelab tune is writing"):
            tune(f, out, optimizers="random", budget=10, seeds=1)
    finally:
        os.close(fd)
    tune(f, out, optimizers="random", budget=10, seeds=1)  # once released, it runs
    assert (out / "evaluations.csv").exists()


def test_two_concurrent_resumes_one_is_refused(tmp_path):
    """Two processes `tune --resume` into one folder: one runs, the other is refused in one line."""
    f = short_bc(tmp_path, duration=0.5)
    out = tmp_path / "o"
    script = tmp_path / "run.py"
    script.write_text(RUNNER)
    a = subprocess.Popen([sys.executable, str(script), str(f), str(out), "gwo", "400", "0"], stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while _evals_in(out / "tuning.sqlite") < 20 and a.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.02)
    assert a.poll() is None, "the first run ended before the second started; raise its budget"
    b = subprocess.run([sys.executable, "-m", "kneelab", "tune", str(f), "--optimizer", "gwo", "--budget", "400", "--seeds", "2",
                        "--out", str(out), "--quiet", "--resume"], capture_output=True, text=True)
    a.send_signal(signal.SIGKILL)
    a.wait()
    assert b.returncode == 2 and "another kneelab tune is writing to" in b.stderr, b.stderr
    assert "IntegrityError" not in b.stderr and len(strip_notice(b.stderr).strip().splitlines()) == 1


# ----------------------------------------------------------------------------- exact fingerprints
def test_resume_refuses_bounds_that_differ_past_the_sixth_digit(tmp_path):
    f = short_bc(tmp_path, duration=0.3, bounds="{ c1 = [1.0, 50.0], c2 = [1.0, 50.0] }")
    tune(f, tmp_path / "o", optimizers="random", budget=10, seeds=1)
    g = short_bc(tmp_path, duration=0.3, name="g.toml", bounds="{ c1 = [1.0, 50.00001], c2 = [1.0, 50.0] }")
    with pytest.raises(ConfigError, match=r"bounds differ.*50\.00001"):
        tune(g, tmp_path / "o", optimizers="random", budget=10, seeds=1, resume=True)
    h = short_bc(tmp_path, duration=0.3, name="h.toml", bounds="{ c1 = [1.0, 50.0], c2 = [1.0, 50.0] }",
                 cost="tracking = 1.0\ntorque_rate = 1.00000001e-4")
    with pytest.raises(ConfigError, match=r"cost differ"):
        tune(h, tmp_path / "o", optimizers="random", budget=10, seeds=1, resume=True)


def _csv_problem(folder, knee_amp=30.0):
    """A tuning scenario whose reference is a user's csv cycle in ``folder`` (a relative path)."""
    folder.mkdir(parents=True, exist_ok=True)
    pct = np.arange(0.0, 101.0, 4.0)
    ph = 2 * np.pi * pct / 100
    rows = ["percent,hip_deg,knee_deg"] + [f"{float(p)!r},{float(20 * np.cos(a))!r},{float(30 + knee_amp * np.sin(a))!r}" for p, a in zip(pct, ph)]
    (folder / "cycle.csv").write_text("\n".join(rows) + "\n")
    text = short_bc(folder, duration=0.3).read_text()
    head, rest = text.split("[reference]")
    rest = rest[rest.index("\n[") + 1:]
    p = folder / "bc.toml"
    p.write_text(head + '[reference]\ntype = "csv"\npath = "cycle.csv"\nperiod = 1.0\n\n' + rest)
    return p


def test_resume_fingerprints_a_csv_reference_by_its_content(tmp_path):
    f = _csv_problem(tmp_path / "a")
    out = tmp_path / "o"
    tune(f, out, optimizers="random", budget=20, seeds=1)
    ref = (out / "evaluations.csv").read_bytes()
    # an edited cycle (the same path) is another problem
    _csv_problem(tmp_path / "a", knee_amp=31.0)
    with pytest.raises(ConfigError, match=r"different problem \(scenarios differ"):
        tune(f, out, optimizers="random", budget=20, seeds=1, resume=True)
    # the same content in a moved folder is the same problem: it resumes (and there is nothing left to do)
    _csv_problem(tmp_path / "a")
    (tmp_path / "a").rename(tmp_path / "moved")
    tune(tmp_path / "moved" / "bc.toml", out, optimizers="random", budget=20, seeds=1, resume=True)
    assert (out / "evaluations.csv").read_bytes() == ref


# ----------------------------------------------------------------------------- up-front checks
@pytest.mark.parametrize("ctrl, bounds, match", [
    ("ImpedanceFSM", {"min_time_in_phase": [0.0, 100.0]},
     r"min_time_in_phase = \[0.0, 100.0\]: the high end 100.0 is outside what impedance-fsm's min_time_in_phase accepts \(.*at most 10"),
    ("ImpedanceFSM", {"stiffness2": [-1.0, 5.0]}, r"stiffness2 = .*must be >= 0"),
    ("Backstepping", {"c1": [1e-300, 1e300]}, r"high / low overflows"),
    ("AdaptiveBackstepping", {"initial_estimate1": [-1e308, 1e308]}, r"high - low overflows"),
    ("AdaptiveBackstepping", {"gamma": [[0.0, 1.0], [-2.0, 1.0]]}, r"tuning.bounds.gamma = \[-2, 1\]: gamma must be >= 0"),
])
def test_space_refuses_bounds_outside_the_keys_own_range(ctrl, bounds, match):
    with pytest.raises(ConfigError, match=match) as err:
        SearchSpace(getattr(kneelab.controllers, ctrl)(), bounds)
    assert "\n" not in str(err.value)


def test_space_accepts_bounds_at_the_ends_of_the_keys_range():
    sp = SearchSpace(kneelab.controllers.ImpedanceFSM(), {"min_time_in_phase": [0.0, 10.0], "stiffness": [0.0, 300.0]})
    assert sp.dim == 5 and np.all(np.isfinite(sp.values(np.array([[0.0] * 5, [1.0] * 5]))))
    sp = SearchSpace(kneelab.controllers.Backstepping(), {"c1": [1e-150, 1e150]})
    assert np.all(np.isfinite(sp.values(np.array([[0.0], [0.5], [1.0]]))))


@pytest.mark.parametrize("workers, match", [(0, "workers 0 must be a whole number from 1 to"), (2.5, "workers 2.5 must be"),
                                            (True, "workers True must be"), (-3, "workers -3 must be"),
                                            (None, "workers None must be"), ("8", "workers '8' must be"),
                                            (object(), "workers <object object at .*> must be")])
def test_tune_refuses_bad_workers_at_once(tmp_path, workers, match):
    f = short_bc(tmp_path, duration=0.3)
    with pytest.raises(ConfigError, match=match):
        tune(f, tmp_path / "o", optimizers="random", budget=10, seeds=1, backend="dask", workers=workers)
    assert not (tmp_path / "o").exists()


def test_tune_takes_numpy_integers_as_documented(tmp_path):
    f = short_bc(tmp_path, duration=0.3)
    a = tune(f, tmp_path / "a", optimizers="de", budget=np.int64(20), seeds=np.int32(2), workers=np.int64(1))
    b = tune(f, tmp_path / "b", optimizers="de", budget=20, seeds=2)
    assert type(a["budget"]) is int and type(a["seeds"]) is int
    for name in ("evaluations.csv", "summary.json"):
        assert content(tmp_path / "a" / name) == content(tmp_path / "b" / name)


def test_a_run_that_fails_before_its_first_generation_leaves_no_log(tmp_path, monkeypatch):
    from kneelab.tuning.problem import Problem

    f = short_bc(tmp_path, duration=0.3)

    def broken(self, V, backend, which="training"):
        raise ConfigError("simulate_batch: a failure the up-front checks did not foresee")

    monkeypatch.setattr(Problem, "evaluate", broken)
    with pytest.raises(ConfigError, match="did not foresee"):
        tune(f, tmp_path / "o", optimizers="random", budget=10, seeds=1)
    assert not [p for p in (tmp_path / "o").iterdir() if p.name.startswith("tuning.sqlite")]
    monkeypatch.undo()
    tune(f, tmp_path / "o", optimizers="random", budget=10, seeds=1)  # a rerun is not blocked


def test_a_suite_of_several_training_scenarios_writes_the_tuned_gains_on_each(tmp_path):
    """best.toml is the first training scenario (and says so); best-<label>.toml holds each of
    them with the tuned gains: simulated, their tracking parts average to the logged cost's."""
    base = (ROOT / "examples/scenarios/paper-bc.toml").read_text().replace("duration = 10.0", "duration = 0.5")
    (tmp_path / "a.toml").write_text(base)
    (tmp_path / "b.toml").write_text(base.replace("[simulation]", "[simulation]\ninitial_state = [0.2, -0.1, 0.0, 0.0]"))
    suite = tmp_path / "suite.toml"
    suite.write_text('[suite]\nscenarios = ["a.toml", "b.toml"]\n[[controller]]\ntype = "backstepping"\n'
                     '[tuning]\nbounds = { c1 = [1.0, 50.0], c2 = [1.0, 50.0], c3 = [1.0, 50.0], c4 = [1.0, 50.0] }\npopsize = 6\n')
    out = tune(suite, tmp_path / "o", optimizers="random", budget=6, seeds=1)
    o = tmp_path / "o"
    gains = tuple(out["best"]["gains"][k] for k in ("c1", "c2", "c3", "c4"))
    tracks = []
    for label, q0 in (("a", (0.0, 0.0)), ("b", (0.2, -0.1))):  # a starts on its reference
        sc = kneelab.load_scenario(o / f"best-{label}.toml")
        assert tuple(np.asarray(sc.controller.gains).tolist()) == gains
        r = kneelab.simulate(sc)
        assert r.q[0] == pytest.approx(q0, abs=1e-12)
        tracks.append(float(np.sum(_rms(r.q - r.q_ref))))
    assert np.mean(tracks) == pytest.approx(out["training"]["tracking"][0], rel=1e-9)
    assert tracks[0] != pytest.approx(tracks[1], rel=1e-3)  # two different runs, not one written twice
    best = (o / "best.toml").read_text()
    assert "the first of 2 training scenarios (a)" in best and "best-a.toml, best-b.toml" in best
    assert (o / "best.toml").read_text().split("\n", 2)[2] == (o / "best-a.toml").read_text().split("\n", 2)[2]
    assert "`best-<scenario>.toml`: on each of the 2 (a, b)" in (o / "report.md").read_text()


def test_tuning_draws_its_plants_around_the_scenarios_own_plant():
    """As compare does: [uncertainty] perturbs the scenario's [plant] (here twice the paper's shank
    mass, zero spread), not the nominal [model] the controller keeps."""
    from kneelab.tuning.problem import _draws
    from kneelab.uncertainty import Uncertainty

    base = kneelab.scenarios.paper("bc")
    heavy = kneelab.TwoLinkLeg(base.model.params.replace(m2=2 * base.model.params.m2), gravity=base.model.gravity_convention)
    ex = kneelab.Experiment(base.replace(plant=heavy), uncertainty=Uncertainty(spreads={"m2": 0.0, "I2": 0.0}, seed=5))
    plants, _ = _draws(ex, 3, 0)
    assert np.all(plants["m2"] == heavy.params.m2) and heavy.params.m2 != base.model.params.m2

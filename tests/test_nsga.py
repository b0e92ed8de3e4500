"""NSGA-II (pymoo's, behind kneelab's ask/tell protocol): it finds ZDT1's front, and resumes bit for bit."""

import numpy as np
import pytest
from pymoo.indicators.hv import HV
from pymoo.problems import get_problem
from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

import kneelab
from kneelab.errors import ConfigError
from kneelab.provenance import content
from kneelab.tuning.optimizers import (MULTI_OBJECTIVE, StateError, make_optimizer, optimizer_from_state, state_from_json,
                                       state_to_json)

ZDT1 = get_problem("zdt1", n_var=10)
REF = np.array([1.1, 1.1])
#: ZDT1's true front (f2 = 1 - sqrt(f1)) against (1.1, 1.1): 0.8714 (pymoo's HV of its 100-point front)
TRUE_HV = HV(ref_point=REF)(ZDT1.pareto_front())
BUDGET, POP = 4000, 40  # 100 generations of 40


def drive(seed, name="nsga2", interrupt=()):
    """Run on ZDT1; at generation g in ``interrupt`` the optimizer goes through JSON and is rebuilt."""
    o = make_optimizer(name, 10, POP, BUDGET, seed)
    allF, g = [], 0
    while not o.done:
        X = o.ask()
        if g in interrupt:  # interrupted between ask and tell: the pending points come back too
            o = optimizer_from_state(state_from_json(state_to_json(o.get_state())))
        F = ZDT1.evaluate(X)
        o.tell(X, F if name in MULTI_OBJECTIVE else F.sum(axis=1))
        allF.append(F)
        g += 1
        if g - 1 in interrupt:  # and after a tell
            o = optimizer_from_state(state_from_json(state_to_json(o.get_state())))
    A = np.vstack(allF)
    return o, A


def front_hv(A):
    return HV(ref_point=REF)(A[NonDominatedSorting().do(A, only_non_dominated_front=True)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nsga2_finds_zdt1s_front_to_99_percent_of_its_hypervolume(seed):
    """Budget 4000 (popsize 40): the non-dominated evaluations reach 0.86 (measured 0.867-0.871 over
    seeds 0-4; the true front's is 0.8714); random search with the same budget reaches below 0.03."""
    assert TRUE_HV == pytest.approx(0.8714, abs=1e-4)
    opt, A = drive(seed)
    assert A.shape == (BUDGET, 2) and opt.n_evals == BUDGET
    assert front_hv(A) >= 0.86
    X, F = opt.front()
    assert len(F) > 10 and np.all(np.isin(F, A))


def test_random_search_does_not_reach_it():
    _, A = drive(0, name="random")
    assert front_hv(A) < 0.5


def test_resume_gives_the_same_bits_and_the_same_seed_the_same_run():
    a, A = drive(5)
    b, B = drive(5, interrupt=(0, 1, 17, 60))
    assert A.tobytes() == B.tobytes()
    assert a.X.tobytes() == b.X.tobytes() and a.F.tobytes() == b.F.tobytes()
    assert state_to_json(a.get_state()) == state_to_json(b.get_state())
    c, C = drive(6)
    assert C.tobytes() != A.tobytes()


def test_the_global_random_state_is_untouched():
    np.random.seed(11)
    before = np.random.get_state()[1].copy()
    drive(1)
    assert np.array_equal(np.random.get_state()[1], before)


def test_tell_takes_one_row_of_objectives_per_point():
    o = make_optimizer("nsga2", 3, 8, 16, 0, n_obj=3)
    X = o.ask()
    with pytest.raises(ConfigError, match=r"shape \(8, 3\)"):
        o.tell(X, np.zeros(8))
    o.tell(X, np.r_[np.zeros((7, 3)), [[np.nan, 1.0, 1.0]]])
    assert np.all(np.isfinite(o.F))
    with pytest.raises(ConfigError, match="n_obj"):
        make_optimizer("nsga2", 3, 8, 16, 0, n_obj=1)


def test_a_state_with_a_wrong_population_is_refused():
    o, _ = drive(2)
    st = o.get_state()
    st["algo"]["F"]["shape"] = [len(o.F), 3]
    with pytest.raises(StateError, match="algo.F"):
        optimizer_from_state(st)
    st = o.get_state()
    st["algo"]["X"]["data"][0] = 1.5
    with pytest.raises(StateError, match="outside"):
        optimizer_from_state(st)


# ----------------------------------------------------------------------------- kneelab tune with [tuning] objectives
WALK = """[model]
gravity = 'down'
actuated = 'knee'
[controller]
type = 'pid'
[reference]
type = 'gait'
[[disturbance]]
type = 'gait-moment'
[sensors]
position_noise = 0.0005
[simulation]
duration = 0.4
control_period = 0.002
[tuning]
bounds = { kp2 = [10.0, 400.0], kd2 = [0.5, 30.0] }
popsize = 8
draws = 2
holdout_draws = 0
objectives = ["tracking", "torque"]
"""


def walk(tmp_path, extra=""):
    f = tmp_path / "walk.toml"
    f.write_text(WALK + extra)
    return f


def rows(path):
    import csv

    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_tune_writes_the_front_of_its_evaluations_and_chooses_its_knee(tmp_path):
    from kneelab.tuning.tune import tune

    s = tune(walk(tmp_path), tmp_path / "o", optimizers="nsga2", budget=40, seeds=2)
    ev = [r for r in rows(tmp_path / "o" / "evaluations.csv") if r["diverged"] == "0"]
    par = rows(tmp_path / "o" / "pareto.csv")
    F = np.array([[float(r["tracking"]), float(r["torque"])] for r in ev])
    # independently: a row is on the front iff no stable evaluation dominates it
    dominated = [bool(np.any(np.all(F <= f, axis=1) & np.any(F < f, axis=1))) for f in F]
    front = {(r["seed"], r["index"]) for r, d in zip(ev, dominated) if not d}
    assert {(r["seed"], r["index"]) for r in par} == front and len(front) >= 2
    P = np.array([[float(r["tracking"]), float(r["torque"])] for r in par])
    assert np.all(np.diff(P[:, 0]) >= 0)  # sorted by the first objective
    N = (P - P.min(axis=0)) / (P.max(axis=0) - P.min(axis=0))
    knee = int(np.argmin(N.sum(axis=1)))
    assert [r["chosen"] for r in par].count("1") == 1 and par[knee]["chosen"] == "1"
    best = kneelab.load_scenario(tmp_path / "o" / "best.toml")
    assert best.controller.kp[1] == float(par[knee]["kp2"]) and best.controller.kd[1] == float(par[knee]["kd2"])
    p = s["pareto"]
    assert p["n_front"] == len(par) and p["chosen"]["index"] == int(par[knee]["index"])
    assert p["reference_point"] == [float(F[:, 0].max()), float(F[:, 1].max())]
    assert p["hypervolume"] == pytest.approx(HV(ref_point=np.array(p["reference_point"]))(P), rel=1e-12)
    assert (tmp_path / "o" / "pareto.png").read_bytes()[:4] == b"\x89PNG"
    assert "## Pareto front" in (tmp_path / "o" / "report.md").read_text()


def test_a_torque_cap_chooses_the_best_tracking_under_it(tmp_path):
    from kneelab.tuning.tune import tune

    tune(walk(tmp_path), tmp_path / "free", optimizers="nsga2", budget=40, seeds=1)
    P = rows(tmp_path / "free" / "pareto.csv")
    torques = sorted(float(r["torque"]) for r in P)
    cap = torques[len(torques) // 2]  # a cap half-way along the front
    s = tune(walk(tmp_path, f"torque_cap = {cap!r}\n"), tmp_path / "cap", optimizers="nsga2", budget=40, seeds=1)
    under = [r for r in P if float(r["torque"]) <= cap]
    expect = min(under, key=lambda r: float(r["tracking"]))
    assert s["pareto"]["chosen"]["index"] == int(expect["index"])
    assert "torque_cap" in s["pareto"]["rule"]


def test_an_interrupted_multi_objective_tuning_resumes_to_the_same_bits(tmp_path, monkeypatch):
    from kneelab.tuning import problem as prob
    from kneelab.tuning.tune import tune

    f = walk(tmp_path)
    tune(f, tmp_path / "ref", optimizers="nsga2", budget=48, seeds=2)
    real, calls = prob.Problem.evaluate, []

    def stop_after_three(self, V, backend, which="training"):
        calls.append(which)
        if len(calls) > 3:
            raise KeyboardInterrupt
        return real(self, V, backend, which)

    monkeypatch.setattr(prob.Problem, "evaluate", stop_after_three)
    with pytest.raises(KeyboardInterrupt):
        tune(f, tmp_path / "o", optimizers="nsga2", budget=48, seeds=2)
    monkeypatch.setattr(prob.Problem, "evaluate", real)
    assert not (tmp_path / "o" / "pareto.csv").exists()
    tune(f, tmp_path / "o", optimizers="nsga2", budget=48, seeds=2, resume=True)
    for name in ("evaluations.csv", "pareto.csv", "summary.json", "best.toml"):
        assert content(tmp_path / "o" / name) == content(tmp_path / "ref" / name), name


@pytest.mark.parametrize("extra, opt, match", [
    ("", "cmaes", r"single-objective 'cmaes'.*--optimizer nsga2"),
    ("", "bat,nsga2", r"single-objective 'bat'"),
])
def test_single_objective_optimizers_refuse_objectives(tmp_path, extra, opt, match):
    from kneelab.tuning.tune import tune

    with pytest.raises(ConfigError, match=match):
        tune(walk(tmp_path, extra), tmp_path / "o", optimizers=opt, budget=40, seeds=1)
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


@pytest.mark.parametrize("objectives, cap, match", [
    ('["tracking", "effort"]', "", r"names 'effort'.*tracking, torque, torque_rate, saturation"),
    ('["tracking"]', "", r"has one part"),
    ('["tracking", "tracking"]', "", r"twice"),
    ('"tracking"', "", r"must be a list"),
    ('["tracking", "saturation"]', "torque_cap = 2.0\n", r"must name both"),
    ('["tracking", "torque"]', "torque_cap = -1.0\n", r"torque_cap = -1.0 must be"),
])
def test_bad_objectives_are_one_sentence(tmp_path, objectives, cap, match):
    from kneelab.tuning.problem import load_problem

    f = tmp_path / "w.toml"
    f.write_text(WALK.replace('objectives = ["tracking", "torque"]', f"objectives = {objectives}\n{cap}"))
    with pytest.raises(ConfigError, match=match):
        load_problem(f)


def test_nsga2_without_objectives_is_refused(tmp_path):
    from kneelab.tuning.tune import tune

    f = tmp_path / "w.toml"
    f.write_text(WALK.replace('objectives = ["tracking", "torque"]', ""))
    with pytest.raises(ConfigError, match=r"nsga2 searches a Pareto front; give \[tuning\] objectives"):
        tune(f, tmp_path / "o", optimizers="nsga2", budget=40, seeds=1)


def test_with_several_training_scenarios_each_gets_its_objectives_and_figure(tmp_path):
    from kneelab.tuning.tune import tune

    body = WALK.split("[tuning]")[0].replace("[controller]\ntype = 'pid'\n", "")
    (tmp_path / "free.toml").write_text(body)
    (tmp_path / "fast.toml").write_text(body.replace("type = 'gait'", "type = 'gait'\nspeed = 'fast'").replace(
        "type = 'gait-moment'", "type = 'gait-moment'\nspeed = 'fast'"))
    tuning = WALK.split("[tuning]")[1]
    (tmp_path / "s.toml").write_text("[suite]\nscenarios = ['free.toml', 'fast.toml']\nseeds = 2\n[[controller]]\ntype = 'pid'\n"
                                     "[tuning]" + tuning)
    tune(tmp_path / "s.toml", tmp_path / "o", optimizers="nsga2", budget=24, seeds=1)
    par = rows(tmp_path / "o" / "pareto.csv")
    assert par and {"free:tracking", "fast:torque"} <= set(par[0])
    for r in par:  # equal draws per scenario: the search's objective is the mean of the scenarios'
        for o in ("tracking", "torque"):
            assert float(r[o]) == pytest.approx((float(r[f"free:{o}"]) + float(r[f"fast:{o}"])) / 2, rel=1e-12)
    assert float(par[0]["fast:torque"]) != float(par[0]["free:torque"])
    for lb in ("free", "fast"):
        assert (tmp_path / "o" / f"pareto-{lb}.png").read_bytes()[:4] == b"\x89PNG"


def test_the_pareto_figure_follows_the_figure_format(tmp_path):
    """tune --format svg: pareto.svg (an SVG file) beside convergence.svg, no pareto.png, and the report names it."""
    from kneelab.tuning.tune import tune

    tune(walk(tmp_path), tmp_path / "o", optimizers="nsga2", budget=12, seeds=1, fmt="svg")
    o = tmp_path / "o"
    assert b"<svg" in (o / "pareto.svg").read_bytes()[:400] and (o / "convergence.svg").exists()
    assert not (o / "pareto.png").exists() and not (o / "convergence.png").exists()
    assert "`pareto.svg`" in (o / "report.md").read_text()

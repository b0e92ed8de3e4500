"""One file, one meaning: a Scenario is one run; what wraps it ([uncertainty], [supervisor],
[[fault]]) is an Experiment's, and the API and the CLI read a file the same way."""

import ast
import contextlib
import io
from pathlib import Path

import numpy as np
import pytest

import kneelab
from kneelab.cli import main
from kneelab.errors import ConfigError
from kneelab.runtime import Supervisor
from kneelab.runtime.faults import Fault
from kneelab.schema import ArgumentError

ROOT = Path(__file__).resolve().parents[1]
FAULTS = ROOT / "examples" / "faults"
SCEN = ROOT / "examples" / "scenarios"


def _cli(*argv):
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = main([*map(str, argv)])
    return code, err.getvalue()


@pytest.mark.parametrize("table,named", [("[supervisor]\n", "[supervisor]"),
                                         ('[[fault]]\ntype = "nan"\ntime = 0.5\nduration = 0.1\n', "[[fault]]"),
                                         ("[uncertainty]\nm2 = 0.2\n", "[uncertainty]")])
def test_load_scenario_refuses_what_wraps_a_run_and_names_load_experiment(tmp_path, table, named):
    p = tmp_path / "s.toml"
    p.write_text((SCEN / "paper-bc.toml").read_text() + "\n" + table)
    with pytest.raises(ConfigError) as exc:
        kneelab.load_scenario(p)
    msg = str(exc.value)
    assert named in msg and "kneelab.load_experiment" in msg and "\n" not in msg
    exp = kneelab.load_experiment(p)
    assert isinstance(exp.scenario, kneelab.Scenario) and exp.wrappers() == [{"[supervisor]": "supervisor", "[[fault]]": "faults",
                                                                           "[uncertainty]": "uncertainty"}[named]]
    with pytest.raises(ConfigError, match="experiment_from_dict"):
        import tomllib
        kneelab.scenario_from_dict(tomllib.loads(p.read_text()))


def test_a_plain_file_reads_the_same_both_ways():
    a = kneelab.load_scenario(SCEN / "paper-bc.toml")
    e = kneelab.load_experiment(SCEN / "paper-bc.toml")
    assert e.wrappers() == [] and not e.supervised
    assert kneelab.scenario_to_toml(a) == kneelab.scenario_to_toml(e)
    r, q = kneelab.simulate(a.replace(duration=0.5)), e.replace(duration=0.5).run()
    assert np.array_equal(r.q, q.q) and np.array_equal(r.tau, q.tau)


def test_simulate_refuses_an_experiment_and_names_what_runs_it():
    e = kneelab.load_experiment(FAULTS / "stuck.toml")
    with pytest.raises(ConfigError) as exc:
        kneelab.simulate(e)
    assert "experiment.run()" in str(exc.value) and "supervisor" in str(exc.value)
    with pytest.raises(ConfigError, match="experiment.run"):
        kneelab.simulate_batch(e, seeds=[1, 2])


def test_the_api_runs_what_kneelab_simulate_runs_for_a_supervised_file(tmp_path):
    """stuck.toml through the API (load_experiment + run) gives the CLI's result.csv and events.csv, byte for byte."""
    code, err = _cli("simulate", FAULTS / "stuck.toml", "--out", tmp_path / "o", "--quiet")
    assert code == 0, err
    run = kneelab.load_experiment(FAULTS / "stuck.toml").run()
    assert run.result.to_csv() == (tmp_path / "o" / "result.csv").read_text()
    assert run.events_csv() == (tmp_path / "o" / "events.csv").read_text()
    assert any(e.kind == "stuck" for e in run.events)
    # the unsupervised run of the same file is another run: the supervisor is not a no-op here
    bare = kneelab.simulate(kneelab.load_experiment(FAULTS / "stuck.toml").scenario)
    assert not np.array_equal(bare.tau[-1], run.result.tau[-1])


def test_the_wrapper_fields_are_not_a_scenarios():
    sc = kneelab.scenarios.paper("bc")
    for key, value in (("supervisor", Supervisor()), ("faults", ()), ("uncertainty", None)):
        with pytest.raises(ArgumentError, match=rf"kneelab.Experiment\(scenario, {key}=...\)"):
            kneelab.Scenario(**{key: value})
        with pytest.raises(ArgumentError, match="kneelab.Experiment"):
            sc.replace(**{key: value})


def test_experiment_replace_takes_both_kinds_of_field_and_checks_faults():
    e = kneelab.Experiment(kneelab.scenarios.paper("bc"), supervisor=Supervisor())
    f = Fault(type="nan", time=0.5, duration=0.1)
    e2 = e.replace(duration=1.0, faults=(f,))
    assert e2.scenario.duration == 1.0 and e2.duration == 1.0 and e2.faults == (f,) and e.faults == ()
    assert e2.supervisor is e.supervisor and e2.supervised
    with pytest.raises(ConfigError, match=r"fault\[0\].time = 0.5 s is outside the run"):
        e2.replace(duration=0.4)
    with pytest.raises(ArgumentError, match="Experiment has no field"):
        e.replace(durations=1.0)
    with pytest.raises(ConfigError, match="must be a kneelab.Scenario"):
        kneelab.Experiment("paper-bc")


def test_the_file_written_for_an_experiment_reads_back_with_its_wrappers(tmp_path):
    e = kneelab.load_experiment(FAULTS / "spike.toml")
    p = tmp_path / "back.toml"
    p.write_text(kneelab.scenario_to_toml(e))
    back = kneelab.load_experiment(p)
    assert back.faults == e.faults and back.supervisor == e.supervisor
    assert kneelab.scenario_to_toml(back) == kneelab.scenario_to_toml(e)


def _suite(tmp_path, scenario: Path) -> Path:
    s = tmp_path / "suite.toml"
    s.write_text(f'[suite]\nscenarios = ["{scenario}"]\nseeds = 2\n[[controller]]\ntype = "backstepping"\n')
    return s


def test_compare_refuses_a_supervised_scenario_instead_of_ignoring_it(tmp_path):
    code, err = _cli("compare", _suite(tmp_path, FAULTS / "nan.toml"), "--out", tmp_path / "cmp", "--quiet")
    assert code == 2 and "does not run [supervisor]" in err and "Traceback" not in err
    assert not (tmp_path / "cmp").exists()


def test_stability_map_refuses_a_supervised_scenario(tmp_path):
    code, err = _cli("stability-map", FAULTS / "nan.toml", "--rates", "500,1000", "--out", tmp_path / "sm")
    assert code == 2 and "kneelab stability-map does not run [supervisor]" in err
    assert not (tmp_path / "sm").exists()


def test_tune_refuses_a_supervised_scenario(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text((FAULTS / "nan.toml").read_text() + "\n[tuning]\nbounds = { c3 = [2.0, 60.0] }\n")
    from kneelab.tuning.problem import load_problem

    with pytest.raises(ConfigError, match=r"kneelab tune does not run \[supervisor\]"):
        load_problem(p)


def test_scenario_module_imports_nothing_from_what_wraps_it():
    """The layer rule: scenario.py (a pure run) imports neither runtime/ nor the uncertainty."""
    tree = ast.parse((ROOT / "src" / "kneelab" / "scenario.py").read_text())
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            mods.add("." * node.level + (node.module or ""))
        elif isinstance(node, ast.Import):
            mods.update(a.name for a in node.names)
    assert not {m for m in mods if "runtime" in m or "uncertainty" in m or "experiment" in m}, mods


def test_a_tuning_fingerprint_sees_the_uncertainty_of_the_experiment(tmp_path):
    """The plant draws belong to the Experiment, not the Scenario: a resume must still see a
    changed spread."""
    from kneelab.tuning.problem import load_problem

    src = (ROOT / "examples" / "tuning" / "paper-bc.toml").read_text()
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(src)
    b.write_text(src.replace("m1 = 0.2", "m1 = 0.3"))
    fa, fb = load_problem(a).fingerprint(), load_problem(b).fingerprint()
    assert fa["scenarios"] != fb["scenarios"] and fa["bounds"] == fb["bounds"]

"""Scenario files and the command line: contract keys, validation, exit codes, atomic output."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import kneelab
from kneelab import ConfigError, load_scenario, scenario_from_dict, scenario_to_toml
from kneelab.cli import main
from kneelab.result import CSV_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples" / "scenarios").glob("*.toml"))

ISSUE_EXAMPLE = """
[model]
preset = "paper"
gravity = "up"
[controller]
type = "adaptive-backstepping"
gains = [11, 12, 15, 20]
gamma = [800, 800]
adaptive_law = "lyapunov"
form = "vector"
[reference]
type = "sine"
amplitude = [0.5, 0.5]
frequency = [0.159155, 0.159155]
phase = [0.0, 0.0]
offset = [0.0, 0.0]
[[disturbance]]
type = "constant"
value = [2.0, 1.0]
[simulation]
duration = 10.0
dt = 0.001
control_period = 0.001
torque_limit = 100.0
initial_state = "on-reference"
"""


def test_the_documented_example_file_loads(tmp_path):
    p = tmp_path / "my-scenario.toml"
    p.write_text(ISSUE_EXAMPLE)
    sc = load_scenario(p)
    assert sc.name == "my-scenario" and sc.controller.form == "vector"
    np.testing.assert_array_equal(sc.controller.gamma, [800, 800])
    assert sc.duration == 10.0 and sc.control_period == 0.001


def test_defaults_of_optional_keys():
    sc = scenario_from_dict({"controller": {"type": "adaptive-backstepping", "gains": [11, 12, 15, 20], "gamma": [1, 1]},
                             "reference": {"type": "sine", "amplitude": [0.5, 0.5], "frequency": [0.2, 0.2]},
                             "simulation": {"duration": 1.0, "dt": 0.001}})
    c = sc.controller
    assert c.form == "vector" and c.adaptive_law == "lyapunov"
    assert sc.torque_limit == 100.0 and sc.control_period == sc.dt and sc.initial_state == "on-reference"
    assert sc.disturbances == ()
    np.testing.assert_array_equal(sc.reference.phase, [0, 0])
    np.testing.assert_array_equal(sc.reference.offset, [0, 0])


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_scenarios_load_run_and_round_trip(path):
    sc = load_scenario(path)
    r = kneelab.simulate(sc, throw=False)
    assert r.success, r.message if path.stem != "open-loop-10deg" else True
    again = scenario_from_dict(__import__("tomllib").loads(scenario_to_toml(sc)))
    r2 = kneelab.simulate(again, throw=False)
    assert r.q.tobytes() == r2.q.tobytes()


def test_paper_example_files_are_the_presets():
    for which in ("bc", "abc"):
        a = kneelab.simulate(load_scenario(ROOT / "examples" / "scenarios" / f"paper-{which}.toml"))
        b = kneelab.simulate(kneelab.scenarios.paper(which))
        assert a.q.tobytes() == b.q.tobytes()


BAD = {
    "malformed": ("[model\npreset = 'paper'", "malformed TOML"),
    "unknown-key": ("[controller]\ntype = 'backstepping'\ngains = [9, 9, 9, 9]\ngian = 3", "unknown key controller.gian"),
    "unknown-controller": ("[controller]\ntype = 'fuzzy'", "controller.type = 'fuzzy' is unknown; use one of"),
    "negative-mass": ("[model]\nm1 = -5.28", "model.m1 = -5.28 must be positive"),
    "control-period": ("[simulation]\ndt = 0.001\ncontrol_period = 0.0015", "control_period = 0.0015 s is not an integer multiple"),
    "gravity": ("[model]\ngravity = 'left'", "model.gravity = 'left' is not allowed"),
    "bad-gains": ("[controller]\ntype = 'backstepping'\ngains = [9, 9]", "gains"),
    "bad-state": ("[simulation]\ninitial_state = [1, 2]", "initial_state"),
    "top-level": ("[solver]\nmethod = 'rk45'", "unknown key scenario.solver"),
    "wrong-type": ("[simulation]\nduration = 'long'", "simulation.duration = 'long' is not a number"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_cli_bad_input_one_line_exit_2_no_output(case, tmp_path, capsys):
    text, message = BAD[case]
    p = tmp_path / "bad.toml"
    p.write_text(text)
    out = tmp_path / "out"
    code = main(["simulate", str(p), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_cli_missing_file(tmp_path, capsys):
    code = main(["simulate", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "does not exist" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_cli_as_a_process_has_no_traceback(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[model]\nm2 = 0")
    proc = subprocess.run([sys.executable, "-m", "kneelab.cli", "simulate", str(p), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "model.m2" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "kneelab.cli", "simulate"], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_cli_simulate_writes_result_and_metrics(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["simulate", str(ROOT / "examples" / "scenarios" / "paper-abc.toml"), "--out", str(out)])
    assert code == 0
    header = (out / "result.csv").read_text().splitlines()[0]
    assert header.split(",") == list(CSV_COLUMNS)
    data = np.loadtxt(out / "result.csv", delimiter=",", skiprows=1)
    assert data.shape == (10001, 9)
    m = json.loads((out / "metrics.json").read_text())
    for key in ("rms_error", "max_abs_error", "rms_torque", "saturated_fraction", "success"):
        assert key in m
    assert m["success"] is True
    err = data[:, 1:3] - data[:, 5:7]
    np.testing.assert_allclose(m["rms_error"], np.sqrt(np.mean(err**2, axis=0)), rtol=1e-12)
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []  # no temporary files left


def test_cli_diverging_run_exit_1_and_says_where(tmp_path, capsys):
    p = tmp_path / "fall.toml"
    p.write_text((ROOT / "examples" / "scenarios" / "open-loop-10deg.toml").read_text() + "max_velocity = 2.0\n")
    code = main(["simulate", str(p), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 1 and "diverged at t =" in err
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["success"] is False and m["failure_time"] > 0 and len(m["failure_state"]) == 4


def test_cli_prints_builtin_scenario_toml(capsys):
    assert main(["scenario", "paper-abc"]) == 0
    text = capsys.readouterr().out
    sc = scenario_from_dict(__import__("tomllib").loads(text))
    assert sc.controller.name == "adaptive-backstepping"


def test_load_scenario_error_names_the_file(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("[reference]\ntype = 'square'")
    with pytest.raises(ConfigError, match=r"x\.toml: reference\.type = 'square' is unknown"):
        load_scenario(p)


def test_absurd_duration_is_refused_before_allocating(tmp_path, capsys):
    p = tmp_path / "long.toml"
    p.write_text("[simulation]\nduration = 1e9\ndt = 0.001")
    assert main(["simulate", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "steps is more than" in capsys.readouterr().err

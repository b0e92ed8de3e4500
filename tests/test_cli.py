"""Scenario files and the command line: contract keys, validation, exit codes, atomic output."""

import json
import re
import tomllib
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

def _doc_example() -> str:
    """The example scenario file shown in docs/scenario-files.md (the first ```toml block)."""
    text = (ROOT / "docs" / "scenario-files.md").read_text()
    return re.search(r"```toml\n(.*?)```", text, flags=re.S).group(1)


def test_the_documented_example_file_runs(tmp_path):
    p = tmp_path / "my-scenario.toml"
    p.write_text(_doc_example())
    sc = load_scenario(p)
    assert sc.name == "abc-vector-lyapunov"
    r = kneelab.simulate(sc)
    assert r.success and r.t[-1] == sc.duration
    assert np.all(kneelab.metrics.rms_error(r) < 0.01)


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
    assert r.success, r.message
    if path.stem == "open-loop-10deg":  # the inverted leg falls without control: that file shows it
        assert np.max(np.abs(r.q)) > 1.0
    again = scenario_from_dict(tomllib.loads(scenario_to_toml(sc)), name=sc.name)
    r2 = kneelab.simulate(again, throw=False)
    assert r.x.tobytes() == r2.x.tobytes() and r.tau.tobytes() == r2.tau.tobytes()
    assert scenario_to_toml(again) == scenario_to_toml(sc)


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
    "unknown-controller-key": ("[controller]\ntype = 'pid'\nkp = [1, 2]\nkq = 3", "unknown key controller.kq for type 'pid'"),
    "gain-length": ("[controller]\ntype = 'backstepping'\ngains = [9, 9, 9, 9, 9]", "controller.gains = [9, 9, 9, 9, 9] has 5 values"),
    "plant-scale-zero": ("[plant]\nscale = { m2 = 0 }", "plant.scale.m2 = 0 must be > 0"),
    "plant-scale-negative": ("[plant]\nscale = { I2 = -1.3 }", "plant.scale.I2 = -1.3 must be > 0"),
    "plant-both": ("[plant]\nm2 = 3.0\nscale = { m2 = 1.2 }", "plant.m2 and plant.scale.m2 are both given"),
    "actuated": ("[model]\nactuated = 'hip'", "model.actuated = 'hip' is not allowed; use one of 'both', 'knee'"),
    "noise-negative": ("[sensors]\nposition_noise = -0.001", "sensors.position_noise = [-0.001, -0.001] must be >= 0"),
    "velocity-noise-negative": ("[sensors]\nvelocity = 'measured'\nvelocity_noise = [0.1, -1]", "sensors.velocity_noise = [0.1, -1] must be >= 0"),
    "quantization-float": ("[sensors]\nencoder_counts = 4096.5", "sensors.encoder_counts = 4096.5 must be a whole number"),
    "quantization-zero": ("[sensors]\nencoder_counts = 0", "sensors.encoder_counts = 0 must be >= 1"),
    "log-every": ("[simulation]\nlog_every = 0", "simulation.log_every = 0 must be >= 1"),
    "seed-float": ("[simulation]\nseed = 1.5", "simulation.seed = 1.5 must be a whole number"),
    "seed-string": ("[simulation]\nseed = '7'", "simulation.seed = '7' must be a whole number"),
    "velocity-mode": ("[sensors]\nvelocity = 'estimated'", "sensors.velocity = 'estimated' is not allowed"),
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
    header = (out / "result.csv").read_text().splitlines()[0].split(",")
    assert header[:len(CSV_COLUMNS)] == list(CSV_COLUMNS)
    assert header[len(CSV_COLUMNS):] == ["Fhat1", "Fhat2", "y_q1", "y_q2", "y_qd1", "y_qd2"]
    data = np.loadtxt(out / "result.csv", delimiter=",", skiprows=1)
    assert data.shape == (10001, len(header))
    col = {name: data[:, i] for i, name in enumerate(header)}
    np.testing.assert_array_equal(col["F1"], 1.212)
    np.testing.assert_allclose(col["qd1_ref"], 0.5 * np.cos(col["t"]), atol=1e-12)
    m = json.loads((out / "metrics.json").read_text())
    for key in ("rms_error", "max_abs_error", "rms_torque", "saturated_fraction", "success"):
        assert key in m
    assert m["success"] is True
    err = data[:, 1:3] - data[:, 5:7]
    np.testing.assert_allclose(m["rms_error"], np.sqrt(np.mean(err**2, axis=0)), rtol=1e-12)
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []  # no temporary files left
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "report.html", "result.csv", "scenario.toml"]


BUILTIN_AND_EXAMPLES = sorted(kneelab.scenarios.REGISTRY) + [str(p) for p in EXAMPLES]


@pytest.mark.parametrize("which", BUILTIN_AND_EXAMPLES, ids=[Path(w).stem for w in BUILTIN_AND_EXAMPLES])
def test_the_written_scenario_reproduces_result_csv_exactly(which, tmp_path, capsys):
    if which in kneelab.scenarios.REGISTRY:
        src = tmp_path / f"{which}.toml"
        src.write_text(scenario_to_toml(kneelab.scenarios.get(which)))
    else:
        src = Path(which)
    a, b = tmp_path / "a", tmp_path / "b"
    code = main(["simulate", str(src), "--out", str(a)])
    assert main(["simulate", str(a / "scenario.toml"), "--out", str(b)]) == code
    assert (a / "result.csv").read_bytes() == (b / "result.csv").read_bytes()
    assert (a / "scenario.toml").read_text() == (b / "scenario.toml").read_text()
    resolved = tomllib.loads((a / "scenario.toml").read_text())
    for table in ("model", "controller", "reference", "sensors", "simulation"):
        assert table in resolved  # every default made explicit
    assert {"seed", "log_every", "control_period", "initial_state"} <= set(resolved["simulation"])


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
    assert sc.controller.type_name == "adaptive-backstepping"


def test_load_scenario_error_names_the_file(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("[reference]\ntype = 'square'")
    with pytest.raises(ConfigError, match=r"x\.toml: reference\.type = 'square' is unknown"):
        load_scenario(p)


def test_absurd_duration_is_refused_before_allocating(tmp_path, capsys):
    p = tmp_path / "long.toml"
    p.write_text("[simulation]\nduration = 1e9\ndt = 0.001")
    assert main(["simulate", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "log_every" in capsys.readouterr().err


def test_the_key_tables_in_the_docs_are_generated_from_the_registry():
    text = (ROOT / "docs" / "scenario-files.md").read_text()
    section = text.split("<!-- keys -->\n", 1)[1].split("<!-- /keys -->", 1)[0]
    assert section == kneelab.keydocs.markdown_tables(), "regenerate with kneelab.keydocs.markdown_tables()"


def test_ctrl_c_while_kneelab_is_still_importing_is_one_line_exit_130():
    """The console script's entry point catches a Ctrl-C that lands inside `import kneelab`."""
    import subprocess
    import sys

    code = (
        "import builtins, sys\n"
        "real = builtins.__import__\n"
        "def imp(name, *a, **k):\n"
        "    if name == 'kneelab.cli':\n"
        "        raise KeyboardInterrupt\n"
        "    return real(name, *a, **k)\n"
        "builtins.__import__ = imp\n"
        "import _kneelab_cli\n"
        "sys.exit(_kneelab_cli.main())\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 130 and p.stderr == "kneelab: interrupted; nothing was written\n", p.stderr


def test_the_console_script_runs_through_the_entry_point():
    import shutil
    import subprocess

    exe = shutil.which("kneelab")
    if exe is None:
        import pytest

        pytest.skip("the kneelab console script is not on PATH")
    text = open(exe).read()
    assert "_kneelab_cli" in text
    p = subprocess.run([exe, "--version"], capture_output=True, text=True)
    assert p.returncode == 0 and p.stdout.startswith("kneelab ")

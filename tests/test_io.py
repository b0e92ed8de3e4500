"""Safe input and output: atomic, interruptible writes; strict JSON; limits; warnings; API checks."""

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import kneelab
from kneelab import ConfigError, LegParams, Scenario, TwoLinkLeg, load_scenario, scenario_from_dict, scenario_to_toml
from kneelab.cli import main
from kneelab.disturbances import Constant
from kneelab.engine.notice import strip_notice

ROOT = Path(__file__).resolve().parents[1]
PAPER_BC = ROOT / "examples" / "scenarios" / "paper-bc.toml"


def test_metrics_json_is_strict_after_a_non_finite_divergence(tmp_path, capsys):
    p = tmp_path / "nan.toml"
    p.write_text("[controller]\ntype = 'backstepping'\n[[disturbance]]\ntype = 'step'\nvalue = 1e308\ntime = 0.5\n"
                 "[simulation]\nduration = 1.0\ntorque_limit = 1e300\n")
    assert main(["simulate", str(p), "--out", str(tmp_path / "o")]) == 1
    text = (tmp_path / "o" / "metrics.json").read_text()
    m = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    assert m["success"] is False and None in m["failure_state"] and "null" in m["failure_state_note"]


def test_a_failure_leaves_the_old_outputs_whole(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["simulate", str(PAPER_BC), "--out", str(out)]) == 0
    before = (out / "result.csv").read_bytes()
    (out / "metrics.json").unlink()
    (out / "metrics.json").mkdir()  # a folder where a file must go
    p = tmp_path / "abc.toml"
    p.write_text((ROOT / "examples" / "scenarios" / "paper-abc.toml").read_text())
    assert main(["simulate", str(p), "--out", str(out)]) == 2
    assert "metrics.json" in capsys.readouterr().err
    assert (out / "result.csv").read_bytes() == before  # not replaced
    assert not [q for q in out.parent.iterdir() if q.name.startswith(".kneelab-tmp-")]


def test_a_file_size_limit_fails_cleanly_naming_the_file(tmp_path):
    out = tmp_path / "o"
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, (100 * 1024, 100 * 1024)); "
            "from kneelab.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.run([sys.executable, "-c", code, "simulate", str(PAPER_BC), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    assert "result.csv" in proc.stderr and "File too large" in proc.stderr and strip_notice(proc.stderr).count("\n") == 1
    assert not out.exists()
    assert not [q for q in tmp_path.iterdir() if q.name.startswith(".kneelab-tmp-")]


def test_a_failing_stdout_stops_before_anything_is_moved_in(tmp_path):
    out = tmp_path / "o"
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "kneelab.cli", "simulate", str(PAPER_BC), "--out", str(out)],
                              stdout=full, stderr=subprocess.PIPE, text=True, timeout=300)
    assert proc.returncode == 1 and "No space left on device" in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


def test_a_killed_runs_temporary_folder_is_removed_by_the_next_run(tmp_path, capsys):
    from kneelab._io import TMP_PREFIX, _key, _short

    out = tmp_path / "o"
    stale = tmp_path / f"{TMP_PREFIX}{_short(out)}~{_key(out)}~999999999~abc0"  # a dead process's
    stale.mkdir()
    (stale / "result.csv").write_text("half")
    alive = tmp_path / f"{TMP_PREFIX}{_short(out)}~{_key(out)}~{os.getpid()}~abc1"  # a running process's: left alone
    alive.mkdir()
    assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path / "o")]) == 0
    assert not stale.exists() and alive.exists()


def test_ctrl_c_exits_130_on_one_line_and_writes_nothing(tmp_path):
    p = tmp_path / "long.toml"
    p.write_text("[controller]\ntype = 'backstepping'\n[simulation]\nduration = 100000.0\nlog_every = 10000\n")
    # the engine compiled and cached (in this process: the cache on disk is what the child reads)
    assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path / "warm"), "--quiet"]) == 0
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "kneelab.cli", "simulate", str(p), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # interrupt once the run is well under way (past the imports: about 0.7 s of CPU), however
    # loaded the machine is: the child's CPU time from /proc
    tick = os.sysconf("SC_CLK_TCK")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        if (int(fields[11]) + int(fields[12])) / tick > 2.0:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert strip_notice(err) == "kneelab: interrupted; nothing was written\n"  # it may be compiling: said on a cold cache
    assert not out.exists()


def test_outputs_respect_the_umask(tmp_path, capsys):
    old = os.umask(0o022)
    try:
        assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path / "o")]) == 0
    finally:
        os.umask(old)
    for f in (tmp_path / "o").iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o644, f


@pytest.mark.parametrize("out", ["", "  "])
def test_an_empty_out_is_refused(out, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", str(PAPER_BC), "--out", out]) == 2
    assert "--out is empty" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_memory_is_estimated_and_refused_above_the_budget(tmp_path, capsys):
    p = tmp_path / "long.toml"
    p.write_text("[controller]\ntype = 'backstepping'\n[simulation]\nduration = 20000.0\n")
    # 2.5 GiB of logs (result.csv is written in chunks, so the logs are what counts): above 2G
    assert main(["simulate", str(p), "--out", str(tmp_path / "o"), "--max-memory", "2G"]) == 2
    err = capsys.readouterr().err
    assert "needs about" in err and "GiB" in err and "log_every" in err and "--max-memory" in err
    assert not (tmp_path / "o").exists()
    sc = load_scenario(p)
    from kneelab.cli import estimate_bytes

    assert estimate_bytes(sc) > sc.memory_bytes() > 20_000_000 * 17 * 8  # logs plus the writer's buffers
    assert main(["simulate", str(p), "--out", str(tmp_path / "o"), "--max-memory", "nonsense"]) == 2
    assert "is not a size" in capsys.readouterr().err


def test_suspicious_input_warns_once_and_is_recorded(tmp_path, capsys):
    p = tmp_path / "late.toml"
    p.write_text("[controller]\ntype = 'backstepping'\n[reference]\ntype = 'sine'\nfrequency = 600.0\n"
                 "[[disturbance]]\ntype = 'step'\nvalue = 1.0\ntime = 5.0\n[simulation]\nduration = 1.0\n")
    main(["simulate", str(p), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert err.count("warning:") == 2 and "Nyquist" in err and "never acts" in err
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert len(m["warnings"]) == 2


# -- the API validates its arguments -------------------------------------------------------------
@pytest.mark.parametrize("call,match", [
    (lambda: LegParams.paper().replace(m1=10**400), "m1"),
    (lambda: LegParams(m1=np.float32(5.0), m2=np.int64(2), I1=0.03, I2=0.03, L1=0.3, L2=0.3, r1=0.2, r2=0.2, g=True), "g"),
    (lambda: kneelab.scenarios.paper("bc").replace(foo=1), "no field 'foo'"),
    (lambda: kneelab.scenarios.paper("bc").replace(disturbances=Constant(1.0)), "tuple of disturbances"),
    (lambda: kneelab.scenarios.paper("bc").replace(controller=kneelab.Backstepping), "instance"),
    (lambda: load_scenario(None), "file path"),
    (lambda: kneelab.Backstepping(model="x"), "controller.model"),
    (lambda: TwoLinkLeg().mass_matrix([1, 2, 3]), "shape"),
    (lambda: TwoLinkLeg().mass_matrix([np.nan, 0]), "finite"),
    (lambda: kneelab.simulate(kneelab.scenarios.paper("bc"), engine="fast"), "engine"),
    (lambda: kneelab.Sensors(encoder_counts=4096.0), "encoder_counts"),
    (lambda: Scenario(seed=-1), "seed"),
    (lambda: Scenario(log_every=True), "log_every"),
])
def test_public_functions_refuse_bad_arguments_with_config_error(call, match):
    with pytest.raises(ConfigError, match=match):
        call()


def test_numpy_scalars_are_numbers():
    c = kneelab.Backstepping(gains=[np.int64(9), np.float32(9), 9.0, np.float64(9)])
    assert c.gains.dtype == float and c.gains.tolist() == [9, 9, 9, 9]
    assert LegParams.paper().replace(m2=np.float32(2.5)).m2 == 2.5


def test_scenario_to_toml_quotes_odd_names_and_paths():
    sc = kneelab.scenarios.paper("bc").replace(name='a "quoted" C:\\temp\\new name', description="line1\nline2")
    import tomllib

    back = scenario_from_dict(tomllib.loads(scenario_to_toml(sc)))
    assert back.name == sc.name and back.description == sc.description


def test_long_runs_show_a_progress_bar_on_a_terminal(monkeypatch, capsys):
    import kneelab.engine as engine

    class TTY:
        def isatty(self):
            return True

        def write(self, s):
            sys.__stderr__.write("")
            TTY.text = getattr(TTY, "text", "") + s

        def flush(self):
            pass

    monkeypatch.setattr(engine, "PROGRESS_STEPS", 1000)
    monkeypatch.setattr(engine, "CHUNK_STEPS", 500)
    monkeypatch.setattr(sys, "stderr", TTY())
    r = kneelab.simulate(kneelab.scenarios.paper("bc").replace(duration=2.0), progress=True)
    assert r.success and "simulating" in TTY.text and "2.00k" in TTY.text


def test_second_red_team_findings(tmp_path, capsys):
    # Controller.step with a state of the wrong length wrote out of bounds: now refused
    c = kneelab.BacksteppingSlidingMode(model=TwoLinkLeg())
    with pytest.raises(ConfigError, match="state must have 5 values"):
        c.step(0.0, [0.1, 0.2, 0.3, 0.4], [0.0] * 6, [], 0.001)
    with pytest.raises(ConfigError, match="y 4 values"):
        kneelab.PID(model=TwoLinkLeg()).step(0.0, [0.1, 0.2], [0.0] * 6, np.zeros(4), 0.001)
    # Sensors.measure works
    y, s = kneelab.Sensors().measure(0.0, [0.1, 0.2, 0.3, 0.4], kneelab.Sensors().initial_state(np.zeros(4)), 0.001)
    np.testing.assert_array_equal(y, [0.1, 0.2, 0.3, 0.4])
    # a 4301-digit integer and a NUL in a csv path: one line, exit 2
    for text, msg in (("[simulation]\nseed = " + "1" * 4301 + "\n", "malformed TOML"),
                      ('[reference]\ntype = "csv"\npath = "c\\u0000.csv"\n', "reference.path")):
        p = tmp_path / "bad.toml"
        p.write_text(text)
        assert main(["simulate", str(p), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1
    assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path / "o"), "--max-memory", "0.5b"]) == 2
    assert "positive size" in capsys.readouterr().err

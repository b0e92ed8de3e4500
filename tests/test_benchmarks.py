"""The benchmark scripts run (their numbers are read by people, not asserted: machines are noisy).

The default run checks what bench_engine checks before it times anything (``--check``: every C twin
against simulate(), bit for bit), once, in this process; the campaign's check (bench_compare --check)
and the timing modes themselves, run as scripts, are in the slow set (``pytest -m slow``, which CI
runs too)."""

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"


def _bench(name):
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    return importlib.import_module(name)


def test_bench_engine_check_every_c_twin_agrees(capsys):
    code = _bench("bench_engine").main(["--check"])
    out = capsys.readouterr().out
    assert code == 0, out
    # every C twin was checked against kneelab (bit for bit), and agreed
    assert "BC in C vs kneelab" in out and "MISMATCH" not in out, out
    # every built-in controller has its twin, perfect and noisy (controllers that other tests register
    # in this process have none: their lines say so)
    from kneelab.controllers import CONTROLLERS

    builtin = {n for n, c in CONTROLLERS.items() if n != "none" and c.__module__.startswith("kneelab.")}
    lines = [x.split("C twin vs simulate(): ", 1)[1] for x in out.splitlines() if "C twin vs simulate(): " in x]
    mine = [x for x in lines if x.split()[0] in builtin]
    assert len(builtin) == 7 and len(mine) == 14 and all("final state" in x and "no C twin" not in x for x in mine), out


@pytest.mark.slow  # the campaign compiles 18 batch engines of its own; tests/test_compare.py runs compare's checks by default
def test_bench_compare_check_the_campaigns_runs_agree(capsys):
    code = _bench("bench_compare").main(["--seeds", "2", "--check"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "runs                                   84" in out and "84/84 runs the same, 84 rows written" in out, out
    assert "MISMATCH" not in out


@pytest.mark.slow
def test_bench_engine_quick_runs_and_c_agrees():
    p = subprocess.run([sys.executable, str(BENCH / "bench_engine.py"), "--quick"], capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, p.stderr
    assert "simulate() / C" in p.stdout and "start-up" in p.stdout
    # every C twin was checked against kneelab (bit for bit) before it was timed, and agreed
    assert "C twin vs simulate()" in p.stdout and "MISMATCH" not in p.stdout, p.stdout
    assert p.stdout.count("batch / C, per run on all cores") == 14 and "no C twin" not in p.stdout


@pytest.mark.slow
def test_bench_compare_runs():
    p = subprocess.run([sys.executable, str(BENCH / "bench_compare.py"), "--seeds", "2"], capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, p.stderr
    assert "runs                                   84" in p.stdout and "per run (batches) / C run" in p.stdout


@pytest.mark.parametrize("script, args, expect", [
    ("bench_tune.py", ["--rounds", "1", "--iterations", "3", "--agents", "8"], "tuning / C on"),
    ("bench_runtime.py", ["--ticks", "300"], "adaptive-backstepping"),
    ("bench_faults.py", ["--seeds", "1", "--fault-seeds", "1", "--duration", "5"], "controller-error"),
    ("bench_realtime.py", ["--duration", "1"], "kneelab run --realtime"),
    pytest.param("bench_sensors.py", ["--rounds", "1"], "noise + differentiated", marks=pytest.mark.slow),  # 21 engines
    pytest.param("bench_runtime.py", ["--ticks", "300", "--phase"], "the estimator's cost", marks=pytest.mark.slow),
])
def test_the_other_benchmarks_run(script, args, expect):
    p = subprocess.run([sys.executable, str(BENCH / script), *args], capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr
    assert expect in p.stdout

"""The benchmark scripts run (their numbers are read by people, not asserted: machines are noisy)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_bench_engine_quick_runs_and_c_agrees():
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_engine.py"), "--quick"], capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, p.stderr
    assert "simulate() / C" in p.stdout and "start-up" in p.stdout
    # every C twin was checked against kneelab (bit for bit) before it was timed, and agreed
    assert "C twin vs simulate()" in p.stdout and "MISMATCH" not in p.stdout, p.stdout
    assert p.stdout.count("batch / C, per run on all cores") == 14 and "no C twin" not in p.stdout


def test_bench_compare_runs():
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_compare.py"), "--seeds", "2"], capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, p.stderr
    assert "runs                                   84" in p.stdout and "per run (batches) / C run" in p.stdout


@pytest.mark.parametrize("script, args, expect", [
    ("bench_tune.py", ["--rounds", "1", "--iterations", "3", "--agents", "8"], "tuning / C on"),
    ("bench_runtime.py", ["--ticks", "300"], "adaptive-backstepping"),
    ("bench_faults.py", ["--seeds", "1", "--fault-seeds", "1", "--duration", "5"], "controller-error"),
    ("bench_realtime.py", ["--duration", "1"], "kneelab run --realtime"),
])
def test_the_other_benchmarks_run(script, args, expect):
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), *args], capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr
    assert expect in p.stdout

"""Long runs' output: the time and peak memory of `kneelab simulate` writing result.csv or result.npz.

    python benchmarks/bench_output.py [--duration 1000] [--rounds 3] [--scenario FILE]
    python benchmarks/bench_output.py --check [--duration 2]

The run: examples/scenarios/paper-abc.toml (or --scenario) at its 1 kHz with full logs, its duration
set to --duration. Each format's command runs in a fresh process (``python -m kneelab.cli simulate
... --format F``), once to warm the caches (the engine's and the CSV formatter's compiled code) and
then --rounds times; printed: the median wall-clock time of the command (interpreter start-up and
imports included), its CPU time (user + system: steadier than the wall clock on a busy machine),
its peak resident memory (``os.wait4``'s ``ru_maxrss`` of that process) and the
file's size, and the same for the run alone (``--format npz`` minus the writing is not measurable
from outside, so "run alone" is a process that simulates and writes nothing). The issue's targets
for 1000 s are printed beside them; the numbers are read by people, not asserted.

``--check``: a short run written in both formats (in subprocesses), read back with
``kneelab.Result.from_dir``: every array, the state names, the metrics and the outcome must be the
same bits, and result.csv must be the text ``numpy.savetxt(fmt="%.17g")`` gives the table. Prints
"MISMATCH" and returns 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "examples" / "scenarios" / "paper-abc.toml"
TARGETS = {"csv": "<= 4 s, <= 400 MB", "npz": "<= 1.5 s", "run alone": ""}  # the issue's, for a 1000 s run

#: a process that runs the scenario and writes nothing (the floor under both formats)
RUN_ONLY = ("import sys; from kneelab.config import load_experiment; "
            "load_experiment(sys.argv[1]).run(throw=False, progress=False)")


def scenario_file(src: Path, duration: float, folder: Path) -> Path:
    """``src`` with its duration set to ``duration``, written (resolved) into ``folder``."""
    import kneelab

    path = folder / f"bench-{duration:g}s.toml"
    path.write_text(kneelab.scenario_to_toml(kneelab.load_experiment(src).replace(duration=duration)))
    return path


def measure(cmd: list[str], env: dict) -> tuple[float, float, int]:
    """(wall-clock seconds, CPU seconds, peak RSS bytes) of one fresh process running ``cmd``."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, env=env)
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        if p.returncode not in (0, 1):
            err.seek(0)
            raise SystemExit(f"bench_output: {' '.join(cmd[2:5])} failed ({p.returncode}): {err.read().decode()[-500:]}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss * 1024


def simulate_cmd(scenario: Path, out: Path, fmt: str) -> list[str]:
    return [sys.executable, "-m", "kneelab.cli", "simulate", str(scenario), "--out", str(out), "--quiet",
            "--format", fmt]


def timing(args) -> int:
    env = dict(os.environ)
    with tempfile.TemporaryDirectory(dir=args.tmp) as d:
        folder = Path(d)
        sc = scenario_file(Path(args.scenario), args.duration, folder)
        warm = scenario_file(Path(args.scenario), 1.0, folder)
        print(f"kneelab simulate {Path(args.scenario).name} for {args.duration:g} s with full logs; fresh process "
              f"each, medians of {args.rounds}; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
        for fmt in ("csv", "npz"):  # compiled and cached before anything is timed
            measure(simulate_cmd(warm, folder / f"warm-{fmt}", fmt), env)
        rows = {}
        for label in ("run alone", "csv", "npz"):
            walls, cpus, peaks = [], [], []
            for _ in range(args.rounds):
                out = folder / f"out-{label.replace(' ', '-')}"
                cmd = ([sys.executable, "-c", RUN_ONLY, str(sc)] if label == "run alone"
                       else simulate_cmd(sc, out, label))
                wall, cpu, peak = measure(cmd, env)
                walls.append(wall)
                cpus.append(cpu)
                peaks.append(peak)
            size = ""
            if label != "run alone":
                f = out / f"result.{label}"
                size = f"result.{label} {f.stat().st_size / 1e6:6.0f} MB"
            rows[label] = statistics.median(walls), statistics.median(cpus)
            target = f"   (target {TARGETS[label]})" if TARGETS[label] and args.duration == 1000 else ""
            print(f"  {label:10s} {rows[label][0]:6.2f} s (CPU {rows[label][1]:5.2f} s)   peak RSS "
                  f"{max(peaks) / 2**20:5.0f} MiB   {size:22s}{target}")
        extra = {f: (rows[f][0] - rows["run alone"][0], rows[f][1] - rows["run alone"][1]) for f in ("csv", "npz")}
        print("  beyond the run alone: " + ", ".join(f"{f} {w:.2f} s (CPU {c:.2f} s)" for f, (w, c) in extra.items()))
    return 0


def check(args) -> int:
    import numpy as np

    import kneelab

    env = dict(os.environ)
    with tempfile.TemporaryDirectory(dir=args.tmp) as d:
        folder = Path(d)
        sc = scenario_file(Path(args.scenario), args.duration, folder)
        got = {}
        for fmt in ("csv", "npz"):
            measure(simulate_cmd(sc, folder / fmt, fmt), env)
            got[fmt] = kneelab.Result.from_dir(folder / fmt)
        a, b = got["csv"], got["npz"]
        bad = []
        for name in ("t", "q", "qd", "q_ref", "qd_ref", "tau", "disturbance", "controller_state", "measured"):
            x, y = getattr(a, name), getattr(b, name)
            if x.shape != y.shape or not np.array_equal(x.view(np.uint64), y.view(np.uint64)):
                bad.append(name)
        if (a.percent is None) != (b.percent is None) or (
                a.percent is not None and not np.array_equal(a.percent.view(np.uint64), b.percent.view(np.uint64))):
            bad.append("percent")
        for name in ("state_names", "success", "message", "engine"):
            if getattr(a, name) != getattr(b, name):
                bad.append(name)
        if repr(a.stats) != repr(b.stats):
            bad.append("stats")
        import io

        ref = io.StringIO()  # the text the writer has always given: numpy's savetxt
        np.savetxt(ref, b.table(), delimiter=",", header=",".join(b.columns()), comments="", fmt="%.17g")
        if (folder / "csv" / "result.csv").read_text() != ref.getvalue():
            bad.append("result.csv's text")
        rows, cols = a.table().shape
        if bad:
            print(f"csv vs npz, {rows} rows x {cols} columns: MISMATCH in {', '.join(bad)}")
            return 1
        print(f"csv vs npz, {rows} rows x {cols} columns: the same bits (arrays, names, metrics, outcome); "
              "result.csv is savetxt's text")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None, help="seconds of simulated time (default 1000; --check 2)")
    ap.add_argument("--rounds", type=int, default=3, help="timed processes per format (default 3)")
    ap.add_argument("--scenario", default=str(SCENARIO), help="the scenario file (default paper-abc.toml)")
    ap.add_argument("--tmp", default=None, help="where the outputs go (default: the system's temporary folder)")
    ap.add_argument("--check", action="store_true", help="csv and npz of a short run agree, bit for bit; nothing timed")
    args = ap.parse_args(argv)
    if args.duration is None:
        args.duration = 2.0 if args.check else 1000.0
    if not args.duration > 0 or args.rounds < 1:
        ap.error("--duration must be positive and --rounds at least 1")
    return check(args) if args.check else timing(args)


if __name__ == "__main__":
    sys.exit(main())

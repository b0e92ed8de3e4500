"""The walking issue's campaign benchmark: 6 controllers x 7 scenarios x 100 Monte Carlo plants of
10 s at 1 kHz (4,200 runs) through ``kneelab compare``, on both cores; target under 30 s.

    python benchmarks/bench_compare.py [--seeds 100] [--check]

Prints the campaign's wall time (the batches alone, and the whole command with its figures) and
the per-run time as a ratio to the C loop of bench_engine.py (one BC run, measured in this process).

``--check`` times nothing (what the tests run): the campaign's batches once, then ``kneelab compare``
once, and every run of its runs.csv must be the batches' run of that controller, scenario and seed
(the same metrics to the bit); it prints the runs and the rows that agree (a difference is a
MISMATCH) and exits 1 if any did not.
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_engine import CLoop  # noqa: E402

import kneelab  # noqa: E402
from kneelab import compare as cmp  # noqa: E402

SPEEDS = ("very-slow", "slow", "free", "fast", "very-fast")
CONTROLLERS = ("backstepping", "adaptive-backstepping", "pid", "computed-torque", "sliding-mode", "backstepping-sliding-mode")


def suite_files(tmp: Path, seeds: int) -> Path:
    names = []
    for sp in SPEEDS:
        (tmp / f"walk-{sp}.toml").write_text(
            f"[model]\ngravity = 'down'\n[reference]\ntype = 'gait'\nspeed = '{sp}'\n[simulation]\nduration = 10.0\n")
        names.append(f"walk-{sp}.toml")
    (tmp / "knee-load.toml").write_text(
        "[model]\ngravity = 'down'\nactuated = 'knee'\n[reference]\ntype = 'gait'\n[[disturbance]]\ntype = 'gait-moment'\n"
        "[simulation]\nduration = 10.0\n")
    (tmp / "knee-load-noisy.toml").write_text(
        "[model]\ngravity = 'down'\nactuated = 'knee'\n[reference]\ntype = 'gait'\n[[disturbance]]\ntype = 'gait-moment'\n"
        "[sensors]\nposition_noise = 0.0005\nencoder_counts = 16384\n[simulation]\nduration = 10.0\n")
    names += ["knee-load.toml", "knee-load-noisy.toml"]
    ctrl = "".join(f"[[controller]]\ntype = '{c}'\n" for c in CONTROLLERS)
    suite = tmp / "campaign.toml"
    suite.write_text(f"[suite]\nname = 'campaign'\nscenarios = {names!r}\nseeds = {seeds}\n{ctrl}"
                     "[uncertainty]\ndistribution = 'uniform'\nm2 = 0.2\nI2 = 0.2\n")
    return suite


def check(suite: Path, out: Path) -> int:
    """The campaign once through the batches and once through kneelab compare: each of compare's
    runs.csv rows must be the batches' run (the same metrics to the bit). Returns the mismatches."""
    name, scenarios, seeds, controllers, unc = cmp.load_suite(suite)
    jobs, meta = cmp.plan(scenarios, seeds, controllers, unc)
    n = sum(j.n for j in jobs)
    with cmp.Backend("local") as be:
        results = be.run(jobs)
    mine, _ = cmp.runs_rows(results, meta)
    theirs = kneelab.compare.compare(suite, out)["runs"]
    written = (out / "runs.csv").read_text().splitlines()
    same = sum(json.dumps(a) == json.dumps(b) for a, b in zip(mine, theirs, strict=False))  # NaN-aware, floats to the bit; lengths below
    bad = n - same + abs(len(theirs) - n) + abs(len(written) - 1 - n)
    print("kneelab compare, agreement only (--check: nothing is timed)")
    print(f"  runs                                   {n}")
    print(f"  compare's runs.csv vs the batches      {same}/{n} runs the same, {len(written) - 1} rows written"
          + ("  MISMATCH" if bad else ""))
    return bad


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--check", action="store_true", help="the campaign once through the batches and once through compare, "
                    "checked to agree, nothing timed (the tests' mode)")
    args = ap.parse_args(argv)
    if args.check:
        with tempfile.TemporaryDirectory() as d:
            return int(check(suite_files(Path(d), args.seeds), Path(d) / "out") > 0)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        suite = suite_files(tmp, args.seeds)
        c = CLoop(tmp)
        c.run()
        ct = []
        for _ in range(30):
            t0 = time.perf_counter()
            c.run()
            ct.append(time.perf_counter() - t0)
        c_run = float(np.median(ct))
        warm = tmp / "warm"
        warm.mkdir()
        kneelab.compare.compare(suite_files(warm, 1), tmp / "w")  # compile (or load from the cache) first
        name, scenarios, seeds, controllers, unc = cmp.load_suite(suite)
        jobs, meta = cmp.plan(scenarios, seeds, controllers, unc)
        n = sum(j.n for j in jobs)
        t0 = time.perf_counter()
        with cmp.Backend("local") as be:
            be.run(jobs)
        batch = time.perf_counter() - t0
        t0 = time.perf_counter()
        kneelab.compare.compare(suite, tmp / "out")
        whole = time.perf_counter() - t0
    print(f"  runs                                   {n}")
    print(f"  batches alone                          {batch:8.2f} s   target < 30 s: {'ok' if batch < 30 else 'MISSED'}")
    print(f"  kneelab compare, with its figures      {whole:8.2f} s   target < 30 s: {'ok' if whole < 30 else 'MISSED'}")
    print(f"  per run (batches) / C run              {batch / n / c_run:8.2f}x   (C {1e3 * c_run:.3f} ms per 10 s run)")


if __name__ == "__main__":
    sys.exit(main())

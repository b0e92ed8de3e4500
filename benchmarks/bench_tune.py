"""Tuning speed as a ratio against the plain C loop run in the same process (never a timed test).

    python benchmarks/bench_tune.py [--rounds 3] [--iterations 100] [--agents 30] [--dask]

One tuning: the Bat algorithm and the Grey Wolf optimizer, 30 agents x 100 iterations (3,000
evaluations) of Backstepping's c1..c4 on the C loop's scenario (benchmarks/c/loop.c, BC: 10 s at
1 kHz, the paper's leg, constant load), through ``kneelab.tuning`` itself: the optimizer, the
batch engine, the sqlite log (one transaction per generation), and nothing else. The baseline is
3,000 runs of the C loop on the machine's cores, one thread per core (bench_engine.CLoop.run_both),
so that both sides pay for sharing the machine.
Rounds alternate C and tuning; each ratio is the median over the rounds. Target: < 1.2.

Runs that diverge stop early and are cheap, so the number of diverged evaluations is printed too.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_engine import CLoop, bc_scenario  # noqa: E402

TARGET = 1.2


def tuning_file(d: Path) -> Path:
    """The C loop's scenario as a tuning file (written from the Scenario itself)."""
    from kneelab.config import scenario_to_toml

    text = scenario_to_toml(bc_scenario())
    text += "\n[tuning]\nbounds = { c1 = [1.0, 50.0], c2 = [1.0, 50.0], c3 = [1.0, 50.0], c4 = [1.0, 50.0] }\npopsize = {P}\n"
    text += "[tuning.cost]\ntracking = 1.0\ntorque_rate = 1e-4\nsaturation = 1.0\n"
    p = d / "bench-tune.toml"
    p.write_text(text)
    return p


def one_tuning(problem, name, budget, backend, d: Path, k: int):
    from kneelab.tuning.store import Store
    from kneelab.tuning.tune import run_optimizers

    db = d / f"log-{name}-{k}.sqlite"
    t0 = time.perf_counter()
    with Store(db, create=True) as st:
        run_optimizers(problem, [name], budget, 1, backend, st)
        n_div = st.db.execute("SELECT SUM(diverged) FROM evals").fetchone()[0] or 0
        n = st.count()
    dt = time.perf_counter() - t0
    db.unlink()
    return dt, n, n_div


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--agents", type=int, default=30)
    ap.add_argument("--dask", action="store_true", help="also on a 2-worker dask LocalCluster")
    ap.add_argument("--optimizers", default="bat,gwo")
    args = ap.parse_args(argv)
    if min(args.rounds, args.iterations, args.agents) < 1:
        ap.error("--rounds, --iterations and --agents must be at least 1")
    from kneelab.backends import Backend
    from kneelab.tuning.problem import load_problem

    budget = args.agents * args.iterations
    cores = os.cpu_count() or 1
    names = [s for s in args.optimizers.split(",") if s]
    backends = ["local"] + (["dask"] if args.dask else [])
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        c = CLoop(d)
        f = tuning_file(d)
        f.write_text(f.read_text().replace("{P}", str(args.agents)))
        problem = load_problem(f)
        n = problem.training[0][1].n_steps
        print(f"kneelab tune vs plain C: {args.agents} agents x {args.iterations} iterations = {budget} runs of 10 s at "
              f"1 kHz (BC c1..c4), {cores} cores; baseline = {budget} runs of the C loop on {cores} cores (one thread "
              f"each); medians of {args.rounds} alternating rounds")
        for kind in backends:
            with Backend(kind, workers=2) as be:
                problem.evaluate(np.full((2, 4), 9.0), be)  # compile / warm the workers
                for name in names:
                    ratios, times, info = [], [], None
                    for k in range(args.rounds):
                        t0 = time.perf_counter()
                        c.run_both(budget, n)  # the baseline: the same number of C runs on every core
                        c_all = time.perf_counter() - t0
                        dt, nev, ndiv = one_tuning(problem, name, budget, be, d, k)
                        ratios.append(dt / c_all)
                        times.append(dt)
                        info = (nev, ndiv, c_all)
                    r = statistics.median(ratios)
                    ok = "ok" if r < TARGET else "MISSED"
                    print(f"  {name:<4} backend {kind:<6} tuning / C on {cores} cores {r:6.3f}   target < {TARGET}: {ok}  "
                          f"(tuning {statistics.median(times):.2f} s, {budget} C runs {info[2]:.2f} s, {info[0]} evaluations, "
                          f"{info[1]} diverged)")
        c.close()
    print(f"  load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

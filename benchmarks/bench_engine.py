"""Engine speed, as ratios against baselines run in the same process (never a timed test).

    python benchmarks/bench_engine.py [--repeats 200]

Baselines: the same 10 s, 1 kHz BC run in plain C (gcc -O2, benchmarks/c/bc_loop.c), the
pure-Python engine, and scipy's solve_ivp (RK45, rtol 1e-8) with the controller in the
right-hand side. Also: the batch entry point (prange over gain sets, all cores) per run, and
the first-call compile time, cold (empty numba cache) and cached.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
TARGETS = {"compiled / C": 1.5, "batch per run / C": 1.5, "solve_ivp / compiled": 50.0}


def best_of(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def build_c(d):
    exe = Path(d) / "bc_loop"
    subprocess.run(["gcc", "-O2", "-o", str(exe), str(HERE / "c" / "bc_loop.c"), "-lm"], check=True)
    return exe


def c_run(exe, repeats):
    out = subprocess.run([str(exe), str(repeats)], check=True, capture_output=True, text=True).stdout.split()
    return float(out[0]), np.array([float(v) for v in out[1:5]])


def compile_times():
    code = "import kneelab.engine as e; print(e.warmup())"
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        cold = float(subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True).stdout)
        warm = float(subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True).stdout)
    return cold, warm


def solve_ivp_run(sc):
    from scipy.integrate import solve_ivp

    leg, ctrl, ref, F = sc.model, sc.controller, sc.reference, sc.disturbances[0].value

    def rhs(t, x):
        tau = np.clip(ctrl.step(t, x, ref(t), np.zeros(0), 0.0).tau, -100, 100)
        return np.concatenate([x[2:], leg.forward_dynamics(x[:2], x[2:], tau, F)])

    t_eval = np.linspace(0, sc.duration, sc.n_steps + 1)
    return solve_ivp(rhs, (0, sc.duration), sc.x0(), method="RK45", rtol=1e-8, t_eval=t_eval)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--batch", type=int, default=256, help="gain sets in the batch run")
    args = ap.parse_args()

    import kneelab
    from kneelab.engine import _run_compiled, simulate_batch, warmup

    cold, warm = compile_times()
    warmup()
    sc = kneelab.scenarios.paper("bc", form="vector")

    # C and the compiled engine alternate in rounds, so that a slow spell of this shared machine
    # hits both; each keeps its best time
    rounds = 5
    t_c = t_kernel = t_api = np.inf
    with tempfile.TemporaryDirectory() as d:
        exe = build_c(d)
        for _ in range(rounds):
            tc, x_c = c_run(exe, max(1, args.repeats // rounds))
            t_c = min(t_c, tc)
            t_kernel = min(t_kernel, best_of(lambda: _run_compiled(sc), max(1, args.repeats // rounds)))
            t_api = min(t_api, best_of(lambda: kneelab.simulate(sc), max(1, args.repeats // rounds)))
    r = kneelab.simulate(sc)
    same = np.max(np.abs(r.x[-1] - x_c))
    t_py = best_of(lambda: kneelab.simulate(sc, engine="python"), 1)
    t0 = time.perf_counter()
    ivp = solve_ivp_run(sc)
    t_ivp = time.perf_counter() - t0
    ivp_dev = np.max(np.abs(ivp.y[:2].T - r.q))

    rng = np.random.default_rng(0)
    gains = rng.uniform(5, 20, (args.batch, 4))
    simulate_batch(sc, gains[:2])
    t_batch = best_of(lambda: simulate_batch(sc, gains), 3) / args.batch

    ratios = {
        "compiled / C": t_kernel / t_c,
        "simulate() incl. Python overhead / C": t_api / t_c,
        "batch per run / C": t_batch / t_c,
        "solve_ivp / compiled": t_ivp / t_kernel,
        "python engine / compiled": t_py / t_kernel,
    }
    print(f"10 s of BC at 1 kHz (RK4, dt = 1 ms), {os.cpu_count()} cores, numba threads: "
          f"{__import__('numba').get_num_threads()}")
    print(f"  C -O2 baseline           {t_c * 1e3:9.3f} ms   (final state agrees with kneelab to {same:.1e})")
    print(f"  compiled engine          {t_kernel * 1e3:9.3f} ms")
    print(f"  simulate() (API)         {t_api * 1e3:9.3f} ms")
    print(f"  batch, per run           {t_batch * 1e3:9.3f} ms   ({args.batch} gain sets)")
    print(f"  pure-Python engine       {t_py * 1e3:9.1f} ms")
    print(f"  solve_ivp RK45 rtol 1e-8 {t_ivp * 1e3:9.1f} ms   (continuous controller; max |q diff| {ivp_dev:.1e} rad)")
    print(f"  compile: cold {cold:.2f} s, from cache {warm:.2f} s")
    print("ratios:")
    for k, v in ratios.items():
        target = TARGETS.get(k)
        if target is None:
            verdict = ""
        elif k.startswith("solve_ivp"):
            verdict = f"  target >= {target:g}: {'ok' if v >= target else 'MISSED'}"
        else:
            verdict = f"  target <= {target:g}: {'ok' if v <= target else 'MISSED'}"
        print(f"  {k:<38} {v:9.2f}{verdict}")


if __name__ == "__main__":
    main()

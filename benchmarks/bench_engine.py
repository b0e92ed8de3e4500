"""Engine speed as ratios against a plain C loop run in the same process (never a timed test).

    python benchmarks/bench_engine.py [--rounds 60] [--quick] [--check]

The baseline is benchmarks/c/loop.c: the engine's loop (src/kneelab/engine/template.py) for one
10 s run at 1 kHz (RK4 at dt = 1 ms, controller sampled every step with zero-order hold,
saturation at 100 N m, constant load, sine reference, Table I leg), with a C twin of every
built-in controller at its default parameters (C_TWINS), built here with ``cc -O2`` into a shared
library and called through ctypes. Every twin's result, with perfect and with noisy sensors, is
checked against kneelab.simulate on the same scenario before anything is timed (bit for bit; a
difference is printed as a MISMATCH).

The machine may be shared and noisy, so every ratio is measured once per round, round after round
(a slow spell is spread over all of them), C and kneelab alternate within a round (ABBA order),
and each ratio is the median over the rounds of the ratio within a round. The per-round ratios of
the batch lines spread widely on a 2-core VM (up to +-5 % between quartiles), so a batch line
also prints a 95 % confidence interval of its median (order statistics, no assumption on the
spread's shape); with 60 rounds (the default) it was 1-4 points wide here. Printed, one line each:

* simulate() of that run / C: against the C loop that logs every sample as simulate() does (the
  target; the issue's original C loop logged too), and, for context, against the metrics-only
  C loop (kneelab's metrics-only path is simulate_batch);
* simulate_batch per run (--batch runs on all cores) / C's per-run time when it too runs --batch
  runs on all cores (one thread per core), for every registered controller against its C twin
  (NAME_run), with perfect sensors and with noisy ones (NAME_run_noisy: position noise 1 mrad,
  differentiated velocity, the same random stream; ABC with gamma = 10 there, NOISY_KEYS); a
  controller without a twin is timed against BC's and the line says so; a batch in which runs
  diverged is flagged, since a run that stops early is cheap. (On the sine the impedance FSM
  stays in its first phase: its line times the impedance law and the transition tests.);
* for context, the same per-run ratio on one thread on each side (numba.set_num_threads(1)
  against one C thread), for BC: the loop itself, without the two cores' sharing;
* the Python-interpreted engine and scipy's solve_ivp (RK45, rtol 1e-8, continuous controller
  in the right-hand side) / C, for context, over a few rounds;
* start-up: the first simulate() in a fresh process whose cache is warm.

``--check`` runs the agreement checks alone, once each, and times nothing (what the tests run): BC's
C loop against simulate() (final state, logs) and simulate_batch (metrics), then every controller's
twin against simulate(), perfect and noisy, one line each ("C twin vs simulate(): ..."; a difference
is a MISMATCH, a controller without a twin says so); the exit code is 1 if any check failed.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
C_SOURCE = HERE / "c" / "loop.c"
X0 = (0.1, -0.1, 0.0, 0.0)  #: an initial error, so that the controller has something to do
LOAD = (1.212, 0.5843)  #: constant load [N m] (kneelab.scenarios.PAPER_DISTURBANCE)
NOISY = dict(position_noise=1e-3, velocity="differentiated")
#: controller keys for the noisy batches where a default is unstable with NOISY's differentiated
#: velocity: ABC's gamma = 50 is above its sampled limit there (20-30 at 1 kHz, docs/simulation.md)
NOISY_KEYS = {"adaptive-backstepping": dict(gamma=10.0)}
#: Each registered controller's twin in loop.c (the prefix of its entry points NAME_run and NAME_run_noisy),
#: with its default parameters (and NOISY_KEYS with noise) compiled in. A controller without one is
#: compared with BC's loop, and the line says so.
C_TWINS = {"backstepping": "bc", "adaptive-backstepping": "abc", "computed-torque": "ct", "sliding-mode": "smc",
           "backstepping-sliding-mode": "bsmc", "pid": "pid", "impedance-fsm": "imp"}
NACC_C = 14  #: the C loop's accumulator: kneelab's (engine.template.NACC), in the same order
TARGET_SINGLE = 1.1
TARGET_BATCH = 1.0
TARGET_STARTUP = 1.0  #: [s]


def bc_scenario(duration=10.0):
    """The run loop.c hard-codes (its constants are the ones below), with BC."""
    import kneelab
    from kneelab.controllers import Backstepping
    from kneelab.disturbances import Constant
    from kneelab.model import LegParams, TwoLinkLeg
    from kneelab.references import Sine

    return kneelab.Scenario(
        model=TwoLinkLeg(LegParams.paper(), gravity="up"), controller=Backstepping((9.0, 9.0, 9.0, 9.0), form="vector"),
        reference=Sine(amplitude=0.5, frequency=1 / (2 * np.pi)), disturbances=(Constant(LOAD),),
        duration=duration, dt=1e-3, control_period=1e-3, torque_limit=100.0, initial_state=X0, name="bench-bc",
    )


class CLoop:
    """loop.c, compiled now with cc -O2 and loaded into this process. ``ctrl`` names a controller's
    twin in it (C_TWINS' values; default BC's)."""

    def __init__(self, workdir):
        so = Path(workdir) / "loop.so"
        cc = os.environ.get("CC", "cc")
        subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", str(so), str(C_SOURCE), "-lm"], check=True)
        self.lib = lib = ctypes.CDLL(str(so))
        vp, d, lng = ctypes.c_void_p, ctypes.c_double, ctypes.c_long
        self._fn = {}
        for name in C_TWINS.values():
            f, fn = getattr(lib, f"{name}_run"), getattr(lib, f"{name}_run_noisy")
            f.argtypes = [vp, d, d, lng, vp, vp]
            fn.argtypes = [vp, d, d, lng, vp, vp, vp, vp, vp, vp, d, d]
            f.restype = fn.restype = lng
            self._fn[name] = (f, fn)
        lib.bc_run_log.argtypes = [vp, d, d, lng, vp, vp] + [vp] * 6
        lib.bc_run_log.restype = lng
        from kneelab.engine import rng

        self._tables = (rng.KI, rng.WI, rng.FI)  # kneelab's ziggurat tables, shared with the C side
        self._ptrs = tuple(a.ctypes.data for a in self._tables)
        self.sigma, self.a_f = noisy_constants()
        self.x0 = np.array(X0, dtype=float)
        self.acc = np.empty(NACC_C)
        self.out_x = np.empty(4)
        self._head = (self.x0.ctypes.data, LOAD[0], LOAD[1])
        self._tail = (self.acc.ctypes.data, self.out_x.ctypes.data)
        self._logs = {}
        self.cores = os.cpu_count() or 1
        self._pool = None

    def run(self, n_steps=10_000, ctrl="bc"):
        """Metrics only; returns the accumulator (NACC_C) and the final state (4)."""
        self._fn[ctrl][0](*self._head, n_steps, *self._tail)
        return self.acc, self.out_x

    def run_noisy(self, n_steps=10_000, seed=0, ctrl="bc"):
        """Metrics only with NOISY sensors, the stream seeded as kneelab seeds a run with seed32 =
        ``seed``; returns the accumulator and the final state."""
        from kneelab.engine.rng import stream

        st = stream(seed)
        self._fn[ctrl][1](*self._head, n_steps, *self._tail, st.ctypes.data, *self._ptrs, self.sigma, self.a_f)
        return self.acc, self.out_x

    def run_both(self, n_runs, n_steps=10_000, noisy=False, ctrl="bc"):
        """n_runs runs on every core: one thread per core, each with its own buffers, calling the C
        loop (ctypes releases the GIL during the call, so the threads run in parallel). The C side
        of a per-run comparison with the parallel batch: both pay for sharing the machine."""
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(self.cores)
        k = self.cores
        shares = [n_runs // k + (1 if i < n_runs % k else 0) for i in range(k)]
        list(self._pool.map(self._runs, [(m, n_steps, noisy, ctrl) for m in shares]))

    def run_serial(self, n_runs, n_steps=10_000, noisy=False, ctrl="bc"):
        """n_runs runs one after another on this thread (the one-thread context line)."""
        self._runs((n_runs, n_steps, noisy, ctrl))

    def _runs(self, job):
        m, n_steps, noisy, ctrl = job
        from kneelab.engine.rng import stream

        acc, out_x = np.empty(NACC_C), np.empty(4)
        head, tail = (self.x0.ctypes.data, LOAD[0], LOAD[1]), (acc.ctypes.data, out_x.ctypes.data)
        st = stream(m)  # noisy: one stream per thread, seeded here, so that the loop times C alone
        noise = (st.ctypes.data, *self._ptrs, self.sigma, self.a_f)
        f, fn = self._fn[ctrl]
        for _ in range(m):
            if noisy:
                fn(*head, n_steps, *tail, *noise)
            else:
                f(*head, n_steps, *tail)

    def close(self):
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def logs(self, n_steps=10_000):
        """The log arrays of bc_run_log (allocated once per length, as a C program would)."""
        if n_steps not in self._logs:
            m = n_steps + 1
            lg = dict(t=np.empty(m), x=np.empty((m, 4)), r=np.empty((m, 4)), u=np.empty((m, 2)), f=np.empty((m, 2)),
                      y=np.empty((m, 4)))
            self._logs[n_steps] = lg, tuple(lg[k].ctypes.data for k in "txrufy")
        return self._logs[n_steps]

    def run_log(self, n_steps=10_000):
        """BC, metrics and every sample logged; returns the logs by name (t, x, r, u, f, y)."""
        lg, ptrs = self.logs(n_steps)
        self.lib.bc_run_log(*self._head, n_steps, *self._tail, *ptrs)
        return lg


def noisy_constants():
    """(position noise, the differentiated velocity's filter a) of NOISY, as kneelab packs them."""
    import kneelab

    s = kneelab.Sensors(**NOISY)
    p = s.engine_pack(1e-3)
    assert p[0] == p[1] and s.velocity == "differentiated" and s.encoder_counts is None
    return float(p[0]), float(p[-2])


def c_stats(acc):
    """kneelab's Result.stats from the C accumulator (the formulas of kneelab.engine._stats)."""
    n = max(acc[11], 1.0)
    return {"rms_error": np.sqrt(acc[0:2] / n), "max_abs_error": acc[2:4], "rms_torque": np.sqrt(acc[4:6] / n),
            "rms_torque_rate": np.sqrt(acc[6:8] / max(acc[8], 1.0)), "saturated_fraction": acc[9:11] / n,
            "rms_knee_error": np.sqrt(acc[13] / n)}


def agreement(c, sc):
    """Max differences between C and kneelab on the same run: the final state (simulate), the
    metrics (relative; simulate's stats and simulate_batch's, the metrics-only path) and the logs."""
    import kneelab

    r = kneelab.simulate(sc)
    kb = kneelab.simulate_batch(sc, seeds=np.arange(1))
    acc, x = c.run(sc.n_steps)
    dx = float(np.max(np.abs(x - r.x[-1])))
    st = c_stats(acc)
    batch = {"rms_error": kb.rms_error[0], "max_abs_error": kb.max_error[0], "rms_torque": kb.rms_torque[0],
             "rms_torque_rate": kb.rms_torque_rate[0], "saturated_fraction": kb.saturated_fraction[0],
             "rms_knee_error": kb.rms_knee_error[0]}
    dm = max(float(np.max(np.abs(st[k] - ref[k]) / np.maximum(np.abs(ref[k]), 1e-300)))
             for ref in (r.stats, batch) for k in st)
    lg = c.run_log(sc.n_steps)
    pairs = [(lg["t"], r.t), (lg["x"], r.x), (lg["r"][:, :2], r.q_ref), (lg["r"][:, 2:], r.qd_ref), (lg["u"], r.tau),
             (lg["f"], r.disturbance), (lg["y"], r.measured)]
    dl = max(float(np.max(np.abs(a - b))) for a, b in pairs)
    return dx, dm, dl


def agreement_twin(c, sc, twin, noisy):
    """A controller's twin in loop.c against simulate() of the scenario sc (that controller, with
    NOISY sensors and seed 3 if noisy): max differences of the final state and of the metrics
    (relative)."""
    import kneelab
    from kneelab.scenario import seed32

    if noisy:
        sc = sc.replace(sensors=kneelab.Sensors(**NOISY), seed=3)
    r = kneelab.simulate(sc)
    acc, x = c.run_noisy(sc.n_steps, seed32(sc.seed), ctrl=twin) if noisy else c.run(sc.n_steps, ctrl=twin)
    st = c_stats(acc)
    dm = max(float(np.max(np.abs(st[k] - r.stats[k]) / np.maximum(np.abs(r.stats[k]), 1e-300))) for k in st)
    return float(np.max(np.abs(x - r.x[-1]))), dm


def _one_thread(fn, *args, **kw):
    """fn(*args, **kw) with numba's parallel loops on one thread."""
    import numba

    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return fn(*args, **kw)
    finally:
        numba.set_num_threads(old)


def _time(fn, reps):
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps


class Pair:
    """One ratio: kneelab's call against C's, timed in alternating rounds."""

    def __init__(self, c_fn, k_fn, c_reps=1, k_reps=1, per=1, c_per=1):
        self.c_fn, self.k_fn, self.c_reps, self.k_reps, self.per, self.c_per = c_fn, k_fn, c_reps, k_reps, per, c_per
        self.tc, self.tk = [], []

    def measure(self, first_c):
        if first_c:
            self.tc.append(_time(self.c_fn, self.c_reps) / self.c_per)
            self.tk.append(_time(self.k_fn, self.k_reps) / self.per)
        else:
            self.tk.append(_time(self.k_fn, self.k_reps) / self.per)
            self.tc.append(_time(self.c_fn, self.c_reps) / self.c_per)

    @property
    def ratio(self):
        """The median over the rounds of kneelab / C within a round."""
        return float(np.median(np.array(self.tk) / np.array(self.tc)))

    @property
    def ratio_ci(self):
        """A 95 % confidence interval of that median, distribution-free: the order statistics
        j and k of the n per-round ratios with j, k = n/2 -+ 1.96 sqrt(n)/2 (the binomial's normal
        approximation; the whole range below 6 rounds)."""
        r = np.sort(np.array(self.tk) / np.array(self.tc))
        n = r.size
        half = 1.96 * np.sqrt(n) / 2.0
        j, k = max(int(np.floor(n / 2.0 - half)), 0), min(int(np.ceil(n / 2.0 + half)), n - 1)
        return float(r[j]), float(r[k])

    @property
    def c_time(self):
        return float(np.median(self.tc))

    @property
    def k_time(self):
        return float(np.median(self.tk))


def run_rounds(pairs, rounds, warm=1):
    """Every pair once per round, round after round (a slow spell of a shared machine is spread over
    all ratios instead of spoiling a few); within a pair, C and kneelab alternate (ABBA)."""
    for p in pairs:
        for _ in range(warm):
            p.c_fn()
            p.k_fn()
    for i in range(rounds):
        for p in pairs:
            p.measure(first_c=i % 2 == 0)


def verdict(v, target, below=True):
    ok = v <= target if below else v >= target
    return f"target <= {target:g}: {'ok' if ok else 'MISSED'}"


def line(label, ratio, extra=""):
    print(f"  {label:<60} {ratio:8.2f}x  {extra}".rstrip())


def solve_ivp_run(sc):
    """The same run with scipy's RK45 (rtol 1e-8), the controller continuous in the right-hand side."""
    from scipy.integrate import solve_ivp

    leg, ctrl, ref, F, lim = sc.true_plant, sc.controller, sc.reference, np.asarray(LOAD), sc.torque_limit

    def rhs(t, x):
        tau = np.clip(ctrl.step(t, x, ref(t), (), sc.control_period).tau, -lim, lim)
        return np.concatenate([x[2:], leg.forward_dynamics(x[:2], x[2:], tau, F)])

    return solve_ivp(rhs, (0.0, sc.duration), sc.x0(), method="RK45", rtol=1e-8,
                     t_eval=np.linspace(0.0, sc.duration, sc.n_steps + 1))


STARTUP_CHILD = """
import time
t0 = time.perf_counter()
import json
import kneelab
t1 = time.perf_counter()
sc = kneelab.scenarios.paper("bc", form="vector").replace(initial_state={x0!r})
t2 = time.perf_counter()
kneelab.simulate(sc)
t3 = time.perf_counter()
print(json.dumps({{"import": t1 - t0, "first_simulate": t3 - t2}}))
"""


def startup():
    """The first simulate() in a fresh process, after another process filled the cache."""
    code = STARTUP_CHILD.format(x0=X0)
    out = []
    for _ in range(2):
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
        d = json.loads(res.stdout.strip().splitlines()[-1])
        d["process"] = time.perf_counter() - t0
        out.append(d)
    return out  # [fill run, warm run]


def check(c, sc):
    """The agreement checks of a timing run, once each and untimed: BC's C loop against simulate()
    and simulate_batch, then every registered controller's twin (perfect and NOISY sensors) against
    simulate(). Prints one line per check; returns the number of mismatches."""
    from kneelab.controllers import CONTROLLERS

    dx, dm, dl = agreement(c, sc)
    bad = int(not (max(dx, dl) <= 1e-9 and dm <= 1e-9))
    print("kneelab vs plain C (cc -O2, benchmarks/c/loop.c), agreement only (--check: nothing is timed)")
    print(f"  BC in C vs kneelab, max differences: final state {dx:.1e}, metrics {dm:.1e} (relative, simulate and "
          f"simulate_batch), logs {dl:.1e}" + ("  MISMATCH: the C loop is not the same run" if bad else ""))
    for name, cls in CONTROLLERS.items():
        if name == "none":
            continue
        twin = C_TWINS.get(name)
        for noisy in (False, True):
            keys = NOISY_KEYS.get(name, {}) if noisy else {}
            shown = "".join(f" ({k} {v:g})" for k, v in keys.items())
            label = f"C twin vs simulate(): {name}{shown}" + (" + sensor noise" if noisy else "")
            if twin is None:
                print(f"  {label:<60} (no C twin in loop.c)")
                continue
            ex, em = agreement_twin(c, sc.replace(controller=cls(**keys)), twin, noisy)
            ok = ex <= 1e-9 and em <= 1e-9
            bad += int(not ok)
            print(f"  {label:<60} final state {ex:.1e}, metrics {em:.1e}" + ("" if ok else "  MISMATCH with its C twin"))
    return bad


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=60, help="alternating rounds per ratio (default 60)")
    ap.add_argument("--quick", action="store_true", help="3 rounds, batches of 8, 1 s context runs (a smoke test)")
    ap.add_argument("--batch", type=int, default=64, help="runs per simulate_batch call (default 64)")
    ap.add_argument("--check", action="store_true", help="the agreement checks alone, once each, nothing timed (the tests' mode)")
    args = ap.parse_args(argv)
    if args.check:
        with tempfile.TemporaryDirectory() as d:
            return int(check(CLoop(d), bc_scenario()) > 0)
    rounds = 3 if args.quick else args.rounds
    if rounds < 1 or args.batch < 1:
        ap.error("--rounds and --batch must be at least 1")
    nbatch = min(args.batch, 8) if args.quick else args.batch
    few = 1 if args.quick else 5  # rounds of the slow context baselines
    py_duration = ivp_duration = 1.0 if args.quick else 10.0

    import numba

    import kneelab
    from kneelab.controllers import CONTROLLERS

    sc = bc_scenario()
    with tempfile.TemporaryDirectory() as d:
        c = CLoop(d)
        dx, dm, dl = agreement(c, sc)
        mism = "" if max(dx, dl) <= 1e-9 and dm <= 1e-9 else "  MISMATCH: the C loop is not the same run"
        print(f"kneelab vs plain C (cc -O2, benchmarks/c/loop.c): 10 s at 1 kHz, RK4 dt = 1 ms; "
              f"{os.cpu_count()} cores, numba {numba.__version__} ({numba.get_num_threads()} threads); "
              f"medians of {rounds} alternating rounds; batches of {nbatch} runs" + (" (--quick: indicative only)" if args.quick else ""))
        print(f"  BC in C vs kneelab, max differences: final state {dx:.1e}, metrics {dm:.1e} (relative, simulate and "
              f"simulate_batch), logs {dl:.1e}{mism}")

        n = sc.n_steps
        # the single run: simulate() allocates and fills the logs, as a user's call does
        single = Pair(lambda: c.run(n), lambda: kneelab.simulate(sc), c_reps=5, k_reps=5)
        single_log = Pair(lambda: c.run_log(n), lambda: kneelab.simulate(sc), c_reps=5, k_reps=5)
        # batches: per-run time on all cores against the controller's C twin on all cores
        seeds = np.arange(nbatch)
        batches, worst = [], (0.0, 0.0)
        for name, cls in CONTROLLERS.items():
            if name == "none":
                continue
            twin = C_TWINS.get(name)
            for noisy in (False, True):
                keys = NOISY_KEYS.get(name, {}) if noisy else {}
                s = sc.replace(controller=cls(**keys))
                agree = ""
                if twin is not None:  # the C twin must be the same run before it is timed
                    ex, em = agreement_twin(c, s, twin, noisy)
                    worst = (max(worst[0], ex), max(worst[1], em))
                    agree = "" if ex <= 1e-9 and em <= 1e-9 else f"MISMATCH with its C twin ({ex:.1e}, {em:.1e}): "
                s = s.replace(sensors=kneelab.Sensors(**NOISY)) if noisy else s
                b = kneelab.simulate_batch(s, seeds=seeds)
                shown = "".join(f" ({k} {v:g})" for k, v in keys.items())
                label = f"batch / C, per run on all cores: {name}{shown}" + (" + sensor noise" if noisy else "")
                bad = int(np.sum(~b.success))
                note = agree + (f"({bad}/{nbatch} runs diverged, by t = {np.nanmax(b.failure_time):.3g} s: not comparable)" if bad else "")
                if twin is None:
                    note += "(no C twin in loop.c: against BC's)"
                pair = Pair(lambda noisy=noisy, twin=twin or "bc": c.run_both(nbatch, n, noisy=noisy, ctrl=twin),
                            lambda s=s: kneelab.simulate_batch(s, seeds=seeds), per=nbatch, c_per=nbatch)
                batches.append((label, note, pair))
        one = []  # context: one thread on each side, BC
        for noisy in (False, True):
            s = sc.replace(sensors=kneelab.Sensors(**NOISY)) if noisy else sc
            one.append((noisy, Pair(lambda noisy=noisy: c.run_serial(nbatch, n, noisy=noisy),
                                    lambda s=s: _one_thread(kneelab.simulate_batch, s, seeds=seeds), per=nbatch, c_per=nbatch)))
        print(f"  every controller's C twin vs simulate(), perfect and noisy sensors (seed 3), max differences: "
              f"final state {worst[0]:.1e}, metrics {worst[1]:.1e}")
        load0 = os.getloadavg()[0]
        run_rounds([single, single_log] + [p for _, _, p in batches] + [p for _, p in one], rounds)
        line("simulate() / C logging every sample", single_log.ratio,
             f"{verdict(single_log.ratio, TARGET_SINGLE)}  (C {single_log.c_time * 1e3:.3f} ms, kneelab "
             f"{single_log.k_time * 1e3:.3f} ms)")
        line("simulate() / C metrics only", single.ratio,
             f"(context: simulate() logs, this C does not; C {single.c_time * 1e3:.3f} ms)")
        for label, note, pair in batches:
            lo, hi = pair.ratio_ci
            line(label, pair.ratio, (note + "  " + verdict(pair.ratio, TARGET_BATCH) + f"  (95 % CI {lo:.2f}-{hi:.2f})").strip())

        for noisy, pair in one:
            line("batch / C, per run on one thread each: backstepping" + (" + sensor noise" if noisy else ""), pair.ratio,
                 "(context: the loop alone)")

        # context, over a few rounds: the interpreted engine and scipy
        s_py = sc.replace(duration=py_duration)
        s_ivp = sc.replace(duration=ivp_duration)
        py = Pair(lambda: c.run(s_py.n_steps), lambda: kneelab.simulate(s_py, engine="python"), c_reps=5)
        ivp = Pair(lambda: c.run(s_ivp.n_steps), lambda: solve_ivp_run(s_ivp), c_reps=5)
        run_rounds([py, ivp], few)
        line(f'engine="python" / C ({py_duration:g} s runs, {few} rounds)', py.ratio)
        sol = solve_ivp_run(s_ivp)
        dev = float(np.max(np.abs(sol.y[:2].T - kneelab.simulate(s_ivp).q)))
        line(f"solve_ivp RK45 rtol 1e-8 / C ({ivp_duration:g} s runs, {few} rounds)", ivp.ratio,
             f"(continuous control: max |q - kneelab| = {dev:.1e} rad, {sol.nfev} rhs calls)")
        c.close()

    fill, warm = startup()
    t = warm["first_simulate"]
    ok = "ok" if t < TARGET_STARTUP else "MISSED"
    print(f"  {'start-up: first simulate(), fresh process, warm cache':<60} {t:8.3f} s   target < {TARGET_STARTUP:g} s: "
          f"{ok}  (import kneelab {warm['import']:.2f} s, whole process {warm['process']:.2f} s; "
          f"cache-filling run {fill['first_simulate']:.2f} s)")
    print(f"  load average {load0:.2f} before the rounds, {os.getloadavg()[0]:.2f} at the end (this machine has "
          f"{os.cpu_count()} cores; other processes slow the batches most)")


if __name__ == "__main__":
    sys.exit(main())

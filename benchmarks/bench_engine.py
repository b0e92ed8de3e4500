"""Engine speed as ratios against a plain C loop run in the same process (never a timed test).

    python benchmarks/bench_engine.py [--rounds 60] [--quick] [--check]

The baseline is benchmarks/c/loop.c: the engine's loop (src/kneelab/engine/loop_template.py) for one
10 s run at 1 kHz (RK4 at dt = 1 ms, controller sampled every step with zero-order hold,
saturation at 100 N m, constant load, sine reference, Table I leg), with a C twin of every
built-in controller at its default parameters (C_TWINS) and of the paper's per-link form,
``kneelab.scenarios.paper("bc")`` and ``paper("abc")`` as they are (PER_LINK_TWINS: their gains,
gamma, law, initial state and load; the law's algebraic loop solved as kneelab's engine solves it),
built here with ``cc -O2 -ffp-contract=off`` into a shared library and called through ctypes.
Every twin's result, with perfect and with noisy sensors, is checked against kneelab.simulate on
the same scenario before anything is timed (bit for bit; a difference is printed as a MISMATCH).

The machine may be shared and noisy, so every ratio is measured once per round, round after round
(a slow spell is spread over all of them), C and kneelab alternate within a round (ABBA order),
and each ratio is the median over the rounds of the ratio within a round. The per-round ratios of
the batch lines spread widely on a 2-core VM (up to +-5 % between quartiles), so a batch line
also prints a 95 % confidence interval of its median (order statistics, no assumption on the
spread's shape); with 60 rounds (the default) it was 1-4 points wide here. Printed, one line each:

* simulate() of that run (BC, vector form) / C: against the C loop that logs every sample as
  simulate() does (the target; the issue's original C loop logged too), and, for context, against
  the metrics-only C loop (kneelab's metrics-only path is simulate_batch);
* simulate(paper("bc")) and simulate(paper("abc")) / their per-link twins logging every sample;
* simulate_batch per run (--batch runs on all cores) / C's per-run time when it too runs --batch
  runs on all cores (one thread per core), for every registered controller against its C twin
  (NAME_run), with perfect sensors and with noisy ones (NAME_run_noisy: position noise 1 mrad,
  differentiated velocity, the same random stream; ABC with gamma = 10 there, NOISY_KEYS); a
  controller without a twin is timed against BC's and the line says so; a batch in which runs
  diverged is flagged, since a run that stops early is cheap. (On the sine the impedance FSM
  stays in its first phase: its line times the impedance law and the transition tests.);
* the same per run for paper("bc") and paper("abc") against their per-link twins, as they are
  and with a gain sweep (``params={"gains": ...}``: run i's gains the paper's times 0.5 to 1.5,
  SWEEP_LOW, SWEEP_HIGH; the C twin is handed each run's gains, NAME_run_gains);
* for context, the same per-run ratio on one thread on each side (numba.set_num_threads(1)
  against one C thread), for BC: the loop itself, without the two cores' sharing;
* the Python-interpreted engine and scipy's solve_ivp (RK45, rtol 1e-8, continuous controller
  in the right-hand side) / C, for context, over a few rounds;
* start-up: the first simulate() in a fresh process whose cache is warm;
* cold start: the whole process of ``kneelab simulate examples/scenarios/paper-bc.toml`` with a
  fresh KNEELAB_CACHE_DIR (cold_start), and where its seconds go: compiling the engine, the rest
  of the command (reading, the run, writing), importing kneelab and starting the interpreter.

``--check`` runs the agreement checks alone, once each, and times nothing (what the tests run): BC's
C loop against simulate() (final state, logs) and simulate_batch (metrics), then every controller's
twin against simulate(), perfect and noisy, one line each ("C twin vs simulate(): ..."; a difference
is a MISMATCH, a controller without a twin says so), then each per-link twin against paper(which)
("per-link C twin vs kneelab: ...": simulate's final state and logs, simulate's and simulate_batch's
metrics, and a gain sweep of 4 runs against simulate_batch); the exit code is 1 if any check failed.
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
#: The paper's per-link scenarios (kneelab.scenarios.paper(which), as they are: their initial state, load and
#: gains) and their twins in loop.c (NAME_run, NAME_run_gains, NAME_run_log).
PER_LINK_TWINS = {"bc": "bcpl", "abc": "abcpl"}
#: the gain sweep of a per-link batch: run i's gains are the paper's times SWEEP_LOW + (SWEEP_HIGH - SWEEP_LOW) i / (n - 1)
SWEEP_LOW, SWEEP_HIGH = 0.5, 1.5
#: the largest difference an agreement check accepts: none (bit for bit). loop.c is built with
#: -ffp-contract=off, so that a compiler that would fuse a multiply and an add (gcc on a CPU with FMA)
#: rounds as numba does.
SAME = 0.0
NACC_C = 14  #: the C loop's accumulator: kneelab's (kneelab.layout.NACC), in the same order
TARGET_SINGLE = 1.1  #: simulate() / C, the paper's per-link form
TARGET_SINGLE_VECTOR = 1.05  #: simulate() / C, the vector form
TARGET_BATCH = 1.0
TARGET_STARTUP = 1.0  #: [s]
TARGET_COLD = 3.0  #: [s] the whole ``kneelab simulate`` process with a fresh KNEELAB_CACHE_DIR
COLD_SCENARIO = HERE.parent / "examples" / "scenarios" / "paper-bc.toml"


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
        subprocess.run([cc, "-O2", "-ffp-contract=off", "-shared", "-fPIC", "-o", str(so), str(C_SOURCE), "-lm"], check=True)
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
        k = self.cores
        shares = [n_runs // k + (1 if i < n_runs % k else 0) for i in range(k)]
        list(self.pool().map(self._runs, [(m, n_steps, noisy, ctrl) for m in shares]))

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

    def pool(self):
        """A pool of one thread per core (made once)."""
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(self.cores)
        return self._pool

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


class PerLinkTwin:
    """The twin in loop.c of ``kneelab.scenarios.paper(which)`` (PER_LINK_TWINS), the paper's per-link
    form with its loop solved exactly, called with that scenario's initial state and load."""

    def __init__(self, c, which):
        import kneelab
        from kneelab.scenarios import PAPER_DISTURBANCE

        self.c, self.which = c, which
        self.sc = kneelab.scenarios.paper(which)
        name = PER_LINK_TWINS[which]
        vp, d, lng = ctypes.c_void_p, ctypes.c_double, ctypes.c_long
        self._run, self._gains, self._log = (getattr(c.lib, f"{name}_run{x}") for x in ("", "_gains", "_log"))
        self._run.argtypes = [vp, d, d, lng, vp, vp]
        self._gains.argtypes = [vp, d, d, lng, vp, vp, vp]
        self._log.argtypes = [vp, d, d, lng, vp, vp] + [vp] * 6
        self._run.restype = self._gains.restype = self._log.restype = lng
        self.x0 = np.ascontiguousarray(self.sc.x0(), dtype=float)
        self.load = tuple(float(v) for v in PAPER_DISTURBANCE)
        self.acc, self.out_x = np.empty(NACC_C), np.empty(4)
        self.n_steps = self.sc.n_steps

    def _head(self):
        return (self.x0.ctypes.data, *self.load)

    def run(self):
        """Metrics only, the paper's gains; returns the accumulator and the final state."""
        self._run(*self._head(), self.n_steps, self.acc.ctypes.data, self.out_x.ctypes.data)
        return self.acc, self.out_x

    def run_log(self):
        """Metrics and every sample logged; returns the logs by name (t, x, r, u, f, y)."""
        lg, ptrs = self.c.logs(self.n_steps)
        self._log(*self._head(), self.n_steps, self.acc.ctypes.data, self.out_x.ctypes.data, *ptrs)
        return lg

    def sweep(self, n):
        """The gain sweep's rows (n, 6) for the C side: c1..c4 (SWEEP_LOW..SWEEP_HIGH times the paper's),
        then the controller's gamma (zeros for BC); ``rows[:, :4]`` are kneelab's ``params["gains"]``."""
        ctrl = self.sc.controller
        scale = SWEEP_LOW + (SWEEP_HIGH - SWEEP_LOW) * np.arange(n) / max(n - 1, 1)
        rows = np.zeros((n, 6))
        rows[:, :4] = scale[:, None] * np.asarray(ctrl.gains, dtype=float)[None, :]
        rows[:, 4:] = getattr(ctrl, "gamma", (0.0, 0.0))
        return rows

    def run_rows(self, rows, acc=None, out_x=None):
        """One run per row of gains (sweep), one after another on this thread; with ``acc`` (n, NACC_C)
        and ``out_x`` (n, 4) each run's accumulator and final state are kept."""
        head = self._head()
        a, x = np.empty(NACC_C), np.empty(4)
        for i in range(rows.shape[0]):
            ai = a if acc is None else acc[i]
            xi = x if out_x is None else out_x[i]
            self._gains(*head, self.n_steps, ai.ctypes.data, xi.ctypes.data, rows[i].ctypes.data)

    def _runs(self, m):
        head, a, x = self._head(), np.empty(NACC_C), np.empty(4)
        for _ in range(m):
            self._run(*head, self.n_steps, a.ctypes.data, x.ctypes.data)

    def run_both(self, n_runs):
        """n_runs runs of the paper's gains on every core, one thread per core (as CLoop.run_both)."""
        k = self.c.cores
        list(self.c.pool().map(self._runs, [n_runs // k + (1 if i < n_runs % k else 0) for i in range(k)]))

    def run_both_rows(self, rows):
        """The sweep's runs (a row of gains each) on every core, one thread per core, each its share of rows."""
        k = self.c.cores
        list(self.c.pool().map(self.run_rows, [np.ascontiguousarray(rows[i::k]) for i in range(k)]))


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
    dm = float(np.max([relative_difference(st, ref) for ref in (r.stats, batch_metrics(kb, 0))]))
    return dx, dm, log_difference(c.run_log(sc.n_steps), r)


def same(*differences):
    """Whether every difference is at most SAME (a NaN is not)."""
    return all(d <= SAME for d in differences)


def log_difference(lg, r):
    """The largest difference between a C loop's logs (by name) and a Result's."""
    pairs = [(lg["t"], r.t), (lg["x"], r.x), (lg["r"][:, :2], r.q_ref), (lg["r"][:, 2:], r.qd_ref), (lg["u"], r.tau),
             (lg["f"], r.disturbance), (lg["y"], r.measured)]
    return float(np.max([np.max(np.abs(a - b)) for a, b in pairs]))  # np.max: a NaN is kept


def batch_metrics(kb, i):
    """Run i's metrics of a BatchResult, by c_stats' names."""
    return {"rms_error": kb.rms_error[i], "max_abs_error": kb.max_error[i], "rms_torque": kb.rms_torque[i],
            "rms_torque_rate": kb.rms_torque_rate[i], "saturated_fraction": kb.saturated_fraction[i],
            "rms_knee_error": kb.rms_knee_error[i]}


def relative_difference(st, ref):
    """The largest relative difference between two dicts of metrics (c_stats' names)."""
    return float(np.max([np.max(np.abs(st[k] - ref[k]) / np.maximum(np.abs(ref[k]), 1e-300)) for k in st]))


def agreement_per_link(tw, n_sweep=4):
    """A per-link twin against kneelab on ``paper(which)``: max differences of the final state (simulate),
    the metrics (relative; simulate's stats and simulate_batch's), the logs, and the metrics and final
    states of a gain sweep of n_sweep runs (simulate_batch with params={"gains": ...} against
    NAME_run_gains run by run, and its last run against simulate() of those gains); the sweep's
    number of diverged runs too."""
    import kneelab

    sc = tw.sc
    r = kneelab.simulate(sc)
    kb = kneelab.simulate_batch(sc, seeds=np.arange(1))
    acc, x = tw.run()
    st = c_stats(acc)
    dx = float(np.max(np.abs(x - r.x[-1])))
    dm = float(np.max([relative_difference(st, ref) for ref in (r.stats, batch_metrics(kb, 0))]))
    dl = log_difference(tw.run_log(), r)
    rows = tw.sweep(n_sweep)
    ks = kneelab.simulate_batch(sc, params={"gains": rows[:, :4]})
    accs, xs = np.empty((n_sweep, NACC_C)), np.empty((n_sweep, 4))
    tw.run_rows(rows, accs, xs)
    last = kneelab.simulate(sc.replace(controller=sc.controller.replace(gains=rows[-1, :4])), throw=False)
    ds = float(np.max([*(relative_difference(c_stats(accs[i]), batch_metrics(ks, i)) for i in range(n_sweep)),
                       np.max(np.abs(xs[-1] - last.x[-1]))]))
    return dx, dm, dl, ds, int(np.sum(~ks.success))


def check_per_link(c):
    """The per-link twins' agreement (agreement_per_link), one line each; returns the number of mismatches."""
    bad = 0
    for which in PER_LINK_TWINS:
        dx, dm, dl, ds, div = agreement_per_link(PerLinkTwin(c, which))
        ok = same(dx, dl, dm, ds)
        bad += int(not ok)
        label = f'per-link C twin vs kneelab: paper("{which}")'
        print(f"  {label:<60} final state {dx:.1e}, metrics {dm:.1e}, logs {dl:.1e}, gain sweep {ds:.1e}"
              + (f" ({div} runs diverged)" if div else "") + ("" if ok else "  MISMATCH with its C twin"))
    return bad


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
    return float(np.max(np.abs(x - r.x[-1]))), relative_difference(c_stats(acc), r.stats)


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


COLD_CHILD = """
import time
t0 = time.perf_counter()
import json
import sys
import kneelab.cli
from kneelab.engine import codegen
t1 = time.perf_counter()
spent = [0.0]
build = codegen.build
def timed_build(*args, **kw):  # the engine: generated, then compiled by numba (or loaded from its cache)
    s = time.perf_counter()
    try:
        return build(*args, **kw)
    finally:
        spent[0] += time.perf_counter() - s
codegen.build = timed_build
code = kneelab.cli.main(["simulate", sys.argv[1], "--out", sys.argv[2], "--quiet"])
t2 = time.perf_counter()
print(json.dumps({"exit": code, "import": t1 - t0, "compile": spent[0], "main": t2 - t1}))
"""


def cold_start(path=COLD_SCENARIO):
    """``kneelab simulate path`` (the CLI's main, in a fresh process) with a fresh KNEELAB_CACHE_DIR, then
    again with the cache it filled: for each, the whole process [s] and its parts (import of kneelab's
    CLI, building the engine, the rest of main: reading the file, the run, writing its outputs).
    numba's caches of kneelab's own helpers (next to the installed package) are as they are: warm
    after any earlier run on this installation."""
    out = []
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, KNEELAB_CACHE_DIR=str(Path(d) / "cache"))
        for i in range(2):
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-c", COLD_CHILD, str(path), str(Path(d) / f"out{i}")], env=env,
                                 check=True, capture_output=True, text=True)
            r = json.loads(res.stdout.strip().splitlines()[-1])
            r["process"] = time.perf_counter() - t0
            if r["exit"] != 0:
                raise RuntimeError(f"kneelab simulate {path} exited with {r['exit']}: {res.stderr.strip()}")
            out.append(r)
    return out  # [fresh cache, the cache it filled]


def check(c, sc):
    """The agreement checks of a timing run, once each and untimed: BC's C loop against simulate()
    and simulate_batch, then every registered controller's twin (perfect and NOISY sensors) against
    simulate(). Prints one line per check; returns the number of mismatches."""
    from kneelab.controllers import CONTROLLERS

    dx, dm, dl = agreement(c, sc)
    bad = int(not same(dx, dl, dm))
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
            ok = same(ex, em)
            bad += int(not ok)
            print(f"  {label:<60} final state {ex:.1e}, metrics {em:.1e}" + ("" if ok else "  MISMATCH with its C twin"))
    return bad + check_per_link(c)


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
        mism = "" if same(dx, dl, dm) else "  MISMATCH: the C loop is not the same run"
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
                    agree = "" if same(ex, em) else f"MISMATCH with its C twin ({ex:.1e}, {em:.1e}): "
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
        # the paper's per-link form, kneelab.scenarios.paper(which) as it is, against its twin (checked first)
        per_link_single, per_link_batches = [], []
        for which in PER_LINK_TWINS:
            tw = PerLinkTwin(c, which)
            dx, dm, dl, ds, div = agreement_per_link(tw)
            agree = "" if same(dx, dm, dl, ds) else "MISMATCH with its C twin: "
            print(f'  per-link C twin vs kneelab on paper("{which}"), max differences: final state {dx:.1e}, metrics '
                  f"{dm:.1e}, logs {dl:.1e}, gain sweep {ds:.1e}" + ("" if not agree else "  " + agree.rstrip(": ")))
            per_link_single.append((f'simulate(paper("{which}")) / C logging every sample', agree,
                                    Pair(tw.run_log, lambda s=tw.sc: kneelab.simulate(s), c_reps=5, k_reps=5)))
            rows = tw.sweep(nbatch)
            gains = np.ascontiguousarray(rows[:, :4])
            for sweep in (False, True):
                b = kneelab.simulate_batch(tw.sc, params={"gains": gains}) if sweep else kneelab.simulate_batch(tw.sc, seeds=seeds)
                bad = int(np.sum(~b.success))
                note = agree + (f"({bad}/{nbatch} runs diverged: not comparable)" if bad else "")
                label = f'per-link batch / C twin, per run on all cores: paper("{which}")' + (
                    f", gains x {SWEEP_LOW:g}-{SWEEP_HIGH:g}" if sweep else "")
                if sweep:
                    pair = Pair(lambda tw=tw, rows=rows: tw.run_both_rows(rows),
                                lambda s=tw.sc, g=gains: kneelab.simulate_batch(s, params={"gains": g}), per=nbatch, c_per=nbatch)
                else:
                    pair = Pair(lambda tw=tw: tw.run_both(nbatch), lambda s=tw.sc: kneelab.simulate_batch(s, seeds=seeds),
                                per=nbatch, c_per=nbatch)
                per_link_batches.append((label, note, pair))
        load0 = os.getloadavg()[0]
        run_rounds([single, single_log] + [p for _, _, p in per_link_single] + [p for _, _, p in batches]
                   + [p for _, _, p in per_link_batches] + [p for _, p in one], rounds)
        line("simulate() / C logging every sample, BC vector form", single_log.ratio,
             f"{verdict(single_log.ratio, TARGET_SINGLE_VECTOR)}  (C {single_log.c_time * 1e3:.3f} ms, kneelab "
             f"{single_log.k_time * 1e3:.3f} ms)")
        for label, note, pair in per_link_single:
            line(label, pair.ratio, (note + verdict(pair.ratio, TARGET_SINGLE) + f"  (C {pair.c_time * 1e3:.3f} ms, "
                                     f"kneelab {pair.k_time * 1e3:.3f} ms)"))
        line("simulate() / C metrics only", single.ratio,
             f"(context: simulate() logs, this C does not; C {single.c_time * 1e3:.3f} ms)")
        for label, note, pair in batches + per_link_batches:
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
    cold, warm = cold_start()
    rest = cold["main"] - cold["compile"]
    label = f"cold start: kneelab simulate {COLD_SCENARIO.relative_to(HERE.parent)}"
    print(f"  {label:<60} {cold['process']:8.3f} s   {verdict(cold['process'], TARGET_COLD)}  (fresh KNEELAB_CACHE_DIR: "
          f"compiling the engine {cold['compile']:.2f} s, reading, running and writing {rest:.2f} s, import {cold['import']:.2f} s, "
          f"interpreter {cold['process'] - cold['main'] - cold['import']:.2f} s; with the cache it filled "
          f"{warm['process']:.2f} s, of which the engine {warm['compile']:.2f} s)")
    print(f"  load average {load0:.2f} before the rounds, {os.getloadavg()[0]:.2f} at the end (this machine has "
          f"{os.cpu_count()} cores; other processes slow the batches most)")


if __name__ == "__main__":
    sys.exit(main())

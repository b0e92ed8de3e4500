"""The runtime controller's tick, called from Python: median and p99 per built-in controller.

    python benchmarks/bench_runtime.py [--ticks 20000] [--phase]

Each controller runs on the knee-only walking scenario (examples/scenarios/walk-knee-free.toml,
500 Hz) behind the default supervisor, fed the samples of a simulation of that scenario, one
``ctl.step(t, q, qd)`` at a time, timed with ``time.perf_counter_ns`` around each call (the
timer's own cost, measured the same way around an empty call, is printed and not subtracted).
Targets: median <= 5 us, p99 <= 20 us. The numbers are absolute times on a shared machine, so
the load average is printed with them; the median is the robust one. The watchdog runs on the
real clock here, so a tick delayed by the machine (another process, a garbage collection) is
logged as a deadline miss; it says how often that happened.

``--phase`` also times the phase-based references (docs/phase.md) on the walk whose speed changes
(examples/scenarios/walk-speed-changes.toml): ABC and BSMC fed the intent itself
(``reference = "intent"``: the wrapper without an estimate) and fed the EKF's estimate
(``reference = "phase"``); the difference of the medians is what the phase EKF and the gait model
cost per tick (target <= 2 us).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TARGET_MEDIAN_US = 5.0
TARGET_P99_US = 20.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--phase", action="store_true", help="also time the phase EKF inside the phase-based reference")
    args = ap.parse_args(argv)
    if args.ticks < 100:
        ap.error("--ticks must be at least 100")
    import kneelab
    from kneelab.runtime import RuntimeController
    from kneelab.schema import REGISTRY

    base = kneelab.load_scenario(ROOT / "examples" / "scenarios" / "walk-knee-free.toml")
    r = kneelab.simulate(base.replace(duration=min(9.0, args.ticks * base.control_period)))
    ks = np.arange(0, len(r.t), base.steps_per_control)
    samples = [(float(r.t[k]), r.measured[k, :2].copy(), r.measured[k, 2:].copy()) for k in ks]

    def empty():
        return None

    ns = []
    for _ in range(args.ticks):
        a = time.perf_counter_ns()
        empty()
        ns.append(time.perf_counter_ns() - a)
    print(f"ctl.step(t, q, qd) from Python, {args.ticks} ticks each, knee-only walking at 500 Hz, default supervisor; "
          f"timer + empty call: median {np.median(ns) / 1e3:.2f} us; load average {os.getloadavg()[0]:.2f}")
    def timed(sc, samples):
        """(median, p99) [us] of ctl.step over args.ticks ticks, and the controller."""
        ctl = RuntimeController(sc)
        times = np.empty(args.ticks)
        n = len(samples)
        period = n * sc.control_period
        for i in range(args.ticks):
            t, q, qd = samples[i % n]
            t += (i // n) * period
            a = time.perf_counter_ns()
            ctl.step(t, q, qd)
            times[i] = time.perf_counter_ns() - a
        return np.median(times) / 1e3, np.percentile(times, 99) / 1e3, ctl

    for name, cls in REGISTRY["controller"].items():
        med, p99, ctl = timed(base.replace(controller=cls()), samples)
        ok = "ok" if med <= TARGET_MEDIAN_US and p99 <= TARGET_P99_US else "MISSED"
        kinds = sorted({e.kind for e in ctl.events})
        ev = (f"; {len(ctl.events)} supervisor events ({', '.join(kinds)}; latched fault: {ctl.fault})" if ctl.events else "")
        print(f"  {name:<28} median {med:6.2f} us   p99 {p99:6.2f} us   targets <= {TARGET_MEDIAN_US:g} / {TARGET_P99_US:g} us: {ok}{ev}")
    if args.phase:
        from kneelab.controllers.phase_reference import controller_from_table

        walk = kneelab.load_scenario(ROOT / "examples" / "scenarios" / "walk-speed-changes.toml")
        rw = kneelab.simulate(walk.replace(duration=min(walk.duration, args.ticks * walk.control_period)))
        kw = np.arange(0, len(rw.t), walk.steps_per_control)
        wsamples = [(float(rw.t[k]), rw.measured[k, :2].copy(), rw.measured[k, 2:].copy()) for k in kw]
        print(f"phase-based references on {walk.name} (its speed ramps slow -> fast -> slow), {args.ticks} ticks each:")
        for inner in ("adaptive-backstepping", "backstepping-sliding-mode"):
            med = {}
            for mode in ("intent", "phase"):
                med[mode] = timed(walk.replace(controller=controller_from_table({"type": inner, "reference": mode})), wsamples)[0]
            cost = med["phase"] - med["intent"]
            print(f"  {inner:<28} fed the intent: median {med['intent']:6.2f} us; fed the phase estimate: {med['phase']:6.2f} us; "
                  f"the estimator's cost {cost:5.2f} us per tick (target <= 2 us: {'ok' if cost <= 2.0 else 'MISSED'})")

if __name__ == "__main__":
    main()

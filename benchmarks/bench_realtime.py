"""The real-time loop's timing against an empty loop on the same clock, in the same process.

    python benchmarks/bench_realtime.py [--rate 500] [--duration 10]

First an empty loop sleeps to each deadline of ``--rate`` Hz (kneelab's WallClock: sleep, then
spin the last 0.5 ms) and records how late it woke: what this machine gives any soft-real-time
Python loop. Then ``kneelab run walk-knee-free.toml --realtime`` for the same time: the runtime
controller, the supervisor and the simulated leg. Printed for both: the lateness p50/p99/max and
the ticks more than one period late; for the run also its work per tick and the supervisor's
events (the watchdog latches the safe mode after 3 late ticks in a row).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _line(label, late, period, extra=""):
    late = np.asarray(late)
    print(f"  {label:<34} late p50 {np.median(late) * 1e6:8.1f} us  p99 {np.percentile(late, 99) * 1e6:9.1f} us  "
          f"max {late.max() * 1e6:9.1f} us  more than a period late: {int(np.sum(late > period))}/{len(late)}{extra}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args(argv)
    import kneelab
    from kneelab.runtime.sil import WallClock, simulate_sil

    period = 1.0 / args.rate
    n = int(round(args.duration * args.rate))
    print(f"soft real time at {args.rate:g} Hz for {args.duration:g} s on {os.cpu_count()} cores "
          f"(load average {os.getloadavg()[0]:.2f})")
    c = WallClock()
    late = []
    t0 = c()
    for i in range(n + 1):
        d = t0 + i * period
        c.sleep_until(d)
        late.append(c() - d)
    _line("empty loop (the machine)", late, period)
    sc = kneelab.load_scenario(ROOT / "examples" / "scenarios" / "walk-knee-free.toml")
    sc = sc.replace(control_period=period, duration=args.duration)
    run = simulate_sil(sc, realtime=True)
    tm = run.timing()
    _line("kneelab run --realtime", run.log.start, period,
          f"; work p50 {tm['work_p50_s'] * 1e6:.0f} us, CPU share {100 * tm['cpu_share']:.1f} %, "
          f"supervisor events {len(run.events)} ({', '.join(sorted({e.kind for e in run.events})) or 'none'})")


if __name__ == "__main__":
    main()

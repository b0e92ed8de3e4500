"""The supervisor over the walking suite: false alarms on clean walking, and detection of every
injected fault type (software in the loop on a simulated clock).

    python benchmarks/bench_faults.py [--seeds 100] [--fault-seeds 20] [--duration 9] [--redundant both|on|off]

The suite: the knee-only walking scenario (examples/scenarios/walk-knee-free.toml: ABC, 500 Hz,
0.5 mrad encoder noise, 14-bit quantization, a velocity differentiated through a 40 Hz filter,
the stance load of a 70 kg wearer) at the five Schwartz 2008 speeds, with the knee's mechanical
hard stops at -5 and 120 deg (``knee-stops``), behind the default supervisor.

* Clean: every speed x ``--seeds`` sensor-noise seeds. Printed: runs, false alarms (fault checks
  firing without a fault: the target is 0), and limit events (the knee really beyond its range:
  a controller's failure, counted apart).
* Faults: every fault type x speed x ``--fault-seeds`` runs, the fault at a seeded random time in
  [2, duration - 2] s on the knee (joint 2). Printed per type: detected, the detection latency
  in ticks (median and max over runs; the max against the bound the tests use), and the knee's
  largest excursion beyond its limits after the fault (with the safe mode's passive damping only).
* Each part runs with the motor-side encoder (``redundant_encoder = true``, the default: the
  drift check, and the safe mode's healthy knee rate after a knee fault) and without it
  (``false``: a stuck encoder is caught by ``stuck_ticks`` / ``stuck_motion_rad`` alone, a drift
  not at all, and a knee fault leaves the safe mode no knee rate: zero knee torque).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SPEEDS = ("very-slow", "slow", "free", "fast", "very-fast")
STOPS = '\n[[disturbance]]\ntype = "knee-stops"\n'  #: the prosthesis's hard stops (docs/hardware.md)
BOUND_TICKS = {"nan": 0, "spike": 0, "dropout": 1, "deadline-miss": 2, "controller-error": 0, "drift": 25, "stuck": 30}
#: without the redundant encoder: a drift cannot be seen (no second reading to compare with)
BOUND_TICKS_ALONE = dict(BOUND_TICKS, drift=None)


def scenarios(duration):
    import tempfile

    import kneelab

    text = (ROOT / "examples" / "scenarios" / "walk-knee-free.toml").read_text()
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for sp in SPEEDS:
            p = Path(d) / f"walk-knee-{sp}.toml"
            p.write_text(text.replace('speed = "free"', f'speed = "{sp}"') + STOPS + "\n[supervisor]\n")
            out[sp] = kneelab.load_experiment(p).replace(duration=duration)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--fault-seeds", type=int, default=20)
    ap.add_argument("--duration", type=float, default=9.0)
    ap.add_argument("--redundant", choices=("both", "on", "off"), default="both",
                    help="with the motor-side encoder (on), without it (off), or both (default)")
    args = ap.parse_args(argv)
    if args.seeds < 0 or args.fault_seeds < 0 or args.duration < 5:
        ap.error("--seeds and --fault-seeds must be >= 0 and --duration >= 5")
    t0 = time.perf_counter()
    scs = scenarios(args.duration)
    tick = scs["free"].control_period
    print(f"supervisor over the knee-only walking suite ({len(SPEEDS)} speeds, {args.duration:g} s, {1 / tick:g} Hz, "
          f"default supervisor); software in the loop on a simulated clock")
    for red in {"both": (True, False), "on": (True,), "off": (False,)}[args.redundant]:
        print(f"redundant_encoder = {'true (the motor-side encoder, the default)' if red else 'false (the joint encoder alone)'}:")
        part({sp: sc.replace(supervisor=sc.supervisor.replace(redundant_encoder=red)) for sp, sc in scs.items()}, args, tick,
             BOUND_TICKS if red else BOUND_TICKS_ALONE)
    print(f"  ({time.perf_counter() - t0:.0f} s; load average {os.getloadavg()[0]:.2f})")


def part(scs, args, tick, bounds):
    from kneelab.runtime.faults import FAULT_TYPES, Fault
    from kneelab.runtime.sil import simulate_sil

    fa = lim = runs = 0
    lim_by_speed = {}
    for sp, sc in scs.items():
        n_lim = 0
        for s in range(args.seeds):
            run = simulate_sil(sc.replace(seed=1000 + s))
            fa += run.fault_metrics["false_alarms"]
            n_lim += run.fault_metrics["limit_events"] > 0
            runs += 1
        lim_by_speed[sp] = n_lim
        lim += n_lim
    print(f"  clean: {runs} runs, false alarms {fa} (target 0: {'ok' if fa == 0 else 'MISSED'}); runs with a limit event "
          f"(the knee truly beyond its range): " + ", ".join(f"{sp} {n}/{args.seeds}" for sp, n in lim_by_speed.items()))
    rng = np.random.default_rng(2026)
    for ft in FAULT_TYPES:
        det = tot = false = latched = 0
        lat = []
        beyond = []
        for sp, sc in scs.items():
            lo, hi = sc.supervisor.knee_limits_rad
            for s in range(args.fault_seeds):
                at = float(np.round(rng.uniform(2.0, args.duration - 2.0) / tick) * tick)
                f = Fault(type=ft, time=at, duration=0.02 if ft in ("dropout", "deadline-miss") else 0.0)
                run = simulate_sil(sc.replace(seed=5000 + s, faults=(f,)))
                m = run.fault_metrics
                if any(e.action == "safe-mode" and e.t < at for e in run.events):
                    latched += 1  # already in the safe mode (a true limit event): the fault cannot show
                    continue
                tot += 1
                false += m["false_alarms"]
                if m["faults_detected"]:
                    det += 1
                    lat.append(round(m["detection_latency_s"][0] / tick))
                r = run.result
                after = r.t >= at
                knee = r.q[after, 0] - r.q[after, 1]
                beyond.append(max(0.0, float(np.max(lo - knee)), float(np.max(knee - hi))))
        worst = max(lat) if lat else float("nan")
        median = float(np.median(lat)) if lat else float("nan")
        bound = bounds[ft]
        if bound is None:
            ok = "not detectable without a second sensor" + ("" if det == 0 else f", yet {det} detected")
            shown = f"latency median {median:.0f}, max {worst:.0f} ticks ({ok})"
        else:
            ok = "ok" if det == tot and worst <= bound else "MISSED"
            shown = f"latency median {median:.0f}, max {worst:.0f} ticks (bound {bound}: {ok})"
        beyond = beyond or [0.0]
        print(f"  {ft:<17} detected {det}/{tot}, {shown}, "
              f"false alarms before it {false}; knee beyond its limits after the fault: max {max(beyond):.3f} rad, "
              f"in {sum(b > 0 for b in beyond)}/{tot} runs" + (f"; {latched} runs already in the safe mode before it, "
                                                                "left out" if latched else ""))


if __name__ == "__main__":
    main()

"""Print the speed-continuous gait model's fit table and the phase estimator's measured errors.

    python scripts/gait_model_report.py            # the fit (order selection, per-speed errors)
    python scripts/gait_model_report.py --phase    # ... and the phase EKF / phase portrait errors

The phase numbers use the synthetic walks of tests/phase_walks.py (the sensors of
examples/scenarios/walk-knee-free.toml, seeded), the walks tests/test_phase_ekf.py checks.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from kneelab.references.gait import SPEEDS
from kneelab.references.gait_model import MAX_ORDER, fit_gait_model, fit_table, leave_one_speed_out

ROOT = Path(__file__).resolve().parents[1]


def fit_report() -> str:
    m = fit_gait_model()
    lines = [f"gait model: {m.source}; speed in m/s for a leg of {m.leg_length:.3f} m; "
             f"period T = {np.exp(m.period_coef[0]):.4f} s * v^{m.period_coef[1]:.4f}", "",
             "speed order D by leave-one-speed-out RMS [deg], mean over the 5 classes (thigh, knee):"]
    for d in range(MAX_ORDER + 1):
        lo = leave_one_speed_out(d)
        mark = "  <- chosen" if d == m.order else ""
        lines.append(f"  D = {d}: mean {np.mean(lo[:, :2]):.2f}  thigh {np.mean(lo[:, 0]):.2f}  knee {np.mean(lo[:, 1]):.2f}  "
                     f"(middle three knee max {np.max(lo[1:4, 1]):.2f}){mark}")
    lines += ["", "| speed | v [m/s] | v* | T data [s] | T model [s] | fit RMS thigh / knee [deg] | fit max thigh / knee [deg] "
              "| LOSO RMS thigh / knee [deg] | LOSO period [%] |", "|---|---|---|---|---|---|---|---|---|"]
    for r in fit_table(m):
        lines.append(f"| {r['speed']} | {r['v_m_s']:.3f} | {r['v_dimensionless']:.3f} | {r['period_data_s']:.3f} | {r['period_model_s']:.3f} "
                     f"| {r['fit_rms_thigh_deg']:.2f} / {r['fit_rms_knee_deg']:.2f} | {r['fit_max_thigh_deg']:.2f} / {r['fit_max_knee_deg']:.2f} "
                     f"| {r['loso_rms_thigh_deg']:.2f} / {r['loso_rms_knee_deg']:.2f} | {r['loso_period_pct']:+.2f} |")
    return "\n".join(lines)


def phase_report() -> str:
    sys.path.insert(0, str(ROOT / "tests"))
    from phase_walks import constant_speed_error, cycle_walk, ramp_error, sense, step_errors, walk_sensors

    from kneelab.phase import PhaseEKF, PhasePortrait, phase_error

    m = fit_gait_model()
    ekf = PhaseEKF(m)
    sensors, period = walk_sensors()
    lines = ["phase EKF (defaults) with the walk-knee-free sensors, RMS phase error after the first stride [% of the cycle]:",
             "| walk | EKF, seeds 1..5 (max) | EKF, model without this class (max) | phase portrait (seed 1) |",
             "|---|---|---|---|"]
    for name in SPEEDS:
        errs = [constant_speed_error(ekf, name, seed) for seed in range(1, 6)]
        unseen = PhaseEKF(fit_gait_model(classes=tuple(c for c in SPEEDS if c != name)))
        errs_unseen = [constant_speed_error(unseen, name, seed) for seed in range(1, 6)]
        t, s, x = cycle_walk(name, 8.0, float(np.random.default_rng(1).uniform()), period)
        y = sense(sensors, period, x, 1)
        pp = PhasePortrait.from_model(m, name).phase(y[:, 0], y[:, 1])
        mask = t > m.period(name)
        lines.append(f"| {name}, constant | {max(errs):.2f} | {max(errs_unseen):.2f} "
                     f"| {100 * np.sqrt(np.mean(phase_error(pp, s)[mask] ** 2)):.2f} |")
    ramp = [ramp_error(ekf, seed) for seed in range(1, 6)]
    lines.append(f"| slow -> fast over 10 s (truth: the order-3 model) | {max(ramp):.2f} | | |")
    steps = [step_errors(ekf, seed) for seed in range(1, 6)]
    per = np.max([st[0] for st in steps], axis=0)
    lines.append("")
    lines.append("20 % speed step at free speed (truth: the order-3 model), RMS per new stride [%] (max over seeds 1..5): "
                 + ", ".join(f"{e:.2f}" for e in per) + f"; before the step {max(st[1] for st in steps):.2f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phase", action="store_true", help="also measure the phase estimator (a few seconds)")
    args = ap.parse_args(argv)
    print(fit_report())
    if args.phase:
        print()
        print(phase_report())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

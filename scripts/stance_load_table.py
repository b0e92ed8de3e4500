"""The knee's RMS error [deg] under the stance load, knee-only walking at free speed (4.5 s), default
gains, for every tracking controller: with the load's default body mass (derived from the leg) and
with 70 kg (docs/gait.md).

    python scripts/stance_load_table.py
"""

import numpy as np

import kneelab

CONTROLLERS = ("backstepping", "pid", "backstepping-sliding-mode", "adaptive-backstepping", "computed-torque", "sliding-mode")


def main():
    leg = kneelab.TwoLinkLeg(gravity="down", actuated="knee")
    derived = kneelab.disturbances.GaitMoment().for_leg(leg)
    print(f"{'controller':28s} {f'{derived.mass():.1f} kg (derived)':>20s} {'70 kg':>8s}")
    for name in CONTROLLERS:
        row = []
        for d in (derived, kneelab.disturbances.GaitMoment(body_mass=70.0)):
            sc = kneelab.Scenario(model=leg, reference=kneelab.references.Gait(), disturbances=(d,), duration=4.5,
                                  controller=kneelab.schema.REGISTRY["controller"][name]())
            r = kneelab.simulate(sc, throw=False)
            row.append(np.degrees(kneelab.metrics.rms_error(r)[1]) if r.success else float("nan"))
        print(f"{name:28s} {row[0]:20.2f} {row[1]:8.2f}")


if __name__ == "__main__":
    main()

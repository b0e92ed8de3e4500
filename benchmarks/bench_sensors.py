"""Which sensor-kernel specialisations pay: the paper's BC scenario (10 s at 1 kHz) with several
sensor models, simulate() timed with three kernels in alternating rounds in this process:

* engine: the kernel the engine picks (``Sensors.engine_kernel``: for a model that draws random
  numbers sensor_kernel itself, for one that draws none sensor_kernel with its encoder switch and
  velocity mode fixed);
* fixed: sensor_kernel with all four switches fixed (what every model got before: one engine per
  combination);
* generic: sensor_kernel, its switches read off the packed vector at every sample.

Every kernel gives the same bits (checked before timing). Prints the medians and the ratios
against "fixed"; a specialisation is kept where it pays at least about 5 %.

    python benchmarks/bench_sensors.py [--rounds 25]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from numba import njit

import kneelab
from kneelab import sensors as S

SETTINGS = {
    "perfect": {},
    "differentiated, no noise": {"velocity": "differentiated"},
    "encoder": {"encoder_counts": 4096},
    "position noise": {"position_noise": 1e-3},
    "noise + measured velocity": {"position_noise": 1e-3, "velocity": "measured", "velocity_noise": 1e-2},
    "encoder + differentiated": {"encoder_counts": 4096, "velocity": "differentiated"},
    "noise + differentiated": {"position_noise": 1e-3, "velocity": "differentiated"},
}


def fixed_kernel(pos, enc, mode, vel):
    """sensor_kernel with all four switches fixed, as kneelab's own kernel (its module is
    kneelab.sensors, so the engine gives it the same build as the others)."""
    def kernel(p, s, rng, t, x, Tc):
        return _sense(p, s, rng, t, x, Tc, POS, ENC, MODE, VEL)  # noqa: F821 (a global of kneelab.sensors)

    kernel.__module__ = "kneelab.sensors"
    kernel.__name__ = kernel.__qualname__ = f"bench_fixed_{int(pos)}{int(enc)}{int(mode)}{int(vel)}"
    g = dict(S.__dict__)
    g.update(POS=bool(pos), ENC=bool(enc), MODE=float(mode), VEL=bool(vel))
    fn = type(kernel)(kernel.__code__, g, kernel.__name__)
    fn.__module__ = "kneelab.sensors"
    fn.__qualname__ = kernel.__qualname__
    return njit(error_model="numpy")(fn)


def scenario_with(sc, kernel, tag):
    """A copy of ``sc`` whose engine is built with ``kernel`` as its sensor kernel."""
    sc = sc.replace(name=f"{sc.name}-{tag}")
    orig = S.Sensors.engine_kernel
    S.Sensors.engine_kernel = lambda self: kernel
    try:
        kneelab.simulate(sc)  # builds (compiles or loads) and binds the engine to this scenario object
    finally:
        S.Sensors.engine_kernel = orig
    return sc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=25)
    args = ap.parse_args(argv)
    base = kneelab.scenarios.paper("bc")
    print(f"{'sensors':28s} {'fixed ms':>9s} {'engine ms':>10s} {'generic ms':>11s} {'engine/fixed':>13s} {'generic/fixed':>14s}")
    for name, kw in SETTINGS.items():
        sens = kneelab.Sensors(**kw)
        sc = base.replace(sensors=sens)
        runs = {"fixed": scenario_with(sc, fixed_kernel(*S.switches(sens.pack())), "fixed"),
                "engine": scenario_with(sc, sens.engine_kernel(), "engine"),
                "generic": scenario_with(sc, S.sensor_kernel, "generic")}
        ref = kneelab.simulate(runs["fixed"])
        for k, s in runs.items():
            r = kneelab.simulate(s)
            if not (np.array_equal(r.x, ref.x) and np.array_equal(r.measured, ref.measured)):
                raise SystemExit(f"{name}: the {k} kernel's run differs from the fixed kernel's")
        times = {k: [] for k in runs}
        for _ in range(args.rounds):
            for k, s in runs.items():
                t0 = time.perf_counter()
                kneelab.simulate(s)
                times[k].append(time.perf_counter() - t0)
        med = {k: statistics.median(v) for k, v in times.items()}
        print(f"{name:28s} {med['fixed'] * 1e3:9.3f} {med['engine'] * 1e3:10.3f} {med['generic'] * 1e3:11.3f} "
              f"{med['engine'] / med['fixed']:13.3f} {med['generic'] / med['fixed']:14.3f}", flush=True)


if __name__ == "__main__":
    main()

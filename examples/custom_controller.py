"""Write your own controller outside kneelab, check it, and compare it fairly with the built-ins.

    python examples/custom_controller.py

A PD + gravity-compensation controller: one frozen dataclass (its fields are its TOML keys) and
one numba kernel. Registered, it runs on the compiled engine and in the parallel batch at full
speed, `type = "pd-gravity"` works in scenario files, and `kneelab.check_controller` checks it
against the same contract as the built-ins. The comparison is honest: every controller keeps the
nominal model while the simulated shank is 20 % heavier (`plant`), so no one sees the truth.

The kernel is assigned after the class because it reads the class's layout; the assignment is
checked (an @njit function of the controller signature's 7 arguments), as `register` checks the
class (a frozen dataclass with eq=False, every field made with `param`). From a file in another
process, name the class by its path (`type = "mypackage.controllers:GravityCompPD"`) or ship it
in a package with an entry point in the group `kneelab.components`; `kneelab.check_component`
checks a reference, a disturbance or a sensor model the same way.
"""

import time
from dataclasses import dataclass

import numpy as np
from numba import njit

import kneelab
from kneelab.kernels import terms
from kneelab.schema import Vector, param


@kneelab.register("controller", "pd-gravity")
@dataclass(frozen=True, eq=False)
class GravityCompPD(kneelab.Controller):
    """tau = G^(q) - kp (q - q_d) - kd (qd - qd_d). Stateless."""

    kp: np.ndarray = param((80.0, 40.0), Vector(unit="N m/rad", nonnegative=True), "position gains")
    kd: np.ndarray = param((10.0, 5.0), Vector(unit="N m s/rad", nonnegative=True), "velocity gains")


# p = [nominal model (11) | kp (2) | kd (2)]: GravityCompPD.layout() gives these slices
KP = GravityCompPD.layout()["kp"].start
KD = GravityCompPD.layout()["kd"].start


@njit(cache=True)
def pd_gravity_kernel(p, s, t, y, r, Tc, lim):
    M11, M12, M22, g1, g2 = terms(p, y[0], y[1], 0.0, 0.0)  # with qd = 0 the bias is G(q)
    tau1 = g1 - p[KP] * (y[0] - r[0]) - p[KD] * (y[2] - r[2])
    tau2 = g2 - p[KP + 1] * (y[1] - r[1]) - p[KD + 1] * (y[3] - r[3])
    return tau1, tau2, 0.0, 0.0


GravityCompPD.kernel = pd_gravity_kernel


def main():
    checks = kneelab.check_controller(GravityCompPD)
    print(f"check_controller: {len(checks)} checks passed")
    base = kneelab.scenarios.paper("abc")
    plant = kneelab.TwoLinkLeg(base.model.params.replace(m2=1.2 * base.model.params.m2))
    controllers = {
        "PD + gravity comp. (yours)": GravityCompPD(),
        "BC (vector)": kneelab.Backstepping((9, 9, 9, 9)),
        "ABC (vector, Lyapunov law)": kneelab.AdaptiveBackstepping((11, 12, 15, 20), gamma=(50, 50)),
    }
    print(f"{'controller':<28} {'RMS link 1 [rad]':>17} {'RMS link 2 [rad]':>17} {'RMS torque [N m]':>17}")
    for name, ctrl in controllers.items():
        r = kneelab.simulate(base.replace(controller=ctrl, plant=plant))
        e = kneelab.metrics.rms_error(r)
        u = kneelab.metrics.rms_torque(r)
        print(f"{name:<28} {e[0]:>17.3e} {e[1]:>17.3e} {np.linalg.norm(u):>17.2f}")
    # a gain sweep of your controller in the parallel batch engine: no Python per run
    kp = np.column_stack([np.linspace(20, 400, 64), np.linspace(10, 200, 64)])
    sc = base.replace(controller=GravityCompPD(), plant=plant)
    kneelab.simulate_batch(sc, params={"kp": kp[:2]})  # compile (or load from the cache) first
    t0 = time.perf_counter()
    b = kneelab.simulate_batch(sc, params={"kp": kp})
    dt = time.perf_counter() - t0
    best = int(np.argmin(b.rms_error.sum(axis=1)))
    print(f"batch: {len(b)} runs of 10 s in {dt:.3f} s ({1e3 * dt / len(b):.2f} ms per run); "
          f"best kp = [{kp[best, 0]:.0f}, {kp[best, 1]:.0f}] with RMS {b.rms_error[best].sum():.3e} rad")


if __name__ == "__main__":
    main()

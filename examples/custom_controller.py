"""Drop in your own controller and compare it fairly with the built-in ones.

    python examples/custom_controller.py

A PD + gravity-compensation controller written in plain Python (no compiled path needed)
against BC and ABC on the paper's Table III scenario, all with the *same* mismatched nominal
model (the controllers believe the shank is 20 % lighter than it is): an honest robustness
comparison, since no controller sees the true plant.
"""

import numpy as np

import kneelab


class GravityCompPD:
    """tau = G^(q) - Kp (q - q_d) - Kd (qd - qd_d). Stateless."""

    def __init__(self, model, kp=(80.0, 40.0), kd=(10.0, 5.0)):
        self.model, self.kp, self.kd = model, np.asarray(kp), np.asarray(kd)

    def initial_state(self):
        return np.zeros(0)

    def step(self, t, x, ref, state, period):
        tau = self.model.gravity(x[:2]) - self.kp * (x[:2] - ref.q) - self.kd * (x[2:] - ref.qd)
        return kneelab.ControlOutput(tau, state)


def main():
    base = kneelab.scenarios.paper("abc")
    nominal = kneelab.TwoLinkLeg(base.model.params.replace(m2=0.8 * base.model.params.m2), gravity="up")
    controllers = {
        "PD + gravity comp.": GravityCompPD(nominal),
        "BC (vector)": kneelab.Backstepping((9, 9, 9, 9), model=nominal),
        "ABC (vector, Lyapunov law)": kneelab.AdaptiveBackstepping((11, 12, 15, 20), gamma=(200, 50), model=nominal),
    }
    print(f"{'controller':<28} {'RMS link 1 [rad]':>17} {'RMS link 2 [rad]':>17} {'RMS torque [N m]':>17}  engine")
    for name, ctrl in controllers.items():
        r = kneelab.simulate(base.replace(controller=ctrl))
        e = kneelab.metrics.rms_error(r)
        u = kneelab.metrics.rms_torque(r)
        print(f"{name:<28} {e[0]:>17.3e} {e[1]:>17.3e} {np.linalg.norm(u):>17.2f}  {r.engine}")


if __name__ == "__main__":
    main()

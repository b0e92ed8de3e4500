"""A slow, plain-numpy reference simulator, used only by the tests.

It shares no code with the engine: the plant is kneelab.model.leg's numpy model (checked against
the sympy derivation in test_derivation.py), and the controllers, references, disturbances, the
per-link loop solver and RK4 are written again here from the equations in docs/derivation.md and
docs/simulation.md. Agreement with the compiled engine to round-off therefore checks the engine's
kernels, its stage timing, its zero-order hold, its sampling and its logging, not just itself.
"""

from __future__ import annotations

import numpy as np

from kneelab import TwoLinkLeg


def ref_numpy(ref, t):
    """(q, qd, qdd) of a built-in reference, from its formula."""
    kind = ref.type_name
    if kind == "sine":
        w = 2 * np.pi * np.asarray(ref.frequency)
        arg = w * t + ref.phase
        a = np.asarray(ref.amplitude)
        return ref.offset + a * np.sin(arg), a * w * np.cos(arg), -a * w * w * np.sin(arg)
    if kind == "minimum-jerk":
        T = ref.duration
        s = min(max((t - ref.t0) / T, 0.0), 1.0)
        d = np.asarray(ref.end) - ref.start
        return (ref.start + d * (10 * s**3 - 15 * s**4 + 6 * s**5), d * (30 * s**2 - 60 * s**3 + 30 * s**4) / T,
                d * (60 * s - 180 * s**2 + 120 * s**3) / T**2)
    raise ValueError(kind)


def dist_numpy(dists, t):
    f = np.zeros(2)
    for d in dists:
        if d.type_name == "constant":
            f += d.value
        elif d.type_name == "sine":
            f += d.amplitude * np.sin(2 * np.pi * np.asarray(d.frequency) * t + d.phase)
        elif d.type_name == "step":
            f += np.where(t >= np.asarray(d.time), d.value, 0.0)
        else:
            raise ValueError(d.type_name)
    return f


def control_numpy(ctrl, model: TwoLinkLeg, x, ref, Fhat, Tc):
    """(tau0, B or None, next F^) of BC/ABC/computed torque, from docs/derivation.md."""
    q, qd = x[:2], x[2:]
    qr, qdr, qddr = ref
    if ctrl.type_name == "none":
        return np.zeros(2), None, Fhat
    M = model.mass_matrix(q)
    n = model.bias(q, qd)
    if ctrl.type_name == "computed-torque":
        v = qddr - ctrl.kd * (qd - qdr) - ctrl.kp * (q - qr)
        return M @ v + n, None, Fhat
    c1, c2, c3, c4 = ctrl.gains
    K1, K2 = np.array([c1, c3]), np.array([c2, c4])
    e1 = q - qr
    e1d = qd - qdr
    e2 = e1d + K1 * e1
    v = qddr - K1 * e1d - e1 - K2 * e2
    if ctrl.form == "vector":
        tau, B = M @ v + n, None
    else:
        tau, B = np.diag(M) * v + n, np.array([[0.0, M[0, 1]], [M[1, 0], 0.0]])
    if ctrl.type_name == "backstepping":
        return tau, B, Fhat
    law = ctrl.adaptive_law
    if law == "lyapunov":
        rate = -ctrl.gamma * (np.linalg.solve(M, e2) if ctrl.form == "vector" else e2 / np.diag(M))
    elif law == "paper":
        rate = -ctrl.gamma * e2
    else:
        rate = ctrl.gamma * e2
    return tau + Fhat, B, Fhat + Tc * rate


SATURATION_CASES = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


def resolve_numpy(plant: TwoLinkLeg, x, F, tau0, B, limit):
    """tau = sat(tau0 + B qdd) with qdd the plant's acceleration under tau: the consistent case."""
    if B is None:
        return np.clip(tau0, -limit, limit)
    q, qd = x[:2], x[2:]
    W = B @ np.linalg.inv(plant.mass_matrix(q))
    c = tau0 - W @ (plant.bias(q, qd) + F)
    A = np.eye(2) - W
    for case in SATURATION_CASES:
        sat = np.array(case, dtype=float)
        free = sat == 0
        tau = sat * limit
        if free.any():
            tau[free] = np.linalg.solve(A[np.ix_(free, free)], c[free] + W[np.ix_(free, ~free)] @ tau[~free])
        g = c + W @ tau
        if np.all(np.abs(tau[free]) <= limit) and np.all(sat[~free] * g[~free] >= limit):
            return tau
    raise AssertionError("no consistent saturation case")


def rk4(f, t, x, dt):
    k1 = f(t, x)
    k2 = f(t + dt / 2, x + dt / 2 * k1)
    k3 = f(t + dt / 2, x + dt / 2 * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def simulate_numpy(sc):
    """Run a scenario with built-in BC/ABC/CT/none, sine/minimum-jerk, constant/sine/step loads and
    perfect sensors, both joints actuated. Returns dict of arrays t, x, tau, state (F^ in force)."""
    assert sc.model.actuated == "both" and not sc.sensors.random and sc.sensors.velocity == "true"
    plant = sc.true_plant
    model = sc.controller.model
    N, nsub, dt, Tc, lim = sc.n_steps, sc.steps_per_control, sc.dt, sc.control_period, sc.torque_limit
    x = sc.x0()
    Fhat = np.array(sc.controller.initial_state(), dtype=float)
    ts, xs, taus, states = [], [], [], []
    tau = np.zeros(2)
    used = Fhat
    for k in range(N + 1):
        t = k * dt
        ref = ref_numpy(sc.reference, t)
        F = dist_numpy(sc.disturbances, t)
        if k % nsub == 0:
            used = Fhat
            tau0, B, Fhat = control_numpy(sc.controller, model, x, ref, Fhat, Tc)
            tau = resolve_numpy(plant, x, F, tau0, B, lim)
        ts.append(t)
        xs.append(x)
        taus.append(tau)
        states.append(used)
        if k == N:
            break

        def f(tt, xx, tau=tau):
            qdd = plant.forward_dynamics(xx[:2], xx[2:], tau, dist_numpy(sc.disturbances, tt))
            return np.concatenate([xx[2:], qdd])

        x = rk4(f, t, x, dt)
        if not np.all(np.isfinite(x)) or np.max(np.abs(x[2:])) > sc.max_velocity:
            break
    return {"t": np.array(ts), "x": np.array(xs), "tau": np.array(taus), "state": np.array(states)}


def replay_numpy(plant: TwoLinkLeg, dists, x0, tau_log, dt, t0=0.0):
    """Integrate the plant from ``x0`` at ``t0`` with a logged (zero-order-held) torque sequence;
    returns the states."""
    x = np.array(x0, dtype=float)
    out = [x]
    for k in range(len(tau_log) - 1):
        tau = tau_log[k]

        def f(tt, xx, tau=tau):
            return np.concatenate([xx[2:], plant.forward_dynamics(xx[:2], xx[2:], tau, dist_numpy(dists, tt))])

        x = rk4(f, t0 + k * dt, x, dt)
        out.append(x)
    return np.array(out)

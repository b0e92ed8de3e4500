"""The plain-Python reference engine: readable, runs any controller, and is the yardstick
the compiled engine must agree with (to 1e-12 rad on the built-in scenarios).

Algorithm (shared with :mod:`._compiled`, documented in ``docs/simulation.md``):
for k = 0..N: t_k = k dt; if k is a multiple of n = control_period/dt, sample the controller
at (t_k, x_k), solve its algebraic loop (if any) with the plant, saturate, and hold the torque;
log row k; then one RK4 step of the plant with the held torque and the disturbance F(t, x)
evaluated at the RK4 stages.
"""

from __future__ import annotations

import numpy as np

from ..disturbances import total
from ..model import TwoLinkLeg


# Which joints are clamped, tried in this order: none, one, both (+1/-1: at +limit/-limit).
SATURATION_CASES = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


def resolve_torque(plant: TwoLinkLeg, x, F, tau0, B, limit):
    """Saturated torque for ``tau = sat(tau0 + B qdd)`` with qdd the plant's actual acceleration.

    With n = C qd + G and W = B M^-1, the law reads tau = sat(c + W tau), c = tau0 - W (n + F).
    Each joint is either free (|tau_j| <= limit, tau_j = (c + W tau)_j) or clamped at +-limit
    (with the law pushing beyond it); the first of the nine cases that is consistent is the
    solution (for the per-link law I - W = diag(M) M^-1 is a P-matrix, so there is exactly one).
    """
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
        if free.any():  # A_ff tau_f = c_f + W_fs tau_s
            rhs = c[free] + W[np.ix_(free, ~free)] @ tau[~free]
            tau[free] = np.linalg.solve(A[np.ix_(free, free)], rhs)
        g = c + W @ tau
        if np.all(np.abs(tau[free]) <= limit) and np.all(sat[~free] * g[~free] >= limit):
            return tau
    return np.clip(np.linalg.solve(A, c), -limit, limit)  # not reached for a P-matrix


def _deriv(plant, disturbances, t, x, tau):
    qdd = plant.forward_dynamics(x[:2], x[2:], tau, total(disturbances, t, x))
    return np.concatenate([x[2:], qdd])


def rk4_step(plant, disturbances, t, x, tau, dt):
    k1 = _deriv(plant, disturbances, t, x, tau)
    k2 = _deriv(plant, disturbances, t + 0.5 * dt, x + 0.5 * dt * k1, tau)
    k3 = _deriv(plant, disturbances, t + 0.5 * dt, x + 0.5 * dt * k2, tau)
    k4 = _deriv(plant, disturbances, t + dt, x + dt * k3, tau)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def run(scenario):
    """Returns a dict of arrays (the rows that were reached) and the failure (k, x) or None."""
    plant = scenario.model
    ctrl = scenario.controller
    ref = scenario.reference
    dists = scenario.disturbances
    dt = scenario.dt
    N = scenario.n_steps
    nsub = scenario.steps_per_control
    Tc = scenario.control_period
    lim = scenario.torque_limit
    vmax = scenario.max_velocity

    x = scenario.x0()
    x.setflags(write=False)  # the protocol: a controller must not mutate x or its state
    state = np.array(ctrl.initial_state(), dtype=float)
    state.setflags(write=False)
    ns = state.size
    t_log = np.empty(N + 1)
    x_log = np.empty((N + 1, 4))
    r_log = np.empty((N + 1, 4))
    u_log = np.empty((N + 1, 2))
    f_log = np.empty((N + 1, 2))
    s_log = np.empty((N + 1, ns))
    tau = np.zeros(2)
    failure = None
    rows = N + 1
    for k in range(N + 1):
        t = k * dt
        r = ref(t)
        F = total(dists, t, x)
        if k % nsub == 0:
            s_used = state
            out = ctrl.step(t, x, r, state, Tc)
            tau = resolve_torque(plant, x, F, np.asarray(out.tau, dtype=float), out.accel_gain, lim)
            state = np.array(out.state, dtype=float)
            state.setflags(write=False)
        t_log[k] = t
        x_log[k] = x
        r_log[k, :2] = r.q
        r_log[k, 2:] = r.qd
        u_log[k] = tau
        f_log[k] = F
        s_log[k] = s_used.ravel()
        if k == N:
            break
        xn = rk4_step(plant, dists, t, x, tau, dt)
        if not np.all(np.isfinite(xn)) or np.max(np.abs(xn[2:])) > vmax:
            failure = (k + 1, xn)
            rows = k + 1
            break
        x = xn
        x.setflags(write=False)
    logs = dict(t=t_log[:rows], x=x_log[:rows], ref=r_log[:rows], tau=u_log[:rows], dist=f_log[:rows], state=s_log[:rows])
    return logs, failure

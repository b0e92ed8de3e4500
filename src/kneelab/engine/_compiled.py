"""The compiled hot loop (numba). This is the one place it lives.

It runs the same algorithm as :mod:`.python` (see that module's docstring) for the built-in
model, controllers, references and disturbances, encoded as integer codes and float vectors by
their ``compiled_spec()``. Nothing is allocated inside the loop and every helper is inlined
(``inline="always"``: numba's calls between separately compiled functions cost about 2x here);
with ``log=False`` it only accumulates the metrics, which is what the batch entry point
(prange over gain sets) uses.
"""

import math

import numpy as np
from numba import njit, prange

from ..model._kernels import accel, terms

TWO_PI = 2.0 * math.pi


@njit(cache=True, error_model="numpy", inline="always")
def ref_eval(kind, rp, t):
    if kind == 0:  # sine: amplitude(2), frequency(2), phase(2), offset(2)
        w1 = TWO_PI * rp[2]
        w2 = TWO_PI * rp[3]
        a1 = w1 * t + rp[4]
        a2 = w2 * t + rp[5]
        s1 = math.sin(a1)
        c1 = math.cos(a1)
        if a2 == a1:  # the usual case: one sin/cos pair serves both joints
            s2 = s1
            c2 = c1
        else:
            s2 = math.sin(a2)
            c2 = math.cos(a2)
        return (
            rp[6] + rp[0] * s1,
            rp[7] + rp[1] * s2,
            rp[0] * w1 * c1,
            rp[1] * w2 * c2,
            -rp[0] * w1 * w1 * s1,
            -rp[1] * w2 * w2 * s2,
        )
    # minimum jerk: start(2), end(2), duration, t0
    T = rp[4]
    s = (t - rp[5]) / T
    s = min(max(s, 0.0), 1.0)
    d1 = rp[2] - rp[0]
    d2 = rp[3] - rp[1]
    pos = 10 * s**3 - 15 * s**4 + 6 * s**5
    vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    acc = (60 * s - 180 * s**2 + 120 * s**3) / T**2
    return rp[0] + d1 * pos, rp[1] + d2 * pos, d1 * vel, d2 * vel, d1 * acc, d2 * acc


@njit(cache=True, error_model="numpy", inline="always")
def dist_eval(rows, t):
    f1 = 0.0
    f2 = 0.0
    for i in range(rows.shape[0]):
        kind = rows[i, 0]
        if kind == 0.0:
            f1 += rows[i, 1]
            f2 += rows[i, 2]
        elif kind == 1.0:
            f1 += rows[i, 1] * math.sin(TWO_PI * rows[i, 3] * t + rows[i, 5])
            f2 += rows[i, 2] * math.sin(TWO_PI * rows[i, 4] * t + rows[i, 6])
        else:
            if t >= rows[i, 3]:
                f1 += rows[i, 1]
            if t >= rows[i, 4]:
                f2 += rows[i, 2]
    return f1, f2


@njit(cache=True, error_model="numpy", inline="always")
def control(codes, gains, gamma, pn, x1, x2, v1, v2, r0, r1, r2, r3, r4, r5):
    """tau0 (2), the per-link acceleration gains B12, B21 and dF^/dt (2) at state x, reference
    sample r = (q_d1, q_d2, qd_d1, qd_d2, qdd_d1, qdd_d2)."""
    kind = codes[0]
    if kind == 0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    e11 = x1 - r0
    e12 = x2 - r1
    ed1 = v1 - r2
    ed2 = v2 - r3
    e21 = ed1 + gains[0] * e11
    e22 = ed2 + gains[2] * e12
    w1 = r4 - gains[0] * ed1 - e11 - gains[1] * e21
    w2 = r5 - gains[2] * ed2 - e12 - gains[3] * e22
    M11, M12, M22, n1, n2 = terms(pn, x1, x2, v1, v2)
    per_link = codes[1] == 1
    if per_link:
        t1 = M11 * w1 + n1
        t2 = M22 * w2 + n2
        B12 = M12
        B21 = M12
    else:
        t1 = M11 * w1 + M12 * w2 + n1
        t2 = M12 * w1 + M22 * w2 + n2
        B12 = 0.0
        B21 = 0.0
    if kind == 1:
        return t1, t2, B12, B21, 0.0, 0.0
    law = codes[2]
    if law == 0:
        if per_link:
            d1 = -gamma[0] * e21 / M11
            d2 = -gamma[1] * e22 / M22
        else:
            det = M11 * M22 - M12 * M12
            d1 = -gamma[0] * (M22 * e21 - M12 * e22) / det
            d2 = -gamma[1] * (M11 * e22 - M12 * e21) / det
    elif law == 1:
        d1 = -gamma[0] * e21
        d2 = -gamma[1] * e22
    else:
        d1 = gamma[0] * e21
        d2 = gamma[1] * e22
    return t1, t2, B12, B21, d1, d2


@njit(cache=True, error_model="numpy", inline="always")
def clip(v, lim):
    return min(max(v, -lim), lim)


@njit(cache=True, error_model="numpy")
def resolve(pp, x1, x2, v1, v2, f1, f2, t1, t2, B12, B21, lim):
    """Scalar version of python.resolve_torque for B = [[0, B12], [B21, 0]] (same case order).
    Not inlined: only the per-link form calls it, once per control sample."""
    M11, M12, M22, n1, n2 = terms(pp, x1, x2, v1, v2)
    det = M11 * M22 - M12 * M12
    # W = B M^-1 with M^-1 = [[M22, -M12], [-M12, M11]] / det
    W11 = -B12 * M12 / det
    W12 = B12 * M11 / det
    W21 = B21 * M22 / det
    W22 = -B21 * M12 / det
    b1 = n1 + f1
    b2 = n2 + f2
    c1 = t1 - (W11 * b1 + W12 * b2)
    c2 = t2 - (W21 * b1 + W22 * b2)
    A11 = 1.0 - W11
    A22 = 1.0 - W22
    for case in range(9):
        s1 = (0.0, 1.0, -1.0, 0.0, 0.0, 1.0, 1.0, -1.0, -1.0)[case]
        s2 = (0.0, 0.0, 0.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0)[case]
        if s1 == 0.0 and s2 == 0.0:
            dA = A11 * A22 - W12 * W21
            u1 = (A22 * c1 + W12 * c2) / dA
            u2 = (A11 * c2 + W21 * c1) / dA
        elif s1 == 0.0:
            u2 = s2 * lim
            u1 = (c1 + W12 * u2) / A11
        elif s2 == 0.0:
            u1 = s1 * lim
            u2 = (c2 + W21 * u1) / A22
        else:
            u1 = s1 * lim
            u2 = s2 * lim
        g1 = c1 + W11 * u1 + W12 * u2
        g2 = c2 + W21 * u1 + W22 * u2
        ok1 = abs(u1) <= lim if s1 == 0.0 else s1 * g1 >= lim
        ok2 = abs(u2) <= lim if s2 == 0.0 else s2 * g2 >= lim
        if ok1 and ok2:
            return u1, u2
    dA = A11 * A22 - W12 * W21
    return clip((A22 * c1 + W12 * c2) / dA, lim), clip((A11 * c2 + W21 * c1) / dA, lim)


@njit(cache=True, error_model="numpy", inline="always")
def deriv(pp, rows, fc1, fc2, t, x1, x2, v1, v2, u1, u2):
    f1, f2 = dist_eval(rows, t)
    return accel(pp, x1, x2, v1, v2, u1 - (f1 + fc1), u2 - (f2 + fc2))


@njit(cache=True, error_model="numpy")
def simulate_loop(pp, codes, gains, gamma, pn, s0, ref_kind, rp, fc, rows, x0, dt, N, nsub, Tc, lim, vmax,
                  log, t_log, x_log, r_log, u_log, f_log, s_log, out_x):
    """Runs the scenario; returns (rows reached, failed, sum e1^2, sum e2^2).

    ``fc`` (2,) is the sum of the constant loads, ``rows`` the time-varying ones. With ``log`` the
    (N+1, .) arrays are filled; ``out_x`` receives the failing state.
    """
    fc1 = fc[0]
    fc2 = fc[1]
    x1 = x0[0]
    x2 = x0[1]
    v1 = x0[2]
    v2 = x0[3]
    F1 = s0[0]
    F2 = s0[1]
    u1 = 0.0
    u2 = 0.0
    su1 = F1
    su2 = F2
    se1 = 0.0
    se2 = 0.0
    h = 0.5 * dt
    for k in range(N + 1):
        t = k * dt
        q1d, q2d, qd1d, qd2d, qdd1d, qdd2d = ref_eval(ref_kind, rp, t)
        f1, f2 = dist_eval(rows, t)
        f1 += fc1
        f2 += fc2
        if k % nsub == 0:
            su1 = F1
            su2 = F2
            t1, t2, B12, B21, d1, d2 = control(codes, gains, gamma, pn, x1, x2, v1, v2, q1d, q2d, qd1d, qd2d, qdd1d, qdd2d)
            if codes[0] == 2:
                t1 += F1
                t2 += F2
                F1 += Tc * d1
                F2 += Tc * d2
            if B12 == 0.0 and B21 == 0.0:
                u1 = clip(t1, lim)
                u2 = clip(t2, lim)
            else:
                u1, u2 = resolve(pp, x1, x2, v1, v2, f1, f2, t1, t2, B12, B21, lim)
        e1 = x1 - q1d
        e2 = x2 - q2d
        se1 += e1 * e1
        se2 += e2 * e2
        if log:
            t_log[k] = t
            x_log[k, 0] = x1
            x_log[k, 1] = x2
            x_log[k, 2] = v1
            x_log[k, 3] = v2
            r_log[k, 0] = q1d
            r_log[k, 1] = q2d
            r_log[k, 2] = qd1d
            r_log[k, 3] = qd2d
            u_log[k, 0] = u1
            u_log[k, 1] = u2
            f_log[k, 0] = f1
            f_log[k, 1] = f2
            s_log[k, 0] = su1
            s_log[k, 1] = su2
        if k == N:
            break
        a1, a2 = deriv(pp, rows, fc1, fc2, t, x1, x2, v1, v2, u1, u2)
        b1, b2 = deriv(pp, rows, fc1, fc2, t + h, x1 + h * v1, x2 + h * v2, v1 + h * a1, v2 + h * a2, u1, u2)
        c1, c2 = deriv(pp, rows, fc1, fc2, t + h, x1 + h * (v1 + h * a1), x2 + h * (v2 + h * a2), v1 + h * b1, v2 + h * b2, u1, u2)
        w1 = v1 + h * b1
        w2 = v2 + h * b2
        y1 = v1 + dt * c1
        y2 = v2 + dt * c2
        d1, d2 = deriv(pp, rows, fc1, fc2, t + dt, x1 + dt * (v1 + h * b1), x2 + dt * (v2 + h * b2), y1, y2, u1, u2)
        nx1 = x1 + (dt / 6.0) * (v1 + 2.0 * (v1 + h * a1) + 2.0 * w1 + y1)
        nx2 = x2 + (dt / 6.0) * (v2 + 2.0 * (v2 + h * a2) + 2.0 * w2 + y2)
        nv1 = v1 + (dt / 6.0) * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        nv2 = v2 + (dt / 6.0) * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        ok = math.isfinite(nx1) and math.isfinite(nx2) and math.isfinite(nv1) and math.isfinite(nv2)
        if not ok or abs(nv1) > vmax or abs(nv2) > vmax:
            out_x[0] = nx1
            out_x[1] = nx2
            out_x[2] = nv1
            out_x[3] = nv2
            return k + 1, True, se1, se2
        x1 = nx1
        x2 = nx2
        v1 = nv1
        v2 = nv2
    return N + 1, False, se1, se2


@njit(cache=True, parallel=True, error_model="numpy")
def batch_loop(pp, codes, gains_set, gamma_set, pn, s0, ref_kind, rp, fc, rows, x0, dt, N, nsub, Tc, lim, vmax):
    """RMS tracking error (n, 2) and success (n,) for n gain sets, in parallel."""
    n = gains_set.shape[0]
    rms = np.empty((n, 2))
    ok = np.empty(n, dtype=np.bool_)
    e0 = np.empty(0)
    e2d = np.empty((0, 4))
    e22 = np.empty((0, 2))
    for i in prange(n):
        out_x = np.empty(4)
        reached, failed, se1, se2 = simulate_loop(
            pp, codes, gains_set[i], gamma_set[i], pn, s0, ref_kind, rp, fc, rows, x0, dt, N, nsub, Tc, lim, vmax,
            False, e0, e2d, e2d, e22, e22, e22, out_x,
        )
        ok[i] = not failed
        if failed:
            rms[i, 0] = np.inf
            rms[i, 1] = np.inf
        else:
            rms[i, 0] = math.sqrt(se1 / reached)
            rms[i, 1] = math.sqrt(se2 / reached)
    return rms, ok

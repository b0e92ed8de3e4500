"""The template of every compiled engine: the one simulation loop, as a Python module that ruff and
pyflakes read. :func:`kneelab.engine.generate.render` turns it into ``kneelab_engine_<digest>.py``
(or the Python engine's ``kneelab_pyengine_<digest>.py``) for one combination of a scenario's
kernels; nothing runs this module itself (its slots hold placeholders).

Slots (lines ending in ``# slot``, bound by :func:`kneelab.engine.codegen.render`): ``CTRL``
(controller kernel), ``REF`` (reference), ``SENS`` (sensor model) and, on the ``DIST`` line, one
``D<i>`` per disturbance term, each the kernel itself, its copy for inlining
(:func:`.generate.inline_copy`) or in the Python engine its Python function, imported by module and
name (:func:`.generate.kernel_binding`); ``KNEE`` and ``NSUB1``, constants of an engine (knee-only
mode, a control sample at every step), so that the compiled loop does not test them;
``RUN_OPTIONS``, extra numba options of ``run`` (every build compiles it with its array arguments
``noalias``, :class:`.codegen.NoAliasCompiler`, so a caller never passes two arrays that share
memory; the fast build also turns reference counting off: :data:`.codegen.FAST_RUN_OPTIONS`).
``PD, `` in an argument list is one packed vector per disturbance term (``pd0, pd1, ``), and
``PLANT(pp)`` the packed plant as a tuple of its floats. A line ``f1, f2 = DIST(t, q1, q2, v1, v2)``
is the summed load of every disturbance at that time and state, written out as one call per term
(``D<i>(pd<i>, t, x)``, summed in order from 0.0), so that any number of terms works. The blocks
between ``# begin: NAME`` and ``# end: NAME`` (the plant's acceleration, its RK4 step, the
divergence test) are the same text in ``run`` and ``advance``; rendering checks that, so the
two cannot differ. Everything else, the sampled-data loop, RK4, the algebraic-loop solver,
saturation, logging, the metrics and divergence detection, is written here once for every plant
and every component.

Algorithm (``docs/simulation.md``): for k = 0..N, t_k = k dt. If k is a multiple of
nsub = control_period/dt, measure y = SENS(t_k, x_k), run the controller on y, solve its
algebraic loop (if any) with the plant, saturate, and hold the torque (zero-order hold). Log row
k (every ``every``-th row), accumulate the metrics over every k, then take one RK4 step of the
plant with the held torque and the disturbance evaluated at the RK4 stages. In knee-only mode
(``pp[P_KNEE] == 1``, :mod:`kneelab.layout`, compiled in as ``KNEE``) the thigh's angle and
velocity are the reference's at every stage, its acceleration is the reference's, only the knee
torque is applied, and the logged tau1 is the hip torque the wearer supplies.

The metrics accumulator ``acc`` and the log block are laid out by name in :mod:`kneelab.layout`
(``ACC``, ``LOG``), which the generated module imports: the loop reads ``acc[A_FAIL_T]``,
``LOG_X * M``. Within a call the sums are kept in local variables and written back to ``acc`` at
its end, so a run taken in chunks [k0, k1) gives the same bits as one call.
"""
import math

import numpy as np
from numba import njit, prange

from kneelab.engine._core import clip, resolve
from kneelab.engine.rng import WORDS, seed_stream
from kneelab.engine.codegen import NoAliasCompiler
from kneelab.engine.generate import inline_copy, python_function, registered  # noqa: F401 (the slots' bindings call them)
from kneelab.model._kernels import accel, accel_knee, hip_torque
from kneelab.layout import (NACC, A_E2_1, A_E2_2, A_EMAX_1, A_EMAX_2, A_TAU2_1, A_TAU2_2, A_RATE2_1, A_RATE2_2,
                            A_N_RATE, A_SAT_1, A_SAT_2, A_N, A_FAIL_T, A_KNEE_E2, LOG_X, LOG_R, LOG_U, LOG_F, LOG_Y,
                            LOG_C)

CTRL = None  # slot: the controller kernel
REF = None  # slot: the reference kernel
SENS = None  # slot: the sensor kernel
DIST = None  # slot: one line D<i> = <kernel> per disturbance term (the DIST lines call them)
PLANT = None  # slot: none; PLANT(pp) is written out as (pp[0], ..., pp[NPACK - 1])
KNEE = False  # slot: knee-only mode
NSUB1 = False  # slot: a control sample at every step
RUN_OPTIONS: dict = {}  # slot: run's extra numba options
U1 = np.uint64(1)
U2 = np.uint64(2)
U3 = np.uint64(3)


@njit(cache=True, error_model="numpy", pipeline_class=NoAliasCompiler, **RUN_OPTIONS)
def run(pp, pc, cs, c_used, pr, ps, ss, rs, PD, x0, dt, N, nsub, Tc, lim, vmax, seed, every, k0, k1, carry, row0,
        logs, M, acc, out_x):
    pq = PLANT(pp)
    nc = cs.shape[0]
    if k0 == 0:
        seed_stream(rs, seed)
        for j in range(nc):
            c_used[j] = cs[j]
        for j in range(NACC):
            acc[j] = 0.0
        acc[A_FAIL_T] = np.nan
        for j in range(4):
            carry[j] = x0[j]
        for j in range(4, 10):
            carry[j] = 0.0
    x1 = carry[0]
    x2 = carry[1]
    v1 = carry[2]
    v2 = carry[3]
    u1 = carry[4]
    u2 = carry[5]
    y1 = carry[6]
    y2 = carry[7]
    y3 = carry[8]
    y4 = carry[9]
    s0 = acc[A_E2_1]
    s1 = acc[A_E2_2]
    s2 = acc[A_EMAX_1]
    s3 = acc[A_EMAX_2]
    s4 = acc[A_TAU2_1]
    s5 = acc[A_TAU2_2]
    s6 = acc[A_RATE2_1]
    s7 = acc[A_RATE2_2]
    s8 = acc[A_N_RATE]
    s9 = acc[A_SAT_1]
    s10 = acc[A_SAT_2]
    s11 = acc[A_N]
    s13 = acc[A_KNEE_E2]
    h = 0.5 * dt
    lim_s = lim * (1.0 - 1e-12)
    inv_tc = 1.0 / Tc
    row = row0
    # the logs: one block of M rows, kneelab.layout.LOG (t, x, r, u, f, y, then the controller's state),
    # each row-major (the engine's Result views them)
    ox = LOG_X * M
    orr = LOG_R * M
    ou = LOG_U * M
    of = LOG_F * M
    oy = LOG_Y * M
    oc = LOG_C * M
    nlog = -1  # the next k to log (k % every == 0)
    if every > 0:
        nlog = ((k0 + every - 1) // every) * every
    fail = -1
    for k in range(k0, min(k1, N + 1)):
        t = k * dt
        r = REF(pr, t)
        if KNEE:
            x1 = r[0]
            v1 = r[2]
        f1, f2 = DIST(t, x1, x2, v1, v2)
        if NSUB1 or k % nsub == 0:
            if every > 0:  # the state the controller starts from, for the logs (a batch keeps none)
                for j in range(nc):
                    c_used[j] = cs[j]
            y1, y2, y3, y4 = SENS(ps, ss, rs, t, (x1, x2, v1, v2), Tc)
            t1, t2, b12, b21 = CTRL(pc, cs, t, (y1, y2, y3, y4), r, Tc, lim)
            if KNEE:
                n1 = 0.0
                n2 = clip(t2, lim)
            elif b12 == 0.0 and b21 == 0.0:
                n1 = clip(t1, lim)
                n2 = clip(t2, lim)
            else:
                n1, n2 = resolve(pq, x1, x2, v1, v2, f1, f2, t1, t2, b12, b21, lim)
            if k > 0:
                d1 = (n1 - u1) * inv_tc
                d2 = (n2 - u2) * inv_tc
                s6 += d1 * d1
                s7 += d2 * d2
                s8 += 1.0
            u1 = n1
            u2 = n2
        # begin: accel
        if KNEE:
            a1 = r[4]
            a2 = accel_knee(pq, x1, x2, v1, v2, u2 - f2, a1)
        else:
            a1, a2 = accel(pq, x1, x2, v1, v2, u1 - f1, u2 - f2)
        # end: accel
        if KNEE:
            tau1 = hip_torque(pq, x1, x2, v1, v2, a1, a2, f1)
        else:
            tau1 = u1
        e1 = x1 - r[0]
        e2 = x2 - r[1]
        s0 += e1 * e1
        s1 += e2 * e2
        s13 += (e1 - e2) * (e1 - e2)
        s2 = max(s2, abs(e1))
        s3 = max(s3, abs(e2))
        s4 += tau1 * tau1
        s5 += u2 * u2
        if abs(u1) >= lim_s and not KNEE:
            s9 += 1.0
        if abs(u2) >= lim_s:
            s10 += 1.0
        s11 += 1.0
        if k == nlog:
            nlog += every
            # unsigned indices: numba then omits its negative-index wraparound on every store
            logs[np.uint64(row)] = t
            i = np.uint64(ox + 4 * row)
            logs[i] = x1
            logs[i + U1] = x2
            logs[i + U2] = v1
            logs[i + U3] = v2
            i = np.uint64(orr + 4 * row)
            logs[i] = r[0]
            logs[i + U1] = r[1]
            logs[i + U2] = r[2]
            logs[i + U3] = r[3]
            i = np.uint64(ou + 2 * row)
            logs[i] = tau1
            logs[i + U1] = u2
            i = np.uint64(of + 2 * row)
            logs[i] = f1
            logs[i + U1] = f2
            ic = oc + nc * row
            for j in range(nc):
                logs[ic + j] = c_used[j]
            i = np.uint64(oy + 4 * row)
            logs[i] = y1
            logs[i + U1] = y2
            logs[i + U2] = y3
            logs[i + U3] = y4
            row += 1
        if k == N:
            break
        # begin: rk4
        if KNEE:
            rh = REF(pr, t + h)
            rn = REF(pr, t + dt)
            q2b = x2 + h * v2
            w2b = v2 + h * a2
            g1, g2 = DIST(t + h, rh[0], q2b, rh[2], w2b)
            b2 = accel_knee(pq, rh[0], q2b, rh[2], w2b, u2 - g2, rh[4])
            q2c = x2 + h * w2b
            w2c = v2 + h * b2
            g1, g2 = DIST(t + h, rh[0], q2c, rh[2], w2c)
            c2 = accel_knee(pq, rh[0], q2c, rh[2], w2c, u2 - g2, rh[4])
            q2d = x2 + dt * w2c
            w2d = v2 + dt * c2
            g1, g2 = DIST(t + dt, rn[0], q2d, rn[2], w2d)
            d2 = accel_knee(pq, rn[0], q2d, rn[2], w2d, u2 - g2, rn[4])
            nx1 = rn[0]
            nv1 = rn[2]
            nx2 = x2 + (dt / 6.0) * (v2 + 2.0 * w2b + 2.0 * w2c + w2d)
            nv2 = v2 + (dt / 6.0) * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        else:
            w1b = v1 + h * a1
            w2b = v2 + h * a2
            g1, g2 = DIST(t + h, x1 + h * v1, x2 + h * v2, w1b, w2b)
            b1, b2 = accel(pq, x1 + h * v1, x2 + h * v2, w1b, w2b, u1 - g1, u2 - g2)
            w1c = v1 + h * b1
            w2c = v2 + h * b2
            g1, g2 = DIST(t + h, x1 + h * w1b, x2 + h * w2b, w1c, w2c)
            c1, c2 = accel(pq, x1 + h * w1b, x2 + h * w2b, w1c, w2c, u1 - g1, u2 - g2)
            w1d = v1 + dt * c1
            w2d = v2 + dt * c2
            g1, g2 = DIST(t + dt, x1 + dt * w1c, x2 + dt * w2c, w1d, w2d)
            d1, d2 = accel(pq, x1 + dt * w1c, x2 + dt * w2c, w1d, w2d, u1 - g1, u2 - g2)
            nx1 = x1 + (dt / 6.0) * (v1 + 2.0 * w1b + 2.0 * w1c + w1d)
            nx2 = x2 + (dt / 6.0) * (v2 + 2.0 * w2b + 2.0 * w2c + w2d)
            nv1 = v1 + (dt / 6.0) * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
            nv2 = v2 + (dt / 6.0) * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        # end: rk4
        # begin: accept
        ok = math.isfinite(nx1) and math.isfinite(nx2) and math.isfinite(nv1) and math.isfinite(nv2)
        if not ok or abs(nv1) > vmax or abs(nv2) > vmax:
            out_x[0] = nx1
            out_x[1] = nx2
            out_x[2] = nv1
            out_x[3] = nv2
            fail = k + 1
            break
        x1 = nx1
        x2 = nx2
        v1 = nv1
        v2 = nv2
        # end: accept
    acc[A_E2_1] = s0
    acc[A_E2_2] = s1
    acc[A_EMAX_1] = s2
    acc[A_EMAX_2] = s3
    acc[A_TAU2_1] = s4
    acc[A_TAU2_2] = s5
    acc[A_RATE2_1] = s6
    acc[A_RATE2_2] = s7
    acc[A_N_RATE] = s8
    acc[A_SAT_1] = s9
    acc[A_SAT_2] = s10
    acc[A_N] = s11
    acc[A_KNEE_E2] = s13
    if fail >= 0:
        acc[A_FAIL_T] = fail * dt
        return row, fail
    carry[0] = x1
    carry[1] = x2
    carry[2] = v1
    carry[3] = v2
    carry[4] = u1
    carry[5] = u2
    carry[6] = y1
    carry[7] = y2
    carry[8] = y3
    carry[9] = y4
    return row, -1


@njit(cache=True, error_model="numpy")
def seed(rs, s):
    """Seed the random stream rs as run does at k = 0 (the sensors draw from it)."""
    seed_stream(rs, s)


@njit(cache=True, error_model="numpy")
def measure(pr, ps, ss, rs, t, x, Tc, y):
    """What the sensors give at time t from the state x (4,), into y (4,), as run measures at a
    control sample (knee-only: the thigh's state is first set to the reference's, in x too)."""
    if KNEE:
        r = REF(pr, t)
        x[0] = r[0]
        x[2] = r[2]
    y1, y2, y3, y4 = SENS(ps, ss, rs, t, (x[0], x[1], x[2], x[3]), Tc)
    y[0] = y1
    y[1] = y2
    y[2] = y3
    y[3] = y4


@njit(cache=True, error_model="numpy")
def advance(pp, pr, PD, x, u1, u2, k0, dt, nsub, vmax, f):
    """run's plant over steps k0 .. k0 + nsub - 1 with the torque (u1, u2) held: the state x (4,)
    in and out, f (2,) the load at the first step. Returns -1, or the step at which it diverged
    (x is then the non-finite or too fast state). The plant's step is run's text (its blocks
    accel, rk4 and accept), out_x here being x itself."""
    pq = PLANT(pp)
    h = 0.5 * dt
    out_x = x
    fail = -1
    x1 = x[0]
    x2 = x[1]
    v1 = x[2]
    v2 = x[3]
    for k in range(k0, k0 + nsub):
        t = k * dt
        r = REF(pr, t)
        if KNEE:
            x1 = r[0]
            v1 = r[2]
        f1, f2 = DIST(t, x1, x2, v1, v2)
        if k == k0:
            f[0] = f1
            f[1] = f2
        # begin: accel
        if KNEE:
            a1 = r[4]
            a2 = accel_knee(pq, x1, x2, v1, v2, u2 - f2, a1)
        else:
            a1, a2 = accel(pq, x1, x2, v1, v2, u1 - f1, u2 - f2)
        # end: accel
        # begin: rk4
        if KNEE:
            rh = REF(pr, t + h)
            rn = REF(pr, t + dt)
            q2b = x2 + h * v2
            w2b = v2 + h * a2
            g1, g2 = DIST(t + h, rh[0], q2b, rh[2], w2b)
            b2 = accel_knee(pq, rh[0], q2b, rh[2], w2b, u2 - g2, rh[4])
            q2c = x2 + h * w2b
            w2c = v2 + h * b2
            g1, g2 = DIST(t + h, rh[0], q2c, rh[2], w2c)
            c2 = accel_knee(pq, rh[0], q2c, rh[2], w2c, u2 - g2, rh[4])
            q2d = x2 + dt * w2c
            w2d = v2 + dt * c2
            g1, g2 = DIST(t + dt, rn[0], q2d, rn[2], w2d)
            d2 = accel_knee(pq, rn[0], q2d, rn[2], w2d, u2 - g2, rn[4])
            nx1 = rn[0]
            nv1 = rn[2]
            nx2 = x2 + (dt / 6.0) * (v2 + 2.0 * w2b + 2.0 * w2c + w2d)
            nv2 = v2 + (dt / 6.0) * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        else:
            w1b = v1 + h * a1
            w2b = v2 + h * a2
            g1, g2 = DIST(t + h, x1 + h * v1, x2 + h * v2, w1b, w2b)
            b1, b2 = accel(pq, x1 + h * v1, x2 + h * v2, w1b, w2b, u1 - g1, u2 - g2)
            w1c = v1 + h * b1
            w2c = v2 + h * b2
            g1, g2 = DIST(t + h, x1 + h * w1b, x2 + h * w2b, w1c, w2c)
            c1, c2 = accel(pq, x1 + h * w1b, x2 + h * w2b, w1c, w2c, u1 - g1, u2 - g2)
            w1d = v1 + dt * c1
            w2d = v2 + dt * c2
            g1, g2 = DIST(t + dt, x1 + dt * w1c, x2 + dt * w2c, w1d, w2d)
            d1, d2 = accel(pq, x1 + dt * w1c, x2 + dt * w2c, w1d, w2d, u1 - g1, u2 - g2)
            nx1 = x1 + (dt / 6.0) * (v1 + 2.0 * w1b + 2.0 * w1c + w1d)
            nx2 = x2 + (dt / 6.0) * (v2 + 2.0 * w2b + 2.0 * w2c + w2d)
            nv1 = v1 + (dt / 6.0) * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
            nv2 = v2 + (dt / 6.0) * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        # end: rk4
        # begin: accept
        ok = math.isfinite(nx1) and math.isfinite(nx2) and math.isfinite(nv1) and math.isfinite(nv2)
        if not ok or abs(nv1) > vmax or abs(nv2) > vmax:
            out_x[0] = nx1
            out_x[1] = nx2
            out_x[2] = nv1
            out_x[3] = nv2
            fail = k + 1
            break
        x1 = nx1
        x2 = nx2
        v1 = nv1
        v2 = nv2
        # end: accept
    if fail >= 0:
        return fail
    x[0] = x1
    x[1] = x2
    x[2] = v1
    x[3] = v2
    return -1


@njit(cache=True, error_model="numpy", parallel=True)
def batch(pp_set, pc_set, cs0, pr, ps, ss0, PD, x0, dt, N, nsub, Tc, lim, vmax, seeds, out):
    n = pc_set.shape[0]
    # every = k0 = row0 = M = 0 (no logs, the whole run in one call), as a variable: run() is then
    # typed as simulate() calls it, and the batch reuses that overload instead of compiling another
    zero = N - N
    for i in prange(n):
        cs = cs0.copy()
        cu = cs0.copy()
        ss = ss0.copy()
        rs = np.empty(WORDS, dtype=np.uint64)
        acc = np.empty(NACC)
        ox = np.empty(4)
        carry = np.empty(10)
        e1 = np.empty(0)
        run(pp_set[i], pc_set[i], cs, cu, pr, ps, ss, rs, PD, x0, dt, N, nsub, Tc, lim, vmax, seeds[i], zero, zero,
            N + 1, carry, zero, e1, zero, acc, ox)
        for j in range(NACC):
            out[i, j] = acc[j]

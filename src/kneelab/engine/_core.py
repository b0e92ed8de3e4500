"""Scalar numba helpers shared by every generated engine: saturation and the algebraic-loop
solver. (The loop itself is in :mod:`.template`, the random stream in :mod:`.rng`.)"""

from numba import njit

from ..model._kernels import terms


@njit(cache=True, error_model="numpy", inline="always")
def clip(v, lim):
    return min(max(v, -lim), lim)


# Which joints are clamped, tried in this order: none, one, both (+1/-1: at +limit/-limit).
SAT_S1 = (0.0, 1.0, -1.0, 0.0, 0.0, 1.0, 1.0, -1.0, -1.0)
SAT_S2 = (0.0, 0.0, 0.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0)


@njit(cache=True, error_model="numpy", inline="always")
def resolve(pp, x1, x2, v1, v2, f1, f2, t1, t2, B12, B21, lim):
    """Saturated torque u = sat(tau0 + B qdd) with qdd the plant's actual acceleration and
    B = [[0, B12], [B21, 0]] (the per-link law's algebraic loop), solved exactly.

    With n = C qd + G and W = B M^-1, the law reads u = sat(c + W u), c = tau0 - W (n + F). Each
    joint is either free (|u_j| <= lim, u_j = (c + W u)_j) or clamped at +-lim with the law pushing
    beyond it; the first of the nine cases that is consistent is the solution (for the per-link
    law I - W = diag(M) M^-1 is a P-matrix, so there is exactly one).

    Inlined into the loop (``inline="always"``): LLVM then computes M(x_k) and C qd + G at x_k
    once for this and the first RK4 stage, as the C baseline does (the per-link form ran at
    1.26-1.34x C before, benchmarks/bench_engine.py; the same bits). The loop passes the plant as
    its tuple ``pq``, not the array: numba reference-counts an array passed into an inlined helper
    in a build that counts references.
    """
    M11, M12, M22, n1, n2 = terms(pp, x1, x2, v1, v2)
    det = M11 * M22 - M12 * M12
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
        s1 = SAT_S1[case]
        s2 = SAT_S2[case]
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

"""An independent derivation with sympy from the paper's eq. (1) and (5), compared with the model."""

import numpy as np
import pytest
import sympy as sp

from kneelab import TwoLinkLeg


@pytest.fixture(scope="module")
def derived():
    t = sp.symbols("t")
    m1, m2, I1, I2, L1, r1, r2, g = sp.symbols("m1 m2 I1 I2 L1 r1 r2 g", positive=True)
    th1, th2 = sp.Function("th1")(t), sp.Function("th2")(t)
    # eq. (1): absolute angles from the vertical, y up
    X1, Y1 = r1 * sp.sin(th1), r1 * sp.cos(th1)
    X2, Y2 = L1 * sp.sin(th1) + r2 * sp.sin(th2), L1 * sp.cos(th1) + r2 * sp.cos(th2)
    v1 = sp.diff(X1, t) ** 2 + sp.diff(Y1, t) ** 2
    v2 = sp.diff(X2, t) ** 2 + sp.diff(Y2, t) ** 2
    KE = m1 * v1 / 2 + I1 * sp.diff(th1, t) ** 2 / 2 + m2 * v2 / 2 + I2 * sp.diff(th2, t) ** 2 / 2  # eq. (5)
    PE = m1 * g * Y1 + m2 * g * Y2  # PE = +m g y ("up")
    L = KE - PE
    q = [th1, th2]
    eom = [sp.simplify(sp.diff(sp.diff(L, sp.diff(qi, t)), t) - sp.diff(L, qi)) for qi in q]  # eq. (11)
    a1, a2, w1, w2, x1, x2 = sp.symbols("a1 a2 w1 w2 x1 x2")
    subs = {sp.diff(th1, t, 2): a1, sp.diff(th2, t, 2): a2}
    eom = [e.subs(subs) for e in eom]
    subs = {sp.diff(th1, t): w1, sp.diff(th2, t): w2}
    eom = [e.subs(subs).subs({th1: x1, th2: x2}) for e in eom]
    M = sp.Matrix([[sp.diff(e, a) for a in (a1, a2)] for e in eom])
    G = sp.Matrix([e.subs({a1: 0, a2: 0, w1: 0, w2: 0}) for e in eom])
    h = sp.Matrix([e.subs({a1: 0, a2: 0}) for e in eom]) - G
    # Christoffel symbols of the derived M
    qs, ws = (x1, x2), (w1, w2)
    C = sp.zeros(2, 2)
    for k in range(2):
        for j in range(2):
            C[k, j] = sum(
                sp.Rational(1, 2) * (sp.diff(M[k, j], qs[i]) + sp.diff(M[k, i], qs[j]) - sp.diff(M[i, j], qs[k])) * ws[i]
                for i in range(2)
            )
    syms = dict(m1=m1, m2=m2, I1=I1, I2=I2, L1=L1, r1=r1, r2=r2, g=g)
    return dict(M=M, C=C, G=G, h=h, x=(x1, x2), w=(w1, w2), syms=syms)


def test_coriolis_vector_equals_christoffel_form(derived):
    d = derived
    diff = sp.simplify(d["h"] - d["C"] * sp.Matrix(d["w"]))
    assert diff == sp.zeros(2, 1)


def test_model_matches_sympy_derivation(derived):
    d = derived
    leg = TwoLinkLeg(gravity="up")
    p = leg.params
    vals = {d["syms"][k]: getattr(p, k) for k in d["syms"]}
    rng = np.random.default_rng(7)
    f = sp.lambdify([*d["x"], *d["w"]], [d["M"].subs(vals), d["C"].subs(vals), d["G"].subs(vals)], "numpy")
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 2)
        qd = rng.uniform(-10, 10, 2)
        M, C, G = f(*q, *qd)
        np.testing.assert_allclose(leg.mass_matrix(q), np.array(M, dtype=float), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(leg.coriolis(q, qd), np.array(C, dtype=float), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(leg.gravity(q), np.array(G, dtype=float).ravel(), rtol=1e-12, atol=1e-12)

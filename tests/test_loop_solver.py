"""Properties of the control law and of the per-link algebraic-loop solver (with saturation)."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from reference_sim import resolve_numpy as resolve_torque

from kneelab import Backstepping, TwoLinkLeg
from kneelab.engine._core import resolve
from kneelab.references import RefSample

ang = st.floats(-1.5, 1.5)
vel = st.floats(-8.0, 8.0)
acc = st.floats(-40.0, 40.0)
load = st.floats(-5.0, 5.0)
LEG = TwoLinkLeg()


@given(ang, ang, vel, vel, acc, acc)
def test_on_the_reference_bc_commands_the_inverse_dynamics(q1, q2, v1, v2, a1, a2):
    """With zero error, tau = M(q_d) qdd_d + C qd_d + G(q_d), in both forms once the loop is solved."""
    ref = RefSample(np.array([q1, q2]), np.array([v1, v2]), np.array([a1, a2]))
    x = np.array([q1, q2, v1, v2])
    expected = LEG.inverse_dynamics(ref.q, ref.qd, ref.qdd)
    for form in ("vector", "per-link"):
        out = Backstepping(form=form, model=LEG).step(0.0, x, ref, np.zeros(0), 1e-3)
        assert (out.accel_gain is None) == (form == "vector")
        tau = resolve_torque(LEG, x, np.zeros(2), out.tau, out.accel_gain, 1e9)
        np.testing.assert_allclose(tau, expected, rtol=1e-10, atol=1e-9)


@given(ang, ang, vel, vel, st.floats(-60, 60), st.floats(-60, 60), load, load, st.floats(0.5, 80.0))
def test_loop_solution_is_consistent_with_the_plant(q1, q2, v1, v2, t1, t2, f1, f2, lim):
    x = np.array([q1, q2, v1, v2])
    M = LEG.mass_matrix(x[:2])
    B = np.array([[0.0, M[0, 1]], [M[0, 1], 0.0]])
    tau0, F = np.array([t1, t2]), np.array([f1, f2])
    tau = resolve_torque(LEG, x, F, tau0, B, lim)
    assert np.all(np.abs(tau) <= lim)
    qdd = LEG.forward_dynamics(x[:2], x[2:], tau, F)  # what the plant then does
    wanted = tau0 + B @ qdd  # what the law asks for with that acceleration
    free = np.abs(tau) < lim * (1 - 1e-12)
    np.testing.assert_allclose(tau[free], wanted[free], rtol=1e-9, atol=1e-9)
    sat = ~free  # a clamped joint is clamped on the side the law pushes towards
    assert np.all(np.sign(wanted[sat]) == np.sign(tau[sat]))
    # and the compiled kernel (independent code) gives the same answer
    got = resolve(LEG.packed(), q1, q2, v1, v2, f1, f2, t1, t2, B[0, 1], B[1, 0], lim)
    np.testing.assert_allclose(got, tau, rtol=1e-10, atol=1e-10)

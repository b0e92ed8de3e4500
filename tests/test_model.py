"""Physics of the leg model: structure of M and C, energy, stability, compiled kernels."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import kneelab
from kneelab import ConfigError, LegParams, TwoLinkLeg
from kneelab.model import _kernels

angle = st.floats(-2 * np.pi, 2 * np.pi)
rate = st.floats(-20.0, 20.0)


@given(angle, angle)
def test_mass_matrix_symmetric_positive_definite(a, b):
    for gravity in ("up", "down"):
        M = TwoLinkLeg(gravity=gravity).mass_matrix([a, b])
        assert np.array_equal(M, M.T)
        assert np.all(np.linalg.eigvalsh(M) > 0.05)  # bounded away from singular


@given(angle, angle, rate, rate)
def test_mdot_minus_2c_is_skew(a, b, u, v):
    leg = TwoLinkLeg()
    q, qd = np.array([a, b]), np.array([u, v])
    S = leg.mass_matrix_dot(q, qd) - 2 * leg.coriolis(q, qd)
    np.testing.assert_allclose(S + S.T, 0.0, atol=1e-12)
    # and dM/dt is the derivative of M along the motion (central difference)
    h = 1e-6
    Md = (leg.mass_matrix(q + h * qd) - leg.mass_matrix(q - h * qd)) / (2 * h)
    np.testing.assert_allclose(leg.mass_matrix_dot(q, qd), Md, atol=1e-7)


@given(angle, angle, rate, rate, st.floats(-50, 50), st.floats(-50, 50))
def test_compiled_kernels_match_numpy_model(a, b, u, v, t1, t2):
    for gravity in ("up", "down"):
        leg = TwoLinkLeg(gravity=gravity)
        p = leg.packed()
        M11, M12, M22, n1, n2 = _kernels.terms(p, a, b, u, v)
        M = leg.mass_matrix([a, b])
        np.testing.assert_allclose([M11, M12, M22], [M[0, 0], M[0, 1], M[1, 1]], rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose([n1, n2], leg.bias([a, b], [u, v]), rtol=1e-12, atol=1e-12)
        acc = _kernels.accel(p, a, b, u, v, t1, t2)
        np.testing.assert_allclose(acc, leg.forward_dynamics([a, b], [u, v], [t1, t2]), rtol=1e-10, atol=1e-9)
        G = _kernels.gravity(p, a, b)
        assert G == _kernels.terms(p, a, b, 0.0, 0.0)[3:]  # the same numbers as the bias at rest
        np.testing.assert_allclose(G, leg.gravity([a, b]), rtol=1e-12, atol=1e-12)


def _lagrangian(p, s, q, qd):
    """L = KE - PE written directly from the paper's eq. (1) coordinates (y up, PE = s g m y)."""
    x1d = p.r1 * qd[0] * np.cos(q[0])
    y1d = -p.r1 * qd[0] * np.sin(q[0])
    x2d = p.L1 * qd[0] * np.cos(q[0]) + p.r2 * qd[1] * np.cos(q[1])
    y2d = -p.L1 * qd[0] * np.sin(q[0]) - p.r2 * qd[1] * np.sin(q[1])
    ke = 0.5 * p.m1 * (x1d**2 + y1d**2) + 0.5 * p.I1 * qd[0] ** 2 + 0.5 * p.m2 * (x2d**2 + y2d**2) + 0.5 * p.I2 * qd[1] ** 2
    pe = s * p.g * (p.m1 * p.r1 * np.cos(q[0]) + p.m2 * (p.L1 * np.cos(q[0]) + p.r2 * np.cos(q[1])))
    return ke - pe


@given(angle, angle, st.floats(-5, 5), st.floats(-5, 5), st.floats(-50, 50), st.floats(-50, 50))
def test_kernel_acceleration_satisfies_euler_lagrange_of_eq_1(a, b, u, v, t1, t2):
    """tau - F = d/dt dL/dqd - dL/dq, evaluated by finite differences of the Lagrangian itself
    (no M, C or G from the code): checks the compiled forward dynamics independently."""
    for gravity, s in (("up", 1.0), ("down", -1.0)):
        leg = TwoLinkLeg(gravity=gravity)
        p = leg.params
        q, qd = np.array([a, b]), np.array([u, v])
        qdd = np.array(_kernels.accel(leg.packed(), a, b, u, v, t1, t2))
        h = 1e-4

        def dL_dqd(qq, vv):
            return np.array([(_lagrangian(p, s, qq, vv + h * e) - _lagrangian(p, s, qq, vv - h * e)) / (2 * h) for e in np.eye(2)])

        # d/dt dL/dqd along (q, qd, qdd): the directional derivative in (qd, qdd)
        ddt = (dL_dqd(q + h * qd, qd + h * qdd) - dL_dqd(q - h * qd, qd - h * qdd)) / (2 * h)
        dL_dq = np.array([(_lagrangian(p, s, q + h * e, qd) - _lagrangian(p, s, q - h * e, qd)) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(ddt - dL_dq, [t1, t2], atol=2e-5 * (1 + abs(t1) + abs(t2) + u * u + v * v))


@given(angle, angle, rate, rate, st.floats(-50, 50), st.floats(-50, 50))
def test_knee_only_kernels_solve_the_shank_equation(a, b, u, v, qdd1, t2):
    """accel_knee gives the qdd2 for which the second row of M qdd + n = tau holds with qdd1
    prescribed, and hip_torque is then the first row."""
    leg = TwoLinkLeg()
    p = leg.packed()
    qdd2 = _kernels.accel_knee(p, a, b, u, v, t2, qdd1)
    M = leg.mass_matrix([a, b])
    n = leg.bias([a, b], [u, v])
    np.testing.assert_allclose(M[1] @ [qdd1, qdd2] + n[1], t2, rtol=1e-10, atol=1e-9)
    hip = _kernels.hip_torque(p, a, b, u, v, qdd1, qdd2, 0.7)
    np.testing.assert_allclose(hip, M[0] @ [qdd1, qdd2] + n[0] + 0.7, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("bad,match", [([1, 2, 3], "shape"), ([np.nan, 0], "finite"), ("ab", "2 numbers"), (1.0, "shape")])
def test_model_methods_validate_their_arguments(bad, match):
    with pytest.raises(ConfigError, match=match):
        TwoLinkLeg().mass_matrix(bad)


def test_table_i_values():
    M = TwoLinkLeg().mass_matrix([0.0, 0.0])
    # I1 + m1 r1^2 + m2 L1^2, m2 L1 r2, I2 + m2 r2^2 from Table I by hand
    np.testing.assert_allclose(M, [[0.033 + 5.28 * 0.236**2 + 2.23 * 0.302**2, 2.23 * 0.302 * 0.189],
                                   [2.23 * 0.302 * 0.189, 0.033 + 2.23 * 0.189**2]])
    np.testing.assert_allclose(M[0, 0], 0.53046, atol=1e-5)
    np.testing.assert_allclose(M[1, 1], 0.112658, atol=1e-6)


def test_gravity_conventions_have_opposite_sign():
    q = [0.3, -0.2]
    up, down = TwoLinkLeg(gravity="up").gravity(q), TwoLinkLeg(gravity="down").gravity(q)
    np.testing.assert_allclose(up, -down)
    # "up": gravity pushes a leaning link further over (dPE/dq < 0 for q > 0)
    assert up[0] < 0 and TwoLinkLeg(gravity="up").gravity([0.0, 0.3])[1] < 0


def _open_loop(gravity, duration, deg=10.0):
    th = np.deg2rad(deg)
    sc = kneelab.Scenario(model=TwoLinkLeg(gravity=gravity), controller=kneelab.ZeroTorque(),
                          reference=kneelab.references.Sine(amplitude=0.0), duration=duration,
                          initial_state=(th, th, 0.0, 0.0))
    return kneelab.simulate(sc)


@pytest.mark.parametrize("gravity,duration", [("down", 5.0), ("up", 1.0)])
def test_open_loop_rk4_conserves_energy(gravity, duration):
    r = _open_loop(gravity, duration)
    leg = r.scenario.model
    E = np.array([leg.energy(x) for x in r.x])
    scale = leg.params.g * (leg.params.m1 * leg.params.r1 + leg.params.m2 * (leg.params.L1 + leg.params.r2))
    drift = np.max(np.abs(E - E[0])) / scale
    assert drift < 1e-7, drift
    # the motion is not trivial: energy moves between kinetic and potential
    ke = np.array([leg.kinetic_energy(x[:2], x[2:]) for x in r.x])
    assert ke.max() > 0.01 * scale


def test_open_loop_from_10_degrees_unstable_up_bounded_down():
    up = _open_loop("up", 2.0)
    down = _open_loop("down", 10.0)
    assert np.max(np.abs(up.q)) > np.pi / 2  # the inverted leg falls over
    assert np.max(np.abs(down.q)) < np.deg2rad(25)  # the hanging leg swings about q = 0
    assert abs(np.mean(down.q[:, 0])) < np.deg2rad(5)


@pytest.mark.parametrize(
    "field,value,match",
    [("m1", -1.0, "m1"), ("I2", 0.0, "I2"), ("L1", float("nan"), "L1"), ("r2", 0.5, "r2"), ("g", -9.81, "g"),
     ("m2", "heavy", "m2")],
)
def test_leg_params_reject_bad_values(field, value, match):
    with pytest.raises(ConfigError, match=match):
        LegParams.paper().replace(**{field: value})


def test_leg_params_frozen_and_gravity_checked():
    p = LegParams.paper()
    with pytest.raises(AttributeError):
        p.m1 = 3.0
    with pytest.raises(ConfigError, match="sideways"):
        TwoLinkLeg(p, gravity="sideways")

"""Closed-loop physics of BC and ABC: Lyapunov decrease, analytic steady state, adaptation."""

import numpy as np
import pytest
from conftest import lyapunov_bc

import kneelab
from kneelab import AdaptiveBackstepping, Backstepping, ConfigError, Scenario, SimulationError, TwoLinkLeg
from kneelab.controllers import CONTROLLERS, ControlOutput
from kneelab.disturbances import Constant
from kneelab.references import Sine

SINE = Sine(amplitude=(0.5, 0.4), frequency=(0.5, 0.5), phase=(0.0, -0.6), offset=(0.1, -0.3))


def scenario(ctrl, *, F=None, ref=SINE, x0="on-reference", duration=5.0, gravity="up", **kw):
    dist = () if F is None else (Constant(F),)
    return Scenario(model=TwoLinkLeg(gravity=gravity), controller=ctrl, reference=ref, disturbances=dist,
                    duration=duration, initial_state=x0, **kw)


def _bc_from_error(form, dt, gains=(9.0, 9.0, 9.0, 9.0)):
    r0 = SINE(0.0)
    x0 = np.concatenate([r0.q + [0.2, -0.15], r0.qd + [0.5, 0.0]])
    r = kneelab.simulate(scenario(Backstepping(gains, form=form), x0=x0, duration=4.0, dt=dt))
    return r, lyapunov_bc(r, gains)


@pytest.mark.parametrize("form", ["vector", "per-link"])
def test_bc_lyapunov_decreases_to_the_sampling_floor(form):
    r, V = _bc_from_error(form, 1e-3)
    floor = V[r.t > 2.0].max()  # what zero-order hold of the torque leaves on a moving reference
    assert V[0] > 1e4 * floor
    above = V[:-1] > floor
    assert np.all(np.diff(V)[above] < 0)
    # continuous-time theory: dV/dt = -e1'K1e1 - e2'K2e2 <= -18 V  =>  V(t) <= V(0) exp(-18 t)
    assert np.all((V <= V[0] * np.exp(-18 * r.t) * 1.01) | (V <= floor))
    # the floor is set by sampling: halving the control period quarters it (ZOH error ~ dt)
    r2, V2 = _bc_from_error(form, 5e-4)
    assert 3.5 < floor / V2[r2.t > 2.0].max() < 4.5


def test_bc_constant_disturbance_steady_error_per_link_is_analytic():
    """Per-link BC error obeys e'' + (c1 + c2) e' + (1 + c1 c2) e = -F/M_ii for any reference: the
    response to F is linear, so the run with F minus the run without it tends to -F/(M_ii (1 + c1 c2))."""
    gains = np.array([9.0, 7.0, 6.0, 8.0])
    F = np.array([2.0, -0.8])
    leg = TwoLinkLeg()
    r = kneelab.simulate(scenario(Backstepping(gains, form="per-link"), F=F))
    r0 = kneelab.simulate(scenario(Backstepping(gains, form="per-link")))
    M = np.diag(leg.mass_matrix([0, 0]))
    e_ss = -F / (M * (1 + np.array([gains[0] * gains[1], gains[2] * gains[3]])))
    late = r.t > 3.0
    de = (r.error - r0.error)[late]
    np.testing.assert_allclose(de, np.broadcast_to(e_ss, de.shape), rtol=1e-3)
    assert np.max(np.abs(r0.error[late])) < 0.02 * np.min(np.abs(e_ss))  # the sampling floor is small


def test_bc_constant_disturbance_steady_error_vector_form_is_analytic():
    """Vector BC at rest: (I + K1 K2) e = -M(q)^-1 F, solved as a fixed point in q = q_d + e."""
    gains = np.array([9.0, 9.0, 9.0, 9.0])
    F = np.array([1.5, 0.6])
    qd = np.array([0.2, -0.4])
    ref = Sine(amplitude=0.0, offset=qd)
    leg = TwoLinkLeg()
    r = kneelab.simulate(scenario(Backstepping(gains), F=F, ref=ref))
    D = 1 + np.array([gains[0] * gains[1], gains[2] * gains[3]])
    e = np.zeros(2)
    for _ in range(50):
        e = -np.linalg.solve(leg.mass_matrix(qd + e), F) / D
    np.testing.assert_allclose(r.error[-1], e, rtol=1e-6)
    # and it is not the per-link prediction: the links are coupled through M^-1
    assert abs(e[1] - (-F[1] / (leg.mass_matrix(qd)[1, 1] * D[1]))) > 1e-3


@pytest.mark.parametrize("form", ["vector", "per-link"])
@pytest.mark.parametrize("law,gamma", [("lyapunov", (300.0, 60.0)), ("paper", (800.0, 800.0))])
def test_abc_removes_constant_disturbance_and_estimates_it(form, law, gamma):
    F = np.array([1.2, -0.6])
    ctrl = AdaptiveBackstepping((11, 12, 15, 20), gamma=gamma, adaptive_law=law, form=form)
    r = kneelab.simulate(scenario(ctrl, F=F, duration=8.0))
    bc = kneelab.simulate(scenario(Backstepping((11, 12, 15, 20), form=form), F=F, duration=8.0))
    late = r.t > 6.0
    assert np.max(np.abs(r.error[late])) < 2e-3 * np.min(np.max(np.abs(bc.error[late]), axis=0))
    # on a moving reference F^ also absorbs the zero-order-hold torque error (~tau' T_c / 2 ~ 0.02 N m)
    np.testing.assert_allclose(r.estimate[-1], F, atol=0.05)
    # at rest (no sampling floor from a moving reference) the error goes to zero itself
    rest = kneelab.simulate(scenario(ctrl, F=F, duration=8.0, ref=Sine(amplitude=0.0, offset=(0.2, -0.3))))
    assert np.max(np.abs(rest.error[-1000:])) < 1e-9
    np.testing.assert_allclose(rest.estimate[-1], F, rtol=1e-8)


def test_abc_lyapunov_function_with_estimate_decreases():
    """V = 1/2|e1|^2 + 1/2|e2|^2 + 1/2 F~'Gamma^-1 F~ with the derived law: V' = -e1'K1e1 - e2'K2e2.

    With moderate gains the sampled (1 kHz) loop keeps that: V falls at every step until it
    reaches the round-off floor. (Much larger gamma makes the Euler-updated estimate inject energy
    between samples, which is a property of sampling, not of the law.)"""
    F = np.array([1.0, 0.5])
    gamma = np.array([20.0, 4.0])
    ctrl = AdaptiveBackstepping((11, 12, 15, 20), gamma=gamma, adaptive_law="lyapunov")
    ref = Sine(amplitude=0.0, offset=(0.2, -0.3))
    x0 = (0.35, -0.4, 0.0, 0.3)
    r = kneelab.simulate(scenario(ctrl, F=F, ref=ref, x0=x0, duration=6.0))
    c = r.scenario.controller
    V = np.array([c.lyapunov(r.x[k], ref(r.t[k]), r.estimate[k], F) for k in range(len(r.t))])
    above = V[:-1] > 1e-20  # e ~ 1e-10 rad: below that, double-precision noise
    assert above.sum() > 3000
    assert np.all(np.diff(V)[above] < 0)
    assert V[-1] < 1e-12 * V[0]
    np.testing.assert_allclose(r.estimate[-1], F, rtol=1e-9)


def test_paper_printed_adaptive_law_diverges():
    F = np.array([1.212, 0.5843])
    ctrl = AdaptiveBackstepping((11, 12, 15, 20), gamma=(765.1, 989.0), adaptive_law="paper-printed", form="per-link")
    with pytest.raises(SimulationError, match="diverged at t ="):
        kneelab.simulate(scenario(ctrl, F=F, duration=10.0))
    fixed = kneelab.simulate(scenario(AdaptiveBackstepping((11, 12, 15, 20), gamma=(765.1, 989.0),
                                                           adaptive_law="paper", form="per-link"), F=F, duration=10.0))
    assert fixed.success


class DelayedPerLink:
    """The per-link BC with the other link's acceleration taken from the previous sample
    (backward difference of the measured velocity): what one gets without solving the loop."""

    def __init__(self, gains, model):
        self.inner = Backstepping(gains, form="per-link", model=model)

    def initial_state(self):
        return np.full(3, np.nan)

    def step(self, t, x, ref, state, period):
        out = self.inner.step(t, x, ref, np.zeros(0), period)
        acc = np.zeros(2) if np.isnan(state[0]) else (x[2:] - state[:2]) / period
        return ControlOutput(out.tau + out.accel_gain @ acc, np.array([x[2], x[3], 0.0]))


def test_per_link_with_delayed_acceleration_is_unstable_near_a_straight_knee():
    leg = TwoLinkLeg()
    # the delayed loop iterates tau_k = ... + B M^-1 tau_{k-1}: eigenvalue -M12/(sqrt(M11 M22) - M12)
    for knee, unstable in ((0.0, True), (np.deg2rad(40), False)):
        M = leg.mass_matrix([knee, 0.0])
        B = np.array([[0, M[0, 1]], [M[0, 1], 0]])
        rho = max(abs(np.linalg.eigvals(B @ np.linalg.inv(M))))
        assert (rho > 1) == unstable
    straight = Sine(amplitude=(0.5, 0.5), frequency=(1 / (2 * np.pi),) * 2)
    bent = Sine(amplitude=(0.5, 0.5), frequency=(1 / (2 * np.pi),) * 2, offset=(0.3, -0.4))

    def run(ctrl, ref):
        return kneelab.simulate(scenario(ctrl, F=(1.2, 0.6), ref=ref, duration=5.0))

    delayed_straight = run(DelayedPerLink((9, 9, 9, 9), leg), straight)
    exact_straight = run(Backstepping((9, 9, 9, 9), form="per-link"), straight)
    delayed_bent = run(DelayedPerLink((9, 9, 9, 9), leg), bent)
    exact_bent = run(Backstepping((9, 9, 9, 9), form="per-link"), bent)
    # straight knee: the torque grows sample by sample until it chatters at the +-100 N m limit
    sat = kneelab.metrics.saturated_fraction(delayed_straight)
    assert sat[0] > 0.3
    assert np.all(np.abs(np.diff(np.sign(delayed_straight.tau[-100:, 0]))) == 2)  # sign flips every sample
    assert kneelab.metrics.rms_error(delayed_straight)[0] > 5 * kneelab.metrics.rms_error(exact_straight)[0]
    # bent knee: the same delayed loop is stable and close to the exact one; the exact one never saturates
    assert np.all(kneelab.metrics.saturated_fraction(delayed_bent) == 0)
    np.testing.assert_allclose(kneelab.metrics.rms_error(delayed_bent), kneelab.metrics.rms_error(exact_bent), rtol=1e-2)
    assert np.all(kneelab.metrics.saturated_fraction(exact_straight) == 0)


BUILTIN = [("backstepping", {"gains": [9, 9, 9, 9]}), ("adaptive-backstepping", {"gains": [11, 12, 15, 20], "gamma": [500, 500]}),
           ("none", {})]


@pytest.mark.parametrize("kind,kw", BUILTIN, ids=[k for k, _ in BUILTIN])
def test_controller_contract(kind, kw):
    """Every registered controller: shapes, finiteness, no hidden mutation, determinism."""
    assert set(CONTROLLERS) == {k for k, _ in BUILTIN}
    ctrl = CONTROLLERS[kind](**kw)
    if hasattr(ctrl, "bind"):
        ctrl = ctrl.bind(TwoLinkLeg())
    s0 = np.array(ctrl.initial_state(), dtype=float)
    s_copy = s0.copy()
    ref = SINE(0.3)
    x = np.array([0.1, -0.2, 0.3, 0.4])
    out1 = ctrl.step(0.3, x, ref, s0, 1e-3)
    out2 = ctrl.step(0.3, x, ref, s0, 1e-3)
    assert np.shape(out1.tau) == (2,) and np.all(np.isfinite(out1.tau))
    np.testing.assert_array_equal(out1.tau, out2.tau)
    np.testing.assert_array_equal(out1.state, out2.state)
    np.testing.assert_array_equal(s0, s_copy)
    assert np.shape(out1.state) == np.shape(s0)


@pytest.mark.parametrize("bad", [[9, 9, 9], [9, -1, 9, 9], [9, 9, float("nan"), 9], "fast"])
def test_controllers_reject_bad_gains(bad):
    with pytest.raises(ConfigError, match="gains"):
        Backstepping(bad)
    with pytest.raises(ConfigError, match="gains"):
        AdaptiveBackstepping(bad)


def test_controllers_reject_unknown_form_and_law():
    with pytest.raises(ConfigError, match="form"):
        Backstepping(form="matrix")
    with pytest.raises(ConfigError, match="adaptive_law"):
        AdaptiveBackstepping(adaptive_law="magic")
    with pytest.raises(ConfigError, match="gamma"):
        AdaptiveBackstepping(gamma=[-1, 2])


def test_per_link_paper_law_is_the_lyapunov_law_with_rescaled_gain():
    """dF^_i/dt = -gamma_i e2_i (paper, sign fixed) equals -(gamma_i M_ii) e2_i / M_ii (derived)."""
    M = np.diag(TwoLinkLeg().mass_matrix([0, 0]))
    g = np.array([765.1, 989.0])
    F = (1.212, 0.5843)
    ref = Sine(amplitude=(0.5, 0.5), frequency=(1 / (2 * np.pi),) * 2)
    a = kneelab.simulate(scenario(AdaptiveBackstepping(gamma=g, adaptive_law="paper", form="per-link"), F=F, ref=ref))
    b = kneelab.simulate(scenario(AdaptiveBackstepping(gamma=g * M, adaptive_law="lyapunov", form="per-link"), F=F, ref=ref))
    np.testing.assert_allclose(a.q, b.q, atol=1e-12)

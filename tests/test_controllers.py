"""Closed-loop physics of BC and ABC: Lyapunov decrease, analytic steady state, adaptation."""

from dataclasses import dataclass

import numpy as np
import pytest
from conftest import lyapunov_bc
from numba import njit

import kneelab
from kneelab import AdaptiveBackstepping, Backstepping, ConfigError, Scenario, SimulationError, TwoLinkLeg
from kneelab.controllers import CONTROLLERS
from kneelab.controllers.backstepping import GAINS, bs_core
from kneelab.disturbances import Constant
from kneelab.references import Sine
from kneelab.schema import param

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


@kneelab.register("controller", "test-delayed-per-link")
@dataclass(frozen=True, eq=False)
class DelayedPerLink(kneelab.Controller):
    """The per-link BC with the other link's acceleration taken from the previous sample
    (backward difference of the measured velocity): what one gets without solving the loop."""

    gains: np.ndarray = param((9.0, 9.0, 9.0, 9.0), GAINS)
    state_names = ("v1_prev", "v2_prev", "started")


@njit(cache=True)
def _delayed_kernel(p, s, t, y, r, Tc, lim):
    e21, e22, t1, t2, b12, b21, M11, M12, M22 = bs_core(p, 11, True, y, r)
    a1 = 0.0
    a2 = 0.0
    if s[2] != 0.0:
        a1 = (y[2] - s[0]) / Tc
        a2 = (y[3] - s[1]) / Tc
    s[0] = y[2]
    s[1] = y[3]
    s[2] = 1.0
    return t1 + b12 * a2, t2 + b21 * a1, 0.0, 0.0


DelayedPerLink.kernel = _delayed_kernel


def test_per_link_with_delayed_acceleration_is_unstable_within_16_degrees_of_a_straight_knee():
    """The delayed loop iterates tau_k = ... + B M^-1 tau_{k-1}, whose eigenvalues have modulus
    |M12| / (sqrt(M11 M22) - |M12|) > 1 exactly when 2 k cos(phi) > sqrt(M11 M22), phi = q1 - q2,
    k = m2 L1 r2: within phi* = arccos(sqrt(M11 M22) / (2 k)) = 16.2 deg of a straight knee."""
    leg = TwoLinkLeg()
    p = leg.params
    M = leg.mass_matrix([0.0, 0.0])
    k = p.m2 * p.L1 * p.r2
    phi_star = np.arccos(np.sqrt(M[0, 0] * M[1, 1]) / (2 * k))
    assert 16.0 < np.degrees(phi_star) < 16.4  # the value docs/derivation.md states

    def rho(phi):
        Mq = leg.mass_matrix([phi, 0.0])
        B = np.array([[0, Mq[0, 1]], [Mq[0, 1], 0]])
        return max(abs(np.linalg.eigvals(B @ np.linalg.inv(Mq))))

    assert rho(phi_star - 0.01) > 1 > rho(phi_star + 0.01)

    def run(ctrl, phi):  # both links swing together, so the knee angle q1 - q2 stays at phi
        ref = Sine(amplitude=(0.3, 0.3), frequency=(1 / (2 * np.pi),) * 2, offset=(phi / 2, -phi / 2))
        return kneelab.simulate(scenario(ctrl, F=(1.2, 0.6), ref=ref, duration=3.0))

    inside = run(DelayedPerLink(), phi_star - np.deg2rad(3))
    outside = run(DelayedPerLink(), phi_star + np.deg2rad(3))
    exact = run(Backstepping((9, 9, 9, 9), form="per-link"), phi_star - np.deg2rad(3))
    # 3 deg inside: the torque grows sample by sample until it chatters at the +-100 N m limit
    assert kneelab.metrics.saturated_fraction(inside)[0] > 0.3
    assert np.all(np.abs(np.diff(np.sign(inside.tau[-100:, 0]))) == 2)  # sign flips every sample
    assert kneelab.metrics.rms_torque(inside)[0] > 10 * kneelab.metrics.rms_torque(exact)[0]
    # 3 deg outside: the same delayed loop is stable, never saturates, and is close to the exact one
    assert np.all(kneelab.metrics.saturated_fraction(outside) == 0)
    exact_out = run(Backstepping((9, 9, 9, 9), form="per-link"), phi_star + np.deg2rad(3))
    np.testing.assert_allclose(kneelab.metrics.rms_error(outside), kneelab.metrics.rms_error(exact_out), rtol=0.05)
    assert np.all(kneelab.metrics.saturated_fraction(exact) == 0)


BUILTIN = sorted(k for k, c in CONTROLLERS.items() if c.__module__.startswith("kneelab."))


def test_the_builtin_registry():
    assert set(BUILTIN) == {"none", "backstepping", "adaptive-backstepping", "pid", "computed-torque", "sliding-mode",
                            "backstepping-sliding-mode", "impedance-fsm"}


@pytest.mark.parametrize("kind", BUILTIN)
def test_controller_contract(kind):
    """Every registered controller passes the public contract check (kneelab.check_controller)."""
    passed = kneelab.check_controller(CONTROLLERS[kind])
    assert len(passed) == 6


@pytest.mark.parametrize("kind", BUILTIN)
def test_every_default_runs_the_paper_scenario(kind):
    """`type = "..."` alone must run: each default controller on the paper's 10 s scenario."""
    if kind == "none":
        return  # open loop: the inverted leg falls (test_model shows it)
    if kind == "impedance-fsm":
        return  # knee-only, tau1 = 0, does not track: tests/test_impedance_fsm.py runs it on a knee-only gait
    sc = kneelab.scenario_from_dict({"controller": {"type": kind}, "disturbance": [{"type": "constant", "value": [1.212, 0.5843]}]})
    r = kneelab.simulate(sc)
    assert r.success and np.all(kneelab.metrics.rms_error(r) < 0.1)


class _NoKernel(kneelab.Controller):
    pass


def test_the_contract_check_catches_a_broken_controller():
    with pytest.raises(ConfigError, match="not registered"):
        kneelab.check_controller(dataclass(frozen=True, eq=False)(type("Unregistered", (kneelab.Controller,), {"kernel": _delayed_kernel})))
    with pytest.raises(ConfigError, match="no kernel"):
        kneelab.simulate(kneelab.scenarios.paper("bc").replace(controller=dataclass(frozen=True, eq=False)(_NoKernel)()))


@pytest.mark.parametrize("bad", [[9, 9, 9], [9, -1, 9, 9], [9, 9, float("nan"), 9], "fast", [True, 9, 9, 9], ["9", 9, 9, 9]])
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

"""Closed-loop physics of the related-work controllers (computed torque, PID, sliding mode, the
backstepping sliding mode with its disturbance observer) and of every built-in controller under
a mass/inertia mismatch of the plant.

Every bound below is derived in the test's docstring or comments from the controller's law and
the plant M(q) qdd + C qd + G + F = tau, with the torque held over each control period T
(zero-order hold). Two facts recur:

* ZOH lag: the applied torque tau(t_k) differs from the continuous law tau(t) by about
  -(t - t_k) tau_dot, i.e. on average by -(T/2) tau_dot: the sampled loop behaves like the
  continuous one with an extra load +(T/2) tau_dot (the "sampling floor", proportional to T).
* Scaling the plant's m1, m2, I1, I2 by s scales M, C and G by exactly s (they are linear in the
  masses), so the plant is s * (nominal model): a nominal-model controller then faces the
  equivalent load D(t) = F + (s - 1) tau_nom(t), tau_nom = M^ qdd + C^ qd + G^.
"""

import numpy as np
import pytest
from scipy import signal

import kneelab
from kneelab import (
    PID,
    AdaptiveBackstepping,
    Backstepping,
    BacksteppingSlidingMode,
    ComputedTorque,
    LegParams,
    SlidingMode,
    TwoLinkLeg,
    ZeroTorque,
)
from kneelab.disturbances import Constant
from kneelab.metrics import rms_torque_rate, saturated_fraction
from kneelab.references import Sine
from kneelab.scenarios import PAPER_DISTURBANCE, PAPER_GAMMA

LEG = TwoLinkLeg(LegParams.paper(), gravity="up")
PAPER = kneelab.scenarios.paper("bc", form="vector")  # q_d = 0.5 sin t, F = PAPER_DISTURBANCE, 1 kHz
F_PAPER = np.array(PAPER_DISTURBANCE)
T = 1e-3
REST = Sine(amplitude=0.0, offset=(0.1, -0.1))  # a constant set point: no sampling floor from the reference


def along_reference(ref, t, leg=LEG, stiffness=False):
    """The nominal model along the desired motion: M(q_d) (N, 2, 2), tau_d = M qdd_d + C qd_d + G
    (N, 2), G(q_d) (N, 2) and (with ``stiffness``) the gravity stiffness dG/dq (N, 2, 2), all from
    the numpy model."""
    M = np.empty((len(t), 2, 2))
    tau = np.empty((len(t), 2))
    G = np.empty((len(t), 2))
    KG = np.zeros((len(t), 2, 2))
    h = 1e-6
    for i, ti in enumerate(t):
        s = ref(ti)
        M[i] = leg.mass_matrix(s.q)
        tau[i] = leg.inverse_dynamics(s.q, s.qd, s.qdd)
        G[i] = leg.gravity(s.q)
        if stiffness:
            for j in range(2):
                dq = np.zeros(2)
                dq[j] = h
                KG[i, :, j] = (leg.gravity(s.q + dq) - leg.gravity(s.q - dq)) / (2 * h)
    return M, tau, G, KG


def solve(A, b):
    """Batched A^-1 b for A (N, 2, 2), b (N, 2)."""
    return np.linalg.solve(A, b[..., None])[..., 0]


def second_order_response(d, t, a, b):
    """e(t) of e'' + a e' + b e = d(t) from rest (d linearly interpolated between samples)."""
    _, e, _ = signal.lsim(([1.0], [1.0, a, b]), d, t)
    return e


# -- computed torque -------------------------------------------------------------------------------


def _ct_run(Tc):
    # dt = 0.5 ms for both periods, so that only the control period changes
    return kneelab.simulate(PAPER.replace(controller=ComputedTorque(), disturbances=(), dt=5e-4, control_period=Tc, duration=4.0))


def test_computed_torque_exact_model_tracks_a_sine_to_the_zoh_floor():
    """Exact model, no load: the continuous law gives M (e'' + Kd e' + Kp e) = tau_applied - tau_law
    with e = q - q_d. Under ZOH tau_applied - tau_law ~ -(T/2) tau_d_dot, so each joint obeys

        e'' + 20 e' + 100 e = -(T/2) [M(q_d)^-1 tau_d_dot]_i

    Predicted to ~0.5 %: what is neglected is the zero-mean 1 kHz sawtooth (attenuated by
    (omega_n/omega_s)^2 ~ 1e-4), the O(e) change of tau_dot, and O(T^2) terms. Tolerance 2 %.
    The impulse response of the critically damped PD loop is >= 0, so its L1 norm is its DC gain
    1/Kp: |e| <= (T/2) max|M^-1 tau_d_dot| / Kp is a rigorous bound. Halving T halves the error."""
    peaks = {}
    for Tc in (1e-3, 5e-4):
        r = _ct_run(Tc)
        tc = r.t[::2]  # the reference torque at 1 ms is smooth enough for a second-order gradient
        M, tau, _, _ = along_reference(r.scenario.reference, tc)
        d = -(Tc / 2) * solve(M, np.gradient(tau, tc, axis=0))
        d = np.column_stack([np.interp(r.t, tc, d[:, j]) for j in range(2)])
        pred = np.column_stack([second_order_response(d[:, j], r.t, 20.0, 100.0) for j in range(2)])
        e = r.error
        scale = np.abs(pred).max(axis=0)
        assert np.all(np.abs(e - pred).max(axis=0) <= 0.02 * scale)
        bound = np.abs(d).max(axis=0) / 100.0
        assert np.all(np.abs(e).max(axis=0) <= bound * 1.001)
        assert np.all(np.abs(e).max(axis=0) >= 0.9 * bound)  # the floor is real, not zero: ZOH sets it
        peaks[Tc] = np.abs(e).max(axis=0)
    ratio = peaks[1e-3] / peaks[5e-4]
    assert np.all((ratio > 1.95) & (ratio < 2.05)), ratio  # the floor is proportional to T


# -- PID --------------------------------------------------------------------------------------------

KP = np.array([358.0, 76.1])
KI = np.array([1790.0, 380.0])
F_SET = np.array([1.0, 0.5])


def _pid_setpoint(duration, **kw):
    sc = PAPER.replace(controller=PID(**kw), disturbances=(Constant(F_SET),), reference=REST,
                       initial_state=(0.0, 0.0, 0.0, 0.0), duration=duration)
    return kneelab.simulate(sc)


def test_pid_integral_action_regulates_a_constant_set_point_under_load():
    """At rest: kp e + ki I + G^(q) = G(q) + F with e = q_d - q. An equilibrium needs e = 0, so the
    integral carries the load: ki I = F exactly. The default gains put a triple pole near -15 rad/s
    per joint (t^2 exp(-15 t) ~ 1e-17 by 2.8 s; the coupling and the derivative filter move the
    poles a little), so after 2.8 s the error is below 1e-9 rad, 1e-6 of the F/kp (~3-7 mrad) a P
    controller would leave."""
    r = _pid_setpoint(3.0)
    e = r.q_ref - r.q
    assert np.max(np.abs(e[r.t >= 2.8])) < 1e-9
    I = np.column_stack([r.state("I1"), r.state("I2")])
    np.testing.assert_allclose(KI * I[-1], F_SET, rtol=1e-6)


def test_pid_without_integral_leaves_the_proportional_error():
    """ki = 0: at rest kp e = F + G(q) - G^(q). With gravity compensation (exact model) that is
    kp e = F: e = q_d - q = F/kp, load pushing the leg below its set point. Without it the
    inverted leg's gravity adds in: kp e = F + G(q_d - e), solved as a fixed point. Both settle as
    exp(-22 t) (poles of M s^2 + kd s + kp), so 2 s reach 1e-6 relative easily."""
    r = _pid_setpoint(2.0, ki=(0.0, 0.0))
    np.testing.assert_allclose((r.q_ref - r.q)[-1], F_SET / KP, rtol=1e-6)

    r = _pid_setpoint(2.0, ki=(0.0, 0.0), gravity_compensation=False)
    qd = np.array(REST.offset)
    e = F_SET / KP
    for _ in range(60):
        e = (F_SET + LEG.gravity(qd - e)) / KP
    np.testing.assert_allclose((r.q_ref - r.q)[-1], e, rtol=1e-6)
    assert np.all(np.abs(e - F_SET / KP) > 0.3 * F_SET / KP)  # gravity matters: the two cases differ


@pytest.mark.parametrize("period", [1e-3, 2e-3, 5e-3])
def test_pid_derivative_filter_is_the_exact_first_order_lag_for_the_control_period(period):
    """The derivative's filter is a first-order lag with cut-off f_c, sampled at T. For a constant
    input u its exact discretisation gives D(kT) = u (1 - exp(-2 pi f_c k T)): the filter constant
    a = 1 - exp(-2 pi f_c T) (derived once per run for the run's T) must be the one of *this* T."""
    ctrl = PID(kp=(0.0, 0.0), ki=(0.0, 0.0), kd=(1.0, 1.0), derivative_cutoff_hz=(20.0, 5.0),
               gravity_compensation=False).bind(LEG)
    u = np.array([0.3, -0.7])  # the reference's rate, at rest: e_dot = u
    s = ctrl.initial_state()
    for k in range(1, 41):
        out = ctrl.step(k * period, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, u[0], u[1], 0.0, 0.0), s, period)
        s = out.state
        D = u * (1.0 - np.exp(-2.0 * np.pi * np.array([20.0, 5.0]) * k * period))
        np.testing.assert_allclose(s[2:], D, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(out.tau, D, rtol=1e-12, atol=1e-15)  # kd = 1: tau = D


def test_pid_batch_sweep_of_the_cutoff_equals_single_runs():
    """simulate_batch derives the filter constants of every row of a sweep: each row equals its
    own simulate() bit for bit (a constant left from the scenario's cut-off would not)."""
    sc = PAPER.replace(controller=PID(), duration=1.0)
    fc = np.array([[5.0, 5.0], [50.0, 20.0], [200.0, 100.0]])
    b = kneelab.simulate_batch(sc, params={"derivative_cutoff_hz": fc})
    for i in range(len(fc)):
        r = kneelab.simulate(sc.replace(controller=PID(derivative_cutoff_hz=fc[i])))
        for key, got in (("rms_error", b.rms_error[i]), ("rms_torque_rate", b.rms_torque_rate[i]), ("max_abs_error", b.max_abs_error[i])):
            np.testing.assert_array_equal(got, r.stats[key], err_msg=f"run {i}: {key}")
    base = kneelab.simulate(sc).stats  # the scenario's own cut-off (50 Hz): every row differs from it
    assert all(not np.array_equal(b.rms_error[i], base["rms_error"]) for i in range(len(fc)))


# -- backstepping sliding mode and its disturbance observer ----------------------------------------


@pytest.mark.parametrize("L", [20.0, 100.0])
def test_bsmc_observer_estimate_converges_at_the_rate_L_sets(L):
    """The nonlinear disturbance observer gives F~' = -L F~ for a constant load; its forward-Euler
    update at the control period makes that F~_{k+1} = (1 - L T) F~_k exactly, up to the term
    L * integral(g(t) - g(t_k)) over a period, g = M_dot qd - C qd - G (the observer holds g at the
    sample), i.e. a floor of about (T/2) dG/dt: ~1e-4 N m for the slow motion of this transient at
    rest (measured 1e-4 F).

    Tolerance 1e-3 F. The comparison starts at row 2 so it does not depend on whether the logged
    estimate is the one used at the row's own sample or at the one before. The continuous-time
    rate exp(-L t) is off by ~L T/2 e^-1 F at t = 1/L: 4e-3 F for L = 20 and 2e-2 F for L = 100,
    so the test resolves the discrete rate."""
    sc = PAPER.replace(controller=BacksteppingSlidingMode(observer_gain=L), reference=REST, duration=0.3)
    r = kneelab.simulate(sc)
    Ft = F_PAPER - r.estimate
    k = np.arange(len(r.t))
    window = (k >= 2) & (r.t <= 5.0 / L)
    pred = Ft[2] * (1.0 - L * T) ** (k - 2)[:, None]
    assert np.all(np.abs(Ft - pred)[window].max(axis=0) <= 1e-3 * F_PAPER)
    # the estimate started at F^ = 0: row 2 holds F~_1 = (1 - LT) F or F~_2 = (1 - LT)^2 F (log convention)
    assert np.all((np.abs(Ft[2] - F_PAPER * (1 - L * T)) < 1e-3 * F_PAPER) | (np.abs(Ft[2] - F_PAPER * (1 - L * T) ** 2) < 1e-3 * F_PAPER))
    cont = Ft[2] * np.exp(-L * (r.t - r.t[2]))[:, None]
    if L == 100.0:
        assert np.all(np.abs(Ft - cont)[window].max(axis=0) > 1e-2 * F_PAPER)


def test_bsmc_removes_a_constant_load_as_abc_does():
    """With the observer's estimate in the law the backstepping loop sees only F~ (-> 0 at rest;
    on a sine, sampling residuals that the estimate partly absorbs). So at rest the error and
    F~ vanish (round-off: 1e-9 rad, 1e-8 relative); on the paper's sine under its load BSMC's late
    error, like ABC's, is below 1e-3 of BC's, which leaves e = -(I + K1 K2)^-1 M^-1 F ~ 20-40 mrad
    (the BSMC floor is ~(T/2) tau_dot / (M (1 + c1 c2)) ~ 1e-6 rad)."""
    rest = kneelab.simulate(PAPER.replace(controller=BacksteppingSlidingMode(), reference=REST, duration=3.0))
    assert np.max(np.abs(rest.error[rest.t > 2.5])) < 1e-9
    np.testing.assert_allclose(rest.estimate[-1], F_PAPER, rtol=1e-8)

    # on a reference with q1 != q2 (Coriolis and M_dot active) the estimate stays within the two
    # sampling terms: the ZOH lag of the torque, (T/2) tau_d_dot, and the observer's held
    # g = M_dot qd - n, (T/2) g_dot (measured 0.4-0.45 of their sum)
    coupled = Sine(amplitude=(0.5, 0.4), frequency=(0.5, 0.5), phase=(0.0, -0.6), offset=(0.1, -0.3))
    r = kneelab.simulate(PAPER.replace(controller=BacksteppingSlidingMode(), reference=coupled, duration=4.0))
    t = np.arange(0.0, 4.0, T)
    _, tau, _, _ = along_reference(coupled, t)
    g = np.array([LEG.mass_matrix_dot(coupled(ti).q, coupled(ti).qd) @ coupled(ti).qd - LEG.bias(coupled(ti).q, coupled(ti).qd) for ti in t])
    bound = (T / 2) * (np.abs(np.gradient(tau, t, axis=0)).max(axis=0) + np.abs(np.gradient(g, t, axis=0)).max(axis=0))
    assert np.all(np.abs(r.estimate - F_PAPER)[r.t > 2.0].max(axis=0) <= bound)

    sc = PAPER.replace(duration=6.0)
    late = lambda r: np.abs(r.error[r.t > 4.0]).max(axis=0)  # noqa: E731
    bc = late(kneelab.simulate(sc))
    bsmc = late(kneelab.simulate(sc.replace(controller=BacksteppingSlidingMode())))
    abc = late(kneelab.simulate(kneelab.scenarios.paper("abc", form="vector").replace(duration=6.0)))
    M0 = LEG.mass_matrix([0.0, 0.0])
    e_bc = np.abs(np.linalg.solve(M0, F_PAPER)) / 82.0
    assert np.all(bc > 0.9 * e_bc) and np.all(bc < 1.1 * e_bc)  # BC's load-induced error, for scale
    assert np.all(bsmc < 1e-3 * bc)
    assert np.all(abc < 1e-3 * bc)


# -- sliding mode -----------------------------------------------------------------------------------


def test_boundary_layer_keeps_the_torque_rate_smooth_where_sign_switching_chatters():
    """Boundary layer: the law is smooth; at steady state s -> -F phi/k is constant, so tau ->
    tau_d + F and the torque rate is the reference's, rms(tau_d_dot). The one transient is the layer
    filling: the offset F builds up as 1 - exp(-t/tau_s), tau_s = phi M_ii/k_i, adding
    F^2/(2 tau_s) to the integral of rate^2. So

        rms(tau_d_dot) <= rms rate <= sqrt(rms(tau_d_dot)^2 + F^2/(2 tau_s D)) (5 % margin).

    Sign switching: each control sample at which s changes sign switches the torque by 2k, so
    the rms rate is 2k/T sqrt(p), p the fraction of samples that switch (the smooth part adds
    ~rate_d^2 / (2k/T)^2 ~ 1e-7 relative; tolerance 3 % for the s-sign bookkeeping). With
    k = [10, 5] N m that is ~1e4 N m/s: over 1000 times the layer's."""
    sc = PAPER.replace(duration=4.0)
    smooth = kneelab.simulate(sc.replace(controller=SlidingMode()))
    sign = kneelab.simulate(sc.replace(controller=SlidingMode(switching="sign")))
    k = np.array([10.0, 5.0])
    phi = 0.5
    lam = 10.0

    t = np.arange(0.0, 4.0 + T / 2, T)
    _, tau_d, _, _ = along_reference(sc.reference, t)
    rate_d = np.sqrt(np.mean((np.diff(tau_d, axis=0) / T) ** 2, axis=0))
    tau_s = phi * np.diag(LEG.mass_matrix([0.0, 0.0])) / k
    bound = np.sqrt(rate_d**2 + F_PAPER**2 / (2 * tau_s * 4.0))
    rate = rms_torque_rate(smooth)
    assert np.all(rate >= 0.95 * rate_d) and np.all(rate <= 1.05 * bound), (rate, rate_d, bound)

    s = sign.qd - sign.qd_ref + lam * sign.error  # perfect sensors: what the controller saw
    p = np.mean(np.sign(s[1:]) != np.sign(s[:-1]), axis=0)
    chatter = rms_torque_rate(sign)
    np.testing.assert_allclose(chatter, 2 * k / T * np.sqrt(p), rtol=0.03)
    assert np.all(p > 0.5)  # it switches at most samples: chattering at the sampling rate
    assert np.all(chatter / rate > 1000)


@pytest.mark.parametrize("lam,k,phi", [((10.0, 10.0), (10.0, 5.0), (0.5, 0.5)), ((6.0, 14.0), (8.0, 3.0), (0.3, 0.8))])
def test_sliding_mode_constant_load_leaves_the_boundary_layer_error(lam, k, phi):
    """Exact model: M s_dot = -k sat(s/phi) - F. With |F_i| < k_i the state stays in the layer,
    where the law is linear and s -> -F phi/k; at rest s = lambda e, so e = -F phi/(k lambda).
    The slowest rate is min(lambda) >= 6 1/s: after 3 s, exp(-18) ~ 1e-8, so 1e-6 relative holds.
    On a moving reference the s-dynamics do not see the reference (exact model), so the same
    offset appears, plus the ZOH floor (T/2) tau_dot phi/(k lambda) ~ 0.4 % of it: tolerance 1 %."""
    lam, k, phi = (np.array(v) for v in (lam, k, phi))
    F = np.array([1.0, -0.5])
    assert np.all(np.abs(F) < k)
    e_ss = -F * phi / (k * lam)
    ctrl = SlidingMode(lam=lam, k=k, phi=phi)
    r = kneelab.simulate(PAPER.replace(controller=ctrl, disturbances=(Constant(F),), reference=REST, duration=3.0))
    np.testing.assert_allclose(r.error[-1], e_ss, rtol=1e-6)

    # the layer fills as the sampled first-order system M s' = -K_phi s - F, K_phi = diag(k/phi),
    # with the torque held: s_k+1 = s_k - T M^-1 (K_phi s_k + F) from s_0 = 0 (started on the set
    # point), to O(lambda T) ~ 1 % of the layer's pole (measured 2.5e-3 |s_ss|); the continuous
    # exp(-M^-1 K_phi t) would be off by ~aT/2 = 1.5-4 %. Tolerance 1e-2 |s_ss|.
    s = r.qd - r.qd_ref + lam * r.error
    Kphi = np.diag(k / phi)
    s_ss = -np.linalg.solve(Kphi, F)
    A = np.eye(2) - T * np.linalg.solve(LEG.mass_matrix(REST.offset), Kphi)
    pred = np.empty((500, 2))
    Ak = np.eye(2)
    for i in range(500):
        pred[i] = (np.eye(2) - Ak) @ s_ss
        Ak = A @ Ak
    assert np.all(np.abs(s[:500] - pred).max(axis=0) <= 1e-2 * np.abs(s_ss))
    r = kneelab.simulate(PAPER.replace(controller=ctrl, disturbances=(Constant(F),), duration=6.0))
    late = r.error[r.t > 4.0]
    np.testing.assert_allclose(late, np.broadcast_to(e_ss, late.shape), rtol=0.01)


# -- +-30 % mass and inertia mismatch ----------------------------------------------------------------
#
# Plant = s * nominal (s = 0.7, 1.3). Writing tau = tau_nom(actual motion) + feedback, the plant
# needs feedback = D + s M^ (qdd - ...) with D = F + (s - 1) tau_nom. Each controller's quasi-static
# answer to a slowly varying D (q_d = 0.5 sin t, omega = 1 rad/s, far below every loop's bandwidth):
#
# * BC (vector):  M^ (e'' + 18 e' + 82 e) = -D. The part (s - 1) G^(q) of D depends on the actual
#   q = q_d + e: linearised, (s - 1) dG/dq e moves to the left (gravity "up": a negative
#   stiffness). Quasi-static: (82 M^ + (s - 1) dG/dq) e = -D(q_d).
# * CT: (100 M^ + (s - 1) dG/dq) e = -D.      * SMC (layer): (k lambda/phi + (s - 1) dG/dq) e = -D.
#   These neglect the loop dynamics (omega/omega_cl ~ 0.1 in phase and amplitude) and O(e^2):
#   tolerance 20 % on the peak error (measured <= 12 %).
# * PID (integral action): kp e + ki int(e) = P(t), P = s (tau_nom - G^) + (s - 1) G^ + F (the PID
#   compensates only G^): e = q - q_d ~ -P_dot/ki. Tolerance 5 % (|ki + j omega kp| = 1.02 ki).
# * ABC: F^ tracks D, so F^_dot ~ D_dot: law "paper" F^_dot = -Gamma e2 gives e2 = -Gamma^-1 D_dot,
#   "lyapunov" F^_dot = -Gamma M^-1 e2 gives e2 = -M^ Gamma^-1 D_dot; e ~ K1^-1 e2 (e2 = e' + K1 e,
#   neglected e'/(K1 e) ~ omega/c1 = 9 % in phase, 0.4 % in amplitude). Tolerance 5 %.
# * BSMC: the observer lags D by 1/L, F~ = D_dot/L; in the layer the sliding term adds
#   K_phi = diag(k/phi) on e2: (M^ (I + K2 K1) + K_phi K1) e = -D_dot/L. Tolerance 5 %.
# * SMC with sign switching: sliding (k > |D|, checked) within the chattering band |s| <~ 2 k T/M_ii,
#   so |e| <= 2 k T/(M_ii lambda): a bound, not a prediction.
# * none (ZeroTorque): the open-loop inverted leg (gravity "up") falls: predicted failure, checked
#   as |e| > pi/2 within 1.5 s (the linearised fall grows as exp(sqrt(dG/dq / M) t) ~ exp(6 t)).

P0 = LegParams.paper()
LATE = 6.0
K1_ABC = np.array([11.0, 15.0])


def scaled_plant(s):
    return TwoLinkLeg(P0.replace(m1=P0.m1 * s, m2=P0.m2 * s, I1=P0.I1 * s, I2=P0.I2 * s), gravity="up")


@pytest.fixture(scope="module")
def nominal_along_paper_reference():
    t = np.arange(LATE - 0.1, 10.0 + T / 2, T)
    M, tau, G, KG = along_reference(PAPER.reference, t, stiffness=True)
    return t, M, tau, G, KG


def _pred_bc(s, M, tau, G, KG, tdot, Gdot):
    return -solve(82.0 * M + (s - 1) * KG, F_PAPER + (s - 1) * tau)


def _pred_ct(s, M, tau, G, KG, tdot, Gdot):
    return -solve(100.0 * M + (s - 1) * KG, F_PAPER + (s - 1) * tau)


def _pred_smc(s, M, tau, G, KG, tdot, Gdot):
    return -solve(np.diag([10.0 * 10.0 / 0.5, 5.0 * 10.0 / 0.5]) + (s - 1) * KG, F_PAPER + (s - 1) * tau)


def _pred_pid(s, M, tau, G, KG, tdot, Gdot):
    Pdot = s * (tdot - Gdot) + (s - 1) * Gdot
    return -Pdot / KI


def _pred_abc_paper(s, M, tau, G, KG, tdot, Gdot):
    return -((s - 1) * tdot) / (np.array(PAPER_GAMMA) * K1_ABC)


def _pred_abc_lyapunov(s, M, tau, G, KG, tdot, Gdot):
    return -np.einsum("nij,nj->ni", M, (s - 1) * tdot / 50.0) / K1_ABC


def _pred_bsmc(s, M, tau, G, KG, tdot, Gdot):
    A = M @ (np.eye(2) + 81.0 * np.eye(2)) + np.diag([2.0 / 0.5, 1.0 / 0.5]) * 9.0
    return -solve(A, (s - 1) * tdot / 50.0)


MISMATCH_CASES = {
    "backstepping": (lambda: Backstepping(form="vector"), _pred_bc, 0.20),
    "computed-torque": (ComputedTorque, _pred_ct, 0.20),
    "sliding-mode": (SlidingMode, _pred_smc, 0.20),
    "pid": (PID, _pred_pid, 0.05),
    "adaptive-backstepping-paper": (lambda: kneelab.scenarios.paper("abc", form="vector").controller, _pred_abc_paper, 0.05),
    "adaptive-backstepping-lyapunov": (lambda: AdaptiveBackstepping(form="vector"), _pred_abc_lyapunov, 0.05),
    "backstepping-sliding-mode": (BacksteppingSlidingMode, _pred_bsmc, 0.05),
}


@pytest.mark.parametrize("s", [0.7, 1.3])
@pytest.mark.parametrize("name", list(MISMATCH_CASES))
def test_mass_mismatch_error_is_the_equivalent_load_response(name, s, nominal_along_paper_reference):
    make, predict, tol = MISMATCH_CASES[name]
    t, M, tau, G, KG = nominal_along_paper_reference
    tdot = np.gradient(tau, t, axis=0)
    Gdot = np.gradient(G, t, axis=0)
    r = kneelab.simulate(PAPER.replace(controller=make(), plant=scaled_plant(s)), throw=False)
    assert r.success, r.message
    assert np.all(saturated_fraction(r) == 0.0)
    late = r.t >= LATE
    w = t >= LATE - T / 2
    e = r.error[late]
    e_pred = predict(s, M, tau, G, KG, tdot, Gdot)[w]
    peak = np.abs(e).max(axis=0)
    pred = np.abs(e_pred).max(axis=0)
    assert np.all(np.abs(peak / pred - 1) <= tol), (peak, pred)
    # pointwise, the quasi-static answer misses the loop's phase lag (~omega/omega_cl <= 0.2 rad,
    # measured <= 0.36 with the amplitude error): 0.4 of the peak; a wrong sign would give ~2
    assert np.all(np.abs(e - e_pred).max(axis=0) <= 0.4 * pred)


@pytest.mark.parametrize("s", [0.7, 1.3])
def test_mass_mismatch_sign_sliding_mode_stays_in_its_chattering_band(s, nominal_along_paper_reference):
    t, M, tau, G, KG = nominal_along_paper_reference
    k = np.array([10.0, 5.0])
    D = F_PAPER + (s - 1) * tau
    assert np.all(np.abs(D).max(axis=0) < k)  # the switching gain dominates the equivalent load
    r = kneelab.simulate(PAPER.replace(controller=SlidingMode(switching="sign"), plant=scaled_plant(s)), throw=False)
    assert r.success, r.message
    band = 2 * k * T / (np.diag(LEG.mass_matrix([0.0, 0.0])) * 10.0)
    assert np.all(np.abs(r.error[r.t >= 1.0]).max(axis=0) <= band)


@pytest.mark.parametrize("s", [0.7, 1.0, 1.3])
def test_open_loop_inverted_leg_falls_at_any_mass(s):
    """The predicted failure of the one built-in that does not control: ZeroTorque."""
    r = kneelab.simulate(PAPER.replace(controller=ZeroTorque(), plant=scaled_plant(s), duration=1.5), throw=False)
    assert np.max(np.abs(r.error)) > np.pi / 2

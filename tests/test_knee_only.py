"""Knee-only prosthesis (``actuated = "knee"``): the thigh follows the reference (the wearer's
hip moves it), only the knee torque is applied, and the logged tau1 is the hip torque the wearer
supplies.

With the thigh prescribed, qdd1 = qdd_d1, the shank obeys the scalar equation

    M22 qdd2 + M21(q) qdd_d1 + n2(q, qd) + F2 = tau2,       M22 = I2 + m2 r2^2 (a constant),

so every nominal-model law cancels M21 qdd_d1 + n2 exactly and leaves a *linear* knee error
equation. With e3 = q2 - q2_d, e4 = e3' + c3 e3 the backstepping law tau2 = M22 v2 + M21 qdd_d1 + n2
gives e4' = -e3 - c4 e4 - F2/M22. Under the zero-order hold the applied torque lags the continuous
law by ~(T/2) tau2_dot, an extra load that sets the sampling floor (proportional to T).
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
    Scenario,
    SlidingMode,
    TwoLinkLeg,
)
from kneelab.disturbances import Constant
from kneelab.metrics import saturated_fraction
from kneelab.references import Sine
from kneelab.scenarios import PAPER_GAMMA

KNEE = TwoLinkLeg(gravity="up", actuated="knee")
M22 = KNEE.mass_matrix([0.0, 0.0])[1, 1]  # I2 + m2 r2^2, the same at every q
#: gait-like: thigh +-0.4 rad, shank +-0.6 rad lagging it, at 1 Hz (a brisk walk's stride rate)
GAIT = Sine(amplitude=(0.4, 0.6), frequency=(1.0, 1.0), phase=(0.0, -0.9), offset=(0.05, -0.25))
REST = Sine(amplitude=0.0, offset=(0.2, -0.3))
F = np.array([1.0, 0.5])  # thigh load (carried by the wearer), knee load
T = 1e-3


def knee_scenario(ctrl, *, leg=KNEE, ref=GAIT, load=None, **kw):
    kw.setdefault("duration", 3.0)
    dist = () if load is None else (Constant(load),)
    return Scenario(model=leg, controller=ctrl, reference=ref, disturbances=dist, **kw)


def knee_torque_along(ref, t, leg=KNEE):
    """tau2_d = M21 qdd_d1 + M22 qdd_d2 + n2 along the reference (numpy model), evaluated every
    2 ms and interpolated (the signal is a smooth 1 Hz wave) to save time."""
    tc = np.arange(t[0], t[-1] + 2e-3, 2e-3)
    tau = np.array([leg.inverse_dynamics(ref(ti).q, ref(ti).qd, ref(ti).qdd)[1] for ti in tc])
    return np.interp(t, tc, tau), np.interp(t, tc, np.gradient(tau, tc))


def max_knee_torque_rate(ref, leg=KNEE):
    t = np.arange(0.0, 1.0, 1e-3)  # one period of GAIT (and of REST)
    return np.abs(knee_torque_along(ref, t, leg)[1]).max()


# -- kinematics and the hip torque ------------------------------------------------------------------


@pytest.mark.parametrize("gravity", ["up", "down"])
def test_thigh_follows_reference_and_hip_torque_is_the_inverse_dynamics(gravity):
    """q1 is the reference's at every sample (set, not integrated: round-off only). The torques are
    checked against the equations of motion with qdd2 from the logged states: on each hold interval
    [t_k, t_k+1] the torque is constant and the motion smooth, so the cubic Hermite fit of q2, qd2 at
    both ends gives qdd2(t_k) with error ~ T^2 |q2''''| / 12 ~ 1e-4 rad/s^2 ((2 pi)^4 0.6 = 935
    rad/s^4), i.e. ~1e-5 N m through M12 and M22. Tolerance 1e-4 N m: 1000x below a one-sample shift
    of the logged hip torque (|tau1_k+1 - tau1_k| ~ 0.1 N m) and 1e4x below dropping F1 = 1 N m.

    hip:  tau1 = M11 qdd_d1 + M12 qdd2 + n1 + F1  (what the wearer must supply)
    knee: tau2 = M21 qdd_d1 + M22 qdd2 + n2 + F2  (the applied knee torque drives the shank)

    PID is used because its kernel returns a non-zero tau1 (gravity compensation of the thigh):
    changing its thigh gains must change nothing, as tau1 is never applied."""
    leg = TwoLinkLeg(gravity=gravity, actuated="knee")
    r = kneelab.simulate(knee_scenario(PID(), leg=leg, load=F, duration=2.0))
    np.testing.assert_allclose(r.q[:, 0], r.q_ref[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.qd[:, 0], r.qd_ref[:, 0], rtol=0, atol=1e-12)

    q, v = r.q[:, 1], r.qd[:, 1]
    qdd2 = (6.0 * (q[1:] - q[:-1]) - T * (4.0 * v[:-1] + 2.0 * v[1:])) / T**2
    hip = np.empty(len(qdd2))
    knee = np.empty(len(qdd2))
    for k in range(len(qdd2)):
        x = r.x[k]
        qdd = np.array([GAIT(r.t[k]).qdd[0], qdd2[k]])
        tau = leg.inverse_dynamics(x[:2], x[2:], qdd, disturbance=F)
        hip[k], knee[k] = tau
    np.testing.assert_allclose(r.tau[:-1, 0], hip, rtol=0, atol=1e-4)
    np.testing.assert_allclose(r.tau[:-1, 1], knee, rtol=0, atol=1e-4)
    assert np.abs(np.diff(r.tau[:, 0])).max() > 300 * 1e-4  # the tolerance resolves a sample shift

    other = kneelab.simulate(knee_scenario(PID(kp=(900.0, 76.1), ki=(0.0, 380.0), kd=(50.0, 5.07)), leg=leg, load=F, duration=2.0))
    np.testing.assert_array_equal(other.x, r.x)
    np.testing.assert_array_equal(other.tau, r.tau)


# -- backstepping: sampling floor, Lyapunov decrease, constant load ---------------------------------

BC_GAINS = np.array([3.0, 4.0, 6.0, 8.0])  # c1, c2 (unused at the knee) differ from c3, c4 on purpose
C3, C4 = BC_GAINS[2], BC_GAINS[3]


def _bc_run(Tc, x0="on-reference", load=None, ref=GAIT, form="vector", duration=3.0):
    return kneelab.simulate(knee_scenario(Backstepping(BC_GAINS, form=form), ref=ref, load=load, dt=5e-4,
                                          control_period=Tc, initial_state=x0, duration=duration))


def test_bc_knee_tracks_a_sine_to_the_zoh_floor():
    """No load: e3'' + (c3 + c4) e3' + (1 + c3 c4) e3 = -(T/2) tau2_d_dot / M22 (the ZOH lag),
    from e3 = 0. Predicted to ~0.2 % (what is neglected: the 1 kHz sawtooth, O(T^2) and O(e)
    terms); tolerance 2 %. With c3 = 6, c4 = 8 the loop s^2 + 14 s + 49 is critically damped, so its
    impulse response is >= 0 and |e3| <= (T/2) max|tau2_d_dot| / (M22 (1 + c3 c4)) exactly.
    Halving the control period halves the error."""
    peaks = []
    for Tc in (1e-3, 5e-4):
        r = _bc_run(Tc)
        _, tdot = knee_torque_along(GAIT, r.t)
        d = -(Tc / 2) * tdot / M22
        _, pred, _ = signal.lsim(([1.0], [1.0, C3 + C4, 1 + C3 * C4]), d, r.t)
        e = r.q[:, 1] - r.q_ref[:, 1]
        assert np.abs(e - pred).max() <= 0.02 * np.abs(pred).max()
        bound = np.abs(d).max() / (1 + C3 * C4)
        assert np.abs(e).max() <= 1.001 * bound  # (the 1 Hz gait is near the loop's 7 1/s: ~0.55 of it)
        peaks.append(np.abs(e).max())
    assert 1.95 < peaks[0] / peaks[1] < 2.05


def test_bc_knee_lyapunov_function_decreases_to_the_sampling_floor():
    """V = 1/2 e3^2 + 1/2 e4^2: continuous time, V' = -c3 e3^2 - c4 e4^2 <= -2 min(c3, c4) V.
    Sampled, the ZOH adds e4 d/M22 with |d| <= T max|tau2_dot| (the instantaneous lag), so
    V' < 0 wherever sqrt(2V) min(c) > |d|/M22, i.e. above V_f = (T max|tau2_dot| / M22)^2 / (2 min(c)^2).
    Checked: V falls at every sample above V_f, V <= V0 exp(-2 min(c) t) until it reaches V_f, once
    below V_f it stays below, and where V > 100 V_f the sampled V' matches -c3 e3^2 - c4 e4^2 to
    10 % (the ZOH term is at most |d|/(M22 min(c) sqrt(2V)) = 10 % of the dissipation there).
    The late floor (max V after 2 s) scales as T^2: 4x from 1 ms to 0.5 ms."""
    r0 = GAIT(0.0)
    x0 = (0.0, r0.q[1] + 0.3, 0.0, r0.qd[1] - 1.0)
    cmin = min(C3, C4)
    floors = []
    for Tc in (1e-3, 5e-4):
        r = _bc_run(Tc, x0=x0)
        e3 = r.q[:, 1] - r.q_ref[:, 1]
        e4 = r.qd[:, 1] - r.qd_ref[:, 1] + C3 * e3
        V = 0.5 * (e3**2 + e4**2)
        Vf = (Tc * max_knee_torque_rate(GAIT) / M22) ** 2 / (2 * cmin**2)
        assert V[0] > 100 * Vf
        above = V[:-1] > Vf
        assert np.all(np.diff(V)[above] < 0)
        hit = np.argmax(V <= Vf)
        assert hit > 0 and np.all(V[hit:] <= Vf)
        assert np.all(V[:hit] <= V[0] * np.exp(-2 * cmin * r.t[:hit]) * 1.001)
        dV = np.gradient(V, r.t)
        diss = -(C3 * e3**2 + C4 * e4**2)
        far = V > 100 * Vf
        assert far.sum() > 50
        assert np.all(np.abs(dV[far] - diss[far]) <= 0.1 * np.abs(diss[far]))
        floors.append(V[r.t > 2.0].max())
    assert 3.6 < floors[0] / floors[1] < 4.4


@pytest.mark.parametrize("form", ["vector", "per-link"])
def test_bc_knee_constant_load_steady_error(form):
    """Closed loop e4' = -e3 - c4 e4 - F2/M22 with e4 = e3' + c3 e3: at rest e3' = 0, e4 = c3 e3,
    so e3 = -F2 / (M22 (1 + c3 c4)). F1 loads the wearer, not the knee. Settling: the loop is
    critically damped at 7 1/s, (1 + 7t) exp(-7t) ~ 2e-8 at 3 s: 1e-6 relative holds.
    Any reference: the knee error equation is linear (exact model), so on the gait the run with
    the load minus the run without it gives the same offset; the ZOH residual differs between the
    two runs only through the state's O(e) change: tolerance 2e-3 (measured 6e-4)."""
    e_ss = -F[1] / (M22 * (1 + C3 * C4))
    r = _bc_run(1e-3, load=F, ref=REST, form=form)
    np.testing.assert_allclose(r.q[-1, 1] - r.q_ref[-1, 1], e_ss, rtol=1e-6)

    r = _bc_run(1e-3, load=F, form=form)
    r0 = _bc_run(1e-3, form=form)
    late = r.t > 2.0
    de = (r.q[:, 1] - r0.q[:, 1])[late]
    np.testing.assert_allclose(de, e_ss, rtol=2e-3)


# -- adaptive backstepping --------------------------------------------------------------------------

ABC_GAINS = np.array([11.0, 12.0, 15.0, 20.0])


def abc_discrete(gamma, n, F2, c3=15.0, c4=20.0):
    """The sampled knee loop at rest, exactly: over each hold interval the knee acceleration is the
    constant a_k = -c3 e3'_k - e3_k - c4 e4_k + (F^_k - F2)/M22 (the law cancels M21 qdd1 + n2 at
    t_k; for a constant reference nothing else changes but gravity's O(T e3') drift), and F^ takes
    one forward-Euler step of the Lyapunov law dF^2/dt = -gamma e4 / M22. Returns e3, F^ (n, 2)."""
    e, ed, Fh = 0.0, 0.0, 0.0
    out = np.empty((n, 2))
    for k in range(n):
        out[k] = e, Fh
        e4 = ed + c3 * e
        a = -c3 * ed - e - c4 * e4 + (Fh - F2) / M22
        e, ed, Fh = e + T * ed + 0.5 * T * T * a, ed + T * a, Fh - T * gamma * e4 / M22
    return out


@pytest.mark.parametrize("gamma", [50.0, 20.0])
def test_abc_knee_lyapunov_law_learns_the_knee_load(gamma):
    """Both forms reduce to dF^2/dt = -gamma e4/M22 in knee mode (runs identical). With F~ = F2 - F^2:
    e4' = -e3 - c4 e4 - F~/M22, F~' = gamma e4/M22, and V = 1/2 e3^2 + 1/2 e4^2 + F~^2/(2 gamma)
    has V' = -c3 e3^2 - c4 e4^2, so e3 -> 0 and F^2 -> F2.

    The rate is the sampled loop's: its oscillatory pair (continuous -10 +- 62j 1/s for gamma = 50)
    loses ~omega^2 T/2 = 2 1/s of damping to the Euler step and the ZOH, so the continuous model is
    off by ~8 % of F2; the exact discrete recursion (abc_discrete) predicts e3 and F^2 to 4e-4.
    Tolerance 2e-3 (the neglected gravity drift between samples is ~(T/2)|dn2/dq2|/(M22 (c3 + c4))
    ~ 5e-4 relative). At the end (4 s, ~exp(-8 * 4) below the start) e3 < 1e-12 rad, F^2 = F2 to 1e-9;
    F^1 never moves (the wearer carries F1)."""
    runs = {}
    for form in ("vector", "per-link"):
        ctrl = AdaptiveBackstepping(ABC_GAINS, gamma=gamma, form=form)
        runs[form] = kneelab.simulate(knee_scenario(ctrl, ref=REST, load=F, duration=4.0))
    r = runs["vector"]
    np.testing.assert_array_equal(runs["per-link"].x, r.x)
    np.testing.assert_array_equal(runs["per-link"].estimate, r.estimate)
    pred = abc_discrete(gamma, len(r.t), F[1])
    e3 = r.q[:, 1] - r.q_ref[:, 1]
    assert np.abs(e3 - pred[:, 0]).max() <= 2e-3 * np.abs(pred[:, 0]).max()
    assert np.abs(r.state("Fhat2") - pred[:, 1]).max() <= 2e-3 * F[1]
    assert abs(e3[-1]) < 1e-12
    np.testing.assert_allclose(r.state("Fhat2")[-1], F[1], rtol=1e-9)
    assert np.all(r.state("Fhat1") == 0.0)


def test_abc_knee_on_a_gait_absorbs_the_load_and_the_zoh_lag():
    """On the gait the estimate converges to F2 plus the ZOH lag it also absorbs: the applied torque
    lags the law by (T/2) tau2_dot on average, which the plant feels as an extra load, so
    F^2 -> F_eff = F2 + (T/2) tau2_d_dot (to 10 % of the lag term, whose amplitude is ~0.02 N m).
    What is left is the adaptation's own lag: F^2' = -gamma e4/M22 ~ F_eff' gives
    |e4| ~ M22 (T/2) |tau2_d''| / gamma, and e3 = e4/(s + c3) at the gait's omega = 2 pi:
    peak |e3| ~ M22 (T/2) max|tau2_d''| / (gamma |j omega + c3|) ~ 2e-5 rad, 15 % (harmonics and
    the F~ neglected in F^ ~ F_eff), 1/700 of BC's offset F2/(M22 (1 + c3 c4))."""
    gamma = 50.0
    r = kneelab.simulate(knee_scenario(AdaptiveBackstepping(ABC_GAINS, gamma=gamma), load=F, duration=6.0))
    late = r.t > 3.0
    _, tdot = knee_torque_along(GAIT, r.t)
    lag = (T / 2) * tdot
    np.testing.assert_allclose(r.state("Fhat2")[late] - F[1], lag[late], rtol=0, atol=0.1 * np.abs(lag).max())
    e_pred = M22 * np.abs(np.gradient(lag, r.t)).max() / (gamma * np.hypot(ABC_GAINS[2], 2 * np.pi))
    peak = np.abs(r.q[late, 1] - r.q_ref[late, 1]).max()
    assert abs(peak / e_pred - 1) < 0.15, (peak, e_pred)
    assert peak < 2e-3 * F[1] / (M22 * (1 + ABC_GAINS[2] * ABC_GAINS[3]))


# -- every built-in controller on a gait-like sine --------------------------------------------------
#
# The knee error each should leave under the constant knee load F2 at 1 kHz, from its own law:
#   load offset                         + ZOH floor, (T/2) max|tau2_d_dot| / (M22 K) with K the
#                                         loop's static stiffness per unit M22
#   BC      F2 / (M22 (1 + c3 c4))        K = 1 + c3 c4 = 82
#   CT      F2 / (M22 kp)                 K = kp = 100
#   SMC     F2 phi / (k lambda)           K = k lambda / (phi M22)
#   sign    chattering band 2 k T / (M22 lambda) (sliding, k > F2): a bound
#   ABC, ABC "paper", BSMC: 0 (the load is learnt), at most BC's floor with their gains
#   PID     no feed-forward: M22 e'' + kd D + kp e + ki int(e) = tau2_d - G2 + F2 (e = q_d - q), a
#           linear loop (the derivative filtered at 50 Hz) simulated on P(t) and compared to 5 %.
# For the linear ones the late peak error lies in [offset - floor, offset + floor] (10 % margin).
# ZeroTorque is left out on purpose: with no knee torque the shank is a passive pendulum driven by
# the thigh (hanging, its own frequency sqrt(m2 r2 g / M22) = 6.05 rad/s is the gait's 2 pi), so
# it is resonantly pumped and winds over; it is not a tracking controller.


def _bounds(name, rate):
    floor = lambda K: (T / 2) * rate / (M22 * K)  # noqa: E731
    if name in ("bc", "bc-per-link"):
        return F[1] / (M22 * 82.0), floor(82.0)
    if name == "ct":
        return F[1] / (M22 * 100.0), floor(100.0)
    if name == "smc":
        return F[1] * 0.5 / (5.0 * 10.0), floor(5.0 * 10.0 / (0.5 * M22))
    if name == "smc-sign":
        return 0.0, 2 * 5.0 * T / (M22 * 10.0)
    if name in ("abc", "abc-paper"):
        return 0.0, floor(1 + 15.0 * 20.0)
    if name == "bsmc":
        return 0.0, floor(82.0)
    raise KeyError(name)


GAIT_CONTROLLERS = {
    "pid": PID,
    "ct": ComputedTorque,
    "smc": SlidingMode,
    "smc-sign": lambda: SlidingMode(switching="sign"),
    "bsmc": BacksteppingSlidingMode,
    "bc": Backstepping,
    "bc-per-link": lambda: Backstepping(form="per-link"),
    "abc": AdaptiveBackstepping,
    "abc-paper": lambda: AdaptiveBackstepping(gamma=PAPER_GAMMA, adaptive_law="paper"),
}


def _pid_prediction(leg, t):
    tc = np.arange(0.0, t[-1] + 2e-3, 2e-3)
    P = np.array([leg.inverse_dynamics(GAIT(ti).q, GAIT(ti).qd, GAIT(ti).qdd)[1] - leg.gravity(GAIT(ti).q)[1] for ti in tc]) + F[1]
    kp, ki, kd, wc = 76.1, 380.0, 5.07, 2 * np.pi * 50.0
    # e/P = s (s + wc) / (M22 s^3 (s + wc) + kd wc s^2 + kp s (s + wc) + ki (s + wc))
    num = np.polymul([1.0, 0.0], [1.0, wc])
    den = np.polyadd(np.polyadd(np.polymul([M22, 0, 0, 0], [1, wc]), [kd * wc, 0, 0]),
                     np.polyadd(np.polymul([kp, 0], [1, wc]), np.polymul([ki], [1, wc])))
    _, e, _ = signal.lsim((num, den), np.interp(t, tc, P), t)
    return e


@pytest.mark.parametrize("gravity", ["up", "down"])
@pytest.mark.parametrize("name", list(GAIT_CONTROLLERS))
def test_every_controller_runs_knee_only_on_a_gait(name, gravity):
    leg = TwoLinkLeg(gravity=gravity, actuated="knee")
    r = kneelab.simulate(knee_scenario(GAIT_CONTROLLERS[name](), leg=leg, load=F, duration=6.0), throw=False)
    assert r.success, r.message
    assert np.all(saturated_fraction(r) == 0.0)
    np.testing.assert_allclose(r.q[:, 0], r.q_ref[:, 0], rtol=0, atol=1e-12)
    late = r.t > 3.0
    peak = np.abs(r.q[late, 1] - r.q_ref[late, 1]).max()
    if name == "pid":
        pred = _pid_prediction(leg, r.t)
        e = r.q_ref[:, 1] - r.q[:, 1]
        assert np.abs(e - pred)[late].max() <= 0.05 * np.abs(pred[late]).max()
        return
    offset, floor = _bounds(name, max_knee_torque_rate(GAIT, leg))
    assert peak <= 1.1 * (offset + floor), (peak, offset, floor)
    if offset > 0:
        assert peak >= 0.9 * (offset - floor), (peak, offset, floor)

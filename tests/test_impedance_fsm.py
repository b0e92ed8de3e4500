"""The finite-state impedance controller (``type = "impedance-fsm"``), knee-only.

Knee flexion is phi = theta1 - theta2; the knee's flexing torque is tau_knee = K (theta_eq - phi)
- B phi_dot and the command is tau2 = -tau_knee (a flexing torque drives theta2 backwards).
The expected values below are the published ones, typed in again (not read from the class), so
that a changed or sign-flipped default fails here.
"""

import math

import numpy as np
import pytest

import kneelab
from kneelab import Scenario, TwoLinkLeg
from kneelab.controllers import CONTROLLERS, ImpedanceFSM
from kneelab.references import Gait, Sine

DEG = math.pi / 180.0
#: the OSL walking example's knee impedance: early stance, late stance, early swing, late swing
K = np.array([99.372, 99.372, 39.749, 15.899])  # N m/rad
B = np.array([3.180, 1.272, 0.063, 3.816])  # N m s/rad
EQ = np.array([5.0, 8.0, 60.0, 5.0]) * DEG  # rad
KNEE_LEG = TwoLinkLeg(gravity="down", actuated="knee")
GAIT = Gait(dataset="schwartz2008", speed="free")
STRIDES = 4


def gait_scenario(ctrl=None, strides=STRIDES, **kw):
    T = GAIT.period
    return Scenario(model=KNEE_LEG, controller=ImpedanceFSM() if ctrl is None else ctrl, reference=GAIT,
                    duration=round(strides * T + 0.05, 3), name="fsm-walk", **kw)


@pytest.fixture(scope="module")
def walk():
    return kneelab.simulate(gait_scenario())


def test_contract_on_a_knee_only_gait_scenario():
    passed = kneelab.check_controller(ImpedanceFSM, scenario=gait_scenario(strides=1))
    assert len(passed) == 6
    assert CONTROLLERS["impedance-fsm"] is ImpedanceFSM


def test_the_defaults_are_the_published_values_in_si():
    c = ImpedanceFSM()
    np.testing.assert_array_equal(c.stiffness, K)
    np.testing.assert_array_equal(c.damping, B)
    np.testing.assert_allclose(c.equilibrium, EQ, rtol=1e-15)
    np.testing.assert_allclose([c.swing_knee_angle, c.swing_knee_rate, c.stance_knee_angle, c.midstance_shank_angle],
                               np.array([50.0, 3.0, 30.0, 6.0]) * DEG, rtol=1e-15)
    assert ImpedanceFSM.state_names == ("phase", "phase_start")


@pytest.mark.parametrize("phase", [0, 1, 2, 3])
def test_the_law_in_each_phase(phase):
    """tau2 = -(K (theta_eq - phi) - B phi_dot), tau1 = 0, in each phase (no transition: the phase
    was entered at this very sample, before min_time_in_phase)."""
    c = ImpedanceFSM().bind(KNEE_LEG)
    rng = np.random.default_rng(phase)
    t = 1.25
    for _ in range(20):
        y = np.concatenate([rng.uniform(-0.6, 0.6, 2), rng.uniform(-4.0, 4.0, 2)])
        ref = rng.normal(size=6)  # the law must not read the reference
        out = c.step(t, y, ref, [float(phase), t], 1e-3)
        phi, phi_dot = y[0] - y[1], y[2] - y[3]
        tau_knee = K[phase] * (EQ[phase] - phi) - B[phase] * phi_dot
        assert out.tau[0] == 0.0
        np.testing.assert_allclose(out.tau[1], -tau_knee, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(out.state, [phase, t])
        assert out.accel_gain is None
    # the sign: below its equilibrium the knee is pulled into flexion, i.e. theta2 backwards
    straight = c.step(t, (0.0, 0.0, 0.0, 0.0), np.zeros(6), [float(phase), t], 1e-3)
    assert straight.tau[1] < 0.0


def test_the_sign_through_the_plant_the_knee_settles_where_the_spring_balances_gravity():
    """Thigh held vertical, gravity down, early stance (which a still thigh never leaves): the
    shank must come to rest where the spring balances the shank's weight, K (theta_eq - phi) =
    -G2(theta2 = -phi) (numpy model), not run away (as it would with the opposite sign)."""
    leg = KNEE_LEG
    still = Sine(amplitude=0.0, offset=(0.0, 0.0))
    sc = Scenario(model=leg, controller=ImpedanceFSM(), reference=still, duration=3.0, initial_state=(0.0, 0.0, 0.0, 0.0))
    r = kneelab.simulate(sc)
    assert np.all(r.state("phase") == 0.0)
    phi = 0.0
    for _ in range(60):  # fixed point of phi = theta_eq + G2(theta2 = -phi) / K
        phi = EQ[0] + leg.gravity([0.0, -phi])[1] / K[0]
    knee = r.q[-1, 0] - r.q[-1, 1]
    assert 0.0 < phi < EQ[0]  # gravity pulls the shank towards the vertical: slightly less flexion
    np.testing.assert_allclose(knee, phi, atol=1e-9)
    np.testing.assert_allclose(r.tau[-1, 1], leg.gravity(r.q[-1])[1], atol=1e-7)


def _knee_only_y(knee_deg, knee_rate_deg, shank_deg, thigh_rate):
    """y = (theta1, theta2, theta1_dot, theta2_dot) from the knee, its rate, the shank angle and the thigh's rate."""
    th2 = shank_deg * DEG
    th1 = th2 + knee_deg * DEG
    w1 = thigh_rate
    return (th1, th2, w1, w1 - knee_rate_deg * DEG)


@pytest.mark.parametrize("phase,y,after", [
    # early stance -> late stance: shank leans > 6 deg over the foot AND the thigh extends (loaded)
    (0, _knee_only_y(5, 0, -7, -0.6), 1),
    (0, _knee_only_y(5, 0, -5, -0.6), 0),
    (0, _knee_only_y(5, 0, -7, -0.4), 0),
    (0, _knee_only_y(5, 0, -7, +0.6), 0),
    # late stance -> early swing: the thigh flexes faster than 1 rad/s (unloaded)
    (1, _knee_only_y(8, 0, -30, 1.1), 2),
    (1, _knee_only_y(8, 0, -30, 0.9), 1),
    (1, _knee_only_y(8, 0, -30, -1.1), 1),
    # early swing -> late swing: knee > 50 deg AND its rate < 3 deg/s
    (2, _knee_only_y(51, 2, -40, 2.0), 3),
    (2, _knee_only_y(49, 2, -40, 2.0), 2),
    (2, _knee_only_y(51, 4, -40, 2.0), 2),
    # late swing -> early stance: knee < 30 deg OR the thigh extends faster than 0.5 rad/s (loaded)
    (3, _knee_only_y(29, -100, 0, 0.3), 0),
    (3, _knee_only_y(31, -100, 0, 0.3), 3),
    (3, _knee_only_y(40, -100, 0, -0.6), 0),
    (3, _knee_only_y(40, -100, 0, +0.6), 3),
])
def test_transitions(phase, y, after):
    c = ImpedanceFSM().bind(KNEE_LEG)
    t = 2.0
    out = c.step(t, y, np.zeros(6), [float(phase), t - 0.06], 1e-3)  # 60 ms in the phase
    assert out.state[0] == after
    assert out.state[1] == (t if after != phase else t - 0.06)
    # the law of the phase it is in after the check
    phi, phi_dot = y[0] - y[1], y[2] - y[3]
    np.testing.assert_allclose(out.tau[1], -(K[after] * (EQ[after] - phi) - B[after] * phi_dot), rtol=1e-12)
    # no transition at all before min_time_in_phase (40 ms < 50 ms)
    assert c.step(t, y, np.zeros(6), [float(phase), t - 0.04], 1e-3).state[0] == phase


def _transitions(r):
    ph = r.state("phase")
    i = np.nonzero(np.diff(ph))[0] + 1
    return r.t[i], ph[i].astype(int), ph[i - 1].astype(int)


def test_the_phases_over_a_gait_cycle(walk):
    """Over STRIDES strides of Schwartz's free-speed gait: every phase in order, each once per
    stride, stance (early + late) about 60 % of the stride, toe-off and heel strike near the data's."""
    T = GAIT.period
    assert walk.success
    t, to, frm = _transitions(walk)
    assert np.all(to == (frm + 1) % 4), "the phases must go 0 -> 1 -> 2 -> 3 -> 0"
    for s in range(STRIDES):  # each stride, from 10 % before heel strike s to 10 % before the next
        inside = (t >= (s - 0.1) * T) & (t < (s + 0.9) * T)
        expected = [0, 1, 2, 3] if s > 0 else [1, 2, 3]  # the run starts in early stance
        assert sorted(to[inside]) == expected
    pct = 100.0 * np.mod(t, T) / T
    pct_signed = np.where(pct > 50.0, pct - 100.0, pct)  # early stance begins near heel strike (0 %)
    start = {k: pct[to == k] for k in range(4)}
    assert np.all(np.abs(pct_signed[to == 0]) < 10.0)  # within 10 % of heel strike
    assert np.all((start[1] > 20.0) & (start[1] < 40.0))  # mid-stance
    assert np.all((start[2] > 50.0) & (start[2] < 62.0))  # pre-swing, before the data's toe-off (59 %)
    assert np.all((start[3] > 62.0) & (start[3] < 85.0))  # after peak flexion
    # stance = from entering early stance to entering early swing: about 60 % of the stride
    t0, t2 = t[to == 0], t[to == 2]
    stance = np.array([t2[t2 > a][0] - a for a in t0 if np.any(t2 > a)]) / T
    assert len(stance) >= STRIDES - 1
    assert np.all((stance > 0.5) & (stance < 0.7)), stance
    # the FSM's own stride (heel strike to heel strike) is the gait's
    np.testing.assert_allclose(np.diff(t0), T, atol=5e-3)
    # and it repeats: the last two strides agree
    np.testing.assert_allclose(pct[to == 2][-1], pct[to == 2][-2], atol=0.5)


def test_knee_rms_deviation_from_the_gait_data_is_finite_and_reported(walk):
    """Impedance control does not track: the knee's RMS deviation from the data's knee angle over
    the last full cycle is reported, not required to be small."""
    T = GAIT.period
    last = (walk.t >= walk.t[-1] - T)
    knee = walk.q[:, 0] - walk.q[:, 1]
    knee_data = walk.q_ref[:, 0] - walk.q_ref[:, 1]
    rms = float(np.sqrt(np.mean((knee - knee_data)[last] ** 2)))
    print(f"\nimpedance-fsm, Schwartz 2008 free speed (stride {T:.3f} s), knee RMS deviation from the data over "
          f"the last cycle: {np.degrees(rms):.2f} deg (knee {np.degrees(knee[last].min()):.1f} .. "
          f"{np.degrees(knee[last].max()):.1f} deg; data {np.degrees(knee_data[last].min()):.1f} .. "
          f"{np.degrees(knee_data[last].max()):.1f} deg)")
    assert np.isfinite(rms)
    assert rms > 1.0 * DEG  # it does not track (that would be suspicious: it never reads the reference's knee)
    # physically sane: swing flexes the knee past the 50 deg transition, and nothing folds the leg
    assert np.degrees(knee[last].max()) > 50.0
    assert -10.0 < np.degrees(knee.min()) and np.degrees(knee.max()) < 150.0
    assert np.max(np.abs(walk.tau[:, 1])) < walk.scenario.torque_limit


def test_type_alone_runs_a_knee_only_gait_scenario():
    sc = kneelab.scenario_from_dict({"model": {"gravity": "down", "actuated": "knee"}, "controller": {"type": "impedance-fsm"},
                                     "reference": {"type": "gait"}})
    assert isinstance(sc.controller, ImpedanceFSM) and sc.warnings() == []
    r = kneelab.simulate(sc)
    assert r.success and set(np.unique(r.state("phase"))) == {0.0, 1.0, 2.0, 3.0}


def test_the_reference_is_never_read():
    """The same measurement with a nonsense reference sample gives the same torque and phase."""
    c = ImpedanceFSM().bind(KNEE_LEG)
    y = (0.3, 0.1, -0.5, 0.2)
    a = c.step(1.0, y, (0.3, 0.1, -0.5, 0.2, 0.0, 0.0), [1.0, 0.0], 1e-3)
    b = c.step(1.0, y, (9.0, -9.0, 9.0, -9.0, 9.0, 9.0), [1.0, 0.0], 1e-3)
    np.testing.assert_array_equal(a.tau, b.tau)
    np.testing.assert_array_equal(a.state, b.state)


def test_both_actuated_drives_only_the_knee_and_warns():
    leg = TwoLinkLeg(gravity="down", actuated="both")
    sc = Scenario(model=leg, controller=ImpedanceFSM(), reference=GAIT, duration=0.2)
    assert any("tau1 = 0" in w for w in sc.warnings())
    r = kneelab.simulate(sc)
    assert np.all(r.tau[:, 0] == 0.0)
    not_gait = Scenario(model=KNEE_LEG, controller=ImpedanceFSM(), reference=Sine(), duration=0.2)
    assert any("not a gait cycle" in w for w in not_gait.warnings())


def test_toml_round_trip_and_bad_values():
    c = ImpedanceFSM(stiffness=[1, 2, 3, 4], min_time_in_phase=0.0)
    table = kneelab.schema.to_table(c)
    assert kneelab.schema.from_table("controller", table) == c
    with pytest.raises(kneelab.ConfigError, match="stiffness"):
        ImpedanceFSM(stiffness=[1, 2, 3])
    with pytest.raises(kneelab.ConfigError, match="damping"):
        ImpedanceFSM(damping=[1, -2, 3, 4])
    with pytest.raises(kneelab.ConfigError, match="loaded_thigh_rate"):
        ImpedanceFSM(loaded_thigh_rate=-0.5)


def test_the_logged_phase_is_one_control_sample_behind_the_phase_of_tau(walk):
    """As the docstring says: row k logs the phase its sample started from, and its tau is the law
    of row k+1's phase; at every transition the law of the logged (old) phase gives another tau."""
    ph = walk.state("phase").astype(int)
    y = walk.measured
    phi, phid = y[:, 0] - y[:, 1], y[:, 2] - y[:, 3]
    law = lambda k, i: -(K[k] * (EQ[k] - phi[i]) - B[k] * phid[i])  # noqa: E731
    rows = np.flatnonzero(ph[1:] != ph[:-1])
    assert len(rows) >= 4 * STRIDES - 2
    for i in rows:
        assert walk.tau[i, 1] == pytest.approx(law(ph[i + 1], i), rel=1e-12, abs=1e-12)
        assert abs(walk.tau[i, 1] - law(ph[i], i)) > 1e-3


# -- transitions on the estimated phase (transitions = "phase", docs/phase.md) --------------------

def _entry_phases(r, T, skip=1):
    """{phase: [fraction of the cycle at which it was entered]} after ``skip`` strides (the logged
    phase is one control sample behind: the row after a change is the first row of the new phase)."""
    t, to, _ = _transitions(r)
    keep = t > skip * T
    return {k: np.mod(t[keep][to[keep] == k], T) / T for k in range(4)}


def test_the_default_boundaries_are_where_the_events_fire_at_free_speed(walk):
    """PHASE_BOUNDARIES (after heel strike) are the phases at which the event transitions fire at
    Schwartz's free speed with the defaults: measured again here, to the 0.01 they are rounded to."""
    from kneelab.controllers.impedance_fsm import PHASE_BOUNDARIES

    got = _entry_phases(walk, GAIT.period)
    assert PHASE_BOUNDARIES[0] == 0.0
    for k in (1, 2, 3):
        assert len(got[k]) >= STRIDES - 1
        np.testing.assert_allclose(got[k], PHASE_BOUNDARIES[k], atol=0.006)


@pytest.mark.parametrize("speed", ["very-slow", "very-fast"])
def test_phase_transitions_fire_at_the_boundaries_at_any_speed_where_events_drift(speed):
    """Fed the EKF's phase (reference = "phase"), each phase begins at its boundary (within 1 % of the
    cycle) at the slowest and fastest speeds; the event stand-ins fire elsewhere there (the module doc's
    64 % / 52 % early swing, and heel strike at 6 % at very-fast)."""
    from kneelab.controllers.impedance_fsm import PHASE_BOUNDARIES
    from kneelab.controllers.phase_reference import wrap

    g = Gait(dataset="schwartz2008", speed=speed)
    T = g.period
    sc = Scenario(model=KNEE_LEG, controller=wrap(ImpedanceFSM(transitions="phase"), "phase"), reference=g,
                  duration=round(4 * T + 0.05, 3))
    r = kneelab.simulate(sc)
    assert r.success
    got = _entry_phases(r, T)
    ev = _entry_phases(kneelab.simulate(sc.replace(controller=ImpedanceFSM())), T)
    for k in range(4):
        want = PHASE_BOUNDARIES[k]
        d = np.abs((got[k] - want + 0.5) % 1.0 - 0.5)  # cyclic distance
        assert len(got[k]) >= 2 and np.all(d < 0.01), (k, got[k])
    early_swing_events = float(np.median(ev[2]))
    assert abs(early_swing_events - PHASE_BOUNDARIES[2]) > 0.02  # the events drift with speed; the phase does not
    # the one-sample order: the row after a change logs the new phase, and the phase column of the wrapper
    # (phase_hat, the estimate for the next sample) has passed the boundary by then
    ph, hat = r.state("phase").astype(int), r.state("phase_hat")
    i = np.flatnonzero(ph[1:] != ph[:-1]) + 1
    i = i[r.t[i] > T]
    nb = np.array(PHASE_BOUNDARIES)[ph[i]]
    assert np.all(np.abs((hat[i - 1] - nb + 0.5) % 1.0 - 0.5) < 0.01)


def test_phase_transitions_on_the_interpreted_engine_agree_bit_for_bit():
    from kneelab.controllers.phase_reference import wrap

    sc = Scenario(model=KNEE_LEG, controller=wrap(ImpedanceFSM(transitions="phase"), "phase"), reference=GAIT, duration=1.2)
    a, b = kneelab.simulate(sc), kneelab.simulate(sc, engine="python")
    assert a.x.tobytes() == b.x.tobytes() and a.controller_state.tobytes() == b.controller_state.tobytes()
    assert set(np.unique(a.state("phase"))) == {0.0, 1.0, 2.0, 3.0}


def test_phase_transitions_need_a_phase_estimate_and_ordered_boundaries():
    from kneelab.controllers.phase_reference import controller_from_table, controller_table, wrap

    with pytest.raises(kneelab.ConfigError, match=r"transitions = 'phase'.*reference = 'phase'"):
        Scenario(model=KNEE_LEG, controller=ImpedanceFSM(transitions="phase"), reference=GAIT, duration=0.2)
    with pytest.raises(kneelab.ConfigError, match=r"transitions = 'phase'"):
        Scenario(model=KNEE_LEG, controller=wrap(ImpedanceFSM(transitions="phase"), "intent"), reference=GAIT, duration=0.2)
    with pytest.raises(kneelab.ConfigError, match="transitions"):
        ImpedanceFSM(transitions="phases")
    with pytest.raises(kneelab.ConfigError, match=r"phase_boundaries = \[0, 0.5, 0.3, 0.7\] must be increasing"):
        ImpedanceFSM(phase_boundaries=[0.0, 0.5, 0.3, 0.7])
    with pytest.raises(kneelab.ConfigError, match=r"phase_boundaries .* beyond \+-0.99"):
        ImpedanceFSM(phase_boundaries=[0.0, 0.3, 0.6, 1.0])
    # the file's keys round-trip, with the wrapper's reference
    c = controller_from_table({"type": "impedance-fsm", "transitions": "phase", "phase_boundaries": [0.02, 0.3, 0.55, 0.7],
                               "reference": "phase"})
    assert c.inner() == ImpedanceFSM(transitions="phase", phase_boundaries=[0.02, 0.3, 0.55, 0.7])
    t = controller_table(c)
    assert t["transitions"] == "phase" and t["reference"] == "phase"
    assert controller_from_table(t) == c


def test_phase_of_maps_each_interval_to_its_phase():
    from kneelab.controllers.impedance_fsm import phase_of

    p = ImpedanceFSM(phase_boundaries=[0.02, 0.3, 0.55, 0.71]).bind(KNEE_LEG).pack()
    for ph, k in [(0.01, 3), (0.02, 0), (0.29, 0), (0.30, 1), (0.54, 1), (0.55, 2), (0.70, 2), (0.71, 3), (0.99, 3)]:
        assert phase_of.py_func(p, ph) == k, (ph, k)

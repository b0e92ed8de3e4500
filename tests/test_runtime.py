"""The runtime controller and the safety supervisor: a simulation replayed tick by tick gives the
same torques bit for bit; nothing beyond the limits ever leaves the supervisor; every check fires
on its fault and latches the safe mode until reset."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kneelab
from kneelab.errors import ConfigError
from kneelab.model import LegParams
from kneelab.model._kernels import pack
from kneelab.runtime import RuntimeController, Supervisor
from kneelab.runtime.supervisor import NSS, initial_state, supervise

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "examples" / "scenarios"

#: a supervisor that lets the controller's torque through untouched (limits far away)
TRANSPARENT = Supervisor(knee_limits_rad=[-100, 100], thigh_limits_rad=[-100, 100], max_velocity_rad_s=1e9,
                         max_torque_slew_Nm_s=1e15, spike_margin_rad=1e9, stuck_ticks=100_000, max_torque_Nm=100.0)


def _replay(sc, supervisor=TRANSPARENT):
    r = kneelab.simulate(sc)
    now = [0.0]
    ctl = RuntimeController(sc, supervisor=supervisor, clock=lambda: now[0])  # simulated time: no deadline noise
    ks = np.arange(0, len(r.t), sc.steps_per_control)
    out, states = [], []
    for k in ks:
        now[0] = r.t[k]
        out.append(ctl.step(r.t[k], r.measured[k, :2], r.measured[k, 2:]))
        states.append(ctl.controller_state)
    ctl.states = np.array(states)
    return r, ks, np.array(out), ctl


@pytest.mark.parametrize("name", ["walk-knee-free", "paper-abc-vector", "walk-free", "knee-flexion-minimum-jerk"])
def test_a_simulation_replayed_through_step_gives_the_same_torques_bit_for_bit(name):
    sc = kneelab.load_scenario(SCEN / f"{name}.toml").replace(duration=3.0)
    r, ks, out, ctl = _replay(sc)
    j = [1] if sc.model.actuated == "knee" else [0, 1]
    assert np.array_equal(out[:, j], r.tau[ks][:, j])
    assert ctl.events == [] and not ctl.safe_mode
    # the controller's state follows the simulation's too (ABC's estimate): after tick i it is the
    # state the simulation's next sample starts from
    if ctl.state_names:
        assert np.array_equal(ctl.states[:-1], r.controller_state[ks[1:]])
        assert not np.array_equal(ctl.states[1:], r.controller_state[ks[1:]])


def test_replay_sees_a_one_sample_shift():
    """The bit-for-bit check is not vacuous: the torques of the sample before differ."""
    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(duration=1.0)
    r, ks, out, _ = _replay(sc)
    assert not np.array_equal(out[1:, 1], r.tau[ks][:-1, 1])


def test_reset_restores_the_controller_and_clears_the_latch():
    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(duration=1.0)
    r, ks, first, ctl = _replay(sc)
    ctl.step(10.0, [math.nan, 0.0], [0.0, 0.0])
    assert ctl.safe_mode and ctl.fault == "nan" and ctl.events[-1].kind == "nan" and ctl.events[-1].action == "safe-mode"
    ctl.reset()
    assert not ctl.safe_mode and ctl.events == []
    again = np.array([ctl.step(r.t[k], r.measured[k, :2], r.measured[k, 2:]) for k in ks])
    assert np.array_equal(again, first)


def test_the_per_link_law_is_refused_with_the_reason():
    sc = kneelab.load_scenario(SCEN / "paper-bc.toml")
    with pytest.raises(ConfigError, match="actual acceleration"):
        RuntimeController(sc)
    # the same law on the knee-only leg has no loop: allowed
    RuntimeController(kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(
        controller=kneelab.controllers.Backstepping(form="per-link")))


def test_load_reads_a_scenario_file():
    ctl = kneelab.runtime.load(SCEN / "walk-knee-free.toml")
    tau = ctl.step(0.0, np.array([0.3, 0.1]), np.zeros(2))
    assert tau.shape == (2,) and tau[0] == 0.0 and np.isfinite(tau[1])


# ----------------------------------------------------------------------------- the supervisor alone
KNEE_P = pack(LegParams.paper(), "down", "knee")
BOTH_P = pack(LegParams.paper(), "down", "both")
DT = 0.002


def _sup(knee=True, **kw):
    return Supervisor(**kw).pack(KNEE_P if knee else BOTH_P, DT), initial_state()


def _walk(sp, s, n, q=(0.3, 0.1), v=(1.0, 0.5), tau=(0.0, 5.0), t0=0.0):
    """n ticks of a joint moving at constant velocity: no event."""
    outs = []
    for k in range(n):
        t = t0 + k * DT
        outs.append(supervise(sp, s, t, q[0] + v[0] * t, q[1] + v[1] * t, v[0], v[1], math.nan, math.nan, tau[0], tau[1], 1, 0))
    return outs


finite = st.floats(-1e6, 1e6)
anyf = st.one_of(finite, st.just(math.nan), st.just(math.inf), st.just(-math.inf), st.floats(allow_nan=True))


@settings(max_examples=300, deadline=None)
@given(st.booleans(), st.lists(st.tuples(anyf, anyf, anyf, anyf, anyf, anyf, anyf, st.booleans(), st.booleans(),
                                         st.floats(0, 0.01)), min_size=1, max_size=30),
       st.floats(0.1, 200.0), st.floats(0.1, 200.0))
def test_nothing_beyond_the_limits_ever_leaves(knee, ticks, lim1, lim2):
    """Whatever the controller returns and the sensors read, the output is finite and within the
    torque limits, and outside the safe mode within the slew limit of the last output."""
    sp, s = _sup(knee, max_torque_Nm=[lim1, lim2], max_torque_slew_Nm_s=[1e3, 2e3])
    t = 0.0
    prev = (0.0, 0.0)
    for q1, q2, v1, v2, tau1, tau2, qa, ok, late, dt in ticks:
        t += dt
        o1, o2, kind, joint, value, action = supervise(sp, s, t, q1, q2, v1, v2, qa, math.nan, tau1, tau2, int(ok), int(late))
        assert math.isfinite(o1) and math.isfinite(o2)
        assert abs(o1) <= lim1 and abs(o2) <= lim2
        if knee:
            assert o1 == 0.0
        if s[0] == 0.0 and action != 2:  # not latched, not a held sample: slew-limited
            assert abs(o1 - prev[0]) <= 1e3 * DT * (1 + 1e-12) + 1e-12
            assert abs(o2 - prev[1]) <= 2e3 * DT * (1 + 1e-12) + 1e-12
        prev = (o1, o2)
    assert s.shape == (NSS,)


def test_a_clean_walk_raises_nothing_and_passes_the_torque():
    sp, s = _sup()
    outs = _walk(sp, s, 200)
    assert all(o[2] == 0 for o in outs) and outs[-1][1] == 5.0


@pytest.mark.parametrize("fault, expect_kind, expect_joint", [
    ("nan", "nan", 2), ("spike", "spike", 2), ("stale", "dropout", 0), ("drift", "drift", 2),
    ("error", "controller-error", 0), ("late", "deadline-miss", 0), ("limit", "joint-limit", 2), ("fast", "velocity-limit", 2),
    ("badtau", "controller-error", 2),
])
def test_each_check_fires_and_latches_the_safe_mode(fault, expect_kind, expect_joint):
    from kneelab.runtime.supervisor import EVENT_KINDS

    sp, s = _sup(deadline_misses=3, stale_ticks=2)
    _walk(sp, s, 50)
    t = 50 * DT
    q1, q2, v1, v2 = 0.3 + t, 0.1 + 0.5 * t, 1.0, 0.5
    args = dict(t=t, q1=q1, q2=q2, v1=v1, v2=v2, qa1=math.nan, qa2=math.nan, tau1=0.0, tau2=5.0, ok=1, late=0)
    n = 1
    if fault == "nan":
        args["q2"] = math.nan
    elif fault == "spike":
        args["q2"] = q2 + 0.1
    elif fault == "stale":
        args["t"] = t - DT
        n = 2
    elif fault == "drift":
        args["qa2"] = q2 - 0.05
    elif fault == "error":
        args["ok"] = 0
    elif fault == "late":
        args["late"] = 1
        n = 3
    elif fault == "limit":
        args["q1"], args["q2"] = 2.5, 0.1
        sp, s = _sup(spike_margin_rad=10.0)
        _walk(sp, s, 50)
    elif fault == "fast":
        args["v1"], args["v2"] = 10.0, -10.0
        sp, s = _sup(spike_margin_rad=10.0)
        _walk(sp, s, 50)
    elif fault == "badtau":
        args["tau2"] = math.inf
    events = []
    for i in range(n):
        a = dict(args)
        if fault == "late":
            a["t"] = t + i * DT
            a["q1"], a["q2"] = q1 + i * DT, q2 + 0.5 * i * DT
        out = supervise(sp, s, a["t"], a["q1"], a["q2"], a["v1"], a["v2"], a["qa1"], a["qa2"], a["tau1"], a["tau2"], a["ok"], a["late"])
        events.append(out)
    o1, o2, kind, joint, value, action = events[-1]
    assert EVENT_KINDS[kind] == expect_kind and joint == expect_joint and action == 1  # safe mode
    if n > 1:  # the ticks before the fault: held (stale) or logged (late), not yet safe
        assert all(e[5] in (2, 3) for e in events[:-1]) and EVENT_KINDS[events[0][2]] == expect_kind
    assert s[0] != 0.0
    after = _walk(sp, s, 5, t0=t + 10 * DT)
    assert all(o[2] == 0 for o in after) and s[0] != 0.0
    if expect_kind in ("nan", "spike", "drift"):
        # the knee's own reading failed and there is no healthy redundant one: its rate is
        # unknown, so zero knee torque (not -B2 (0 - qd1), which would follow the thigh), latched
        assert o2 == 0.0 and after[-1][1] == 0.0
        return
    # safe mode: passive damping of the knee's flexion rate, latched for later clean ticks
    v = (a["v1"], a["v2"]) if math.isfinite(a["v2"]) else (v1, v2)
    assert o2 == pytest.approx(float(np.clip(-4.0 * (v[1] - v[0]), -100, 100)))
    assert after[-1][1] == pytest.approx(-4.0 * (0.5 - 1.0))


def test_a_stuck_encoder_is_caught_only_when_the_model_says_it_must_move():
    sp, s = _sup(stuck_ticks=10, stuck_motion_rad=0.005)
    _walk(sp, s, 50)
    t0 = 50 * DT
    q2 = 0.1 + 0.5 * t0
    out = None
    for k in range(40):
        t = t0 + k * DT
        out = supervise(sp, s, t, 0.3 + t, q2, 1.0, 0.0, math.nan, math.nan, 0.0, 5.0, 1, 0)
        if out[2]:
            break
    from kneelab.runtime.supervisor import EVENT_KINDS

    assert EVENT_KINDS[out[2]] == "stuck" and out[3] == 2 and 10 <= k <= 20
    # a joint at rest, gravity-balanced, quantized: the same reading for ever, no alarm
    sp, s = _sup(stuck_ticks=10, stuck_motion_rad=0.005)
    from kneelab.model._kernels import terms

    n2 = terms(KNEE_P, 0.0, 0.0, 0.0, 0.0)[4]
    for k in range(500):
        out = supervise(sp, s, k * DT, 0.0, 0.0, 0.0, 0.0, math.nan, math.nan, 0.0, n2, 1, 0)
        assert out[2] == 0


def _stuck_knee(redundant, fault="stuck"):
    """A knee moving at 0.5 rad/s (thigh 1.0 rad/s) whose encoder freezes (its differentiated
    velocity then reads 0) or drifts; the motor-side encoder, if any, goes on. Returns the last
    output and the state after 10 safe-mode ticks."""
    sp, s = _sup(stuck_ticks=10, stuck_motion_rad=0.005)
    t0 = 50 * DT
    for k in range(50):  # a clean walk, the motor-side encoder agreeing
        t = k * DT
        qa = (0.3 + t, 0.1 + 0.5 * t) if redundant else (math.nan, math.nan)
        supervise(sp, s, t, 0.3 + t, 0.1 + 0.5 * t, 1.0, 0.5, qa[0], qa[1], 0.0, 5.0, 1, 0)
    q2 = 0.1 + 0.5 * t0
    fired = None
    out = None
    for k in range(200):
        t = t0 + k * DT
        true2 = 0.1 + 0.5 * t
        r2 = q2 if fault == "stuck" else true2 + 0.3 * (t - t0)
        v2 = 0.0 if fault == "stuck" else 0.8
        qa = (0.3 + t, true2) if redundant else (math.nan, math.nan)
        out = supervise(sp, s, t, 0.3 + t, r2, 1.0, v2, qa[0], qa[1], 0.0, 5.0, 1, 0)
        if out[2] and fired is None:
            fired = k
        if fired is not None and k >= fired + 10:
            break
    from kneelab.runtime.supervisor import EVENT_KINDS

    assert fired is not None and EVENT_KINDS[int(s[0])] == fault
    return out, s


def test_after_a_stuck_knee_encoder_the_safe_mode_damps_the_redundant_rate_not_the_stuck_one():
    out, s = _stuck_knee(redundant=True)
    # the true knee rate (the motor-side encoder's backward difference, 0.5 rad/s) against the
    # thigh's 1.0: -4 (0.5 - 1.0) = 2; the stuck reading's velocity 0 would give -4 (0 - 1) = 4
    assert out[1] == pytest.approx(-4.0 * (0.5 - 1.0), rel=1e-9)
    # without a redundant encoder the knee's rate is unknown: zero torque, not 4
    out, s = _stuck_knee(redundant=False)
    assert out[1] == 0.0


def test_after_a_drift_the_safe_mode_trusts_neither_reading_of_the_knee():
    out, s = _stuck_knee(redundant=True, fault="drift")
    assert out[1] == 0.0


@pytest.mark.parametrize("redundant", [True, False])
def test_the_redundant_encoder_setting_decides_whether_q_redundant_is_read(redundant):
    sp, s = _sup(redundant_encoder=redundant)
    _walk(sp, s, 50)
    t = 50 * DT
    q1, q2 = 0.3 + t, 0.1 + 0.5 * t
    out = supervise(sp, s, t, q1, q2, 1.0, 0.5, q1, q2 - 0.05, 0.0, 5.0, 1, 0)  # the twins disagree by 0.05 rad
    from kneelab.runtime.supervisor import EVENT_KINDS

    assert EVENT_KINDS[out[2]] == ("drift" if redundant else "none")


def test_a_first_stale_sample_is_held_not_given_to_the_controller():
    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml")
    ctl = RuntimeController(sc)
    a = ctl.step(0.0, [0.3, 0.1], [0.0, 0.0])
    state = ctl.controller_state
    b = ctl.step(0.0, [0.35, 0.1], [0.0, 0.0])  # same timestamp: stale
    assert np.array_equal(a, b) and np.array_equal(ctl.controller_state, state)
    assert ctl.events[-1].kind == "dropout" and ctl.events[-1].action == "held" and not ctl.safe_mode
    assert np.all(np.isnan(ctl.last_controller_torque))


def test_a_controller_that_raises_is_a_fault_not_a_crash():
    from numba import njit

    @njit
    def bad_kernel(p, s, t, y, r, Tc, lim):
        if t > 0.01:
            raise ValueError("boom")
        return 0.0, 1.0, 0.0, 0.0

    from dataclasses import dataclass

    from kneelab.controllers import Controller

    @dataclass(frozen=True, eq=False)
    class Raises(Controller):
        kind = "controller"
        type_name = "raises"

    Raises.kernel = bad_kernel
    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(controller=Raises())
    ctl = RuntimeController(sc)
    ctl.step(0.0, [0.3, 0.1], [0.0, 0.0])
    tau = ctl.step(0.02, [0.3, 0.1], [0.0, 0.0])
    assert ctl.safe_mode and ctl.fault == "controller-error" and np.all(np.isfinite(tau))


def test_the_watchdog_reads_the_injected_clock():
    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml")
    now = [0.0]
    ctl = RuntimeController(sc, clock=lambda: now[0], supervisor=Supervisor(deadline_misses=2))
    for k in range(5):
        now[0] = k * sc.control_period
        ctl.step(k * sc.control_period, [0.3 + 0.001 * k, 0.1], [0.5, 0.0])
    assert ctl.events == []
    for k in range(5, 7):
        now[0] += 3 * sc.control_period  # the loop stalls
        ctl.step(k * sc.control_period, [0.3 + 0.001 * k, 0.1], [0.5, 0.0])
    assert [e.kind for e in ctl.events] == ["deadline-miss", "deadline-miss"]
    assert [e.action for e in ctl.events] == ["logged", "safe-mode"] and ctl.safe_mode


@pytest.mark.parametrize("bad, match", [
    (dict(knee_limits_rad=[1.0, 0.0]), "low < high"),
    (dict(thigh_limits_rad=[0.5, 0.5]), "low < high"),
    (dict(max_torque_Nm=-1.0), "max_torque_Nm"),
    (dict(stuck_ticks=1), "stuck_ticks"),
    (dict(spike_margin_rad=math.nan), "spike_margin_rad"),
    (dict(max_torque_nm=1.0), "did you mean"),
])
def test_bad_supervisor_settings_are_refused(bad, match):
    with pytest.raises(ConfigError, match=match):
        Supervisor(**bad)


def test_the_docs_list_the_supervisor_keys_as_the_code_has_them():
    from kneelab.runtime.supervisor import keys_table

    text = (ROOT / "docs" / "hardware.md").read_text()
    block = text.split("<!-- supervisor-keys -->\n")[1].split("<!-- /supervisor-keys -->")[0]
    assert block == keys_table()


def test_knee_stops_push_the_knee_back_inside_its_range():
    from kneelab.disturbances import KneeStops

    d = KneeStops()
    lo, hi = d.limits
    inside = d(0.0, [0.5, 0.0, 0.0, 0.0])
    assert np.array_equal(inside, [0.0, 0.0])
    f = d(0.0, [0.0, -lo + 0.01, 0.0, 0.0])  # hyperextended by 0.01 rad: q2 too far ahead
    assert f[1] > 0 and f[0] == -f[1]  # F2 > 0 decelerates theta2 (M qdd + ... + F = tau)
    assert f[1] == pytest.approx(10000.0 * 0.01)
    g = d(0.0, [hi + 0.02, 0.0, 0.0, 0.0])  # over-flexed
    assert g[1] < 0 and g[1] == pytest.approx(-10000.0 * 0.02)
    # with the stops, a limp knee-only leg walking stays within 1 deg of its range
    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(controller=kneelab.controllers.ZeroTorque(),
                                                                    disturbances=(d,), duration=3.0)
    r = kneelab.simulate(sc)
    knee = r.q[:, 0] - r.q[:, 1]
    assert knee.min() > lo - np.radians(1.0) and knee.max() < hi + np.radians(1.0)
    free = kneelab.simulate(sc.replace(disturbances=()))
    kf = free.q[:, 0] - free.q[:, 1]
    assert kf.min() < lo - np.radians(5.0)  # without them it swings far beyond: the test can fail


# ----------------------------------------------------------------------------- step's inputs
def _ctl(**kw):
    return RuntimeController(kneelab.load_scenario(SCEN / "walk-knee-free.toml"), clock=lambda: 0.0, **kw)


@pytest.mark.parametrize("args, match", [
    ((0.0, "12", [0.0, 0.0]), r"q = '12' must be 2 numbers"),
    ((0.0, np.zeros(3), [0.0, 0.0]), r"q = array\(\[0., 0., 0.\]\) has 3 values"),
    ((0.0, np.zeros((2, 1)), [0.0, 0.0]), r"has shape \(2, 1\)"),
    ((0.0, [0.3, 0.1], [0.0, "a"]), r"qd = \[0.0, 'a'\] must be 2 real numbers"),
    ((0.0, [True, False], [0.0, 0.0]), r"q = \[True, False\] must be 2 real numbers"),
    ((0.0, [0.3, 0.1], [0.0, 0.0], "ab"), r"q_redundant = 'ab' must be 2 numbers"),
    ((0.0, [0.3, 0.1], [0.0, 0.0], [1.0]), r"q_redundant = \[1.0\] has 1 values"),
    ((0.0, 0.3, [0.0, 0.0]), r"q = 0.3 must be 2 numbers"),
    (("0.5", [0.3, 0.1], [0.0, 0.0]), r"t = '0.5' must be a number of seconds"),
    ((True, [0.3, 0.1], [0.0, 0.0]), r"t = True must be a number of seconds"),
    ((math.nan, [0.3, 0.1], [0.0, 0.0]), r"t = nan must be a finite number"),
    ((math.inf, [0.3, 0.1], [0.0, 0.0]), r"t = inf must be a finite number"),
    ((10 ** 400, [0.3, 0.1], [0.0, 0.0]), r"too large"),
])
def test_step_refuses_nonsense_naming_the_value(args, match):
    ctl = _ctl()
    with pytest.raises(ConfigError, match=match):
        ctl.step(*args)
    assert ctl.events == [] and not ctl.safe_mode  # refused before the supervisor saw it


def test_step_refuses_time_going_backwards_naming_both_times():
    ctl = _ctl()
    ctl.step(1.0, [0.3, 0.1], [0.0, 0.0])
    ctl.step(1.0, [0.3, 0.1], [0.0, 0.0])  # the same time: a stale sample, the supervisor's to judge
    assert ctl.events[-1].kind == "dropout"
    with pytest.raises(ConfigError, match=r"t = 0.998 s is before the previous sample's t = 1.0 s"):
        ctl.step(0.998, [0.3, 0.1], [0.0, 0.0])
    ctl.reset()
    ctl.step(0.0, [0.3, 0.1], [0.0, 0.0])  # a reset starts again


def test_step_takes_the_usual_kinds_of_numbers():
    ctl = _ctl()
    a = ctl.step(np.float64(0.0), np.array([0.3, 0.1]), (np.float32(0.0), 0))
    b = _ctl().step(0, [0.3, 0.1], [0.0, 0.0], np.array([0.3, 0.1]))
    assert np.array_equal(a, b) and np.all(np.isfinite(a))


def test_non_finite_readings_are_sensor_faults_not_input_errors():
    ctl = _ctl()
    tau = ctl.step(0.0, [math.nan, 0.1], [0.0, math.inf])
    assert ctl.safe_mode and ctl.fault == "nan" and np.all(np.isfinite(tau))


@pytest.mark.parametrize("bad", [math.nan, -0.1, math.inf, "0.5", True])
def test_a_deadline_tolerance_that_would_disable_the_watchdog_is_refused(bad):
    with pytest.raises(ConfigError, match="deadline_tolerance = .* must be a finite number >= 0"):
        _ctl(deadline_tolerance=bad)
    ctl = _ctl()
    with pytest.raises(ConfigError, match="deadline_tolerance"):
        ctl.tolerance = bad
    assert ctl.tolerance == 0.5


def _with_kernel(kernel):
    from dataclasses import dataclass

    from kneelab.controllers import Controller

    @dataclass(frozen=True, eq=False)
    class User(Controller):
        kind = "controller"
        type_name = "user"

    User.kernel = kernel
    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(controller=User())
    return RuntimeController(sc, clock=lambda: 0.0)


def test_a_kernel_that_always_raises_is_a_fault_at_the_first_tick_not_a_crash_at_construction():
    from numba import njit

    @njit
    def always(p, s, t, y, r, Tc, lim):
        raise ZeroDivisionError("always")

    ctl = _with_kernel(always)  # the warm-up sample raised: not a crash
    for k in range(5):
        tau = ctl.step(k * 0.002, [0.3, 0.1], [0.0, 0.0])
        assert np.all(np.isfinite(tau)) and ctl.safe_mode and ctl.fault == "controller-error"
    assert [e.kind for e in ctl.events] == ["controller-error"]


def test_a_kernel_returning_nan_is_a_controller_error():
    from numba import njit

    @njit
    def nan_out(p, s, t, y, r, Tc, lim):
        return 0.0, math.nan if t > 0.003 else 1.0, 0.0, 0.0

    ctl = _with_kernel(nan_out)
    assert ctl.step(0.0, [0.3, 0.1], [0.0, 0.0])[1] == 1.0
    tau = ctl.step(0.004, [0.3, 0.1], [0.0, 0.0])
    assert ctl.fault == "controller-error" and np.all(np.isfinite(tau))


def test_a_kernel_numba_cannot_compile_is_refused_at_construction():
    from numba import njit

    @njit
    def untyped(p, s, t, y, r, Tc, lim):
        return 0.0, "a", 0.0, 0.0

    with pytest.raises(ConfigError, match="does not compile"):
        _with_kernel(untyped)


@pytest.mark.parametrize("bad", [math.inf, -math.inf])
def test_a_kernel_returning_an_infinite_torque_is_a_controller_error_not_full_torque(bad):
    """An infinite command is a broken controller, not a request for the limit: the tick does not
    clip it into +-torque_limit (which would pass as a valid command) but raises the fault."""
    from numba import njit

    @njit
    def inf_out(p, s, t, y, r, Tc, lim):
        return 0.0, bad if t > 0.003 else 1.0, 0.0, 0.0

    ctl = _with_kernel(inf_out)
    assert ctl.step(0.0, [0.3, 0.1], [0.0, 0.0])[1] == 1.0
    tau = ctl.step(0.004, [0.3, 0.1], [0.0, 0.0])
    assert ctl.fault == "controller-error" and ctl.safe_mode and np.all(np.isfinite(tau))
    assert abs(tau[1]) < ctl.limit

"""Software in the loop: the loop on the simulated leg is the engine's run, bit for bit; every fault
type is detected within its bound, with no false alarm; the real-time loop keeps its pace; bad
input is refused before anything runs."""

from __future__ import annotations

import contextlib
import io
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import kneelab
from kneelab.runtime import Supervisor
from kneelab.runtime.faults import Fault
from kneelab.cli import main
from kneelab.errors import ConfigError
from kneelab.runtime.sil import SimClock, simulate_sil

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "examples" / "scenarios"
FAULTS = ROOT / "examples" / "faults"

TRANSPARENT = Supervisor(knee_limits_rad=[-100, 100], thigh_limits_rad=[-100, 100], max_velocity_rad_s=1e9,
                         max_torque_slew_Nm_s=1e15, spike_margin_rad=1e9, stuck_ticks=100_000, max_torque_Nm=100.0)

#: detection bound per fault type, in ticks after the fault's start (the supervisor's settings:
#: stale_ticks = 2, deadline_misses = 3; a stuck encoder needs stuck_ticks = 10 and enough motion)
BOUND_TICKS = {"nan": 0, "spike": 0, "dropout": 1, "deadline-miss": 2, "controller-error": 0, "drift": 25, "stuck": 30}


def _kneelab(*argv):
    """`kneelab ARGV...` in this process: (exit code, stdout, stderr); argparse's exit is the code."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([*map(str, argv)])
        except SystemExit as exc:
            code = exc.code
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("name", ["walk-knee-free", "paper-abc-vector", "walk-free"])
def test_the_loop_on_the_simulated_leg_is_the_engines_run_bit_for_bit(name):
    sc = kneelab.load_scenario(SCEN / f"{name}.toml").replace(duration=2.0)
    r = kneelab.simulate(sc)
    run = simulate_sil(kneelab.Experiment(sc, supervisor=TRANSPARENT), clock=SimClock())
    ks = np.arange(0, len(r.t), sc.steps_per_control)
    s = run.result
    assert np.array_equal(s.t, r.t[ks])
    assert np.array_equal(s.q, r.q[ks]) and np.array_equal(s.qd, r.qd[ks])
    j = [1] if sc.model.actuated == "knee" else [0, 1]
    assert np.array_equal(s.tau[:, j], r.tau[ks][:, j])
    if sc.model.actuated == "knee":  # the wearer's hip torque is logged in tau1 by both engines
        assert np.all(np.isfinite(s.tau[:, 0])) and np.ptp(s.tau[:, 0]) > 1.0
        np.testing.assert_allclose(s.tau[:, 0], r.tau[ks][:, 0], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(s.rms_torque, np.sqrt(np.mean(s.tau ** 2, axis=0)), rtol=1e-12)
    assert np.array_equal(s.measured, r.measured[ks]) and np.array_equal(s.disturbance, r.disturbance[ks])
    assert np.array_equal(s.controller_state, r.controller_state[ks]) and s.state_names == r.state_names
    assert run.events == [] and s.success


def test_the_simulated_leg_sees_a_flipped_torque():
    """Not vacuous: the same loop with the knee torque's sign flipped gives another motion."""
    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(duration=1.0)
    from kneelab.runtime.sil import SimulatedLeg

    a, b = SimulatedLeg(sc), SimulatedLeg(sc)
    for _ in range(50):
        a.command([0.0, 5.0])
        b.command([0.0, -5.0])
        a.advance()
        b.advance()
    assert abs(a.x[1] - b.x[1]) > 1e-3


@pytest.mark.parametrize("path", sorted(FAULTS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_example_fault_is_detected_within_its_bound_without_false_alarms(path):
    sc = kneelab.load_experiment(path)
    run = simulate_sil(sc)
    fm = run.fault_metrics
    f = sc.faults[0]
    assert fm["faults_injected"] == 1 and fm["faults_detected"] == 1, run.events
    assert fm["false_alarms"] == 0, run.events
    assert fm["detection_latency_s"][0] <= BOUND_TICKS[f.type] * sc.control_period + 1e-12
    first = next(e for e in run.events if e.kind == f.type)
    assert first.t >= f.time - 1e-12
    if f.type != "dropout":  # a dropout's first stale sample is held; the second is the fault
        assert run.events[0].kind == f.type
    assert any(e.action == "safe-mode" for e in run.events)
    # after the fault: passive damping within the limit, finite throughout
    s = run.result
    after = s.t >= first.t
    assert np.all(np.isfinite(s.tau[:, 1])) and np.all(np.abs(s.tau[after, 1]) <= 100.0)


def test_clean_walking_at_every_speed_raises_no_false_alarm(tmp_path):
    """No fault check fires on clean walking; a limit event only where the knee really went beyond
    its range (ABC with gamma 10 hyperextends the knee at the fast speeds: a true alarm)."""
    for speed in ("very-slow", "slow", "free", "fast", "very-fast"):
        text = (SCEN / "walk-knee-free.toml").read_text().replace('speed = "free"', f'speed = "{speed}"')
        p = tmp_path / f"walk-{speed}.toml"
        p.write_text(text + "\n[[disturbance]]\ntype = \"knee-stops\"\n\n[supervisor]\n")
        sc = kneelab.load_experiment(p)
        for seed in (1, 2):
            run = simulate_sil(sc.replace(seed=seed, duration=4.0))
            assert run.fault_metrics["false_alarms"] == 0, (speed, seed, run.events[:3])
            lo, hi = sc.supervisor.knee_limits_rad
            knee = run.result.q[:, 0] - run.result.q[:, 1]
            beyond = (knee < lo - 0.005) | (knee > hi + 0.005)
            if run.events:
                e = run.events[0]
                assert e.kind == "joint-limit" and e.action == "safe-mode"
                k = int(round(e.t / sc.control_period))
                assert knee[k] < lo + 0.005 or knee[k] > hi - 0.005  # the true knee was at or beyond its limit
            else:
                assert not beyond.any(), (speed, seed)


def test_kneelab_simulate_of_a_fault_scenario_writes_events_and_metrics(tmp_path):
    code, _, err = _kneelab("simulate", FAULTS / "spike.toml", "--out", tmp_path / "o", "--quiet")
    assert code == 0, err
    ev = (tmp_path / "o" / "events.csv").read_text().splitlines()
    assert ev[0] == "t,kind,joint,value,action"
    t, kind, joint, value, action = ev[1].split(",")
    assert kind == "spike" and joint == "2" and action == "safe-mode" and abs(float(t) - 2.0) < 1e-9
    assert float(value) == pytest.approx(0.2, abs=0.02)
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["faults_injected"] == 1 and m["faults_detected"] == 1 and m["false_alarms"] == 0
    assert m["detection_latency_s"] == [0.0]
    # the resolved scenario reads back with its supervisor and fault
    back = kneelab.load_experiment(tmp_path / "o" / "scenario.toml")
    assert back.faults == kneelab.load_experiment(FAULTS / "spike.toml").faults and back.supervisor is not None


def _tries(check, n=3):
    """Run a wall-clock check up to ``n`` times: the machine is shared (other tests, pytest-xdist's
    other worker), so one busy moment may miss a deadline; a loop that cannot keep its pace fails
    every try. Returns the last try's value; raises the last try's failure."""
    for i in range(n):
        try:
            return check(i)
        except (AssertionError, ConfigError):
            if i == n - 1:
                raise
            time.sleep(1.0)
    return None


def test_realtime_loop_keeps_its_pace(tmp_path):
    def check(i):
        out = tmp_path / f"rt{i}"
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "kneelab", "run", str(SCEN / "walk-knee-free.toml"), "--realtime", "--rate",
                            "500", "--duration", "2", "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=120)
        wall = time.monotonic() - t0
        assert r.returncode == 0, r.stderr
        assert "jitter p50" in r.stdout
        m = json.loads((out / "metrics.json").read_text())
        tm = m["timing"]
        assert tm["ticks"] == 1001 and tm["realtime"]
        assert wall >= 2.0  # it waited for the wall clock
        assert tm["missed_deadlines"] <= 0.5 * tm["ticks"]  # loose: CI machines are noisy (docs/hardware.md has the numbers)
        rows = (out / "timing.csv").read_text().splitlines()
        assert rows[0] == "tick,t,start_late_s,work_s" and len(rows) == 1 + 1001

    _tries(check)


def test_the_simulated_clock_runs_faster_than_real_time(tmp_path):
    import time

    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(duration=5.0)
    simulate_sil(sc.replace(duration=0.1))
    t0 = time.monotonic()
    run = simulate_sil(sc)
    assert time.monotonic() - t0 < 5.0 and len(run.result.t) == 2501


@pytest.mark.parametrize("fault, match", [
    ('type = "melt"\ntime = 1.0', "fault[0].type = 'melt' is unknown"),
    ('type = "nan"\njoint = 3\ntime = 1.0', "joint = 3 does not exist"),
    ('type = "nan"\ntime = 99.0', "outside the run"),
    ('type = "spike"\ntime = 1.0\nmagnitude = 0', "do nothing"),
    ('type = "nan"\ntime = -1.0', "must be a finite number of seconds"),
    ('type = "nan"\ntime = 1.0\nwhen = 2', "unknown key fault"),
])
def test_bad_faults_are_refused_exit_2_nothing_written(tmp_path, fault, match):
    p = tmp_path / "f.toml"
    p.write_text((SCEN / "walk-knee-free.toml").read_text() + f"\n[[fault]]\n{fault}\n")
    code, _, err = _kneelab("simulate", p, "--out", tmp_path / "o")
    assert code == 2 and match in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("args, match", [
    (["--rate", "300"], "not a whole multiple"),
    (["--rate", "0"], "--rate 0"),
    (["--rate", "x"], "is not a number"),
    (["--duration", "-1"], "duration"),
])
def test_run_refuses_bad_rates_before_the_run(tmp_path, args, match):
    code, _, err = _kneelab("run", SCEN / "walk-knee-free.toml", "--out", tmp_path / "o", *args)
    assert code == 2 and match in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()


def test_a_rate_the_machine_cannot_hold_is_refused(monkeypatch):
    from kneelab.errors import ConfigError
    from kneelab.runtime import sil

    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml")
    _tries(lambda i: sil.preflight(sc))  # 500 Hz: held (on a moment the shared machine is not busy)
    monkeypatch.setattr(sil, "PREFLIGHT_SHARE", 1e-9)
    with pytest.raises(ConfigError, match="cannot hold 500 Hz"):
        sil.preflight(sc)


class _LateWakeClock(SimClock):
    """Simulated time whose sleep wakes ``over`` seconds late on every other deadline."""

    def __init__(self, over):
        super().__init__()
        self.over, self.n = over, 0

    def sleep_until(self, t):
        self.n += 1
        super().sleep_until(t + (self.over if self.n % 2 else 0.0))


def test_a_rate_whose_wake_up_latency_the_machine_cannot_hold_is_refused():
    """The work alone fits the period; a sleep that wakes 0.7 periods late on every other tick
    makes every other tick late for the watchdog (the schedule's rule: the first tick too): refused, naming the cause. 0.3 periods late is not
    a missed deadline (the tolerance is 0.5) and passes."""
    from kneelab.errors import ConfigError
    from kneelab.runtime import sil

    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml")
    with pytest.raises(ConfigError, match=r"cannot hold 500 Hz: in a paced trial of 200 ticks, 100 \(50 %\) started more than 0.5 periods after their scheduled"):
        sil.preflight(sc, clock=_LateWakeClock(0.7 * sc.control_period))
    assert sil.preflight(sc, clock=_LateWakeClock(0.3 * sc.control_period))["paced_late_share"] == 0.0


def test_missed_deadlines_are_one_count_the_watchdogs():
    """A tick woken 0.7 periods late is a missed deadline, counted once: in the timing, as a
    deadline-miss event, and not as a false alarm of a sensor check."""
    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(duration=1.0)

    class Clock(SimClock):
        n = 0

        def sleep_until(self, t):
            self.n += 1
            super().sleep_until(t + (0.7 * sc.control_period if self.n in (100, 200, 300) else 0.0))

    run = simulate_sil(sc, clock=Clock())
    misses = [e for e in run.events if e.kind == "deadline-miss"]
    assert run.timing()["missed_deadlines"] == 3 == len(misses) == len(run.events)
    assert [round(e.t / sc.control_period) for e in misses] == [99, 199, 299] and {e.action for e in misses} == {"logged"}
    assert run.fault_metrics["false_alarms"] == 0


def test_a_loop_that_falls_behind_its_schedule_misses_every_deadline_until_it_catches_up():
    """Ticks 100-119 each take 1.2 periods of work: after the first the loop runs back to back
    (the interval between calls is 1.2 periods, below the 1.5 of the interval rule), but every one
    of them starts later than its schedule by more than 0.5 periods, until the lag is worked off."""
    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(duration=1.0)
    T = sc.control_period

    class Clock(SimClock):
        n = 0

        def sleep_until(self, t):
            if 100 <= self.n < 120:
                self.now += 1.2 * T  # the work of the tick before
            self.n += 1
            super().sleep_until(t)

    run = simulate_sil(kneelab.Experiment(sc, supervisor=TRANSPARENT.replace(deadline_misses=100_000)), clock=Clock())
    late = np.asarray(run.log.start)
    behind = int(np.sum(late > 0.5 * T))
    assert behind >= 15 and run.timing()["missed_deadlines"] == behind
    assert len([e for e in run.events if e.kind == "deadline-miss"]) == behind


@pytest.mark.parametrize("clock", [lambda: float("nan"), lambda: "soon"])
def test_a_clock_that_cannot_be_read_makes_every_tick_late(clock):
    from kneelab.runtime import RuntimeController

    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml")
    ctl = RuntimeController(sc, clock=clock)
    for k in range(4):
        ctl.step(k * sc.control_period, [0.1, 0.1], [0.0, 0.0])
    assert ctl.missed_deadlines == 4 and ctl.events[-1].kind == "deadline-miss" and ctl.events[-1].action == "safe-mode"


def test_a_clock_that_is_not_a_function_is_refused():
    from kneelab.errors import ConfigError
    from kneelab.runtime import RuntimeController

    with pytest.raises(ConfigError, match=r"clock = 'x' must be a function giving the time in seconds"):
        RuntimeController(kneelab.load_scenario(SCEN / "walk-knee-free.toml"), clock="x")


def test_a_replay_on_the_samples_timestamps_sees_no_deadline_miss():
    """``clock=None``: the watchdog reads the samples' timestamps, so a replay faster than real time
    is on time; a sample 2 periods after the one before is late."""
    from kneelab.runtime import RuntimeController

    sc = kneelab.load_scenario(SCEN / "walk-knee-free.toml")
    ctl = RuntimeController(sc, clock=None)
    kern, pr = type(sc.reference).kernel, sc.reference.pack()

    def sample(t):  # the leg on its reference: no sensor check fires
        r = kern(pr, t)
        return t, [r[0], r[1]], [r[2], r[3]]

    T = sc.control_period
    for k in range(50):
        ctl.step(*sample(k * T))
    assert ctl.missed_deadlines == 0 and ctl.events == []
    ctl.step(*sample(52 * T))
    assert ctl.missed_deadlines == 1 and [e.kind for e in ctl.events] == ["deadline-miss"]


def test_limits_with_low_above_high_are_refused(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text((SCEN / "walk-knee-free.toml").read_text() + "\n[supervisor]\nknee_limits_rad = [1.0, 0.5]\n")
    code, _, err = _kneelab("run", p, "--out", tmp_path / "o")
    assert code == 2 and "low < high" in err
    assert not (tmp_path / "o").exists()


def test_a_fault_object_round_trips_and_checks_its_fields():
    f = Fault(type="drift", time=1.0, joint=2, magnitude=0.3)
    assert Fault(**f.to_table()) == f
    assert Fault(type="spike", time=0.5).magnitude == 0.2
    assert math.isfinite(Fault(type="nan", time=0.0).magnitude)


def test_a_stuck_knee_encoder_is_damped_with_the_motor_side_encoders_rate():
    """examples/faults/stuck.toml: after the knee's encoder freezes (its differentiated velocity
    reads 0), the safe mode's knee torque is -B2 times the true knee rate, the backward difference
    of the motor-side encoder (the simulated leg's true angle), bit for bit; the stuck reading
    would give another torque (about -9 N m where the true rate gives about -29, in the issue)."""
    sc = kneelab.load_experiment(FAULTS / "stuck.toml")
    run = simulate_sil(sc)
    first = next(e for e in run.events if e.kind == "stuck")
    t = np.array(run.log.t)
    x = np.array(run.log.x)
    y = np.array(run.log.y)
    tau = np.array(run.log.tau)
    b2 = float(sc.supervisor.safe_damping_Nm_s_rad[1])
    lim = min(float(sc.supervisor.max_torque_Nm[1]), sc.torque_limit)
    k0 = int(np.searchsorted(t, first.t - 1e-12))
    ks = np.arange(k0, min(k0 + 200, len(t)))
    rate = (x[ks, 1] - x[ks - 1, 1]) / (t[ks] - t[ks - 1])  # the motor-side encoder's rate
    expect = np.clip(-b2 * (rate - y[ks, 2]), -lim, lim)
    assert np.array_equal(tau[ks, 1], expect)
    with_stuck = np.clip(-b2 * (y[ks, 3] - y[ks, 2]), -lim, lim)  # what the frozen reading gives
    assert np.max(np.abs(with_stuck - expect)) > 5.0  # the test can tell the two apart


def test_without_a_redundant_encoder_stuck_ticks_sets_the_detection_latency():
    """With the motor-side encoder (the default) a stuck knee is caught by the two encoders'
    disagreement within a few ticks, whatever stuck_ticks is; without it only the model check
    catches it, after stuck_ticks ticks, and the safe mode then has no healthy knee rate: zero
    knee torque."""
    sc = kneelab.load_experiment(FAULTS / "stuck.toml")
    tick = sc.control_period

    def latency(redundant, n):
        run = simulate_sil(sc.replace(supervisor=Supervisor(redundant_encoder=redundant, stuck_ticks=n)))
        fm = run.fault_metrics
        assert fm["faults_detected"] == 1 and fm["false_alarms"] == 0, run.events[:3]
        return round(fm["detection_latency_s"][0] / tick), run

    with_a, _ = latency(True, 10)
    with_b, _ = latency(True, 40)
    assert with_a == with_b <= 5
    without_a, run = latency(False, 10)
    without_b, _ = latency(False, 40)
    assert without_a >= 9 and without_b - without_a == 30
    first = next(e for e in run.events if e.kind == "stuck")
    after = run.result.t >= first.t
    assert np.all(run.result.tau[after, 1] == 0.0)


def test_the_scenarios_torque_limit_holds_in_the_safe_mode_of_a_sil_run():
    """examples/faults/spike.toml with [simulation] torque_limit = 1: the safe mode's damping once
    reached the leg at 9.26 N m (clipped to max_torque_Nm = 100 only); now no tick exceeds 1 N m.
    (With 1 N m the knee outruns its velocity limit first, then the spike is logged.)"""
    sc = kneelab.load_experiment(FAULTS / "spike.toml")
    run = simulate_sil(sc.replace(torque_limit=1.0))
    assert run.events[0].action == "safe-mode" and any(e.kind == "spike" for e in run.events)
    tau = np.array(run.log.tau)
    assert np.all(np.isfinite(tau)) and np.max(np.abs(tau)) <= 1.0
    t = np.array(run.log.t)
    y = np.array(run.log.y)
    safe = t >= run.events[0].t
    wanted = np.abs(4.0 * (y[safe, 3] - y[safe, 2]))  # the damping the safe mode asks for
    assert wanted.max() > 5.0 and np.max(np.abs(tau[safe, 1])) == 1.0  # it wants more: the limit binds

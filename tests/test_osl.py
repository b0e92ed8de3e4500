"""kneelab on opensourceleg (``kneelab.hardware.osl``, docs/osl.md): a simulated opensourceleg
actuator whose readings move with kneelab's knee-only plant; zero torque on every exit path; the
units and sign conventions; the walking scenario through opensourceleg's own SoftRealtimeLoop;
the thermal path.

Two legs back the simulated actuator here:

* ``PlantLeg`` (below): the knee-only plant itself (kneelab's ``accel_knee``, RK4 at the
  scenario's dt, the thigh on the reference, ideal sensors, no disturbance), with
  ``SimulatedLeg``'s API. These tests run today.
* kneelab's ``SimulatedLeg`` (the engine's integrator, sensor model and stance load): the tests
  marked ``needs_engine`` skip until the engine has ``measure``, ``advance`` and ``seed``.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("opensourceleg")

from opensourceleg.actuators.base import CONTROL_MODES, ActuatorBase  # noqa: E402
from opensourceleg.math import ThermalLimitException  # noqa: E402
from opensourceleg.utilities import SoftRealtimeLoop  # noqa: E402

import kneelab  # noqa: E402
from kneelab.errors import ConfigError  # noqa: E402
from kneelab.hardware.osl import (  # noqa: E402
    OSL_KNEE_GEAR_RATIO,
    OSLKnee,
    SimulatedOSLActuator,
    run_walking,
    sim_motor_constants,
)
from kneelab.model._kernels import accel_knee  # noqa: E402


@pytest.fixture(autouse=True)
def _logs_in_tmp(tmp_path, monkeypatch):
    """opensourceleg's global logger writes logger_<time>.log into the working folder: keep it out of the repo."""
    monkeypatch.chdir(tmp_path)
from kneelab.runtime import RuntimeController  # noqa: E402
from kneelab.runtime.sil import SimClock, run_loop  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT / "examples" / "scenarios" / "walk-knee-free.toml"


class PlantLeg:
    """SimulatedLeg's API over the knee-only plant (see the module docstring)."""

    def __init__(self, sc):
        self.scenario = sc
        self.p = np.ascontiguousarray(sc.true_plant.packed())
        self.kern, self.pr = type(sc.reference).kernel, sc.reference.pack()
        self.dt, self.nsub, self.period = sc.dt, sc.steps_per_control, sc.control_period
        self.knee = True
        self.x = np.asarray(sc.x0(), dtype=float).copy()
        self.k = 0
        self.u = np.zeros(2)
        self.f = np.zeros(2)
        self.failed = None

    @property
    def t(self):
        return self.k * self.dt

    def read(self):
        return self.t, self.x[:2].copy(), self.x[2:].copy(), self.x[:2].copy()

    def command(self, tau):
        self.u[0] = 0.0
        self.u[1] = float(tau[1])

    def load(self):
        return np.zeros(2)  # no disturbance

    def _f(self, t, q2, v2):
        r = self.kern(self.pr, t)
        return v2, accel_knee(self.p, r[0], q2, r[2], v2, self.u[1], r[4])

    def advance(self):
        h = self.dt
        for _ in range(self.nsub):
            t, q, v = self.t, self.x[1], self.x[3]
            k1 = self._f(t, q, v)
            k2 = self._f(t + h / 2, q + h / 2 * k1[0], v + h / 2 * k1[1])
            k3 = self._f(t + h / 2, q + h / 2 * k2[0], v + h / 2 * k2[1])
            k4 = self._f(t + h, q + h * k3[0], v + h * k3[1])
            self.x[1] = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            self.x[3] = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            self.k += 1
            r = self.kern(self.pr, self.t)
            self.x[0], self.x[2] = r[0], r[2]
            if not np.all(np.isfinite(self.x)) or abs(self.x[3]) > 1e3:
                self.failed = (self.t, self.x.copy())
                return False
        return True


@pytest.fixture(scope="module")
def walk():
    """The walking scenario without its stance load (PlantLeg has no disturbance)."""
    return kneelab.load_scenario(WALK).replace(disturbances=())


def _engine_ready():
    from kneelab.runtime.sil import SimulatedLeg

    try:
        SimulatedLeg(kneelab.load_scenario(WALK).replace(duration=0.1)).read()
    except AttributeError as e:
        return str(e)
    return None


_MISSING = _engine_ready()
needs_engine = pytest.mark.skipif(_MISSING is not None,
                                  reason=f"needs the engine's measure/advance/seed (SimulatedLeg): {_MISSING}")


def _flexion(x):
    return x[0] - x[1]


# -- no opensourceleg, no kneelab core dependency ---------------------------------------------------

def test_kneelab_never_imports_opensourceleg_and_the_adapter_says_how_to_install_it():
    code = (
        "import sys\n"
        "import kneelab, kneelab.runtime, kneelab.runtime.sil\n"
        "assert 'opensourceleg' not in sys.modules, 'kneelab imported opensourceleg'\n"
        "sys.modules['opensourceleg'] = None  # as if not installed\n"
        "import kneelab.hardware.osl as osl\n"
        "for get in (lambda: osl.SimulatedOSLActuator, lambda: osl.OSLKnee(None, None)):\n"
        "    try:\n"
        "        get()\n"
        "    except osl.OpenSourceLegMissing as e:\n"
        "        assert \"pip install 'kneelab[osl]'\" in str(e), str(e)\n"
        "        assert isinstance(e, ImportError) and isinstance(e, kneelab.ConfigError)\n"
        "    else:\n"
        "        raise AssertionError('no error')\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


# -- the simulated actuator ---------------------------------------------------------------------------

def test_the_simulated_actuator_is_an_opensourceleg_actuator_whose_readings_move_with_the_physics(walk):
    leg = PlantLeg(walk)
    act = SimulatedOSLActuator(walk, leg=leg, knee_zero_rad=0.1)
    assert isinstance(act, ActuatorBase) and not act.is_offline and act.frequency == 500
    act.start()
    act.set_control_mode(CONTROL_MODES.CURRENT)
    act.update()
    pos, vel = [], []
    for _ in range(100):
        act.set_output_torque(2.0)
        act.update()
        pos.append(act.output_position)
        vel.append(act.output_velocity)
        assert act.output_position == pytest.approx(0.1 + _flexion(leg.x), abs=1e-12)
        assert act.output_velocity == pytest.approx(leg.x[2] - leg.x[3], abs=1e-12)
        assert act.motor_position == pytest.approx(act.output_position * OSL_KNEE_GEAR_RATIO, rel=1e-12)
        assert act.time == pytest.approx(leg.t)
    pos, vel = np.array(pos), np.array(vel)
    assert np.ptp(pos) > 0.05 and np.ptp(vel) > 0.5  # it moves
    # the velocity is the position's rate (trapezoid over a tick)
    dp = np.diff(pos) / act.period
    assert np.max(np.abs(dp - 0.5 * (vel[1:] + vel[:-1]))) < 0.05 * np.max(np.abs(vel))
    act.stop()
    assert act.mode == CONTROL_MODES.IDLE and leg.u[1] == 0.0


def test_units_gear_ratio_and_the_sign_of_the_torque(walk):
    """Output side = motor side / gear ratio; set_output_torque goes through set_motor_torque and
    set_motor_current [mA]; a positive output torque flexes the knee (OSL convention), so a
    positive kneelab knee torque (on theta2) extends it."""
    mc = sim_motor_constants()
    legs = {s: PlantLeg(walk) for s in (1.0, -1.0)}
    acts = {s: SimulatedOSLActuator(walk, leg=legs[s], gear_ratio=40.0) for s in legs}
    for s, a in acts.items():
        a.start()
        a.set_control_mode(CONTROL_MODES.CURRENT)
        a.set_output_torque(10.0 * s)
        assert a.motor_torque == pytest.approx(10.0 * s / 40.0)
        assert a.motor_current == pytest.approx(10.0 * s / 40.0 / mc.NM_PER_MILLIAMP)
        assert a.output_torque == pytest.approx(10.0 * s)
        assert legs[s].u[1] == pytest.approx(-10.0 * s)  # kneelab's knee torque on theta2
        a.update()
        for _ in range(25):
            a.update()
        assert a.output_velocity == pytest.approx(a.motor_velocity / 40.0)
    assert acts[1.0].output_position > acts[-1.0].output_position + 0.01
    # the adapter's conversions, both directions
    ctl = RuntimeController(walk)
    for d in (1, -1):
        k = OSLKnee(ctl, acts[1.0], direction=d, knee_zero_rad=0.2)
        assert k.output_torque_of(3.0) == -3.0 * d
        assert k.flexion_of(0.2 + d * 0.5) == pytest.approx(0.5)


def test_unsupported_modes_raise_and_the_actuator_refuses_torque_outside_torque_modes(walk):
    act = SimulatedOSLActuator(walk, leg=PlantLeg(walk))
    act.start()
    with pytest.raises(Exception, match="control mode|IDLE"):
        act.set_output_torque(1.0)  # opensourceleg's ControlModeException in IDLE
    for mode in (CONTROL_MODES.POSITION, CONTROL_MODES.VOLTAGE, CONTROL_MODES.IMPEDANCE, CONTROL_MODES.VELOCITY):
        with pytest.raises(ConfigError, match=f"{mode.name} control mode is not simulated; use CONTROL_MODES.CURRENT"):
            act.set_control_mode(mode)
    act.set_control_mode(CONTROL_MODES.TORQUE)
    act.set_output_torque(1.0)
    with pytest.raises(Exception, match="TORQUE"):
        act.set_motor_current(100.0)  # opensourceleg allows it in CURRENT mode only
    with pytest.raises(ValueError):
        act.set_output_torque(math.nan)
    act.home(output_position_offset=0.0)
    assert act.is_homed and act.output_position == pytest.approx(_flexion(act.leg.x))


@pytest.mark.parametrize("direction,zero,gear,via", [(1, 0.0, OSL_KNEE_GEAR_RATIO, "output"), (-1, 0.37, 9.0, "output"),
                                                     (1, 0.1, 9.0, "motor")])
def test_one_tick_of_the_adapter_gives_the_controller_the_legs_angles_and_the_leg_the_controllers_torque(
        walk, direction, zero, gear, via):
    leg = PlantLeg(walk)
    act = SimulatedOSLActuator(walk, leg=leg, gear_ratio=gear, knee_zero_rad=zero, direction=direction)
    ctl = RuntimeController(walk, clock=lambda: act.time)
    with OSLKnee(ctl, act, thigh=act.thigh, knee_zero_rad=zero, direction=direction, torque_via=via) as knee:
        for _ in range(20):
            tick = knee.step(leg.t if knee.ticks == 0 else leg.t + leg.period)  # update() advances first
            np.testing.assert_allclose(tick.q, leg.x[:2], atol=1e-12)
            np.testing.assert_allclose(tick.qd, leg.x[2:], atol=1e-9)
            assert leg.u[1] == pytest.approx(tick.knee_torque, abs=1e-9)
            assert act.output_torque == pytest.approx(-direction * tick.knee_torque, abs=1e-9)
            assert tick.scale == 1.0
        assert abs(tick.knee_torque) > 0.1  # not vacuous
    assert leg.u[1] == 0.0 and act.output_torque == 0.0 and act.mode == CONTROL_MODES.IDLE and knee.zeroed
    assert ctl.events == []


def test_the_adapter_refuses_what_it_cannot_drive(walk):
    act = SimulatedOSLActuator(walk, leg=PlantLeg(walk))
    both = kneelab.load_scenario(ROOT / "examples" / "scenarios" / "walk-free.toml")
    with pytest.raises(ConfigError, match="knee-only"):
        OSLKnee(RuntimeController(both), act)
    with pytest.raises(ConfigError, match="ActuatorBase"):
        OSLKnee(RuntimeController(walk), object())
    with pytest.raises(ConfigError, match="direction"):
        OSLKnee(RuntimeController(walk), act, direction=2)
    with pytest.raises(ConfigError, match="knee-only"):
        SimulatedOSLActuator(both, leg=type("L", (), {"knee": False, "period": 0.002})())


# -- zero torque on every exit path ---------------------------------------------------------------

def _running(walk, **kw):
    leg = PlantLeg(walk)
    act = SimulatedOSLActuator(walk, leg=leg, **kw)
    ctl = RuntimeController(walk, clock=lambda: act.time)
    return leg, act, OSLKnee(ctl, act, thigh=act.thigh)


def _assert_zero(leg, act, knee):
    assert leg.u[1] == 0.0 and act.output_torque == 0.0 and act.motor_current == 0.0
    assert act.mode == CONTROL_MODES.IDLE and not act.is_streaming and knee.zeroed


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_zero_torque_when_the_block_raises(walk, exc):
    leg, act, knee = _running(walk)
    with pytest.raises(type(exc)):
        with knee:
            for i in range(30):
                knee.step(i * act.period)
            assert leg.u[1] != 0.0
            raise exc
    _assert_zero(leg, act, knee)


def test_zero_torque_on_a_normal_exit_and_when_entering_fails(walk):
    leg, act, knee = _running(walk)
    with knee:
        for i in range(30):
            knee.step(i * act.period)
        assert leg.u[1] != 0.0
    _assert_zero(leg, act, knee)
    leg, act, knee = _running(walk)
    knee.current_gains = {"no_such_gain": 1.0}
    with pytest.raises(TypeError):
        with knee:
            pass
    _assert_zero(leg, act, knee)


def test_zero_torque_when_the_loop_is_killed(walk):
    """A Ctrl-C inside opensourceleg's loop (its LoopKiller's handler) ends the loop; the exit
    commands zero torque."""
    import os
    import signal

    saved = signal.getsignal(signal.SIGINT)
    leg, act, knee = _running(walk)
    try:
        loop = SoftRealtimeLoop(dt=1e-6, report=False)
        with knee:
            for i, _ in enumerate(loop):
                knee.step(i * act.period)
                if i == 20:
                    os.kill(os.getpid(), signal.SIGINT)
                assert i < 1000, "the loop did not stop"
    finally:
        signal.signal(signal.SIGINT, saved)
    assert 20 <= knee.ticks < 30
    _assert_zero(leg, act, knee)


# -- the walk through opensourceleg's loop ---------------------------------------------------------

#: measured on the PlantLeg (no stance load, ideal sensors), 9 s: RMS 0.49 mrad, max 1.37 mrad
PLANT_RMS_BOUND = 1e-3
PLANT_MAX_BOUND = 3e-3


@pytest.mark.parametrize("direction,zero", [(1, 0.0), (-1, 0.3)])
def test_walking_through_opensourcelegs_loop_is_kneelabs_own_loop(walk, direction, zero):
    """The walking scenario, 9 s, through SoftRealtimeLoop on the simulated actuator, against
    kneelab's own SIL loop (run_loop) on the same plant: the same motion (to rounding), the knee
    on the reference, no supervisor event, zero torque at the end."""
    run = run_walking(walk, leg=PlantLeg(walk), direction=direction, knee_zero_rad=zero)
    ctl = RuntimeController(walk)
    leg = PlantLeg(walk)
    log = run_loop(ctl, leg, walk.duration, clock=SimClock())
    x = np.array(log.x)
    assert run.x.shape == x.shape == (4501, 4)
    np.testing.assert_allclose(run.x, x, atol=1e-10)
    np.testing.assert_allclose(run.knee_torque, np.array(log.tau)[:, 1], atol=1e-8)
    assert run.events == [] and not run.safe_mode and ctl.events == []
    assert run.rms_knee_error < PLANT_RMS_BOUND and run.max_abs_knee_error < PLANT_MAX_BOUND
    assert np.ptp(run.x[:, 0] - run.x[:, 1]) > 0.8  # it walked: ~60 deg of knee flexion
    np.testing.assert_allclose(run.output_torque, -direction * run.knee_torque)
    assert run.zeroed and run.final_output_torque == 0.0


def test_walking_at_wall_clock_pace_through_opensourcelegs_loop(walk):
    """1 s at the control period's pace (SoftRealtimeLoop sleeping on time.monotonic), the
    watchdog on the real clock."""
    run = run_walking(walk, duration=1.0, leg=PlantLeg(walk), realtime=True, maintain_original_phase=True)
    assert len(run.t) == 501 and run.wall_s >= 0.95
    # a loaded machine may be late: then the watchdog's is the first event (and may latch the safe mode)
    assert not run.events or run.events[0].kind == "deadline-miss"
    assert run.zeroed and run.final_output_torque == 0.0


# -- thermal ---------------------------------------------------------------------------------------

def _hot_constants():
    """A winding that overheats within two seconds of walking: Cw = 0.02 J/K (instead of 16), a
    winding-to-case resistance of 100 K/W (instead of 1.07), a winding of 4 ohm (instead of
    0.376). (With a time constant of a few ticks, e.g. Cw = 0.007 J/K and 150 K/W, the scaling,
    applied one tick after each thermal update, overshoots the hard limit once the controller
    winds its demand up: no sampled loop holds that; the ActPack's time constant is ~20 s.)"""
    return sim_motor_constants(WINDING_THERMAL_CAPACITANCE=0.02, WINDING_TO_CASE_RESISTANCE=100.0, REFERENCE_RESISTANCE=4.0)


def test_the_thermal_model_scales_the_torque_and_keeps_the_winding_below_its_limit(walk):
    leg, act, knee = _running(walk, motor_constants=_hot_constants())
    assert knee.thermal_source == "thermal_scaling_factor"
    scales, tw = [], []
    with knee:
        for i in range(2500):
            tick = knee.step(i * act.period)
            scales.append(tick.scale)
            tw.append(act.winding_temperature)
            assert act.output_torque == pytest.approx(-tick.knee_torque * tick.scale, abs=1e-9)
    assert min(scales) < 0.5 and max(tw) > act.MOTOR_CONSTANTS.WINDING_SOFT_LIMIT + 10
    assert max(tw) < act.max_winding_temperature
    _assert_zero(leg, act, knee)


def test_without_scaling_the_actuators_thermal_limit_ends_the_run_with_zero_torque(walk):
    leg, act, knee = _running(walk, motor_constants=_hot_constants())
    knee.thermal, knee.thermal_source = False, "off"
    with pytest.raises(ThermalLimitException):
        with knee:
            for i in range(5000):
                knee.step(i * act.period)
    assert 0 < knee.ticks < 5000
    _assert_zero(leg, act, knee)


def test_an_actuator_without_a_thermal_model_gets_no_torque_at_its_temperature_limit(walk):
    cls = type("NoModel", (SimulatedOSLActuator,), {"thermal_scaling_factor": property(lambda s: None)})
    leg = PlantLeg(walk)
    act = cls(walk, leg=leg)
    knee = OSLKnee(RuntimeController(walk, clock=lambda: act.time), act, thigh=act.thigh, update=False)
    assert knee.thermal_source == "temperature-limits"
    with knee:
        knee.step(0.0)
        assert knee.last.scale == 1.0
        act._thermal_model.winding_temperature = act.max_winding_temperature  # as the drive would report
        act.update()
        knee.step(act.period)
        assert knee.last.scale == 0.0 and act.output_torque == 0.0


# -- on kneelab's SimulatedLeg (the engine's plant, sensors and stance load) ---------------------------

@needs_engine
def test_the_simulated_actuator_on_the_engines_leg_moves_with_the_physics():
    sc = kneelab.load_scenario(WALK).replace(duration=1.0)
    act = SimulatedOSLActuator(sc)
    act.start()
    act.set_control_mode(CONTROL_MODES.CURRENT)
    pos = []
    for _ in range(100):
        act.set_output_torque(2.0)
        act.update()
        pos.append(act.output_position)
        assert abs(act.output_position - _flexion(act.leg.x)) < 0.01  # the sensor model's noise
    assert np.ptp(pos) > 0.05
    act.stop()


#: measured: 0.1015 rad RMS knee error (the same as simulate_sil's) under the 70 kg stance load
SIL_RMS_BOUND = 0.12


@needs_engine
def test_walking_through_opensourcelegs_loop_is_kneelabs_sil_run():
    """The walking scenario (stance load, realistic sensors), 9 s, through SoftRealtimeLoop on
    the simulated actuator over SimulatedLeg, against kneelab.runtime.sil.simulate_sil: the same
    motion to rounding, the same RMS knee error, no supervisor event."""
    from kneelab.runtime.sil import simulate_sil

    sc = kneelab.load_scenario(WALK)
    run = run_walking(sc)
    sil = simulate_sil(sc, clock=SimClock())
    assert run.x.shape == (len(sil.result.t), 4)
    np.testing.assert_allclose(run.x[:, :2], sil.result.q, atol=1e-9)
    rms_sil = sil.result.stats["rms_knee_error"]  # over the ticks, as OSLRun's
    assert run.rms_knee_error == pytest.approx(rms_sil, rel=1e-6)
    assert run.events == [] and sil.events == [] and not run.safe_mode
    assert run.rms_knee_error < SIL_RMS_BOUND
    assert run.zeroed and run.final_output_torque == 0.0

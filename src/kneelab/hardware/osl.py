"""A kneelab runtime controller, behind its supervisor, on an opensourceleg actuator in torque mode.

    pip install 'kneelab[osl]'

    import kneelab
    from kneelab.hardware.osl import OSLKnee
    from opensourceleg.utilities import SoftRealtimeLoop

    ctl = kneelab.runtime.load("walk-knee-free.toml")           # a knee-only scenario
    knee = OSLKnee(ctl, osl_knee_actuator, thigh=lambda t: (imu_angle(), imu_rate()), current_gains={})
    loop = SoftRealtimeLoop(dt=ctl.period)
    with knee:                                                   # zero torque on every way out
        for t in loop:
            knee.step(t)                                         # update, read, control, command

* :class:`OSLKnee` runs the controller inside opensourceleg's loop, in its units and conventions:
  the actuator's ``output_position`` / ``output_velocity`` [rad, rad/s, joint side] become
  kneelab's absolute angles ``q = [theta1 thigh, theta2 shank]`` (knee flexion ``q1 - q2``), and
  the supervised knee torque leaves through ``set_output_torque`` [N m, joint side] (the
  actuator divides by its gear ratio itself). The knee's zero and direction are parameters.
  Where the actuator has opensourceleg's thermal model (``thermal_scaling_factor``), the torque is
  scaled by it. As a context manager it commands zero torque on every exit path.
* :class:`SimulatedOSLActuator` is an opensourceleg ``ActuatorBase`` backed by kneelab's
  knee-only plant (:class:`kneelab.runtime.sil.SimulatedLeg`): its readings move with the
  physics, its commands drive it, its windings heat up in opensourceleg's ``ThermalModel``.
* :func:`run_walking` runs a knee-only scenario through opensourceleg's ``SoftRealtimeLoop``
  against the simulated actuator.

Conventions (docs/osl.md): the actuator's output position is ``knee_zero_rad + direction x
flexion``; the Open-Source Leg's knee, homed at full extension, reads flexion positive from 0
(``knee_zero_rad = 0``, ``direction = +1``, the defaults). kneelab's knee torque ``tau[1]`` is a
generalized force on theta2 (it extends the knee when positive), so the actuator's output torque
is ``-direction x tau[1]`` (equal power: ``tau_out x output_velocity = tau[1] x (qd2 - qd1)``).

opensourceleg (LGPL-2.1) is imported, never copied, and only by this module: ``import kneelab``
does not load it. Without it, ``OSLKnee(...)`` and ``SimulatedOSLActuator`` raise
:class:`OpenSourceLegMissing` (an ImportError and a ConfigError) saying how to install it.
"""

from __future__ import annotations

import math
import signal
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError

INSTALL = "pip install 'kneelab[osl]'"

#: the Open-Source Leg knee's transmission, ActPack 9:1 times the belt 83:18
#: (opensourceleg/robots/osl.py builds its knee actuator with this gear ratio)
OSL_KNEE_GEAR_RATIO = 9 * 83 / 18

#: the loop's dt when :func:`run_walking` runs as fast as the machine allows (the loop class has
#: no simulated clock: it sleeps on time.monotonic; a 1 us dt makes it never wait)
FAST_DT = 1e-6

__all__ = ["FAST_DT", "INSTALL", "OSL_KNEE_GEAR_RATIO", "OSLKnee", "OSLRun", "OSLTick", "OpenSourceLegMissing",
           "SimulatedOSLActuator", "run_walking", "sim_motor_constants"]


class OpenSourceLegMissing(ImportError, ConfigError):
    """opensourceleg is not installed (``pip install 'kneelab[osl]'``)."""


def _require():
    """opensourceleg's modules this adapter uses, or OpenSourceLegMissing."""
    try:
        import opensourceleg.actuators.base as base
        import opensourceleg.math as omath
        import opensourceleg.utilities.softrealtimeloop as srl
    except ImportError as e:
        raise OpenSourceLegMissing(
            f"kneelab.hardware.osl needs the opensourceleg library, which is not installed ({e}); "
            f"install it with: {INSTALL}"
        ) from e
    return base, omath, srl


def _direction(d) -> int:
    if d not in (1, -1) or isinstance(d, bool):
        raise ConfigError(f"direction must be +1 or -1 (the sign of the actuator's output position per knee flexion), got {d!r}")
    return int(d)


def _finite(v, what) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} must be a number, got {str(v)[:60]!r}") from None
    if not math.isfinite(x):
        raise ConfigError(f"{what} must be finite, got {x!r}")
    return x


def sim_motor_constants(**changes):
    """opensourceleg ``MOTOR_CONSTANTS`` for the simulated actuator: an ActPack-like motor
    (16384 counts per turn, 0.1133 N m/A, case 80 degC and winding 110 degC hard limits; the
    thermal parameters are opensourceleg's defaults); ``changes`` override fields."""
    base, _, _ = _require()
    kw = {"MOTOR_COUNT_PER_REV": 16384, "NM_PER_AMP": 0.1133, "MAX_CASE_TEMPERATURE": 80.0, "MAX_WINDING_TEMPERATURE": 110.0}
    kw.update(changes)
    return base.MOTOR_CONSTANTS(**kw)


# --------------------------------------------------------------------------------------------
# the adapter


@dataclass(frozen=True)
class OSLTick:
    """What one :meth:`OSLKnee.step` read and commanded."""

    t: float  #: the sample time given to the controller [s]
    q: np.ndarray  #: kneelab's absolute angles [theta1, theta2] [rad]
    qd: np.ndarray  #: their rates [rad/s]
    knee_torque: float  #: the supervised kneelab knee torque tau[1] [N m]
    output_torque: float  #: the output torque commanded [N m, joint side, the actuator's sign]
    scale: float  #: the thermal (and loop fade) factor applied, in [0, 1]


class OSLKnee:
    """A kneelab :class:`~kneelab.runtime.RuntimeController` (knee-only scenario) on an
    opensourceleg actuator (an ``ActuatorBase``) in current mode, driven through its output torque.

    Parameters
    ----------
    controller : the runtime controller, its scenario ``[model] actuated = "knee"``.
    actuator : the knee's opensourceleg actuator.
    thigh : ``thigh(t) -> (theta1, theta1_dot)`` [rad, rad/s], kneelab's absolute thigh angle
        (e.g. from a thigh IMU). Default: the scenario's reference thigh motion at ``t``, which is
        right only when the thigh really moves along it (a bench rig that drives the thigh, a
        simulation); a worn leg needs a thigh sensor.
    redundant : ``redundant(t) -> (q1, q2)`` [rad], a second measurement of kneelab's absolute
        angles for the supervisor's drift check (NaN where absent), e.g. ``(nan, theta1 -
        joint-encoder flexion)``; default none.
    knee_zero_rad, direction : the actuator's output position is ``knee_zero_rad + direction x
        flexion`` [rad]. The OSL knee homed by opensourceleg reads 0 at full extension and
        flexion positive: ``0`` and ``+1``.
    thermal : scale the torque by the actuator's ``thermal_scaling_factor`` (opensourceleg's
        ``ThermalModel``: 1 below the soft limits, falling to 0 at the hard ones) where it has one;
        where it has none, refuse torque (0) once ``winding_temperature`` or ``case_temperature``
        reaches its ``max_*`` limit. ``False``: no thermal scaling at all.
    current_gains : ``None``, or the keyword arguments of ``set_current_gains`` called after entering
        current mode (``{}`` for the actuator's defaults; a Dephy ActPack needs them).
    update : call ``actuator.update()`` at the start of every :meth:`step` (``False`` when
        something else updates it, e.g. ``OpenSourceLeg.update()``).
    start, stop : call ``actuator.start()`` on entry and ``actuator.stop()`` on exit.
    loop : an opensourceleg ``SoftRealtimeLoop``; its ``fade`` (1, falling to 0 over its fade
        time after a kill signal) scales the torque too.
    torque_via : ``"output"``: ``set_output_torque(T)`` (Dephy and Moteus divide by the gear ratio
        in it); ``"motor"``: ``set_motor_torque(T / gear_ratio)``, for an actuator whose
        ``set_output_torque`` does otherwise (opensourceleg 3.5.0's TMotor multiplies by it).
    """

    def __init__(self, controller, actuator, *, thigh=None, redundant=None, knee_zero_rad: float = 0.0, direction: int = 1,
                 thermal: bool = True, current_gains=None, update: bool = True, start: bool = True, stop: bool = True, loop=None,
                 torque_via: str = "output"):
        base, _, _ = _require()
        from ..runtime import RuntimeController

        if not isinstance(controller, RuntimeController):
            raise ConfigError(f"OSLKnee takes a kneelab.runtime.RuntimeController, got {type(controller).__name__}")
        if not controller.knee:
            raise ConfigError("OSLKnee drives one knee actuator: the controller's scenario must be knee-only "
                              "([model] actuated = \"knee\")")
        if not isinstance(actuator, base.ActuatorBase):
            raise ConfigError(f"OSLKnee takes an opensourceleg actuator (an ActuatorBase), got {type(actuator).__name__}")
        if thigh is not None and not callable(thigh):
            raise ConfigError("thigh must be a callable thigh(t) -> (theta1 [rad], theta1_dot [rad/s])")
        if redundant is not None and not callable(redundant):
            raise ConfigError("redundant must be a callable redundant(t) -> (q1, q2) [rad]")
        if torque_via not in ("output", "motor"):
            raise ConfigError(f"torque_via must be 'output' or 'motor', got {torque_via!r}")
        if current_gains is not None and not isinstance(current_gains, dict):
            raise ConfigError("current_gains must be None or a dict of set_current_gains' keyword arguments")
        self.controller = controller
        self.actuator = actuator
        self.knee_zero_rad = _finite(knee_zero_rad, "knee_zero_rad")
        self.direction = _direction(direction)
        self.thermal = bool(thermal)
        self.current_gains = current_gains
        self.loop = loop
        self.torque_via = torque_via
        self._update, self._start, self._stop = bool(update), bool(start), bool(stop)
        self._redundant = redundant
        if thigh is None:
            sc = controller.scenario
            kern, pr = type(sc.reference).kernel, sc.reference.pack()

            def thigh(t, _k=kern, _p=pr):
                r = _k(_p, float(t))
                return r[0], r[2]

        self._thigh = thigh
        #: what the thermal scaling uses: "thermal_scaling_factor", "temperature-limits" or "off"
        self.thermal_source = "off" if not thermal else (
            "thermal_scaling_factor" if getattr(actuator, "thermal_scaling_factor", None) is not None else "temperature-limits")
        self.ticks = 0
        self.last: OSLTick | None = None
        self.zeroed = False  #: whether the last exit's zero-torque command was accepted
        self.exit_errors: list[BaseException] = []  #: what failed while exiting (zeroing, stopping)
        self._mode = base.CONTROL_MODES.CURRENT

    # -- conversions ------------------------------------------------------------------------
    def flexion_of(self, output_position: float) -> float:
        """Knee flexion q1 - q2 [rad] of an actuator output position [rad]."""
        return self.direction * (output_position - self.knee_zero_rad)

    def output_torque_of(self, knee_torque: float) -> float:
        """The actuator's output torque [N m] of a kneelab knee torque tau[1] [N m]."""
        return -self.direction * knee_torque

    # -- the context ------------------------------------------------------------------------
    def __enter__(self) -> "OSLKnee":
        a = self.actuator
        self.zeroed = False
        self.exit_errors = []
        try:
            if self._start:
                a.start()
            a.set_control_mode(self._mode)
            if self.current_gains is not None:
                a.set_current_gains(**self.current_gains)
            self._command(0.0)
        except BaseException:
            self._shutdown()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self._shutdown()
        if exc is None and self.exit_errors:
            raise self.exit_errors[0]
        return False

    def _command(self, output_torque: float) -> None:
        a = self.actuator
        if self.torque_via == "output":
            a.set_output_torque(output_torque)
        else:
            a.set_motor_torque(output_torque / a.gear_ratio)

    def zero(self) -> bool:
        """Command zero output torque now; whether the actuator accepted it."""
        try:
            self._command(0.0)
            return True
        except Exception as e:  # noqa: BLE001 - recorded; the exit path goes on to stop the actuator
            self.exit_errors.append(e)
            return False

    def _shutdown(self) -> None:
        try:
            self.zeroed = self.zero()
        finally:
            if self._stop:
                try:
                    self.actuator.stop()
                except Exception as e:  # noqa: BLE001
                    self.exit_errors.append(e)

    # -- one tick ---------------------------------------------------------------------------
    def thermal_scale(self) -> float:
        """The factor in [0, 1] the torque is scaled by now (see ``thermal``)."""
        src = self.thermal_source
        if src == "off":
            return 1.0
        a = self.actuator
        if src == "thermal_scaling_factor":
            s = float(a.thermal_scaling_factor)
            return min(1.0, max(0.0, s)) if math.isfinite(s) else 0.0
        tw, tc = float(a.winding_temperature), float(a.case_temperature)
        if not (math.isfinite(tw) and math.isfinite(tc)):
            return 0.0
        return 0.0 if tw >= a.max_winding_temperature or tc >= a.max_case_temperature else 1.0

    def step(self, t: float) -> OSLTick:
        """One tick at sample time ``t`` [s]: update the actuator (unless ``update=False``), read
        its output position and velocity and the thigh, run the supervised controller, command
        the knee torque (thermally scaled) through ``set_output_torque``."""
        a = self.actuator
        if self._update:
            a.update()
        t = float(t)
        th, thd = self._thigh(t)
        th, thd = float(th), float(thd)
        flex = self.direction * (a.output_position - self.knee_zero_rad)
        flexd = self.direction * a.output_velocity
        q = np.array((th, th - flex))
        qd = np.array((thd, thd - flexd))
        qr = None if self._redundant is None else self._redundant(t)
        tau = self.controller.step(t, q, qd, qr)
        tk = float(tau[1])
        scale = self.thermal_scale()
        if self.loop is not None:
            scale *= float(self.loop.fade)
        out = -self.direction * tk * scale
        self._command(out)
        self.ticks += 1
        self.last = OSLTick(t, q, qd, tk, out, scale)
        return self.last


# --------------------------------------------------------------------------------------------
# the simulated actuator (an ActuatorBase subclass, built when first asked for)


def _build_simulated_actuator():
    base, omath, _ = _require()
    CONTROL_MODES = base.CONTROL_MODES
    SUPPORTED = (CONTROL_MODES.IDLE, CONTROL_MODES.CURRENT, CONTROL_MODES.TORQUE)

    def _noop(act):
        """Entering or leaving this mode needs nothing of the simulated drive."""

    def _release(act):  # leaving a torque mode lets the motor go (as a real drive's stop_motor)
        act._hold(0.0)

    configs = base.CONTROL_MODE_CONFIGS(
        IDLE=base.ControlModeConfig(entry_callback=_noop, exit_callback=_noop),
        CURRENT=base.ControlModeConfig(entry_callback=_noop, exit_callback=_release, has_gains=True),
        TORQUE=base.ControlModeConfig(entry_callback=_noop, exit_callback=_release),
    )

    def _unsupported(what):
        raise ConfigError(f"SimulatedOSLActuator: {what} is not simulated; use CONTROL_MODES.CURRENT or "
                          "CONTROL_MODES.TORQUE (its current loop is ideal)")

    class SimulatedOSLActuator(base.ActuatorBase):
        """An opensourceleg actuator over kneelab's knee-only plant (see the module docstring).

        ``SimulatedOSLActuator(scenario)`` builds a :class:`kneelab.runtime.sil.SimulatedLeg` of
        the knee-only scenario (``leg=`` gives any object with its API instead). Units are
        opensourceleg's (a Dephy actuator's): positions [rad], velocities [rad/s], current [mA],
        voltage [mV], torques [N m], temperatures [degC]; ``output_* = motor_* / gear_ratio``.

        * ``motor_position = gear_ratio x (knee_zero_rad + direction x flexion) -
          motor_zero_position``, flexion the *measured* ``q1 - q2`` (the scenario's sensor
          model); ``motor_velocity = gear_ratio x direction x`` its measured rate.
        * ``set_output_torque(T)`` = ``set_motor_torque(T / gear_ratio)``, a motor current of
          ``T / gear_ratio / NM_PER_MILLIAMP`` [mA] (``set_motor_current`` itself, as
          opensourceleg restricts it, only in CURRENT mode); the held current makes the
          knee torque ``-direction x gear_ratio x NM_PER_MILLIAMP x current`` on the plant (an
          ideal, lossless drive).
        * ``update()``: the first call after ``start()`` keeps the sample ``start()`` read; every
          later one lets one control period of physics pass with the held command, then reads
          the sensors, then advances opensourceleg's ``ThermalModel`` with the current (whose
          hard limits raise ``ThermalLimitException``, as a Dephy actuator's update does).
        * ``home()`` calibrates without moving: full extension then reads ``output_position_offset``.
        * Only IDLE, CURRENT and TORQUE modes exist; voltage, position and impedance raise.
        """

        def __init__(self, scenario=None, *, leg=None, tag: str = "knee", gear_ratio: float = OSL_KNEE_GEAR_RATIO,
                     motor_constants=None, knee_zero_rad: float = 0.0, direction: int = 1,
                     ambient_temperature: float = 21.0):
            if leg is None:
                if scenario is None:
                    raise ConfigError("SimulatedOSLActuator needs a knee-only scenario (or leg=)")
                from ..runtime.sil import SimulatedLeg

                leg = SimulatedLeg(scenario)
            if not getattr(leg, "knee", False):
                raise ConfigError("SimulatedOSLActuator simulates a knee actuator: the scenario must be knee-only "
                                  "([model] actuated = \"knee\")")
            self._leg = leg
            self.period = float(leg.period)
            self._zero_raw = _finite(knee_zero_rad, "knee_zero_rad")
            self._dir = _direction(direction)
            g = _finite(gear_ratio, "gear_ratio")
            if g <= 0:
                raise ConfigError(f"gear_ratio must be > 0, got {g!r}")
            mc = motor_constants if motor_constants is not None else sim_motor_constants()
            self._i_ma = 0.0
            self._updates = 0
            self._t, self._q, self._qd, self._qa = 0.0, np.zeros(2), np.zeros(2), np.zeros(2)
            self._gains = None
            super().__init__(tag=tag, gear_ratio=g, motor_constants=mc, frequency=int(round(1.0 / self.period)), offline=False)
            self._thermal_model = omath.ThermalModel(motor_constants=mc, actuator_tag=tag,
                                                     ambient_temperature=_finite(ambient_temperature, "ambient_temperature"))
            self._thermal_scale = 1.0

        def __repr__(self) -> str:
            return f"{self.tag}[SimulatedOSLActuator]"

        @property
        def _CONTROL_MODE_CONFIGS(self):
            return configs

        # -- lifecycle ---------------------------------------------------------------------
        def start(self) -> None:
            self._is_open = True
            self._is_streaming = True
            self._updates = 0
            self._latch()

        def stop(self) -> None:
            self._hold(0.0)
            self.set_control_mode(CONTROL_MODES.IDLE)
            self._is_open = False
            self._is_streaming = False

        def update(self) -> None:
            if not self._is_streaming:
                raise RuntimeError(f"[{self.tag}] update() before start(): the simulated actuator is not streaming")
            self._updates += 1
            if self._updates == 1:
                return
            if not self._leg.advance():
                t, x = self._leg.failed
                raise RuntimeError(f"[{self.tag}] the simulated leg diverged at t = {t:.6g} s, state {np.asarray(x).tolist()}")
            self._latch()
            self._thermal_scale = self._thermal_model.update(dt=self.period, motor_current=self.motor_current)

        def _latch(self) -> None:
            self._t, self._q, self._qd, self._qa = self._leg.read()

        def set_control_mode(self, mode) -> None:
            if mode not in SUPPORTED:
                _unsupported(f"{getattr(mode, 'name', mode)} control mode")
            super().set_control_mode(mode)

        # -- commands ----------------------------------------------------------------------
        def _hold(self, milliamps: float) -> None:
            self._i_ma = milliamps
            tau_knee = -self._dir * self.gear_ratio * self.MOTOR_CONSTANTS.NM_PER_MILLIAMP * milliamps
            self._leg.command(np.array((0.0, tau_knee)))

        def _set_current(self, value: float) -> None:
            v = float(value)
            if not math.isfinite(v):
                raise ValueError(f"[{self.tag}] motor current must be finite, got {v!r}")
            self._hold(v)

        def set_motor_current(self, value: float) -> None:  # opensourceleg allows it in CURRENT mode only
            self._set_current(value)

        def set_motor_torque(self, value: float) -> None:  # CURRENT and TORQUE modes
            self._set_current(float(value) / self.MOTOR_CONSTANTS.NM_PER_MILLIAMP)

        def set_output_torque(self, value: float) -> None:
            self.set_motor_torque(float(value) / self.gear_ratio)

        def set_current_gains(self, kp: float = 40.0, ki: float = 400.0, kd: float = 0.0, ff: float = 128.0) -> None:
            self._gains = (kp, ki, kd, ff)  # recorded; the simulated current loop is ideal

        def set_motor_voltage(self, value: float) -> None:
            _unsupported("voltage control")

        def set_motor_position(self, value: float) -> None:
            _unsupported("position control")

        def set_position_gains(self, kp: float, ki: float, kd: float, ff: float) -> None:
            _unsupported("position control")

        def _set_impedance_gains(self, k: float, b: float) -> None:
            _unsupported("impedance control")

        def home(self, homing_voltage: int = 2000, homing_frequency=None, homing_direction: int = -1,
                 output_position_offset: float = 0.0, current_threshold: int = 5000, velocity_threshold: float = 0.001,
                 callback=None) -> None:
            self.set_motor_zero_position(self.gear_ratio * (self._zero_raw - float(output_position_offset)))
            self._is_homed = True
            if callback is not None:
                callback()

        # -- readings ----------------------------------------------------------------------
        @property
        def motor_position(self) -> float:
            flex = self._q[0] - self._q[1]
            return float(self.gear_ratio * (self._zero_raw + self._dir * flex) - self.motor_zero_position)

        @property
        def motor_velocity(self) -> float:
            return float(self.gear_ratio * self._dir * (self._qd[0] - self._qd[1]))

        @property
        def motor_current(self) -> float:
            return float(self._i_ma)

        @property
        def motor_torque(self) -> float:
            return float(self._i_ma * self.MOTOR_CONSTANTS.NM_PER_MILLIAMP)

        @property
        def motor_voltage(self) -> float:
            mc = self.MOTOR_CONSTANTS
            return float(1e3 * (self._i_ma * 1e-3 * mc.REFERENCE_RESISTANCE + mc.NM_PER_AMP * self.motor_velocity))

        @property
        def case_temperature(self) -> float:
            return float(self._thermal_model.case_temperature)

        @property
        def winding_temperature(self) -> float:
            return float(self._thermal_model.winding_temperature)

        @property
        def thermal_scaling_factor(self) -> float:
            """opensourceleg's ThermalModel factor in [0, 1] of the last update."""
            return float(self._thermal_scale)

        # -- the simulation's side -----------------------------------------------------------
        @property
        def leg(self):
            """The simulated leg (its ``x`` is the true state [q1, q2, qd1, qd2])."""
            return self._leg

        @property
        def time(self) -> float:
            """The simulated time of the current sample [s]."""
            return float(self._t)

        @property
        def output_torque(self) -> float:
            """The held output torque [N m, joint side]."""
            return self.motor_torque * self.gear_ratio

        def thigh(self, t=None):
            """(theta1, theta1_dot) as measured now: the thigh sensor (an IMU) of the simulation."""
            return float(self._q[0]), float(self._qd[0])

        def redundant(self, t=None):
            """The leg's second measurement of (q1, q2) (SimulatedLeg's: the true angles)."""
            return self._qa.copy()

    return SimulatedOSLActuator


def __getattr__(name):
    if name == "SimulatedOSLActuator":
        cls = _build_simulated_actuator()
        globals()[name] = cls
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --------------------------------------------------------------------------------------------
# a walk through opensourceleg's loop


@dataclass
class OSLRun:
    """A :func:`run_walking` run: one row per tick."""

    t: np.ndarray  #: the ticks' simulated times [s]
    x: np.ndarray  #: the leg's true state at each tick [q1, q2, qd1, qd2]
    ref: np.ndarray  #: the reference at each tick [q1, q2, qd1, qd2]
    knee_torque: np.ndarray  #: kneelab's supervised knee torque tau[1] [N m]
    output_torque: np.ndarray  #: what the actuator was commanded [N m, joint side]
    motor_current: np.ndarray  #: the actuator's motor current after the command [mA]
    thermal_scale: np.ndarray
    winding_temperature: np.ndarray  #: [degC]
    events: list = field(default_factory=list)
    safe_mode: bool = False
    zeroed: bool = False  #: the exit's zero torque was accepted
    final_output_torque: float = math.nan  #: the actuator's held output torque after the exit [N m]
    wall_s: float = 0.0  #: wall-clock time of the loop [s]
    realtime: bool = False

    @property
    def knee_error(self) -> np.ndarray:
        """True knee flexion minus the reference's [rad]."""
        return (self.x[:, 0] - self.x[:, 1]) - (self.ref[:, 0] - self.ref[:, 1])

    @property
    def rms_knee_error(self) -> float:
        e = self.knee_error
        return float(np.sqrt(np.mean(e * e)))

    @property
    def max_abs_knee_error(self) -> float:
        return float(np.max(np.abs(self.knee_error)))


_SIGNALS = tuple(getattr(signal, s) for s in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, s))


def run_walking(scenario, duration: float | None = None, *, realtime: bool = False, supervisor=None, leg=None,
                gear_ratio: float = OSL_KNEE_GEAR_RATIO, knee_zero_rad: float = 0.0, direction: int = 1,
                motor_constants=None, report: bool = False, fade: float = 0.0, maintain_original_phase: bool = False) -> OSLRun:
    """Run a knee-only ``scenario`` (a Scenario or a TOML path) for ``duration`` [s] (default its
    own) through opensourceleg's ``SoftRealtimeLoop`` on a :class:`SimulatedOSLActuator`, the
    controller in an :class:`OSLKnee` (thigh: the simulated thigh sensor; redundant angles: the
    leg's). Each iteration: ``actuator.update()``, ``knee.step(actuator.time)``; ticks 0 .. n as
    kneelab's own SIL loop (``kneelab.runtime.sil.run_loop``).

    ``realtime``: the loop's dt is the control period (wall-clock pace) and the watchdog runs on
    ``time.monotonic``; otherwise dt = FAST_DT (the loop never waits) and the watchdog runs on the
    simulated clock. ``report``, ``fade`` and ``maintain_original_phase`` are the loop's own
    arguments (opensourceleg's defaults: False here for ``report``; with
    ``maintain_original_phase`` False each tick waits dt after the last one began, so late ticks
    stretch the run; True keeps the ticks on a fixed grid). The loop installs SIGINT/SIGTERM/SIGHUP handlers (a Ctrl-C ends the loop, and
    the exit commands zero torque); they are restored afterwards. Must run in the main thread
    (Python installs signal handlers only there)."""
    _, _, srl = _require()
    from ..config import load_experiment
    from ..experiment import Experiment, as_experiment
    from ..runtime import RuntimeController
    from ..scenario import Scenario

    exp = as_experiment(scenario) if isinstance(scenario, (Scenario, Experiment)) else load_experiment(scenario)
    supervisor = exp.supervisor if supervisor is None else supervisor
    sc = exp.scenario
    if duration is not None:
        sc = sc.replace(duration=_finite(duration, "duration"))
    if sc.model.actuated != "knee":
        raise ConfigError("run_walking drives a knee actuator: the scenario must be knee-only ([model] actuated = \"knee\")")
    cls = __getattr__("SimulatedOSLActuator")
    act = cls(sc, leg=leg, gear_ratio=gear_ratio, knee_zero_rad=knee_zero_rad, direction=direction,
              motor_constants=motor_constants)
    clock = time.monotonic if realtime else (lambda: act.time)
    ctl = RuntimeController(sc, supervisor=supervisor, clock=clock)
    n = int(round(sc.duration / act.period))
    kern, pr = type(sc.reference).kernel, sc.reference.pack()
    rows = {k: [] for k in ("t", "x", "ref", "tk", "out", "i", "s", "tw")}
    saved = {s: signal.getsignal(s) for s in _SIGNALS}
    wall0 = time.perf_counter()
    try:
        loop = srl.SoftRealtimeLoop(dt=act.period if realtime else FAST_DT, report=report, fade=fade,
                                    maintain_original_phase=maintain_original_phase)
        knee = OSLKnee(ctl, act, thigh=act.thigh, redundant=act.redundant, knee_zero_rad=knee_zero_rad, direction=direction,
                       update=False, loop=loop)
        with knee:
            for _ in loop:
                act.update()
                tick = knee.step(act.time)
                rows["t"].append(act.time)
                rows["x"].append(act.leg.x.copy())
                rows["ref"].append(np.array(kern(pr, act.time)[:4]))
                rows["tk"].append(tick.knee_torque)
                rows["out"].append(tick.output_torque)
                rows["i"].append(act.motor_current)
                rows["s"].append(tick.scale)
                rows["tw"].append(act.winding_temperature)
                if knee.ticks > n:
                    loop.stop()
    finally:
        for s, h in saved.items():
            if h is not None:
                signal.signal(s, h)
    wall = time.perf_counter() - wall0
    a = {k: np.asarray(v, dtype=float) for k, v in rows.items()}
    return OSLRun(a["t"], a["x"].reshape(-1, 4), a["ref"].reshape(-1, 4), a["tk"], a["out"], a["i"], a["s"], a["tw"],
                  list(ctl.events), ctl.safe_mode, knee.zeroed, act.output_torque, wall, realtime)

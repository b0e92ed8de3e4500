"""Scenario: everything one run needs, frozen and validated."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from .errors import ConfigError
from .layout import LOG_ROW_DOUBLES
from .model import TwoLinkLeg
from .references import Sine
from .seeds import seed32  # noqa: F401  (kneelab.scenario.seed32, as before)
from .schema import MAX_ANGLE, ArgumentError, CheckedCall, Integer, Real, Spec, Vector, check_fields, closest, kernel_of, param
from .text import brief
from .sensors import Sensors

#: integration steps a run may take: a day of simulated time at 10 kHz is 8.6e8; 1e9 steps take
#: about 100 s of computing at the engine's ~1e7 steps/s (README), and logging every step of them
#: would need 136 GB. Beyond it a run is refused; above WARN_STEPS it is warned about.
MAX_STEPS = 1e9
WARN_STEPS = 1e8
STEPS_PER_SECOND = 1e7  #: the compiled engine's rough speed, for the estimates in messages
# MAX_ANGLE (kneelab.schema, 4 pi rad): the |angle| an initial state may have; beyond +-pi is warned about
MAX_LOG_ROWS = 20_000_001  #: rows a run may log (about 20 doubles per row: 3.2 GB); use log_every beyond


def _ratio(a: float, b: float, what: str) -> int:
    n = a / b
    if not math.isfinite(n) or n > 1e15:
        raise ConfigError(what)
    k = int(round(n))
    if k < 1 or abs(n - k) > 1e-9 * max(1.0, n):
        raise ConfigError(what)
    return k


def _human_time(s: float) -> str:
    for unit, n in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= n:
            return f"{s / n:.3g} {unit}"
    return f"{s:.3g} s"


def _human_bytes(b: float) -> str:
    for unit, n in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= n:
            return f"{b / n:.3g} {unit}"
    return f"{b:.0f} bytes"


def tuple_of(value, cls, key: str, example: str, not_one: str) -> tuple:
    """``value`` as a tuple of ``cls`` instances (a Scenario field such as ``disturbances``)."""
    if isinstance(value, cls):
        raise ConfigError(f"{key} must be a tuple of {key}: write {example}")
    try:
        items = tuple(value)
    except TypeError:
        raise ConfigError(f"{key} must be a tuple of {key}, got {type(value).__name__}") from None
    for x in items:
        if isinstance(x, type) or not isinstance(x, cls):
            raise ConfigError(f"{key[:-1]} {str(x)[:80]!r} {not_one}")
    return items


@dataclass(frozen=True)
class InitialState(Spec):
    """``[simulation] initial_state``: ``"on-reference"`` or the state [q1, q2, qd1, qd2] in rad
    and rad/s, its angles within +-:data:`MAX_ANGLE` (two turns)."""

    unit: str = "rad, rad/s"
    numeric = False

    def check(self, value, key):
        if isinstance(value, str):
            if value != "on-reference":
                raise ConfigError(f"{key} = {brief(value)} is not allowed; use 'on-reference' or [q1, q2, qd1, qd2] in rad and rad/s")
            return value
        x0 = Vector(n=4, broadcast=False, names="q1, q2, qd1, qd2").check(value, key)
        if np.max(np.abs(x0[:2])) > MAX_ANGLE:
            raise ConfigError(
                f"{key} has an angle of {np.max(np.abs(x0[:2])):g} rad, beyond +-4 pi = {MAX_ANGLE:.4g} rad "
                "(two turns); give angles in rad (every pose of the leg is within +-pi), not degrees"
            )
        return x0

    def encode(self, value):
        return []

    def to_toml(self, value):
        return value if isinstance(value, str) else [float(v) for v in value]

    def describe(self):
        return "'on-reference' or a list of 4 numbers [q1, q2, qd1, qd2]"


@dataclass(frozen=True, eq=False, kw_only=True)
class Scenario(metaclass=CheckedCall):
    """A nominal model, a plant, a controller, a reference, disturbances, sensors and the
    simulation settings. Times in s, torques in N m, angles in rad. Fields are given by name.

    Limits: at most :data:`MAX_STEPS` (1e9) integration steps, and an initial state's angles
    within +-:data:`MAX_ANGLE` (4 pi rad, two turns).

    ``model`` is the controller's nominal model (a controller given its own ``model`` keeps it);
    ``plant`` is the simulated leg, the nominal model when ``None``. They share the gravity
    convention and the actuation (``"both"`` or ``"knee"``).
    """

    model: TwoLinkLeg = field(default_factory=TwoLinkLeg)
    controller: object = None
    reference: object = field(default_factory=Sine)
    disturbances: tuple = ()
    sensors: Sensors = field(default_factory=Sensors)
    plant: TwoLinkLeg | None = None
    # the [simulation] keys: their Specs check them (messages name simulation.<key>), write them
    # (kneelab.config) and document them (kneelab.keydocs), as a component's fields
    duration: float = param(10.0, Real(positive=True, high=1e9, unit="s"),
                            "the run's length, an integer multiple of dt; at most 1e9 steps (duration / dt)")
    dt: float = param(1e-3, Real(positive=True, high=1.0, unit="s"), "the fixed RK4 step")
    control_period: float | None = param(None, Real(positive=True, optional=True, unit="s"),
                                         "the controller's sample period, an integer multiple of dt (default: dt); "
                                         "the torque is held in between")
    torque_limit: float = param(100.0, Real(positive=True, unit="N m"), "symmetric saturation of both torques")
    initial_state: object = param("on-reference", InitialState(),
                                  "angles within +-4 pi (two turns; beyond +-pi is warned about); a knee-only "
                                  "prosthesis's thigh starts on the reference")
    max_velocity: float = param(100.0, Real(positive=True, unit="rad/s"), "a run with a joint rate above this is stopped as diverged")
    seed: int = param(0, Integer(low=0, high=2**63 - 1), "from 0 to 2^63 - 1: seeds the sensor noise (kneelab.seeds); the same seed gives the same bits")
    log_every: int = param(1, Integer(low=1, high=int(MAX_STEPS)),
                           "k >= 1: keep every k-th sample in result.csv (1: every sample); the metrics still use every sample")
    name: str = "scenario"
    description: str = ""

    #: keys that are not a run's but what wraps it (kneelab.Experiment), with the fix
    moved_keys = {k: (f"{k} is not part of a Scenario (one run) but of what wraps it: write "
                      f"kneelab.Experiment(scenario, {k}=...) (docs/architecture.md)") for k in ("uncertainty", "supervisor", "faults")}

    def __post_init__(self):
        from .controllers import Controller, ZeroTorque
        from .disturbances import Disturbance
        from .references import Reference

        if not isinstance(self.model, TwoLinkLeg):
            raise ConfigError(f"model must be a TwoLinkLeg, got {type(self.model).__name__}")
        if self.plant is not None:
            if not isinstance(self.plant, TwoLinkLeg):
                raise ConfigError(f"plant must be a TwoLinkLeg or None, got {type(self.plant).__name__}")
            for what in ("gravity_convention", "actuated"):
                if getattr(self.plant, what) != getattr(self.model, what):
                    raise ConfigError(
                        f"plant.{what} = {getattr(self.plant, what)!r} differs from model.{what} = "
                        f"{getattr(self.model, what)!r}; the model and the plant share it"
                    )
        ctrl = ZeroTorque() if self.controller is None else self.controller
        if isinstance(ctrl, type):
            raise ConfigError(f"controller must be an instance, got the class {ctrl.__name__}; write {ctrl.__name__}()")
        if not isinstance(ctrl, Controller):
            raise ConfigError(
                f"controller {ctrl!r} is not a kneelab Controller: subclass kneelab.Controller and give it a "
                "numba kernel (docs/architecture.md)"
            )
        object.__setattr__(self, "_given_controller", ctrl)  # before binding: see replace()
        ctrl = ctrl.bind(self.model)
        if ctrl.model.actuated != self.model.actuated:
            raise ConfigError(
                f"the controller's own model has actuated = {ctrl.model.actuated!r} but the scenario's is "
                f"{self.model.actuated!r}"
            )
        if isinstance(self.reference, type) or not isinstance(self.reference, Reference):
            raise ConfigError(f"reference must be a kneelab Reference instance (e.g. kneelab.references.Sine()), got {self.reference!r}")
        from .controllers.phase_reference import bind_reference

        ctrl = bind_reference(ctrl, self.reference)  # reference = "phase"/"time" on a gait (docs/phase.md)
        object.__setattr__(self, "controller", ctrl)
        dists = tuple_of(self.disturbances, Disturbance, "disturbances", "disturbances=(d,)",
                         "is not a kneelab Disturbance instance (e.g. kneelab.disturbances.Constant(1.0))")
        # a load that follows the gait (gait-moment) follows a speed_profile walk's true phase
        dists = tuple(d.bind_reference(self.reference) if hasattr(d, "bind_reference") else d for d in dists)
        object.__setattr__(self, "disturbances", dists)
        if not isinstance(self.sensors, Sensors):
            raise ConfigError(f"sensors must be a kneelab.Sensors, got {type(self.sensors).__name__}")
        for comp in (ctrl, self.reference, *self.disturbances, self.sensors):
            kernel_of(type(comp))  # a component without a kernel: named now, not when the run starts
        check_fields(self, "simulation")
        if not isinstance(self.name, str):
            raise ConfigError(f"name = {self.name!r} must be a string")
        if not isinstance(self.description, str):
            raise ConfigError(f"description = {self.description!r} must be a string")
        self._check_simulation()

    def _check_simulation(self):
        """The [simulation] checks across keys (each key alone is its Spec's)."""
        steps = self.duration / self.dt
        if not steps <= MAX_STEPS:
            raise ConfigError(
                f"simulation.duration / dt = {self.duration:g} s / {self.dt:g} s = {steps:.3g} steps, more than the "
                f"{MAX_STEPS:.0e} a run may take (about {_human_time(steps / STEPS_PER_SECOND)} of computing at "
                f"{STEPS_PER_SECOND:.0e} steps/s; logging every step would need {_human_bytes(steps * 8 * LOG_ROW_DOUBLES)}); "
                "shorten the duration or use a larger dt ([simulation] log_every thins the logs, not the computing)"
            )
        cp = self.dt if self.control_period is None else self.control_period
        if cp > self.duration:
            raise ConfigError(
                f"simulation.control_period = {cp:g} s is longer than the run (duration = {self.duration:g} s): the "
                "controller would be sampled once; give a control period of at most the duration"
            )
        object.__setattr__(self, "control_period", cp)
        _ratio(
            cp,
            self.dt,
            f"simulation.control_period = {cp:g} s is not an integer multiple of the integration step "
            f"dt = {self.dt:g} s; use a multiple such as {self.dt:g} or {2 * self.dt:g}",
        )
        _ratio(
            self.duration,
            self.dt,
            f"simulation.duration = {self.duration:g} s is not an integer multiple of dt = {self.dt:g} s",
        )
        rows = self.n_steps // self.log_every + 1
        if rows > MAX_LOG_ROWS:
            raise ConfigError(
                f"simulation.duration / dt = {self.n_steps} steps would log {rows} rows, more than {MAX_LOG_ROWS}; "
                "set [simulation] log_every (e.g. log_every = 10), shorten the duration or use a larger dt"
            )
        x0 = self.initial_state
        if not isinstance(x0, str) and np.max(np.abs(x0[2:])) > self.max_velocity:
            raise ConfigError(
                f"simulation.initial_state has a velocity of {np.max(np.abs(x0[2:])):g} rad/s, above max_velocity = "
                f"{self.max_velocity:g} rad/s: the run would count as diverged at once; lower it or raise max_velocity"
            )

    def warnings(self) -> list[str]:
        """What is suspicious but possible (the CLI prints each once and records them in metrics.json)."""
        out = []
        if self.n_steps > WARN_STEPS:
            out.append(f"simulation: {self.n_steps:.3g} steps per run take about {_human_time(self.n_steps / STEPS_PER_SECOND)} "
                       f"of computing at {STEPS_PER_SECOND:.0e} steps/s and log {_human_bytes(self.memory_bytes())}")
        if not isinstance(self.initial_state, str) and np.max(np.abs(self.initial_state[:2])) > math.pi:
            out.append(f"simulation.initial_state has an angle of {np.max(np.abs(self.initial_state[:2])):g} rad, beyond +-pi "
                       "(more than half a turn from vertical): is it in degrees?")
        for comp in (self.controller, self.reference, *self.disturbances, self.sensors):
            out += comp.warnings(self)
        return out

    @property
    def true_plant(self) -> TwoLinkLeg:
        """The simulated leg: ``plant``, or the nominal ``model`` when no plant is given."""
        return self.model if self.plant is None else self.plant

    @property
    def n_steps(self) -> int:
        return _ratio(self.duration, self.dt, "duration")

    @property
    def steps_per_control(self) -> int:
        return _ratio(self.control_period, self.dt, "control_period")

    @property
    def n_log_rows(self) -> int:
        return self.n_steps // self.log_every + 1

    def memory_bytes(self) -> int:
        """What the logs of one run take in memory [bytes]."""
        return self.n_log_rows * 8 * (LOG_ROW_DOUBLES + len(self.controller.state_names))

    def x0(self) -> np.ndarray:
        """The initial state (4,); a knee-only prosthesis's thigh starts on the reference."""
        r = self.reference(0.0)
        if isinstance(self.initial_state, str):
            return np.concatenate([r.q, r.qd]).astype(float)
        x = np.array(self.initial_state, dtype=float)
        if self.model.actuated == "knee":
            x[0], x[2] = r.q[0], r.qd[0]
        return x

    def replace(self, **changes) -> "Scenario":
        """A copy with some fields changed (validated again). A controller that took the nominal
        model takes the new one when ``model`` changes; one given its own model keeps it."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        for k in unknown:
            if k in self.moved_keys:
                raise ArgumentError(self.moved_keys[k])
        if unknown:
            raise ArgumentError(f"Scenario has no field {brief(unknown[0], 40)}{closest(unknown[0], names)}; "
                                f"fields: {', '.join(sorted(names))}")
        if "model" in changes and "controller" not in changes:
            changes["controller"] = self._given_controller
        return replace(self, **changes)

"""Fault injection: ``[[fault]]`` tables corrupt what the sensors deliver, or what the controller
and its clock do, in a software-in-the-loop run (:mod:`kneelab.runtime.sil`).

    [[fault]]
    type = "spike"        # a registered fault type (below), an entry point's name or "package.module:Class"
    joint = 2             # 1 = thigh, 2 = knee/shank (the result's columns)
    time = 3.0            # [s] when it starts
    duration = 0.0        # [s] how long it lasts (0: one tick); drift and stuck last to the end when 0
    magnitude = 0.2       # rad for a spike, rad/s for a drift

What each does to the tick at sample time ``t`` with ``time <= t < time + duration`` (or the one
tick at ``time`` when ``duration = 0``):

* ``nan``: the joint's angle reads NaN.
* ``stuck``: the joint's angle repeats the value it had when the fault began (a differentiated
  velocity then reads 0; a measured one goes on).
* ``spike``: ``magnitude`` is added to the joint's angle.
* ``dropout``: the previous sample is delivered again, timestamp and all.
* ``drift``: the joint's angle drifts by ``magnitude * (t - time)`` away from its redundant
  measurement (the motor-side encoder, which the simulated leg always reads; the supervisor uses
  it only with ``[supervisor] redundant_encoder = true``, the default: without it a drift cannot
  be seen and a stuck angle is caught by ``stuck_ticks`` alone).
* ``deadline-miss``: every tick is late (the watchdog sees the period overrun).
* ``controller-error``: the controller raises.

Each fault's expected detection is the supervisor event of the same kind (a type's ``detected_as``,
its type name by default); :func:`score` measures it.

Fault types are components of the kind ``"fault"`` (:mod:`kneelab.schema`): each is a frozen
dataclass deriving from :class:`Fault` whose :func:`~kneelab.schema.param` fields are its
``[[fault]]`` keys, registered with ``@kneelab.register("fault", "name")``, and whose
:meth:`Fault.inject` changes one tick's :class:`Delivery`. The reader, the writer, the checks and
the docs' key tables come from those fields, so a user's fault (``type = "mypkg.faults:Glitch"``)
works like a built-in one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..schema import REGISTRY, REQUIRED, ArgumentError, CheckedCall, Component, Integer, Real, component_class, from_table
from ..schema import check_class, keys_markdown, param, register, spec_fields, to_table
from ..text import brief, is_number, kind_of


def _finite(v) -> bool:
    """A finite real number (an integer too large for a float is not one)."""
    try:
        return math.isfinite(v)
    except (OverflowError, TypeError):
        return False


@dataclass(frozen=True)
class Seconds(Real):
    """A time [s] from 0 on: a fault's start and its length."""

    nonnegative: bool = True
    unit: str = "s"

    def check(self, value, key):
        if isinstance(value, (bool, np.bool_)) or not is_number(value) or not _finite(value) or value < 0:
            raise ConfigError(f"{key} = {brief(value, 40)} must be a finite number of seconds >= 0")
        return float(value)


@dataclass(frozen=True)
class Joint(Integer):
    """The joint whose reading a fault corrupts: 1 = thigh, 2 = knee/shank (the result's columns)."""

    low: int = 1
    high: int = 2

    def check(self, value, key):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value not in (1, 2):
            raise ConfigError(f"{key} = {brief(value, 40)} does not exist; use 1 (thigh) or 2 (knee/shank)")
        return int(value)

    def describe(self):
        return "1 (thigh) or 2 (knee/shank)"


@dataclass
class Delivery:
    """One tick's sample as the faults change it, in their order: what the controller and the
    supervisor are given. ``q``, ``qd``, ``qa`` are lists [thigh, knee]."""

    t: float  #: the sample's time [s]
    q: list  #: the joints' angles [rad]
    qd: list  #: their velocities [rad/s]
    qa: list  #: the redundant (motor-side) encoders' angles [rad]
    last: tuple | None  #: the sample delivered the tick before, (t, q, qd); None on the first tick
    differentiated_velocity: bool  #: the sensors differentiate the angle (else they measure the velocity)
    stale: bool = False  #: deliver ``last`` again, timestamp and all (a dropout)
    late: bool = False  #: the tick overran its period (a deadline miss)
    controller_error: bool = False  #: the controller raises this tick


class _FaultCall(CheckedCall):
    """``Fault(type="spike", time=1.0)``: the base class called with a ``type`` builds that fault
    type, named as a file names it (a registered name, an entry point's name, a class path)."""

    def __call__(cls, *args, **kwargs):
        if cls is Fault:
            if args or "type" not in kwargs:
                raise ArgumentError(f"Fault() needs type by name, e.g. Fault(type=\"spike\", time=1.0); fault types: "
                                    f"{', '.join(REGISTRY['fault'])}")
            cls = component_class("fault", kwargs.pop("type"), "fault.type")
        return CheckedCall.__call__(cls, *args, **kwargs)


@dataclass(frozen=True, eq=False)
class Fault(Component, metaclass=_FaultCall):
    """A fault injected into a supervised run (``[[fault]]``): from ``time`` for ``duration``
    seconds (0: one tick, or to the end of the run for a ``persistent`` type). A fault type
    derives from this class, adds its keys with :func:`~kneelab.schema.param` and overrides
    :meth:`inject`; ``joint`` and ``magnitude`` are None and 0 for a type without them."""

    time: float = param(REQUIRED, Seconds(), "when it starts")
    duration: float = param(0.0, Seconds(), "how long it lasts (0: one tick, or to the end for stuck and drift)")

    kind = "fault"
    persistent = False  #: with duration = 0 it lasts to the end of the run (else one tick)
    detected_as = None  #: the supervisor event kind that detects it (kneelab.runtime.EVENT_KINDS); None: its type name
    joint = None  #: a type that acts on one joint's reading has it as a key
    magnitude = 0.0  #: a type with a size has it as a key

    @property
    def type(self) -> str:
        """The fault's type name (as files name it; also the supervisor event that detects it)."""
        return type(self).__dict__.get("_kneelab_written_as", self.type_name)

    @property
    def detection(self) -> str:
        """The supervisor event kind that detects this fault (:func:`score` looks for it)."""
        return self.detected_as or self.type

    def active(self, t: float, tick: float) -> bool:
        """Whether the fault acts on the tick sampled at ``t`` [s] (``tick``: the control period)."""
        if self.duration > 0:
            return self.time <= t < self.time + self.duration
        if self.persistent:
            return t >= self.time
        return self.time <= t < self.time + tick

    def inject(self, d: Delivery, memory: dict) -> None:
        """Change this tick's delivery ``d`` in place; ``memory`` is this fault's own, kept from
        tick to tick of one run (empty on its first active tick)."""
        raise ConfigError(f"{type(self).__name__} does not say what it does: a fault type overrides inject(d, memory)")

    def __post_init__(self):
        if type(self).inject is Fault.inject:
            name = type(self).__name__
            raise ConfigError(f"the fault type {name} does not say what it does; define {name}.inject(self, d, memory), "
                              "which changes the tick's Delivery d (kneelab.runtime.faults)")
        super().__post_init__()

    def to_table(self) -> dict:
        """The ``[[fault]]`` table: ``type`` and the keys of its type, defaults explicit."""
        return to_table(self)


def _magnitude(default: float, unit: str, doc: str):
    return param(default, Real(unit=unit), doc)


class _Sized:
    """The check of a fault whose ``magnitude`` is its size: 0 would do nothing."""

    def validate(self):
        if self.magnitude == 0:
            raise ConfigError(f"fault.magnitude = 0 makes a {self.type} fault do nothing; give a non-zero magnitude")


@register("fault", "nan")
@dataclass(frozen=True, eq=False)
class NanReading(Fault):
    """The joint's angle reads NaN."""

    joint: int = param(2, Joint(), "the joint whose angle it corrupts: 1 thigh, 2 knee/shank")

    def inject(self, d, memory):
        d.q[self.joint - 1] = math.nan


@register("fault", "stuck")
@dataclass(frozen=True, eq=False)
class StuckReading(Fault):
    """The joint's angle repeats the value it had when the fault began; duration = 0: to the end.

    A differentiated velocity then reads 0; a measured one goes on."""

    joint: int = param(2, Joint(), "the joint whose angle it corrupts: 1 thigh, 2 knee/shank")
    persistent = True

    def inject(self, d, memory):
        j = self.joint - 1
        if "held" not in memory:
            memory["held"] = d.q[j] if d.last is None else d.last[1][j]
        d.q[j] = memory["held"]
        if d.differentiated_velocity:
            d.qd[j] = 0.0


@register("fault", "spike")
@dataclass(frozen=True, eq=False)
class Spike(_Sized, Fault):
    """`magnitude` is added to the joint's angle."""

    joint: int = param(2, Joint(), "the joint whose angle it corrupts: 1 thigh, 2 knee/shank")
    magnitude: float = _magnitude(0.2, "rad", "added to the angle, non-zero")

    def inject(self, d, memory):
        d.q[self.joint - 1] += self.magnitude


@register("fault", "dropout")
@dataclass(frozen=True, eq=False)
class Dropout(Fault):
    """The previous sample is delivered again, timestamp and all."""

    def inject(self, d, memory):
        d.stale = d.last is not None


@register("fault", "drift")
@dataclass(frozen=True, eq=False)
class Drift(_Sized, Fault):
    """The joint's angle drifts by `magnitude * (t - time)` from its redundant one; duration = 0: to the end.

    The redundant measurement is the motor-side encoder, which the supervisor uses with
    ``[supervisor] redundant_encoder = true``."""

    joint: int = param(2, Joint(), "the joint whose angle it corrupts: 1 thigh, 2 knee/shank")
    magnitude: float = _magnitude(0.5, "rad/s", "the drift's rate, non-zero")
    persistent = True

    def inject(self, d, memory):
        d.q[self.joint - 1] += self.magnitude * (d.t - self.time)


@register("fault", "deadline-miss")
@dataclass(frozen=True, eq=False)
class DeadlineMiss(Fault):
    """Every tick is late (the watchdog sees the period overrun)."""

    def inject(self, d, memory):
        d.late = True


@register("fault", "controller-error")
@dataclass(frozen=True, eq=False)
class ControllerError(Fault):
    """The controller raises."""

    def inject(self, d, memory):
        d.controller_error = True


#: the built-in fault types, in the order of the docs (a plugin's types are in REGISTRY["fault"] too)
FAULT_TYPES = tuple(n for n, c in REGISTRY["fault"].items() if c.__module__ == __name__)


def has_key(cls, key: str) -> bool:
    """Whether the fault class ``cls`` has the ``[[fault]]`` key ``key``."""
    return any(f.name == key for f in spec_fields(cls))


def types_with(key: str) -> tuple[str, ...]:
    """The registered fault types that have ``key`` (``joint``: they act on one joint's reading;
    ``magnitude``: they have a size)."""
    return tuple(n for n, c in REGISTRY["fault"].items() if has_key(c, key))


NEEDS_JOINT = tuple(t for t in FAULT_TYPES if t in types_with("joint"))  #: the built-in types on one joint's reading
HAS_MAGNITUDE = tuple(t for t in FAULT_TYPES if t in types_with("magnitude"))  #: the built-in types with a size

#: what a key that a fault type does not have means, for the message that refuses it
_NOT_ITS_KEY = {"joint": ("is not on one joint's reading", "joint is for"), "magnitude": ("has no size", "magnitude is for")}


def faults_from_tables(tables, duration: float, where: str = "fault") -> tuple[Fault, ...]:
    """``[[fault]]`` tables -> Faults (each ``type`` resolved through the registry, as a
    component's), each checked against the run's duration [s]."""
    if isinstance(tables, dict):
        tables = [tables]
    if not isinstance(tables, list):
        raise ConfigError(f"fault must be written as [[fault]] tables, got {kind_of(tables)}")
    out = []
    for i, t in enumerate(tables):
        w = f"{where}[{i}]"
        if not isinstance(t, dict):
            raise ConfigError(f"{w} must be a table, got {kind_of(t)}")
        if "type" in t:
            cls = component_class("fault", t["type"], f"{w}.type")
            for key, (what, which) in _NOT_ITS_KEY.items():
                if key in t and not has_key(cls, key):
                    raise ConfigError(f"{w}.{key}: a {t['type']} fault {what} ({which} {', '.join(types_with(key))}); remove it")
        f = from_table("fault", t, w)
        if f.time >= duration:
            raise ConfigError(f"{w}.time = {f.time:g} s is outside the run (duration = {duration:g} s); give a time before the end")
        out.append(f)
    return tuple(out)


def keys_tables() -> str:
    """The ``[[fault]]`` types and their keys as Markdown (docs/scenario-files.md, checked by a test)."""
    out = []
    for name, cls in REGISTRY["fault"].items():
        if cls.__module__ != __name__:
            continue  # a user's fault type is documented where it is written
        out.append(f"#### `type = \"{name}\"`\n\n{(cls.__doc__ or '').strip().splitlines()[0]}\n")
        out.append(keys_markdown(cls))
        out.append("")
    return "\n".join(out)


def check_fault(fault) -> list[str]:
    """The contract every fault type meets (a class, or an instance to check with its values):
    it derives from :class:`Fault` as a frozen dataclass with every key made with
    :func:`~kneelab.schema.param` and says what it does (``inject``); it is registered; its
    defaults (with a ``time``) are valid; its ``[[fault]]`` table round-trips and an unknown key
    is refused; injected into ticks of a moving leg, with either velocity, it delivers two joints'
    samples and booleans, the same twice. Raises :class:`ConfigError` naming the first failure;
    returns the checks passed."""
    cls = fault if isinstance(fault, type) else type(fault)
    name = getattr(cls, "__name__", brief(cls, 40))
    check_class(cls, "fault")
    passed = ["it is a frozen dataclass deriving from Fault, every key made with param()"]
    if REGISTRY["fault"].get(cls.type_name) is not cls:
        raise ConfigError(f"check_fault({name}): it is not registered; decorate the class with @kneelab.register('fault', 'your-name')")
    try:
        obj = cls(time=0.01) if isinstance(fault, type) else fault
    except ConfigError as exc:
        raise ConfigError(f"check_fault({name}): its defaults are not valid ({exc}); give every key but time a default, "
                          f"or pass an instance: check_fault({name}(...))") from None
    passed.append("it is registered, says what it does, and its defaults are valid")
    table = to_table(obj)
    back = from_table("fault", table)
    if back != obj or to_table(back) != table:
        raise ConfigError(f"check_fault({name}): the TOML round-trip lost data: {table} read back as {back!r}; "
                          "give every key a Spec that writes what it reads")
    try:
        from_table("fault", {**table, "no_such_key_xyz": 1})
    except ConfigError:
        passed.append("its [[fault]] table round-trips losslessly and an unknown key is refused")
    else:
        raise ConfigError(f"check_fault({name}): an unknown key was accepted; build its fields with kneelab.schema.param")
    for diff_v in (False, True):
        runs = []
        for _ in range(2):
            inj = Injector([obj], 0.002, diff_v)
            out = []
            for k in range(25):
                t = k * 0.002
                got = inj.apply(t, [0.3 * math.sin(t), 0.5 + math.cos(3 * t)], [0.3, -3.0], [0.3 * math.sin(t), 0.5])
                ts, q, qd, qa, late, error = got
                if not (len(q) == len(qd) == len(qa) == 2 and isinstance(late, bool) and isinstance(error, bool)):
                    raise ConfigError(f"check_fault({name}): its inject left the tick's delivery malformed at t = {t:g} s "
                                      f"({brief(got, 80)}); change d.q, d.qd, d.qa element by element and set d.stale, "
                                      "d.late, d.controller_error to True or False")
                out.append(repr(got))
            runs.append(out)
        if runs[0] != runs[1]:
            raise ConfigError(f"check_fault({name}): two runs of the same ticks delivered different samples; keep what a "
                              "fault remembers in its memory dict (one per run), not on the class or the instance")
    passed.append("injected into 25 ticks with either velocity it delivers well-formed samples, the same twice")
    return passed


class Injector:
    """Applies the faults to one tick's delivery (called by the SIL loop, in order of ticks)."""

    def __init__(self, faults, tick: float, differentiated_velocity: bool):
        self.faults = tuple(faults)
        self.tick = tick
        self.diff_v = differentiated_velocity
        self._memory = [{} for _ in self.faults]  # each fault's own, kept from tick to tick
        self._last = None  # the last delivered sample (t, q, qd)

    def apply(self, t, q, qd, qa):
        """-> (t_delivered, q, qd, qa, late, controller_error); q, qd, qa are lists [thigh, knee]."""
        if not self.faults:
            return t, list(q), list(qd), list(qa), False, False
        d = Delivery(t, list(q), list(qd), list(qa), self._last, self.diff_v)
        for f, memory in zip(self.faults, self._memory):
            if f.active(t, self.tick):
                f.inject(d, memory)
        if d.stale:
            ts, q, qd = self._last
            return ts, list(q), list(qd), d.qa, d.late, d.controller_error
        self._last = (t, tuple(d.q), tuple(d.qd))
        return t, d.q, d.qd, d.qa, d.late, d.controller_error


LIMIT_KINDS = ("joint-limit", "velocity-limit")  #: events about the joints' motion, not about a fault


def score(faults, events, tick: float) -> dict:
    """``faults_injected``, ``faults_detected``, ``detection_latency_s`` (one per fault, None when
    it was not detected: the first event of the fault's kind at or after its time),
    ``false_alarms`` (events of a sensor or controller check, before the first fault began: a
    limit is the joints' motion, and a late tick is the loop's timing, counted once as
    ``missed_deadlines`` in the run's timing) and
    ``limit_events`` (joint- or velocity-limit events before the first fault: the joint really was
    beyond its range or too fast, as measured; a controller's failure, not a sensor's)."""
    lat = []
    used = set()
    for f in faults:
        hit = None
        for i, e in enumerate(events):
            if e.kind == f.detection and e.t >= f.time - 1e-12:
                hit = i
                break
        lat.append(None if hit is None else max(0.0, events[hit].t - f.time))
        if hit is not None:
            used.add(hit)
    # after an injected fault the supervisor may see its consequences (a spike's jump back, the
    # safe mode's motion): only the events before the first fault begins are alarms without cause
    first = min((f.time for f in faults), default=math.inf)
    before = [e for i, e in enumerate(events) if i not in used and e.t < first - 1e-12]
    return {
        "faults_injected": len(faults),
        "faults_detected": sum(x is not None for x in lat),
        "detection_latency_s": lat,
        "false_alarms": sum(1 for e in before if e.kind not in LIMIT_KINDS and e.kind != "deadline-miss"),
        "limit_events": sum(1 for e in before if e.kind in LIMIT_KINDS),
    }

"""Fault injection: ``[[fault]]`` tables corrupt what the sensors deliver, or what the controller
and its clock do, in a software-in-the-loop run (:mod:`kneelab.runtime.sil`).

    [[fault]]
    type = "spike"        # nan | stuck | spike | dropout | drift | deadline-miss | controller-error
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

Each fault's expected detection is the supervisor event of the same kind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ConfigError
from ..text import brief, kind_of, printable_key

FAULT_TYPES = ("nan", "stuck", "spike", "dropout", "drift", "deadline-miss", "controller-error")
FAULT_KEYS = ("type", "joint", "time", "duration", "magnitude")
NEEDS_JOINT = ("nan", "stuck", "spike", "drift")  #: the types that act on one joint's reading
HAS_MAGNITUDE = ("spike", "drift")  #: the types with a size
DEFAULT_MAGNITUDE = {"spike": 0.2, "drift": 0.5}  #: rad, rad/s


def _finite(v) -> bool:
    """A finite real number (an integer too large for a float is not one)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


@dataclass(frozen=True)
class Fault:
    type: str
    time: float  #: [s]
    joint: int = 2
    duration: float = 0.0  #: [s]
    magnitude: float | None = None  #: rad (spike) or rad/s (drift)

    def __post_init__(self):
        if not isinstance(self.type, str) or self.type not in FAULT_TYPES:
            raise ConfigError(f"fault.type = {str(self.type)[:80]!r} is unknown; use one of {', '.join(FAULT_TYPES)}")
        if isinstance(self.joint, bool) or not isinstance(self.joint, int) or self.joint not in (1, 2):
            raise ConfigError(f"fault.joint = {printable_key(self.joint)} does not exist; use 1 (thigh) or 2 (knee/shank)")
        for key in ("time", "duration"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v) or v < 0:
                raise ConfigError(f"fault.{key} = {brief(v, 40)} must be a finite number of seconds >= 0")
            object.__setattr__(self, key, float(v))
        m = self.magnitude if self.magnitude is not None else DEFAULT_MAGNITUDE.get(self.type, 0.0)
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not _finite(m):
            raise ConfigError(f"fault.magnitude = {brief(self.magnitude, 40)} must be a finite number (rad, or rad/s for a drift)")
        if self.type in ("spike", "drift") and m == 0:
            raise ConfigError(f"fault.magnitude = 0 makes a {self.type} fault do nothing; give a non-zero magnitude")
        object.__setattr__(self, "magnitude", float(m))

    def active(self, t: float, tick: float) -> bool:
        if self.duration > 0:
            return self.time <= t < self.time + self.duration
        if self.type in ("stuck", "drift"):
            return t >= self.time
        return self.time <= t < self.time + tick

    def to_table(self) -> dict:
        """The ``[[fault]]`` table: ``joint`` and ``magnitude`` only for the types that use them."""
        out = {"type": self.type}
        if self.type in NEEDS_JOINT:
            out["joint"] = self.joint
        out.update(time=self.time, duration=self.duration)
        if self.type in HAS_MAGNITUDE:
            out["magnitude"] = self.magnitude
        return out


def faults_from_tables(tables, duration: float, where: str = "fault") -> tuple[Fault, ...]:
    """``[[fault]]`` tables -> Faults, each checked against the run's duration."""
    if isinstance(tables, dict):
        tables = [tables]
    if not isinstance(tables, list):
        raise ConfigError(f"fault must be written as [[fault]] tables, got {kind_of(tables)}")
    out = []
    for i, t in enumerate(tables):
        w = f"{where}[{i}]"
        if not isinstance(t, dict):
            raise ConfigError(f"{w} must be a table, got {kind_of(t)}")
        for k in t:
            if k not in FAULT_KEYS:
                raise ConfigError(f"unknown key {w}.{printable_key(k)}; allowed keys: {', '.join(FAULT_KEYS)}")
        if "type" not in t or "time" not in t:
            raise ConfigError(f"{w} needs type and time, e.g. type = \"spike\", time = 2.0")
        ftype = t["type"]
        if isinstance(ftype, str) and ftype in FAULT_TYPES:
            if "joint" in t and ftype not in NEEDS_JOINT:
                raise ConfigError(f"{w}.joint: a {ftype} fault is not on one joint's reading (joint is for "
                                  f"{', '.join(NEEDS_JOINT)}); remove it")
            if "magnitude" in t and ftype not in HAS_MAGNITUDE:
                raise ConfigError(f"{w}.magnitude: a {ftype} fault has no size (magnitude is for {', '.join(HAS_MAGNITUDE)}); remove it")
        try:
            f = Fault(**t)
        except ConfigError as exc:
            raise ConfigError(f"{w}: {exc}") from None
        if f.time >= duration:
            raise ConfigError(f"{w}.time = {f.time:g} s is outside the run (duration = {duration:g} s); give a time before the end")
        out.append(f)
    return tuple(out)


class Injector:
    """Applies the faults to one tick's delivery (called by the SIL loop, in order of ticks)."""

    def __init__(self, faults, tick: float, differentiated_velocity: bool):
        self.faults = tuple(faults)
        self.tick = tick
        self.diff_v = differentiated_velocity
        self._stuck = {}
        self._last = None  # the last delivered sample (t, q, qd)

    def apply(self, t, q, qd, qa):
        """-> (t_delivered, q, qd, qa, late, controller_error); q, qd, qa are lists [thigh, knee]."""
        late = error = False
        q, qd, qa = list(q), list(qd), list(qa)
        stale = False
        for i, f in enumerate(self.faults):
            if not f.active(t, self.tick):
                continue
            j = f.joint - 1
            if f.type == "nan":
                q[j] = math.nan
            elif f.type == "stuck":
                if i not in self._stuck:
                    self._stuck[i] = q[j] if self._last is None else self._last[1][j]
                q[j] = self._stuck[i]
                if self.diff_v:
                    qd[j] = 0.0
            elif f.type == "spike":
                q[j] += f.magnitude
            elif f.type == "drift":
                q[j] += f.magnitude * (t - f.time)
            elif f.type == "dropout":
                stale = self._last is not None
            elif f.type == "deadline-miss":
                late = True
            elif f.type == "controller-error":
                error = True
        if stale:
            ts, q, qd = self._last
            return ts, list(q), list(qd), qa, late, error
        self._last = (t, tuple(q), tuple(qd))
        return t, q, qd, qa, late, error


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
            if e.kind == f.type and e.t >= f.time - 1e-12:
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

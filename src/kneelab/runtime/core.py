"""A controller one tick at a time, behind the supervisor: what runs in a hard loop on a device.

    ctl = kneelab.runtime.load("scenario.toml")
    ctl.reset()
    tau = ctl.step(t, q, qd)          # q, qd: (2,) [rad, rad/s]; tau: (2,) [N m], supervised

The controller is the simulator's compiled kernel, with its reference and nominal model, and its
state (an adaptive estimate, an integrator) lives in the object; ``reset()`` restores it and
clears the supervisor's latch. ``step`` also takes ``q_redundant`` (a second measurement of the
joints, NaN where absent) for the drift check. The watchdog compares the time between calls with
the control period (a tick that overruns makes the next call late): a tick that starts more than
``deadline_tolerance`` control periods after it was due is late, where it was due one period after
the call before, or, when the loop gives its schedule (``step(..., due=...)``, as ``kneelab run``
does), at its scheduled time, so that a loop that has fallen behind is late on every tick although
its calls come back to back. ``missed_deadlines`` counts those ticks (the one count ``kneelab run``
prints and writes); a clock that cannot be read (not a finite number) makes the tick late. The
clock is injected (``clock``, default ``time.monotonic``): the same object runs against a
simulated clock in tests. ``clock=None`` reads the samples' own timestamps ``t`` as the clock:
use it to replay logged data through ``step`` faster than real time, where a wall clock would
call every tick early or late at random.

Every supervisor event is kept in ``events`` (time, kind, joint, value, action).
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..text import brief
from .supervisor import ACTIONS, EVENT_KINDS, S_LATCH, Supervisor, initial_state


@dataclass(frozen=True)
class Event:
    t: float  #: [s], the sample's timestamp
    kind: str
    joint: int  #: 1 thigh, 2 knee/shank, 0 not a joint's
    value: float
    action: str

    def row(self) -> tuple:
        return (self.t, self.kind, self.joint, self.value, self.action)


#: the types of a real number that step() reads without a second look (bool is not one of them)
_REAL_TYPES = frozenset((float, int, np.float64, np.float32, np.int64, np.int32, np.int16, np.int8, np.uint64,
                         np.uint32, np.uint16, np.uint8, np.float16))


def _is_real(v) -> bool:
    return isinstance(v, (numbers.Real, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _pair(v, what):
    """(a, b) floats from ``v``: 2 real numbers (a list, a tuple or a (2,) array), finite or not
    (a non-finite reading is a sensor fault, the supervisor's); anything else is a ConfigError."""
    try:
        tv = type(v)
        if tv is np.ndarray:
            if v.shape == (2,) and v.dtype.kind in "fiu":
                return float(v[0]), float(v[1])
        elif (tv is list or tv is tuple) and len(v) == 2:
            a, b = v
            if type(a) in _REAL_TYPES and type(b) in _REAL_TYPES:
                return float(a), float(b)
        return _pair_slow(v, what)
    except OverflowError:
        raise ConfigError(f"step: {what} = {brief(v)} holds an integer too large for a float; give 2 numbers "
                          "[thigh, knee]") from None


def _pair_slow(v, what):
    if isinstance(v, (str, bytes)) or not hasattr(v, "__len__"):
        raise ConfigError(f"step: {what} = {brief(v)} must be 2 numbers [thigh, knee] (a list, a tuple or a (2,) array)")
    try:
        n = len(v)
    except TypeError:
        n = -1
    if n != 2:
        raise ConfigError(f"step: {what} = {brief(v)} has {n if n >= 0 else 'no'} values; give exactly 2 numbers "
                          "[thigh, knee]")
    if isinstance(v, np.ndarray) and v.shape != (2,):
        raise ConfigError(f"step: {what} = {brief(v)} has shape {v.shape}; give exactly 2 numbers [thigh, knee], shape (2,)")
    a, b = v[0], v[1]
    if isinstance(v, np.ndarray) and v.dtype.kind in "fiu":
        return float(a), float(b)
    if not (_is_real(a) and _is_real(b)):
        raise ConfigError(f"step: {what} = {brief(v)} must be 2 real numbers [thigh, knee], not {type(a if not _is_real(a) else b).__name__}")
    return float(a), float(b)


def _check_tolerance(v) -> float:
    if not _is_real(v) or not math.isfinite(float(v)) or float(v) < 0:
        raise ConfigError(f"deadline_tolerance = {brief(v)} must be a finite number >= 0 (the share of the control period "
                          "a tick may overrun before the watchdog calls it late; 0.5 by default)")
    return float(v)


def unpack(scenario, supervisor=None, faults=None):
    """``(Scenario, supervisor or None, faults)`` of a Scenario or of a :class:`kneelab.Experiment`
    (read by its attributes: the runtime sits below the experiment and does not import it);
    ``supervisor`` and ``faults``, when given, replace the experiment's."""
    inner = getattr(scenario, "scenario", None)
    if inner is not None:
        supervisor = scenario.supervisor if supervisor is None else supervisor
        faults = scenario.faults if faults is None else faults
        scenario = inner
    return scenario, supervisor, tuple(faults or ())


class RuntimeController:
    """See the module docstring. Built by :func:`load` or from a Scenario."""

    def __init__(self, scenario, supervisor: Supervisor | None = None, clock=time.monotonic, deadline_tolerance: float = 0.5):
        from ..scenario import Scenario
        from .tick import module_for

        scenario, supervisor, _faults = unpack(scenario, supervisor)  # an Experiment: its supervisor, unless one is given
        if not isinstance(scenario, Scenario):
            raise ConfigError(f"RuntimeController takes a kneelab Scenario or Experiment, got {type(scenario).__name__}")
        ctrl = scenario.controller
        if getattr(ctrl, "needs_plant_acceleration", False):
            raise ConfigError(
                f"controller {ctrl.type_name!r} (form = {getattr(ctrl, 'form', '?')!r}) needs the plant's actual "
                "acceleration at the same instant (the paper's per-link law is an algebraic loop that only a "
                "simulation can solve); a device cannot measure it. Use form = \"vector\", or the knee-only leg"
            )
        sup = supervisor if supervisor is not None else Supervisor()
        if not isinstance(sup, Supervisor):
            raise ConfigError(f"supervisor must be a kneelab.runtime.Supervisor, got {type(sup).__name__}")
        self.scenario = scenario
        self.supervisor = sup
        self.knee = scenario.model.actuated == "knee"
        self.period = float(scenario.control_period)
        self.limit = float(scenario.torque_limit)
        self._pc = np.ascontiguousarray(ctrl.engine_pack(self.period), dtype=float)
        self._cs0 = np.ascontiguousarray(ctrl.initial_state(), dtype=float).ravel()
        self._pr = np.ascontiguousarray(scenario.reference.pack(), dtype=float)
        self._sp = sup.pack(self._pc[:11], self.period, self.limit)
        self._mod = module_for(type(ctrl).kernel, type(scenario.reference).kernel, self.knee)
        self._tick = self._mod.tick
        self._tick_error = self._mod.tick_error
        self.clock = clock
        self.tolerance = deadline_tolerance
        self.state_names = tuple(ctrl.state_names)
        self.events: list[Event] = []
        self._out = np.zeros(4)
        self.reset()
        # compile (or load from the cache) now, not at the first tick of a device
        self._warm()

    @property
    def tolerance(self) -> float:
        """The share of the control period a tick may overrun before the watchdog calls it late."""
        return self._tolerance

    @tolerance.setter
    def tolerance(self, v) -> None:
        self._tolerance = _check_tolerance(v)
        self._late_after = self.period * (1.0 + self._tolerance)
        self._late_by = self.period * self._tolerance

    def _warm(self):
        from numba.core.errors import NumbaError

        cs, st, ev = self._cs.copy(), self._st.copy(), len(self.events)
        try:
            self._tick(self._pc, cs, self._pr, self._sp, st, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan, math.nan, self.period,
                       self.limit, 0, self._out)
        except Exception as exc:  # noqa: BLE001 - a kernel that raises on this made-up sample: a fault at a tick, not here
            if isinstance(exc, NumbaError):
                lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip() and not ln.startswith(("Failed in", "During:"))]
                first = lines[0] if lines else type(exc).__name__
                raise ConfigError(f"controller {self.scenario.controller.type_name!r}: its kernel does not compile with numba "
                                  f"({brief(first, 200)}); check it with kneelab.check_controller") from None
        self._tick_error(self._sp, st, 0.0, 0.0, 0.0, 0.0, 0.0, 0, self._out)
        del self.events[ev:]

    def reset(self) -> None:
        """The controller's initial state, the supervisor's too (the latch cleared), no events."""
        self._cs = self._cs0.copy()
        self._st = initial_state()
        self._last_call = None
        self._last_t = -math.inf
        self.events = []
        self.missed_deadlines = 0  #: ticks the watchdog called late (or a fault injection made late)

    @property
    def controller_state(self) -> np.ndarray:
        return self._cs.copy()

    @property
    def safe_mode(self) -> bool:
        """Whether a fault has latched the safe mode (until :meth:`reset`)."""
        return self._st[S_LATCH] != 0.0

    @property
    def fault(self) -> str | None:
        k = int(self._st[S_LATCH])
        return EVENT_KINDS[k] if k else None

    @property
    def last_controller_torque(self) -> np.ndarray:
        """The controller's own torque of the last tick (saturated; NaN when it did not run)."""
        return self._out[2:4].copy()

    def _time(self, t) -> float:
        if type(t) not in _REAL_TYPES and not _is_real(t):
            raise ConfigError(f"step: t = {brief(t)} must be a number of seconds (a float), not {type(t).__name__}")
        try:
            t = float(t)
        except OverflowError:
            raise ConfigError(f"step: t = {brief(t)} is too large for a float; give the sample time in seconds") from None
        if t - t != 0.0:
            raise ConfigError(f"step: t = {t!r} must be a finite number of seconds (the sample's timestamp)")
        if t < self._last_t:
            raise ConfigError(f"step: t = {t!r} s is before the previous sample's t = {self._last_t!r} s; sample times must "
                              "not go backwards (a stale sample repeats its time; reset() starts again)")
        return t

    @property
    def clock(self):
        """The watchdog's clock: a callable giving seconds, or None (the samples' timestamps)."""
        return self._clock

    @clock.setter
    def clock(self, c) -> None:
        if c is not None and not callable(c):
            raise ConfigError(f"clock = {brief(c, 40)} must be a function giving the time in seconds (such as "
                              "time.monotonic), or None to read the samples' timestamps")
        self._clock = c

    def _now(self, t):
        """The clock's reading, or ``t`` with clock=None; None if the reading is not a finite number."""
        if self._clock is None:
            return t
        try:
            now = float(self._clock())
        except (TypeError, ValueError, OverflowError):
            return None
        return now if math.isfinite(now) else None

    def _late(self, now, due) -> bool:
        """The watchdog's one rule: late when the tick starts more than ``deadline_tolerance``
        periods after it was due (``due``: the loop's schedule; default the call before plus one
        period). A clock that cannot be read (None) is late: the watchdog cannot vouch for the tick."""
        if now is None:
            return True
        if due is None:
            return self._last_call is not None and now - self._last_call > self._late_after
        return now - float(due) > self._late_by

    def step(self, t, q, qd, q_redundant=None, *, late: bool | None = None, event_time: float | None = None,
             due: float | None = None) -> np.ndarray:
        """One tick at sample time ``t`` [s]: the supervised torque (2,) [N m] (the thigh's is 0
        for a knee-only leg). ``late`` overrides the watchdog's own timing (fault injection);
        ``due`` is the clock time the tick was due by the loop's schedule (a loop that keeps one
        gives it, so that a loop falling behind is late although its calls come back to back);
        ``event_time`` is the time an event of this tick is logged at (default ``t``; a loop gives
        its tick's time, which a stale sample's timestamp is not).

        ``t`` is a finite real number that does not decrease from call to call (equal: a stale
        sample); ``q``, ``qd`` and ``q_redundant`` (None: absent) are 2 real numbers each [thigh,
        knee]. Anything else is a ConfigError naming the value. A non-finite reading is not an
        input error: it is a sensor fault, which the supervisor handles. A controller that raises
        is a fault (``controller-error``, the safe mode), never a crash."""
        # the checks, fast for the usual case (floats, lists, tuples or float arrays of 2)
        if type(t) is not float or not self._last_t <= t < math.inf:
            t = self._time(t)
        try:
            q1, q2 = q.tolist() if type(q) is np.ndarray else q
            v1, v2 = qd.tolist() if type(qd) is np.ndarray else qd
            fast = type(q1) is float and type(q2) is float and type(v1) is float and type(v2) is float
        except (TypeError, ValueError):
            fast = False
        if not fast:
            q1, q2 = _pair(q, "q")
            v1, v2 = _pair(qd, "qd")
        if q_redundant is None:
            a1 = a2 = math.nan
        else:
            a1, a2 = _pair(q_redundant, "q_redundant")
        now = self._now(t)
        if late is None:
            late = self._late(now, due)
        if late:
            self.missed_deadlines += 1
        self._last_call = now
        self._last_t = t
        out = self._out
        try:
            kind, joint, value, action = self._tick(self._pc, self._cs, self._pr, self._sp, self._st, t, q1, q2, v1, v2,
                                                    a1, a2, self.period, self.limit, 1 if late else 0, out)
        except Exception:  # noqa: BLE001 - a controller that raises is a fault, never a crash
            kind, joint, value, action = self._tick_error(self._sp, self._st, t, q1, q2, v1, v2, 1 if late else 0, out)
        if kind:
            self.events.append(Event(t if event_time is None else float(event_time), EVENT_KINDS[kind], int(joint), float(value),
                                     ACTIONS[action]))
        return np.array((out[0], out[1]))

    def step_error(self, t, q, qd, late: bool = False, due: float | None = None) -> np.ndarray:
        """A tick whose controller failed (fault injection): the supervisor alone (its inputs
        checked as :meth:`step`'s)."""
        t = self._time(t)
        q1, q2 = _pair(q, "q")
        v1, v2 = _pair(qd, "qd")
        now = self._now(t)
        late = bool(late) or (due is not None and self._late(now, due))
        if late:
            self.missed_deadlines += 1
        self._last_call = now
        self._last_t = t
        out = self._out
        kind, joint, value, action = self._tick_error(self._sp, self._st, t, q1, q2, v1, v2, 1 if late else 0, out)
        if kind:
            self.events.append(Event(t, EVENT_KINDS[kind], int(joint), float(value), ACTIONS[action]))
        return np.array((out[0], out[1]))


"""A controller one tick at a time, behind the supervisor: what runs in a hard loop on a device.

    ctl = kneelab.runtime.load("scenario.toml")
    ctl.reset()
    tau = ctl.step(t, q, qd)          # q, qd: (2,) [rad, rad/s]; tau: (2,) [N m], supervised

The controller is the simulator's compiled kernel, with its reference and nominal model, and its
state (an adaptive estimate, an integrator) lives in the object; ``reset()`` restores it and
clears the supervisor's latch. ``step`` also takes ``q_redundant`` (a second measurement of the
joints, NaN where absent) for the drift check. The watchdog compares the time between calls with
the control period (a tick that overruns makes the next call late), on an injected clock
(``clock``, default ``time.monotonic``): the same object runs against a simulated clock in tests.

Every supervisor event is kept in ``events`` (time, kind, joint, value, action).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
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


def _as_pair(v, what):
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} must be 2 numbers [thigh, knee], got {str(v)[:80]!r}") from None
    if a.shape != (2,):
        raise ConfigError(f"{what} must have shape (2,) [thigh, knee], got shape {a.shape}")
    return a


class RuntimeController:
    """See the module docstring. Built by :func:`load` or from a Scenario."""

    def __init__(self, scenario, supervisor: Supervisor | None = None, clock=time.monotonic, deadline_tolerance: float = 0.5):
        from ..scenario import Scenario
        from .tick import module_for

        if not isinstance(scenario, Scenario):
            raise ConfigError(f"RuntimeController takes a kneelab Scenario, got {type(scenario).__name__}")
        ctrl = scenario.controller
        if getattr(ctrl, "needs_plant_acceleration", False):
            raise ConfigError(
                f"controller {ctrl.type_name!r} (form = {getattr(ctrl, 'form', '?')!r}) needs the plant's actual "
                "acceleration at the same instant (the paper's per-link law is an algebraic loop that only a "
                "simulation can solve); a device cannot measure it. Use form = \"vector\", or the knee-only leg"
            )
        sup = supervisor if supervisor is not None else (getattr(scenario, "supervisor", None) or Supervisor())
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
        self.tolerance = float(deadline_tolerance)
        self.state_names = tuple(ctrl.state_names)
        self.events: list[Event] = []
        self._out = np.zeros(4)
        self.reset()
        # compile (or load from the cache) now, not at the first tick of a device
        self._warm()

    def _warm(self):
        cs, st, ev = self._cs.copy(), self._st.copy(), len(self.events)
        self._tick(self._pc, cs, self._pr, self._sp, st, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan, math.nan, self.period,
                   self.limit, 0, self._out)
        self._tick_error(self._sp, st, 0.0, 0.0, 0.0, 0.0, 0.0, 0, self._out)
        del self.events[ev:]

    def reset(self) -> None:
        """The controller's initial state, the supervisor's too (the latch cleared), no events."""
        self._cs = self._cs0.copy()
        self._st = initial_state()
        self._last_call = None
        self.events = []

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

    def step(self, t, q, qd, q_redundant=None, *, late: bool | None = None, event_time: float | None = None) -> np.ndarray:
        """One tick at sample time ``t`` [s]: the supervised torque (2,) [N m] (the thigh's is 0
        for a knee-only leg). ``late`` overrides the watchdog's own timing (fault injection);
        ``event_time`` is the time an event of this tick is logged at (default ``t``; a loop gives
        its tick's time, which a stale sample's timestamp is not)."""
        now = self.clock()
        if late is None:
            late = self._last_call is not None and now - self._last_call > self.period * (1.0 + self.tolerance)
        self._last_call = now
        try:
            q1, q2 = float(q[0]), float(q[1])
            v1, v2 = float(qd[0]), float(qd[1])
            if q_redundant is None:
                a1 = a2 = math.nan
            else:
                a1, a2 = float(q_redundant[0]), float(q_redundant[1])
            t = float(t)
        except (TypeError, ValueError, IndexError):
            raise ConfigError("step(t, q, qd): t is a number [s], q and qd two numbers each [thigh, knee]") from None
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

    def step_error(self, t, q, qd, late: bool = False) -> np.ndarray:
        """A tick whose controller failed (fault injection): the supervisor alone."""
        self._last_call = self.clock()
        out = self._out
        kind, joint, value, action = self._tick_error(self._sp, self._st, float(t), float(q[0]), float(q[1]), float(qd[0]),
                                                      float(qd[1]), 1 if late else 0, out)
        if kind:
            self.events.append(Event(float(t), EVENT_KINDS[kind], int(joint), float(value), ACTIONS[action]))
        return np.array((out[0], out[1]))


def load(path, **kw) -> RuntimeController:
    """A runtime controller from a scenario TOML file (its ``[supervisor]`` table, if any)."""
    from ..config import load_scenario

    return RuntimeController(load_scenario(path), **kw)

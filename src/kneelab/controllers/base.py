"""The controller protocol, shared helpers and the registry.

A controller is a small object with *explicit* state. The engine calls, at every control
sample ``t_k = k * control_period``::

    out = controller.step(t, x, ref, state, period)      # -> ControlOutput

with ``x = [q1, q2, qd1, qd2]`` (4,), ``ref`` a :class:`~kneelab.references.RefSample`,
``state`` the array returned by the previous call (or ``initial_state()`` at t = 0) and the
control period in s. It returns the torque command (2,) [N m], the next state and optionally
``accel_gain`` B (2, 2): then the commanded torque is ``tau + B @ qdd`` with ``qdd`` the plant's
*actual* acceleration at that instant (the algebraic loop of the paper's per-link law), which
the engine solves exactly together with the plant, saturation included. The torque is then held
(zero-order hold) until the next sample. ``step`` must not mutate ``self`` or ``state``.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..errors import ConfigError


class ControlOutput(NamedTuple):
    tau: np.ndarray  #: (2,) [N m] commanded torque (before saturation)
    state: np.ndarray  #: the controller's next state (any shape, may be empty)
    accel_gain: np.ndarray | None = None  #: (2, 2) or None; see the module docstring


@runtime_checkable
class Controller(Protocol):
    def initial_state(self) -> np.ndarray: ...

    def step(self, t: float, x: np.ndarray, ref, state: np.ndarray, period: float) -> ControlOutput: ...


def gains4(gains, name: str = "controller.gains") -> np.ndarray:
    try:
        g = np.array(gains, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {gains!r} must be 4 numbers [c1, c2, c3, c4]") from None
    if g.shape != (4,):
        raise ConfigError(f"{name} = {gains!r} must be 4 numbers [c1, c2, c3, c4] (Table II order)")
    if not np.all(np.isfinite(g)) or np.any(g <= 0):
        raise ConfigError(f"{name} = {gains!r} must all be finite and positive")
    g.setflags(write=False)
    return g


class ZeroTorque:
    """Open loop: tau = 0 (the paper's Fig. 3). Stateless."""

    name = "none"

    def initial_state(self):
        return np.zeros(0)

    def step(self, t, x, ref, state, period):
        return ControlOutput(np.zeros(2), state)

    def bind(self, plant):
        return self

    def compiled_spec(self):
        from .backstepping import compiled_spec

        return compiled_spec(kind=0, form="vector", law="lyapunov", gains=np.ones(4), gamma=np.zeros(2), model=None, state0=np.zeros(2))

    def __eq__(self, other):
        return isinstance(other, ZeroTorque)

    def __hash__(self):
        return hash(ZeroTorque)

    def __repr__(self):
        return "ZeroTorque()"

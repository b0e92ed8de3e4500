"""Scenario: everything one run needs, frozen and validated."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ._validate import scalar
from .errors import ConfigError
from .model import TwoLinkLeg
from .references import Sine


MAX_STEPS = 20_000_000  #: one run logs ~17 doubles per step: 2.7 GB at this limit


def _ratio(a: float, b: float, what: str) -> int:
    n = a / b
    k = int(round(n))
    if k < 1 or abs(n - k) > 1e-9 * max(1.0, n):
        raise ConfigError(what)
    return k


@dataclass(frozen=True, eq=False)
class Scenario:
    """A plant, a controller (with its own nominal model), a reference, disturbances and the
    simulation settings. Times in s, torques in N m, angles in rad.

    The controller's nominal model is the plant unless the controller was given one: use a
    different ``model`` on the controller to study model mismatch.
    """

    model: TwoLinkLeg = field(default_factory=TwoLinkLeg)
    controller: object = None
    reference: object = field(default_factory=Sine)
    disturbances: tuple = ()
    duration: float = 10.0  #: [s]
    dt: float = 1e-3  #: RK4 step [s]
    control_period: float | None = None  #: [s], an integer multiple of dt (None: = dt)
    torque_limit: float = 100.0  #: symmetric saturation [N m]
    initial_state: object = "on-reference"  #: or (4,) [q1, q2, qd1, qd2]
    max_velocity: float = 100.0  #: |qd| beyond this [rad/s] counts as divergence
    name: str = "scenario"

    def __post_init__(self):
        from .controllers import ZeroTorque

        if not isinstance(self.model, TwoLinkLeg):
            raise ConfigError(f"model must be a TwoLinkLeg, got {type(self.model).__name__}")
        ctrl = ZeroTorque() if self.controller is None else self.controller
        if not (hasattr(ctrl, "step") and hasattr(ctrl, "initial_state")):
            raise ConfigError(
                f"controller {ctrl!r} does not follow the Controller protocol: it needs "
                "initial_state() and step(t, x, ref, state, period)"
            )
        object.__setattr__(self, "_given_controller", ctrl)  # before binding: see replace()
        if hasattr(ctrl, "bind"):
            ctrl = ctrl.bind(self.model)
        object.__setattr__(self, "controller", ctrl)
        if not callable(self.reference):
            raise ConfigError("reference must be callable as reference(t) -> RefSample")
        object.__setattr__(self, "disturbances", tuple(self.disturbances))
        for d in self.disturbances:
            if not callable(d):
                raise ConfigError(f"disturbance {d!r} must be callable as d(t, x) -> (2,) torque")
        object.__setattr__(self, "duration", scalar(self.duration, "simulation.duration", positive=True))
        object.__setattr__(self, "dt", scalar(self.dt, "simulation.dt", positive=True))
        cp = self.dt if self.control_period is None else scalar(self.control_period, "simulation.control_period", positive=True)
        object.__setattr__(self, "control_period", cp)
        object.__setattr__(self, "torque_limit", scalar(self.torque_limit, "simulation.torque_limit", positive=True))
        object.__setattr__(self, "max_velocity", scalar(self.max_velocity, "simulation.max_velocity", positive=True))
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
        steps = int(round(self.duration / self.dt))
        if steps > MAX_STEPS:
            raise ConfigError(
                f"simulation.duration / dt = {steps} steps is more than {MAX_STEPS} (the logs would not fit in "
                "memory); shorten the duration or use a larger dt"
            )
        if isinstance(self.initial_state, str):
            if self.initial_state != "on-reference":
                raise ConfigError(
                    f"simulation.initial_state = {self.initial_state!r} is not allowed; "
                    "use 'on-reference' or [q1, q2, qd1, qd2] in rad and rad/s"
                )
        else:
            x0 = np.array(self.initial_state, dtype=float)
            if x0.shape != (4,) or not np.all(np.isfinite(x0)):
                raise ConfigError(
                    f"simulation.initial_state = {self.initial_state!r} must be 'on-reference' or 4 finite "
                    "numbers [q1, q2, qd1, qd2] (rad, rad/s)"
                )
            x0.setflags(write=False)
            object.__setattr__(self, "initial_state", x0)

    @property
    def n_steps(self) -> int:
        return _ratio(self.duration, self.dt, "duration")

    @property
    def steps_per_control(self) -> int:
        return _ratio(self.control_period, self.dt, "control_period")

    def x0(self) -> np.ndarray:
        """The initial state (4,)."""
        if isinstance(self.initial_state, str):
            r = self.reference(0.0)
            return np.concatenate([r.q, r.qd]).astype(float)
        return np.array(self.initial_state, dtype=float)

    def replace(self, **changes) -> "Scenario":
        """A copy with some fields changed (validated again). A controller that took the plant as
        its nominal model takes the new plant when ``model`` changes; one given its own model keeps it."""
        if "model" in changes and "controller" not in changes:
            changes["controller"] = self._given_controller
        return replace(self, **changes)

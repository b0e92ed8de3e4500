"""The controller contract and its base class.

A controller is a registered :class:`~kneelab.schema.Component` (a frozen dataclass whose
fields are its TOML keys) with a nominal model and one numba kernel::

    tau1, tau2, b12, b21 = kernel(p, s, t, y, r, Tc, lim)

* ``p``: the float64 vector :meth:`Controller.engine_pack` builds for a control period: the
  nominal model packed (11 floats, see :mod:`kneelab.model._kernels`; ``p[10] == 1`` for a
  knee-only prosthesis), then the fields in order (``Controller.layout()`` gives each field's
  slice), then the controller's derived constants, if it has any (``derived_names``, computed
  once per run by :meth:`Controller.derive` from the fields and the control period: a filter's
  coefficient, say, that the kernel would otherwise compute at every sample);
* ``s``: the controller's state (float64, ``len(state_names)``), which the kernel updates **in
  place** to the state for the next sample; ``t`` the sample time [s];
* ``y = (q1, q2, qd1, qd2)``: the *measured* state (what the sensors give, never the true x);
* ``r = (q1_d, q2_d, qd1_d, qd2_d, qdd1_d, qdd2_d)``: the reference sample;
* ``Tc``: the control period [s]; ``lim``: the torque limit [N m] (the command is saturated to
  it after the kernel returns);
* returns the torque command [N m] and ``b12, b21``: the commanded torque is
  ``tau + B qdd`` with ``B = [[0, b12], [b21, 0]]`` and ``qdd`` the plant's *actual* acceleration
  (the paper's per-link law). Only a simulation has that: a controller that returns a non-zero
  B must say so with :attr:`Controller.needs_plant_acceleration`.

In knee-only mode the engine applies only ``tau2``; ``tau1`` is ignored and replaced in the
result by the hip torque the wearer supplies.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..model import TwoLinkLeg
from ..schema import Component, call_kernel, register


class ControlOutput(NamedTuple):
    tau: np.ndarray  #: (2,) [N m] commanded torque (before saturation)
    state: np.ndarray  #: the controller's next state
    accel_gain: np.ndarray | None = None  #: (2, 2) or None; see the module docstring


@dataclass(frozen=True, eq=False)
class Controller(Component):
    """Base of every controller. ``model`` is the nominal model (``None``: the scenario's
    ``[model]``, filled in by :meth:`bind`); it is not a TOML key of the controller."""

    model: TwoLinkLeg | None = field(default=None, repr=False, kw_only=True)

    kind = "controller"
    plain_fields = ("model",)  #: the nominal model is the scenario's [model], not a key of [controller]

    #: Names of the constants the controller derives from its fields and the control period, once
    #: per run (:meth:`derive`); :meth:`engine_pack` appends them after the fields. None by default.
    derived_names = ()

    def __post_init__(self):
        if self.model is not None and not isinstance(self.model, TwoLinkLeg):
            raise ConfigError(f"controller.model must be a TwoLinkLeg or None, got {type(self.model).__name__}")
        super().__post_init__()

    @property
    def needs_plant_acceleration(self) -> bool:
        """True if the law needs the plant's actual acceleration (an algebraic loop that only a
        simulation can solve; a hardware runtime refuses such a controller)."""
        return False

    def bind(self, model: TwoLinkLeg):
        """This controller with ``model`` as its nominal model, unless it already has one."""
        return self if self.model is not None else self.replace(model=model)

    def pack_prefix(self):
        if self.model is None:
            raise ConfigError(f"controller {self.type_name!r} has no nominal model yet: pass model=TwoLinkLeg(...) or use it in a Scenario")
        return list(self.model.packed())

    @classmethod
    def layout(cls, prefix: int | None = None):
        from ..model._kernels import NPACK

        return super().layout(NPACK if prefix is None else prefix)

    @classmethod
    def derived_start(cls) -> int:
        """Index of the first derived constant in :meth:`engine_pack`'s vector (the end of the fields)."""
        from ..model._kernels import NPACK

        return max((s.stop for s in cls.layout().values()), default=NPACK)

    @classmethod
    def derive(cls, rows: np.ndarray, period: float) -> None:
        """Fill the derived constants (the last ``len(derived_names)`` columns) of packed vectors
        ``rows`` (n, length), in place, from their fields and the control period ``period`` [s].
        Called once per run: by :meth:`engine_pack`, and by ``simulate_batch`` for the rows of its
        parameter sweep. Nothing to derive by default."""

    def engine_pack(self, period: float) -> np.ndarray:
        """The vector the kernel reads for the control period ``period`` [s]: :meth:`pack`, then the
        derived constants (:attr:`derived_names`, :meth:`derive`). The engine, ``step`` and the
        runtime all hand the kernel this."""
        p = self.pack()
        if not self.derived_names:
            return p
        rows = np.concatenate([p, np.zeros(len(self.derived_names))])[None, :]
        type(self).derive(rows, float(period))
        return rows[0]

    def initial_state(self) -> np.ndarray:
        return np.zeros(len(self.state_names))

    def step(self, t, y, ref, state, period, torque_limit=np.inf) -> ControlOutput:
        """One sample from Python through the same kernel as the engine (``ref`` a RefSample
        or 6 numbers). Does not mutate ``state``; returns the next state."""
        try:
            s = np.array(state, dtype=float).ravel()
            r = tuple(float(v) for v in (ref if not hasattr(ref, "qdd") else (*ref.q, *ref.qd, *ref.qdd)))
            yy = tuple(float(v) for v in y)
        except (TypeError, ValueError):
            raise ConfigError("step(t, y, ref, state, period): y must be 4 numbers, ref a RefSample or 6 numbers, state numbers") from None
        if s.size != len(self.state_names) or len(r) != 6 or len(yy) != 4:
            raise ConfigError(f"step(): state must have {len(self.state_names)} values ({', '.join(self.state_names) or 'none'}), "
                              f"got {s.size}; y 4 values, got {len(yy)}; ref 6 values, got {len(r)}")
        out = call_kernel(self, self.engine_pack(period), s, float(t), yy, r, float(period), float(torque_limit))
        B = None if out[2] == 0.0 and out[3] == 0.0 else np.array([[0.0, out[2]], [out[3], 0.0]])
        return ControlOutput(np.array(out[:2]), s, B)


@njit(cache=True, error_model="numpy")
def zero_kernel(p, s, t, y, r, Tc, lim):
    return 0.0, 0.0, 0.0, 0.0


@register("controller", "none")
@dataclass(frozen=True, eq=False)
class ZeroTorque(Controller):
    """Open loop: tau = 0 (the paper's Fig. 3). Stateless."""

    kernel = zero_kernel


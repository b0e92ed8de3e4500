"""A controller fed the gait model at an estimated phase (``[controller] reference = "phase"``) or at
a fixed-period clock (``reference = "time"`` on a walk whose speed changes), instead of the
scenario's reference (docs/phase.md).

The scenario's reference is the wearer's *intent* (the engine scores the knee against it); the
controller never sees it. A wrapper controller (one class per inner controller class, made by
:func:`referenced_class`) runs, at each control sample:

* ``"phase"``: the phase EKF (:func:`kneelab.phase.phase_ekf_kernel`) on the measured thigh angle
  and velocity ``y[0], y[2]``, started at the first sample from the thigh's phase portrait
  (:meth:`kneelab.phase.PhaseEKF.start`); ``"time"``: the phase ``t / T(time_speed)``, the fixed
  cycle of a prosthesis that does not know the wearer's timing;
* the gait model at that phase ``s``, rate ``r`` and speed ``v``: ``theta(s, v)``, ``theta_s r``,
  ``theta_ss r^2``; with a knee-only prosthesis the knee's reference is relative to the measured
  thigh (``q2_d = y1 - k(s, v)``, ``k = theta1 - theta2`` the model's knee flexion; the thigh's
  own reference entries are ``y1``, ``y1_dot`` and the model's thigh acceleration), so that what is
  tracked is the knee angle; with both joints actuated the model's angles as they are;
* the inner controller's kernel with that reference.

``reference = "intent"`` is the oracle no prosthesis has: the inner controller fed the scenario's
reference itself (the wearer's true phase and speed), the bound of what a phase estimate can give
(on a fixed cycle, today's behaviour; it is what a plain controller does on any other reference).

Its state is the inner controller's, then ``phase_hat, rate_hat, speed_hat`` (the estimate
*predicted for the next control sample*, ``s + r Tc``, so that the row logged at a sample holds
the estimate of that sample's phase), then in the phase mode the EKF's flat state and a started
flag. The gait model is the speed-continuous one for a ``speed_profile`` reference, the
reference's own cycle (the two-state filter) for a fixed ``gait`` or ``csv`` cycle.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..layout import P_KNEE
from ..phase import PARAMS, STATE_SIZE, PhaseEKF, PhasePortrait, phase_ekf_kernel, phase_portrait_kernel
from ..references.gait_model import gait_model_kernel, gait_period_kernel
from ..schema import Real, from_table, to_table
from .base import Controller

REFERENCES = ("time", "phase", "intent")  #: the values of [controller] reference
MODE = {"time": 1.0, "phase": 2.0, "intent": 3.0}
#: the wrapper's floats after the inner controller's engine_pack: mode, n_inner_state, the portrait (5),
#: the start speed, the start SDs (phase, rate, speed), the time mode's speed; then the EKF's pack
BLOCK = 12
EXTRA_NAMES = ("phase_hat", "rate_hat", "speed_hat")


@dataclass(frozen=True)
class Estimator:
    """``[controller.estimator]``: the phase EKF's noises (:class:`kneelab.phase.PhaseEKF`) and its start SDs."""

    phase_noise: float = 0.03  #: [cycles/sqrt(s)]
    rate_noise: float = 0.3  #: [cycles/s/sqrt(s)]
    speed_noise: float = 0.5  #: [(m/s)/sqrt(s)]
    angle_noise: float = 1.0 * math.pi / 180.0  #: [rad]
    velocity_noise: float = 0.3  #: [rad/s]
    phase_sd: float = 0.1  #: [cycles] initial SD
    rate_sd: float = 0.2  #: [cycles/s] initial SD
    speed_sd: float = 0.3  #: [m/s] initial SD

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, Real(positive=True, high=1e3).check(getattr(self, f.name), f"controller.estimator.{f.name}"))

    @classmethod
    def from_table(cls, table, where="controller.estimator") -> "Estimator":
        if not isinstance(table, dict):
            raise ConfigError(f"[{where}] must be a table of the estimator's keys, got {type(table).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        for k in table:
            if k not in names:
                raise ConfigError(f"unknown key {where}.{k}; allowed keys: {', '.join(names)}")
        return cls(**table)

    def to_table(self) -> dict:
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}


def _make_kernel(inner, O):
    E = O + BLOCK

    @njit(error_model="numpy")
    def referenced_kernel(p, s, t, y, r, Tc, lim):
        if p[O] == 3.0:  # the oracle: the scenario's reference, the wearer's intent itself
            return inner(p, s, t, y, r, Tc, lim)
        ni = int(p[O + 1])
        if p[O] == 1.0:  # the clock: a fixed cycle at time_speed
            v = p[O + 11]
            rate = 1.0 / gait_period_kernel(p, E + PARAMS, v)[0]
            ph = t * rate
            ph = ph - math.floor(ph)
        else:
            pe = p[E:]
            n = 3 if p[E] == 3.0 else 2
            nx = 12 if n == 3 else 6
            x = s[ni + 3:ni + 3 + nx]
            if s[ni + 3 + nx] == 0.0:  # the first sample: the portrait's phase (PhaseEKF.start)
                ph = phase_portrait_kernel(p[O + 2:O + 7], y[0], y[2])
                v = p[O + 7]
                rate = 1.0 / gait_period_kernel(p, E + PARAMS, v)[0]
                for j in range(nx):
                    x[j] = 0.0
                x[0] = ph
                x[1] = rate
                if n == 3:
                    x[2] = v
                    x[3] = p[O + 8] * p[O + 8]
                    x[7] = p[O + 9] * p[O + 9]
                    x[11] = p[O + 10] * p[O + 10]
                else:
                    x[2] = p[O + 8] * p[O + 8]
                    x[5] = p[O + 9] * p[O + 9]
                s[ni + 3 + nx] = 1.0
            else:
                ph, rate, v = phase_ekf_kernel(pe, x, Tc, y[0], y[2])
        m = gait_model_kernel(p, E + PARAMS, ph, v)
        r2 = rate * rate
        a1 = m[4] * r2
        if p[P_KNEE] != 0.0:
            k = m[0] - m[1]
            kd = (m[2] - m[3]) * rate
            kdd = (m[4] - m[5]) * r2
            rr = (y[0], y[0] - k, y[2], y[2] - kd, a1, a1 - kdd)
        else:
            rr = (m[0], m[1], m[2] * rate, m[3] * rate, a1, m[5] * r2)
        s[ni] = ph  # this sample's phase, for an inner controller that switches on it (the impedance FSM)
        out = inner(p, s, t, y, rr, Tc, lim)
        nxt = ph + rate * Tc
        s[ni] = nxt - math.floor(nxt)
        s[ni + 1] = rate
        s[ni + 2] = v
        return out

    return referenced_kernel


_CLASSES: dict = {}


def referenced_class(inner_cls):
    """The wrapper class of a controller class (made once per class)."""
    cls = _CLASSES.get(inner_cls)
    if cls is not None:
        return cls
    if issubclass(inner_cls, Referenced):
        return inner_cls
    ns = {"__annotations__": {}, "__module__": __name__, "__qualname__": f"Referenced{inner_cls.__name__}"}
    cls = type(f"Referenced{inner_cls.__name__}", (Referenced, inner_cls), ns)
    cls = dataclass(frozen=True, eq=False)(cls)
    type.__setattr__(cls, "inner_class", inner_cls)
    type.__setattr__(cls, "kind", inner_cls.kind)
    type.__setattr__(cls, "type_name", inner_cls.type_name)
    O = inner_cls.derived_start() + len(inner_cls.derived_names)
    type.__setattr__(cls, "inner_length", O)
    cls.kernel = _make_kernel(inner_cls.kernel, O)
    _CLASSES[inner_cls] = cls
    return cls


@dataclass(frozen=True, eq=False)
class Referenced(Controller):
    """Base of the wrappers (module docstring); built by :func:`wrap`, bound to a scenario's reference
    by :func:`bind_reference`. ``reference`` "time" or "phase", ``time_speed`` [m/s] (time mode;
    None: the profile's mean speed), ``estimator`` (phase mode), ``gait`` the bound gait model and
    ``start_speed``, ``resolved_speed`` [m/s] (set when bound)."""

    reference: str = field(default="phase", kw_only=True)
    time_speed: float | None = field(default=None, kw_only=True)
    estimator: Estimator = field(default_factory=Estimator, kw_only=True)
    gait: object = field(default=None, kw_only=True, repr=False)
    resolved_speed: float = field(default=0.0, kw_only=True, repr=False)

    plain_fields = ("model", "reference", "time_speed", "estimator", "gait", "resolved_speed")
    inner_class = None
    inner_length = 0

    def __post_init__(self):
        if self.reference not in REFERENCES:
            raise ConfigError(f"controller.reference = {self.reference!r} is not allowed; use one of "
                              f"{', '.join(map(repr, REFERENCES))}")
        if not isinstance(self.estimator, Estimator):
            raise ConfigError("controller.estimator must be a kneelab.controllers.phase_reference.Estimator")
        if self.time_speed is not None:
            object.__setattr__(self, "time_speed", Real(positive=True, high=10.0).check(self.time_speed, "controller.time_speed"))
        super().__post_init__()

    @property
    def state_names(self):
        names = tuple(self.inner_class.state_names) if not isinstance(self.inner_class.state_names, property) else \
            tuple(self.inner().state_names)
        if self.reference != "intent":
            names += EXTRA_NAMES
        if self.reference == "phase":
            n = STATE_SIZE[self._ekf().n_states] if self.gait is not None else 12
            names += tuple(f"ekf{j}" for j in range(n)) + ("ekf_started",)
        return names

    def inner(self) -> Controller:
        """The controller this one feeds."""
        return self.inner_class(**self.values(), model=self.model)

    def initial_state(self):
        return np.concatenate([self.inner().initial_state(), np.zeros(len(self.state_names) - len(self.inner().state_names))])

    def _ekf(self) -> PhaseEKF:
        e = self.estimator
        return PhaseEKF(self.gait, e.phase_noise, e.rate_noise, e.speed_noise, e.angle_noise, e.velocity_noise)

    def engine_pack(self, period):
        if self.reference == "intent":
            base = self.inner().engine_pack(period)
            return np.concatenate([base, np.array([MODE["intent"], float(len(self.inner().state_names))] + [0.0] * (BLOCK - 2))])
        if self.gait is None:
            raise ConfigError(f"controller {self.type_name!r} with reference = {self.reference!r} is not bound to a gait reference "
                              "yet; use it in a Scenario whose reference is a gait or csv cycle")
        base = self.inner().engine_pack(period)
        if base.size != self.inner_length:
            raise ConfigError(f"controller {self.type_name!r}: its packed vector has {base.size} floats, not the "
                              f"{self.inner_length} its layout gives; reference = {self.reference!r} cannot wrap it")
        ekf = self._ekf()
        m = self.gait
        v0 = m.speed_range[0] if m.fixed else 0.5 * (m.speed_range[0] + m.speed_range[1])
        portrait = PhasePortrait.from_model(m, v0).pack()
        e = self.estimator
        block = [MODE[self.reference], float(len(self.inner().state_names)), *portrait, v0, e.phase_sd, e.rate_sd, e.speed_sd,
                 self.resolved_speed]
        return np.concatenate([base, np.array(block, dtype=np.float64), ekf.pack()])

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return (self.inner() == other.inner() and self.reference == other.reference and self.time_speed == other.time_speed
                and self.estimator == other.estimator)

    __hash__ = None

    def __reduce_ex__(self, protocol):
        return (_rebuild, (self.inner(), self.reference, self.time_speed, self.estimator, self.gait, self.resolved_speed))


def _rebuild(inner, reference, time_speed, estimator, gait, resolved_speed):
    return wrap(inner, reference, time_speed, estimator, gait, resolved_speed)


def wrap(inner: Controller, reference: str = "phase", time_speed=None, estimator: Estimator | None = None, gait=None,
         resolved_speed: float = 0.0) -> Referenced:
    """``inner`` fed the gait model at the estimated phase (``"phase"``) or the clock's (``"time"``)."""
    if isinstance(inner, Referenced):
        inner = inner.inner()
    cls = referenced_class(type(inner))
    return cls(**inner.values(), model=inner.model, reference=reference, time_speed=time_speed,
               estimator=estimator or Estimator(), gait=gait, resolved_speed=float(resolved_speed))


def bind_reference(ctrl: Controller, ref) -> Controller:
    """The controller a scenario with reference ``ref`` runs: a plain controller on a ``speed_profile``
    walk is fed the fixed-period clock at the profile's mean speed (``reference = "time"``); a wrapper
    is bound to ``ref``'s gait model; any other controller is returned as it is. A controller that
    switches on the phase (the impedance FSM's ``transitions = "phase"``) must end up fed one."""
    bound = _bind(ctrl, ref)
    if getattr(bound, "transitions", None) == "phase" and (not isinstance(bound, Referenced) or bound.reference == "intent"):
        raise ConfigError(f"controller {ctrl.type_name!r} with transitions = 'phase' switches on an estimated gait phase; "
                          "set [controller] reference = 'phase' (or use transitions = 'events')")
    return bound


def _bind(ctrl: Controller, ref) -> Controller:
    from ..references.gait import CsvCycle, Gait
    from ..references.gait_model import GaitModel, fit_gait_model

    profile = isinstance(ref, Gait) and ref.speed_profile is not None
    if not isinstance(ctrl, Referenced):
        return wrap(ctrl, "time").replace(gait=fit_gait_model(), resolved_speed=ref.mean_speed()) if profile else ctrl
    if ctrl.reference == "intent":
        return ctrl
    if ctrl.reference == "time":
        if not profile:
            if ctrl.time_speed is not None:
                raise ConfigError("controller.time_speed applies to a gait reference with a speed_profile; remove it")
            return ctrl.inner()
        v = ref.mean_speed() if ctrl.time_speed is None else fit_gait_model().speed(ctrl.time_speed)
        return ctrl.replace(gait=fit_gait_model(), resolved_speed=v)
    if profile:
        return ctrl.replace(gait=fit_gait_model())
    if isinstance(ref, (Gait, CsvCycle)):
        return ctrl.replace(gait=GaitModel.from_cycle(ref.cycle(), ref.period, ref.harmonics))
    raise ConfigError(f"controller.reference = 'phase' needs a reference of type 'gait' or 'csv' (a gait cycle to estimate "
                      f"the phase of), not {ref.type_name!r}; use reference = 'time'")


KEYS = ("reference", "time_speed", "estimator")  #: the [controller] keys this module reads


def controller_from_table(table, where: str = "controller") -> Controller:
    """A ``[controller]`` table with the optional ``reference``, ``time_speed`` and ``estimator`` keys."""
    if not isinstance(table, dict):
        return from_table("controller", table, where)
    rest = {k: v for k, v in table.items() if k not in KEYS}
    inner = from_table("controller", rest, where)
    mode = table.get("reference", "time")
    if not isinstance(mode, str) or mode not in REFERENCES:
        raise ConfigError(f"{where}.reference = {mode!r} is not allowed; use one of {', '.join(map(repr, REFERENCES))}")
    if mode != "phase" and "estimator" in table:
        raise ConfigError(f"[{where}.estimator] applies with reference = 'phase'; remove it or set {where}.reference = 'phase'")
    if mode != "time" and "time_speed" in table:
        raise ConfigError(f"{where}.time_speed applies with reference = 'time'; remove it")
    est = Estimator.from_table(table["estimator"], f"{where}.estimator") if "estimator" in table else None
    if mode == "time" and "time_speed" not in table:
        return inner
    return wrap(inner, mode, table.get("time_speed"), est)


def controller_table(ctrl: Controller) -> dict:
    """The ``[controller]`` table of a controller (every default explicit)."""
    if not isinstance(ctrl, Referenced):
        return to_table(ctrl)
    out = to_table(ctrl.inner())
    out["reference"] = ctrl.reference
    if ctrl.reference == "time":
        out["time_speed"] = float(ctrl.resolved_speed if ctrl.time_speed is None else ctrl.time_speed)
    elif ctrl.reference == "phase":
        out["estimator"] = ctrl.estimator.to_table()
    return out


__all__ = ["Estimator", "REFERENCES", "Referenced", "bind_reference", "controller_from_table", "controller_table",
           "referenced_class", "wrap"]

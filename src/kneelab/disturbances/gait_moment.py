"""The stance-phase load that the ground reaction puts on a prosthetic knee, from gait data.

``type = "gait-moment"``: during stance (0 % .. the dataset's foot-off, 59 % at Schwartz's free
speed) the knee must supply the data's internal knee moment ``m(percent)`` [N m/kg, flexor
positive] times ``body_mass``; outside stance the load is zero. A knee-flexing moment is a
*negative* generalised torque on the shank angle theta2 (knee flexion = theta1 - theta2), so the
load is ``F2 = -body_mass * m(percent)`` (and ``F1 = 0``), entering ``M qdd + C qd + G + F = tau``
so that a controller holding the knee still supplies ``tau2 = F2``: the data's moment.

What it approximates: the moment of the ground reaction force about the knee, which dominates
the internal knee moment in stance. What it leaves out: the ground reaction on the thigh (the
wearer's hip takes it; F1 = 0), the shank and foot's own inertia and weight already inside the
data's moment (small in stance, and simulated again by the model), any dependence on the actual
knee angle (the load is a function of the gait phase only: a knee that buckles is not loaded
more), and the fact that Schwartz's subjects are children (moments are per kilogram). The phase
is the disturbance's own clock, ``percent = 100 (t mod period) / period``, t = 0 at heel strike:
give it the reference's period (the default is the dataset's, as for ``type = "gait"``).

The body mass (``body_mass`` absent): the moments are per kilogram of the *wearer*, so the load must
be scaled by a body that fits the simulated leg, not by an adult's 70 kg on the paper's child-sized
segments. It is derived from the thigh with Winter's segment mass fraction (thigh 0.100 of body
mass; Winter, *Biomechanics and Motor Control of Human Movement*, table 4.1)::

    body_mass = m1 / THIGH_MASS_FRACTION = m1 / 0.100

from the simulated leg's thigh (the scenario's ``[plant]``, else its ``[model]``). The thigh, not
the shank: on a prosthetic leg the shank is the device (its mass is a design choice, and
``kneelab compare`` draws it +-20 %), the thigh is the wearer's. The paper's Table I leg
(m1 = 5.28 kg) gives 52.8 kg; its shank would give 2.23 / 0.0465 = 48.0 kg (shank alone) or
2.23 / 0.061 = 36.6 kg (shank and foot). A scenario file binds the disturbance to its leg when it
is read (:func:`kneelab.config.scenario_from_dict` calls :meth:`GaitMoment.for_leg`); in Python,
``GaitMoment().for_leg(leg)`` does the same, and an unbound ``GaitMoment()`` uses the default
leg's thigh (:meth:`kneelab.LegParams.paper`, 52.8 kg; :meth:`GaitMoment.warnings` says so when the
scenario's thigh differs). A given ``body_mass`` is always used as given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..references.walk import profile_state
from ..schema import Choice, Real, param, register
from . import Disturbance


@njit(cache=True, error_model="numpy")
def gait_moment_kernel(p, t, x):
    # p = period, body_mass, stance percent, n, percent (n), moment (n) [N m/kg, flexor positive];
    # on a speed_profile walk p[0] = -1 and the walk's packed profile follows (its true phase)
    if p[0] < 0.0:
        st = profile_state(p, 4 + 2 * int(p[3]), t)
        pct = 100.0 * (st[0] - math.floor(st[0]))
    else:
        T = p[0]
        pct = 100.0 * (t - T * math.floor(t / T)) / T
    if pct >= p[2]:
        return 0.0, 0.0
    n = int(p[3])
    i = 4
    j = 4 + n
    k = 0
    while k < n - 2 and p[i + k + 1] <= pct:
        k += 1
    a = (pct - p[i + k]) / (p[i + k + 1] - p[i + k])
    m = p[j + k] + a * (p[j + k + 1] - p[j + k])
    return 0.0, -p[1] * m


THIGH_MASS_FRACTION = 0.100  #: thigh mass / body mass (Winter's segment table) [-]


def body_mass_of(params) -> float:
    """The wearer's body mass [kg] implied by a leg's thigh: ``params.m1 / THIGH_MASS_FRACTION``."""
    return float(params.m1) / THIGH_MASS_FRACTION


@register("disturbance", "gait-moment")
@dataclass(frozen=True, eq=False)
class GaitMoment(Disturbance):
    """The stance-phase knee load from gait data's knee moment (see the module docstring)."""

    body_mass: float | None = param(None, Real(unit="kg", positive=True, high=500.0, optional=True),
                                    "the wearer's body mass (default: the leg's thigh mass m1 / 0.100, Winter's fraction)")
    dataset: str = param("schwartz2008", Choice(options=("schwartz2008", "gaitanalysistoolkit")), "the gait data")
    speed: str = param("free", Choice(options=("very-slow", "slow", "free", "fast", "very-fast")), "speed class of schwartz2008")
    period: float | None = param(None, Real(unit="s", low=0.2, high=60.0, optional=True), "stride time (default: the dataset's, as for type = 'gait')")

    #: on a walk whose speed changes, the reference's packed profile (set by the Scenario,
    #: :meth:`bind_reference`): the load then follows the wearer's true phase, not its own clock
    walk: object = field(default=None, kw_only=True, repr=False)

    plain_fields = ("walk",)
    kernel = gait_moment_kernel

    def bind_reference(self, reference):
        """This load for a scenario whose reference is ``reference``: on a ``speed_profile`` walk, in
        step with the wearer's true phase (stance from heel strike to the dataset's foot-off, its
        moment curve that of ``speed``'s class); else on its own clock of ``period``."""
        walk = reference.pack() if getattr(reference, "speed_profile", None) is not None else None
        if walk is None and self.walk is None:
            return self
        if walk is not None and self.walk is walk:
            return self
        return self.replace(walk=walk)

    def validate(self):
        from ..references.gait import dataset_cycle

        if self.dataset != "schwartz2008" and self.speed != "free":
            raise ConfigError(f"disturbance.speed = {self.speed!r} applies to dataset 'schwartz2008' only; remove it")
        c = dataset_cycle(self.dataset, self.speed)
        if c.knee_moment is None:
            raise ConfigError(f"disturbance.dataset = {self.dataset!r} has no knee moment")
        if self.period is None:
            object.__setattr__(self, "period", float(c.stride_time))

    def for_leg(self, leg) -> "GaitMoment":
        """This load with ``body_mass`` derived from the leg ``leg`` (a TwoLinkLeg or LegParams) when
        it is absent (:func:`body_mass_of`); itself when ``body_mass`` is given."""
        if self.body_mass is not None:
            return self
        return self.replace(body_mass=body_mass_of(getattr(leg, "params", leg)))

    def mass(self) -> float:
        """The body mass [kg] the load is scaled by: ``body_mass``, or the default leg's (unbound)."""
        if self.body_mass is not None:
            return float(self.body_mass)
        from ..model import LegParams

        return body_mass_of(LegParams.paper())

    def _table(self):
        from ..references.gait import dataset_metadata, dataset_cycle

        c = dataset_cycle(self.dataset, self.speed)
        key = f"schwartz2008_{self.speed}" if self.dataset == "schwartz2008" else "gaitanalysistoolkit_trial"
        stance = float(np.mean(dataset_metadata()["files"][key]["stance_percent"]))  # GaitAnalysisToolKit: per stride
        pct = np.append(c.percent, 100.0)  # close the cycle
        m = np.append(c.knee_moment, c.knee_moment[0])
        return stance, pct, m

    def pack(self):
        stance, pct, m = self._table()
        if self.walk is not None:
            return np.concatenate([[-1.0, self.mass(), stance, float(len(pct))], pct, m, self.walk]).astype(np.float64)
        return np.concatenate([[self.period, self.mass(), stance, float(len(pct))], pct, m]).astype(np.float64)

    def warnings(self, scenario):
        if self.body_mass is None:
            derived = body_mass_of(scenario.true_plant.params)
            if derived != self.mass():
                return [f"disturbance gait-moment has no body_mass and is not bound to this leg: it loads the default leg's "
                        f"{self.mass():g} kg, while this leg's thigh implies {derived:g} kg; use GaitMoment().for_leg(leg) "
                        "or give body_mass"]
        if self.walk is not None:
            return []
        T = getattr(scenario.reference, "cycle_period", None)
        if T is None:
            return ["disturbance gait-moment is a stance load on a gait cycle, but the reference is not a gait cycle"]
        if abs(T - self.period) > 1e-9 * T:
            return [f"disturbance gait-moment's period {self.period:g} s differs from the reference's {T:g} s: "
                    "the load drifts against the gait"]
        return []

"""Finite-state impedance control of a powered knee, the controller real powered knees run:
``type = "impedance-fsm"``. It does not track a trajectory: in each of four gait phases the knee
is a spring and a damper about an equilibrium angle, and measured gait events switch the phase.

The law (knee flexion ``phi = theta1 - theta2``, flexion positive; ``y`` the measured state)::

    phi = y[0] - y[1],   phi_dot = y[2] - y[3]
    tau_knee = K[k] (theta_eq[k] - phi) - B[k] phi_dot          (flexing torque positive)
    tau2 = -tau_knee,   tau1 = 0

``tau2`` is the generalised torque on the shank angle theta2 (``M qdd + C qd + G + F = tau``), and
a torque that flexes the knee drives theta2 backwards, so it is *negative*: tau2 = -tau_knee.
``k`` is the phase: 0 early stance, 1 late stance, 2 early swing, 3 late swing.

Default parameters: the Open Source Leg's walking example
------------------------------------------------------------
Knee impedance of the OSL library's FSM walking example, ``examples/fsm_walking_python_controller.py``
in github.com/neurobionics/opensourceleg (read at commit f4aa150a5f17, Feb 2026; the values are
the same in ``examples/fsm_walking_compiled_controller.py`` there, except where noted), and the same
numbers in MyoSuite's OSL controller, ``myosuite/envs/myo/assets/leg/myoosl_control.py``
(``MyoOSLController.initDefaults``) in github.com/MyoHub/myosuite (file last changed at commit
65f93fc9cf6b, read at 8928f49f79b4, Apr 2026). (In the OSL's current Python example the lines
that send the phase's impedance to the actuators are commented out; the compiled example sends
them.)

=============  ==============  ================  ===========
phase          K [N m/rad]     B [N m s/rad]     theta_eq
=============  ==============  ================  ===========
early stance   99.372          3.180             5 deg
late stance    99.372          1.272             8 deg
early swing    39.749 (1)      0.063             60 deg
late swing     15.899          3.816 (2)         5 deg
=============  ==============  ================  ===========

(1) 39.746 in the compiled example. (2) 3.186 in the compiled example; the Python example and
MyoSuite give 3.816, used here.

Units and actuator side: the gains are *joint (output) side*. The library's
``DephyActuator.set_output_impedance(k, b)`` takes N m/rad and N m s/rad at the joint and divides
by the gear ratio squared itself (``K_motor = K_joint / gear_ratio**2``; the OSL's knee gear ratio
is 9 * 83/18 = 41.5); the compiled example converts them with ``units.Stiffness.N_m_per_rad`` and
``units.Damping.N_m_per_rad_per_s``; MyoSuite computes ``T = K (theta - angle) - B vel`` with the
angles in rad and clips it to its knee's 142.272 N m. The equilibrium angles are given in degrees
(both OSL examples; MyoSuite writes ``np.deg2rad(5)`` etc.) and are converted once here. History:
the example of October 2023 (commit 54442e84818b, ``fsm_walking_compiled_controller.py``) converted
the same numbers with ``units.stiffness.N_m_per_deg``, whose factor in that version's
``tools/units.py`` was 0.01745 (pi/180, the inverse of N m/deg -> N m/rad), so the same printed
numbers meant 1.73 N m/rad there; every current source uses N m/rad, and only that is
physically plausible (99 N m/rad is 1.7 N m/deg; 99 N m/deg would command 500 N m at 5 deg of
error). The gains were tuned roughly on an adult wearing the OSL ("roughly tuned for a moderately
paced walking gait", ``docs/examples/fsm_walking_controller.md``), with its actuator's reflected
inertia and friction, not on kneelab's shank (the paper's Table I: M22 = 0.113 kg m^2): on it the
early-swing spring (39.7 N m/rad, 0.063 N m s/rad) is a 3 Hz oscillator with a damping ratio of 0.015.

Published transitions (OSL: Python example; MyoSuite checks each phase's thresholds with OR, the
OSL with the connectives below):

1. early -> late stance: load ``Fz > 0.25 BW`` AND ankle angle ``> 6 deg`` (dorsiflexion);
2. late stance -> early swing: load ``Fz < 0.15 BW``;
3. early -> late swing: knee angle ``> 50 deg`` AND knee velocity ``< 3 deg/s`` (MyoSuite:
   ``np.deg2rad(3)`` rad/s and OR; the OSL's compiled example: 3 deg/s; its Python example compares
   the bare 3 with a velocity in rad/s, i.e. 3 rad/s, which we read as the same 3 deg/s);
4. late swing -> early stance: load ``Fz > 0.4 BW`` OR knee angle ``< 30 deg``.

The compiled OSL example also holds each phase for at least ``min_time_in_state = 0.20`` s; the
Python example and MyoSuite have no such hold.

What kneelab can measure, and the stand-ins
-------------------------------------------
The kernel sees only ``y = (theta1, theta2, theta1_dot, theta2_dot)`` (measured) and the reference
sample ``r``; kneelab has no load cell and no ankle. It never reads ``r`` (impedance control does
not track; using the reference's knee would make it a tracking controller in disguise).
Transitions 3 and 4's knee conditions are the published ones. For the load, a prosthesis can
measure the **thigh's angular velocity** ``y[2]`` (an IMU on the socket, or the hip encoder of
this model), and during walking it is a consistent sign of the load on the leg: in stance the
loaded leg is a strut the body vaults over, so the thigh rotates backwards (extends) at 0.5-2.3
rad/s from 7 % to 50 % of the cycle at Schwartz's free speed; it turns at maximal extension (52 %)
and flexes fast as the leg unloads in pre-swing and leaves the ground (toe-off at 59 %). Hence:

* "loaded" (``Fz > 0.25 BW`` or ``> 0.4 BW``) -> ``theta1_dot < -loaded_thigh_rate``
  (default 0.5 rad/s, reached 7 % after heel strike);
* "unloaded" (``Fz < 0.15 BW``) -> ``theta1_dot > unloaded_thigh_rate`` (default 1.0 rad/s,
  reached at 55 %, between the thigh's turn (52 %) and toe-off (59 %), where the OSL's load falls
  through 15 % of body weight);
* the ankle's dorsiflexion with the foot flat is the shank's forward lean over the foot: the
  shank's angle from the vertical, ``theta2 < -midstance_shank_angle`` (6 deg, the published
  ankle threshold; the shank is measured, ``y[1]``).

So the transitions are (each needs ``min_time_in_phase`` s in the current phase first):

1. early -> late stance: ``theta2 < -midstance_shank_angle`` AND ``theta1_dot < -loaded_thigh_rate``;
2. late stance -> early swing: ``theta1_dot > unloaded_thigh_rate``;
3. early -> late swing: ``phi > swing_knee_angle`` AND ``phi_dot < swing_knee_rate``;
4. late swing -> early stance: ``phi < stance_knee_angle`` OR ``theta1_dot < -loaded_thigh_rate``.

``min_time_in_phase`` defaults to 0.05 s, not the compiled example's 0.20 s (set for an adult's
stride): the paper's leg walks at 0.67-1.51 s strides (docs/gait.md), and a 0.20 s hold sets the
timing itself instead of the gait events (at free speed it holds early swing to 77 % where the
published condition is met at 71 %; at very-fast speed it delays early stance to 38 % of the
cycle). 0.05 s only debounces: no two transitions within 50 ms, e.g. on noisy velocities; at free
speed with ideal sensors 0 and 0.05 s give the same run.

What the stand-ins leave out: a real load. The thigh's velocity says "loaded" only while the
wearer walks forward: standing, shuffling, walking backwards, stairs, sitting down or a stumble
(a load with no thigh motion) are not detected, and stance is not entered if the knee never
extends below ``stance_knee_angle`` and the thigh never extends. The rate thresholds are fixed
while the thigh's rates scale with walking speed: measured with the defaults (knee-only, ideal
sensors) early swing begins at 64, 57, 55, 53 and 52 % of the cycle at Schwartz's very-slow to
very-fast speeds (their toe-off: 68, 62, 59, 58, 56 %). Heel strike itself is not seen (the
thigh's velocity is ~0 there); the published knee condition (``phi < 30 deg``) enters early stance
before it, in terminal swing (91-99 % at the three slower speeds), as on the OSL; at fast and
very-fast speed the knee is still above 30 deg at heel strike and the "loaded" stand-in enters
early stance at 6 % of the cycle. And kneelab has no ground reaction yet (unless a stance-load disturbance is added), so the
stance impedance holds a hanging shank.

Transitions on the estimated phase (``transitions = "phase"``)
---------------------------------------------------------------
The event stand-ins above fire late or early as the walking speed changes (the percentages
above). With ``transitions = "phase"`` and ``[controller] reference = "phase"`` (docs/phase.md)
the FSM switches on the gait phase that the phase EKF estimates from the measured thigh: phase
``k`` begins when the estimate enters ``[phase_boundaries[k], phase_boundaries[k+1])`` (cyclic),
by default heel strike (0) and the phases at which the event transitions fire at Schwartz's free
speed with the defaults (0.30, 0.55, 0.71; :data:`PHASE_BOUNDARIES`). As with events, a
transition needs ``min_time_in_phase`` in the current phase, goes one phase forward at a time
(an estimate that jumps two phases ahead takes two samples) and the impedance law is unchanged.
With ``reference = "time"`` on a walk whose speed changes, the phase is the fixed-period clock's.
The wrapper (:mod:`kneelab.controllers.phase_reference`) puts the sample's phase estimate in the
state entry after this controller's own two; a Scenario refuses ``transitions = "phase"`` without
it.

``actuated = "both"``: the controller drives only the knee and returns ``tau1 = 0`` (the hip is
the wearer's; ``warnings()`` says so). The tests and the intended use are knee-only.

State: ``phase`` (0, 1, 2, 3 as above; 0 at t = 0, heel strike of a gait reference) and
``phase_start`` [s], the time the current phase was entered. At most one transition per sample.
A sample first takes its transition, then computes tau in the new phase, so the logged ``phase``
column (``Result.controller_state``: the state *in force* at the row, the one the sample started
from, as for every controller) is one control sample behind the phase that produced that row's
tau at a transition: the phase of row k's tau is row k+1's ``phase`` (the next control sample's
row when the control period is longer than dt), as for BSMC's ``Fhat`` columns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..schema import Choice, Real, Vector, param, register
from .base import Controller

DEG = math.pi / 180.0
PHASES = ("early stance", "late stance", "early swing", "late swing")
_PHASE_NAMES = ", ".join(PHASES)

TRANSITIONS = ("events", "phase")  #: the values of ``transitions``
#: The phase (fraction of the gait cycle) at which each phase begins with ``transitions = "phase"``:
#: heel strike, then where the event transitions fire at Schwartz's free speed (knee-only, ideal
#: sensors, the defaults), rounded to 0.01 (tests/test_impedance_fsm.py measures them again).
PHASE_BOUNDARIES = (0.0, 0.30, 0.55, 0.71)

#: The published knee impedance (module docstring), SI: N m/rad, N m s/rad, rad.
OSL_STIFFNESS = (99.372, 99.372, 39.749, 15.899)
OSL_DAMPING = (3.180, 1.272, 0.063, 3.816)
OSL_EQUILIBRIUM = (5.0 * DEG, 8.0 * DEG, 60.0 * DEG, 5.0 * DEG)


@register("controller", "impedance-fsm")
@dataclass(frozen=True, eq=False)
class ImpedanceFSM(Controller):
    """Four-phase impedance control of the knee, tau_knee = K (theta_eq - phi) - B phi_dot; knee only (tau1 = 0).

    The phase switches on measured gait events; see the module docstring."""

    stiffness: np.ndarray = param(OSL_STIFFNESS, Vector(n=4, broadcast=False, nonnegative=True, unit="N m/rad", names=_PHASE_NAMES),
                                  "knee stiffness K per phase (OSL walking example)")
    damping: np.ndarray = param(OSL_DAMPING, Vector(n=4, broadcast=False, nonnegative=True, unit="N m s/rad", names=_PHASE_NAMES),
                                "knee damping B per phase (OSL walking example)")
    equilibrium: np.ndarray = param(OSL_EQUILIBRIUM, Vector(n=4, broadcast=False, unit="rad", names=_PHASE_NAMES),
                                    "knee equilibrium angle theta_eq per phase, flexion positive (OSL: 5, 8, 60, 5 deg)")
    loaded_thigh_rate: float = param(0.5, Real(unit="rad/s", positive=True),
                                     "load stand-in: the leg counts as loaded while the thigh extends faster than this (theta1_dot < -value)")
    unloaded_thigh_rate: float = param(1.0, Real(unit="rad/s", positive=True),
                                       "load stand-in: late stance -> early swing once the thigh flexes faster than this (theta1_dot > value)")
    midstance_shank_angle: float = param(
        6.0 * DEG, Real(unit="rad", nonnegative=True),
        "early -> late stance once the shank leans forward over the foot by this (theta2 < -value; OSL: ankle > 6 deg) and the leg is loaded")
    swing_knee_angle: float = param(50.0 * DEG, Real(unit="rad"),
                                    "early -> late swing once the knee is flexed beyond this (OSL: 50 deg) and its rate is below swing_knee_rate")
    swing_knee_rate: float = param(3.0 * DEG, Real(unit="rad/s"),
                                   "early -> late swing once the knee's flexion rate is below this (OSL: 3 deg/s) and it is beyond swing_knee_angle")
    stance_knee_angle: float = param(30.0 * DEG, Real(unit="rad"),
                                     "late swing -> early stance once the knee extends below this (OSL: 30 deg), or the leg is loaded")
    min_time_in_phase: float = param(0.05, Real(unit="s", nonnegative=True, high=10.0),
                                     "no transition before this long in the current phase (OSL compiled example: 0.2 s at an adult's stride)")
    transitions: str = param("events", Choice(options=TRANSITIONS),
                             '"events" (the measured gait events above) or "phase" (the estimated gait phase crosses phase_boundaries; '
                             'needs [controller] reference = "phase")')
    phase_boundaries: np.ndarray = param(
        PHASE_BOUNDARIES, Vector(n=4, broadcast=False, nonnegative=True, high=0.99, increasing=True, unit="cycle", names=_PHASE_NAMES),
        'with transitions = "phase": the gait phase (fraction of the cycle from heel strike) at which each phase begins; '
        'late swing lasts to the next cycle\'s early-stance boundary')

    state_names = ("phase", "phase_start")

    def warnings(self, scenario):
        out = []
        if scenario.model.actuated != "knee":
            out.append("controller impedance-fsm drives only the knee: with actuated = 'both' it gives the thigh tau1 = 0")
        if getattr(scenario.reference, "cycle_period", None) is None and getattr(scenario.reference, "speed_profile", None) is None:
            out.append("controller impedance-fsm switches on gait events, but the reference is not a gait cycle: its phases may never advance")
        return out


_L = ImpedanceFSM.layout()
_K, _B, _EQ = _L["stiffness"].start, _L["damping"].start, _L["equilibrium"].start
_LOAD, _UNLOAD, _SHANK = _L["loaded_thigh_rate"].start, _L["unloaded_thigh_rate"].start, _L["midstance_shank_angle"].start
_SWA, _SWR, _STA, _TMIN = (_L[k].start for k in ("swing_knee_angle", "swing_knee_rate", "stance_knee_angle", "min_time_in_phase"))
_MODE, _BND = _L["transitions"].start, _L["phase_boundaries"].start


@njit(cache=True, error_model="numpy", inline="always")
def next_phase(p, k, knee, knee_rate, shank, thigh_rate):
    """The phase after phase ``k`` given the measured knee angle and rate, shank angle and thigh
    rate (``k`` itself if no transition fires)."""
    loaded = thigh_rate < -p[_LOAD]
    # every phase's condition, then the current phase's, with no branch on the measured signals
    # (one thread: 1.10 -> 1.06x of the C twin in benchmarks/bench_engine.py's run); the phases
    # advance in a cycle, 0 -> 1 -> 2 -> 3 -> 0
    go0 = (shank < -p[_SHANK]) & loaded
    go1 = thigh_rate > p[_UNLOAD]
    go2 = (knee > p[_SWA]) & (knee_rate < p[_SWR])
    go3 = (knee < p[_STA]) | loaded
    go = go0 if k == 0 else (go1 if k == 1 else (go2 if k == 2 else go3))
    return (k + 1) % 4 if go else k


@njit(cache=True, error_model="numpy", inline="always")
def phase_of(p, ph):
    """The phase (0-3) whose interval of ``phase_boundaries`` holds the gait phase ``ph`` in [0, 1)."""
    b0 = p[_BND]
    x = (ph - b0) - math.floor(ph - b0)
    k = 0
    for j in range(1, 4):
        bj = (p[_BND + j] - b0) - math.floor(p[_BND + j] - b0)
        if x >= bj:
            k = j
    return k


@njit(cache=True, error_model="numpy")
def impedance_fsm_kernel(p, s, t, y, r, Tc, lim):
    k = min(max(int(s[0]), 0), 3)
    knee = y[0] - y[1]
    knee_rate = y[2] - y[3]
    if t - s[1] >= p[_TMIN]:
        if p[_MODE] == 0.0:
            n = next_phase(p, k, knee, knee_rate, y[1], y[2])
        elif s.size > 2:  # the estimated phase, which the phase-reference wrapper puts after this state (module doc)
            n = k if phase_of(p, s[2]) == k else (k + 1) % 4
        else:  # not wrapped (only a direct step() can do this; a Scenario refuses it): no phase, no transition
            n = k
        if n != k:
            k = n
            s[1] = t
    s[0] = float(k)
    tau_knee = p[_K + k] * (p[_EQ + k] - knee) - p[_B + k] * knee_rate
    return 0.0, -tau_knee, 0.0, 0.0


ImpedanceFSM.kernel = impedance_fsm_kernel

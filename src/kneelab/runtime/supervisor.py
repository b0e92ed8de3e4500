"""The safety supervisor: between every controller and every actuator, one compiled kernel.

Every tick it takes the sample (its timestamp ``t``, the measured ``q``, ``qd`` and, where a
second sensor measures the same joint, ``q_redundant``), the controller's torque and the
watchdog's verdict, and returns the torque that may leave: within the torque and slew limits,
or the safe mode's. Checks, in this order (the first that fires is the tick's event):

1. ``nan``: a non-finite reading.
2. ``dropout``: the timestamp does not advance. The first stale sample is *held* (the last
   command is repeated, the controller's output on stale data is not used); ``stale_ticks`` in a
   row are a fault.
3. ``spike``: a jump of a reading beyond what the joint's maximum acceleration allows in one
   tick, ``|dq - qd dt| > a_max dt^2 / 2 + spike_margin_rad`` (``qd`` the larger of this and the
   last tick's measured velocity).
4. ``stuck``: a reading that repeats bit for bit for ``stuck_ticks`` ticks while the nominal
   model, driven by the commanded torque from the velocity the joint had when it froze, says it
   must have moved more than ``stuck_motion_rad``. (In knee-only mode the thigh is the wearer's:
   its model is constant velocity.)
5. ``drift``: two measurements of one joint more than ``drift_rad`` apart; ``stuck`` when the
   reading that disagrees has not changed since the last tick (its twin says it must move). Only
   with ``redundant_encoder = true`` (the default) and a finite ``q_redundant``: without a second
   encoder a stuck reading is caught by check 4 alone, after ``stuck_ticks`` ticks and
   ``stuck_motion_rad`` of predicted motion, and a drift is not caught.
6. ``controller-error``: the controller raised, or returned a non-finite torque (the tick passes
   NaN or +-inf on as NaN, never clipped into a valid-looking +-torque limit).
7. ``deadline-miss``: the watchdog reports a late tick (logged); ``deadline_misses`` in a row
   are a fault.
8. ``joint-limit``: the knee's flexion ``q1 - q2`` outside ``knee_limits_rad`` (and, with both
   joints driven, the thigh ``q1`` outside ``thigh_limits_rad``); ``velocity-limit``: the knee's
   flexion rate or the thigh's velocity beyond ``max_velocity_rad_s``.

A fault latches the **safe mode** until a reset (each later kind of fault is then logged once,
with the action "logged"): passive damping ``tau_knee = -B2 (qd2 - qd1)`` (and ``tau1 = -B1 qd1``
with both joints driven), within the torque limit. The rates it damps are the joints' measured
velocities, except for a joint whose own reading faulted (a ``nan``, ``spike``, ``stuck`` or
``drift`` event on that joint, from then until the reset): its rate is its redundant encoder's,
the backward difference of ``q_redundant``, when that is present and finite and the fault is not
a drift (two readings that disagree: neither is known good); otherwise its rate is unknown. An
unknown (or non-finite) knee rate gives zero knee torque: the only command that does not depend
on the faulted reading and cannot push the knee (``-B2 (0 - qd1)`` would drive it along with the
thigh). An unknown thigh rate gives ``tau1 = 0`` and, in knee-only mode, ``tau_knee = -B2 qd2``
(the shank's own rate), zero with both joints driven. A knee that damps rather than holds lets
the wearer sit down instead of buckling or locking. Outside the safe mode the torque is
slew-limited (``max_torque_slew_Nm_s`` times the control period per tick, from the last command).

**The output guarantee.** Every torque that leaves is finite and within the tighter of
``max_torque_Nm`` and the scenario's ``torque_limit`` (packed with the settings, see
:meth:`Supervisor.pack`), per joint, in every mode: the last operation on it maps NaN to 0 and
clips. Zero damping gives zero torque whatever the velocity (``-0 * inf`` would be NaN).
``tests/test_supervisor_props.py`` checks it with hypothesis over overflowing and non-finite
readings and torques, zero and extreme settings and torque limits;
``benchmarks/bench_supervisor_props.py`` runs 10,000 sequences or more.

Joints are numbered as the result's columns: 1 = thigh, 2 = knee/shank.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..model._kernels import NPACK, accel, accel_knee
from ..schema import Component, Flag, Integer, Real, Vector, param
from ..layout import P_KNEE

EVENT_KINDS = ("none", "nan", "dropout", "spike", "stuck", "drift", "controller-error", "deadline-miss", "joint-limit",
               "velocity-limit")
ACTIONS = ("none", "safe-mode", "held", "logged")
NAN, DROPOUT, SPIKE, STUCK, DRIFT, CTRL_ERR, DEADLINE, JLIMIT, VLIMIT = range(1, 10)
SAFE, HELD, LOGGED = 1, 2, 3

# packed parameters (after the nominal model, p[0:NPACK])
_P = NPACK
P_KLO, P_KHI, P_TLO, P_THI, P_V1, P_V2, P_T1, P_T2, P_S1, P_S2, P_B1, P_B2 = range(_P, _P + 12)
P_AMAX, P_SPIKE, P_STUCKN, P_STUCKM, P_STALEN, P_DRIFT, P_MISSN, P_DT, P_RED = range(_P + 12, _P + 21)
NSP = _P + 21

# state
S_LATCH, S_INIT, S_T, S_Q1, S_Q2, S_V1, S_V2, S_O1, S_O2 = range(9)
S_N1, S_N2, S_PV1, S_PV2, S_D1, S_D2, S_STALE, S_MISS, S_SEEN = range(9, 18)
# the redundant encoders: last angles, their rates (backward difference), the joints whose own
# reading faulted (bits: 1 thigh, 2 knee) and those whose redundant reading is not trusted (a drift)
S_QA1, S_QA2, S_RV1, S_RV2, S_FAULTED, S_DISTRUST = range(18, 24)
NSS = 24


@njit(cache=True, error_model="numpy", inline="always")
def _clip(x, lim):
    if x > lim:
        return lim
    if x < -lim:
        return -lim
    return x


@njit(cache=True, error_model="numpy", inline="always")
def _bounded(x, lim):
    """The last operation on every torque that leaves: NaN -> 0, then within +-lim, and finite
    even if ``lim`` is not (a packed vector written by hand)."""
    if x != x:
        return 0.0
    if x > lim:
        x = lim
    elif x < -lim:
        x = -lim
    if x - x != 0.0:  # +-inf (lim infinite)
        return 0.0
    return x


@njit(cache=True, error_model="numpy", inline="always")
def _damp(b, v, lim):
    """``-b v`` within +-lim; 0 for b = 0 whatever v is (``-0 * inf`` is NaN, not 0)."""
    if b == 0.0:
        return 0.0
    return _clip(-b * v, lim)


@njit(cache=True, error_model="numpy", inline="always")
def _safe(sp, st, v1, v2, knee):
    """The safe mode's damping from the joints' rates: a joint whose own reading faulted uses its
    redundant encoder's rate if that is healthy (present, finite, not a drift's twin), else its
    rate is unknown (NaN): the knee then gets zero torque, not a command from the thigh alone."""
    faulted = int(st[S_FAULTED])
    if faulted != 0:
        distrust = int(st[S_DISTRUST])
        if faulted & 1:
            v1 = math.nan if distrust & 1 else st[S_RV1]
        if faulted & 2:
            v2 = math.nan if distrust & 2 else st[S_RV2]
    o1 = 0.0
    o2 = 0.0
    if not knee and math.isfinite(v1):
        o1 = _damp(sp[P_B1], v1, sp[P_T1])
    if math.isfinite(v1) and math.isfinite(v2):
        o2 = _damp(sp[P_B2], v2 - v1, sp[P_T2])
    elif math.isfinite(v2) and knee:
        o2 = _damp(sp[P_B2], v2, sp[P_T2])
    return o1, o2


@njit(cache=True, error_model="numpy")
def check_sample(sp, st, t, q1, q2, v1, v2, qa1, qa2):
    """Checks 1-5 on the sample, before the controller sees it: (kind, joint, value, action);
    kind 0 = the sample may be used. A first stale sample returns action HELD."""
    knee = sp[P_KNEE] != 0.0
    init = st[S_INIT] != 0.0
    dts = t - st[S_T]
    if sp[P_RED] == 0.0:  # redundant_encoder = false: no second reading, whatever is passed
        qa1 = math.nan
        qa2 = math.nan
    # the redundant encoders' rates, by backward difference over the samples that advance (NaN
    # where a reading is absent): the safe mode's healthy reading for a joint whose own one failed
    if not init:
        st[S_QA1] = qa1
        st[S_QA2] = qa2
        st[S_RV1] = math.nan
        st[S_RV2] = math.nan
    elif dts > 0.0:
        st[S_RV1] = (qa1 - st[S_QA1]) / dts
        st[S_RV2] = (qa2 - st[S_QA2]) / dts
        st[S_QA1] = qa1
        st[S_QA2] = qa2
    # 1. non-finite readings
    if not (math.isfinite(q1) and math.isfinite(v1)):
        return NAN, 1, q1 if not math.isfinite(q1) else v1, 0
    if not (math.isfinite(q2) and math.isfinite(v2)):
        return NAN, 2, q2 if not math.isfinite(q2) else v2, 0
    if not math.isfinite(t):
        return DROPOUT, 0, t, 0
    if not init:
        return 0, 0, 0.0, 0
    # 2. a stale sample
    if not dts > 0.0:
        st[S_STALE] += 1.0
        if st[S_STALE] >= sp[P_STALEN]:
            return DROPOUT, 0, t, 0
        return DROPOUT, 0, t, HELD
    st[S_STALE] = 0.0
    # 3. spikes
    a = 0.5 * sp[P_AMAX] * dts * dts + sp[P_SPIKE]
    for j in range(2):
        q = q1 if j == 0 else q2
        v = v1 if j == 0 else v2
        dq = q - st[S_Q1 + j]
        vv = max(abs(v), abs(st[S_V1 + j]))
        if abs(dq) - vv * dts > a:
            return SPIKE, j + 1, dq, 0
    # 4. a stuck reading
    for j in range(2):
        q = q1 if j == 0 else q2
        if q == st[S_Q1 + j]:
            st[S_N1 + j] += 1.0
            if j == 0 and knee:
                acc = 0.0  # the wearer's thigh: constant velocity
            elif knee:
                acc = accel_knee(sp, q1, q2, v1, st[S_PV2], st[S_O2], (v1 - st[S_V1]) / dts)
            else:
                a1, a2 = accel(sp, q1, q2, st[S_PV1], st[S_PV2], st[S_O1], st[S_O2])
                acc = a1 if j == 0 else a2
            st[S_PV1 + j] += acc * dts
            st[S_D1 + j] += abs(st[S_PV1 + j]) * dts
            if st[S_N1 + j] >= sp[P_STUCKN] and st[S_D1 + j] > sp[P_STUCKM]:
                return STUCK, j + 1, q, 0
        else:
            st[S_N1 + j] = 0.0
            st[S_D1 + j] = 0.0
            st[S_PV1 + j] = v1 if j == 0 else v2
    # 5. redundant sensors: a frozen reading that its twin contradicts is stuck, a moving one drifts
    for j in range(2):
        q = q1 if j == 0 else q2
        qa = qa1 if j == 0 else qa2
        if math.isfinite(qa) and abs(q - qa) > sp[P_DRIFT]:
            if st[S_N1 + j] >= 1.0:
                return STUCK, j + 1, q, 0
            return DRIFT, j + 1, q - qa, 0
    return 0, 0, 0.0, 0


@njit(cache=True, error_model="numpy")
def finish(sp, st, t, q1, q2, v1, v2, tau1, tau2, ctrl_ok, late, kind, joint, value, action):
    """Checks 6-8 and the command: (out1, out2, kind, joint, value, action). ``kind``... are
    :func:`check_sample`'s verdict; ``st`` is updated."""
    knee = sp[P_KNEE] != 0.0
    if kind != 0 and action == HELD:  # a first stale sample: repeat the last command
        if st[S_LATCH] != 0.0:
            o1, o2 = _safe(sp, st, st[S_V1], st[S_V2], knee)
            return _bounded(o1, sp[P_T1]), _bounded(o2, sp[P_T2]), 0, 0, 0.0, 0
        return _bounded(st[S_O1], sp[P_T1]), _bounded(st[S_O2], sp[P_T2]), kind, joint, value, action
    logged = False
    if kind == 0 and st[S_LATCH] == 0.0:
        # 6. the controller
        if ctrl_ok == 0:
            kind, joint, value = CTRL_ERR, 0, 0.0
        elif not math.isfinite(tau2) or (not knee and not math.isfinite(tau1)):
            bad2 = not math.isfinite(tau2)
            kind, joint, value = CTRL_ERR, 2 if bad2 else 1, tau2 if bad2 else tau1
    if kind == 0:
        # 7. the watchdog
        if late != 0:
            st[S_MISS] += 1.0
            if st[S_MISS] >= sp[P_MISSN]:
                kind, joint, value = DEADLINE, 0, st[S_MISS]
            else:
                logged = True
        else:
            st[S_MISS] = 0.0
    if kind == 0:
        # 8. joint and velocity limits
        phi = q1 - q2
        if phi < sp[P_KLO] or phi > sp[P_KHI]:
            kind, joint, value = JLIMIT, 2, phi
        elif not knee and (q1 < sp[P_TLO] or q1 > sp[P_THI]):
            kind, joint, value = JLIMIT, 1, q1
        elif abs(v1 - v2) > sp[P_V2]:
            kind, joint, value = VLIMIT, 2, v1 - v2
        elif not knee and abs(v1) > sp[P_V1]:
            kind, joint, value = VLIMIT, 1, v1
    action = 0
    if joint != 0 and (kind == NAN or kind == SPIKE or kind == STUCK or kind == DRIFT):
        # that joint's reading is not used again until a reset; after a drift neither is its twin
        bit = 1 << (int(joint) - 1)
        st[S_FAULTED] = float(int(st[S_FAULTED]) | bit)
        if kind == DRIFT:
            st[S_DISTRUST] = float(int(st[S_DISTRUST]) | bit)
    if kind != 0:
        if st[S_LATCH] == 0.0:
            st[S_LATCH] = float(kind)
            action = SAFE
        else:  # already in the safe mode: logged once per kind, no new action
            seen = int(st[S_SEEN])
            if (seen >> kind) & 1 or kind == int(st[S_LATCH]):
                kind = 0
                joint = 0
                value = 0.0
            else:
                st[S_SEEN] = float(seen | (1 << kind))
                action = LOGGED
    if st[S_LATCH] != 0.0:
        o1, o2 = _safe(sp, st, v1, v2, knee)
    else:
        step1 = sp[P_S1] * sp[P_DT]
        step2 = sp[P_S2] * sp[P_DT]
        o1 = 0.0 if knee else _clip(min(max(tau1, st[S_O1] - step1), st[S_O1] + step1), sp[P_T1])
        o2 = _clip(min(max(tau2, st[S_O2] - step2), st[S_O2] + step2), sp[P_T2])
    # the output guarantee, whatever came before: finite and within the tighter torque limit
    o1 = 0.0 if knee else _bounded(o1, sp[P_T1])
    o2 = _bounded(o2, sp[P_T2])
    st[S_INIT] = 1.0
    if math.isfinite(t):
        st[S_T] = t
    if math.isfinite(q1) and math.isfinite(q2) and math.isfinite(v1) and math.isfinite(v2):
        st[S_Q1] = q1
        st[S_Q2] = q2
        st[S_V1] = v1
        st[S_V2] = v2
    st[S_O1] = o1
    st[S_O2] = o2
    if kind == 0 and logged:
        return o1, o2, DEADLINE, 0, st[S_MISS], LOGGED
    return o1, o2, kind, joint, value, action


@njit(cache=True, error_model="numpy")
def supervise(sp, st, t, q1, q2, v1, v2, qa1, qa2, tau1, tau2, ctrl_ok, late):
    """One tick with the controller's torque already known (tests, and controllers run outside
    kneelab): :func:`check_sample` then :func:`finish`."""
    kind, joint, value, action = check_sample(sp, st, t, q1, q2, v1, v2, qa1, qa2)
    return finish(sp, st, t, q1, q2, v1, v2, tau1, tau2, ctrl_ok, late, kind, joint, value, action)


@dataclass(frozen=True, eq=False)
class Supervisor(Component):
    """The supervisor's limits and thresholds, SI units in the key names (``[supervisor]``)."""

    knee_limits_rad: np.ndarray = param((-0.0873, 2.0944), Vector(broadcast=False, names="low, high", increasing=True),
                                        "the knee's flexion range q1 - q2 [rad] (default -5 to 120 deg)")
    thigh_limits_rad: np.ndarray = param((-1.0, 2.0), Vector(broadcast=False, names="low, high", increasing=True),
                                         "the thigh's range q1 [rad], with both joints driven")
    max_velocity_rad_s: np.ndarray = param((15.0, 15.0), Vector(positive=True, names="thigh, knee"),
                                           "thigh velocity and knee flexion rate limits [rad/s]")
    max_torque_Nm: np.ndarray = param(100.0, Vector(positive=True, names="thigh, knee"), "torque limits [N m]")
    max_torque_slew_Nm_s: np.ndarray = param(5.0e4, Vector(positive=True, names="thigh, knee"),
                                             "torque slew limits [N m/s] (x the control period per tick)")
    safe_damping_Nm_s_rad: np.ndarray = param(4.0, Vector(nonnegative=True, names="thigh, knee"),
                                              "the safe mode's damping B [N m s/rad]")
    max_acceleration_rad_s2: float = param(1000.0, Real(positive=True), "the largest joint acceleration, for the spike check [rad/s^2]")
    spike_margin_rad: float = param(0.02, Real(nonnegative=True), "sensor noise allowance of the spike check [rad]")
    stuck_ticks: int = param(10, Integer(low=2, high=100_000), "ticks a frozen reading takes to be a stuck encoder")
    stuck_motion_rad: float = param(0.005, Real(positive=True), "motion the model must predict over them [rad]")
    stale_ticks: int = param(2, Integer(low=1, high=100_000), "stale samples in a row that are a dropout fault")
    drift_rad: float = param(0.02, Real(positive=True), "largest difference between two sensors of one joint [rad]")
    deadline_misses: int = param(3, Integer(low=1, high=100_000), "missed deadlines in a row that are a fault")
    redundant_encoder: bool = param(True, Flag(), "each joint has a second angle sensor (motor-side encoder), "
                                    "read as q_redundant (the simulated leg has one); false: q_redundant is ignored")

    kind = "supervisor"
    type_name = "supervisor"

    def pack(self, model_p: np.ndarray, control_period: float, torque_limit: float = math.inf) -> np.ndarray:
        """The kernel's parameter vector: the nominal model, then the limits (layout above).
        ``torque_limit`` [N m] is the scenario's saturation (``[simulation] torque_limit``): the
        kernel's torque limit per joint is the tighter of it and ``max_torque_Nm``, in every mode."""
        lim = float(torque_limit)
        if not lim > 0.0:
            raise ConfigError(f"torque_limit = {torque_limit!r} must be a number > 0 [N m] (inf: no limit beyond max_torque_Nm)")
        sp = np.zeros(NSP)
        sp[:NPACK] = model_p
        sp[P_KLO:P_KHI + 1] = self.knee_limits_rad
        sp[P_TLO:P_THI + 1] = self.thigh_limits_rad
        sp[P_V1:P_V2 + 1] = self.max_velocity_rad_s
        sp[P_T1:P_T2 + 1] = np.minimum(self.max_torque_Nm, lim)
        sp[P_S1:P_S2 + 1] = self.max_torque_slew_Nm_s
        sp[P_B1:P_B2 + 1] = self.safe_damping_Nm_s_rad
        sp[P_AMAX] = self.max_acceleration_rad_s2
        sp[P_SPIKE] = self.spike_margin_rad
        sp[P_STUCKN] = self.stuck_ticks
        sp[P_STUCKM] = self.stuck_motion_rad
        sp[P_STALEN] = self.stale_ticks
        sp[P_DRIFT] = self.drift_rad
        sp[P_MISSN] = self.deadline_misses
        sp[P_DT] = control_period
        sp[P_RED] = 1.0 if self.redundant_encoder else 0.0
        return sp


def initial_state() -> np.ndarray:
    return np.zeros(NSS)


def keys_table() -> str:
    """The ``[supervisor]`` keys as a Markdown table (docs/hardware.md, checked by a test)."""
    from ..schema import keys_markdown

    return keys_markdown(Supervisor) + "\n"

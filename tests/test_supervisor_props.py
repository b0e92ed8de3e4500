"""The supervisor's output guarantee, by property: whatever the readings (overflowing, non-finite,
huge velocities), whatever the controller returns (non-finite, huge, an exception) and whatever the
settings (zero damping, tiny and huge limits, the scenario's torque limit), every torque that leaves
the supervisor -- the kernel's ``supervise`` and ``RuntimeController.step`` alike -- is finite and
within the tighter of ``[simulation] torque_limit`` and ``max_torque_Nm``, per joint, in every mode
(normal, held, safe), with no tolerance.

A few hundred sequences run here; ``python benchmarks/bench_supervisor_props.py`` runs the same
properties as a campaign (10,000 sequences or more) and prints how many ran.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numba import njit

import kneelab
from kneelab.controllers import Controller
from kneelab.model import LegParams
from kneelab.model._kernels import pack
from kneelab.runtime import RuntimeController, Supervisor
from kneelab.runtime.supervisor import S_LATCH, initial_state, supervise
from kneelab.schema import Real, param

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "examples" / "scenarios"
CI_EXAMPLES = 150  #: per property (two properties: a few hundred sequences in all)

#: what a campaign counts: sequences run, ticks checked, and ticks per mode
COUNT = {"sequences": 0, "ticks": 0, "normal": 0, "safe": 0, "step-sequences": 0}

MODEL_P = {True: pack(LegParams.paper(), "down", "knee"), False: pack(LegParams.paper(), "down", "both")}
WILD = (0.0, -0.0, 5e-324, 1e-300, -1e-300, 1e308, -1e308, 1.7976931348623157e308, -1.7976931348623157e308,
        math.inf, -math.inf, math.nan)


# ----------------------------------------------------------------------------------- strategies
pos = st.one_of(st.sampled_from([1e-300, 1e-9, 1e-3, 1.0, 100.0, 1e9, 1e300]), st.floats(1e-300, 1e300))
nonneg = st.one_of(st.just(0.0), pos)


def pair(s):
    return st.one_of(s, st.lists(s, min_size=2, max_size=2))


@st.composite
def supervisors(draw):
    """Random settings, each key left at its default or drawn, extremes included."""
    keys = {
        "max_torque_Nm": pair(pos), "max_torque_slew_Nm_s": pair(pos),
        "max_velocity_rad_s": pair(pos), "max_acceleration_rad_s2": pos, "spike_margin_rad": nonneg,
        "stuck_ticks": st.integers(2, 100_000), "stuck_motion_rad": pos, "stale_ticks": st.integers(1, 100_000),
        "drift_rad": pos, "deadline_misses": st.integers(1, 100_000),
    }
    kw = {"safe_damping_Nm_s_rad": draw(st.one_of(st.just(4.0), st.just(0.0), pair(nonneg)))}
    for k, s in keys.items():
        if draw(st.booleans()):
            kw[k] = draw(s)
    which = draw(st.sampled_from(["default", "wide", "any"]))
    if which == "wide":  # around every plausible motion, up to the extremes
        kw["knee_limits_rad"] = [draw(st.floats(-1e300, -3.0)), draw(st.floats(3.0, 1e300))]
    elif which == "any":
        lo = draw(st.floats(-1e300, 1e300))
        hi = draw(st.floats(-1e300, 1e300).filter(lambda h: h > lo))
        kw["knee_limits_rad"] = [lo, hi]
    return Supervisor(**kw)


@st.composite
def sequences(draw, n_max=30):
    """(knee, period, torque_limit, supervisor, ticks): each tick (dt, q1, q2, v1, v2, qa1, qa2,
    tau1, tau2, ok, late). Readings follow a smooth motion inside the knee's range (so that the
    normal mode runs), or one at huge velocities, and are replaced by wild values at a drawn rate
    (none, some, all)."""
    knee = draw(st.booleans())
    period = draw(st.sampled_from([1e-4, 0.002, 0.01]))
    limit = draw(st.one_of(pos, st.just(math.inf)))
    sup = draw(supervisors())
    rate = draw(st.sampled_from([0.0, 0.0, 0.02, 0.2, 1.0]))
    th = draw(st.floats(-0.5, 0.5))
    q0 = (th, th - draw(st.floats(0.1, 1.5)))  # the knee's flexion q1 - q2 inside its default range
    huge = st.sampled_from([1e308, -1e308, 1.7976931348623157e308, -1.7976931348623157e308])
    speed = st.floats(-2, 2)
    if draw(st.integers(0, 3)) == 0:  # huge velocities, whose differences overflow
        speed = st.one_of(huge, huge, st.floats(-1.7976931348623157e308, 1.7976931348623157e308))
    v = draw(st.tuples(speed, speed))
    anyf = st.floats(allow_nan=True, allow_infinity=True)
    wild = st.one_of(st.sampled_from(WILD), anyf, st.floats(-1e9, 1e9))
    ticks = []
    t = 0.0
    for _ in range(draw(st.integers(1, n_max))):
        dt = draw(st.sampled_from([period] * 6 + [0.0, 2 * period]))
        t += dt
        base = [q0[0] + v[0] * t, q0[1] + v[1] * t, v[0], v[1], q0[0] + v[0] * t, q0[1] + v[1] * t,
                draw(st.floats(-200, 200)), draw(st.floats(-200, 200))]
        row = [draw(wild) if rate and draw(st.floats(0, 1)) < rate else b for b in base]
        ok = rate == 0.0 or draw(st.floats(0, 1)) > rate
        late = draw(st.floats(0, 1)) < 0.1
        ticks.append((dt, *row, ok, late))
    return knee, period, limit, sup, ticks


def _bound(sup, limit):
    return np.minimum(np.asarray(sup.max_torque_Nm, dtype=float), limit)


def _check(o1, o2, knee, bound):
    assert math.isfinite(o1) and math.isfinite(o2), (o1, o2)
    assert abs(o1) <= bound[0] and abs(o2) <= bound[1], (o1, o2, bound)  # no tolerance
    if knee:
        assert o1 == 0.0


# ------------------------------------------------------------------------- the kernel: supervise
def check_supervise(case):
    knee, period, limit, sup, ticks = case
    sp = sup.pack(MODEL_P[knee], period, limit)
    s = initial_state()
    bound = _bound(sup, limit)
    t = 0.0
    for dt, q1, q2, v1, v2, qa1, qa2, tau1, tau2, ok, late in ticks:
        t += dt
        o1, o2, kind, joint, value, action = supervise(sp, s, t, q1, q2, v1, v2, qa1, qa2, tau1, tau2, int(ok), int(late))
        _check(o1, o2, knee, bound)
        COUNT["ticks"] += 1
        COUNT["safe" if s[S_LATCH] else "normal"] += 1
    COUNT["sequences"] += 1


# ---------------------------------------------------------------- the runtime: RuntimeController.step
@dataclass(frozen=True, eq=False)
class Chaos(Controller):
    """A controller whose torque is whatever its inputs make of it: huge, inf, NaN, or an
    exception (a division by zero, or a raise)."""

    scale: float = param(1.0, Real(), "gain on the measured velocity")
    kind = "controller"
    type_name = "chaos"


SCALE = Chaos.layout()["scale"].start


@njit
def chaos_kernel(p, s, t, y, r, Tc, lim):
    if y[0] > 1e300:
        raise ValueError("chaos")
    return p[SCALE] * y[2] + y[1] / y[0], p[SCALE] * y[3] - y[0] / y[1], 0.0, 0.0


Chaos.kernel = chaos_kernel

_BASE = {}


def _scenario(knee):
    if knee not in _BASE:
        name = "walk-knee-free" if knee else "paper-abc-vector"
        _BASE[knee] = kneelab.load_scenario(SCEN / f"{name}.toml").replace(duration=1.0)
    return _BASE[knee]


def check_step(case, scale, redundant):
    knee, _period, limit, sup, ticks = case
    if not math.isfinite(limit):
        limit = 1e300  # a scenario's torque_limit is a finite number
    sc = _scenario(knee).replace(torque_limit=limit, controller=Chaos(scale=scale))
    now = [0.0]
    ctl = RuntimeController(sc, supervisor=sup, clock=lambda: now[0])
    bound = _bound(sup, limit)
    t = 0.0
    for dt, q1, q2, v1, v2, qa1, qa2, _tau1, _tau2, _ok, late in ticks:
        t += dt
        now[0] = t if not late else now[0] + 10 * sc.control_period
        tau = ctl.step(t, [q1, q2], [v1, v2], [qa1, qa2] if redundant else None)
        _check(float(tau[0]), float(tau[1]), knee, bound)
        COUNT["ticks"] += 1
        COUNT["safe" if ctl.safe_mode else "normal"] += 1
    COUNT["step-sequences"] += 1
    COUNT["sequences"] += 1


def supervise_property(n):
    @settings(max_examples=n, deadline=None, suppress_health_check=list(HealthCheck))
    @given(sequences())
    def prop(case):
        check_supervise(case)

    return prop


def step_property(n):
    @settings(max_examples=n, deadline=None, suppress_health_check=list(HealthCheck))
    @given(sequences(), st.sampled_from([0.0, 1.0, -1e300, 1e300]), st.booleans())
    def prop(case, scale, redundant):
        check_step(case, scale, redundant)

    return prop


test_no_torque_beyond_the_tighter_limit_or_non_finite_leaves_supervise = supervise_property(CI_EXAMPLES)
test_no_torque_beyond_the_tighter_limit_or_non_finite_leaves_step = step_property(CI_EXAMPLES)


# ------------------------------------------------------------------------- the cases
def test_zero_damping_and_an_overflowing_velocity_give_zero_not_nan():
    ctl = RuntimeController(_scenario(True), supervisor=Supervisor(safe_damping_Nm_s_rad=0.0))
    tau = ctl.step(0.0, [0.1, 0.0], [-1e308, 1e308])
    # the controller's command to these readings is infinite: a controller error (checked before the
    # velocity limit, docs/hardware.md), never clipped into a valid-looking +-limit
    assert ctl.safe_mode and ctl.fault == "controller-error"
    assert tau.tolist() == [0.0, 0.0]
    ctl = RuntimeController(_scenario(True), supervisor=Supervisor(safe_damping_Nm_s_rad=0.0))
    tau = ctl.step(0.0, [0.1, 0.0], [-1e3, 1e3])  # finite but beyond max_velocity: the limit
    assert ctl.safe_mode and ctl.fault == "velocity-limit" and tau.tolist() == [0.0, 0.0]


def test_the_safe_mode_holds_the_scenarios_torque_limit():
    """[simulation] torque_limit = 1 below max_torque_Nm = 100: a spike's safe-mode damping
    (4 N m s/rad x 2.3 rad/s = 9.2 N m) is clipped to 1 N m, not to 100."""
    sc = _scenario(True).replace(torque_limit=1.0)
    ctl = RuntimeController(sc, clock=lambda: 0.0)
    ctl.step(0.0, [0.3, 0.1], [0.3, 2.6], [0.3, 0.1])
    # the knee reading jumps 0.4 rad (a spike); the motor-side encoder moved 2.6 rad/s x 2 ms
    tau = ctl.step(0.002, [0.3006, 0.5], [0.3, 2.6], [0.3006, 0.1052])
    assert ctl.fault == "spike"
    assert tau[1] == -1.0  # -4 (2.6 - 0.3) = -9.2 clipped to the scenario's limit
    # the same through the kernel with max_torque_Nm the tighter one
    sp = Supervisor(max_torque_Nm=0.5).pack(MODEL_P[True], 0.002, 1.0)
    s = initial_state()
    supervise(sp, s, 0.0, 0.3, 0.1, 0.3, 2.6, 0.3, 0.1, 0.0, 0.0, 1, 0)
    o = supervise(sp, s, 0.002, 0.3006, 0.5, 0.3, 2.6, 0.3006, 0.1052, 0.0, 0.0, 1, 0)
    assert o[1] == -0.5


def test_pack_refuses_a_torque_limit_that_is_not_positive():
    import pytest

    from kneelab.errors import ConfigError

    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ConfigError, match="torque_limit"):
            Supervisor().pack(MODEL_P[True], 0.002, bad)

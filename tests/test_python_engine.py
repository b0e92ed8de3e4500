"""engine="python" runs the loop as plain Python and calls each kernel's Python function (a
breakpoint in a kernel is hit, its lines are traced), bit for bit the compiled engine's numbers;
NUMBA_DISABLE_JIT=1 runs simulate, simulate_batch and the runtime's tick as Python, the same
numbers again; the compiled engine's source is untouched by it."""

from __future__ import annotations

import inspect
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from numba import njit

import kneelab
from kneelab.controllers import PID
from kneelab.controllers import backstepping as bs_module
from kneelab.engine import codegen, engine_module
from kneelab.kernels import terms
from kneelab.result import LOG_FIELDS
from kneelab.schema import Vector, param

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "examples" / "scenarios"

#: short runs: the Python engine is about 100 times slower than the compiled one
CASES = {
    "bc": lambda: kneelab.scenarios.paper("bc").replace(duration=0.1),
    "abc-per-link": lambda: kneelab.scenarios.paper("abc", form="per-link").replace(duration=0.1),
    "pid-noisy-sensors": lambda: kneelab.scenarios.paper("bc").replace(
        controller=PID(), duration=0.1, seed=3,
        sensors=kneelab.Sensors(position_noise=1e-3, encoder_counts=4096, velocity="measured", velocity_noise=0.02)),
    "knee-only-walking": lambda: kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(duration=0.1),
}


def assert_same_bits(a, b):
    for name in LOG_FIELDS:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), name
    assert a.stats.keys() == b.stats.keys()
    for k in a.stats:
        assert np.asarray(a.stats[k]).tobytes() == np.asarray(b.stats[k]).tobytes(), k
    assert (a.success, a.message, a.failure_time) == (b.success, b.message, b.failure_time)


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_python_engine_gives_the_compiled_engines_numbers_bit_for_bit(name):
    sc = CASES[name]()
    a, b = kneelab.simulate(sc), kneelab.simulate(sc, engine="python")
    assert (a.engine, b.engine) == ("compiled", "python")
    assert_same_bits(a, b)
    if sc.sensors.random:  # the noise is drawn, from the same stream: another seed's differs
        assert not np.array_equal(b.measured[:, :2], b.q)
        other = kneelab.simulate(sc.replace(seed=sc.seed + 1), engine="python")
        assert other.measured.tobytes() != b.measured.tobytes()


BUILTIN_CONTROLLERS = ("none", "backstepping", "adaptive-backstepping", "pid", "computed-torque", "sliding-mode",
                       "backstepping-sliding-mode", "impedance-fsm")


@pytest.mark.parametrize("which", [f"scenario:{f.stem}" for f in sorted(SCEN.glob("*.toml"))]
                         + [f"controller:{c}" for c in BUILTIN_CONTROLLERS])
def test_every_example_scenario_and_built_in_controller_agrees_bit_for_bit(which):
    kind, name = which.split(":")
    if kind == "scenario":
        sc = kneelab.load_scenario(SCEN / f"{name}.toml")
    else:
        sc = kneelab.scenario_from_dict({"controller": {"type": name}, "disturbance": [{"type": "constant", "value": [1.2, 0.5]}]})
    sc = sc.replace(duration=0.05)
    assert_same_bits(kneelab.simulate(sc, throw=False), kneelab.simulate(sc, engine="python", throw=False))


def test_a_diverging_run_stops_at_the_same_step_in_both_engines():
    sc = kneelab.scenarios.paper("bc").replace(duration=0.2, max_velocity=1.0, initial_state=(1.5, -1.5, 0.0, 0.0))
    a, b = kneelab.simulate(sc, throw=False), kneelab.simulate(sc, engine="python", throw=False)
    assert not a.success and a.failure_time < 0.1
    assert_same_bits(a, b)
    assert a.failure_state.tobytes() == b.failure_state.tobytes()
    with pytest.raises(kneelab.SimulationError, match="diverged at t = 0.009 s"):
        kneelab.simulate(sc, engine="python")


# A controller of the user's: PD + gravity compensation, whose kernel's Python function writes into
# a Python list, which compiled code cannot do (numba refuses to compile an append to a global list).
CALLS: list = []


@dataclass(frozen=True, eq=False)
class RecordingPD(kneelab.Controller):
    kp: np.ndarray = param((80.0, 40.0), Vector(unit="N m/rad", nonnegative=True), "position gains")
    kd: np.ndarray = param((10.0, 5.0), Vector(unit="N m s/rad", nonnegative=True), "velocity gains")


KP, KD = RecordingPD.layout()["kp"].start, RecordingPD.layout()["kd"].start


def _pd(p, y, r):
    M11, M12, M22, g1, g2 = terms(p, y[0], y[1], 0.0, 0.0)
    return (g1 - p[KP] * (y[0] - r[0]) - p[KD] * (y[2] - r[2]), g2 - p[KP + 1] * (y[1] - r[1]) - p[KD + 1] * (y[3] - r[3]),
            0.0, 0.0)


@njit
def recording_kernel(p, s, t, y, r, Tc, lim):
    CALLS.append((t, y[0]))
    return _pd(p, y, r)


@njit
def pd_kernel(p, s, t, y, r, Tc, lim):  # the same law, compilable
    M11, M12, M22, g1, g2 = terms(p, y[0], y[1], 0.0, 0.0)
    return (g1 - p[KP] * (y[0] - r[0]) - p[KD] * (y[2] - r[2]), g2 - p[KP + 1] * (y[1] - r[1]) - p[KD + 1] * (y[3] - r[3]),
            0.0, 0.0)


@dataclass(frozen=True, eq=False)
class PlainPD(RecordingPD):
    pass


RecordingPD.kernel = recording_kernel
PlainPD.kernel = pd_kernel


def _pd_scenario(cls, **kw):
    return kneelab.scenarios.paper("bc").replace(controller=cls(), duration=0.05, control_period=2e-3,
                                                 sensors=kneelab.Sensors(position_noise=1e-3), **kw)


def test_the_python_engine_calls_the_kernels_python_function():
    sc = _pd_scenario(RecordingPD)
    CALLS.clear()
    r = kneelab.simulate(sc, engine="python")
    # once per control sample, with the sample's time and the measured (noisy) position
    assert [t for t, _ in CALLS] == r.t[::2].tolist() and len(CALLS) == 26
    assert np.array_equal([q for _, q in CALLS], r.measured[::2, 0])
    # and it is the same numbers as the same law compiled (a user's kernel: the engine's inline build)
    CALLS.clear()
    assert_same_bits(kneelab.simulate(_pd_scenario(PlainPD)), r)
    assert CALLS == []


def test_the_python_engine_follows_a_replaced_class_kernel():
    sc = _pd_scenario(RecordingPD)
    seen = []

    @njit
    def other(p, s, t, y, r, Tc, lim):
        seen.append(t)
        return 0.0, 0.0, 0.0, 0.0

    kneelab.simulate(sc, engine="python")
    RecordingPD.kernel = other
    try:
        CALLS.clear()
        r = kneelab.simulate(sc, engine="python")
    finally:
        RecordingPD.kernel = recording_kernel
    assert CALLS == [] and len(seen) == 26
    assert np.all(r.tau == 0.0)


def test_a_breakpoint_in_a_kernel_is_hit(monkeypatch):
    """breakpoint() calls sys.breakpointhook (pdb.set_trace by default) from the kernel's own frame."""
    frames = []

    def hook(*args, **kwargs):  # what pdb would show: the kernel's frame and its caller's, now
        f = sys._getframe(1)
        frames.append((f.f_code, dict(f.f_locals), f.f_back.f_code, dict(f.f_back.f_locals)))

    monkeypatch.setattr(sys, "breakpointhook", hook)

    @njit
    def stopping_kernel(p, s, t, y, r, Tc, lim):
        if t == 0.004:
            breakpoint()
        return _pd(p, y, r)

    monkeypatch.setattr(RecordingPD, "kernel", stopping_kernel)
    kneelab.simulate(_pd_scenario(RecordingPD), engine="python")
    assert len(frames) == 1
    code, local, caller, caller_local = frames[0]
    assert code is stopping_kernel.py_func.__code__
    assert local["t"] == 0.004 and local["y"] == (caller_local["y1"], caller_local["y2"], caller_local["y3"], caller_local["y4"])
    assert caller.co_name == "run" and Path(caller.co_filename).name.startswith("kneelab_pyengine_")  # the loop


def _traced_lines(code, fn):
    """The line numbers of ``code`` that run while ``fn()`` runs (what coverage records)."""
    lines = set()

    def local(frame, event, arg):
        if event == "line":
            lines.add(frame.f_lineno)
        return local

    def tracer(frame, event, arg):
        return local if frame.f_code is code else None

    old = sys.gettrace()
    sys.settrace(tracer)
    try:
        fn()
    finally:
        sys.settrace(old)
    return lines


def test_a_built_in_kernels_lines_run_under_the_python_engine_only():
    sc = kneelab.scenarios.paper("bc").replace(duration=0.02)
    code = bs_module.backstepping_kernel.py_func.__code__
    kneelab.simulate(sc)  # compiled (or loaded) before tracing
    src, first = inspect.getsourcelines(bs_module.backstepping_kernel.py_func)
    start = next(i for i, line in enumerate(src) if line.startswith("def ")) + 1
    body = {first + i for i in range(start, len(src)) if src[i].strip()}
    assert len(body) >= 2
    assert _traced_lines(code, lambda: kneelab.simulate(sc, engine="python")) == body
    assert _traced_lines(code, lambda: kneelab.simulate(sc)) == set()


def test_the_python_engines_source_is_a_module_of_its_own_in_the_cache_folder():
    sc = CASES["pid-noisy-sensors"]()
    py, comp = engine_module(sc, engine="python"), engine_module(sc)
    assert py is not comp
    pf, cf = Path(py.__file__), Path(comp.__file__)
    assert pf.parent == cf.parent == codegen.cache_dir()
    assert pf.name.startswith("kneelab_pyengine_") and cf.name.startswith("kneelab_engine_")
    assert inspect.isfunction(py.run) and inspect.isfunction(py.batch) and not inspect.isfunction(comp.run)
    assert py.CTRL is type(sc.controller).kernel.py_func and py.SENS is sc.sensors.engine_kernel().py_func
    assert py.REF is type(sc.reference).kernel.py_func and py.D0 is type(sc.disturbances[0]).kernel.py_func
    a, b = pf.read_text().splitlines(), cf.read_text().splitlines()
    assert len(a) == len(b)  # line for line: a traceback's line numbers are the compiled engine's
    differ = [(x, y) for x, y in zip(a, b) if x != y]
    assert all(x.startswith("# @njit(") and y.startswith("@njit(") or x.split(" = ")[0] == y.split(" = ")[0]
               for x, y in differ[1:])
    assert sum(x.startswith("# @njit(") for x in a) == 5 and not any(x.startswith("@njit") for x in a)
    kneelab.simulate(sc, engine="python")
    # nothing of it went into numba's cache (its index files are named after the module)
    assert not [f for f in (pf.parent / "__pycache__").glob(f"{pf.stem}*.nb*")]
    with pytest.raises(kneelab.ConfigError, match="engine = 'fast' is not allowed"):
        engine_module(sc, engine="fast")


# NUMBA_DISABLE_JIT=1: a fresh process, since numba reads it at import
_NOJIT_SCRIPT = r"""
import json, sys, types
import numpy as np
import kneelab
from kneelab.controllers import PID
from kneelab.kernels import terms
from kneelab.runtime import RuntimeController, Supervisor

assert isinstance(terms, types.FunctionType)  # nothing is a numba function
out = {}
for name in sys.argv[1:]:
    if name == "pid":
        sc = kneelab.scenarios.paper("bc").replace(controller=PID(), seed=3, sensors=kneelab.Sensors(
            position_noise=1e-3, velocity="measured", velocity_noise=0.02))
    elif name == "knee":
        sc = kneelab.load_scenario("examples/scenarios/walk-knee-free.toml")
    else:
        sc = kneelab.scenarios.paper(name)
    sc = sc.replace(duration=0.05)
    r = kneelab.simulate(sc)
    b = kneelab.simulate_batch(sc, seeds=[sc.seed, 7])
    out[name] = {"engine": r.engine, "x": r.x.tolist(), "tau": r.tau.tolist(), "rms": r.stats["rms_error"].tolist(),
                 "batch": b.rms_error.tolist(), "batch_torque": b.rms_torque.tolist()}
sc = kneelab.load_scenario("examples/scenarios/walk-knee-free.toml").replace(duration=0.05)
lim = Supervisor(knee_limits_rad=[-100, 100], thigh_limits_rad=[-100, 100], max_velocity_rad_s=1e9,
                 max_torque_slew_Nm_s=1e15, spike_margin_rad=1e9, stuck_ticks=100_000, max_torque_Nm=100.0)
now = [0.0]
ctl = RuntimeController(sc, supervisor=lim, clock=lambda: now[0])
assert isinstance(ctl._tick, types.FunctionType)
y = np.array(json.loads(sys.stdin.read()))
ticks = []
for t, q1, q2, v1, v2 in y:
    now[0] = t
    ticks.append(ctl.step(t, (q1, q2), (v1, v2)).tolist() + ctl.controller_state.tolist())
out["ticks"] = ticks
print(json.dumps(out))
"""


def _nojit(tmp_path, names, ticks_in):
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", KNEELAB_CACHE_DIR=str(tmp_path))
    p = subprocess.run([sys.executable, "-c", _NOJIT_SCRIPT, *names], input=json.dumps(ticks_in), capture_output=True,
                       text=True, env=env, timeout=600, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


def test_numba_disable_jit_runs_everything_as_python_with_the_same_numbers(tmp_path):
    from kneelab.runtime import RuntimeController, Supervisor

    walk = kneelab.load_scenario(SCEN / "walk-knee-free.toml").replace(duration=0.05)
    w = kneelab.simulate(walk)
    ks = np.arange(0, len(w.t), walk.steps_per_control)
    samples = np.column_stack([w.t[ks], w.measured[ks]])
    got = _nojit(tmp_path, ["bc", "abc", "pid", "knee"], samples.tolist())
    for name in ("bc", "abc", "pid", "knee"):
        if name == "pid":
            sc = kneelab.scenarios.paper("bc").replace(controller=PID(), seed=3, sensors=kneelab.Sensors(
                position_noise=1e-3, velocity="measured", velocity_noise=0.02))
        elif name == "knee":
            sc = walk
        else:
            sc = kneelab.scenarios.paper(name)
        sc = sc.replace(duration=0.05)
        r = kneelab.simulate(sc)
        b = kneelab.simulate_batch(sc, seeds=[sc.seed, 7])
        g = got[name]
        assert g["engine"] == "python"
        # JSON carries a double's shortest repr: equal floats are equal bits
        assert g["x"] == r.x.tolist() and g["tau"] == r.tau.tolist() and g["rms"] == r.stats["rms_error"].tolist(), name
        assert g["batch"] == b.rms_error.tolist() and g["batch_torque"] == b.rms_torque.tolist(), name
        assert g["batch"][0] == g["rms"]
    assert got["pid"]["batch"][0] != got["pid"]["batch"][1]  # seed 7 draws other noise
    # the runtime's tick, as Python: the compiled tick's torques and controller state
    lim = Supervisor(knee_limits_rad=[-100, 100], thigh_limits_rad=[-100, 100], max_velocity_rad_s=1e9,
                     max_torque_slew_Nm_s=1e15, spike_margin_rad=1e9, stuck_ticks=100_000, max_torque_Nm=100.0)
    now = [0.0]
    ctl = RuntimeController(walk, supervisor=lim, clock=lambda: now[0])
    want = []
    for t, q1, q2, v1, v2 in samples:
        now[0] = t
        want.append(ctl.step(t, (q1, q2), (v1, v2)).tolist() + ctl.controller_state.tolist())
    assert got["ticks"] == want and len(want) == 26
    assert [row[1] for row in want] == w.tau[ks, 1].tolist()  # the tick is the simulation's controller
    # nothing was compiled: no numba cache files in the process's cache folder, only generated sources
    files = [f.name for f in tmp_path.rglob("*") if f.is_file()]
    assert not [f for f in files if ".nb" in f], files
    assert any(f.startswith("kneelab_pyengine_") for f in files) and any(f.startswith("kneelab_tick_") for f in files)

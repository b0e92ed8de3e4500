"""simulate() and simulate_batch(): one loop (:mod:`.template`), assembled from the scenario's
component kernels (:mod:`.codegen`).

* ``engine="compiled"`` (default): the loop compiled by numba and cached on disk.
* ``engine="python"``: the *same* loop source (``run.py_func``, reading the kernels themselves)
  run by the Python interpreter, calling the same kernels; slow, for stepping through with a
  debugger. Agreement between the two says little about correctness (they share every kernel);
  the physics is checked independently in the tests (sympy derivation, a plain-numpy reference
  integrator, analytic error dynamics, energy, Lyapunov decrease).
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import ConfigError, SimulationError
from ..result import BatchResult, Result
from ..schema import spec_fields
from . import codegen
from .template import NACC

ENGINES = ("compiled", "python", "auto")


def _check_scenario(scenario):
    from ..scenario import Scenario

    if not isinstance(scenario, Scenario):
        raise ConfigError(
            f"expected a Scenario, got {type(scenario).__name__}; build one with kneelab.Scenario(...), "
            "kneelab.scenarios.paper(...) or kneelab.load_scenario(path)"
        )


def _kernel(component, what):
    k = getattr(type(component), "kernel", None)
    if k is None:
        raise ConfigError(f"the {what} {type(component).__name__} has no kernel; set the class attribute kernel = <@njit function>")
    return k


def _components(sc):
    return (sc.controller, sc.reference, sc.sensors, *sc.disturbances)


def _kernels(sc):
    """The kernels the engine runs: each component's class kernel, except that a component with an
    ``engine_kernel()`` method (the sensors) picks an equivalent one (perfect sensors)."""
    ctrl = _kernel(sc.controller, "controller")
    ref = _kernel(sc.reference, "reference")
    sens = _kernel(sc.sensors, "sensors")
    pick = getattr(sc.sensors, "engine_kernel", None)
    if pick is not None:
        sens = pick()
    dist = [_kernel(d, "disturbance") for d in sc.disturbances]
    for k, what in ((ctrl, "controller"), (ref, "reference"), (sens, "sensor"), *((k, "disturbance") for k in dist)):
        codegen.kernel_key(k, what)  # not a numba function: a ConfigError, before anything else
    return ctrl, ref, sens, dist


def _run_signature(sc, p):
    """numba types of run()'s arguments as simulate() passes them (simulate_batch's are the same)."""
    from numba import typeof

    nc = p.cs0.size
    e = np.empty
    args = (p.pp, p.pc, p.cs0, p.cs0, p.pr, p.ps, p.ss0, *p.pds, p.x0, *p.args, p.seed32, sc.log_every, 0, 1, e(10), 0,
            e(0), e((0, 4)), e((0, 4)), e((0, 2)), e((0, 2)), e((0, nc)), e((0, 4)), e(NACC), e(4))
    return tuple(typeof(a) for a in args)


def _engine(sc, compiled: bool = True):
    """``(packed scenario, engine module)``, built once per scenario object (again if a component
    class's kernel was replaced); with ``compiled``, ``run`` is compiled (or loaded from numba's
    cache) too."""
    p = sc.__dict__.get("_packed")
    e = None if p is None else p.engine
    if e is not None and (e[1] or not compiled) and all(type(c).kernel is k for c, k in zip(_components(sc), e[2])):
        return p, e[0]
    class_kernels = tuple(type(c).kernel for c in _components(sc))
    kernels = _kernels(sc)  # a missing or non-numba kernel is reported before anything else
    p = _packed(sc)
    mod = codegen.build(*kernels, knee=p.knee, nsub1=p.nsub1, signature=(lambda: _run_signature(sc, p)) if compiled else None)
    p.engine = (mod, compiled, class_kernels)  # one assignment: another thread sees the old or the new
    return p, mod


def engine_module(scenario):
    """The generated engine for this scenario's components (built and cached once)."""
    return _engine(scenario)[1]


class _Packed:
    """The scenario as the loop reads it (built once per scenario object), and its engine."""

    #: set by _engine: (engine module, whether its run is compiled for these arguments, the
    #: components' class kernels it was built from)
    engine = None

    def __init__(self, sc):
        self.pp = sc.true_plant.packed()
        self.pc = sc.controller.pack()
        self.cs0 = np.ascontiguousarray(sc.controller.initial_state(), dtype=np.float64).ravel()
        if self.cs0.size != len(sc.controller.state_names):
            raise ConfigError(
                f"controller {sc.controller.type_name!r}: initial_state() has {self.cs0.size} values but "
                f"state_names has {len(sc.controller.state_names)}"
            )
        self.pr = sc.reference.pack()
        self.ps = sc.sensors.pack()
        self.x0 = sc.x0()
        self.ss0 = sc.sensors.initial_state(self.x0)
        self.pds = tuple(d.pack() for d in sc.disturbances)
        self.args = (sc.dt, sc.n_steps, sc.steps_per_control, sc.control_period, sc.torque_limit, sc.max_velocity)
        self.knee = bool(self.pp[10] != 0.0)  #: compiled into the engine (simulate_batch cannot vary it)
        self.nsub1 = sc.steps_per_control == 1
        self.seed32 = np.uint32(seed32_of(sc))
        self.rows = sc.n_log_rows
        self.state_names = tuple(sc.controller.state_names)


def _packed(sc) -> _Packed:
    p = sc.__dict__.get("_packed")
    if p is None:
        p = _Packed(sc)
        object.__setattr__(sc, "_packed", p)
    return p


def _divergence_message(sc, ft, fx):
    why = "a non-finite state" if not np.all(np.isfinite(fx)) else f"|qd| > {sc.max_velocity:g} rad/s"
    with np.printoptions(precision=4):
        return f"simulation diverged at t = {ft:.6g} s ({why}): x = {fx} [q1, q2, qd1, qd2]"


CHUNK_STEPS = 1_000_000  #: a long run is taken in chunks of this many steps (same bits as one call)
PROGRESS_STEPS = 5_000_000  #: runs of at least this many steps show a progress bar (on a terminal)


def _progress(total, show):
    import sys

    if not show or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="step", unit_scale=True, desc="simulating", leave=False)


_LOG_WIDTHS = (1, 4, 4, 2, 2, 4)  #: t, x, r, u, f, y (scenario.LOG_ROW_DOUBLES is their sum)


def _log_arrays(M, nc):
    """The logs, (M,) t and (M, 4) x, r, (M, 2) u, f, (M, 4) y, (M, nc) controller state: views of
    one block. One block instead of seven: glibc's malloc then keeps the memory of the previous
    run's block for the next instead of returning it to the system and faulting fresh pages in
    (about 0.25 ms, 20 %, of a 10 s run at 1 kHz)."""
    block = np.empty(M * (sum(_LOG_WIDTHS) + nc))
    out = []
    i = 0
    for width in _LOG_WIDTHS:
        out.append(block[i:i + M] if width == 1 else block[i:i + width * M].reshape(M, width))
        i += width * M
    out.append(block[i:].reshape(M, nc))
    return out


def simulate(scenario, *, engine: str = "compiled", throw: bool = True, progress: bool = False) -> Result:
    """Run a :class:`~kneelab.scenario.Scenario`; returns a :class:`~kneelab.result.Result`.

    A run that diverges (a non-finite state or |qd| > ``scenario.max_velocity``) stops there.
    With ``throw=True`` (default) that raises :class:`SimulationError` (its ``.result`` holds
    what was computed); with ``throw=False`` it is recorded in ``result.success``/``message``.
    ``progress=True`` shows a progress bar on a terminal for long runs.
    """
    _check_scenario(scenario)
    if engine not in ENGINES:
        raise ConfigError(f"engine = {engine!r} is not allowed; use one of {', '.join(map(repr, ENGINES))}")
    if engine == "auto":
        engine = "compiled"
    sc = scenario
    p, mod = _engine(sc, compiled=engine == "compiled")
    M = p.rows
    nc = p.cs0.size
    t_log, x_log, r_log, u_log, f_log, y_log, c_log = _log_arrays(M, nc)
    acc = np.empty(NACC)
    out_x = np.full(4, np.nan)
    cs = p.cs0.copy()
    cu = p.cs0.copy()
    ss = p.ss0.copy()
    carry = np.empty(10)
    fn = mod.run if engine == "compiled" else mod.run_python
    N = sc.n_steps
    chunk = CHUNK_STEPS if engine == "compiled" else 2_000
    bar = _progress(N, progress and N >= PROGRESS_STEPS)
    rows, fail, k0 = 0, -1, 0
    seed = p.seed32
    try:
        while k0 <= N and fail < 0:
            k1 = min(k0 + chunk, N + 1)
            rows, fail = fn(p.pp, p.pc, cs, cu, p.pr, p.ps, ss, *p.pds, p.x0, *p.args, seed, sc.log_every,
                            k0, k1, carry, rows, t_log, x_log, r_log, u_log, f_log, c_log, y_log, acc, out_x)
            if bar is not None:
                bar.update(k1 - k0)
            k0 = k1
    finally:
        if bar is not None:
            bar.close()
    if fail < 0:
        success, message, ft, fx = True, f"completed {sc.duration:g} s", None, None
    else:
        success, ft, fx = False, float(acc[12]), out_x.copy()
        message = _divergence_message(sc, ft, fx)
    x = x_log[:rows]
    result = Result(
        t=t_log[:rows], q=x[:, :2], qd=x[:, 2:], q_ref=r_log[:rows, :2], qd_ref=r_log[:rows, 2:],
        tau=u_log[:rows], disturbance=f_log[:rows], controller_state=c_log[:rows], measured=y_log[:rows],
        success=success, message=message, engine=engine, state_names=p.state_names,
        stats=_stats(acc[None, :], sc)[0], failure_time=ft, failure_state=fx, scenario=sc,
    )
    if throw and not success:
        raise SimulationError(f"{sc.name}: {message}", result)
    return result


def seed32_of(sc) -> int:
    from ..scenario import seed32

    return seed32(sc.seed)


def _stats(acc: np.ndarray, sc) -> list[dict]:
    out = []
    for a in acc:
        n = max(a[11], 1.0)
        out.append({
            "rms_error": np.sqrt(a[0:2] / n), "max_abs_error": a[2:4].copy(), "rms_torque": np.sqrt(a[4:6] / n),
            "rms_torque_rate": np.sqrt(a[6:8] / max(a[8], 1.0)), "saturated_fraction": a[9:11] / n,
            "rms_knee_error": float(np.sqrt(a[13] / n)), "samples": int(a[11]),
        })
    return out


def _per_run(arr, n, size, key):
    a = np.asarray(arr, dtype=float)
    if a.ndim == 1 and size > 1:
        a = np.repeat(a[:, None], size, axis=1) if a.shape[0] == n else a
    if a.ndim == 1 and size == 1:
        a = a[:, None]
    if a.shape != (n, size):
        raise ConfigError(f"{key} has shape {a.shape}; give an array of shape ({n}, {size})" + (f" or ({n},)" if size <= 2 else ""))
    return a


def _batch_size(params, plant, seeds):
    ns = set()
    for d in (params, plant):
        for v in d.values():
            a = np.asarray(v)
            ns.add(a.shape[0] if a.ndim >= 1 else -1)
    if seeds is not None:
        ns.add(np.asarray(seeds).shape[0] if np.ndim(seeds) == 1 else -1)
    if -1 in ns or len(ns) > 1:
        raise ConfigError(f"simulate_batch: every array in params, plant and seeds needs the same first dimension (runs); got {sorted(ns)}")
    if not ns:
        raise ConfigError("simulate_batch needs at least one of params, plant or seeds to say how many runs")
    return ns.pop()


def simulate_batch(scenario, params: dict | None = None, plant: dict | None = None, seeds=None) -> BatchResult:
    """Run ``scenario`` n times in parallel on all cores with per-run values; no Python per run.

    * ``params``: controller fields by name, e.g. ``{"gains": (n, 4), "gamma": (n, 2)}``; a
      per-joint field also takes (n,) for both joints. Only numeric fields can vary.
    * ``plant``: plant parameters by name (``m1 ... g``), each (n,): the simulated leg of run i
      (the controller keeps its nominal model).
    * ``seeds``: (n,) whole numbers; run i is then exactly ``simulate(scenario.replace(seed=seeds[i]))``.
      Without it, run i uses seed ``scenario.seed`` when nothing random is on, and otherwise the
      documented child seeds ``numpy.random.SeedSequence(scenario.seed).generate_state(n)``.

    Returns a :class:`~kneelab.result.BatchResult`; a diverged run is recorded, never raised.
    """
    from ..model._kernels import PLANT_KEYS
    from ..model.params import _FIELDS_DOC
    from ..scenario import seed32

    _check_scenario(scenario)
    params = {} if params is None else dict(params)
    plant = {} if plant is None else dict(plant)
    for name, d in (("params", params), ("plant", plant)):
        if not isinstance(d, dict):
            raise ConfigError(f"simulate_batch: {name} must be a dict of arrays by name")
    n = _batch_size(params, plant, seeds)
    if n < 1:
        raise ConfigError("simulate_batch needs at least one run")
    sc = scenario
    p = _packed(sc)
    ctrl = sc.controller
    lay = type(ctrl).layout()
    specs = {f.name: f.metadata["spec"] for f in spec_fields(ctrl)}
    pc = np.tile(p.pc, (n, 1))
    for key, val in params.items():
        if key not in specs:
            raise ConfigError(f"controller {ctrl.type_name!r} has no key {key!r}; its keys: {', '.join(specs)}")
        spec = specs[key]
        if not spec.numeric:
            raise ConfigError(f"controller.{key} is not numeric and cannot vary per run; make one scenario per value")
        a = _per_run(val, n, spec.size, f"params[{key!r}]")
        spec.check_array(a, f"params[{key!r}]")
        pc[:, lay[key]] = a
    pp = np.tile(p.pp, (n, 1))
    for key, val in plant.items():
        if key not in PLANT_KEYS:
            raise ConfigError(f"plant has no parameter {key!r}; use one of {', '.join(PLANT_KEYS)}")
        a = _per_run(val, n, 1, f"plant[{key!r}]")[:, 0]
        if not np.all(np.isfinite(a)) or (np.any(a <= 0) if key != "g" else np.any(a < 0)):
            raise ConfigError(f"plant[{key!r}] must be finite and {'>= 0' if key == 'g' else '> 0'} ({_FIELDS_DOC[key]})")
        pp[:, PLANT_KEYS.index(key)] = a
    for r, L in ((6, 4), (7, 5)):
        if np.any(pp[:, r] > pp[:, L]):
            raise ConfigError(f"plant: {PLANT_KEYS[r]} exceeds {PLANT_KEYS[L]} in some runs; the centre of mass must lie on the link")
    if seeds is None:
        if sc.sensors.random:
            seeds_int = np.random.SeedSequence(sc.seed).generate_state(n, np.uint32).astype(np.int64)
        else:
            seeds_int = np.full(n, sc.seed, dtype=np.int64)
    else:
        s = np.asarray(seeds)
        if s.ndim != 1 or not np.issubdtype(s.dtype, np.integer) or np.any(s < 0):
            raise ConfigError("seeds must be a 1-D array of whole numbers >= 0, one per run")
        seeds_int = s.astype(np.int64)
    seeds32 = np.array([seed32(int(s)) for s in seeds_int], dtype=np.uint32)
    out = np.empty((n, NACC))
    mod = _engine(sc)[1]
    mod.batch(np.ascontiguousarray(pp), np.ascontiguousarray(pc), p.cs0, p.pr, p.ps, p.ss0, *p.pds, p.x0, *p.args, seeds32, out)
    st = _stats(out, sc)
    ft = out[:, 12].copy()
    ok = np.isnan(ft)

    def col(key):
        a = np.array([s[key] for s in st], dtype=float)
        a[~ok] = np.nan
        return a

    knee = np.array([s["rms_knee_error"] for s in st], dtype=float)
    knee[~ok] = np.nan
    return BatchResult(
        success=ok, failure_time=ft, rms_error=col("rms_error"), max_error=col("max_abs_error"), rms_knee_error=knee,
        rms_torque=col("rms_torque"), rms_torque_rate=col("rms_torque_rate"),
        saturated_fraction=col("saturated_fraction"), seeds=seeds_int,
        params={k: np.asarray(v) for k, v in params.items()}, plant={k: np.asarray(v) for k, v in plant.items()},
    )


def warmup() -> float:
    """Compile (or load from the cache) the engine of the paper's scenarios; returns the seconds it took."""
    from ..scenarios import paper

    t0 = time.perf_counter()
    for which in ("bc", "abc"):
        sc = paper(which).replace(duration=0.01)
        simulate(sc)
        simulate_batch(sc, seeds=[0])
    return time.perf_counter() - t0


__all__ = ["ENGINES", "engine_module", "simulate", "simulate_batch", "warmup"]

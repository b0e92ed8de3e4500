"""simulate() and simulate_batch(): one loop (:mod:`.loop_template`), assembled from the scenario's
component kernels (:mod:`.codegen`).

* ``engine="compiled"`` (default): the loop compiled by numba and cached on disk.
* ``engine="python"``: the *same* loop source run by the Python interpreter, calling each
  component kernel's Python function (``kernel.py_func``), so that ``pdb`` and coverage see the
  kernels' lines; about 100 times slower. It gives the compiled engine's numbers bit for bit
  (``tests/test_python_engine.py``). The helpers a kernel calls (``kneelab.kernels.terms``,
  ``standard_normal``, ...) and the loop's (``accel``, ``resolve``, ...) stay compiled.
  Agreement between the two engines says little about correctness (they share every kernel);
  the physics is checked independently in the tests (sympy derivation, a plain-numpy reference
  integrator, analytic error dynamics, energy, Lyapunov decrease).
* ``NUMBA_DISABLE_JIT=1`` in the environment (numba reads it at import): nothing is compiled,
  helpers included; every engine is the Python one (``Result.engine == "python"``),
  ``simulate_batch`` runs its runs one after another, and the numbers are the same.

Where the generated source lives: in ``kneelab.engine.codegen.cache_dir()``
(``$KNEELAB_CACHE_DIR/engines``, else ``~/.cache/kneelab/engines``):
``kneelab_engine_<digest>.py`` is a compiled engine, ``kneelab_pyengine_<digest>.py`` the Python
engine (the same lines, its ``@njit`` lines commented out), ``kneelab_tick_<digest>.py`` the
runtime's tick; ``engine_module(scenario, engine="python").__file__`` names a scenario's.

Stepping into a kernel: put ``breakpoint()`` in the kernel's source and run
``simulate(scenario, engine="python")`` (the compiled engine cannot compile ``breakpoint()``:
remove it afterwards), or ``pdb`` from the loop's ``CTRL(...)`` / ``REF(...)`` / ``SENS(...)`` /
``D0(...)`` lines, or run the whole program with ``NUMBA_DISABLE_JIT=1`` to step into the
helpers too.
"""

from __future__ import annotations

import contextlib
import sys

import numpy as np

from ..errors import ConfigError, SimulationError
from ..result import BatchResult, Result
from ..schema import spec_fields
from ..text import brief
from . import codegen
from .rng import WORDS
from ..layout import A_FAIL_T, LOG, LOG_ROW_DOUBLES, NACC, P_KNEE, stats

ENGINES = ("compiled", "python", "auto")


_SCENARIO_CLASS = []  #: kneelab.scenario.Scenario, imported at the first call (a circular import otherwise)


def _check_scenario(scenario):
    if _SCENARIO_CLASS and type(scenario) is _SCENARIO_CLASS[0]:
        return
    from ..scenario import Scenario

    if not _SCENARIO_CLASS:
        _SCENARIO_CLASS.append(Scenario)
    if not isinstance(scenario, Scenario):
        hint = getattr(scenario, "not_a_scenario", None)  # kneelab.Experiment says what runs it (a layer above)
        if isinstance(hint, str):
            raise ConfigError(hint)
        raise ConfigError(
            f"expected a Scenario, got {type(scenario).__name__}; build one with kneelab.Scenario(...), "
            "kneelab.scenarios.paper(...) or kneelab.load_scenario(path)"
        )


def _kernel(component, what):
    k = getattr(type(component), "kernel", None)
    if k is None:
        raise ConfigError(f"the {what} {type(component).__name__} has no kernel; set {type(component).__name__}.kernel = <@njit function>")
    return k


def _components(sc):
    return (sc.controller, sc.reference, sc.sensors, *sc.disturbances)


def _kernels(sc):
    """The kernels the engine runs: each component's class kernel, except that a component with an
    ``engine_kernel()`` method (the sensors) picks an equivalent one (perfect sensors, or the model with
    its switches fixed: ``kneelab.sensors.specialised_kernel``)."""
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


#: run()'s arguments by name, in the order of the template's ``def run`` (``pd*``: one packed vector per
#: disturbance term, pd0, pd1, ...); :func:`_run_args` builds them, and a test reads the template's line
RUN_ARGS = ("pp", "pc", "cs", "c_used", "pr", "ps", "ss", "rs", "pd*", "x0", "dt", "N", "nsub", "Tc", "lim", "vmax", "seed",
            "every", "k0", "k1", "carry", "row0", "logs", "M", "acc", "out_x")
def _run_args(p, cs, cu, ss, rs, seed, every, k0, k1, carry, row0, logs, M, acc, out_x) -> tuple:
    """run()'s arguments (:data:`RUN_ARGS`) for the packed scenario ``p`` and a run's own buffers."""
    return (p.pp, p.pc, cs, cu, p.pr, p.ps, ss, rs, *p.pds, p.x0, *p.args, seed, every, k0, k1, carry, row0, logs, M,
            acc, out_x)


def run_arg_names(n_dist: int) -> tuple:
    """:data:`RUN_ARGS` with ``pd*`` written out for ``n_dist`` disturbance terms."""
    i = RUN_ARGS.index("pd*")
    return RUN_ARGS[:i] + tuple(f"pd{j}" for j in range(n_dist)) + RUN_ARGS[i + 1:]


def _run_signature(sc, p):
    """numba types of run()'s arguments as simulate() passes them; ``batch`` passes the same types
    (its zeros for every, k0, row0 and M are a variable, not constants), so one overload of run()
    serves both."""
    from numba import typeof

    e = np.empty
    args = _run_args(p, p.cs0, p.cs0, p.ss0, np.empty(WORDS, dtype=np.uint64), p.seed32, sc.log_every, 0, 1, e(10), 0,
                     e(0), p.rows, e(NACC), e(4))
    return tuple(typeof(a) for a in args)


#: engine modules whose batch-called run() has been loaded in this process (_load_batch_run)
_BATCH_READY: set = set()


def _load_batch_run(mod, sc, p):
    """Load (from numba's cache, or compile) run() for the arguments ``batch`` passes it (simulate()'s
    overload, :func:`_run_signature`), before ``batch`` itself is first loaded in this process.

    Why: numba links a copy of run() into batch's own code library, as a weak symbol, and
    re-optimises it there. A process that compiles batch (the first one) calls run()'s own library,
    loaded before it; a process that loads batch from the cache runs the re-optimised copy instead,
    unless run()'s library is already loaded, when the weak copy resolves to it. The two are the
    same numbers but not the same machine code: for the impedance FSM the copy was 6 % slower
    (benchmarks/bench_engine.py, cached against fresh). Loading run() first gives every process
    the code of the first one."""
    if mod.__name__ not in _BATCH_READY:
        codegen.compile_under_lock(mod.run, mod.__name__, _run_signature(sc, p))
        _BATCH_READY.add(mod.__name__)


@contextlib.contextmanager
def _kernels_raise(sc, compiled: bool = True):
    """A kernel that raises during a compiled run is one ConfigError naming it (the interpreted
    engine lets the exception through as it is, with its traceback into the kernel)."""
    try:
        yield
    except (ConfigError, SimulationError, MemoryError):
        raise
    except Exception as exc:  # a user's kernel raised inside the compiled loop
        if not compiled:
            raise
        from ..contract import kernel_raised

        raise kernel_raised(sc, exc) from None


def _engine(sc, compiled: bool = True):
    """``(packed scenario, engine module)``, built once per scenario object (again if a component
    class's kernel was replaced); with ``compiled``, ``run`` is compiled (or loaded from numba's
    cache) too, for the arguments simulate() passes it, which are the types ``batch`` passes it
    (:func:`_run_signature`): one overload of the loop serves simulate() and the batch (a second one
    was about 5 s of a cold start per engine), and compiling it proves that the build compiles."""
    p = sc.__dict__.get("_packed")
    e = None if p is None else p.engine
    if e is not None and (e[1] or not compiled):
        for c, k in zip(p.components, e[2], strict=False):
            if type(c).kernel is not k:
                break
        else:
            return p, e[0]
    class_kernels = tuple(type(c).kernel for c in _components(sc))
    kernels = _kernels(sc)  # a missing or non-numba kernel is reported before anything else
    p = _packed(sc)
    try:
        mod = codegen.build(*kernels, knee=p.knee, nsub1=p.nsub1, signature=(lambda: _run_signature(sc, p)) if compiled else None)
    except Exception as exc:  # a kernel numba cannot type: one sentence naming its component (kneelab.check)
        from ..contract import engine_error

        err = engine_error(sc, exc)
        if err is None:
            raise
        raise err from None
    p.engine = (mod, compiled, class_kernels)  # one assignment: another thread sees the old or the new
    return p, mod


def _python_engine(sc):
    """``(packed scenario, Python engine module)`` for ``engine="python"``
    (:func:`.codegen.python_engine`), built once per scenario object (again if a component
    class's kernel was replaced)."""
    p = sc.__dict__.get("_packed")
    e = None if p is None else p.py_engine
    if e is not None and all(type(c).kernel is k for c, k in zip(p.components, e[1], strict=False)):
        return p, e[0]
    class_kernels = tuple(type(c).kernel for c in _components(sc))
    kernels = _kernels(sc)  # a missing or non-numba kernel is reported before anything else
    p = _packed(sc)
    mod = codegen.python_engine(*kernels, knee=p.knee, nsub1=p.nsub1)
    p.py_engine = (mod, class_kernels)
    return p, mod


def leg_engine(scenario):
    """``(packed scenario, engine module)`` for the tick-by-tick leg (:mod:`kneelab.runtime.sil`),
    which calls only the module's ``measure`` and ``advance`` (each compiled when first called):
    ``run`` is not compiled for it."""
    return _engine(scenario, compiled=False)


def engine_module(scenario, engine: str = "compiled"):
    """The generated engine for this scenario's components (built and cached once): the compiled
    one, or with ``engine="python"`` the Python one; ``.__file__`` is its source (module doc)."""
    if engine == "python":
        return _python_engine(scenario)[1]
    if engine not in ENGINES:
        raise ConfigError(f"engine = {brief(engine)} is not allowed; use one of {', '.join(map(repr, ENGINES))}")
    return _engine(scenario)[1]


class _Packed:
    """The scenario as the loop reads it (built once per scenario object), and its engine."""

    #: set by _engine: (engine module, whether its run is compiled for these arguments, the
    #: components' class kernels it was built from)
    engine = None
    #: set by _python_engine: (the Python engine module, the components' class kernels it was built from)
    py_engine = None

    def __init__(self, sc):
        self.pp = sc.true_plant.packed()
        self.pc = sc.controller.engine_pack(sc.control_period)  # with its per-run derived constants
        self.cs0 = np.ascontiguousarray(sc.controller.initial_state(), dtype=np.float64).ravel()
        if self.cs0.size != len(sc.controller.state_names):
            raise ConfigError(
                f"controller {sc.controller.type_name!r}: initial_state() has {self.cs0.size} values but "
                f"state_names has {len(sc.controller.state_names)}"
            )
        self.pr = sc.reference.pack()
        engine_pack = getattr(sc.sensors, "engine_pack", None)  # the sensors' per-run constants too
        self.ps = sc.sensors.pack() if engine_pack is None else engine_pack(sc.control_period)
        self.x0 = sc.x0()
        self.ss0 = sc.sensors.initial_state(self.x0)
        self.pds = tuple(d.pack() for d in sc.disturbances)
        self.args = (sc.dt, sc.n_steps, sc.steps_per_control, sc.control_period, sc.torque_limit, sc.max_velocity)
        self.knee = bool(self.pp[P_KNEE] != 0.0)  #: compiled into the engine (simulate_batch cannot vary it)
        self.nsub1 = sc.steps_per_control == 1
        self.seed32 = np.uint32(seed32_of(sc))
        self.rows = sc.n_log_rows
        self.state_names = tuple(sc.controller.state_names)
        # what every simulate() of this scenario reuses (the scenario is frozen)
        self.components = _components(sc)
        self.n_steps = sc.n_steps
        self.every = sc.log_every
        self.completed = f"completed {sc.duration:g} s"
        self.log_layout = _log_layout(self.rows, self.cs0.size)


    def __getstate__(self):  # a pickled scenario carries its packing, not its engine module
        d = dict(self.__dict__)
        d.pop("engine", None)
        d.pop("py_engine", None)
        return d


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


#: simulate() keeps its last log blocks (at most SPARE_BLOCKS of them, each of at most SPARE_BYTES,
#: by size) and writes the next run of that size into one if no Result (nor any view of its
#: arrays) holds it anymore: as a C program reuses its buffers, instead of faulting fresh pages in
#: when malloc has returned the memory to the system (up to 0.3 ms of a 10 s run at 1 kHz, whose
#: block is 1.4 MB). Bounded, so that holding many scenarios never holds many blocks.
SPARE_BYTES = 16 * 2**20
SPARE_BLOCKS = 4
_SPARE: dict = {}
CHUNK_STEPS = 1_000_000  #: a long run is taken in chunks of this many steps (same bits as one call)
PROGRESS_STEPS = 5_000_000  #: runs of at least this many steps show a progress bar (on a terminal)


def _progress(total, show):
    import sys

    if not show or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="step", unit_scale=True, desc="simulating", leave=False)


def _log_layout(M, nc):
    """``(size, [(start, stop, shape or None), ...])``: where :func:`_log_arrays` cuts its block."""
    cuts = []
    i = 0
    for width in (*(w for _, w in LOG), nc):
        cuts.append((i, i + width * M, None if width == 1 and i == 0 else (M, width)))
        i += width * M
    return i, cuts


def _log_arrays(M, nc, layout=None):
    """The logs, (M,) t and (M, 4) x, r, (M, 2) u, f, (M, 4) y, (M, nc) controller state: views of
    one block. One block instead of seven: glibc's malloc then keeps the memory of the previous
    run's block for the next instead of returning it to the system and faulting fresh pages in
    (about 0.25 ms, 20 %, of a 10 s run at 1 kHz). ``layout``: :func:`_log_layout` ``(M, nc)``."""
    size, cuts = _log_layout(M, nc) if layout is None else layout
    block = np.empty(size)
    return [block[a:b] if shape is None else block[a:b].reshape(shape) for a, b, shape in cuts]


def simulate(scenario, *, engine: str = "compiled", throw: bool = True, progress: bool = False) -> Result:
    """Run a :class:`~kneelab.scenario.Scenario`; returns a :class:`~kneelab.result.Result`.

    A run that diverges (a non-finite state or |qd| > ``scenario.max_velocity``) stops there.
    With ``throw=True`` (default) that raises :class:`SimulationError` (its ``.result`` holds
    what was computed); with ``throw=False`` it is recorded in ``result.success``/``message``.
    ``progress=True`` shows a progress bar on a terminal for long runs. ``engine``: ``"compiled"``
    (default; ``"auto"`` is the same) or ``"python"``, the same loop as plain Python calling the
    kernels' Python functions, for a debugger (module doc); under ``NUMBA_DISABLE_JIT=1`` always
    the Python engine.
    """
    if engine == "compiled" or engine == "auto":
        compiled = True
    elif engine == "python":
        compiled = False
    else:
        raise ConfigError(f"engine = {brief(engine)} is not allowed; use one of {', '.join(map(repr, ENGINES))}")
    if compiled and codegen.jit_disabled():  # NUMBA_DISABLE_JIT=1: nothing compiles, the Python engine runs
        compiled = False
    engine = "compiled" if compiled else "python"
    _check_scenario(scenario)
    sc = scenario
    p, mod = _engine(sc) if compiled else _python_engine(sc)
    M = p.rows
    size = p.log_layout[0]
    logs = _SPARE.pop(size, None)  # atomic: no other thread gets the same block
    if logs is None or sys.getrefcount(logs) > 2:  # a Result (or a view of it) still uses it: a new one
        logs = np.empty(size)
    acc = np.empty(NACC)
    out_x = np.empty(4)
    cs = p.cs0.copy()
    cu = p.cs0.copy()
    ss = p.ss0.copy()
    rs = np.empty(WORDS, dtype=np.uint64)  # the run's random stream (run seeds it at k = 0)
    carry = np.empty(10)
    fn = mod.run
    N = p.n_steps
    every = p.every
    seed = p.seed32
    if compiled and N < CHUNK_STEPS and not (progress and N >= PROGRESS_STEPS):  # one call, no progress bar
        with _kernels_raise(sc):
            rows, fail = fn(*_run_args(p, cs, cu, ss, rs, seed, every, 0, N + 1, carry, 0, logs, M, acc, out_x))
    else:
        chunk = CHUNK_STEPS if compiled else 2_000
        bar = _progress(N, progress and N >= PROGRESS_STEPS)
        rows, fail, k0 = 0, -1, 0
        # errstate: run as Python under NUMBA_DISABLE_JIT, the random stream's uint64 arithmetic (modulo
        # 2^64 by design) would warn of its wrap-around; compiled, nothing warns
        try:
            with np.errstate(over="ignore"), _kernels_raise(sc, compiled):
                while k0 <= N and fail < 0:
                    k1 = min(k0 + chunk, N + 1)
                    rows, fail = fn(*_run_args(p, cs, cu, ss, rs, seed, every, k0, k1, carry, rows, logs, M, acc,
                                               out_x))
                    if bar is not None:
                        bar.update(k1 - k0)
                    k0 = k1
        finally:
            if bar is not None:
                bar.close()
    if fail < 0:
        success, message, ft, fx = True, p.completed, None, None
    else:
        success, ft, fx = False, float(acc[A_FAIL_T]), out_x.copy()
        message = _divergence_message(sc, ft, fx)
    # the arrays are views of `logs`, made when first read; the metrics too (from acc)
    result = Result._from_log(logs, p.log_layout, rows, acc, success=success, message=message, engine=engine,
                              state_names=p.state_names, failure_time=ft, failure_state=fx, scenario=sc)
    if logs.nbytes <= SPARE_BYTES:  # the next simulate() of this size writes into it if this result is gone by then
        if len(_SPARE) >= SPARE_BLOCKS:
            _SPARE.clear()
        _SPARE[size] = logs
    if throw and not success:
        raise SimulationError(f"{sc.name}: {message}", result)
    return result


def seed32_of(sc) -> int:
    from ..scenario import seed32

    return seed32(sc.seed)


def _show(v) -> str:
    """A bad value for a one-line message: its repr, cut to about 80 characters."""
    return brief(v, 80)


def _numbers(val, what: str, fix: str) -> np.ndarray:
    """``val`` as a float64 array, or a one-line ConfigError naming ``what``: not numbers, ragged
    lists, booleans."""
    if val is None or isinstance(val, (str, bytes, dict, set)):
        raise ConfigError(f"simulate_batch: {what} = {_show(val)} is not an array of numbers; {fix}")
    try:
        a = np.asarray(val)
    except (ValueError, TypeError):
        a = None
    if a is None or (a.dtype == object and a.ndim >= 1 and len({np.ndim(v) for v in a.ravel()}) > 1) or (
            a.dtype == object and any(isinstance(v, (list, tuple, np.ndarray)) for v in a.ravel())):
        raise ConfigError(f"simulate_batch: {what} = {_show(val)} is ragged (its rows differ in length); {fix}")
    if a.dtype.kind == "b" or (a.dtype == object and any(isinstance(v, (bool, np.bool_)) for v in a.ravel())):
        raise ConfigError(f"simulate_batch: {what} = {_show(val)} holds booleans, not numbers; {fix}")
    if a.dtype.kind not in "iufO":
        raise ConfigError(f"simulate_batch: {what} = {_show(val)} is not an array of numbers; {fix}")
    if a.dtype.kind == "O":
        try:
            a = a.astype(np.float64)
        except (ValueError, TypeError, OverflowError):
            raise ConfigError(f"simulate_batch: {what} = {_show(val)} is not an array of numbers; {fix}") from None
    return a.astype(np.float64, copy=False)


def _per_run(a, n, size, key):
    if a.ndim == 1 and size > 1:
        a = np.repeat(a[:, None], size, axis=1) if a.shape[0] == n else a
    if a.ndim == 1 and size == 1:
        a = a[:, None]
    if a.shape != (n, size):
        alt = f" or ({n},)" if size > 1 and size <= 2 else ""
        raise ConfigError(f"simulate_batch: {key} has shape {a.shape}; give an array of shape ({n}, {size}){alt}, one row per run")
    return a


def _check_seeds(seeds) -> np.ndarray:
    """``seeds`` as int64, each a whole number from 0 to 2^63 - 1 (what ``Scenario.seed`` takes)."""
    fix = "give one whole number from 0 to 2^63 - 1 per run, e.g. seeds=numpy.arange(n)"
    if isinstance(seeds, (str, bytes, dict, set)) or np.ndim(seeds) != 1:
        raise ConfigError(f"simulate_batch: seeds = {_show(seeds)} is not a 1-D list of seeds; {fix}")
    if not isinstance(seeds, np.ndarray):  # a list: look at each item (numpy would turn True into 1, 2**64 into an object)
        for i, v in enumerate(seeds):
            if isinstance(v, (bool, np.bool_)):
                raise ConfigError(f"simulate_batch: seeds[{i}] = {_show(v)} is a boolean, not a seed; {fix}")
            if not isinstance(v, (int, np.integer)):
                raise ConfigError(f"simulate_batch: seeds[{i}] = {_show(v)} is not a whole number; {fix}")
            if not 0 <= int(v) < 2**63:
                raise ConfigError(f"simulate_batch: seeds[{i}] = {_show(int(v))} is out of range; {fix}")
        return np.array([int(v) for v in seeds], dtype=np.int64)
    a = seeds
    if a.size == 0:
        return np.zeros(0, dtype=np.int64)
    if a.dtype.kind == "b":
        raise ConfigError(f"simulate_batch: seeds = {_show(seeds)} are booleans, not seeds; {fix}")
    if a.dtype.kind in "iu":
        bad = np.flatnonzero((a < 0) | (a >= 2**63)) if a.dtype.kind == "i" else np.flatnonzero(a >= np.uint64(2**63))
        if bad.size:
            i = int(bad[0])
            raise ConfigError(f"simulate_batch: seeds[{i}] = {_show(int(a[i]))} is out of range; {fix}")
        return a.astype(np.int64)
    if a.dtype == object:
        return _check_seeds(list(a))
    raise ConfigError(f"simulate_batch: seeds = {_show(seeds)} ({a.dtype} values) are not whole numbers; {fix}")


_SEED32: dict = {}  #: seed -> seed32(seed) (a SeedSequence costs ~6 us; tuning and benchmarks reuse seeds)


def _seed32_cached(seed: int, seed32) -> int:
    v = _SEED32.get(seed)
    if v is None:
        if len(_SEED32) >= 1 << 16:
            _SEED32.clear()
        v = _SEED32[seed] = seed32(seed)
    return v


def _plant_bounds():
    """``(low, high)`` per plant key: LegParams' accepted ranges (kneelab.model.params)."""
    from ..model import params as mp

    low = dict(getattr(mp, "MIN_VALUE", {}))
    high = dict(getattr(mp, "MAX_VALUE", {}))
    for k in ("m1", "m2", "I1", "I2", "L1", "L2", "r1", "r2"):  # if model/params.py has none: the documented ones
        low.setdefault(k, 0.0)
        high.setdefault(k, 1e4 if k[0] in "mI" else 10.0)
    low.setdefault("g", 0.0)
    high.setdefault("g", 100.0)
    return low, high


def simulate_batch(scenario, params: dict | None = None, plant: dict | None = None, seeds=None) -> BatchResult:
    """Run ``scenario`` n times in parallel on all cores with per-run values; no Python per run.

    * ``params``: controller fields by name, e.g. ``{"gains": (n, 4), "gamma": (n, 2)}``; a
      per-joint field also takes (n,) for both joints. Only numeric fields can vary.
    * ``plant``: plant parameters by name (``m1 ... g``), each (n,): the simulated leg of run i
      (the controller keeps its nominal model). Each value must be in the range
      :class:`~kneelab.model.LegParams` accepts (masses up to 1e4 kg, lengths up to 10 m, ...).
    * ``seeds``: (n,) whole numbers from 0 to 2^63 - 1; run i is then exactly
      ``simulate(scenario.replace(seed=seeds[i]))``.
      Without it, run i uses seed ``scenario.seed`` when nothing random is on, and otherwise the
      documented child seeds ``numpy.random.SeedSequence(scenario.seed).generate_state(n)``.

    Bad input raises :class:`~kneelab.errors.ConfigError` with a one-line message naming the
    argument. Returns a :class:`~kneelab.result.BatchResult`; a diverged run is recorded, never raised.
    Under ``NUMBA_DISABLE_JIT=1`` the runs are the Python engine's, one after another (the same numbers).
    """
    from ..model._kernels import PLANT_KEYS
    from ..model.params import FIELDS_DOC
    from ..scenario import seed32

    _check_scenario(scenario)
    sc = scenario
    ctrl = sc.controller
    specs = {f.name: f.metadata["spec"] for f in spec_fields(ctrl)}
    numeric = [k for k, sp in specs.items() if sp.numeric]
    given = {}
    for name, d in (("params", params), ("plant", plant)):
        if d is None:
            d = {}
        if not hasattr(d, "items") or not hasattr(d, "keys"):
            eg = "params={'gains': numpy.full((n, 4), 9.0)}" if name == "params" else "plant={'m2': numpy.linspace(2, 3, n)}"
            raise ConfigError(f"simulate_batch: {name} = {_show(d)} is not a dict; give a dict of per-run arrays by name, e.g. {eg}")
        given[name] = dict(d)
    params, plant = given["params"], given["plant"]
    for key in params:
        if key not in specs:
            raise ConfigError(f"simulate_batch: params[{_show(key)}]: controller {ctrl.type_name!r} has no key {_show(key)}; "
                              f"use one of its numeric keys: {', '.join(numeric) or 'none'}")
        if not specs[key].numeric:
            raise ConfigError(f"simulate_batch: params[{key!r}]: controller.{key} is not numeric and cannot vary per run; "
                              "make one scenario per value")
    for key in plant:
        if key not in PLANT_KEYS:
            raise ConfigError(f"simulate_batch: plant[{_show(key)}]: the plant has no parameter {_show(key)}; "
                              f"use one of {', '.join(PLANT_KEYS)}")
    arrays = {}
    for name, d in (("params", params), ("plant", plant)):
        for key, val in d.items():
            what = f"{name}[{key!r}]"
            shape = f" or (n, {specs[key].size})" if name == "params" and specs[key].size > 1 else ""
            fix = f"give one value per run (an array of shape (n,){shape})"
            a = _numbers(val, what, fix)
            if a.ndim == 0:
                raise ConfigError(f"simulate_batch: {what} = {_show(val)} is a single number; {fix}")
            arrays[what] = a
    seeds_given = None if seeds is None else _check_seeds(seeds)
    sizes = {what: a.shape[0] for what, a in arrays.items()}
    if seeds_given is not None:
        sizes["seeds"] = seeds_given.shape[0]
    if not sizes:
        raise ConfigError("simulate_batch: nothing says how many runs; give params, plant or seeds (e.g. seeds=numpy.arange(n))")
    if len(set(sizes.values())) > 1:
        shown = ", ".join(f"{w} {v}" for w, v in sizes.items())
        raise ConfigError(f"simulate_batch: the per-run arrays disagree on the number of runs ({shown if len(shown) <= 160 else shown[:160] + '…'}); "
                          "give every array in params, plant and seeds the same first dimension")
    n = next(iter(sizes.values()))
    if n < 1:
        raise ConfigError("simulate_batch: zero runs; give at least one value per array (e.g. seeds=[0])")
    p = _packed(sc)
    lay = type(ctrl).layout()
    pc = np.tile(p.pc, (n, 1))
    for key in params:
        spec = specs[key]
        what = f"params[{key!r}]"
        a = _per_run(arrays[what], n, spec.size, what)
        try:
            spec.check_array(a, what)
        except ConfigError as e:
            m = str(e).replace("\n", " ")
            raise ConfigError(f"simulate_batch: {m if len(m) <= 200 else m[:200] + '…'}; give values in the key's range "
                              "(docs/scenario-files.md)") from None
        pc[:, lay[key]] = a
    if params and ctrl.derived_names:  # the per-run constants of the swept values (p.pc has the scenario's)
        type(ctrl).derive(pc, sc.control_period)
    pp = np.tile(p.pp, (n, 1))
    low, high = _plant_bounds()
    for key in plant:
        what = f"plant[{key!r}]"
        a = _per_run(arrays[what], n, 1, what)[:, 0]
        bad = ~np.isfinite(a) | (a > high[key]) | ((a < 0) if key == "g" else ((a <= 0) | (a < low[key])))
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            rng = f"from {low[key]:g} to {high[key]:g}" if key == "g" else f"above 0 (at least {low[key]:g}) and at most {high[key]:g}"
            raise ConfigError(f"simulate_batch: {what}[{i}] = {_show(float(a[i]))} is not a physical value; give the "
                              f"{FIELDS_DOC[key].split(' [')[0]}, {rng}")
        pp[:, PLANT_KEYS.index(key)] = a
    for r, L in ((6, 4), (7, 5)):
        over = np.flatnonzero(pp[:, r] > pp[:, L])
        if over.size:
            i = int(over[0])
            raise ConfigError(f"simulate_batch: plant: {PLANT_KEYS[r]} exceeds {PLANT_KEYS[L]} in run {i} ({PLANT_KEYS[r]} = "
                              f"{pp[i, r]:g} m, {PLANT_KEYS[L]} = {pp[i, L]:g} m); give {PLANT_KEYS[r]} <= {PLANT_KEYS[L]}: the centre "
                              "of mass must lie on the link")
    if seeds_given is None:
        if sc.sensors.random:
            seeds_int = np.random.SeedSequence(sc.seed).generate_state(n, np.uint32).astype(np.int64)
        else:
            seeds_int = np.full(n, sc.seed, dtype=np.int64)
    else:
        seeds_int = seeds_given
    if seeds_given is None and not sc.sensors.random:
        seeds32 = np.full(n, p.seed32, dtype=np.uint32)
    else:
        seeds32 = np.array([_seed32_cached(int(s), seed32) for s in seeds_int.tolist()], dtype=np.uint32)
    out = np.empty((n, NACC))
    mod = _engine(sc)[1]
    args = (np.ascontiguousarray(pp), np.ascontiguousarray(pc), p.cs0, p.pr, p.ps, p.ss0, *p.pds, p.x0, *p.args, seeds32,
            out)  # the template's ``def batch``
    if codegen.jit_disabled():  # NUMBA_DISABLE_JIT=1: the Python engine's batch, one run after another
        with np.errstate(over="ignore"), _kernels_raise(sc, False):  # the stream's uint64 arithmetic wraps by design
            mod.batch(*args)
    else:
        # one run at a time per thread (numba's default hands each thread an equal share up front): a
        # thread that is slowed, or whose runs diverge early, leaves the rest to the others
        import numba

        _load_batch_run(mod, sc, p)
        # compiled (or loaded) here, for these arguments' types, under the engine's compile lock
        codegen.compile_under_lock(mod.batch, mod.__name__, tuple(mod.batch.typeof_pyval(a) for a in args))
        old_chunk = numba.set_parallel_chunksize(1)
        try:
            with _kernels_raise(sc):
                mod.batch(*args)
        finally:
            numba.set_parallel_chunksize(old_chunk)
    st = stats(out)
    ft = out[:, A_FAIL_T].copy()
    ok = np.isnan(ft)
    for v in st.values():
        v[~ok] = np.nan
    return BatchResult(
        success=ok, failure_time=ft, rms_error=st["rms_error"], max_abs_error=st["max_abs_error"],
        rms_knee_error=st["rms_knee_error"], rms_torque=st["rms_torque"], rms_torque_rate=st["rms_torque_rate"],
        saturated_fraction=st["saturated_fraction"], seeds=seeds_int,
        params={k: np.asarray(v) for k, v in params.items()}, plant={k: np.asarray(v) for k, v in plant.items()},
        scenario=sc, rerun=simulate,  # BatchResult.result(i) re-runs member i
    )


CSV_CHARS = 25  #: the most characters a number takes in result.csv: "%.17g" (e.g. -1.2345678901234567e-05) and a separator


def memory_estimate(scenario, csv: bool = False) -> int:
    """An upper bound of the peak memory [bytes] of ``simulate(scenario)``: its log block (one double
    per logged number, :func:`_log_layout`) and its small arrays. With ``csv``, of writing the
    result's CSV text too (``kneelab simulate``): ``Result.table()``'s copy of every column
    (8 bytes a number) and the text twice, at up to :data:`CSV_CHARS` characters a number
    (``np.savetxt``'s ``StringIO`` buffer and ``getvalue()``'s copy, or that text and its UTF-8
    bytes), plus a gait reference's ``percent`` column and its temporaries."""
    _check_scenario(scenario)
    from ..result import CSV_COLUMNS, MEASURED_COLUMNS

    rows = scenario.n_log_rows
    nc = len(scenario.controller.state_names)
    logs = rows * (LOG_ROW_DOUBLES + nc) * 8 + 64 * 1024
    if not csv:
        return int(logs)
    gait = getattr(scenario.reference, "cycle_period", None) is not None
    truth = 2 * (getattr(scenario.reference, "speed_profile", None) is not None)  # phase, speed (docs/phase.md)
    cols = len(CSV_COLUMNS) + nc + len(MEASURED_COLUMNS) + gait + truth
    return int(logs + rows * cols * (8 + 2 * CSV_CHARS) + rows * 24 * (gait + truth))


__all__ = ["ENGINES", "engine_module", "memory_estimate", "simulate", "simulate_batch"]

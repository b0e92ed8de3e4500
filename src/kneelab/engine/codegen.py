"""Assemble an engine from component kernels: render the loop's template (:mod:`.loop_template`, a
real Python module) with them through the one generator (:func:`.generate.render`, which the
runtime's tick uses too), write the result once to a cache folder, import it, and let numba
compile (and cache) it. The generated module imports each kernel by module and name; only a
kernel without an importable name (a closure a factory made) is looked up, by its key, in
:data:`.generate.KERNELS` (:func:`.generate.kernel_binding`).

Why source generation: numba specialises a function on the *identity* of a jitted function
passed to it as an argument, and such a specialisation cannot be cached, so every process would
pay about a second of compilation per component combination. A generated module that names its
kernels as globals is an ordinary cacheable numba function: the second process loads it from
disk. The module's name is a hash of the kernels' identities and of the source files they and the
loop can reach, the template's text included (:func:`reach_hash`, :func:`loop_hash`), so an edited
kernel, helper or template gets a new engine and a stale cache is never used, while an edit elsewhere (a report, the CLI, a docstring in
another module) recompiles nothing.

The cache folder is ``$KNEELAB_CACHE_DIR`` or ``$XDG_CACHE_HOME/kneelab`` (default
``~/.cache/kneelab``), falling back to the temporary directory if that is not writable.

Three builds of an engine (:func:`build` picks one; all give the same bits):

* fast, when every kernel is kneelab's own: each kernel is compiled *as part of* ``run``
  (:func:`inline_copy`) and ``run`` is compiled without numba's reference counting
  (:data:`FAST_RUN_OPTIONS`);
* inline, when a kernel comes from outside kneelab: the same inlining, with reference counting.
  Not the fast build, because numba compiles everything a function calls under that function's
  reference-counting switch and files the result (or the typing failure) under the callee
  alone: a user's helper would then keep a version compiled without reference counting, or a
  cached failure (an allocating helper), for every later caller, inside and outside kneelab;
* safe: the kernels called as they are, with reference counting. :func:`build` falls back to it
  when the first choice does not compile (and remembers that in the cache folder).

Without the fast build's switch (numba lacks it), kneelab's own kernels get the inline build.
Knee-only mode and "a control sample at every step" are compiled in (``KNEE``, ``NSUB1``), so
they are part of an engine's key.

Where the generated source lives: :func:`cache_dir` (``<cache folder>/engines/``) holds

* ``kneelab_engine_<digest>.py``: a compiled engine (``run``, ``batch``, ``measure``, ``advance``,
  ``seed``), next to numba's cache of it in ``__pycache__/``;
* ``kneelab_pyengine_<digest>.py``: the same loop for ``engine="python"`` (:func:`python_engine`):
  the same text (line for line) with each ``@njit`` line commented out and each kernel slot bound
  to the kernel's Python function (``kernel.py_func``). Nothing in it is compiled, so numba
  caches nothing for it;
* ``kneelab_tick_<digest>.py``: the runtime's per-tick function (:mod:`kneelab.runtime.tick`).

``<digest>`` is a hash of the kernels' keys (:func:`kernel_key`) and of the build;
``kneelab.engine.engine_module(scenario, engine=...).__file__`` names a scenario's file. The
first line of each file (``Key: ...``) says which kernels it was made from.

Stepping into a kernel: run ``kneelab.simulate(scenario, engine="python")`` with a
``breakpoint()`` in the kernel's source (the compiled engine cannot compile ``breakpoint()``:
take it out again afterwards), or step from the loop (``CTRL(...)``, ``SENS(...)``, ...) with
pdb. The helpers a kernel calls (``kneelab.kernels.terms``, ``standard_normal``, ...) and the
loop's own (``accel``, ``resolve``, ...) stay compiled; with ``NUMBA_DISABLE_JIT=1`` in the
environment (read by numba at import) nothing is compiled at all: ``@njit`` returns the plain
function, :func:`build` gives the Python engine, and every engine (``simulate``, a serial
``simulate_batch``, the runtime's tick) runs as Python, giving the same numbers.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
from pathlib import Path

from numba.core import config as _numba_config
from numba.core.compiler import Compiler as _Compiler

from ..errors import ConfigError
from ..model._kernels import NPACK
from ..contract import own_kernel
from . import generate, template

#: how a generated module binds a kernel (kneelab.engine.generate's, named here too)
inline_copy = generate.inline_copy
python_function = generate.python_function

_MODULES: dict[str, object] = {}
_SOURCE_HASH: dict[str, str] = {}


def _file_hash(path: str | None) -> str:
    if path is None:
        return "nofile"
    if path not in _SOURCE_HASH:
        try:
            data = Path(path).read_bytes()
        except OSError:
            data = path.encode()
        _SOURCE_HASH[path] = hashlib.sha256(data).hexdigest()[:16]
    return _SOURCE_HASH[path]


#: top-level packages whose code a kernel may reach but that kneelab does not hash: numba keys its
#: cache on its own version, and these change only with an installed version (numba's own
#: cache index then sees a new interpreter environment or source stamp)
_NOT_HASHED = frozenset({"numba", "numpy", "llvmlite", "math", "cmath", "builtins", "operator", "scipy", "typing",
                         "collections", "functools", "abc", "enum", "dataclasses", "inspect"})


def _hashed_module(mod) -> str | None:
    """The source file of a module a kernel reaches, or None for one that is not hashed."""
    name = getattr(mod, "__name__", None) or ""
    if name.split(".")[0] in _NOT_HASHED or name.startswith("kneelab_"):  # generated modules: their text is their key
        return None
    f = getattr(mod, "__file__", None)
    return f if f and f.endswith(".py") else None


def _reach(py, files: dict, seen: set, depth: int = 0) -> None:
    """Collect into ``files`` (path -> hash) the source file of the Python function ``py`` and of
    every module whose code it can reach: the numba functions it calls (by a global, a closure cell
    or a default argument), recursively, and every module it names (all of that module's code
    counted, since ``module.helper`` may be any of it). Numba compiles what a kernel calls into the
    kernel's machine code, and its own cache watches only the caller's file: so these files, and
    only these, are what an engine's key must hash (an unrelated edit recompiles nothing)."""
    if id(py) in seen or depth > 40:
        return
    seen.add(id(py))
    mod = sys.modules.get(getattr(py, "__module__", None) or "")
    if mod is not None and _hashed_module(mod) is None and not getattr(mod, "__name__", "").startswith("kneelab_"):
        return  # numba's, numpy's, the standard library's
    try:
        f = inspect.getsourcefile(py)
    except TypeError:
        f = None
    if f is not None and not (getattr(mod, "__name__", "") or "").startswith("kneelab_"):
        files.setdefault(f, _file_hash(f))
    code = getattr(py, "__code__", None)
    if code is None:
        return
    g = getattr(py, "__globals__", {})
    values = [cell.cell_contents for cell in (py.__closure__ or ()) if _filled(cell)]
    values += list(py.__defaults__ or ())
    stack = [code]
    while stack:
        c = stack.pop()
        values += [g[n] for n in c.co_names if n in g]
        stack.extend(k for k in c.co_consts if inspect.iscode(k))
    for v in values:
        _reach_value(v, files, seen, depth)


def _filled(cell) -> bool:
    try:
        _ = cell.cell_contents
    except ValueError:
        return False
    return True


def _reach_value(v, files: dict, seen: set, depth: int) -> None:
    if getattr(v, "py_func", None) is not None:  # a numba dispatcher
        _reach(v.py_func, files, seen, depth + 1)
    elif inspect.isfunction(v):
        _reach(v, files, seen, depth + 1)
    elif inspect.ismodule(v):
        f = _hashed_module(v)
        if f is None or id(v) in seen:
            return
        seen.add(id(v))
        files.setdefault(f, _file_hash(f))
        for item in list(vars(v).values()):
            if getattr(item, "__module__", None) == v.__name__ and (inspect.isfunction(item) or hasattr(item, "py_func")):
                _reach_value(item, files, seen, depth + 1)
    elif isinstance(v, tuple):
        for x in v:
            _reach_value(x, files, seen, depth + 1)


def reach_hash(*functions) -> str:
    """One hash of the source files the given functions (kernels, or a generated loop's helpers)
    can reach (:func:`_reach`), in a stable order."""
    files: dict = {}
    seen: set = set()
    for fn in functions:
        _reach_value(fn, files, seen, 0)
    h = hashlib.sha256()
    for path in sorted(files):
        h.update(Path(path).name.encode())
        h.update(files[path].encode())
    return h.hexdigest()[:16]


def loop_hash() -> str:
    """:func:`reach_hash` of the generated loop's own helpers (what :mod:`.loop_template` imports: the
    plant's kernels, the solver, the random stream, the layout's indices) and of the template's
    text, the generator (:mod:`.generate`) and this module: part of every engine's and tick
    module's key, so that an edited template or helper recompiles them and an edited report, CLI
    or docstring elsewhere does not."""
    key = "<loop>"
    if key not in _SOURCE_HASH:
        from .. import layout
        from ..model import _kernels as plant
        from . import _core, rng

        # layout: the generated module names its indices (A_FAIL_T, LOG_X, ...) and numba compiles their values in
        _SOURCE_HASH[key] = (reach_hash(plant, _core, rng, layout) + _file_hash(str(template.PATH))
                             + _file_hash(generate.__file__) + _file_hash(__file__))
    return _SOURCE_HASH[key]


def jit_disabled() -> bool:
    """Whether numba compiles nothing (``NUMBA_DISABLE_JIT=1``): ``@njit`` then returns the
    function itself, and every engine runs as Python (module doc)."""
    return bool(_numba_config.DISABLE_JIT)


def _value_text(v, depth: int = 0) -> str | None:
    """What numba freezes of a value a kernel reads (a closure cell or a global), as text: numbers,
    strings, None, numpy scalars and arrays (by their bytes), tuples of these, and other kernels
    (by their key). None for what numba does not freeze as a value (modules, classes, functions)."""
    import numpy as np

    if isinstance(v, (bool, int, float, complex, str, bytes, type(None), np.generic)):
        return f"{type(v).__name__}:{v!r}"
    if isinstance(v, np.ndarray):
        return f"array:{v.dtype.str}{v.shape}:{hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()[:16]}"
    if isinstance(v, tuple):
        items = [_value_text(x, depth) for x in v]
        return None if any(x is None for x in items) else "(" + ",".join(items) + ")"
    if depth < 4 and getattr(v, "py_func", None) is not None and hasattr(v, "signatures"):
        return "kernel:" + kernel_key(v, "helper", depth + 1)
    return None


def frozen_values(py, depth: int = 0) -> str:
    """A digest of the values a kernel's Python function reads that its source does not say: its
    closure's cells and the module globals it names (numba compiles them in as constants). Two
    kernels from one factory (``make(0.0)``, ``make(5.0)``), or a global computed at import, then
    get keys of their own, so that neither runs the other's compiled engine."""
    parts = []
    code = py.__code__
    for name, cell in zip(code.co_freevars, py.__closure__ or (), strict=False):
        try:
            parts.append(f"{name}={_value_text(cell.cell_contents, depth)}")
        except ValueError:  # an empty cell
            parts.append(f"{name}=<empty>")
    g = getattr(py, "__globals__", {})
    seen = set()
    stack = [code]
    while stack:  # the globals of the function and of the code objects nested in it
        c = stack.pop()
        for name in c.co_names:
            if name in g and name not in seen:
                seen.add(name)
                t = _value_text(g[name], depth)
                if t is not None:
                    parts.append(f"{name}:{t}")
        stack.extend(k for k in c.co_consts if inspect.iscode(k))
    return hashlib.sha256("|".join(sorted(parts)).encode()).hexdigest()[:12] if parts else "-"


_KEYS: dict = {}  #: id(kernel) -> (kernel, key): a kernel's values are frozen at its first compile


def kernel_key(kernel, what: str, depth: int = 0) -> str:
    """A stable key for a kernel: module, qualified name, a hash of its module's source, and
    :func:`frozen_values` (the closure's and the globals' values numba compiles in)."""
    hit = _KEYS.get(id(kernel))
    if hit is not None and hit[0] is kernel:
        return hit[1]
    py = getattr(kernel, "py_func", None)
    if py is None and inspect.isfunction(kernel) and jit_disabled():  # @njit returned the function itself
        py = kernel
    elif py is None or not hasattr(kernel, "signatures"):
        raise ConfigError(
            f"the {what} kernel {kernel!r} is not a numba @njit function; decorate it with @numba.njit "
            "(see docs/architecture.md)"
        )
    mod = py.__module__ or "?"
    key = f"{mod}:{py.__qualname__}:{reach_hash(py)}:{frozen_values(py, depth)}"
    if len(_KEYS) > 4096:
        _KEYS.clear()
    _KEYS[id(kernel)] = (kernel, key)
    return key


def cache_dir() -> Path:
    env = os.environ.get("KNEELAB_CACHE_DIR")
    if env:
        base = Path(env)
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "kneelab"
    for cand in (base, Path(tempfile.gettempdir()) / f"kneelab-{os.getuid() if hasattr(os, 'getuid') else 'user'}"):
        d = cand / "engines"
        try:
            d.mkdir(parents=True, exist_ok=True)
            probe = d / f".probe-{os.getpid()}"
            probe.write_bytes(b"")
            probe.unlink()
            return d
        except OSError:
            continue
    raise ConfigError(f"no writable cache folder for the compiled engine; set KNEELAB_CACHE_DIR to a writable folder (tried {base})")


#: The extra numba options of ``run`` in the fast build (the template's ``RUN_OPTIONS`` slot), and
#: the one place kneelab uses ``_nrt``:
#: numba's (underscored, so unofficial) switch for its reference counting. Without it the arrays
#: the loop is handed are not reference-counted around the kernels' work on them (3-9 % of a run
#: with noisy sensors, nothing measurable with perfect ones); the loop allocates nothing, and
#: kneelab's kernels do not either. Only for kneelab's own kernels (module doc); if such a build
#: does not compile, :func:`build` falls back to the safe one.
FAST_RUN_OPTIONS = {"_nrt": False}


class NoAliasCompiler(_Compiler):
    """numba's compiler (through its public ``pipeline_class`` option) with the one flag numba
    itself sets for its parallel loops: every pointer argument is ``noalias`` (C's ``restrict``).
    Every build compiles ``run`` with it, and run's callers keep that promise: no two of its array
    arguments share memory that the loop writes (:func:`kneelab.simulate` and ``batch`` hand it
    fresh arrays). LLVM then keeps the packed parameters (``pc``, ``pr``, ``pd<i>``, ...) in
    registers across the loop's stores to the logs and the components' state instead of loading
    them again at every step: about 6 % of a run (benchmarks/bench_engine.py)."""

    def define_pipelines(self):
        flags = self.state.flags
        if hasattr(flags, "noalias"):  # a numba without the flag compiles run as it would anyway
            flags.noalias = True
        return super().define_pipelines()



def _fast_supported() -> bool:
    """Whether this numba knows the option of :data:`FAST_RUN_OPTIONS`."""
    try:
        from numba.core.cpu import CPUTargetOptions
    except ImportError:  # pragma: no cover - another numba layout
        return False
    return all(hasattr(CPUTargetOptions, k) for k in FAST_RUN_OPTIONS)


_own = own_kernel  #: kneelab.contract.own_kernel


#: numba options of a kernel that compiling it as part of ``run`` keeps as they are (``run``
#: has error_model="numpy"; an unset error_model is inherited from the caller anyway)
_INLINE_SAFE = {
    "nopython": lambda v: v is True,
    "boundscheck": lambda v: not v,
    "error_model": lambda v: v == "numpy",
    "nogil": lambda v: True,
    "inline": lambda v: True,
    "no_cpython_wrapper": lambda v: True,
    "no_cfunc_wrapper": lambda v: True,
}


def inlinable(kernel) -> bool:
    """Whether compiling ``kernel`` as part of ``run`` changes nothing but speed: a plain
    ``@njit`` function whose options are run's (not fastmath, not error_model="python", ...)."""
    try:
        from numba.core.compiler import Compiler
        from numba.core.registry import CPUDispatcher
    except ImportError:  # pragma: no cover
        return False
    if not isinstance(kernel, CPUDispatcher) or getattr(kernel, "locals", None):
        return False
    if getattr(getattr(kernel, "_compiler", None), "pipeline_class", None) is not Compiler:
        return False
    opts = getattr(kernel, "targetoptions", None)
    if not isinstance(opts, dict):
        return False
    return all(k in _INLINE_SAFE and _INLINE_SAFE[k](v) for k, v in opts.items())


#: a template line ``f1, f2 = DIST(t, q1, q2, v1, v2)`` written out (:func:`.generate.expand_dist`)
_expand_dist = generate.expand_dist


def render(ctrl_key: str, ref_key: str, sens_key: str, dist_keys: list[str], key: str, *, knee: bool = False,
           nsub1: bool = False, inline: tuple = (), run_options: dict | None = None, python: bool = False,
           kernels: tuple | None = None) -> str:
    """The engine's source: :mod:`.loop_template` rendered by :func:`.generate.render`. ``kernels``:
    the kernel objects of the keys (controller, reference, sensor, then the disturbances), each
    bound by module and name or, without one, registered under its key
    (:func:`.generate.kernel_binding`); without ``kernels`` every slot looks its key up.
    ``inline[i]``: whether kernel i is compiled as part of ``run``; ``run_options``: extra numba
    options of ``run``. ``python``: the Python engine's source instead (:func:`python_engine`):
    every slot is bound to the kernel's Python function and every ``@njit`` line is a comment,
    so that the lines are those of the compiled engine and nothing is compiled."""
    keys = [ctrl_key, ref_key, sens_key, *dist_keys]
    n = len(dist_keys)
    inline = tuple(inline) + (False,) * (3 + n - len(inline))
    objs = tuple(kernels) if kernels is not None else (None,) * len(keys)
    if len(objs) != len(keys):
        raise ValueError(f"render: {len(objs)} kernels for {len(keys)} keys")

    def bind(i, slot):
        wrap = "python" if python else ("inline" if inline[i] else None)
        return generate.kernel_binding(slot, objs[i], keys[i], wrap)

    dist = [line for i in range(n) for line in bind(3 + i, f"D{i}")]
    slots = {"CTRL": bind(0, "CTRL"), "REF": bind(1, "REF"), "SENS": bind(2, "SENS"), "DIST": dist, "PLANT": [],
             "KNEE": [f"KNEE = {bool(knee)}"], "NSUB1": [f"NSUB1 = {bool(nsub1)}"],
             "RUN_OPTIONS": [f"RUN_OPTIONS: dict = {dict(run_options or {})!r}"]}
    return generate.render(
        template.MODULE, f"Generated by kneelab.engine.codegen from {template.MODULE}; do not edit. Key: {key}",
        slots=slots, args={"PD": [f"pd{i}" for i in range(n)]},
        exprs={"PLANT": lambda arg: "(" + ", ".join(f"{arg}[{i}]" for i in range(NPACK)) + ")"},
        n_dist=n, python=python)


BUILDS = ("fast", "inline", "safe")


def _ident(ctrl_kernel, ref_kernel, sens_kernel, dist_kernels, knee, nsub1, build):
    if build not in BUILDS:
        raise ValueError(f"build = {build!r}; use one of {BUILDS}")
    keys = [kernel_key(ctrl_kernel, "controller"), kernel_key(ref_kernel, "reference"), kernel_key(sens_kernel, "sensor")]
    keys += [kernel_key(k, "disturbance") for k in dist_kernels]
    kernels = [ctrl_kernel, ref_kernel, sens_kernel, *dist_kernels]
    inline = tuple(build != "safe" and inlinable(k) for k in kernels)
    options = dict(FAST_RUN_OPTIONS) if build == "fast" else {}
    how = {"fast": "fast[" + ", ".join(f"{k}={v!r}" for k, v in options.items()) + "]:", "inline": "inline:", "safe": "safe"}[build]
    if build != "safe":
        how += "".join("1" if i else "0" for i in inline)
    ident = "|".join([template.TEMPLATE_VERSION, loop_hash(), *keys, f"knee={bool(knee)}|nsub1={bool(nsub1)}|{how}"])
    return keys, kernels, inline, options, ident, hashlib.sha256(ident.encode()).hexdigest()[:20]


def engine_for(ctrl_kernel, ref_kernel, sens_kernel, dist_kernels, *, knee: bool = False, nsub1: bool = False,
               build: str = "safe"):
    """The generated engine module (with ``run``, ``batch``, ``measure``, ``advance``, ``seed``) for these kernels:
    the ``build`` named (module doc), with knee-only mode and ``nsub1`` (a control sample at every
    step) compiled in. Imported, not compiled (numba compiles at the first call)."""
    keys, kernels, inline, options, ident, digest = _ident(ctrl_kernel, ref_kernel, sens_kernel, dist_kernels, knee,
                                                           nsub1, build)
    if digest in _MODULES:
        return _MODULES[digest]
    src = render(keys[0], keys[1], keys[2], keys[3:], ident, knee=knee, nsub1=nsub1, inline=inline, run_options=options,
                 kernels=kernels)
    module = import_generated(f"kneelab_engine_{digest}", src)
    _MODULES[digest] = module
    return module


_PYTHON: dict[tuple, object] = {}  #: python_engine's modules in this process, by the kernels' identities


def python_engine(ctrl_kernel, ref_kernel, sens_kernel, dist_kernels, *, knee: bool = False, nsub1: bool = False):
    """The engine for ``engine="python"``: the loop of :func:`engine_for`'s module as plain Python
    (``kneelab_pyengine_<digest>.py`` in :func:`cache_dir`, module doc) calling each kernel's
    Python function (:func:`python_function`), so that a debugger stops in a kernel and coverage
    sees its lines. The helpers a kernel calls, and the loop's (``accel``, ``resolve``, ``clip``,
    ``seed_stream``), are what they are: compiled, or plain Python under ``NUMBA_DISABLE_JIT=1``.
    Its ``batch`` runs one run after another. Nothing is compiled, nothing goes into numba's cache.

    One module per combination of kernel objects: a kernel redefined under the same key (same
    module, name and source) gets a module of its own, bound to it."""
    memo = (ctrl_kernel, ref_kernel, sens_kernel, tuple(dist_kernels), bool(knee), bool(nsub1))
    module = _PYTHON.get(memo)
    if module is not None:
        return module
    keys = [kernel_key(ctrl_kernel, "controller"), kernel_key(ref_kernel, "reference"), kernel_key(sens_kernel, "sensor")]
    keys += [kernel_key(k, "disturbance") for k in dist_kernels]
    ident = "|".join([template.TEMPLATE_VERSION, loop_hash(), *keys, f"knee={bool(knee)}|nsub1={bool(nsub1)}|python"])
    digest = hashlib.sha256(ident.encode()).hexdigest()[:20]
    src = render(keys[0], keys[1], keys[2], keys[3:], ident, knee=knee, nsub1=nsub1, python=True,
                 kernels=(ctrl_kernel, ref_kernel, sens_kernel, *dist_kernels))
    module = import_generated(f"kneelab_pyengine_{digest}", src)
    _PYTHON[memo] = module
    return module


def import_generated(name: str, src: str):
    """Write the generated source ``src`` as ``name.py`` into the cache folder (atomically, only when
    it changed, so numba's cache of it stays valid) and import it as the module ``name``."""
    d = cache_dir()
    path = d / f"{name}.py"
    if not path.exists() or path.read_text(encoding="utf-8") != src:
        fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=".py")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(src)
        os.replace(tmp, path)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@contextlib.contextmanager
def compile_lock(name: str):
    """Hold ``<cache folder>/<name>.lock`` (an exclusive ``flock``) while an engine is compiled, so
    that processes starting at once (pytest-xdist's workers, a Dask cluster's workers on one
    machine, two terminals) compile it once: the next one waits, then finds it in numba's cache,
    which numba reads again at every compile. Released when the block ends or the process dies.
    Where ``fcntl`` is missing (Windows) or the lock cannot be taken, each process compiles."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    try:
        fh = open(cache_dir() / f"{name}.lock", "a+")  # noqa: SIM115 (held for the block)
    except OSError:
        yield
        return
    with fh:  # closing the file releases the lock
        with contextlib.suppress(OSError):  # a file system without locks (some network mounts): compile unlocked
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        yield


def compile_under_lock(dispatcher, module_name: str, sig) -> None:
    """``dispatcher.compile(sig)`` (loaded from numba's cache if it is there) under
    :func:`compile_lock`; nothing is locked when this process already has that overload. A real
    compilation (not a load from the cache) is announced by :mod:`kneelab.engine.notice`."""
    if tuple(sig) in dispatcher.overloads:
        return
    from . import notice

    notice.install(cache_dir)
    with compile_lock(module_name):
        dispatcher.compile(sig)


def _numba_version() -> str:
    import numba

    return str(numba.__version__)


_SAFE: dict[str, bool] = {}  #: by the first choice's digest: whether to take the safe build instead


def _safe_marker(digest: str) -> Path:
    """The file saying that the build of this digest does not compile with this numba."""
    return cache_dir() / f"kneelab_engine_{digest}.safe"


def _use_safe(digest: str) -> bool:
    if digest not in _SAFE:
        try:
            _SAFE[digest] = _safe_marker(digest).read_text(encoding="utf-8") == _numba_version()
        except OSError:
            _SAFE[digest] = False
    return _SAFE[digest]


def first_choice(ctrl_kernel, ref_kernel, sens_kernel, dist_kernels) -> str:
    """The build :func:`build` tries first for these kernels (module doc)."""
    kernels = [ctrl_kernel, ref_kernel, sens_kernel, *dist_kernels]
    if all(_own(k) for k in kernels) and _fast_supported():
        return "fast"
    return "inline" if any(inlinable(k) for k in kernels) else "safe"


_BUILT: dict[tuple, tuple] = {}  #: build()'s answers in this process: (module, compiled)


def build(ctrl_kernel, ref_kernel, sens_kernel, dist_kernels, *, knee: bool = False, nsub1: bool = False,
          signature=None):
    """The engine for these kernels: the fast or inline build, or the safe one when that does not
    compile (module doc). ``signature``: a function giving the numba types of ``run``'s arguments;
    with it ``run`` is compiled (or loaded from numba's cache) now, so that a failure shows here,
    at build time, and not in the middle of a run; without it (the interpreted engine) nothing is
    compiled. Remembered in this process, by the kernels' identities. Under ``NUMBA_DISABLE_JIT=1``
    (:func:`jit_disabled`): the Python engine, :func:`python_engine`."""
    if jit_disabled():
        return python_engine(ctrl_kernel, ref_kernel, sens_kernel, dist_kernels, knee=knee, nsub1=nsub1)
    args = (ctrl_kernel, ref_kernel, sens_kernel, dist_kernels)
    memo = (ctrl_kernel, ref_kernel, sens_kernel, tuple(dist_kernels), bool(knee), bool(nsub1))
    hit = _BUILT.get(memo)
    if hit is not None and (hit[1] or signature is None):
        return hit[0]
    first = first_choice(*args)
    digest = _ident(*args, knee, nsub1, first)[-1]
    fell_back = False
    if first != "safe" and not _use_safe(digest):
        try:
            module = engine_for(*args, knee=knee, nsub1=nsub1, build=first)
            if signature is not None:
                compile_under_lock(module.run, module.__name__, signature())
            _BUILT[memo] = (module, signature is not None)
            return module
        except ConfigError:
            raise
        except Exception:  # it does not compile (a kernel numba cannot inline, an old numba): the safe build
            fell_back = True
    module = engine_for(*args, knee=knee, nsub1=nsub1, build="safe")
    if signature is not None:
        compile_under_lock(module.run, module.__name__, signature())  # a genuine error in a kernel shows here, as numba words it
    _BUILT[memo] = (module, signature is not None)
    if fell_back and signature is not None:  # remembered, so that this process and the next do not try again
        _SAFE[digest] = True
        marker = _safe_marker(digest)
        fd, tmp = tempfile.mkstemp(dir=marker.parent, prefix=".tmp-", suffix=".safe")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(_numba_version())
        os.replace(tmp, marker)
    return module

"""Population optimizers for gain tuning, behind one ask/tell protocol.

Every optimizer works in the unit hypercube ``[0, 1]^dim``; the caller maps a point to real gains
(and back). One generation is asked for as a whole, so the caller can evaluate the population in a
single batched call (``simulate_batch``)::

    opt = make_optimizer("cmaes", dim=6, popsize=20, budget=2000, seed=1)
    while not opt.done:
        X = opt.ask()                 # (k, dim) in [0, 1], k <= popsize
        opt.tell(X, cost(X))          # (k,) costs; +inf / nan / large penalties are fine
    opt.best_x, opt.best_f

Protocol
--------
* ``ask()`` returns ``k = min(popsize, budget - n_evals)`` points, so the last generation may be
  truncated and the total number of evaluations is exactly ``budget``. Calling ``ask()`` twice
  without ``tell()``, ``tell()`` without ``ask()`` or ``ask()`` once ``done`` raises ``RuntimeError``.
* ``tell(X, f)``: ``X`` must be the array ``ask()`` returned (checked); ``f`` has shape ``(k,)``.
  ``nan`` is treated as ``+inf``; an infinite cost is never preferred to a finite one.
* ``best_x`` / ``best_f``: the best point evaluated so far (``None`` / ``inf`` before the first tell).
* ``get_state()`` returns a JSON-able dict (numbers, strings, lists, dicts; arrays as
  ``{"dtype", "shape", "data"}`` with non-finite floats as ``"inf"``, ``"-inf"``, ``"nan"``);
  ``state_to_json`` / ``state_from_json`` turn it into a JSON string and back bit-exactly (JSON
  writes a float64 as its shortest repr, which reads back to the same bits). ``set_state(state)``
  on a fresh optimizer of the same kind (or ``optimizer_from_state(state)``) resumes it: the
  following asks and the final result are bit-identical to an uninterrupted run. A state is
  untrusted input: ``set_state`` checks every key, type and shape (and that a CMA-ES history
  replays to its recorded generator states) and refuses anything else with a ``StateError``
  (a ``ConfigError``) before changing the optimizer. Nothing is ever unpickled.

Randomness comes only from ``np.random.default_rng(seed)`` (one ``Generator`` per optimizer, whose
``bit_generator.state`` is in the state); the same seed gives the same bits, and the global numpy
random state is neither used nor disturbed (CMA-ES, which by default draws from the global state,
is isolated, see ``CMAES``).

Optimizers: ``BatAlgorithm`` ("bat"), ``GreyWolf`` ("gwo"), ``DifferentialEvolution`` ("de"),
``CMAES`` ("cmaes") and ``RandomSearch`` ("random"); ``make_optimizer`` builds one by name and
``minimize`` drives one on a vectorized cost function. ``NSGA2`` ("nsga2") is the one
multi-objective optimizer: its ``tell`` takes a ``(k, n_obj)`` array of objectives (see ``NSGA2``);
the others are single-objective (``MULTI_OBJECTIVE`` names the optimizers that take several).
"""

from __future__ import annotations

import abc
import contextlib
import copy
import json
import math
import numbers

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..schema import Flag, Integer, Real, Spec, check_fields, param, spec_fields
from ..text import brief

__all__ = [
    "CMAES",
    "OPTIMIZERS",
    "BatAlgorithm",
    "DifferentialEvolution",
    "GreyWolf",
    "MULTI_OBJECTIVE",
    "NSGA2",
    "Optimizer",
    "RandomSearch",
    "StateError",
    "make_optimizer",
    "minimize",
    "optimizer_from_state",
    "state_from_json",
    "state_to_json",
]

STATE_FORMAT = 2  #: 1 held a pickled cma object; it is refused


# --------------------------------------------------------------------------------------------
# validation helpers


def _check_int(name, value, minimum, hint=""):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    value = int(value)
    if value < minimum:
        raise ConfigError(f"{name} {value} is below the minimum of {minimum}{hint}")
    return value


@dataclass(frozen=True)
class NumberOrRange(Spec):
    """A number in ``(0, high]``, or a pair ``[lo, hi]`` of them with ``lo <= hi`` (DE's ``F`` with dither)."""

    high: float = 2.0
    numeric = False

    def check(self, value, key):
        what = f"a number in (0, {self.high:g}] or a pair [lo, hi] of them with lo <= hi"
        one = Real(positive=True, high=self.high)
        try:
            if isinstance(value, (list, tuple)):
                if len(value) != 2:
                    raise ConfigError("not a pair")
                lo, hi = (one.check(v, key) for v in value)
                if hi < lo:
                    raise ConfigError("hi below lo")
                return [lo, hi]
            return one.check(value, key)
        except ConfigError:
            raise ConfigError(f"{key} = {brief(value)} must be {what}") from None

    def to_toml(self, value):
        return value

    def describe(self):
        return f"a number in (0, {self.high:g}] or a pair [lo, hi] of them"


def _options(cls):
    """``cls`` (a frozen dataclass of :func:`kneelab.schema.param` fields: an optimizer's options)
    with a ``__post_init__`` checking each as ``option <name>``."""

    def __post_init__(self):
        check_fields(self, "option", key="option {name}")

    cls.__post_init__ = __post_init__
    return dataclass(frozen=True)(cls)


@_options
class NoOptions:
    """No options."""


@_options
class BatOptions:
    """The bat algorithm's options (:class:`BatAlgorithm`)."""

    fmin: float = param(0.0, Real(what="a finite number"), "lowest pulse frequency")
    fmax: float = param(2.0, Real(what="a finite number"), "highest pulse frequency (>= fmin)")
    alpha: float = param(0.9, Real(positive=True, high=1.0, what="a number in (0, 1]"), "loudness decay on acceptance")
    gamma: float = param(0.9, Real(positive=True, what="a finite number > 0"), "pulse-rate growth")
    A0: float = param(1.0, Real(nonnegative=True, what="a finite number >= 0"), "initial loudness of every bat")
    r0: float = param(0.5, Real(low=0.0, high=1.0, what="a number from 0 to 1"), "asymptotic pulse rate")
    step: float = param(0.05, Real(positive=True, what="a finite number > 0"), "local-walk scale, in units of the box")
    vmax: float | None = param(None, Real(positive=True, optional=True, what="a finite number > 0"),
                               "the largest magnitude of a velocity component (absent: unclamped)")


@_options
class DEOptions:
    """Differential evolution's options (:class:`DifferentialEvolution`)."""

    F: float = param(0.5, NumberOrRange(high=2.0), "differential weight; a pair: dither, one F ~ U(lo, hi) per generation")
    CR: float = param(0.9, Real(low=0.0, high=1.0, what="a number from 0 to 1"), "crossover probability")


@_options
class CMAESOptions:
    """CMA-ES's options (:class:`CMAES`)."""

    x0: float = param(0.5, Real(low=0.0, high=1.0, what="a number from 0 to 1"), "the start, every coordinate (unit box)")
    sigma0: float = param(0.3, Real(positive=True, what="a finite number > 0"), "the initial step size (unit box)")
    restarts: bool = param(True, Flag(), "a new strategy from a random x0 when cma's termination criteria fire")


@_options
class NSGA2Options:
    """NSGA-II's options (:class:`NSGA2`)."""

    n_obj: int = param(2, Integer(low=2, high=16, what="a whole number from 2 to 16 (the number of objectives)"),
                       "the number of objectives")


def _clean_costs(f, k):
    f = np.asarray(f, dtype=float)
    if f.shape != (k,):
        raise ConfigError(f"tell() needs costs of shape ({k},) (one per asked point), got shape {f.shape}")
    return np.where(np.isnan(f), np.inf, f)


# --------------------------------------------------------------------------------------------
# states as JSON-able values, and their strict reading


class StateError(ConfigError):
    """A state that is not a kneelab optimizer state; ``reason`` says what is wrong with it."""

    def __init__(self, reason, name="optimizer"):
        self.reason = reason
        super().__init__(f"not a kneelab {name} state: {reason}")


_NONFINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}
_INT_DTYPES = {"int64": (-(2**63), 2**63 - 1), "uint32": (0, 2**32 - 1)}
MAX_STATE_VALUES = 50_000_000  #: numbers in one state array at most (a larger one is refused)


def _jfloat(x):
    """A float as a JSON value: itself (JSON's repr round-trips float64 exactly) or "inf", "-inf", "nan"."""
    x = float(x)
    if math.isfinite(x):
        return x
    return "nan" if x != x else ("inf" if x > 0 else "-inf")


def _jarray(a):
    a = np.asarray(a)
    if a.dtype == np.float64:
        flat = a.ravel().tolist()
        data = flat if np.all(np.isfinite(a)) else [_jfloat(v) for v in flat]
    elif a.dtype == np.bool_ or a.dtype.name in _INT_DTYPES:
        data = a.ravel().tolist()
    else:  # pragma: no cover - every array of an optimizer's state is one of these
        raise TypeError(f"no JSON form for an array of {a.dtype}")
    return {"dtype": a.dtype.name, "shape": list(a.shape), "data": data}


def _kind(v):
    return "null" if v is None else type(v).__name__


def _keys(v, keys, where):
    if type(v) is not dict:
        raise StateError(f"{where} is {_kind(v)}, not a table")
    if set(v) != set(keys):
        extra, missing = sorted(map(str, set(v) - set(keys)))[:3], sorted(set(keys) - set(v))[:3]
        raise StateError(f"{where} has keys {', '.join(extra) or '-'} it should not have and lacks {', '.join(missing) or '-'}")
    return v


def _rint(v, where, lo, hi):
    if type(v) is not int or not lo <= v <= hi:
        shown = repr(v) if type(v) is int and abs(v) < 10**30 else _kind(v)
        raise StateError(f"{where} = {shown[:40]} is not a whole number from {lo} to {hi}")
    return v


def _rfloat(v, where, nan=False, inf=True):
    if type(v) is str and v in _NONFINITE:
        x = _NONFINITE[v]
    elif type(v) in (int, float):
        try:
            x = float(v)
        except OverflowError:
            raise StateError(f"{where} is too large for a float") from None
    else:
        raise StateError(f"{where} is {_kind(v)}, not a number")
    if (x != x and not nan) or (math.isinf(x) and not inf):
        raise StateError(f"{where} = {v!r} is not allowed")
    return x


def _rarray(v, where, dtype, shape, finite=False):
    """The array of a ``_jarray`` value, checked: exactly ``dtype`` and ``shape``, every element of
    its type (float64: numbers or "inf"/"-inf"/"nan"; with ``finite`` numbers only)."""
    _keys(v, ("dtype", "shape", "data"), where)
    if v["dtype"] != dtype:
        raise StateError(f"{where} has dtype {str(v['dtype'])[:20]!r}, expected {dtype!r}")
    sh = v["shape"]
    if type(sh) is not list or len(sh) != len(shape) or not all(type(n) is int for n in sh) or any(
            n != e for n, e in zip(sh, shape) if e is not None) or any(n < 0 for n in sh):
        raise StateError(f"{where} has shape {str(sh)[:40]}, expected {[('any' if e is None else e) for e in shape]}")
    size = math.prod(sh)
    data = v["data"]
    if size > MAX_STATE_VALUES or type(data) is not list or len(data) != size:
        raise StateError(f"{where} has {len(data) if type(data) is list else _kind(data)} values, expected {size}")
    if dtype == "float64":
        if not all(type(x) is float for x in data):
            data = [_rfloat(x, f"{where}[{i}]", nan=not finite, inf=not finite) for i, x in enumerate(data)]
        a = np.array(data, dtype=np.float64)
        if finite and not np.all(np.isfinite(a)):
            raise StateError(f"{where} has values that are not finite")
    elif dtype == "bool":
        if not all(type(x) is bool for x in data):
            raise StateError(f"{where} has values that are not true or false")
        a = np.array(data, dtype=bool)
    else:
        lo, hi = _INT_DTYPES[dtype]
        if not all(type(x) is int and lo <= x <= hi for x in data):
            raise StateError(f"{where} has values that are not whole numbers from {lo} to {hi}")
        a = np.array(data, dtype=dtype)
    return a.reshape(sh)


def _rpcg64(v, where):
    """A ``Generator(PCG64).bit_generator.state`` dict, checked."""
    _keys(v, ("bit_generator", "state", "has_uint32", "uinteger"), where)
    if v["bit_generator"] != "PCG64":
        raise StateError(f"{where}.bit_generator is not 'PCG64'")
    _keys(v["state"], ("state", "inc"), f"{where}.state")
    return {"bit_generator": "PCG64",
            "state": {k: _rint(v["state"][k], f"{where}.state.{k}", 0, 2**128 - 1) for k in ("state", "inc")},
            "has_uint32": _rint(v["has_uint32"], f"{where}.has_uint32", 0, 1),
            "uinteger": _rint(v["uinteger"], f"{where}.uinteger", 0, 2**32 - 1)}


def _jlegacy(s):
    """numpy's legacy global state (``np.random.get_state()``) as a JSON-able dict."""
    return {"key": _jarray(np.asarray(s[1], dtype=np.uint32)), "pos": int(s[2]), "has_gauss": int(s[3]),
            "cached_gaussian": _jfloat(s[4])}


def _rlegacy(v, where):
    _keys(v, ("key", "pos", "has_gauss", "cached_gaussian"), where)
    return ("MT19937", _rarray(v["key"], f"{where}.key", "uint32", (624,)), _rint(v["pos"], f"{where}.pos", 0, 624),
            _rint(v["has_gauss"], f"{where}.has_gauss", 0, 1), _rfloat(v["cached_gaussian"], f"{where}.cached_gaussian", inf=False))


def _same_legacy(a, b):
    return a[1].tobytes() == np.asarray(b[1], dtype=np.uint32).tobytes() and tuple(a[2:4]) == tuple(b[2:4]) and float(a[4]) == float(b[4])


def _rshape(shape, n, d):
    return tuple({"n": n, "d": d}.get(e, e) for e in shape)


# --------------------------------------------------------------------------------------------
# base class


class Optimizer(abc.ABC):
    """Base class of the ask/tell optimizers on ``[0, 1]^dim``.

    Parameters
    ----------
    dim : int >= 1
        Number of variables.
    popsize : int
        Points per generation (``min_popsize`` of the subclass at least).
    budget : int >= popsize
        Total number of cost evaluations; the last generation is truncated to hit it exactly.
    seed : int >= 0
        Seed of the optimizer's own ``np.random.default_rng``.
    **opts
        Algorithm options (see the subclass); unknown names raise ``ConfigError``.

    Subclasses implement ``_setup()``, ``_ask(k) -> (k, dim)`` and ``_tell(X, f)`` (``f`` already
    cleaned of nan) and describe their mutable attributes in ``_state_spec``: ``{name: ("float64"
    | "bool", shape)}`` for arrays (shape entries ``"n"`` = popsize, ``"d"`` = dim) or
    ``{name: ("float", None)}`` for a float; CMA-ES overrides ``_get_algo`` / ``_set_algo``.
    """

    name = "base"
    min_popsize = 1
    popsize_reason = ""
    Options = NoOptions  #: the options, a dataclass of param() fields (checked by the schema)
    defaults: dict = {}  #: {option: default}, from Options
    _state_spec: dict = {}

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        cls.defaults = {f.name: f.default for f in spec_fields(cls.Options)}

    def __init__(self, dim, popsize, budget, seed, **opts):
        self.dim = _check_int("dim", dim, 1)
        hint = f" for {self.name}" + (f" ({self.popsize_reason})" if self.popsize_reason else "")
        hint += f"; raise --popsize to at least {self.min_popsize}"
        self.popsize = _check_int("popsize", popsize, self.min_popsize, hint)
        self.budget = _check_int("budget", budget, 1)
        if self.budget < self.popsize:
            raise ConfigError(f"budget {self.budget} is below one population of {self.popsize}; "
                              f"raise --budget to at least {self.popsize}")
        self.seed = _check_int("seed", seed, 0)
        self.opts = self._check_opts(opts)
        self.rng = np.random.default_rng(self.seed)
        self._n_evals = 0
        self._iteration = 0  # completed generations (tells)
        self._best_x = None
        self._best_f = np.inf
        self._pending = None
        self._setup()

    # ---- options -----------------------------------------------------------------------------
    def _check_opts(self, opts):
        unknown = sorted(set(opts) - set(self.defaults))
        if unknown:
            allowed = ", ".join(sorted(self.defaults)) or "none"
            raise ConfigError(f"unknown option {unknown[0]!r} for {self.name}; allowed options: {allowed}")
        checked = self.Options(**{**self.defaults, **opts})
        return self._validate_opts({f.name: getattr(checked, f.name) for f in spec_fields(checked)})

    def _validate_opts(self, opts):
        """Checks across the options (each is checked by :attr:`Options`); the options."""
        return opts

    # ---- subclass hooks ----------------------------------------------------------------------
    def _setup(self):
        """Allocate the algorithm's own state (after the checks); none by default."""

    @abc.abstractmethod
    def _ask(self, k):
        """The next ``k`` points in the unit cube, (k, dim)."""

    @abc.abstractmethod
    def _tell(self, X, f):
        """Learn from the costs ``f`` (k,) of the points ``X`` (k, dim) it asked for."""

    # ---- protocol ----------------------------------------------------------------------------
    @property
    def done(self):
        """True once ``n_evals >= budget``."""
        return self._n_evals >= self.budget

    @property
    def n_evals(self):
        """Number of cost evaluations told so far."""
        return self._n_evals

    @property
    def iteration(self):
        """Number of completed generations (tells), the initial one included."""
        return self._iteration

    @property
    def best_x(self):
        """Best point told so far (a copy), or ``None`` before the first tell."""
        return None if self._best_x is None else self._best_x.copy()

    @property
    def best_f(self):
        """Cost of ``best_x`` (``inf`` before the first tell or if every cost was inf/nan)."""
        return float(self._best_f)

    def ask(self):
        """The next generation: an array ``(k, dim)`` in ``[0, 1]``, ``k = min(popsize, budget - n_evals)``."""
        if self._pending is not None:
            raise RuntimeError("ask() called twice: tell() the costs of the previous population first")
        if self.done:
            raise RuntimeError(f"the budget of {self.budget} evaluations is used up (check .done before ask())")
        k = min(self.popsize, self.budget - self._n_evals)
        X = np.clip(np.asarray(self._ask(k), dtype=float), 0.0, 1.0)
        assert X.shape == (k, self.dim)
        self._pending = X
        return X.copy()

    def _asked(self, X):
        """The points of the pending ``ask()``, which ``X`` must be (unchanged): tell() reports on them."""
        if self._pending is None:
            raise RuntimeError("tell() without a pending ask()")
        P = self._pending
        X = np.asarray(X, dtype=float)
        if X.shape != P.shape or not np.array_equal(X, P):
            raise ConfigError(f"tell() needs the array the last ask() returned (shape {P.shape}), got one of shape {X.shape} "
                              "or with changed values")
        return P

    def tell(self, X, f):
        """Report the costs ``f`` (shape ``(k,)``) of the points ``X`` returned by the last ``ask()``."""
        P = self._asked(X)
        f = _clean_costs(f, P.shape[0])
        self._tell(P, f)
        i = int(np.argmin(f))
        if self._best_x is None or f[i] < self._best_f:
            self._best_x, self._best_f = P[i].copy(), float(f[i])
        self._n_evals += P.shape[0]
        self._iteration += 1
        self._pending = None

    # ---- state -------------------------------------------------------------------------------
    def get_state(self):
        """A snapshot to resume from, as a JSON-able dict (see the module docstring); it shares
        nothing with the optimizer, and ``state_to_json`` makes it a JSON string.

        Keys: ``format``, ``optimizer`` (registry name), ``dim``, ``popsize``, ``budget``, ``seed``,
        ``opts``, ``rng`` (``Generator.bit_generator.state``), ``n_evals``, ``iteration``,
        ``best_x`` (array or None), ``best_f``, ``pending`` (asked, untold array or None) and
        ``algo`` (the algorithm's own arrays and counters, by attribute name).
        """
        return {
            "format": STATE_FORMAT,
            "optimizer": self.name,
            "dim": self.dim,
            "popsize": self.popsize,
            "budget": self.budget,
            "seed": self.seed,
            "opts": copy.deepcopy(self.opts),
            "rng": copy.deepcopy(self.rng.bit_generator.state),
            "n_evals": self._n_evals,
            "iteration": self._iteration,
            "best_x": None if self._best_x is None else _jarray(self._best_x),
            "best_f": _jfloat(self._best_f),
            "pending": None if self._pending is None else _jarray(self._pending),
            "algo": self._get_algo(),
        }

    def _get_algo(self):
        out = {}
        for a, (kind, _shape) in self._state_spec.items():
            v = getattr(self, a)
            out[a] = _jfloat(v) if kind == "float" else _jarray(v)
        return out

    def _parse_algo(self, algo, n, d):
        """The checked values of ``state["algo"]`` (nothing is set yet)."""
        _keys(algo, tuple(self._state_spec), "algo")
        out = {}
        for a, (kind, shape) in self._state_spec.items():
            if kind == "float":
                out[a] = _rfloat(algo[a], f"algo.{a}")
            else:
                out[a] = _rarray(algo[a], f"algo.{a}", kind, _rshape(shape, n, d))
        return out

    def _set_algo(self, parsed):
        for a, v in parsed.items():
            setattr(self, a, v)

    def set_state(self, state, *, same_settings=False):
        """Restore a ``get_state()`` snapshot (of the same optimizer kind) into this optimizer.

        Every key, type and shape is checked first; anything else raises :class:`StateError`
        (a ``ConfigError``) and leaves the optimizer as it was. With ``same_settings`` the state's
        ``dim``, ``popsize``, ``budget``, ``seed`` and ``opts`` must also be this optimizer's own
        (checked before anything is rebuilt: a resumed log cannot change them)."""
        try:
            if same_settings and type(state) is dict:
                for k in ("dim", "popsize", "budget", "seed"):
                    if type(state.get(k)) is not int or state.get(k) != getattr(self, k):
                        raise StateError(f"its {k} {str(state.get(k))[:40]} is not this run's {getattr(self, k)}")
                if state.get("opts") != self.opts:
                    raise StateError("its opts are not this run's")
            self._restore(state)
        except StateError as exc:
            if exc.reason.startswith("state is of optimizer"):
                raise
            raise StateError(exc.reason, self.name) from None

    def _restore(self, state):
        keys = ("format", "optimizer", "dim", "popsize", "budget", "seed", "opts", "rng", "n_evals", "iteration",
                "best_x", "best_f", "pending", "algo")
        if type(state) is not dict:
            raise StateError(f"the state is {_kind(state)}, not a table")
        if state.get("format") != STATE_FORMAT or type(state.get("format")) is not int:
            raise StateError(f"format {str(state.get('format'))[:20]} is not {STATE_FORMAT}")
        if state.get("optimizer") != self.name:
            raise StateError(f"state is of optimizer {str(state.get('optimizer'))[:40]!r}, cannot restore it into {self.name!r}")
        _keys(state, keys, "the state")
        dim = _rint(state["dim"], "dim", 1, 10**6)
        popsize = _rint(state["popsize"], "popsize", self.min_popsize, 10**7)
        budget = _rint(state["budget"], "budget", popsize, 10**12)
        seed = _rint(state["seed"], "seed", 0, 2**128 - 1)
        opts = state["opts"]
        _keys(opts, tuple(self.defaults), "opts")
        try:
            opts = self._check_opts(copy.deepcopy(opts))
        except StateError:
            raise
        except ConfigError as exc:
            raise StateError(f"opts: {exc}") from None
        rng_state = _rpcg64(state["rng"], "rng")
        iteration = _rint(state["iteration"], "iteration", 0, -(-budget // popsize))
        n_evals = _rint(state["n_evals"], "n_evals", 0, budget)
        if n_evals != min(iteration * popsize, budget):
            raise StateError(f"n_evals {n_evals} does not follow from {iteration} generations of {popsize} (budget {budget})")
        bx = state["best_x"]
        if (bx is None) != (iteration == 0):
            raise StateError("best_x must be null exactly before the first tell")
        best_x = None if bx is None else _rarray(bx, "best_x", "float64", (dim,), finite=True)
        best_f = _rfloat(state["best_f"], "best_f")
        p = state["pending"]
        k = min(popsize, budget - n_evals)
        pending = None if p is None else _rarray(p, "pending", "float64", (k, dim), finite=True)
        if pending is not None and k == 0:
            raise StateError("pending points after the budget is used up")
        parsed = self._parse_algo(state["algo"], popsize, dim)
        rng = np.random.default_rng()
        try:
            rng.bit_generator.state = rng_state
        except (TypeError, ValueError) as exc:
            raise StateError(f"rng: {exc}") from None
        saved = dict(self.__dict__)
        self.dim, self.popsize, self.budget, self.seed, self.opts, self.rng = dim, popsize, budget, seed, opts, rng
        self._n_evals, self._iteration, self._best_x, self._best_f, self._pending = n_evals, iteration, best_x, best_f, pending
        try:
            self._set_algo(parsed)
        except BaseException:
            self.__dict__.clear()
            self.__dict__.update(saved)
            raise

    def __repr__(self):
        return (f"{type(self).__name__}(dim={self.dim}, popsize={self.popsize}, budget={self.budget}, seed={self.seed}, "
                f"n_evals={self._n_evals}, best_f={self._best_f:g})")


# --------------------------------------------------------------------------------------------
# random search


class RandomSearch(Optimizer):
    """Uniform random samples in ``[0, 1]^dim``: the baseline every optimizer must beat."""

    name = "random"

    def _ask(self, k):
        return self.rng.random((k, self.dim))

    def _tell(self, X, f):
        """Random search learns nothing: the best point is kept by the protocol."""


# --------------------------------------------------------------------------------------------
# bat algorithm


class BatAlgorithm(Optimizer):
    """Bat algorithm of X.-S. Yang, "A New Metaheuristic Bat-Inspired Algorithm", in *Nature Inspired
    Cooperative Strategies for Optimization (NICSO 2010)*, Studies in Computational Intelligence 284,
    Springer 2010, pp. 65-74 (arXiv:1004.4170).

    Generation 0 evaluates ``popsize`` uniform random bats (velocities 0). Each later generation,
    for every bat ``i`` (vectorized; ``x*`` is the best bat when the generation is asked):

    * frequency ``Q_i = fmin + (fmax - fmin) * beta``, ``beta ~ U(0, 1)``;
    * velocity ``v_i += (x_i - x*) * Q_i`` and candidate ``x_new = x_i + v_i``;
    * if ``rand > r_i`` the candidate is replaced by a local random walk around the best,
      ``x_new = x* + step * eps * mean(A)``, ``eps ~ U(-1, 1)^dim``: Yang's ``x* + eps A^t`` with the
      mean loudness ``A^t``, scaled to the unit box by ``step`` (default 0.05, i.e. 5 % of the box
      while the loudness is 1, shrinking as the bats grow quieter);
    * the candidate is clipped to ``[0, 1]`` and evaluated;
    * Yang's acceptance rule: the bat moves to ``x_new`` iff ``rand < A_i and f_new <= f_i``; on
      acceptance ``A_i <- alpha * A_i`` and ``r_i <- r0_i * (1 - exp(-gamma * t))``, ``t`` the
      generation counter (1 for the first move). (niapy's ``random() > A`` reverses this.)
    * ``x*`` is replaced by any evaluated ``x_new`` with ``f_new <= f(x*)`` (accepted or not).

    Options (defaults): ``fmin=0``, ``fmax=2``, ``alpha=0.9``, ``gamma=0.9``, ``A0=1`` (initial
    loudness of every bat; Yang suggests [1, 2], 1 is the deterministic choice), ``r0=0.5``
    (asymptotic pulse rate; a bat's rate starts at ``r0 * (1 - exp(0)) = 0``, so early generations
    are mostly local walks), ``step=0.05`` (local-walk scale, see above), ``vmax=None`` (optional
    clamp ``|v| <= vmax`` per component; None = Yang's unclamped velocities).

    Attributes ``loudness`` (A_i), ``pulse_rate`` (r_i), ``positions``, ``velocities`` and
    ``fitness`` are per-bat arrays, and ``x_star`` / ``f_star`` the attractor.
    """

    name = "bat"
    min_popsize = 2
    popsize_reason = "a swarm needs at least 2 bats"
    Options = BatOptions
    _state_spec = {"positions": ("float64", ("n", "d")), "velocities": ("float64", ("n", "d")),
                   "fitness": ("float64", ("n",)), "loudness": ("float64", ("n",)), "pulse_rate": ("float64", ("n",)),
                   "r0_i": ("float64", ("n",)), "x_star": ("float64", ("d",)), "f_star": ("float", None)}

    def _validate_opts(self, o):
        if o["fmax"] < o["fmin"]:
            raise ConfigError(f"option fmax = {o['fmax']!r} is below fmin = {o['fmin']!r}; give fmax >= fmin")
        return o

    def _setup(self):
        n, d = self.popsize, self.dim
        self.positions = np.zeros((n, d))
        self.velocities = np.zeros((n, d))
        self.fitness = np.full(n, np.inf)
        self.loudness = np.full(n, self.opts["A0"])
        self.r0_i = np.full(n, self.opts["r0"])
        self.pulse_rate = self.r0_i * (1.0 - np.exp(-self.opts["gamma"] * 0))  # = 0 at t = 0
        self.x_star = np.full(d, 0.5)
        self.f_star = np.inf

    def _ask(self, k):
        if self._iteration == 0:
            return self.rng.random((k, self.dim))
        o = self.opts
        Q = o["fmin"] + (o["fmax"] - o["fmin"]) * self.rng.random(k)
        v = self.velocities[:k] + (self.positions[:k] - self.x_star) * Q[:, None]
        if o["vmax"] is not None:
            v = np.clip(v, -o["vmax"], o["vmax"])
        self.velocities[:k] = v
        X = self.positions[:k] + v
        walk = self.rng.random(k) > self.pulse_rate[:k]
        eps = self.rng.uniform(-1.0, 1.0, (k, self.dim))
        local = self.x_star + o["step"] * eps * self.loudness.mean()
        X = np.where(walk[:, None], local, X)
        return np.clip(X, 0.0, 1.0)

    def _tell(self, X, f):
        k = X.shape[0]
        if self._iteration == 0:
            self.positions[:k] = X
            self.fitness[:k] = f
        else:
            t = self._iteration
            accept = (self.rng.random(k) < self.loudness[:k]) & (f <= self.fitness[:k])
            idx = np.flatnonzero(accept)
            self.positions[idx] = X[idx]
            self.fitness[idx] = f[idx]
            self.loudness[idx] *= self.opts["alpha"]
            self.pulse_rate[idx] = self.r0_i[idx] * (1.0 - np.exp(-self.opts["gamma"] * t))
        i = int(np.argmin(f))
        if f[i] <= self.f_star:
            self.x_star, self.f_star = X[i].copy(), float(f[i])


# --------------------------------------------------------------------------------------------
# grey wolf optimizer


class GreyWolf(Optimizer):
    """Grey Wolf Optimizer of S. Mirjalili, S. M. Mirjalili and A. Lewis, "Grey Wolf Optimizer",
    *Advances in Engineering Software* 69 (2014) 46-61, doi:10.1016/j.advengsoft.2013.12.007.

    Generation 0 evaluates ``popsize`` uniform random wolves. Each later generation moves every wolf
    ``X`` with, for each leader ``L`` in (alpha, beta, delta) and fresh ``r1, r2 ~ U(0, 1)^dim``:
    ``A = 2 a r1 - a``, ``C = 2 r2``, ``D = |C L - X|``, ``X_L = L - A D``; the new position is
    ``(X_alpha + X_beta + X_delta) / 3``, clipped to ``[0, 1]``.

    ``a = 2 - 2 t / T`` (property ``a``), ``t`` the number of completed generations and
    ``T = budget // popsize``: 2 before anything is told, 0 when the budget's full generations are
    done (a truncated remainder generation, if any, uses ``a = 0``). The moves of generations
    1..T-1 thus use ``a = 2 - 2/T`` down to ``2/T``.

    alpha, beta and delta (``leader_x`` (3, dim), ``leader_f`` (3,)) are the three best wolves ever
    evaluated, properly ranked: a wolf better than alpha becomes alpha, the old alpha becomes beta
    and the old beta delta (likewise below), wolves being considered in index order with strict
    ``<`` as in the paper's code.
    """

    name = "gwo"
    min_popsize = 3
    popsize_reason = "it needs three leaders, alpha, beta and delta"
    _state_spec = {"positions": ("float64", ("n", "d")), "leader_x": ("float64", (3, "d")), "leader_f": ("float64", (3,)),
                   "leader_set": ("bool", (3,))}

    def _setup(self):
        self.positions = np.zeros((self.popsize, self.dim))
        self.leader_x = np.full((3, self.dim), np.nan)
        self.leader_f = np.full(3, np.inf)
        self.leader_set = np.zeros(3, dtype=bool)

    @property
    def n_iterations(self):
        """``T = budget // popsize``, the number of full generations."""
        return self.budget // self.popsize

    @property
    def a(self):
        """Control parameter, linear from 2 (t = 0) to 0 (t = T)."""
        return max(0.0, 2.0 - 2.0 * self._iteration / self.n_iterations)

    @property
    def alpha(self):
        return self.leader_x[0].copy(), float(self.leader_f[0])

    @property
    def beta(self):
        return self.leader_x[1].copy(), float(self.leader_f[1])

    @property
    def delta(self):
        return self.leader_x[2].copy(), float(self.leader_f[2])

    def _ask(self, k):
        if self._iteration == 0:
            return self.rng.random((k, self.dim))
        a = self.a
        X = self.positions[:k]
        r1 = self.rng.random((3, k, self.dim))
        r2 = self.rng.random((3, k, self.dim))
        L = self.leader_x[:, None, :]
        A = 2.0 * a * r1 - a
        C = 2.0 * r2
        D = np.abs(C * L - X[None])
        return np.clip((L - A * D).sum(axis=0) / 3.0, 0.0, 1.0)

    def update_leaders(self, X, f):
        """Insert the wolves ``X`` (costs ``f``) into the ranked alpha/beta/delta, in index order."""
        for x, fx in zip(X, f):
            for j in range(3):
                if not self.leader_set[j] or fx < self.leader_f[j]:
                    self.leader_x[j + 1:] = self.leader_x[j:2].copy()
                    self.leader_f[j + 1:] = self.leader_f[j:2].copy()
                    self.leader_set[j + 1:] = self.leader_set[j:2].copy()
                    self.leader_x[j], self.leader_f[j], self.leader_set[j] = x, fx, True
                    break

    def _tell(self, X, f):
        self.positions[:X.shape[0]] = X
        self.update_leaders(X, f)


# --------------------------------------------------------------------------------------------
# differential evolution


class DifferentialEvolution(Optimizer):
    """DE/rand/1/bin of R. Storn and K. Price, "Differential Evolution - A Simple and Efficient
    Heuristic for Global Optimization over Continuous Spaces", *J. Global Optimization* 11 (1997)
    341-359.

    Generation 0 evaluates ``popsize`` uniform random points. Then, for every target ``x_i``
    (vectorized): three distinct indices ``r1, r2, r3 != i``, mutant ``v = x_r1 + F (x_r2 - x_r3)``,
    binomial crossover (each component from ``v`` with probability ``CR``, one random component
    always), and greedy selection: the trial replaces the target iff ``f_trial <= f_target``.

    Options: ``F=0.5`` (a float, or a pair ``(lo, hi)`` for dither: one ``F ~ U(lo, hi)`` per
    generation), ``CR=0.9``. Bounds: a trial component outside ``[0, 1]`` is set half-way between
    the target's component and the violated bound ("bounce-back", Price, Storn & Lampinen 2005),
    which keeps the search inside the box without piling points on the bounds.
    """

    name = "de"
    min_popsize = 4
    popsize_reason = "DE/rand/1 needs the target and three distinct other points"
    Options = DEOptions
    _state_spec = {"population": ("float64", ("n", "d")), "fitness": ("float64", ("n",))}

    def _setup(self):
        self.population = np.zeros((self.popsize, self.dim))
        self.fitness = np.full(self.popsize, np.inf)

    def _ask(self, k):
        if self._iteration == 0:
            return self.rng.random((k, self.dim))
        n, d = self.popsize, self.dim
        P = self.population
        idx = np.argsort(self.rng.random((k, n - 1)), axis=1)[:, :3]
        idx += idx >= np.arange(k)[:, None]  # skip the target itself
        F = self.opts["F"]
        if isinstance(F, list):
            F = self.rng.uniform(F[0], F[1])
        V = P[idx[:, 0]] + F * (P[idx[:, 1]] - P[idx[:, 2]])
        mask = self.rng.random((k, d)) < self.opts["CR"]
        mask[np.arange(k), self.rng.integers(d, size=k)] = True
        target = P[:k]
        U = np.where(mask, V, target)
        U = np.where(U < 0.0, 0.5 * target, U)
        U = np.where(U > 1.0, 0.5 * (target + 1.0), U)
        return U

    def _tell(self, X, f):
        k = X.shape[0]
        if self._iteration == 0:
            self.population[:k] = X
            self.fitness[:k] = f
            return
        better = np.flatnonzero(f <= self.fitness[:k])
        self.population[better] = X[better]
        self.fitness[better] = f[better]


# --------------------------------------------------------------------------------------------
# CMA-ES


class _GeneratorRandn:
    """``randn(*shape)`` for cma's ``randn`` option, drawing from its own Generator."""

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def __call__(self, *shape):
        return self.rng.standard_normal(shape)


class CMAES(Optimizer):
    """CMA-ES (N. Hansen), wrapping ``cma.CMAEvolutionStrategy`` with ``x0 = 0.5``, ``sigma0 = 0.3``,
    bounds ``[0, 1]`` (cma's default BoundTransform) and ``popsize`` per generation.

    Seeding: cma's ``seed`` option re-seeds the *global* ``np.random`` state and samples from it, so
    it is not used (``seed=nan``). Instead cma's ``randn`` option is a callable drawing from a
    ``Generator`` seeded from this optimizer's ``default_rng(seed)``, and every call into cma runs
    with the global numpy random state swapped for a private one (kept in the state) and restored
    afterwards, so the caller's global state is never read or changed, even should cma draw from it.

    Costs: +inf (and nan) are replaced before cma sees them by a finite penalty worse than every
    finite cost of the generation (cma ranks, so only the order matters). A truncated last
    generation is evaluated but not told to cma (the budget is then used up).

    In one dimension cma's std cap (``maxstd_boundrange``, 1/3 of the box) is lifted, because
    cma 4.6 crashes applying it when N = 1.

    Restarts (option ``restarts=True``): when cma's own termination criteria fire (tolfun, tolx,
    flat fitness, ...) a new strategy is started from a uniform random ``x0`` with ``sigma0``.

    State: the cma object is not stored (it can be rebuilt only by pickle, which runs code). Since
    cma is deterministic given its ``randn`` stream and the private global state, the state holds
    how the current strategy was started (``x0``, the ``randn`` seed, the private global state then)
    and the costs told to it since (``told``, (generations, popsize)), and ``set_state`` rebuilds it
    by replaying those asks and tells; it then checks that the replay reached the recorded ``randn``
    and global generator states (and the pending points, if any), and refuses the state otherwise
    (e.g. written by a ``cma`` that samples differently). The history grows with the generations
    since the last restart (cma's own ``maxiter`` bounds it), and the replay costs one ask and tell
    per generation.
    """

    name = "cmaes"
    min_popsize = 2
    popsize_reason = "CMA-ES needs at least 2 samples to rank"
    Options = CMAESOptions

    @contextlib.contextmanager
    def _isolated(self):
        outside = np.random.get_state()
        np.random.set_state(self._global_state)
        try:
            yield
        finally:
            self._global_state = np.random.get_state()
            np.random.set_state(outside)

    def _new_es(self, x0):
        """A new strategy from ``x0``, its ``randn`` seed drawn from the optimizer's generator."""
        seed = int(self.rng.integers(2**63))
        self._start = (np.array(x0, dtype=float), seed, self._global_state)
        self._told = []  # the costs told to this strategy, one (popsize,) array per generation
        self._untold_asks = 0  # a truncated last generation: asked, not told
        return self._build_es(x0, seed)

    def _build_es(self, x0, seed):
        import cma

        self._randn = _GeneratorRandn(seed)
        opts = {"bounds": [0.0, 1.0], "popsize": self.popsize, "seed": np.nan, "randn": self._randn,
                "verbose": -9, "verb_disp": 0, "verb_log": 0, "verb_filenameprefix": "", "verb_append": 0}
        if self.dim == 1:  # cma 4.6 raises in _stds_into_limits for N = 1; lift the std cap there
            opts["maxstd_boundrange"] = np.inf
        with self._isolated():
            return cma.CMAEvolutionStrategy(list(map(float, x0)), self.opts["sigma0"], opts)

    def _setup(self):
        legacy = np.random.RandomState(int(self.rng.integers(2**32)))
        self._global_state = legacy.get_state()
        self.n_restarts = 0
        self._es = self._new_es(np.full(self.dim, self.opts["x0"]))
        self._es_pending = None

    @property
    def es(self):
        """The wrapped ``cma.CMAEvolutionStrategy``."""
        return self._es

    def _ask(self, k):
        with self._isolated():
            sols = self._es.ask()
        self._es_pending = sols
        return np.array(sols[:k], dtype=float)

    def _tell(self, X, f):
        sols, self._es_pending = self._es_pending, None
        if X.shape[0] < self.popsize:  # truncated last generation: the budget is used up
            self._untold_asks += 1
            return
        finite = f[np.isfinite(f)]
        worst = finite.max() if finite.size else 0.0
        with np.errstate(over="ignore"):
            penalty = worst + 1.0 + abs(worst)
        if not np.isfinite(penalty):
            penalty = np.finfo(float).max
        fc = np.where(f == np.inf, penalty, np.where(f == -np.inf, -np.finfo(float).max, f))
        with self._isolated():
            self._es.tell(sols, [float(v) for v in fc])
            stop = self._es.stop()
        self._told.append(fc.astype(float))
        if stop and self.opts["restarts"] and self._n_evals + X.shape[0] < self.budget:
            self.n_restarts += 1
            self._es = self._new_es(self.rng.random(self.dim))

    # ---- state: how the current strategy started and what it was told; set_state replays it
    def _get_algo(self):
        x0, seed, g0 = self._start
        told = np.array(self._told, dtype=float).reshape(len(self._told), self.popsize)
        return {"n_restarts": self.n_restarts, "global_rng": _jlegacy(self._global_state),
                "start": {"x0": _jarray(x0), "randn_seed": seed, "global_rng": _jlegacy(g0)},
                "told": _jarray(told), "untold_asks": self._untold_asks,
                "randn_rng": copy.deepcopy(self._randn.rng.bit_generator.state)}

    def _parse_algo(self, algo, n, d):
        _keys(algo, ("n_restarts", "global_rng", "start", "told", "untold_asks", "randn_rng"), "algo")
        start = _keys(algo["start"], ("x0", "randn_seed", "global_rng"), "algo.start")
        out = {"n_restarts": _rint(algo["n_restarts"], "algo.n_restarts", 0, 10**9),
               "global_rng": _rlegacy(algo["global_rng"], "algo.global_rng"),
               "x0": _rarray(start["x0"], "algo.start.x0", "float64", (d,), finite=True),
               "randn_seed": _rint(start["randn_seed"], "algo.start.randn_seed", 0, 2**63 - 1),
               "global0": _rlegacy(start["global_rng"], "algo.start.global_rng"),
               "told": _rarray(algo["told"], "algo.told", "float64", (None, n), finite=True),
               "untold_asks": _rint(algo["untold_asks"], "algo.untold_asks", 0, 1),
               "randn_rng": _rpcg64(algo["randn_rng"], "algo.randn_rng")}
        if np.any((out["x0"] < 0.0) | (out["x0"] > 1.0)):
            raise StateError("algo.start.x0 is outside [0, 1]")
        return out

    def _set_algo(self, p):
        if len(p["told"]) + p["untold_asks"] > self._iteration:
            raise StateError(f"algo.told has {len(p['told'])} generations, more than the {self._iteration} told")
        if p["untold_asks"] and self._n_evals < self.budget:
            raise StateError("algo.untold_asks is 1 before the budget is used up")
        self.n_restarts = p["n_restarts"]
        self._global_state = p["global0"]
        try:
            es = self._build_es(p["x0"], p["randn_seed"])
            for row in p["told"]:
                with self._isolated():
                    es.tell(es.ask(), [float(v) for v in row])
                    es.stop()
            for _ in range(p["untold_asks"]):
                with self._isolated():
                    es.ask()
            sols = None
            if self._pending is not None:
                with self._isolated():
                    sols = es.ask()
        except Exception as exc:  # noqa: BLE001 - cma refusing a crafted history is a refused state
            raise StateError(f"replaying its CMA-ES history failed ({type(exc).__name__}: {str(exc)[:80]})") from None
        if sols is not None and np.clip(np.array(sols[:len(self._pending)], dtype=float), 0.0, 1.0).tobytes() != self._pending.tobytes():
            raise StateError("replaying its CMA-ES history does not give its pending points (was it written with another cma version?)")
        if not _same_legacy(self._global_state, p["global_rng"]) or self._randn.rng.bit_generator.state != p["randn_rng"]:
            raise StateError("replaying its CMA-ES history does not reach its recorded generator states "
                             "(was it written with another cma version?)")
        self._es, self._es_pending = es, sols
        self._start = (p["x0"], p["randn_seed"], p["global0"])
        self._told = list(p["told"])
        self._untold_asks = p["untold_asks"]


# --------------------------------------------------------------------------------------------
# NSGA-II (pymoo)


class NSGA2(Optimizer):
    """NSGA-II of K. Deb, A. Pratap, S. Agarwal and T. Meyarivan, "A fast and elitist multiobjective
    genetic algorithm: NSGA-II", *IEEE Trans. Evolutionary Computation* 6 (2002) 182-197, as pymoo
    implements it (``pymoo.algorithms.moo.nsga2.NSGA2``: binary tournaments on rank and crowding,
    SBX crossover (eta 15, probability 0.9), polynomial mutation (eta 20), rank-and-crowding
    survival, duplicates eliminated), driven one generation at a time through ask/tell.

    ``tell(X, F)`` takes ``F`` of shape ``(k, n_obj)`` (all minimized; nan and +inf become the
    largest float, so such a point is dominated by every finite one). Generation 0 is ``popsize``
    uniform points; each later ``ask`` returns ``popsize`` offspring of pymoo's mating of the
    survivors, and ``tell`` keeps the best ``popsize`` of survivors and offspring (pymoo's survival).
    When duplicate elimination leaves fewer than ``popsize`` offspring (a collapsed population),
    the rest are uniform random points, so every generation has ``popsize`` points and the budget
    is met exactly.

    Randomness: pymoo's operators draw from this optimizer's ``Generator`` (pymoo >= 0.6.1 takes a
    ``random_state``), so the same seed gives the same bits and the global state is not touched.
    State: the survivors (``X``, ``F``) and the rank and crowding distance pymoo gave them; they
    rebuild pymoo's population exactly, and the generator's state is the base class's.

    ``best_x`` / ``best_f``: the point with the lowest *first* objective; the front is
    :meth:`front`. Option ``n_obj`` (2 .. 16): the number of objectives.
    """

    name = "nsga2"
    min_popsize = 4
    popsize_reason = "NSGA-II's binary tournaments and crossover pair its points"
    Options = NSGA2Options

    @property
    def n_obj(self):
        return self.opts["n_obj"]

    def _setup(self):
        from pymoo.algorithms.moo.nsga2 import NSGA2 as _PymooNSGA2
        from pymoo.core.problem import Problem

        self._problem = Problem(n_var=self.dim, n_obj=self.n_obj, xl=0.0, xu=1.0)
        self._alg = _PymooNSGA2(pop_size=self.popsize)
        self._alg.problem = self._problem
        self.X = np.zeros((0, self.dim))
        self.F = np.zeros((0, self.n_obj))
        self.rank = np.zeros(0, dtype=np.int64)
        self.crowding = np.zeros(0)

    def _pop(self):
        from pymoo.core.population import Population

        return Population.new("X", self.X, "F", self.F, "rank", self.rank, "crowding", self.crowding)

    def _ask(self, k):
        if self._iteration == 0:
            return self.rng.random((k, self.dim))
        self._alg.random_state = self.rng
        off = self._alg.mating.do(self._problem, self._pop(), self.popsize, algorithm=self._alg, random_state=self.rng)
        X = np.asarray(off.get("X"), dtype=float).reshape(-1, self.dim)[: self.popsize]
        if len(X) < self.popsize:
            X = np.vstack([X, self.rng.random((self.popsize - len(X), self.dim))])
        return X[:k]

    def tell(self, X, F):
        """Report the objectives ``F`` (shape ``(k, n_obj)``) of the points ``X`` of the last ``ask()``."""
        P = self._asked(X)
        F = np.asarray(F, dtype=float)
        k = P.shape[0]
        if F.shape != (k, self.n_obj):
            raise ConfigError(f"nsga2's tell() needs objectives of shape ({k}, {self.n_obj}) (one row per asked point), "
                              f"got shape {F.shape}")
        F = np.where(np.isfinite(F) | (F == -np.inf), F, np.finfo(float).max)
        F = np.where(F == -np.inf, -np.finfo(float).max, F)
        self._tell(P, F)
        i = int(np.argmin(F[:, 0]))
        if self._best_x is None or F[i, 0] < self._best_f:
            self._best_x, self._best_f = P[i].copy(), float(F[i, 0])
        self._n_evals += k
        self._iteration += 1
        self._pending = None

    def _tell(self, X, F):
        from pymoo.core.population import Population

        self._alg.random_state = self.rng
        off = Population.new("X", X, "F", F)
        pop = off if self._iteration == 0 else Population.merge(self._pop(), off)
        n = len(pop) if self._iteration == 0 else self.popsize
        pop = self._alg.survival.do(self._problem, pop, n_survive=n, algorithm=self._alg, random_state=self.rng)
        self.X = np.array(pop.get("X"), dtype=float).reshape(-1, self.dim)
        self.F = np.array(pop.get("F"), dtype=float).reshape(-1, self.n_obj)
        self.rank = np.array(pop.get("rank"), dtype=np.int64).reshape(-1)
        self.crowding = np.array(pop.get("crowding"), dtype=float).reshape(-1)

    def front(self):
        """The survivors of rank 0 (the current non-dominated set): ``(X (j, dim), F (j, n_obj))``."""
        m = self.rank == 0
        return self.X[m].copy(), self.F[m].copy()

    def _get_algo(self):
        return {"X": _jarray(self.X), "F": _jarray(self.F), "rank": _jarray(self.rank), "crowding": _jarray(self.crowding)}

    def _parse_algo(self, algo, n, d):
        _keys(algo, ("X", "F", "rank", "crowding"), "algo")
        X = _rarray(algo["X"], "algo.X", "float64", (None, d), finite=True)
        j = X.shape[0]
        if j > n:
            raise StateError(f"algo.X has {j} survivors, more than popsize {n}")
        out = {"X": X, "F": _rarray(algo["F"], "algo.F", "float64", (j, self.n_obj), finite=True),
               "rank": _rarray(algo["rank"], "algo.rank", "int64", (j,)),
               "crowding": _rarray(algo["crowding"], "algo.crowding", "float64", (j,))}
        if np.any((X < 0.0) | (X > 1.0)):
            raise StateError("algo.X is outside [0, 1]")
        if np.any(out["rank"] < 0) or np.any(np.isnan(out["crowding"])) or np.any(out["crowding"] < 0):
            raise StateError("algo.rank or algo.crowding has negative or nan values")
        return out

    def _set_algo(self, p):
        if (self._iteration == 0) != (len(p["X"]) == 0):
            raise StateError(f"algo.X has {len(p['X'])} survivors after {self._iteration} generations")
        super()._set_algo(p)


# --------------------------------------------------------------------------------------------
# registry, factory, driver


OPTIMIZERS = {
    "bat": BatAlgorithm,
    "gwo": GreyWolf,
    "de": DifferentialEvolution,
    "cmaes": CMAES,
    "random": RandomSearch,
}

#: the multi-objective optimizers: their ``tell`` takes several objectives per point (``(k, n_obj)``);
#: ``make_optimizer`` builds them too, ``OPTIMIZERS`` (and ``--optimizer all``) are the single-objective ones
MULTI_OBJECTIVE = {"nsga2": NSGA2}


def _registered(name):
    return OPTIMIZERS.get(name) or MULTI_OBJECTIVE.get(name)


def _choices():
    return f"{', '.join(sorted(OPTIMIZERS))} (or {', '.join(sorted(MULTI_OBJECTIVE))} for several objectives)"


def make_optimizer(name, dim, popsize, budget, seed, **opts):
    """Build the optimizer registered as ``name`` (see ``OPTIMIZERS``); bad input raises ``ConfigError``."""
    if not isinstance(name, str) or _registered(name) is None:
        raise ConfigError(f"unknown optimizer {name!r}; choose one of: {_choices()}")
    return _registered(name)(dim, popsize, budget, seed, **opts)


def optimizer_from_state(state):
    """A new optimizer resumed from a ``get_state()`` snapshot (checked as ``set_state`` does)."""
    name = state.get("optimizer") if type(state) is dict else None
    if type(name) is not str or _registered(name) is None:
        raise StateError(f"it names unknown optimizer {str(name)[:40]!r}; the optimizers are {_choices()}")
    cls = _registered(name)
    opts = state.get("opts")
    if type(opts) is not dict or set(opts) != set(cls.defaults):
        raise StateError(f"its opts are not the options of {name} ({', '.join(sorted(cls.defaults)) or 'none'})", name)
    try:
        _rint(state.get("dim"), "dim", 1, 10**6)
        opt = cls(state["dim"], state["popsize"], state["budget"], state["seed"], **opts)
    except StateError as exc:
        raise StateError(exc.reason, name) from None
    except (ConfigError, KeyError) as exc:
        raise StateError(f"its header does not build a {name} optimizer ({exc})", name) from None
    opt.set_state(state)
    return opt


def minimize(fun, dim, name, popsize, budget, seed, **opts):
    """Minimize a vectorized ``fun(X) -> (k,)`` over ``[0, 1]^dim`` with optimizer ``name``.

    Returns ``(best_x, best_f, history)``, ``history[i]`` the best cost after ``i + 1`` evaluations
    (length ``budget``; nan counts as inf).
    """
    opt = make_optimizer(name, dim, popsize, budget, seed, **opts)
    history = np.empty(opt.budget)
    best, i = np.inf, 0
    while not opt.done:
        X = opt.ask()
        f = np.asarray(fun(X), dtype=float)
        opt.tell(X, f)
        fc = np.where(np.isnan(f), np.inf, f)
        k = fc.shape[0]
        history[i:i + k] = np.minimum(best, np.minimum.accumulate(fc))
        best, i = history[i + k - 1], i + k
    return opt.best_x, opt.best_f, history


# --------------------------------------------------------------------------------------------
# JSON text of states


def _no_constant(name):
    raise StateError(f"the JSON has {name}, which a state never holds")


def state_to_json(state):
    """A JSON string of a ``get_state()`` dict (strict JSON: no NaN or Infinity literals; bit-exact)."""
    return json.dumps(state, allow_nan=False, separators=(",", ":"), sort_keys=True)


def state_from_json(text):
    """The ``get_state()`` dict back from ``state_to_json`` (checked only as JSON: ``set_state``
    checks the rest). Anything that is not such JSON text raises :class:`StateError`."""
    if isinstance(text, (bytes, bytearray, memoryview)):
        b = bytes(text)
        if b[:1] == b"\x80":
            raise StateError("it is a pickle (written by kneelab before states were JSON), which is never loaded")
        try:
            text = b.decode("utf-8")
        except UnicodeDecodeError:
            raise StateError("it is binary data, not JSON text") from None
    if not isinstance(text, str):
        raise StateError(f"it is {_kind(text)}, not JSON text")
    try:
        v = json.loads(text, parse_constant=_no_constant)
    except StateError:
        raise
    except (ValueError, RecursionError) as exc:
        raise StateError(f"it is not JSON ({str(exc).splitlines()[0][:80]})") from None
    if type(v) is not dict:
        raise StateError(f"its JSON is {_kind(v)}, not a table")
    return v


def options_tables() -> str:
    """The options of every optimizer (``make_optimizer(name, ..., **options)``, ``minimize``) as
    Markdown, from each optimizer's ``Options`` (``docs/tuning.md``'s ``<!-- optimizer-options -->``)."""
    from ..schema import keys_markdown

    out = []
    for name, cls in {**OPTIMIZERS, **MULTI_OBJECTIVE}.items():
        out.append(f"#### `{name}`\n")
        out.append((keys_markdown(cls.Options) if spec_fields(cls.Options) else "(no options)") + "\n")
    return "\n".join(out)

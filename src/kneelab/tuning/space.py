"""The search space of a tuning: named gain bounds -> the unit hypercube the optimizers see.

Bound names (``[tuning] bounds``, a contract):

* a numeric controller field by its own name (``kp``, ``gamma``, ``gains``): one ``[low, high]``
  for every element of it, or one ``[low, high]`` per element (``kp = [[10, 500], [5, 200]]``);
* one element by its element name: the backstepping family's ``c1 .. c4`` (``gains``, Table II's
  order) and, for any per-joint field, the field name with the joint number (``gamma1``,
  ``gamma2``, ``kp2``).

An element that no bound names keeps the scenario's value. Each searched element is one
coordinate u in [0, 1]: ``low + u (high - low)`` on a linear scale, ``low (high/low)^u`` on a
log scale. The scale is chosen per bound: log when ``low > 0`` and ``high / low >= 10`` (gains
spanning a decade or more), linear otherwise (e.g. an adaptation gain from 0).

Both ends of a bound must be values the key itself accepts (its ``Spec``: ``min_time_in_phase``
from 0 to 10 s, a positive gain above 0, ...), and the mapping must not overflow (``high / low`` on
a log scale, ``high - low`` on a linear one): such bounds are refused when the file is read, not
when the first generation runs.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..schema import Vector, spec_fields
from ..text import brief, printable_key

LOG_RATIO = 10.0  #: high/low from which a bound with low > 0 is searched on a log scale
ON_BOUND = 0.01  #: a result within this fraction of the range of a bound is flagged "on a bound"


@dataclass(frozen=True)
class Coordinate:
    name: str  #: the bound's element name, e.g. "c1", "kp2"
    field: str  #: the controller field, e.g. "gains"
    index: int  #: element of the field
    low: float
    high: float
    log: bool

    def value(self, u):
        u = np.asarray(u, dtype=float)
        if self.log:
            return self.low * (self.high / self.low) ** u
        return self.low + u * (self.high - self.low)

    def unit(self, v):
        v = np.asarray(v, dtype=float)
        if self.log:
            return np.log(v / self.low) / math.log(self.high / self.low)
        return (v - self.low) / (self.high - self.low)


def element_names(ctrl) -> dict[str, tuple[str, int]]:
    """``{element name: (field, index)}`` for every numeric element of the controller ``ctrl``."""
    out = {}
    for f in spec_fields(ctrl):
        spec = f.metadata["spec"]
        if not spec.numeric or spec.size < 1:
            continue
        n = spec.size
        if n == 1:
            continue
        named = [s.strip() for s in spec.names.split(",")] if isinstance(spec, Vector) else []
        if len(named) == n and all(s.isidentifier() for s in named):
            keys = named
        else:
            keys = [f"{f.name}{i + 1}" for i in range(n)]
        for i, k in enumerate(keys):
            out[k] = (f.name, i)
    return out


def _pair(v, where):
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
        raise ConfigError(f"{where} = {brief(v)} must be [low, high], two numbers")
    try:
        lo, hi = float(v[0]), float(v[1])
    except OverflowError:
        raise ConfigError(f"{where} = {brief(v)} holds a number too large for a float; give finite bounds") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ConfigError(f"{where} = {brief(v)} must be finite")
    if not lo < hi:
        raise ConfigError(f"{where} = [{lo:g}, {hi:g}]: low must be below high; swap them or widen the range")
    return lo, hi


def _check_span(where, lo, hi, log):
    """The mapping from [0, 1] must stay finite over the whole range (no overflow of high - low or high / low)."""
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        span = math.log(hi / lo) if log else hi - lo
    if not math.isfinite(span) or span <= 0:
        scale = "high / low" if log else "high - low"
        raise ConfigError(f"{where} = [{lo!r}, {hi!r}]: {scale} overflows a float; narrow the range")


def _check_ends(where, spec, fname, ctrl, index, lo, hi):
    """Both ends must be values the controller's key accepts (its Spec's own range), as the batch
    engine checks them per run: a bound outside it would fail mid-run."""
    base = np.asarray(getattr(ctrl, fname), dtype=float).reshape(-1)
    for end, v in (("low", lo), ("high", hi)):
        row = base.copy()
        row[index] = v
        try:
            spec.check_array(row[None, :], f"{ctrl.kind}.{fname}")
        except ConfigError:
            raise ConfigError(f"{where} = [{lo!r}, {hi!r}]: the {end} end {v!r} is outside what {ctrl.type_name}'s "
                              f"{fname} accepts ({spec.describe()}{f' {spec.unit}' if spec.unit else ''}); give bounds within it") from None


class SearchSpace:
    """Bounds on some elements of a controller's numeric fields; maps unit points to gains."""

    def __init__(self, ctrl, bounds):
        if not isinstance(bounds, dict) or not bounds:
            raise ConfigError("tuning.bounds must be a table of gain = [low, high], e.g. bounds = { c1 = [1.0, 50.0] }")
        self.ctrl = ctrl
        fields = {f.name: f.metadata["spec"] for f in spec_fields(ctrl)}
        numeric = {k: s for k, s in fields.items() if s.numeric and s.size >= 1}
        elems = element_names(ctrl)
        coords: list[Coordinate] = []
        taken: dict[tuple[str, int], str] = {}
        for key, v in bounds.items():
            where = f"tuning.bounds.{printable_key(key)}"
            if key in numeric:
                n = numeric[key].size
                if isinstance(v, (list, tuple)) and v and all(isinstance(x, (list, tuple)) for x in v):
                    if len(v) != n:
                        raise ConfigError(f"{where} has {len(v)} [low, high] pairs; {key} has {n} elements: give one pair or {n}")
                    pairs = [_pair(x, f"{where}[{i}]") for i, x in enumerate(v)]
                else:
                    pairs = [_pair(v, where)] * n
                inv = {fi: nm for nm, fi in elems.items()}
                targets = [((key, i), inv.get((key, i), key)) for i in range(n)]
            elif key in elems:
                pairs = [_pair(v, where)]
                targets = [(elems[key], key)]
            else:
                allowed = sorted(set(numeric) | set(elems))
                close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.5)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ConfigError(
                    f"{where}: controller {ctrl.type_name!r} has no gain {str(key)[:80]!r}{hint}; it has {', '.join(allowed)}"
                )
            for ((fname, i), name), (lo, hi) in zip(targets, pairs):
                if (fname, i) in taken:
                    raise ConfigError(f"{where} bounds {fname}[{i}] again (already bounded by {taken[(fname, i)]!r}); give it once")
                spec = numeric[fname]
                if getattr(spec, "positive", False) and lo <= 0:
                    raise ConfigError(f"{where} = [{lo:g}, {hi:g}]: {fname} must be > 0; give a low bound above 0")
                if getattr(spec, "nonnegative", False) and lo < 0:
                    raise ConfigError(f"{where} = [{lo:g}, {hi:g}]: {fname} must be >= 0; give a low bound of at least 0")
                _check_ends(where, spec, fname, ctrl, i, lo, hi)
                log = lo > 0 and hi / lo >= LOG_RATIO
                _check_span(where, lo, hi, log)
                taken[(fname, i)] = key
                label = name if name != fname else (f"{fname}{i + 1}" if spec.size > 1 else fname)
                coords.append(Coordinate(label, fname, i, lo, hi, log))
        self.coords = tuple(coords)
        self.names = tuple(c.name for c in coords)
        self.dim = len(coords)
        self.base = {f: np.asarray(getattr(ctrl, f), dtype=float).reshape(-1) for f in sorted({c.field for c in coords})}

    def values(self, U) -> np.ndarray:
        """(k, dim) unit points -> (k, dim) gains."""
        U = np.clip(np.asarray(U, dtype=float), 0.0, 1.0)
        return np.column_stack([c.value(U[:, j]) for j, c in enumerate(self.coords)])

    def unit(self, V) -> np.ndarray:
        V = np.atleast_2d(np.asarray(V, dtype=float))
        return np.column_stack([c.unit(V[:, j]) for j, c in enumerate(self.coords)])

    def params(self, V) -> dict:
        """(k, dim) gains -> ``simulate_batch(params=...)``: each varied field as (k, size)."""
        V = np.atleast_2d(V)
        out = {f: np.tile(b, (V.shape[0], 1)) for f, b in self.base.items()}
        for j, c in enumerate(self.coords):
            out[c.field][:, c.index] = V[:, j]
        return out

    def controller(self, v):
        """The controller with the gains ``v`` (dim,)."""
        p = self.params(np.asarray(v, dtype=float)[None, :])
        return self.ctrl.replace(**{f: (a[0] if a.shape[1] > 1 else float(a[0, 0])) for f, a in p.items()})

    def start(self) -> np.ndarray:
        """The scenario's own gains as (dim,) values (they may lie outside the bounds)."""
        return np.array([self.base[c.field][c.index] for c in self.coords])

    def on_bound(self, v) -> list[str]:
        """Names of the coordinates of ``v`` within ON_BOUND of a bound, e.g. ``["c1 (high)"]``."""
        u = self.unit(v)[0]
        out = []
        for c, x in zip(self.coords, u):
            if x <= ON_BOUND:
                out.append(f"{c.name} (low {c.low:g})")
            elif x >= 1 - ON_BOUND:
                out.append(f"{c.name} (high {c.high:g})")
        return out

    def describe(self) -> list[dict]:
        return [{"name": c.name, "field": c.field, "index": c.index, "low": c.low, "high": c.high,
                 "scale": "log" if c.log else "linear"} for c in self.coords]


def bound_names_table() -> str:
    """The docs' table of every registered controller's bound names (docs/tuning.md)."""
    from ..schema import REGISTRY

    rows = ["| controller | bound names |", "|---|---|"]
    for name, cls in REGISTRY["controller"].items():
        if not cls.__module__.startswith("kneelab."):  # a user's (or a test's) controller: not kneelab's docs
            continue
        elems = element_names(cls)
        fields = {}
        for k, (f, _i) in elems.items():
            fields.setdefault(f, []).append(k)
        parts = [f"{' '.join(ks)} (or `{f}`)" for f, ks in fields.items()]
        parts += [f.name for f in spec_fields(cls) if f.metadata["spec"].numeric and f.metadata["spec"].size == 1]
        if parts:
            rows.append(f"| `{name}` | {'; '.join(parts)} |")
    return "\n".join(rows) + "\n"

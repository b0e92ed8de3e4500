"""Components written once: typed parameter fields, the registry, and the packed layout.

A *component* (controller, reference, disturbance, sensor model) is a frozen dataclass. Each of
its TOML keys is a dataclass field made with :func:`param`, which carries a :class:`Spec`: the
field's type, its checks, its unit and how it packs into the float vector its compiled kernel
reads. Everything else is derived from those fields, never listed by hand:

* validation (``__post_init__`` of :class:`Component`), with errors naming the key;
* the TOML reader and writer (:func:`from_table`, :func:`to_table`);
* the packed parameter vector and its layout (:meth:`Component.pack`, :meth:`Component.layout`),
  which ``simulate_batch`` uses to vary any numeric field per run;
* the registry (:func:`register`), the CLI's choices and the contract test
  (:func:`kneelab.check_controller`).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError

KINDS = ("controller", "reference", "disturbance")
#: |angle| [rad] a scenario's initial state and a reference accept: two full turns. Every pose of
#: the leg has its (absolute) angles within +-pi; the margin allows an angle carried over from a
#: wound-up run, and the bound refuses 1e6 rad and degrees typed as radians beyond 720.
MAX_ANGLE = 4 * math.pi
REGISTRY: dict[str, dict[str, type]] = {kind: {} for kind in KINDS}


SHOW_CHARS = 80  #: a value echoed in an error message is cut to this many characters (and '…')


def _short(v, limit: int = SHOW_CHARS) -> str:
    """``repr(v)`` on one line, cut to ``limit`` characters plus '…' (an error names a huge value without flooding)."""
    if isinstance(v, np.ndarray) and v.size > 8:
        return f"array of shape {v.shape}"
    try:
        s = repr(v)
    except Exception:  # a user's object whose repr fails still gets a message
        s = f"<{type(v).__name__}>"
    s = s.replace("\n", "\\n").replace("\r", "\\r")
    return s if len(s) <= limit else s[:limit] + "…"


class ArgumentError(ConfigError, TypeError):
    """A constructor called with an unknown keyword, a positional argument where keywords are
    required, or a required key missing: a :class:`ConfigError` (bad input, one line naming the key
    and the fix) that is also a ``TypeError``, as Python reports a bad call."""


def closest(name, options) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``options`` to ``name`` (difflib), else ``""``."""
    if not isinstance(name, str):
        return ""
    m = difflib.get_close_matches(name, list(options), n=1, cutoff=0.6)
    return f" (did you mean {m[0]!r}?)" if m else ""


def _call_info(cls):
    """(init field names, positional field names in order, required names) of a dataclass, cached per class."""
    info = cls.__dict__.get("_kneelab_call_info")
    if info is None:
        fs = [f for f in dataclasses.fields(cls) if f.init]
        names = tuple(f.name for f in fs)
        positional = tuple(f.name for f in fs if not f.kw_only)
        required = tuple(f.name for f in fs if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)
        info = (names, positional, required)
        type.__setattr__(cls, "_kneelab_call_info", info)
    return info


def check_call(cls, args: tuple, kwargs: dict, label: str | None = None):
    """Check a call ``cls(*args, **kwargs)`` of a dataclass before it runs: every keyword is a field,
    positional arguments only for the leading fields the class names in ``positional_keys``, every
    required field given. Raises :class:`ArgumentError` naming the key and the fix."""
    if not dataclasses.is_dataclass(cls):
        return
    names, positional, required = _call_info(cls)
    label = label or cls.__name__
    allowed_pos = tuple(getattr(cls, "positional_keys", ()))
    if allowed_pos != positional[: len(allowed_pos)]:
        raise ArgumentError(f"{label}.positional_keys = {allowed_pos!r} must be the leading fields in order, {positional[:len(allowed_pos)]!r}")
    if len(args) > len(allowed_pos):
        i = len(allowed_pos)
        value = _short(args[i], 40)
        order = positional + tuple(n for n in names if n not in positional)  # keyword-only fields (LegParams) in order
        target = order[i] if i < len(order) else None
        if not allowed_pos:
            fix = f"write {label}({target}={value})" if target else f"give its keys by name: {', '.join(names) or 'it has none'}"
            raise ArgumentError(f"{label}() takes keyword arguments only, got the positional argument {value}; {fix}")
        fix = f"write {target}={value}" if target else "remove it"
        raise ArgumentError(f"{label}() takes at most {len(allowed_pos)} positional argument(s) ({', '.join(allowed_pos)}), "
                            f"got {len(args)}; give the others by name: {fix}")
    given = set(positional[: len(args)])
    for key in kwargs:
        if key not in names and key in getattr(cls, "moved_keys", {}):
            raise ArgumentError(cls.moved_keys[key])
        if key not in names:
            raise ArgumentError(f"{label}() has no key {_short(key, 40)}{closest(key, names)}; "
                                f"allowed keys: {', '.join(sorted(names)) or 'none'}")
        if key in given:
            raise ArgumentError(f"{label}() got {key} twice, by position and by name; give it once")
    missing = [n for n in required if n not in kwargs and n not in given]
    if missing:
        raise ArgumentError(f"{label}() needs {', '.join(missing)}; give {'it' if len(missing) == 1 else 'them'} by name, "
                            f"e.g. {label}({missing[0]}=...)")


class CheckedCall(type):
    """Metaclass of kneelab's frozen dataclasses (components, LegParams, Scenario): a bad call
    (unknown keyword, positional argument, missing key) is an :class:`ArgumentError` naming the key,
    not dataclasses' raw ``TypeError``. Only explicit calls are checked (pickle and copy are not calls)."""

    def __call__(cls, *args, **kwargs):
        check_call(cls, args, kwargs)
        return super().__call__(*args, **kwargs)


def _is_number(v) -> bool:
    return isinstance(v, (numbers.Real, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _to_float(v, key: str) -> float:
    if not _is_number(v):
        raise ConfigError(f"{key} = {_short(v)} is not a number")
    try:
        f = float(v)
    except OverflowError:
        raise ConfigError(f"{key} = {_short(v)} is too large for a float; give a finite number") from None
    return f


@dataclass(frozen=True)
class Spec:
    """How one field is checked, written and packed. Subclasses set ``size`` (packed floats)."""

    unit: str = ""
    doc: str = ""
    size = 1
    numeric = True  #: can be varied per run in simulate_batch

    def check(self, value, key):  # -> the normalised value; every Spec below overrides it
        return value

    def encode(self, value) -> list[float]:
        return [float(value)]

    def to_toml(self, value):
        return float(value)

    def describe(self) -> str:
        return "a number"

    def check_array(self, arr: np.ndarray, key: str) -> np.ndarray:
        """Vectorised check of an (n, size) array of packed values (for simulate_batch)."""
        raise ConfigError(f"{key} cannot be varied per run")


def _bounds_check(x, key, positive, nonnegative, low=None, high=None, unit=""):
    x = np.asarray(x, dtype=float)
    u = f" {unit}" if unit else ""
    rng = f"; give a value from {low:g} to {high:g}{u}" if low is not None and high is not None else ""
    if not np.all(np.isfinite(x)):
        raise ConfigError(f"{key} = {_show(x)} must be finite")
    if positive and np.any(x <= 0):
        raise ConfigError(f"{key} = {_show(x)}{u} must be > 0{rng}")
    if nonnegative and np.any(x < 0):
        raise ConfigError(f"{key} = {_show(x)}{u} must be >= 0{rng}")
    if low is not None and np.any(x < low):
        raise ConfigError(f"{key} = {_show(x)}{u} must be >= {low:g}{u}{rng}")
    if high is not None and np.any(x > high):
        raise ConfigError(f"{key} = {_show(x)}{u} must be <= {high:g}{u}{rng}")


def _show(x):
    x = np.asarray(x)
    if x.ndim == 0:
        return f"{float(x):g}"
    if x.size > 8:
        return f"array of shape {x.shape}"
    return "[" + ", ".join(f"{v:g}" for v in x.ravel()) + "]"


@dataclass(frozen=True)
class Real(Spec):
    positive: bool = False
    nonnegative: bool = False
    low: float | None = None
    high: float | None = None
    optional: bool = False  #: None allowed (the component resolves it; packs as 0)

    def check(self, value, key):
        if value is None and self.optional:
            return None
        v = _to_float(value, key)
        _bounds_check(v, key, self.positive, self.nonnegative, self.low, self.high, self.unit)
        return v

    def describe(self):
        if self.low is not None and self.high is not None:
            return f"a number from {self.low:g} to {self.high:g}"
        out = "a number" + (f" >= {self.low:g}" if self.low is not None else " > 0" if self.positive else " >= 0" if self.nonnegative else "")
        if self.high is not None:
            out += f" {'and ' if out != 'a number' else ''}at most {self.high:g}"
        return out

    def encode(self, value):
        return [0.0 if value is None else float(value)]

    def check_array(self, arr, key):
        _bounds_check(arr, key, self.positive, self.nonnegative, self.low, self.high)
        return arr


@dataclass(frozen=True)
class Vector(Spec):
    """``n`` numbers; with ``broadcast`` a single number stands for all of them (per-joint values)."""

    n: int = 2
    broadcast: bool = True
    positive: bool = False
    nonnegative: bool = False
    names: str = "link 1, link 2"
    high: float | None = None  #: bound on |value| (refuses values that overflow downstream)
    increasing: bool = False  #: each value above the one before (a range: [low, high])

    @property
    def size(self):
        return self.n

    def describe(self):
        pre = "a number or " if self.broadcast else ""
        cond = " > 0" if self.positive else " >= 0" if self.nonnegative else ""
        bound = "" if self.high is None else f" and at most {self.high:.4g}" if cond else f", each within +-{self.high:.4g}"
        inc = ", increasing" if self.increasing else ""
        return f"{pre}a list of {self.n} numbers{cond}{bound}{inc} [{self.names}]"

    def check(self, value, key):
        if self.broadcast and _is_number(value):
            value = [value] * self.n
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} = {_short(value)} must be {self.describe()}")
        if len(value) != self.n:
            raise ConfigError(f"{key} = {_short(value)} has {len(value)} values; it must be {self.describe()}")
        for i, v in enumerate(value):
            if not _is_number(v):
                raise ConfigError(f"{key}[{i}] = {_short(v)} is not a number; {key} must be {self.describe()}")
        arr = np.array([_to_float(v, f"{key}[{i}]") for i, v in enumerate(value)], dtype=float)
        _bounds_check(arr, key, self.positive, self.nonnegative)
        if self.high is not None and np.any(np.abs(arr) > self.high):
            u = f" {self.unit}" if self.unit else ""
            raise ConfigError(f"{key} = {_show(arr)}{u} is beyond +-{self.high:g}{u}; give values within +-{self.high:g}{u}")
        if self.increasing and not np.all(np.diff(arr) > 0):
            raise ConfigError(f"{key} = {_show(arr)} must be increasing [{self.names}]: low < high")
        arr.setflags(write=False)
        return arr

    def encode(self, value):
        return [float(v) for v in value]

    def to_toml(self, value):
        return [float(v) for v in value]

    def check_array(self, arr, key):
        _bounds_check(arr, key, self.positive, self.nonnegative)
        if self.high is not None and np.any(np.abs(arr) > self.high):
            raise ConfigError(f"{key} has values beyond +-{self.high:g}")
        return arr


@dataclass(frozen=True)
class Choice(Spec):
    options: tuple = ()
    numeric = False

    def check(self, value, key):
        if not isinstance(value, str) or value not in self.options:
            raise ConfigError(f"{key} = {_short(value)} is not allowed; use one of {', '.join(map(repr, self.options))}")
        return value

    def encode(self, value):
        return [float(self.options.index(value))]

    def to_toml(self, value):
        return value

    def describe(self):
        return "one of " + ", ".join(map(repr, self.options))


@dataclass(frozen=True)
class Flag(Spec):
    numeric = False

    def check(self, value, key):
        if not isinstance(value, (bool, np.bool_)):
            raise ConfigError(f"{key} = {_short(value)} must be true or false")
        return bool(value)

    def encode(self, value):
        return [1.0 if value else 0.0]

    def to_toml(self, value):
        return bool(value)

    def describe(self):
        return "true or false"


@dataclass(frozen=True)
class Integer(Spec):
    low: int | None = None
    high: int | None = None
    optional: bool = False  #: None allowed (packs as 0)
    numeric = False

    def check(self, value, key):
        if value is None and self.optional:
            return None
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            extra = " or absent" if self.optional else ""
            raise ConfigError(f"{key} = {_short(value)} must be a whole number{extra}")
        v = int(value)
        if self.low is not None and v < self.low:
            raise ConfigError(f"{key} = {v} must be >= {self.low}")
        if self.high is not None and v > self.high:
            raise ConfigError(f"{key} = {v} must be <= {self.high}")
        return v

    def encode(self, value):
        return [0.0 if value is None else float(value)]

    def to_toml(self, value):
        return value

    def describe(self):
        return "a whole number"


@dataclass(frozen=True)
class Text(Spec):
    size = 0
    numeric = False

    def check(self, value, key):
        if not isinstance(value, str):
            raise ConfigError(f"{key} = {_short(value)} must be a string")
        return value

    def encode(self, value):
        return []

    def to_toml(self, value):
        return value

    def describe(self):
        return "a string"


REQUIRED = dataclasses.MISSING  #: the default of a key that must be given (put such fields first)


def param(default, spec: Spec, doc: str = ""):
    """A component field: its default (or :data:`REQUIRED`), its :class:`Spec` and a one-line
    description with units."""
    if doc and not spec.doc:
        spec = dataclasses.replace(spec, doc=doc)
    if default is REQUIRED:
        return field(metadata={"spec": spec})
    if isinstance(default, (list, tuple)):
        return field(default=tuple(default), metadata={"spec": spec})
    return field(default=default, metadata={"spec": spec})


def spec_fields(cls_or_obj) -> list[dataclasses.Field]:
    """The TOML fields of a component, in order."""
    return [f for f in dataclasses.fields(cls_or_obj) if "spec" in f.metadata]


class Component(metaclass=CheckedCall):
    """Base of every registered component. Subclasses are ``@dataclass(frozen=True, eq=False)``.

    Class attributes a subclass sets: ``kernel`` (a numba ``@njit`` function with its kind's
    signature, see ``docs/architecture.md``), and optionally ``state_names`` (a tuple of column
    names, one per float of state). ``type_name`` and ``kind`` are set by :func:`register`.

    Keys are given by name: ``PID(kp=1.0)``; ``PID(1.0)`` and ``PID(kpp=1.0)`` are
    :class:`ArgumentError` s naming the key. A class may list in ``positional_keys`` the leading
    fields that may also be given by position (``Constant((1.0, 0.5))``: ``("value",)``).
    """

    kind = "component"
    type_name = "?"
    kernel = None
    state_names: tuple = ()
    positional_keys: tuple = ()  #: leading fields that may be given by position (none by default)

    def __post_init__(self):
        where = f"{self.kind}"
        for f in spec_fields(self):
            spec = f.metadata["spec"]
            object.__setattr__(self, f.name, spec.check(getattr(self, f.name), f"{where}.{f.name}"))
        self.validate()

    def validate(self):
        """Cross-field checks; override (raise ConfigError naming the keys)."""

    def report(self) -> dict:
        """Facts about this component worth recording with a run (a gait fit's error, ...)."""
        return {}

    def warnings(self, scenario) -> list[str]:
        """What is suspicious about this component in ``scenario`` (possible, so not refused)."""
        return []

    # -- data ---------------------------------------------------------------------------------
    def values(self) -> dict:
        return {f.name: getattr(self, f.name) for f in spec_fields(self)}

    def replace(self, **changes):
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ArgumentError(f"{self.kind} {self.type_name!r} has no key {_short(unknown[0], 40)}{closest(unknown[0], names)}; "
                                f"keys: {', '.join(sorted(names))}")
        return dataclasses.replace(self, **changes)

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not np.array_equal(np.asarray(a), np.asarray(b)):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None

    def __repr__(self):
        def show(v):
            return repr(v.tolist()) if isinstance(v, np.ndarray) else repr(v)

        inner = ", ".join(f"{k}={show(v)}" for k, v in self.values().items())
        return f"{type(self).__name__}({inner})"

    # -- packing --------------------------------------------------------------------------------
    def pack_prefix(self) -> list[float]:
        """Floats packed *before* the fields (a controller's nominal model)."""
        return []

    def pack(self) -> np.ndarray:
        """The float64 vector the kernel reads: :meth:`pack_prefix`, then every field in order."""
        out = list(self.pack_prefix())
        for f in spec_fields(self):
            out += f.metadata["spec"].encode(getattr(self, f.name))
        return np.array(out, dtype=np.float64)

    @classmethod
    def layout(cls, prefix: int = 0) -> dict[str, slice]:
        """``{field: slice}`` into :meth:`pack`'s vector (``prefix``: the length of the prefix)."""
        out, i = {}, prefix
        for f in spec_fields(cls):
            n = f.metadata["spec"].size
            out[f.name] = slice(i, i + n)
            i += n
        return out

    def initial_state(self) -> np.ndarray:
        return np.zeros(len(self.state_names))


def register(kind: str, name: str):
    """Class decorator: register a component class under ``kind`` (controller, reference,
    disturbance) and TOML ``type = name``. Registering a name twice replaces the entry (so a
    user can re-run a script); a name of a built-in cannot be taken by a different class."""
    if kind not in REGISTRY:
        raise ConfigError(f"kind {kind!r} is unknown; use one of {', '.join(KINDS)}")

    def deco(cls):
        old = REGISTRY[kind].get(name)
        if old is not None and old.__module__.startswith("kneelab.") and old.__qualname__ != cls.__qualname__:
            raise ConfigError(f"{kind} type {name!r} is a built-in; register your component under another name")
        if dataclasses.is_dataclass(cls):
            positional = _call_info(cls)[1]
            keys = tuple(getattr(cls, "positional_keys", ()))
            if keys != positional[: len(keys)]:
                raise ConfigError(f"{cls.__name__}.positional_keys = {keys!r} must be its leading fields in order, {positional[:len(keys)]!r}")
        cls.kind = kind
        cls.type_name = name
        REGISTRY[kind][name] = cls
        return cls

    return deco


def types(kind: str) -> list[str]:
    return list(REGISTRY[kind])


def _check_table(table, where: str):
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}] must be a table (key = value lines under [{where}]), got {_kind_of(table)}")


def _kind_of(v) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "a list"
    return type(v).__name__


def from_table(kind: str, table, where: str | None = None, default_type: str | None = None, extra: dict | None = None):
    """Build a registered component from its TOML table (``type`` + its fields)."""
    where = where or kind
    _check_table(table, where)
    registry = REGISTRY[kind]
    t = table.get("type", default_type)
    if t is None:
        raise ConfigError(f"[{where}] needs a type; use one of {', '.join(map(repr, registry))}")
    if not isinstance(t, str) or t not in registry:
        raise ConfigError(f"{where}.type = {_short(t)} is unknown; use one of {', '.join(map(repr, registry))}")
    cls = registry[t]
    allowed = {f.name for f in spec_fields(cls)}
    for key in table:
        if key != "type" and key not in allowed:
            raise ConfigError(f"unknown key {where}.{_safe(key)} for type {t!r}; allowed keys: {', '.join(sorted(allowed | {'type'}))}")
    kwargs = {k: v for k, v in table.items() if k != "type"}
    for f in spec_fields(cls):
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING and f.name not in kwargs:
            spec = f.metadata["spec"]
            raise ConfigError(f"{where}.{f.name} is required for type {t!r}: {spec.doc or spec.describe()}")
    try:
        return cls(**kwargs, **(extra or {}))
    except ConfigError as exc:
        msg = str(exc)
        if msg.startswith(f"{kind}."):
            msg = where + msg[len(kind):]
        raise ConfigError(msg) from None


def to_table(obj) -> dict:
    """The TOML table of a component: ``type`` and every field, defaults made explicit."""
    out = {"type": obj.type_name}
    for f in spec_fields(obj):
        v = getattr(obj, f.name)
        if v is None:
            continue
        out[f.name] = f.metadata["spec"].to_toml(v)
    return out


def _safe(key) -> str:
    """A key as it may be echoed on one terminal line (control characters escaped)."""
    s = str(key)
    if s.isprintable() and s.strip() == s and s:
        return s
    return repr(s)


def field_docs(cls) -> list[tuple[str, object, str, str]]:
    """(key, default, what it takes, doc) for each field of a component class."""
    rows = []
    for f in spec_fields(cls):
        spec = f.metadata["spec"]
        default = f.default
        rows.append((f.name, default, spec.describe() + (f" [{spec.unit}]" if spec.unit else ""), spec.doc))
    return rows


def finite_or_none(x):
    """A float for JSON: None for NaN/inf (strict JSON has no such numbers)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _fmt_default(v) -> str:
    if v is dataclasses.MISSING:
        return "required"
    if v is None:
        return "—"
    if isinstance(v, tuple):
        return "`[" + ", ".join(f"{x:g}" for x in v) + "]`"
    if isinstance(v, bool):
        return f"`{str(v).lower()}`"
    if isinstance(v, str):
        return f'`"{v}"`'
    return f"`{v:g}`"


def markdown_tables() -> str:
    """The key tables of every registered component and of ``[sensors]``, as Markdown.

    ``docs/scenario-files.md`` holds this text between its ``<!-- keys -->`` markers; a test checks
    that it is current. Regenerate every generated block with ``python scripts/gen_docs.py --write``."""
    from .sensors import Sensors

    out = []

    def table(cls):
        rows = ["| key | default | takes | meaning |", "|---|---|---|---|"]
        for key, default, takes, doc in field_docs(cls):
            rows.append(f"| `{key}` | {_fmt_default(default)} | {takes} | {doc} |")
        return "\n".join(rows)

    for kind, title in (("controller", "[controller]"), ("reference", "[reference]"), ("disturbance", "[[disturbance]]")):
        out.append(f"### `{title}` types\n")
        for name, cls in REGISTRY[kind].items():
            if not cls.__module__.startswith("kneelab."):
                continue  # a user's component is documented where it is written
            doc = (cls.__doc__ or "").strip().splitlines()[0]
            out.append(f"#### `type = \"{name}\"`\n\n{doc}\n")
            out.append(table(cls) if spec_fields(cls) else "(no keys)")
            out.append("")
    out.append("### `[sensors]`\n")
    out.append(table(Sensors))
    return "\n".join(out) + "\n"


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
  (:func:`kneelab.check_component`, :func:`kneelab.check_controller`).

A component type in a file is a registered name (``type = "pid"``), the name of an installed
package's entry point in the group :data:`ENTRY_POINT_GROUP` (loaded when the name is first
asked for), or a class path ``type = "package.module:Class"`` (:func:`component_class`).

The contract is checked when a class registers and when its kernel is assigned
(:func:`check_class`, :func:`check_kernel`): a frozen dataclass with ``eq=False`` whose fields are
made with :func:`param`, and an ``@njit`` kernel taking its kind's arguments
(:data:`KERNEL_SIGNATURES`). Each mistake is one sentence naming the class and the fix.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import inspect
import math
import re
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError
from .text import SHOW_CHARS, brief, class_label, is_number, kind_of, numbers_brief, printable_key  # noqa: F401  (SHOW_CHARS re-exported)

KINDS = ("controller", "reference", "disturbance", "sensors")  #: the kinds with a kernel, run by the engine
#: the kinds whose components run in Python around the engine, without a kernel: kind -> (its base
#: class as "module:Class", how a user names it). A ``[[fault]]`` of the supervised run is one.
PYTHON_KINDS = {"fault": ("kneelab.runtime.faults:Fault", "kneelab.runtime.faults.Fault")}
#: |angle| [rad] a scenario's initial state and a reference accept: two full turns. Every pose of
#: the leg has its (absolute) angles within +-pi; the margin allows an angle carried over from a
#: wound-up run, and the bound refuses 1e6 rad and degrees typed as radians beyond 720.
MAX_ANGLE = 4 * math.pi
REGISTRY: dict[str, dict[str, type]] = {kind: {} for kind in (*KINDS, *PYTHON_KINDS)}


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
        value = brief(args[i], 40)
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
            raise ArgumentError(f"{label}() has no key {brief(key, 40)}{closest(key, names)}; "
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
    not dataclasses' raw ``TypeError``. Only explicit calls are checked (pickle and copy are not calls).

    Assigning a component class's kernel after the class (``MyDist.kernel = my_kernel``, the
    documented pattern: a kernel reads the class's layout) checks it as :func:`register` does:
    an ``@njit`` function taking the kind's arguments (:func:`check_kernel`)."""

    def __call__(cls, *args, **kwargs):
        check_call(cls, args, kwargs)
        return super().__call__(*args, **kwargs)

    def __setattr__(cls, name, value):
        if name == "kernel" and value is not None and getattr(cls, "kind", None) in KERNEL_SIGNATURES:
            check_kernel(cls, value)
        super().__setattr__(name, value)


def _to_float(v, key: str) -> float:
    if not is_number(v):
        raise ConfigError(f"{key} = {brief(v)} is not a number")
    try:
        f = float(v)
    except OverflowError:
        raise ConfigError(f"{key} = {brief(v)} is too large for a float; give a finite number") from None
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
        raise ConfigError(f"{key} = {numbers_brief(x)} must be finite")
    if positive and np.any(x <= 0):
        raise ConfigError(f"{key} = {numbers_brief(x)}{u} must be > 0{rng}")
    if nonnegative and np.any(x < 0):
        raise ConfigError(f"{key} = {numbers_brief(x)}{u} must be >= 0{rng}")
    if low is not None and np.any(x < low):
        raise ConfigError(f"{key} = {numbers_brief(x)}{u} must be >= {low:g}{u}{rng}")
    if high is not None and np.any(x > high):
        raise ConfigError(f"{key} = {numbers_brief(x)}{u} must be <= {high:g}{u}{rng}")


@dataclass(frozen=True)
class Real(Spec):
    positive: bool = False
    nonnegative: bool = False
    low: float | None = None
    high: float | None = None
    optional: bool = False  #: None allowed (the component resolves it; packs as 0)
    what: str = ""  #: what it takes, e.g. "a finite weight >= 0": then every refusal is "<key> = <value> must be <what>"

    def check(self, value, key):
        if value is None and self.optional:
            return None
        if self.what:
            try:
                return self.check_plain(value, key)
            except ConfigError:
                raise ConfigError(f"{key} = {brief(value)} must be {self.what}") from None
        return self.check_plain(value, key)

    def check_plain(self, value, key):
        v = _to_float(value, key)
        _bounds_check(v, key, self.positive, self.nonnegative, self.low, self.high, self.unit)
        return v

    def describe(self):
        if self.what:
            return self.what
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
        if self.broadcast and is_number(value):
            value = [value] * self.n
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} = {brief(value)} must be {self.describe()}")
        if len(value) != self.n:
            raise ConfigError(f"{key} = {brief(value)} has {len(value)} values; it must be {self.describe()}")
        for i, v in enumerate(value):
            if not is_number(v):
                raise ConfigError(f"{key}[{i}] = {brief(v)} is not a number; {key} must be {self.describe()}")
        arr = np.array([_to_float(v, f"{key}[{i}]") for i, v in enumerate(value)], dtype=float)
        _bounds_check(arr, key, self.positive, self.nonnegative)
        if self.high is not None and np.any(np.abs(arr) > self.high):
            u = f" {self.unit}" if self.unit else ""
            raise ConfigError(f"{key} = {numbers_brief(arr)}{u} is beyond +-{self.high:g}{u}; give values within +-{self.high:g}{u}")
        if self.increasing and not np.all(np.diff(arr) > 0):
            raise ConfigError(f"{key} = {numbers_brief(arr)} must be increasing [{self.names}]: low < high")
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
            raise ConfigError(f"{key} = {brief(value)} is not allowed; use one of {', '.join(map(repr, self.options))}")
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
            raise ConfigError(f"{key} = {brief(value)} must be true or false")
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
    what: str = ""  #: what it takes, e.g. "a whole number from 1 to 10000": then every refusal is "<key> = <value> must be <what>"
    numeric = False

    def check(self, value, key):
        if value is None and self.optional:
            return None
        if self.what:
            try:
                return self.check_plain(value, key)
            except ConfigError:
                raise ConfigError(f"{key} = {brief(value)} must be {self.what}") from None
        return self.check_plain(value, key)

    def check_plain(self, value, key):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            extra = " or absent" if self.optional else ""
            raise ConfigError(f"{key} = {brief(value)} must be a whole number{extra}")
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
        return self.what or "a whole number"


@dataclass(frozen=True)
class Text(Spec):
    optional: bool = False  #: None (absent) allowed
    size = 0
    numeric = False

    def check(self, value, key):
        if value is None and self.optional:
            return None
        if not isinstance(value, str):
            raise ConfigError(f"{key} = {brief(value)} must be a string")
        return value

    def encode(self, value):
        return []

    def to_toml(self, value):
        return value

    def describe(self):
        return "a string"


_COUNT = ("no", "one", "two", "three", "four")


def _word(n: int) -> str:
    return _COUNT[n] if 0 <= n < len(_COUNT) else str(n)


def _count(n: int, item: str) -> str:
    return f"{_word(n)} {item}{'' if n == 1 else 's'}"


@dataclass(frozen=True)
class Names(Spec):
    """A list of strings (a TOML array), kept as a tuple: file names, or with ``options`` names
    from a closed set; ``distinct``: each once; ``at_least``: that many or more; ``optional``:
    None (absent) allowed."""

    item: str = "name"  #: what one string is, singular ("part", "scenario file name")
    example: str = ""  #: a valid value for the fix, TOML-written
    options: tuple = ()
    among: str = ""  #: what the options are of, e.g. "the cost" ("which is not a part of the cost")
    distinct: bool = False
    at_least: int = 0
    why: str = ""  #: said after a list that is too short, e.g. "for a Pareto front"
    optional: bool = False
    size = 0
    numeric = False

    def check(self, value, key):
        if value is None and self.optional:
            return None
        if isinstance(value, tuple):
            value = list(value)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            eg = f", e.g. {self.example}" if self.example else ""
            raise ConfigError(f"{key} = {brief(value)} must be a list of {self.item}s{eg}")
        if self.options:
            for v in value:
                if v not in self.options:
                    of = f" of {self.among}" if self.among else ""
                    raise ConfigError(f"{key} names {brief(v)}, which is not a {self.item}{of}; the {self.item}s are {', '.join(self.options)}")
        if self.distinct and len(set(value)) != len(value):
            raise ConfigError(f"{key} = {brief(value)} names a {self.item} twice; give each once")
        if len(value) < self.at_least:
            why = f" {self.why}" if self.why else ""
            raise ConfigError(f"{key} = {brief(value)} has {_count(len(value), self.item)}; give {_word(self.at_least)} or more{why}")
        return tuple(value)

    def encode(self, value):
        return []

    def to_toml(self, value):
        return list(value)

    def describe(self):
        cond = f"{_word(self.at_least)} or more " if self.at_least else ""
        each = ", each once" if self.distinct else ""
        of = f" of {', '.join(map(repr, self.options))}" if self.options else ""
        return f"a list of {cond}{self.item}s{of}{each}"


@dataclass(frozen=True)
class Table(Spec):
    """A TOML table (a dict), checked as a whole by its reader (``what``: what its keys and values are)."""

    what: str = "a table"
    optional: bool = False
    size = 0
    numeric = False

    def check(self, value, key):
        if value is None and self.optional:
            return None
        if not isinstance(value, dict):
            raise ConfigError(f"{key} must be {self.what}, got {kind_of(value)}")
        return value

    def encode(self, value):
        return []

    def to_toml(self, value):
        return value

    def describe(self):
        return self.what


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
    """The TOML fields of a component (or of any dataclass with :func:`param` fields), in order."""
    return [f for f in dataclasses.fields(cls_or_obj) if "spec" in f.metadata]


def check_fields(obj, where: str, key: str = "{where}.{name}") -> None:
    """Check and normalise every :func:`param` field of the frozen dataclass ``obj`` in place, in
    order (``__post_init__`` of a component, of ``[simulation]``'s Scenario); an error names the
    key as ``key`` formatted (``<where>.<field>``; an optimizer's: ``"option {name}"``)."""
    for f in spec_fields(obj):
        object.__setattr__(obj, f.name, f.metadata["spec"].check(getattr(obj, f.name), key.format(where=where, name=f.name)))


def keys_from_table(cls, table, key: str, where: str | None = None, unknown: str = "unknown key", allowed: str = "allowed keys:"):
    """The :func:`param` dataclass ``cls`` built from the TOML table ``table`` found at ``key`` (e.g.
    ``"tuning"``), whose ``__post_init__`` checks its fields with :func:`check_fields` under ``key``:
    a key that is no field is refused (``"<unknown> <key>.<name>; <allowed> ..."``, the fields in
    order), then a missing required field, then each field by its Spec. ``where`` (a file) starts
    every message (``"<where>: ..."``)."""
    pre = f"{where}: " if where else ""
    names = [f.name for f in spec_fields(cls)]
    if not isinstance(table, dict):
        raise ConfigError(f"{pre}{key} must be a table, got {kind_of(table)}")
    for k in table:
        if k not in names:
            raise ConfigError(f"{pre}{unknown} {key}.{printable_key(k)}; {allowed} {', '.join(names)}")
    for f in spec_fields(cls):
        if f.default is dataclasses.MISSING and f.name not in table:
            spec = f.metadata["spec"]
            raise ConfigError(f"{pre}{key}.{f.name} is required: {spec.describe()}{', e.g. ' + spec.example if getattr(spec, 'example', '') else ''}")
    try:
        return cls(**table)
    except ConfigError as exc:
        raise ConfigError(f"{pre}{exc}") from None


def fields_table(obj) -> dict:
    """Every :func:`param` field of ``obj`` as its TOML value, in order (a None is left out)."""
    out = {}
    for f in spec_fields(obj):
        v = getattr(obj, f.name)
        if v is not None:
            out[f.name] = f.metadata["spec"].to_toml(v)
    return out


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
    #: dataclass fields that are not TOML keys on purpose (a controller's ``model``); any other
    #: field must be made with :func:`param` (:func:`check_class`)
    plain_fields: tuple = ()

    def __post_init__(self):
        check_fields(self, self.kind)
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
            raise ArgumentError(f"{self.kind} {self.type_name!r} has no key {brief(unknown[0], 40)}{closest(unknown[0], names)}; "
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

    def __reduce_ex__(self, protocol):
        # a class kneelab registered when a file named it (a class path, an entry point) is not
        # registered by importing its module: rebuild it through that name in the new process
        name = type(self).__dict__.get("_kneelab_loaded_as")
        if name is None:
            return super().__reduce_ex__(protocol)
        return (_rebuild, (self.kind, name, dict(self.__dict__)))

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


# -- the contract, checked early ---------------------------------------------------------------

#: What each kernel argument is, by its name in :data:`KERNEL_SIGNATURES`, in the words of the
#: messages; :func:`_numba_type` turns the words into the numba type the engine passes.
ARGUMENTS = {
    "p": "float64 array",  # the packed parameters
    "s": "float64 array",  # the state, updated in place
    "rng": "uint64 array",  # the run's random stream (kneelab.engine.rng)
    "t": "float64",  # the time [s]
    "y": "4-tuple of float64",  # the measured state (q1, q2, qd1, qd2)
    "x": "4-tuple of float64",  # the true state (q1, q2, qd1, qd2)
    "r": "6-tuple of float64",  # the reference sample
    "T": "float64",  # the control period [s]
    "limit": "float64",  # the torque limit [N m]
}


@dataclass(frozen=True)
class KernelSignature:
    """The kernel every component of one kind has: its arguments by name (:data:`ARGUMENTS`),
    the floats it returns, and the base class a component of the kind derives from."""

    kind: str
    name: str  #: what docs/architecture.md calls it (ctrl, ref, dist, sense)
    params: tuple  #: argument names, in order
    returns: tuple  #: names of the float64s it returns
    base: str  #: "module:Class" of the kind's base class
    base_public: str  #: how a user names that base

    def text(self) -> str:
        """``dist(p, t, x) -> (F1, F2)``."""
        return f"{self.name}({', '.join(self.params)}) -> ({', '.join(self.returns)})"

    def types_text(self) -> str:
        """``(p, t, x) = (float64 array, float64, 4-tuple of float64)``."""
        return f"({', '.join(self.params)}) = ({', '.join(ARGUMENTS[a] for a in self.params)})"

    def numba_types(self) -> tuple:
        """The numba types of the arguments, as the engine passes them."""
        return tuple(_numba_type(a) for a in self.params)

    def base_class(self):
        mod, _, attr = self.base.partition(":")
        return getattr(importlib.import_module(mod), attr)


def _numba_type(arg: str):
    from numba import types as nt

    return {
        "float64 array": nt.Array(nt.float64, 1, "C"),
        "uint64 array": nt.Array(nt.uint64, 1, "C"),
        "float64": nt.float64,
        "4-tuple of float64": nt.UniTuple(nt.float64, 4),
        "6-tuple of float64": nt.UniTuple(nt.float64, 6),
    }[ARGUMENTS[arg]]


#: The kernel signature of each kind, declared once (docs/architecture.md, "Kernel signatures").
KERNEL_SIGNATURES = {
    "controller": KernelSignature("controller", "ctrl", ("p", "s", "t", "y", "r", "T", "limit"), ("tau1", "tau2", "b12", "b21"),
                                  "kneelab.controllers.base:Controller", "kneelab.Controller"),
    "reference": KernelSignature("reference", "ref", ("p", "t"), ("q1_d", "q2_d", "qd1_d", "qd2_d", "qdd1_d", "qdd2_d"),
                                 "kneelab.references:Reference", "kneelab.references.Reference"),
    "disturbance": KernelSignature("disturbance", "dist", ("p", "t", "x"), ("F1", "F2"),
                                   "kneelab.disturbances:Disturbance", "kneelab.disturbances.Disturbance"),
    "sensors": KernelSignature("sensors", "sense", ("p", "s", "rng", "t", "x", "T"), ("q1", "q2", "qd1", "qd2"),
                               "kneelab.sensors:Sensors", "kneelab.Sensors"),
}

DATACLASS_FIX = "@dataclass(frozen=True, eq=False)"


def kind_base(kind) -> tuple[str, str] | None:
    """(the base class of ``kind`` as ``"module:Class"``, how a user names it), for a kind with a
    kernel (:data:`KERNEL_SIGNATURES`) or without one (:data:`PYTHON_KINDS`); None for no kind."""
    sig = KERNEL_SIGNATURES.get(kind)
    if sig is not None:
        return sig.base, sig.base_public
    return PYTHON_KINDS.get(kind)


def _base_class(path: str):
    mod, _, attr = path.partition(":")
    return getattr(importlib.import_module(mod), attr)


def check_class(cls, kind: str | None = None) -> None:
    """The contract a component class meets, checked without running anything: a subclass of its
    kind's base, itself decorated with ``@dataclass(frozen=True, eq=False)``, every field made with
    :func:`param` (else it is silently not a TOML key), and, if it has one, a kernel that
    :func:`check_kernel` accepts. Raises :class:`ConfigError`: one sentence naming the class and the fix.
    :func:`register` runs it; so does :func:`kneelab.check_component`."""
    kind = kind or getattr(cls, "kind", None)
    sig = KERNEL_SIGNATURES.get(kind)
    base = kind_base(kind)
    name = class_label(cls)
    if not isinstance(cls, type) or not issubclass(cls, Component):
        public = base[1] if base else "kneelab.schema.Component"
        raise ConfigError(f"{name} is not a kneelab component class; write a class deriving from {public}, "
                          f"decorated with {DATACLASS_FIX}")
    if base is not None and not issubclass(cls, _base_class(base[0])):
        raise ConfigError(f"{name} is registered as a {kind} but does not derive from {base[1]}; "
                          f"write class {name}({base[1]})")
    if "__dataclass_fields__" not in cls.__dict__:
        raise ConfigError(f"{name} is not a dataclass: decorate it with {DATACLASS_FIX}, below @kneelab.register(...)")
    flags = cls.__dict__.get("__dataclass_params__")
    if flags is not None and not flags.frozen:
        raise ConfigError(f"{name} is not frozen: decorate it with {DATACLASS_FIX} (a component is immutable, "
                          "so that runs and workers can share it)")
    if flags is not None and flags.eq:
        raise ConfigError(f"{name} is a dataclass with eq=True, whose == fails on numpy array fields ('truth value "
                          f"is ambiguous'): decorate it with {DATACLASS_FIX} (kneelab's __eq__ compares arrays)")
    plain = set(getattr(cls, "plain_fields", ()))
    for f in dataclasses.fields(cls):
        if "spec" in f.metadata or not f.init or f.name.startswith("_") or f.name in plain:
            continue
        raise ConfigError(f"{name}.{f.name} is a plain dataclass field, so it would not be a TOML key: make it with "
                          f"kneelab.schema.param(default, Spec, doc), e.g. {f.name}: float = param(1.0, Real(unit=\"...\"), \"what it is\")")
    kernel = getattr(cls, "kernel", None)
    if kernel is not None and sig is not None:
        check_kernel(cls, kernel, sig.kind)


def check_kernel(cls, kernel, kind: str | None = None) -> None:
    """``kernel`` is a numba ``@njit`` function taking the arguments of ``kind``'s kernel
    (:data:`KERNEL_SIGNATURES`), or a :class:`ConfigError` naming ``cls`` and the fix. Runs when a
    component class registers and when its ``kernel`` is assigned; compiling it for the kind's types
    is :func:`kneelab.check_component`'s (and the engine's)."""
    sig = KERNEL_SIGNATURES[kind or cls.kind]
    name = class_label(cls)
    if not _is_dispatcher(kernel):
        raise ConfigError(f"{name}.kernel = {brief(kernel, 60)} is not a numba @njit function; decorate it with @numba.njit "
                          f"(a {sig.kind} kernel is {sig.text()})")
    py = getattr(kernel, "py_func", kernel)
    try:
        inspect.signature(py).bind(*sig.params)
    except TypeError:
        try:
            shown = f"{py.__name__}{inspect.signature(py)}"
        except (TypeError, ValueError):  # pragma: no cover  (a py_func without a signature)
            shown = py.__name__
        raise ConfigError(f"{name}.kernel {shown} does not take the {len(sig.params)} arguments of a {sig.kind} kernel; "
                          f"write it as {sig.text()}") from None


def _is_dispatcher(kernel) -> bool:
    """An ``@njit`` function (under ``NUMBA_DISABLE_JIT=1``, where ``@njit`` returns the function
    itself, a plain function: every engine then runs as Python)."""
    from numba.core import config as numba_config

    if numba_config.DISABLE_JIT:
        return inspect.isfunction(kernel) or hasattr(kernel, "py_func")
    try:
        from numba.core.registry import CPUDispatcher
    except ImportError:  # pragma: no cover  (another numba layout)
        return hasattr(kernel, "py_func") and hasattr(kernel, "signatures")
    return isinstance(kernel, CPUDispatcher)


def kernel_of(cls):
    """The kernel of a component class, or a :class:`ConfigError` naming the class and the fix."""
    k = getattr(cls, "kernel", None)
    if k is None:
        name = class_label(cls)
        raise ConfigError(f"the {cls.kind} {name} has no kernel; set {name}.kernel = <@njit function> after the class "
                          "(docs/architecture.md, Adding a controller)")
    return k


def call_kernel(obj, *args):
    """``kernel(*args)`` of ``obj``'s class from Python, checked: no kernel, a kernel numba cannot
    type for these arguments, or one that returns the wrong number of values is a
    :class:`ConfigError` naming the class and the fix."""
    cls = type(obj)
    k = kernel_of(cls)
    try:
        out = k(*args)
    except Exception as exc:
        err = typing_error(cls, exc)
        if err is None:
            raise
        raise err from None
    sig = KERNEL_SIGNATURES.get(cls.kind)
    if sig is not None and (not isinstance(out, tuple) or len(out) != len(sig.returns)):
        got = f"{len(out)} values" if isinstance(out, tuple) else brief(out, 40)
        raise ConfigError(f"the kernel of {class_label(cls)} returned {got}; a {sig.kind} kernel returns the tuple "
                          f"({', '.join(sig.returns)}) of {len(sig.returns)} floats")
    return out


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def numba_first_line(exc) -> str:
    """The line of a numba error that says what is wrong (after its 'Failed in ... pipeline'
    header), with the kernel's file and line when numba gives them."""
    lines = [_ANSI.sub("", ln).strip() for ln in str(exc).splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("Failed in ") and not ln.startswith("During:")]
    what = lines[0] if lines else type(exc).__name__
    where = next((ln for ln in lines if ln.startswith('File "')), None)
    m = re.match(r'File "([^"]+)", line (\d+)', where or "")
    return f"{what} ({m.group(1)}, line {m.group(2)})" if m else what


def typing_error(cls, exc):
    """A numba TypingError raised while compiling ``cls``'s kernel as a one-sentence
    :class:`ConfigError`; ``None`` for any other exception."""
    try:
        from numba.core.errors import TypingError
    except ImportError:  # pragma: no cover
        return None
    if not isinstance(exc, TypingError):
        return None
    sig = KERNEL_SIGNATURES.get(getattr(cls, "kind", None))
    args = sig.types_text() if sig else "its arguments"
    return ConfigError(f"the kernel of {class_label(cls)} does not compile for {args}: {numba_first_line(exc)}; "
                       f"fix the kernel so that numba can type it (docs/architecture.md, Kernel signatures)")


def register(kind: str, name: str):
    """Class decorator: register a component class under ``kind`` (controller, reference,
    disturbance, sensors; or fault, a kind without a kernel: :data:`PYTHON_KINDS`) and TOML
    ``type = name``. Registering a name twice replaces the entry (so a
    user can re-run a script); a name of a built-in cannot be taken by a different class.

    The class's contract is checked first (:func:`check_class`): a :class:`ConfigError` names the
    class and the fix."""
    if kind not in REGISTRY:
        raise ConfigError(f"kind {kind!r} is unknown; use one of {', '.join(REGISTRY)}")

    def deco(cls):
        old = REGISTRY[kind].get(name)
        if old is not None and old.__module__.startswith("kneelab.") and old.__qualname__ != cls.__qualname__:
            raise ConfigError(f"{kind} type {name!r} is a built-in; register your component under another name")
        check_class(cls, kind)
        positional = _call_info(cls)[1]
        keys = tuple(getattr(cls, "positional_keys", ()))
        if keys != positional[: len(keys)]:
            raise ConfigError(f"{cls.__name__}.positional_keys = {keys!r} must be its leading fields in order, {positional[:len(keys)]!r}")
        cls.kind = kind
        cls.type_name = name
        REGISTRY[kind][name] = cls
        return cls

    return deco


# -- plugins: a class path or an installed package's entry point --------------------------------

#: The entry-point group of installed packages' components: each entry point's name is a TOML type
#: name, its value ``"package.module:Class"`` (a registered class, or a component class that is
#: registered under that name when it is first loaded).
ENTRY_POINT_GROUP = "kneelab.components"

_PATH = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*$")


def _entry_points() -> dict:
    """The installed entry points of :data:`ENTRY_POINT_GROUP`, by name (read afresh: cheap, and
    only on a name that is not registered)."""
    from importlib.metadata import entry_points

    out = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        out.setdefault(ep.name, ep)
    return out


def _first_line(exc, limit: int = 120) -> str:
    """The first line of an exception's message, cut to ``limit`` characters (and '…')."""
    lines = str(exc).strip().splitlines()
    s = lines[0] if lines else ""
    return s if len(s) <= limit else s[:limit] + "…"


def _import_path(path: str, where: str):
    """The object that ``"package.module:Attr"`` names, or a one-line :class:`ConfigError`."""
    if not _PATH.match(path):
        raise ConfigError(f"{where} = {brief(path)} is not a class path; write 'package.module:Class'")
    mod_name, _, attr = path.partition(":")
    try:
        module = importlib.import_module(mod_name)
    except ModuleNotFoundError as exc:
        missing = exc.name or mod_name
        if mod_name == missing or mod_name.startswith(missing + "."):
            raise ConfigError(f"{where} = {path!r}: module {mod_name!r} is not found; install the package that provides it "
                              "or add its folder to PYTHONPATH") from None
        raise ConfigError(f"{where} = {path!r}: importing module {mod_name!r} failed, it needs the module {missing!r}; "
                          "install it") from exc
    except Exception as exc:  # the user's module fails on import: say so in one line
        raise ConfigError(f"{where} = {path!r}: importing module {mod_name!r} failed with {type(exc).__name__}: "
                          f"{_first_line(exc)}; fix that module") from exc
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            names = [n for n in dir(obj) if not n.startswith("_")]
            raise ConfigError(f"{where} = {path!r}: module {mod_name!r} has no attribute {attr!r}{closest(part, names)}; "
                              "name a class defined in it")
        obj = getattr(obj, part)
    return obj


def _accept(kind: str, obj, where: str, what: str, name: str):
    """``obj`` (loaded from ``what``: a class path or an entry point) as a component class of
    ``kind``: a registered class of that kind, or a component class of that kind, which is then
    registered under ``name``. Else a one-line :class:`ConfigError`."""
    public = kind_base(kind)[1]
    if not isinstance(obj, type) or not issubclass(obj, Component):
        got = f"the class {obj.__name__}" if isinstance(obj, type) else brief(obj, 40)
        raise ConfigError(f"{where} = {what}: {got} is not a kneelab component; name a class deriving from "
                          f"{public}, decorated with {DATACLASS_FIX}")
    own = obj.kind if obj.kind in REGISTRY else None
    if own != kind:
        fix = f"name a {kind} class (deriving from {public})"
        if own in REGISTRY:
            fix = f"use it as a {own} ({'[[' + own + ']]' if own in ('disturbance', 'fault') else '[' + own + ']'}) or {fix}"
        raise ConfigError(f"{where} = {what}: {obj.__name__} is a {own or 'component of no kind'}, not a {kind}; {fix}")
    if REGISTRY[kind].get(obj.type_name) is not obj:
        register(kind, name)(obj)  # its contract is checked here
        type.__setattr__(obj, "_kneelab_loaded_as", name)  # so that a pickle rebuilds it in a fresh process
    if obj.__module__.startswith("kneelab."):
        return obj  # a built-in named by its path: nothing to remember
    if ":" not in name and name not in REGISTRY[kind]:
        REGISTRY[kind][name] = obj  # an entry point naming a class its module registers under another name
    type.__setattr__(obj, "_kneelab_written_as", name)  # to_table writes a user's class as the file named it
    return obj


def _from_entry_point(kind: str, name: str, ep, where: str):
    what = f"{name!r} (entry point {ep.value!r} of {ep.dist.name if getattr(ep, 'dist', None) else 'a package'})"
    try:
        obj = ep.load()
    except Exception as exc:  # a broken plugin: one line naming it
        raise ConfigError(f"{where} = {what} does not load: {type(exc).__name__}: "
                          f"{_first_line(exc)}; fix or reinstall that package") from exc
    return _accept(kind, obj, where, what, name)


def _installed(kind: str) -> list[str]:
    """The entry-point names of ``kind`` not registered yet (each loaded; one that fails is left out)."""
    out = []
    for name, ep in _entry_points().items():
        if name in REGISTRY[kind]:
            continue
        try:
            obj = ep.load()
        except Exception:  # listed only: the one asked for reports its failure
            continue
        if isinstance(obj, type) and issubclass(obj, Component) and obj.kind == kind:
            out.append(name)
    return out


def component_class(kind: str, t, where: str | None = None):
    """The component class of ``kind`` that a file's ``type = t`` names: a registered name; else an
    installed package's entry point of that name (group :data:`ENTRY_POINT_GROUP`, loaded now);
    or a class path ``"package.module:Class"`` (imported now). A class that is not registered yet
    is registered under the name the file used (its contract is checked then). Anything else is a
    one-line :class:`ConfigError` naming ``where`` (default ``"<kind>.type"``) and the fix."""
    where = where or f"{kind}.type"
    registry = REGISTRY[kind]
    if isinstance(t, str):
        cls = registry.get(t)
        if cls is not None:
            return cls
        if ":" in t:
            return _accept(kind, _import_path(t, where), where, repr(t), t)
        ep = _entry_points().get(t)
        if ep is not None:
            return _from_entry_point(kind, t, ep, where)
    installed = _installed(kind)  # loading these may register more (a module that registers its classes)
    names = [*registry, *(n for n in installed if n not in registry)]
    raise ConfigError(f"{where} = {brief(t)} is unknown; use one of {', '.join(map(repr, names))}"
                      f"{closest(t, names)}, or a class path 'package.module:Class'")


def _rebuild(kind: str, name: str, state: dict):
    """Unpickle a component whose class kneelab registered when a file named it (a class path or
    an entry point): load and register that class in this process too, then restore the object."""
    cls = component_class(kind, name, f"unpickling a {kind}: type")
    obj = object.__new__(cls)
    obj.__dict__.update(state)
    return obj


def types(kind: str) -> list[str]:
    return list(REGISTRY[kind])


def _check_table(table, where: str):
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}] must be a table (key = value lines under [{where}]), got {kind_of(table)}")


def from_table(kind: str, table, where: str | None = None, default_type: str | None = None, extra: dict | None = None):
    """Build a component from its TOML table (``type`` + its fields); ``type`` is a registered
    name, an installed entry point's name or ``"package.module:Class"`` (:func:`component_class`)."""
    where = where or kind
    _check_table(table, where)
    registry = REGISTRY[kind]
    t = table.get("type", default_type)
    if t is None:
        raise ConfigError(f"[{where}] needs a type; use one of {', '.join(map(repr, registry))}")
    cls = component_class(kind, t, f"{where}.type")
    allowed = {f.name for f in spec_fields(cls)}
    for key in table:
        if key != "type" and key not in allowed:
            raise ConfigError(f"unknown key {where}.{printable_key(key)} for type {t!r}; allowed keys: {', '.join(sorted(allowed | {'type'}))}")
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
    """The TOML table of a component: ``type`` and every field, defaults made explicit. A class
    loaded from a file by a class path or an entry point's name is written with that name."""
    return {"type": type(obj).__dict__.get("_kneelab_written_as", obj.type_name), **fields_table(obj)}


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


def keys_markdown(cls) -> str:
    """The keys of a component class (or of any class built from :func:`param` fields) as a
    Markdown table: key, default, what it takes, meaning."""
    rows = ["| key | default | takes | meaning |", "|---|---|---|---|"]
    for key, default, takes, doc in field_docs(cls):
        rows.append(f"| `{key}` | {_fmt_default(default)} | {takes} | {doc} |")
    return "\n".join(rows)

"""Small helpers that turn user input into validated floats with one-line errors."""

from __future__ import annotations

import math
import numbers

import numpy as np

from .errors import ConfigError
from .schema import Real
from .text import brief, is_number


def scalar(value, name: str, *, positive: bool = False, nonnegative: bool = False, high: float | None = None) -> float:
    """A finite float (numpy scalars accepted, booleans and strings refused); the error names ``name``."""
    return Real(positive=positive, nonnegative=nonnegative, high=high).check(value, name)


def time(t, name: str = "t") -> float:
    """A time [s]: a finite real number (a Python or numpy scalar, or a 0-d array; not a bool)."""
    if isinstance(t, np.ndarray) and t.ndim == 0 and t.dtype.kind in "iuf":
        t = t[()]
    if isinstance(t, (complex, np.complexfloating)):
        raise ConfigError(f"{name} = {brief(t)} is complex; give the time in s as a real number")
    if not is_number(t):
        raise ConfigError(f"{name} = {brief(t)} is not a number; give the time in s as one finite real number")
    try:
        f = float(t)
    except OverflowError:
        raise ConfigError(f"{name} = {brief(t)} is too large for a float; give a finite time in s") from None
    if not math.isfinite(f):
        raise ConfigError(f"{name} = {f} is not finite; give a finite time in s")
    return f


def vector(value, name: str, n: int = 2, names: str = "link 1, link 2", unit: str = "") -> np.ndarray:
    """A (n,) finite float64 array from a list, tuple or real numeric array; booleans, complex
    numbers, strings and nested lists are refused with a one-line error naming ``name``."""
    what = f"{n} numbers [{names}]" + (f" in {unit}" if unit else "")
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            if isinstance(v, np.ndarray) and v.ndim == 0 and v.dtype.kind in "iuf":
                continue
            if not is_number(v):
                kind = ("a boolean" if isinstance(v, (bool, np.bool_)) else "complex" if isinstance(v, numbers.Complex)
                        else "not a number")
                raise ConfigError(f"{name}[{i}] = {brief(v, 40)} is {kind}; give {what}")
        try:
            arr = np.array([float(v) for v in value], dtype=float)
        except OverflowError:
            raise ConfigError(f"{name} = {brief(value)} has a value too large for a float; give {what}") from None
    elif isinstance(value, np.ndarray) or is_number(value) or (hasattr(value, "__array__") and not isinstance(value, (str, bytes))):
        a = np.asarray(value)
        if a.dtype.kind == "O" and a.ndim == 1:
            return vector(a.tolist(), name, n, names, unit)
        if a.dtype.kind == "b":
            raise ConfigError(f"{name} = {brief(value)} is boolean; {name} must be {what}")
        if a.dtype.kind == "c":
            raise ConfigError(f"{name} = {brief(value)} is complex; {name} must be {what}")
        if a.dtype.kind not in "iuf":
            raise ConfigError(f"{name} = {brief(value)} is not numeric (dtype {a.dtype}); {name} must be {what}")
        arr = a.astype(float)
    else:
        raise ConfigError(f"{name} = {brief(value)} must be {what}")
    if arr.shape != (n,):
        raise ConfigError(f"{name} has shape {arr.shape}; it must be {what}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} = {brief(arr.tolist())} must be finite; give {what}")
    return arr

"""Small helpers that turn user input into validated float arrays with one-line errors."""

from __future__ import annotations

import math

import numpy as np

from .errors import ConfigError


def vec2(value, name: str, *, positive: bool = False, nonnegative: bool = False) -> np.ndarray:
    """A per-joint pair: a scalar is broadcast to both joints, a list must have 2 numbers."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value, value]
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {value!r} is not a number or a list of 2 numbers") from None
    if arr.shape != (2,):
        raise ConfigError(f"{name} = {value!r} must be a number or a list of 2 numbers (one per joint)")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} = {value!r} must be finite")
    if positive and np.any(arr <= 0):
        raise ConfigError(f"{name} = {value!r} must be positive")
    if nonnegative and np.any(arr < 0):
        raise ConfigError(f"{name} = {value!r} must not be negative")
    arr.setflags(write=False)
    return arr


def scalar(value, name: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name} = {value!r} is not a number")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{name} = {value} must be finite")
    if positive and value <= 0:
        raise ConfigError(f"{name} = {value} must be positive")
    if nonnegative and value < 0:
        raise ConfigError(f"{name} = {value} must not be negative")
    return value


def choice(value, name: str, allowed) -> str:
    if value not in allowed:
        raise ConfigError(f"{name} = {value!r} is not allowed; use one of {', '.join(map(repr, allowed))}")
    return value

"""Small helpers that turn user input into validated floats with one-line errors."""

from __future__ import annotations

from .schema import Real


def scalar(value, name: str, *, positive: bool = False, nonnegative: bool = False, high: float | None = None) -> float:
    """A finite float (numpy scalars accepted, booleans and strings refused); the error names ``name``."""
    return Real(positive=positive, nonnegative=nonnegative, high=high).check(value, name)

"""How an error message shows what it names, in one place (a leaf: numpy only): a value cut to
one line (:func:`brief`), a key with its control characters escaped (:func:`printable_key`), the
TOML kind of a value (:func:`kind_of`), a class (:func:`class_label`), and the test for a real
number that is not a bool (:func:`is_number`)."""

from __future__ import annotations

import numbers

import numpy as np

SHOW_CHARS = 80  #: a value echoed in an error message is cut to this many characters (and '…')


def brief(v, limit: int = SHOW_CHARS) -> str:
    """``repr(v)`` on one line, cut to ``limit`` characters plus '…' (an error names a huge value without flooding)."""
    if isinstance(v, np.ndarray) and v.size > 8:
        return f"array of shape {v.shape}"
    try:
        s = repr(v)
    except Exception:  # a user's object whose repr fails still gets a message
        s = f"<{type(v).__name__}>"
    s = s.replace("\n", "\\n").replace("\r", "\\r")
    return s if len(s) <= limit else s[:limit] + "…"


def printable_key(key) -> str:
    """A key as it may be echoed on one terminal line (control characters escaped)."""
    s = str(key)
    if s.isprintable() and s.strip() == s and s:
        return s
    return repr(s)


def kind_of(v) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "a list"
    return type(v).__name__


def class_label(cls) -> str:
    return getattr(cls, "__name__", None) or brief(cls, 40)


def is_number(v) -> bool:
    return isinstance(v, (numbers.Real, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def numbers_brief(x) -> str:
    """A number or an array of numbers as ``%g`` text ("array of shape ..." above 8 values)."""
    x = np.asarray(x)
    if x.ndim == 0:
        return f"{float(x):g}"
    if x.size > 8:
        return f"array of shape {x.shape}"
    return "[" + ", ".join(f"{v:g}" for v in x.ravel()) + "]"

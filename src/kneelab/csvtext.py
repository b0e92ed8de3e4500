"""The text of ``numpy.savetxt(fh, block, fmt="%.17g", delimiter=",")``, made by a compiled formatter.

``%.17g`` prints a float64 correctly rounded to 17 significant digits (round half to even on the
exact binary value), trailing zeros dropped; a reader gets the same bits back. Python's ``%``
formats each number with bignum arithmetic (about 1 us a number here); :func:`format_block` does it
in numba with exact integer arithmetic: for ``x = m 2^e`` (``m`` the 53-bit significand) and the
scale ``s = 16 - floor(log10 |x|)``, the 17 digits are ``m 5^s 2^(e + s)`` rounded to an integer,
with ``m 5^s`` held exactly in three 64-bit limbs (``5^s < 2^128`` for ``s <= 55``). That covers
``1e-38 <= |x| < 1e16``, zeros, infinities and NaN; the few numbers outside (a subnormal, a huge
value) are formatted by Python's ``%`` and copied in, so every number is the text ``%.17g`` gives.

Compiling the formatter takes numba about two seconds, once for an installation (numba caches it
beside the package or in ``NUMBA_CACHE_DIR``); Python's ``%`` takes about 0.7 s per million
numbers. :func:`use_compiled` decides for a table of a given size: the compiled formatter when
numba has it already (this process compiled it, or numba's cache holds it) or when the table is
large enough (:data:`COMPILE_ABOVE` numbers) for the compilation to pay; else Python's ``%``, row
by row, which is the text ``numpy.savetxt`` writes by definition. So a first short run on a new
installation (``kneelab simulate`` of the paper's scenario: 170 000 numbers) does not wait for the
compiler, and every later run, or any long one, gets the compiled speed. Either way the bytes are
the same.
"""

from __future__ import annotations

import numpy as np
from numba import njit, typeof

#: the compiled path formats |x| in [LO, HI) (and 0, inf, NaN); Python's "%.17g" the others
LO, HI = 1e-38, 1e16
CHARS = 24  #: the most characters one number takes ("-1.2345678901234567e-308" has 24)
#: from this many numbers in a table on, :func:`use_compiled` compiles the formatter if numba has
#: not: Python's ``%`` would take about as long as the compilation (about 2 s, once)
COMPILE_ABOVE = 2_000_000

_U0, _U1 = np.uint64(0), np.uint64(1)
_M32, _S32 = np.uint64(0xFFFFFFFF), np.uint64(32)
_MANT, _HIDDEN = np.uint64((1 << 52) - 1), np.uint64(1 << 52)
_E16, _E17 = np.uint64(10**16), np.uint64(10**17)
_E8 = np.uint64(10**8)
_P10 = 40
_POW10 = np.array([10.0**k for k in range(-_P10, 20)])  # 10^k at [k + _P10], correctly rounded
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), np.uint8).copy()
_P5HI = np.array([(5**s) >> 64 for s in range(56)], dtype=np.uint64)  # 5^s = hi 2^64 + lo, exactly
_P5LO = np.array([(5**s) & (2**64 - 1) for s in range(56)], dtype=np.uint64)


@njit(cache=True, inline="always")
def _mul64(a, b):
    """The 128-bit product of two uint64: (high, low) words."""
    a0, a1 = a & _M32, a >> _S32
    b0, b1 = b & _M32, b >> _S32
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> _S32) + (p01 & _M32) + (p10 & _M32)
    return p11 + (p01 >> _S32) + (p10 >> _S32) + (mid >> _S32), (p00 & _M32) | (mid << _S32)


@njit(cache=True, inline="always")
def _limb(n0, n1, n2, w):
    """Word ``w`` of the number n2 2^128 + n1 2^64 + n0 (0 above it)."""
    if w == 0:
        return n0
    if w == 1:
        return n1
    if w == 2:
        return n2
    return _U0


@njit(cache=True, inline="always")  # inlined: 15 % of the formatting time
def _scaled(m, e, s):
    """(floor(v), round up) for v = m 2^e 10^s, exactly: ``round up`` is what rounding v to the
    nearest integer (half to even) adds. A v of 2^64 or more gives (2^64 - 1, False)."""
    h0, l0 = _mul64(m, _P5LO[s])
    h1, l1 = _mul64(m, _P5HI[s])
    n0 = l0
    n1 = h0 + l1
    n2 = h1 + (_U1 if n1 < h0 else _U0)  # N = m 5^s = n2 2^128 + n1 2^64 + n0
    sh = e + s  # v = N 2^sh
    if sh >= 0:
        if n1 != _U0 or n2 != _U0 or sh >= 64 or (sh > 0 and (n0 >> np.uint64(64 - sh)) != _U0):
            return np.uint64(0xFFFFFFFFFFFFFFFF), False
        return n0 << np.uint64(sh), False
    r = -sh
    w, b = r >> 6, np.uint64(r & 63)
    lo = _limb(n0, n1, n2, w)
    hi = _limb(n0, n1, n2, w + 1)
    if _limb(n0, n1, n2, w + 2) != _U0 or (b != _U0 and (hi >> b) != _U0) or (b == _U0 and hi != _U0):
        return np.uint64(0xFFFFFFFFFFFFFFFF), False
    q = (lo >> b) | (hi << (np.uint64(64) - b)) if b != _U0 else lo
    # the bit worth one half, and whether any bit below it is set
    r1 = r - 1
    w1, b1 = r1 >> 6, np.uint64(r1 & 63)
    word = _limb(n0, n1, n2, w1)
    half = (word >> b1) & _U1
    sticky = (word & ((_U1 << b1) - _U1)) != _U0
    for k in range(w1):
        if _limb(n0, n1, n2, k) != _U0:
            sticky = True
    return q, half == _U1 and (sticky or (q & _U1) == _U1)


@njit(cache=True, inline="always")
def _digits(x, u, dig):
    """Fill dig[0:17] with the 17 significant digits (ASCII) of the positive float64 whose bits are
    ``u`` (LO <= x < HI); returns the decimal exponent of the first."""
    m = (u & _MANT) | _HIDDEN
    eb = np.int64((u >> np.uint64(52)) & np.uint64(0x7FF)) - 1023  # x in [2^eb, 2^(eb + 1))
    k = (eb * 78913) >> 18  # floor(eb log10 2): the exponent, or one less
    if x >= _POW10[k + 1 + _P10]:  # (rounded powers: the loop below settles the last doubt)
        k += 1
    e = eb - 52
    while True:
        q, up = _scaled(m, e, 16 - k)
        if q < _E16:
            k -= 1
        elif q >= _E17:
            k += 1
        else:
            break
    if up:
        q += _U1
        if q == _E17:
            q, k = _E16, k + 1
    hi = np.uint32(q // _E8)  # 9 digits
    lo = np.uint32(q - np.uint64(hi) * _E8)  # 8 digits
    for i in range(16, 8, -2):
        d = lo % np.uint32(100)
        lo //= np.uint32(100)
        dig[i - 1] = _PAIRS[2 * d]
        dig[i] = _PAIRS[2 * d + 1]
    for i in range(8, 0, -2):
        d = hi % np.uint32(100)
        hi //= np.uint32(100)
        dig[i - 1] = _PAIRS[2 * d]
        dig[i] = _PAIRS[2 * d + 1]
    dig[0] = np.uint8(hi) + 48
    return k


@njit(cache=True, nogil=True)
def _format(a, bits, fb, fb_off, out):
    """Rows of ``a`` (n, c) as "%.17g" text joined by "," and ended by "\\n" into ``out``; the numbers
    outside the compiled range take their text from ``fb`` in order (``fb_off`` their offsets).
    Returns (bytes written, fallback texts used)."""
    n, c = a.shape
    dig = np.empty(17, np.uint8)
    pos = 0
    fi = 0
    for i in range(n):
        for j in range(c):
            if j:
                out[pos] = 44  # ","
                pos += 1
            x = a[i, j]
            u = bits[i, j]
            neg = (u >> np.uint64(63)) != _U0
            ax = abs(x)
            if x != x:  # "nan" whatever its sign bit, as Python prints it
                out[pos], out[pos + 1], out[pos + 2] = 110, 97, 110
                pos += 3
                continue
            if ax > 0.0 and ax != np.inf and not (ax >= LO and ax < HI):
                if fi + 1 >= fb_off.shape[0]:  # more such numbers than _fallbacks found: never read past them
                    return -1, fi
                for k in range(fb_off[fi], fb_off[fi + 1]):  # Python's text, sign included
                    out[pos] = fb[k]
                    pos += 1
                fi += 1
                continue
            if neg:
                out[pos] = 45  # "-"
                pos += 1
            if ax == np.inf:
                out[pos], out[pos + 1], out[pos + 2] = 105, 110, 102
                pos += 3
                continue
            if ax == 0.0:
                out[pos] = 48
                pos += 1
                continue
            X = _digits(ax, u, dig)
            nd = 17
            while dig[nd - 1] == 48:
                nd -= 1
            if -4 <= X < 17:  # fixed notation
                if X >= 0:
                    for k in range(X + 1):
                        out[pos] = dig[k]
                        pos += 1
                    if nd > X + 1:
                        out[pos] = 46  # "."
                        pos += 1
                        for k in range(X + 1, nd):
                            out[pos] = dig[k]
                            pos += 1
                else:
                    out[pos] = 48
                    out[pos + 1] = 46
                    pos += 2
                    for k in range(-X - 1):
                        out[pos] = 48
                        pos += 1
                    for k in range(nd):
                        out[pos] = dig[k]
                        pos += 1
            else:  # exponent notation: at least two exponent digits
                out[pos] = dig[0]
                pos += 1
                if nd > 1:
                    out[pos] = 46
                    pos += 1
                    for k in range(1, nd):
                        out[pos] = dig[k]
                        pos += 1
                out[pos] = 101  # "e"
                out[pos + 1] = 45 if X < 0 else 43
                pos += 2
                ex = -X if X < 0 else X
                if ex >= 100:
                    out[pos] = 48 + ex // 100
                    pos += 1
                out[pos] = 48 + (ex // 10) % 10
                out[pos + 1] = 48 + ex % 10
                pos += 2
        out[pos] = 10  # "\n"
        pos += 1
    return pos, fi


def _fallbacks(block: np.ndarray):
    """The "%.17g" texts (Python's) of the finite non-zero numbers outside [LO, HI), in row order."""
    ax = np.abs(block)
    with np.errstate(invalid="ignore"):
        odd = np.isfinite(block) & (block != 0) & ~((ax >= LO) & (ax < HI))
    if not odd.any():
        return np.zeros(0, np.uint8), np.zeros(1, np.int64)
    texts = [("%.17g" % v).encode("ascii") for v in block[odd].tolist()]
    off = np.zeros(len(texts) + 1, np.int64)
    np.cumsum([len(t) for t in texts], out=off[1:])
    # a copy: frombuffer's array is read-only, a second type (and compilation) for numba
    return np.frombuffer(b"".join(texts), np.uint8).copy(), off


def _signature() -> tuple:
    """The one set of argument types :func:`_format` is called with (all C-contiguous, writable)."""
    f2, i1, u1 = np.empty((1, 1)), np.empty(1, np.int64), np.empty(1, np.uint8)
    return tuple(typeof(x) for x in (f2, f2.view(np.uint64), u1, i1, u1))


def compiled_ready() -> bool:
    """Whether numba has :func:`_format`'s machine code without compiling: this process compiled or
    loaded it, or numba's cache holds it (then it is loaded now, in milliseconds)."""
    overloads = getattr(_format, "overloads", None)
    if overloads is None:  # NUMBA_DISABLE_JIT: a Python function, nothing to compile
        return False
    sig = _signature()
    if sig in overloads:
        return True
    try:  # numba's own look-up (what Dispatcher.compile does first); any trouble reads as "not cached"
        found = _format._cache.load_overload(sig, _format.targetctx) is not None
    except Exception:  # noqa: BLE001 - an unreadable cache costs speed, never text
        return False
    if found:
        _format.compile(sig)  # a cache hit: loads it, never compiles
    return found


def use_compiled(numbers: int) -> bool:
    """Whether a table of ``numbers`` numbers is formatted by the compiled formatter (see the
    module's docstring): yes if numba has it already or ``numbers >= COMPILE_ABOVE``."""
    if getattr(_format, "overloads", None) is None:  # NUMBA_DISABLE_JIT: Python's "%" is the faster Python
        return False
    return numbers >= COMPILE_ABOVE or compiled_ready()


def _python_text(a: np.ndarray, rows: int = 512) -> bytes:
    """The rows of ``a`` as ``numpy.savetxt(fmt="%.17g", delimiter=",")`` makes them: ``%`` on each
    row, ``rows`` rows at a time (the Python floats and strings of a few rows in memory, not a
    whole chunk's)."""
    n, c = a.shape
    if c == 0:
        return b"\n" * n
    row = ",".join(["%.17g"] * c) + "\n"
    return b"".join(["".join([row % tuple(r) for r in a[i:i + rows].tolist()]).encode("ascii")
                     for i in range(0, n, rows)])


def format_block(block, out: np.ndarray | None = None, compiled: bool = True) -> memoryview:
    """The rows of ``block`` (n, c), as ``np.savetxt(fmt="%.17g", delimiter=",")`` writes them, as
    bytes. ``out`` (uint8, at least :func:`buffer_size` of the shape) is reused if given; the result
    is a view of it, valid until it is written again. ``compiled=False``: made by Python's ``%``
    instead of the compiled formatter (the same bytes, in a new buffer; :func:`use_compiled`
    chooses)."""
    a = np.ascontiguousarray(block, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"format_block takes a 2-D array, not {a.ndim}-D")
    if not compiled:
        return memoryview(_python_text(a))
    if not a.flags.writeable:  # one argument type for numba: a read-only array would compile again
        a = a.copy()
    need = buffer_size(*a.shape)
    if out is None or out.dtype != np.uint8 or out.ndim != 1 or out.shape[0] < need or not out.flags.c_contiguous \
            or not out.flags.writeable:
        out = np.empty(need, np.uint8)
    fb, off = _fallbacks(a)
    with np.errstate(over="ignore"):  # run as Python (NUMBA_DISABLE_JIT), uint64 sums wrap by design
        n, used = _format(a, a.view(np.uint64), fb, off, out)
    if n < 0 or used != len(off) - 1:  # the compiled range and _fallbacks disagree: a bug, never text with a hole
        raise RuntimeError(f"csvtext: {used} of {len(off) - 1} fallback numbers used")
    return memoryview(out)[:n]


def buffer_size(rows: int, cols: int) -> int:
    """Bytes enough for ``rows`` rows of ``cols`` numbers (separators and newlines included)."""
    return rows * (cols * (CHARS + 1) + 1)

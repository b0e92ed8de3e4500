"""The engine's random stream: explicit state in, numbers out, no hidden global.

A stream is a ``uint64`` array of :data:`WORDS` words, ``[a, b, c, counter]``: the state of
SFC64, Chris Doty-Humphrey's Small Fast Chaotic generator (PractRand, 2013), the algorithm of
``numpy.random.SFC64``. Every run owns one: the engine seeds it at the run's first step from the
run's integer seed, the sensor kernel draws from it, and nothing else does; a run's noise depends
on its seed alone (not on the thread that runs it, nor on what ran before).

* :func:`seed_stream` fills ``a, b, c`` with the first three outputs of SplitMix64 (Steele, Lea
  and Flood 2014) started at the seed, sets the counter to 1 and discards 12 outputs, as numpy
  does after its own seeding. So ``numpy.random.SFC64`` with ``state`` set to a stream's words
  gives the same 64-bit words (a test checks it).
* :func:`standard_normal` is the ziggurat method of Marsaglia and Tsang (2000) with 256 layers,
  in numpy's layout: one 64-bit word gives the layer (low 8 bits), the sign (next bit) and a 52-bit
  magnitude; the tail beyond r = 3.6541528853610088 is sampled by Marsaglia's method. The tables
  are built here from the layers' defining recurrence, not copied. numpy's
  ``Generator(SFC64).standard_normal`` uses the same method on the same words; its tables were
  rounded differently in the last few bits, so the two agree to about 1e-14 relative (a test
  checks it), not bit for bit. The tables are computed with ``math`` (the platform's libm), once at
  import.

About 2.7 ns per normal in a loop compiled without reference counting (the engine's fast build),
against about 24 ns for numba's ``np.random.standard_normal`` (MT19937, polar method), which the
engine used before; ``benchmarks/bench_engine.py`` measures whole noisy runs.
"""

import math

import numpy as np
from numba import njit

WORDS = 4  #: a stream's length: SFC64's a, b, c and counter

_M1 = 2.0 ** 52  #: the magnitude's scale (52 bits)
ZIG_R = 3.6541528853610088  #: the start of the tail (256 layers)
ZIG_V = 0.0049286732339746519  #: the area of each layer, r f(r) + the tail's integral


def _tables():
    """KI (uint64), WI, FI (float64) of the 256-layer ziggurat of f(x) = exp(-x^2 / 2).

    x_0 = r, and layer i + 1 has the same area V as the base strip: f(x_{i+1}) = f(x_i) + V / x_i.
    In numpy's order (x ascending, so that the base strip, layer 0, is the one that includes the
    tail): WI[i] = x_i / 2^52, FI[i] = f(x_i), KI[i] = x_{i-1} / x_i 2^52 (the fraction of layer i
    inside the layer below, where a point is accepted at once), KI[0] = r f(r) / V 2^52.
    """
    n = 256
    x = np.zeros(n)
    x[0] = ZIG_R
    for i in range(1, n - 1):
        x[i] = math.sqrt(-2.0 * math.log(math.exp(-0.5 * x[i - 1] * x[i - 1]) + ZIG_V / x[i - 1]))
    x = x[::-1].copy()  # x[0] = 0 (the top), x[255] = r
    ki = np.zeros(n, dtype=np.uint64)
    ki[1:] = np.round(x[:-1] / x[1:] * _M1).astype(np.uint64)
    ki[0] = np.uint64(round(ZIG_R * math.exp(-0.5 * ZIG_R * ZIG_R) / ZIG_V * _M1))
    wi = x / _M1
    wi[0] = ZIG_V / math.exp(-0.5 * ZIG_R * ZIG_R) / _M1  # the base strip's width, V / f(r)
    fi = np.array([math.exp(-0.5 * v * v) for v in x])  # the platform's libm, as the engine's sines
    return ki, wi, fi


KI, WI, FI = _tables()

_U11 = np.uint64(11)
_U3 = np.uint64(3)
_U24 = np.uint64(24)
_U40 = np.uint64(40)
_ONE = np.uint64(1)
_U8 = np.uint64(8)
_LOW8 = np.uint64(0xFF)
_MANT = np.uint64(0x000FFFFFFFFFFFFF)
_GOLD = np.uint64(0x9E3779B97F4A7C15)
_SM1 = np.uint64(0xBF58476D1CE4E5B9)
_SM2 = np.uint64(0x94D049BB133111EB)
_U30 = np.uint64(30)
_U27 = np.uint64(27)
_U31 = np.uint64(31)
_INV53 = 1.0 / 9007199254740992.0  # 2^-53


@njit(cache=True, error_model="numpy", inline="always")
def next_u64(st):
    """The next 64-bit word of the stream ``st`` (updated in place)."""
    a = st[0]
    b = st[1]
    c = st[2]
    w = st[3]
    tmp = a + b + w
    st[0] = b ^ (b >> _U11)
    st[1] = c + (c << _U3)
    st[2] = ((c << _U24) | (c >> _U40)) + tmp
    st[3] = w + _ONE
    return tmp


@njit(cache=True, error_model="numpy", inline="always")
def next_double(st):
    """A uniform double in [0, 1): the word's top 53 bits times 2^-53 (numpy's next_double)."""
    return float(next_u64(st) >> _U11) * _INV53


@njit(cache=True, error_model="numpy")
def _splitmix64(z):
    z = z + _GOLD
    y = z
    y = (y ^ (y >> _U30)) * _SM1
    y = (y ^ (y >> _U27)) * _SM2
    return z, y ^ (y >> _U31)


@njit(cache=True, error_model="numpy")
def seed_stream(st, seed):
    """Seed the stream ``st`` (module doc) from the integer ``seed`` (0 <= seed < 2^64)."""
    z = np.uint64(seed)
    z, st[0] = _splitmix64(z)
    z, st[1] = _splitmix64(z)
    z, st[2] = _splitmix64(z)
    st[3] = _ONE
    for _ in range(12):
        next_u64(st)


@njit(cache=True, error_model="numpy")
def _normal_slow(st, idx, rabs, x):
    """The ziggurat's rare branch (about 1.2 % of draws): the tail, or the wedge of layer idx.
    Returns (accepted, value)."""
    if idx == 0:
        while True:
            xx = -math.log1p(-next_double(st)) / ZIG_R
            yy = -math.log1p(-next_double(st))
            if yy + yy > xx * xx:
                v = ZIG_R + xx
                return True, -v if (rabs >> _U8) & _ONE else v
    if (FI[idx - 1] - FI[idx]) * next_double(st) + FI[idx] < math.exp(-0.5 * x * x):
        return True, x
    return False, 0.0


@njit(cache=True, error_model="numpy", inline="always")
def standard_normal(st):
    """One standard normal from the stream ``st`` (module doc)."""
    while True:
        r = next_u64(st)
        idx = np.intp(r & _LOW8)
        r = r >> _U8
        rabs = (r >> _ONE) & _MANT
        # the sign without a branch (it is a coin flip: a branch would be mispredicted half the
        # time); rabs < 2^52, so the signed conversion is exact and the product by +-1 too
        x = float(np.int64(rabs)) * WI[idx] * (1.0 - 2.0 * float(np.int64(r & _ONE)))
        if rabs < KI[idx]:
            return x
        ok, v = _normal_slow(st, idx, rabs, x)
        if ok:
            return v


def stream(seed: int) -> np.ndarray:
    """A new stream seeded from ``seed`` (what the engine does at a run's first step)."""
    seed = int(seed)
    if not 0 <= seed < 2**64:
        raise ValueError(f"seed = {seed} is out of range; give an integer from 0 to 2**64 - 1")
    st = np.zeros(WORDS, dtype=np.uint64)
    seed_stream(st, np.uint64(seed))
    return st

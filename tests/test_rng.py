"""The engine's random stream (kneelab.engine.rng) against references that do not share its code:
numpy's SFC64 and its ziggurat normals, a pure-Python SplitMix64 and the normal distribution."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit
from scipy import stats

from kneelab.engine import rng

M64 = 2**64 - 1


def splitmix64(z):
    """SplitMix64 in Python integers (Steele, Lea and Flood 2014): (next z, output)."""
    z = (z + 0x9E3779B97F4A7C15) & M64
    y = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    y = ((y ^ (y >> 27)) * 0x94D049BB133111EB) & M64
    return z, y ^ (y >> 31)


def sfc64_python(words, n):
    """SFC64 in Python integers: n outputs from [a, b, c, counter]."""
    a, b, c, w = (int(v) for v in words)
    out = []
    for _ in range(n):
        tmp = (a + b + w) & M64
        w = (w + 1) & M64
        a = b ^ (b >> 11)
        b = (c + (c << 3)) & M64
        c = ((((c << 24) | (c >> 40)) & M64) + tmp) & M64
        out.append(tmp)
    return out


def numpy_sfc64(words):
    """numpy's SFC64 bit generator with its state set to a stream's words."""
    bg = np.random.SFC64()
    s = bg.state
    s["state"]["state"] = np.array(words, dtype=np.uint64)
    bg.state = s
    return bg


def _drawer(draw, dtype):
    """A compiled f(st, n): n draws of ``draw`` from the stream st (advanced in place)."""

    @njit
    def f(st, n):
        out = np.empty(n, dtype=dtype)
        for i in range(n):
            out[i] = draw(st)
        return out

    return f


_raw = _drawer(rng.next_u64, np.uint64)
_doubles = _drawer(rng.next_double, np.float64)
_normals = _drawer(rng.standard_normal, np.float64)


def test_splitmix64_known_output():
    # the first output of SplitMix64 from 0, as published with the reference implementation
    assert splitmix64(0)[1] == 0xE220A8397B1DCDAF


@pytest.mark.parametrize("seed", [0, 1, 7, 2**32 - 1, 2**63 + 12345])
def test_seeding_is_splitmix64_then_twelve_discarded(seed):
    z = seed
    words = []
    for _ in range(3):
        z, o = splitmix64(z)
        words.append(o)
    words.append(1)
    # twelve outputs discarded: the state after them is the stream's
    a, b, c, w = words
    for _ in range(12):
        tmp = (a + b + w) & M64
        w += 1
        a, b, c = b ^ (b >> 11), (c + (c << 3)) & M64, ((((c << 24) | (c >> 40)) & M64) + tmp) & M64
    assert rng.stream(seed).tolist() == [a, b, c, w]


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**64 - 1))
def test_raw_words_are_numpys_sfc64(seed):
    s = rng.stream(seed)
    want = numpy_sfc64(s).random_raw(2000)
    got = _raw(s.copy(), 2000)
    assert got.tobytes() == want.tobytes()
    assert sfc64_python(s, 50) == [int(v) for v in want[:50]]


def test_doubles_are_numpys():
    s = rng.stream(3)
    want = np.random.Generator(numpy_sfc64(s)).random(5000)
    assert _doubles(s.copy(), 5000).tobytes() == want.tobytes()


@pytest.mark.parametrize("seed", [0, 11, 2024])
def test_normals_follow_numpys_ziggurat(seed):
    """numpy's Generator(SFC64).standard_normal runs the same method on the same words: every value
    agrees to round-off of the tables (a flipped sign, a wrong layer, a shifted bit or a changed
    accept/reject decision would be far off), and both used the same number of words."""
    s = rng.stream(seed)
    n = 300_000
    bg = numpy_sfc64(s)
    want = np.random.Generator(bg).standard_normal(n)
    mine = s.copy()
    got = _normals(mine, n)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=0)
    assert mine.tolist() == bg.state["state"]["state"].tolist()
    tail = np.abs(want) > rng.ZIG_R
    assert tail.sum() > 10  # the tail branch ran, and agreed too


def test_normals_are_standard_normal():
    z = _normals(rng.stream(99), 400_000)
    assert abs(z.mean()) < 5 * 1 / np.sqrt(z.size)
    assert abs(z.std() - 1.0) < 5 * np.sqrt(0.5 / z.size)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    # the tail beyond the ziggurat's r: expected 2 (1 - Phi(r)) n
    p_tail = 2 * stats.norm.sf(rng.ZIG_R)
    k = int(np.sum(np.abs(z) > rng.ZIG_R))
    assert stats.binomtest(k, z.size, p_tail).pvalue > 1e-3


def test_tables_define_equal_area_layers():
    """Each layer i >= 1 has area x_i (f(x_{i-1}) - f(x_i)) = V, the base strip V too."""
    x = rng.WI * 2.0**52
    f = rng.FI
    areas = x[1:] * (f[:-1] - f[1:])
    # layer i spans [f(x_i), f(x_{i-1})] in height and x_i in width (x ascending from the top)
    np.testing.assert_allclose(areas, rng.ZIG_V, rtol=1e-9)
    assert x[255] == rng.ZIG_R
    np.testing.assert_allclose(x[0] * np.exp(-0.5 * rng.ZIG_R**2), rng.ZIG_V, rtol=1e-15)


def test_same_seed_same_bits_other_seed_other_words():
    a, b = _normals(rng.stream(5), 1000), _normals(rng.stream(5), 1000)
    assert a.tobytes() == b.tobytes()
    assert not np.array_equal(a, _normals(rng.stream(6), 1000))


def test_every_monte_carlo_set_takes_its_run_seeds_from_the_one_child_sequence(tmp_path):
    """simulate_batch's default seeds, kneelab compare's and kneelab tune's training and held-out
    seeds are the words of SeedSequence(scenario.seed) (kneelab.seeds.child_seeds), and the first
    words do not depend on how many are drawn."""
    import kneelab
    from kneelab import seeds
    from kneelab.compare import plan
    from kneelab.tuning.problem import _draws

    ref = np.random.SeedSequence(7).generate_state(6, np.uint32).astype(np.int64)
    np.testing.assert_array_equal(seeds.child_seeds(7, 6), ref)
    np.testing.assert_array_equal(seeds.child_seeds(7, 2, offset=4), ref[4:])
    np.testing.assert_array_equal(seeds.child_seeds(7, 3), ref[:3])
    assert seeds.seed32(7) == int(ref[0])
    sc = kneelab.scenarios.paper("bc").replace(sensors=kneelab.Sensors(position_noise=1e-4), seed=7, duration=0.05)
    b = kneelab.simulate_batch(sc, params={"gains": np.full((3, 4), 9.0)})
    np.testing.assert_array_equal(b.seeds, ref[:3])
    jobs, _meta = plan([("s", kneelab.Experiment(sc))], 4, [("bc", sc.controller)], None)
    np.testing.assert_array_equal(jobs[0].seeds, ref[:4])
    np.testing.assert_array_equal(_draws(kneelab.Experiment(sc), 2, 3)[1], ref[3:5])

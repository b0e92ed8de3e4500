"""simulate_batch's input checks (one-line ConfigErrors naming the argument, the bad value and the
fix), any number of disturbance terms, the sensors' per-run constants, and the memory estimate."""

import math
import tracemalloc

import numpy as np
import pytest
from numba import njit

import kneelab
from kneelab import ConfigError
from kneelab.disturbances import Constant


@pytest.fixture(scope="module")
def sc():
    return kneelab.scenarios.paper("bc").replace(duration=0.02)


BAD = [
    (dict(params="x"), r"params = 'x' is not a dict"),
    (dict(params=["gains"]), r"params = \['gains'\] is not a dict"),
    (dict(params={"gains": [[9, 9, 9, 9], [9, 9]]}), r"params\['gains'\] = .* is ragged"),
    (dict(params={"nope": [1.0]}), r"params\['nope'\].*no key 'nope'.*gains"),
    (dict(params={"gains": "abc"}), r"params\['gains'\] = 'abc' is not an array of numbers"),
    (dict(params={"gains": ["a", "b"]}), r"params\['gains'\] = .* is not an array of numbers"),
    (dict(params={"gains": [True, False]}), r"params\['gains'\] = .* booleans"),
    (dict(params={"gains": 9.0}), r"params\['gains'\] = 9.0 is a single number"),
    (dict(params={"gains": np.ones((3, 2))}), r"params\['gains'\] has shape \(3, 2\); give an array of shape \(3, 4\)"),
    (dict(params={"gains": -np.ones(2)}), r"params\['gains'\].*> 0"),
    (dict(seeds=[2**63]), r"seeds\[0\] = 9223372036854775808 is out of range"),
    (dict(seeds=np.array([2**63], dtype=np.uint64)), r"seeds\[0\] = 9223372036854775808 is out of range"),
    (dict(seeds=[2**64]), r"seeds\[0\] = 18446744073709551616 is out of range"),
    (dict(seeds=[0, 1, -1]), r"seeds\[2\] = -1 is out of range"),
    (dict(seeds=np.array([3, -4])), r"seeds\[1\] = -4 is out of range"),
    (dict(seeds=[True, False]), r"seeds\[0\] = True is a boolean"),
    (dict(seeds=[1, True]), r"seeds\[1\] = True is a boolean"),
    (dict(seeds=np.array([True])), r"booleans"),
    (dict(seeds=[1.5]), r"seeds\[0\] = 1.5 is not a whole number"),
    (dict(seeds=[1, 2.5]), r"seeds\[1\] = 2.5 is not a whole number"),
    (dict(seeds=np.array([1.0])), r"float64 values\) are not whole numbers"),
    (dict(seeds=["1"]), r"seeds\[0\] = '1' is not a whole number"),
    (dict(seeds="abc"), r"seeds = 'abc' is not a 1-D list"),
    (dict(seeds=5), r"seeds = 5 is not a 1-D list"),
    (dict(seeds=[[1, 2]]), r"seeds = \[\[1, 2\]\] is not a 1-D list"),
    (dict(seeds=[]), r"zero runs"),
    (dict(seeds=[0, 1], params={"gains": np.full((3, 4), 9.0)}), r"params\['gains'\] 3, seeds 2.*same first dimension"),
    (dict(plant="m2"), r"plant = 'm2' is not a dict"),
    (dict(plant={"mass": [1.0]}), r"plant\['mass'\].*no parameter 'mass'; use one of m1, m2"),
    (dict(plant={"m2": [1e300]}), r"plant\['m2'\]\[0\] = 1e\+300 is not a physical value.*mass"),
    (dict(plant={"m2": [2.0, np.nan]}), r"plant\['m2'\]\[1\] = nan"),
    (dict(plant={"m2": [-1.0]}), r"plant\['m2'\]\[0\] = -1.0"),
    (dict(plant={"L1": [20.0]}), r"plant\['L1'\]\[0\] = 20.0 .*at most 10"),
    (dict(plant={"g": [-9.81]}), r"plant\['g'\]\[0\] = -9.81"),
    (dict(plant={"m2": [[1, 2], [3]]}), r"plant\['m2'\] = .* is ragged"),
    (dict(plant={"r2": [0.5]}), r"r2 exceeds L2 in run 0"),
    (dict(), r"nothing says how many runs"),
]


@pytest.mark.parametrize("kw,match", BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_input_is_one_line_config_error_naming_the_argument(sc, kw, match):
    with pytest.raises(ConfigError, match=match) as e:
        kneelab.simulate_batch(sc, **kw)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("simulate_batch: ") and len(msg) < 320


def test_a_huge_bad_value_is_cut_short(sc):
    with pytest.raises(ConfigError) as e:
        kneelab.simulate_batch(sc, params={"gains": "x" * 10_000})
    assert len(str(e.value)) < 250


def test_good_edge_values_are_taken(sc):
    b = kneelab.simulate_batch(sc, seeds=[2**63 - 1, 0, np.int32(5)])
    assert b.seeds.tolist() == [2**63 - 1, 0, 5] and b.success.all()
    b = kneelab.simulate_batch(sc, seeds=np.array([2**63 - 1], dtype=np.uint64))
    assert b.seeds.tolist() == [2**63 - 1]
    b = kneelab.simulate_batch(sc, plant={"m2": [2.0, 1e4], "g": [0.0, 9.81]})
    assert len(b) == 2


def test_a_batch_seed_gives_the_run_of_that_scenario_seed():
    sc = kneelab.scenarios.paper("bc").replace(duration=0.3, sensors=kneelab.Sensors(position_noise=1e-3,
                                                                                     velocity="differentiated"))
    b = kneelab.simulate_batch(sc, seeds=[2**63 - 1, 12])
    for i, s in enumerate((2**63 - 1, 12)):
        r = kneelab.simulate(sc.replace(seed=s))
        assert b.rms_error[i].tobytes() == r.stats["rms_error"].tobytes()


@pytest.mark.parametrize("n", [26, pytest.param(30, marks=pytest.mark.slow)])  # each n compiles its own engine
def test_any_number_of_disturbance_terms(n):
    """26 or more [[disturbance]] tables once made the generated loop call an inlined helper with
    more than 30 arguments, which CPython passes as *args and numba cannot inline."""
    loads = tuple(Constant((0.01 * (i + 1), -0.005 * i)) for i in range(n))
    sc = kneelab.scenarios.paper("bc").replace(duration=0.05, disturbances=loads)
    one = kneelab.scenarios.paper("bc").replace(duration=0.05, disturbances=(Constant((sum(0.01 * (i + 1) for i in range(n)),
                                                                                        sum(-0.005 * i for i in range(n)))),))
    r = kneelab.simulate(sc)
    total = np.zeros(2)
    for d in loads:  # summed in order from 0.0, as the engine does
        total = total + np.asarray(d.value, dtype=float)
    np.testing.assert_allclose(r.disturbance[0], total, rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.x, kneelab.simulate(one).x, rtol=0, atol=1e-12)
    b = kneelab.simulate_batch(sc, seeds=[0, 1])
    assert b.success.all()
    assert b.rms_error[0].tobytes() == r.stats["rms_error"].tobytes()


@njit(error_model="numpy")
def _filter_gain(f, T):  # what sensor_kernel computed at every sample before it read the packed value
    return 1.0 - math.exp(-2.0 * math.pi * f * T)


@pytest.mark.parametrize("fc", [(50.0, 50.0), (40.0, 17.3), (0.1, 1234.5), (3.3, 999.9)])
@pytest.mark.parametrize("T", [1e-3, 2e-3, 1 / 3000, 0.0125])
def test_the_packed_filter_gain_is_the_kernel_computed_one_bit_for_bit(fc, T):
    ps = kneelab.Sensors(velocity="differentiated", velocity_cutoff_hz=fc).engine_pack(T)
    assert ps[-2] == _filter_gain(fc[0], T) and ps[-1] == _filter_gain(fc[1], T)
    assert ps[:-2].tobytes() == kneelab.Sensors(velocity="differentiated", velocity_cutoff_hz=fc).pack().tobytes()


def test_sensors_measure_from_python_uses_the_packed_gain():
    s = kneelab.Sensors(velocity="differentiated", velocity_cutoff_hz=20.0)
    st = s.initial_state(np.zeros(4))
    _, st = s.measure(0.0, [0.0, 0.0, 0.0, 0.0], st, 1e-3)
    y, _ = s.measure(1e-3, [1e-3, 2e-3, 1.0, 2.0], st, 1e-3)
    a = 1 - math.exp(-2 * math.pi * 20.0 * 1e-3)
    np.testing.assert_allclose(y[2:], [a * 1.0, a * 2.0], rtol=1e-15)


def _peak(fn):
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("which", ["bc", "abc"])
def test_memory_estimate_bounds_the_peak(which):
    """kneelab.engine.memory_estimate: at least the traced peak of simulate() and of simulate() +
    metrics + result.csv text + its UTF-8 bytes (what `kneelab simulate` holds), and not wildly more."""
    from kneelab import metrics
    from kneelab.engine import memory_estimate

    sc = kneelab.scenarios.paper(which).replace(duration=5.0)
    kneelab.simulate(sc.replace(duration=0.01))  # compiled before tracing

    def cli_path():
        r = kneelab.simulate(sc, throw=False)
        metrics.summary(r)
        text = r.to_csv()
        data = text.encode("utf-8")
        return len(data)

    sim = _peak(lambda: kneelab.simulate(sc))
    full = _peak(cli_path)
    assert sim <= memory_estimate(sc) <= 1.5 * sim + 2**20
    assert full <= memory_estimate(sc, csv=True) <= 2.0 * full

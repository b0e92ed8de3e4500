"""One vocabulary: a Result and a BatchResult name the same metric the same way, with the same
bits for the same run, and kneelab.metrics gives the same numbers."""

import numpy as np
import pytest

import kneelab
from kneelab.layout import ACC, NACC, stats

NAMES = ("rms_error", "max_abs_error", "rms_torque", "rms_torque_rate", "saturated_fraction", "rms_knee_error")


@pytest.fixture(scope="module")
def pair():
    sc = kneelab.scenarios.paper("abc").replace(duration=2.0, torque_limit=5.0)  # saturates part of the time
    return kneelab.simulate(sc), kneelab.simulate_batch(sc, seeds=[sc.seed, sc.seed])


@pytest.mark.parametrize("name", NAMES)
def test_result_and_batch_result_share_names_and_bits(pair, name):
    r, b = pair
    one, many = np.asarray(getattr(r, name)), getattr(b, name)
    assert many.shape == (2, *one.shape)
    assert np.array_equal(many[0], one) and np.array_equal(many[1], one)
    assert np.array_equal(np.asarray(getattr(kneelab.metrics, name)(r)), one)


def test_the_metrics_are_not_all_alike(pair):
    """Not vacuous: the names read different slots (a swapped slot would make two equal)."""
    r, _ = pair
    vals = [np.atleast_1d(getattr(r, n)) for n in NAMES]
    assert len({v.tobytes() for v in vals}) == len(NAMES)
    assert 0 < r.saturated_fraction.max() < 1


def test_old_name_max_error_is_max_abs_error(pair):
    _, b = pair
    assert b.max_error is b.max_abs_error


def test_one_stats_function_for_one_run_and_for_a_batch():
    rng = np.random.default_rng(3)
    acc = rng.uniform(0.1, 10.0, size=(5, NACC))
    acc[:, ACC.index("n")] = 1000.0
    acc[:, ACC.index("n_rate")] = 500.0
    many = stats(acc)
    for i in range(5):
        one = stats(acc[i])
        assert one["samples"] == 1000
        for k in NAMES:
            assert np.array_equal(np.asarray(one[k]), many[k][i])
    assert np.array_equal(many["rms_error"], np.sqrt(acc[:, 0:2] / 1000.0))
    assert np.array_equal(many["rms_torque_rate"], np.sqrt(acc[:, 6:8] / 500.0))

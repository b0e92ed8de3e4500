"""One vocabulary: a Result and a BatchResult name the same metric the same way, with the same
bits for the same run, and kneelab.metrics gives the same numbers."""

from pathlib import Path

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


def test_the_layouts_named_indices_are_their_names():
    """The template and the kernels read kneelab.layout's names (acc[A_FAIL_T], LOG_X * M, p[P_KNEE]):
    each name is the slot its table says, so that a reordered table cannot silently move a metric."""
    from kneelab import layout
    from kneelab.model._kernels import pack

    assert [getattr(layout, "A_" + name.upper()) for name in ACC] == list(range(NACC))
    assert layout.LOG_AT == {"t": 0, "x": 1, "r": 5, "u": 9, "f": 11, "y": 13, "c": layout.LOG_ROW_DOUBLES}
    assert (layout.LOG_X, layout.LOG_R, layout.LOG_U, layout.LOG_F, layout.LOG_Y, layout.LOG_C) == (1, 5, 9, 11, 13, 17)
    p = pack(kneelab.LegParams.paper(), "up", "knee")
    assert p.shape == (layout.NPACK,) and p[layout.P_KNEE] == 1.0 and p[layout.PACK.index("s")] == 1.0
    assert pack(kneelab.LegParams.paper(), "down")[layout.P_KNEE] == 0.0


def test_a_result_cuts_its_log_where_the_layout_says():
    """Result's arrays are the log block cut at kneelab.layout.LOG_AT: the logged state is the state
    (the reference's first row is the reference's, not the state's)."""
    x0 = np.array([0.3, -0.2, 0.1, 0.05])  # off the reference
    sc = kneelab.scenarios.paper("bc").replace(duration=0.05, initial_state=tuple(x0))
    r = kneelab.simulate(sc)
    assert np.array_equal(r.q[0], x0[:2]) and np.array_equal(r.qd[0], x0[2:])
    ref0 = sc.reference(0.0)
    assert np.array_equal(r.q_ref[0], ref0.q) and np.array_equal(r.qd_ref[0], ref0.qd)
    assert not np.allclose(r.q_ref[0], r.q[0])


@pytest.mark.parametrize("n_dist", [0, 1, 3])
def test_run_arguments_are_named_once(n_dist):
    """simulate() builds run()'s arguments with one function, in the order of one tuple of names
    (engine.RUN_ARGS), and that order is the generated loop's ``def run`` line."""
    import re

    from kneelab import engine
    from kneelab.engine import codegen

    src = codegen.render("c", "r", "s", [f"d{i}" for i in range(n_dist)], "key")
    m = re.search(r"^def run\(([^)]*)\):", src, re.M | re.S)
    params = tuple(a.strip() for a in m.group(1).replace("\n", " ").split(",") if a.strip())
    assert params == engine.run_arg_names(n_dist)
    sc = kneelab.scenarios.paper("bc")
    if n_dist:
        sc = kneelab.load_scenario(Path(__file__).parents[1] / "examples/scenarios/walk-knee-free.toml")
    p, _ = engine._engine(sc, compiled=False)
    assert len(engine._run_signature(sc, p)) == len(engine.run_arg_names(len(p.pds)))
    # the batch calls run() with simulate()'s argument types: its zeros are one variable, not literals
    line = next(x for x in src.splitlines() if x.strip().startswith("run(pp_set[i]"))
    assert ", 0," not in line and "zero, zero" in line

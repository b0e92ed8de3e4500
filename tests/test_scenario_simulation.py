"""[simulation] is described by Spec fields like a component's table: its keys, their checks, the
written table and the docs' key table all come from the Scenario's param() fields."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kneelab
from kneelab.config import SIMULATION_KEYS, experiment_from_dict, scenario_to_dict
from kneelab.errors import ConfigError
from kneelab.scenario import InitialState, Scenario
from kneelab.schema import MAX_ANGLE, Integer, Real, fields_table, keys_markdown, spec_fields


def test_the_simulation_keys_are_the_scenarios_param_fields_in_order():
    names = tuple(f.name for f in spec_fields(Scenario))
    assert names == SIMULATION_KEYS == ("duration", "dt", "control_period", "torque_limit", "initial_state", "max_velocity",
                                        "seed", "log_every")
    specs = {f.name: f.metadata["spec"] for f in spec_fields(Scenario)}
    assert isinstance(specs["seed"], Integer) and isinstance(specs["dt"], Real) and isinstance(specs["initial_state"], InitialState)
    assert all(s.doc for s in specs.values())  # every key is documented


def test_the_docs_simulation_table_is_the_schemas():
    table = keys_markdown(Scenario)
    assert table in kneelab.keydocs.markdown_tables()
    for name in SIMULATION_KEYS:
        assert f"| `{name}` |" in table


@pytest.mark.parametrize("key, value, needle", [
    ("duration", "long", "simulation.duration = 'long' is not a number"),
    ("duration", -1.0, "simulation.duration = -1 s must be > 0"),
    ("dt", 2.0, "simulation.dt = 2 s must be <= 1 s"),
    ("control_period", 0.0, "simulation.control_period = 0 s must be > 0"),
    ("torque_limit", math.inf, "simulation.torque_limit = inf must be finite"),
    ("max_velocity", True, "simulation.max_velocity = True is not a number"),
    ("seed", 1.5, "simulation.seed = 1.5 must be a whole number"),
    ("seed", -1, "simulation.seed = -1 must be >= 0"),
    ("seed", 2**63, "simulation.seed = 9223372036854775808 must be <= 9223372036854775807"),
    ("log_every", 0, "simulation.log_every = 0 must be >= 1"),
    ("initial_state", "upright", "simulation.initial_state = 'upright' is not allowed; use 'on-reference'"),
    ("initial_state", [0, 0, 0], "simulation.initial_state = [0, 0, 0] has 3 values"),
    ("initial_state", [0, MAX_ANGLE * 1.01, 0, 0], "not degrees"),
])
def test_each_bad_simulation_key_is_one_sentence_naming_it(key, value, needle):
    with pytest.raises(ConfigError) as info:
        experiment_from_dict({"simulation": {key: value}})
    msg = str(info.value)
    assert needle in msg and "\n" not in msg, msg
    with pytest.raises(ConfigError, match=key):  # the API says the same
        Scenario(**{key: value})


def test_cross_key_checks_still_name_both_keys():
    with pytest.raises(ConfigError, match="control_period = 0.0015 s is not an integer multiple of the integration step dt = 0.001 s"):
        Scenario(control_period=0.0015)
    with pytest.raises(ConfigError, match="is longer than the run"):
        Scenario(duration=1.0, control_period=2.0)
    with pytest.raises(ConfigError, match="above max_velocity = 10 rad/s"):
        Scenario(initial_state=[0, 0, 11.0, 0], max_velocity=10.0)
    assert Scenario(initial_state=[0, 0, 9.0, 0], max_velocity=10.0).initial_state[2] == 9.0


def test_control_period_absent_is_dt_and_is_written_explicitly():
    sc = Scenario(dt=0.002, duration=1.0)
    assert sc.control_period == 0.002 and fields_table(sc)["control_period"] == 0.002


finite = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(st.sampled_from([1e-3, 5e-4, 2e-3]), st.integers(1, 4), st.integers(1, 2000), st.floats(1.0, 500.0),
       st.one_of(st.just("on-reference"), st.lists(finite, min_size=4, max_size=4)),
       st.floats(10.0, 200.0), st.integers(0, 2**63 - 1), st.integers(1, 50))
def test_a_simulation_table_round_trips_through_the_schema(dt, k, n, limit, x0, vmax, seed, log_every):
    table = {"duration": n * k * dt, "dt": dt, "control_period": k * dt, "torque_limit": limit, "initial_state": x0,
             "max_velocity": vmax, "seed": seed, "log_every": log_every}
    sc = experiment_from_dict({"simulation": table}).scenario
    written = scenario_to_dict(sc)["simulation"]
    assert list(written) == list(SIMULATION_KEYS)
    again = experiment_from_dict({"simulation": written}).scenario
    assert fields_table(again) == written
    for key in ("duration", "dt", "control_period", "torque_limit", "max_velocity", "seed", "log_every"):
        assert getattr(again, key) == getattr(sc, key) == table[key]
    if isinstance(x0, str):
        assert written["initial_state"] == "on-reference"
    else:
        assert np.array_equal(again.initial_state, np.array(x0, dtype=float))

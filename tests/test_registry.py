"""Every registered reference and disturbance gets the contract test the controllers get from
kneelab.check_controller: valid defaults, a lossless TOML round-trip, unknown keys refused, the
kernel returning finite numbers, determinism."""

import numpy as np
import pytest

import kneelab
from kneelab.schema import REGISTRY, from_table, spec_fields, to_table

EXAMPLES = {"csv": None}  # needs a file: tests/test_gait.py covers it


def builtins(kind):
    return sorted(n for n, c in REGISTRY[kind].items() if c.__module__.startswith("kneelab.") and n not in EXAMPLES)


@pytest.mark.parametrize("kind,name", [("reference", n) for n in builtins("reference")] +
                         [("disturbance", n) for n in builtins("disturbance")])
def test_component_contract(kind, name):
    cls = REGISTRY[kind][name]
    c = cls()  # defaults are valid
    table = to_table(c)
    back = from_table(kind, table)
    assert back == c and to_table(back) == table  # lossless
    with pytest.raises(kneelab.ConfigError, match="unknown key"):
        from_table(kind, {**table, "no_such_key": 1})
    for f in spec_fields(cls):  # every key is documented with what it takes
        assert f.metadata["spec"].doc
    ts = np.linspace(0.0, 3.0, 31)
    x = np.array([0.1, -0.2, 0.3, -0.4])
    vals = [np.concatenate([*c(t)]) if kind == "reference" else c(t, x) for t in ts]
    again = [np.concatenate([*c(t)]) if kind == "reference" else c(t, x) for t in ts]
    assert np.all(np.isfinite(vals)) and np.array_equal(vals, again)
    # and it runs in a scenario through the compiled engine
    sc = kneelab.scenarios.paper("bc", form="vector").replace(duration=0.2)
    sc = sc.replace(reference=c) if kind == "reference" else sc.replace(disturbances=(c,))
    r = kneelab.simulate(sc, throw=False)
    assert r.success and np.all(np.isfinite(r.x))

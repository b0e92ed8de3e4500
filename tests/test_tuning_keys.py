"""The ``[tuning]`` and ``[tuning.cost]`` tables described by Spec fields (issue 16), and the resume
fingerprints they must not change.

``tests/data/tuning_fingerprints.json`` holds :meth:`kneelab.tuning.problem.Problem.fingerprint`
of every example tuning file and of every benchmark suite's problems, computed on main before the
tables were described by Specs; a log written before that change must still resume. Regenerate it
(only for a change meant to make old logs unresumable, and say so in the commit) with::

    python tests/test_tuning_keys.py --write
"""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kneelab.errors import ConfigError
from kneelab.schema import Integer, Names, Real, keys_from_table, spec_fields

ROOT = Path(__file__).resolve().parents[1]
STORE = ROOT / "tests" / "data" / "tuning_fingerprints.json"


def fingerprints() -> dict:
    """``{file relative to the repository [+ " " + controller label]: fingerprint}``."""
    from kneelab.tuning.benchmark import load_benchmark
    from kneelab.tuning.problem import load_problem

    out = {}
    for p in sorted((ROOT / "examples" / "tuning").glob("*.toml")):
        if "tuning" in tomllib.loads(p.read_text()):
            out[str(p.relative_to(ROOT))] = load_problem(p).fingerprint()
    for p in sorted((ROOT / "examples" / "benchmarks").glob("*.toml")):
        d = tomllib.loads(p.read_text())
        if "tuning" in d and "suite" in d:
            for label, prob in load_benchmark(p).problems:
                out[f"{p.relative_to(ROOT)} {label}"] = prob.fingerprint()
    return out


def test_example_fingerprints_are_the_ones_logs_were_written_with():
    want = json.loads(STORE.read_text())
    got = json.loads(json.dumps(fingerprints()))
    assert sorted(got) == sorted(want)
    for key in want:
        assert got[key] == want[key], key


PAPER = ROOT / "examples" / "tuning" / "paper-bc.toml"
BENCH = ROOT / "examples" / "benchmarks" / "paper-aim.toml"


def _problem(**tuning):
    """paper-bc.toml's problem with ``tuning``'s keys set (None: removed)."""
    from kneelab.tuning.problem import problem_from_dict

    d = tomllib.loads(PAPER.read_text())
    for k, v in tuning.items():
        if v is None:
            d["tuning"].pop(k, None)
        else:
            d["tuning"][k] = v
    return problem_from_dict(d, PAPER)


@pytest.mark.parametrize("key, value, match", [
    ("popsize", 3, r"tuning.popsize = 3 must be a whole number from 4 to 10000"),
    ("popsize", 30.0, r"tuning.popsize = 30.0 must be a whole number from 4 to 10000"),
    ("popsize", True, r"tuning.popsize = True must be a whole number"),
    ("draws", 0, r"tuning.draws = 0 must be a whole number from 1 to 10000"),
    ("holdout_draws", -1, r"tuning.holdout_draws = -1 must be a whole number from 0 to 10000"),
    ("diverged_cost", 0.0, r"tuning.diverged_cost = 0.0 must be a finite number > 0"),
    ("diverged_cost", "big", r"tuning.diverged_cost = 'big' must be a finite number > 0"),
    ("holdout", "walk.toml", r"tuning.holdout = 'walk.toml' must be a list of scenario file names, e.g. \["),
    ("holdout", [1], r"tuning.holdout = \[1\] must be a list of scenario file names"),
    ("holdout", ["nowhere.toml"], r"tuning.holdout names 'nowhere.toml', which does not exist"),
    ("objectives", [], r"tuning.objectives = \[\] has no parts; give two or more for a Pareto front"),
    ("torque_cap", 2.0, r"tuning.torque_cap chooses a point of a Pareto front; give tuning.objectives"),
    ("cost", 1.0, r"tuning.cost must be a table of part = weight, got a"),
    ("cost", {"tracking": -1.0}, r"tuning.cost.tracking = -1.0 must be a finite weight >= 0"),
    ("cost", {"tracking": float("nan")}, r"tuning.cost.tracking = nan must be a finite weight >= 0"),
    ("cost", {"tracking": 0.0, "torque": 0}, r"every tuning.cost weight is 0; give at least one part a weight > 0"),
    ("cost", {"speed": 1.0}, r"unknown cost part tuning.cost.speed; the parts are tracking, torque, torque_rate, saturation"),
    ("bounds", "c1", r"tuning.bounds must be a table of gain = \[low, high\], got a"),
    ("bounds", None, r"bounds must be a table"),
])
def test_each_bad_tuning_key_is_one_sentence_naming_it(key, value, match):
    with pytest.raises(ConfigError, match=match) as err:
        _problem(**{key: value})
    msg = str(err.value)
    assert msg.startswith(f"{PAPER}: ") and "\n" not in msg


def test_an_unknown_tuning_key_lists_the_fields_in_order():
    from kneelab.tuning.problem import TuningKeys

    with pytest.raises(ConfigError) as err:
        _problem(budget=4)
    names = ", ".join(f.name for f in spec_fields(TuningKeys))
    assert str(err.value) == f"{PAPER}: unknown key tuning.budget; allowed keys: {names}"
    assert names.startswith("bounds, cost, popsize, draws, holdout, holdout_draws")


def test_the_checked_keys_reach_the_problem():
    p = _problem(popsize=12, draws=3, holdout_draws=0, diverged_cost=50, objectives=["torque", "tracking"], torque_cap=3)
    assert (p.popsize, p.draws, p.holdout_draws) == (12, 3, 0)
    assert p.diverged_cost == 50.0 and isinstance(p.diverged_cost, float)
    assert p.objectives == ("torque", "tracking") and p.torque_cap == 3.0 and isinstance(p.torque_cap, float)
    p = _problem(draws=None, cost=None, objectives=None, torque_cap=None)
    assert p.draws == 1 and p.weights == {"tracking": 1.0} and p.objectives == () and p.torque_cap is None


def test_the_weights_keep_the_files_order():
    # the per-run cost adds its parts in this order: another order is other floating-point bits
    p = _problem(cost={"saturation": 1.0, "tracking": 2, "torque": 0.0})
    assert list(p.weights.items()) == [("saturation", 1.0), ("tracking", 2.0), ("torque", 0.0)]
    assert all(type(w) is float for w in p.weights.values())


def test_a_benchmarks_holdout_draws_are_its_own_range(tmp_path):
    from kneelab.tuning.benchmark import load_benchmark

    for src in BENCH.parent.glob("*.toml"):
        (tmp_path / src.name).write_text(src.read_text())
    text = BENCH.read_text()
    for value, match in (("0", r"tuning.holdout_draws = 0 must be a whole number from 1 to 100000"),
                         ("100001", r"tuning.holdout_draws = 100001 must be a whole number from 1 to 100000"),
                         ('"x"', r"tuning.holdout_draws = 'x' must be")):
        f = tmp_path / "b.toml"
        f.write_text(text.replace("holdout_draws = 20", f"holdout_draws = {value}"))
        with pytest.raises(ConfigError, match=match) as err:
            load_benchmark(f)
        assert str(err.value).startswith(f"{f}: ")
    f.write_text(text.replace("holdout_draws = 20", "holdout_draws = 20000"))
    assert load_benchmark(f).holdout_draws == 20000  # above tune's 10000: the judging's own range
    f.write_text(text.replace("popsize = 20", "popsize = 20\nbudget = 3"))
    with pytest.raises(ConfigError, match=r"unknown key tuning.budget; allowed keys: bounds, cost, popsize"):
        load_benchmark(f)
    f.write_text(text.replace("popsize = 20", "popsize = 20\nbounds = 3"))
    with pytest.raises(ConfigError, match=r"tuning.bounds must be a table per controller label, e.g. \[tuning.bounds.PID\]"):
        load_benchmark(f)


OPTS = ("tracking", "torque", "torque_rate", "saturation")


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(OPTS + ("effort", "")), max_size=6))
def test_names_accepts_exactly_the_distinct_lists_of_options_long_enough(value):
    spec = Names(item="part", options=OPTS, distinct=True, at_least=2)
    ok = all(v in OPTS for v in value) and len(set(value)) == len(value) and len(value) >= 2
    if ok:
        assert spec.check(value, "k") == tuple(value)
    else:
        with pytest.raises(ConfigError, match=r"^k "):
            spec.check(value, "k")


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.integers(-10**30, 10**30), st.floats(allow_nan=True), st.booleans(), st.text(max_size=3), st.none()))
def test_what_makes_every_refusal_one_sentence_and_keeps_the_checks(value):
    for plain, spec in ((Integer(low=1, high=100), Integer(low=1, high=100, what="a whole number from 1 to 100")),
                        (Real(nonnegative=True), Real(nonnegative=True, what="a finite weight >= 0"))):
        try:
            want = plain.check(value, "k")
        except ConfigError:
            with pytest.raises(ConfigError) as err:
                spec.check(value, "k")
            assert str(err.value).startswith("k = ") and str(err.value).endswith(f"must be {spec.what}")
        else:
            assert spec.check(value, "k") == want


def test_names_says_its_counts_in_words_and_digits():
    with pytest.raises(ConfigError, match=r"^k = \['a'\] has one name; give two or more$"):
        Names(at_least=2).check(["a"], "k")
    with pytest.raises(ConfigError, match=r"^k = \['a'\] has one name; give 7 or more$"):
        Names(at_least=7).check(["a"], "k")
    assert Names(optional=True).check(None, "k") is None and Names().check(("a", "b"), "k") == ("a", "b")
    assert Names(at_least=7).describe() == "a list of 7 or more names"


def test_keys_from_table_refuses_a_non_table_and_prefixes_the_file():
    from kneelab.tuning.problem import CostWeights

    with pytest.raises(ConfigError, match=r"^f.toml: tuning.cost must be a table, got a list"):
        keys_from_table(CostWeights, [1], "tuning.cost", "f.toml")
    w = keys_from_table(CostWeights, {"torque": 2}, "tuning.cost")
    assert w.torque == 2.0 and w.tracking is None


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    STORE.write_text(json.dumps(fingerprints(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {STORE}")

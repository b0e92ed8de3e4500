"""Every optimizer's options are described by param() fields (its ``Options``) and checked by the
schema (issue 16): the same values accepted as before, the same defaults, one sentence per refusal."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kneelab.errors import ConfigError
from kneelab.tuning.optimizers import MULTI_OBJECTIVE, OPTIMIZERS, make_optimizer

#: the options and defaults the optimizers had before they were Spec fields (their state files hold these)
DEFAULTS = {
    "bat": {"fmin": 0.0, "fmax": 2.0, "alpha": 0.9, "gamma": 0.9, "A0": 1.0, "r0": 0.5, "step": 0.05, "vmax": None},
    "gwo": {},
    "de": {"F": 0.5, "CR": 0.9},
    "cmaes": {"x0": 0.5, "sigma0": 0.3, "restarts": True},
    "random": {},
    "nsga2": {"n_obj": 2},
}

#: (optimizer, option): the values it accepts, as the optimizers checked them before
INTERVALS = {
    ("bat", "alpha"): lambda v: 0 < v <= 1,
    ("bat", "gamma"): lambda v: v > 0,
    ("bat", "A0"): lambda v: v >= 0,
    ("bat", "r0"): lambda v: 0 <= v <= 1,
    ("bat", "step"): lambda v: v > 0,
    ("bat", "vmax"): lambda v: v > 0,
    ("bat", "fmin"): lambda v: v <= 2.0,  # with fmax's default 2: fmax >= fmin
    ("de", "F"): lambda v: 0 < v <= 2,
    ("de", "CR"): lambda v: 0 <= v <= 1,
    ("cmaes", "x0"): lambda v: 0 <= v <= 1,
    ("cmaes", "sigma0"): lambda v: v > 0,
}


def test_the_defaults_are_the_former_ones_in_their_order():
    for name, cls in {**OPTIMIZERS, **MULTI_OBJECTIVE}.items():
        assert list(cls.defaults.items()) == list(DEFAULTS[name].items()), name
        opt = make_optimizer(name, 2, 10, 40, 0)
        assert opt.opts == DEFAULTS[name] and all(type(opt.opts[k]) is type(v) for k, v in DEFAULTS[name].items()), name


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(INTERVALS)),
       st.one_of(st.floats(min_value=-5, max_value=5), st.sampled_from([0, 1, 2, -0.0, 1.0, math.inf, -math.inf, math.nan, 10**400]),
                 st.booleans(), st.text(max_size=2), st.none()))
def test_an_option_is_accepted_exactly_in_its_former_range(case, value):
    name, option = case
    accept = (not isinstance(value, bool) and isinstance(value, (int, float)) and abs(value) < 1e300 and math.isfinite(value)
              and INTERVALS[case](value))
    if value is None and case == ("bat", "vmax"):
        assert make_optimizer(name, 2, 10, 40, 0, vmax=None).opts["vmax"] is None  # absent: unclamped
    elif accept:
        opt = make_optimizer(name, 2, 10, 40, 0, **{option: value})
        assert opt.opts[option] == float(value) and type(opt.opts[option]) is float
    else:
        with pytest.raises(ConfigError) as err:
            make_optimizer(name, 2, 10, 40, 0, **{option: value})
        msg = str(err.value)
        assert msg.startswith("option ") and f"{option} = " in msg and "\n" not in msg, msg


@pytest.mark.parametrize("name, options, match", [
    ("de", {"F": (0.5, 0.2)}, r"option F = \(0.5, 0.2\) must be a number in \(0, 2\] or a pair \[lo, hi\] of them with lo <= hi"),
    ("de", {"F": [0.5]}, r"option F = \[0.5\] must be"),
    ("de", {"F": [0.0, 1.0]}, r"option F = \[0.0, 1.0\] must be"),
    ("bat", {"fmin": 1.0, "fmax": 0.5}, r"option fmax = 0.5 is below fmin = 1.0; give fmax >= fmin"),
    ("cmaes", {"restarts": 1}, r"option restarts = 1 must be true or false"),
    ("nsga2", {"n_obj": 1}, r"option n_obj = 1 must be a whole number from 2 to 16"),
    ("nsga2", {"n_obj": 2.0}, r"option n_obj = 2.0 must be a whole number from 2 to 16"),
    ("nsga2", {"n_obj": 17}, r"option n_obj = 17 must be"),
    ("gwo", {"a": 2}, r"unknown option 'a' for gwo; allowed options: none"),
])
def test_bad_options_are_one_sentence(name, options, match):
    with pytest.raises(ConfigError, match=match):
        make_optimizer(name, 2, 10, 40, 0, **options)


def test_a_dither_pair_and_a_whole_number_are_kept_as_floats():
    assert make_optimizer("de", 2, 10, 40, 0, F=(0.5, 1)).opts["F"] == [0.5, 1.0]
    assert make_optimizer("de", 2, 10, 40, 0, F=2).opts["F"] == 2.0
    assert make_optimizer("nsga2", 2, 10, 40, 0, n_obj=3).opts["n_obj"] == 3
    assert make_optimizer("cmaes", 2, 10, 40, 0, restarts=False).opts["restarts"] is False

"""Bad Python-API input gets one ConfigError line that names the value and the fix (red-team pass 3).

Each table row is a call that must be refused: ``(id, call, substrings the message must hold)``.
Every refusal must be a :class:`kneelab.errors.ConfigError` (a bad call is also a ``TypeError``),
on one line, short enough to read (a huge value is cut to 80 characters and '…').
"""

import math

import numpy as np
import pytest

import kneelab
from kneelab.check import check_controller
from kneelab.config import load_scenario, scenario_to_toml
from kneelab.disturbances import Constant, GaitMoment, Step
from kneelab.disturbances import Sine as SineLoad
from kneelab.errors import ConfigError
from kneelab.model import LegParams, TwoLinkLeg
from kneelab.references import Gait, MinimumJerk, Sine
from kneelab.scenario import MAX_STEPS, Scenario
from kneelab.schema import MAX_ANGLE, REGISTRY, ArgumentError
from kneelab.sensors import Sensors
from kneelab.uncertainty import Uncertainty

BUILTINS = {f"{kind}:{name}": cls for kind in REGISTRY for name, cls in REGISTRY[kind].items()
            if cls.__module__.startswith("kneelab.")}
BUILTINS["sensors"] = Sensors
REQUIRED = {"reference:csv": {"path": "cycle.csv"}}  # the check of the call comes before the file is read


def refused(call, *needles, error=ConfigError):
    with pytest.raises(error) as info:
        call()
    msg = str(info.value)
    assert isinstance(info.value, ConfigError), msg
    assert "\n" not in msg and len(msg) < 600, msg
    for n in needles:
        assert n in msg, (n, msg)
    return msg


# -- 1. unknown keyword arguments -------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(BUILTINS))
def test_an_unknown_keyword_of_any_component_names_it_and_the_allowed_keys(name):
    cls = BUILTINS[name]
    msg = refused(lambda: cls(**REQUIRED.get(name, {}), no_such_key=1), "no_such_key", "allowed keys", error=TypeError)
    for f in kneelab.schema.spec_fields(cls):
        assert f.name in msg


UNKNOWN_KEYWORDS = [
    ("pid-typo", lambda: kneelab.PID(kpp=1.0), ["'kpp'", "did you mean 'kp'?", "allowed keys"]),
    ("constant", lambda: Constant(valu=1.0), ["'valu'", "did you mean 'value'?"]),
    ("legparams", lambda: LegParams(**LegParams.paper().as_dict(), mass=1.0), ["'mass'", "allowed keys", "m1"]),
    ("legparams-replace", lambda: LegParams.paper().replace(mm2=1.0), ["'mm2'", "did you mean 'm2'?"]),
    ("scenario", lambda: Scenario(duraton=1.0), ["'duraton'", "did you mean 'duration'?"]),
    ("scenario-replace", lambda: Scenario().replace(dtt=1e-3), ["'dtt'"]),
    ("two-link-leg", lambda: TwoLinkLeg(gravty="down"), ["'gravty'", "did you mean 'gravity'?", "allowed keys"]),
    ("two-link-leg-param", lambda: TwoLinkLeg(m2=3.0), ["'m2'", "LegParams"]),
    ("uncertainty", lambda: Uncertainty(sed=1), ["'sed'", "did you mean 'seed'?"]),
    ("huge-key", lambda: kneelab.PID(**{"k" * 5000: 1}), ["…", "allowed keys"]),
    ("missing-required", lambda: kneelab.references.CsvCycle(), ["needs path"]),
    ("missing-legparams", lambda: LegParams(m1=1.0), ["needs m2"]),
]


@pytest.mark.parametrize("case", UNKNOWN_KEYWORDS, ids=[c[0] for c in UNKNOWN_KEYWORDS])
def test_bad_keywords_are_config_errors_naming_the_key(case):
    _, call, needles = case
    refused(call, *needles, error=TypeError)


# -- 2. positional arguments --------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(BUILTINS))
def test_components_take_keyword_arguments(name):
    cls = BUILTINS[name]
    n = len(cls.positional_keys)
    extra = REQUIRED.get(name, {})
    msg = refused(lambda: cls(*([1.0] * (n + 1)), **extra), "positional", error=TypeError)
    assert "write" in msg or "by name" in msg


POSITIONAL = [
    ("pid", lambda: kneelab.PID(1), ["PID() takes keyword arguments only", "write PID(kp=1)"]),
    ("sine", lambda: Sine(0.5), ["write Sine(amplitude=0.5)"]),
    ("legparams", lambda: LegParams(5.28, 2.23, 0.033, 0.033, 0.302, 0.332, 0.236, 0.189), ["keyword", "m1=5.28"]),
    ("scenario", lambda: Scenario(TwoLinkLeg()), ["keyword", "Scenario(model="]),
    ("two-link-leg-gravity", lambda: TwoLinkLeg(None, "down"), ["'down'", "gravity="]),
    ("backstepping-second", lambda: kneelab.Backstepping((9, 9, 9, 9), "vector"), ["form='vector'"]),
    ("twice", lambda: Constant(1.0, value=2.0), ["twice"]),
]


@pytest.mark.parametrize("case", POSITIONAL, ids=[c[0] for c in POSITIONAL])
def test_positional_arguments_are_refused(case):
    _, call, needles = case
    refused(call, *needles, error=TypeError)


def test_the_documented_positional_keys_still_work():
    assert np.array_equal(kneelab.Backstepping((9, 8, 7, 6)).gains, [9, 8, 7, 6])
    assert np.array_equal(Constant((1.0, 0.5)).value, [1.0, 0.5])
    assert np.array_equal(Step((2.0, 1.0), 0.5).time, [0.5, 0.5])
    assert np.array_equal(SineLoad((1.0, 1.0), (0.7, 0.7)).frequency, [0.7, 0.7])
    assert Uncertainty("normal", {"m2": 0.2}).spreads == {"m2": 0.2}
    assert TwoLinkLeg(LegParams.paper(), gravity="down").gravity_convention == "down"
    import pickle

    c = kneelab.PID(kp=(1.0, 2.0))
    assert pickle.loads(pickle.dumps(c)) == c  # pickling is not a call: the checks do not get in its way
    assert pickle.loads(pickle.dumps(LegParams.paper())) == LegParams.paper()


def test_argument_errors_are_config_and_type_errors():
    assert issubclass(ArgumentError, ConfigError) and issubclass(ArgumentError, TypeError)


# -- 3. the model's methods ----------------------------------------------------------------------------
LEG = TwoLinkLeg()
Z = np.zeros(2)
METHODS = {
    "mass_matrix": lambda a: LEG.mass_matrix(a),
    "coriolis": lambda a: LEG.coriolis(Z, a),
    "mass_matrix_dot": lambda a: LEG.mass_matrix_dot(a, Z),
    "mass_matrix_dot-qd": lambda a: LEG.mass_matrix_dot(Z, a),
    "gravity": lambda a: LEG.gravity(a),
    "bias": lambda a: LEG.bias(Z, a),
    "forward_dynamics-q": lambda a: LEG.forward_dynamics(a, Z, Z),
    "forward_dynamics-tau": lambda a: LEG.forward_dynamics(Z, Z, a),
    "forward_dynamics-disturbance": lambda a: LEG.forward_dynamics(Z, Z, Z, a),
    "inverse_dynamics-q": lambda a: LEG.inverse_dynamics(a, Z, Z),
    "inverse_dynamics-qdd": lambda a: LEG.inverse_dynamics(Z, Z, a),
    "kinetic_energy": lambda a: LEG.kinetic_energy(Z, a),
    "potential_energy": lambda a: LEG.potential_energy(a),
    "energy": lambda a: LEG.energy([*a, 0.0, 0.0] if isinstance(a, (list, np.ndarray)) and np.shape(a) == (2,) else a),
}
BAD_VECTORS = {
    "bools": [True, False],
    "bool-array": np.array([True, False]),
    "complex": [1j, 0.0],
    "complex-array": np.array([1 + 1j, 0]),
    "nan": [math.nan, 0.0],
    "inf-array": np.array([np.inf, 0.0]),
    "string": "ab",
    "strings": ["a", "b"],
    "none": None,
    "scalar": 1.0,
    "nested": [[0.0], [0.0]],
    "wrong-length": [0.0, 0.0, 0.0],
    "huge-int": [10**400, 0],
}


@pytest.mark.parametrize("method", sorted(METHODS))
@pytest.mark.parametrize("bad", sorted(BAD_VECTORS))
def test_model_methods_refuse_non_real_or_misshapen_input(method, bad):
    if method == "energy" and bad == "scalar":
        bad_value = 1.0
    else:
        bad_value = BAD_VECTORS[bad]
    refused(lambda: METHODS[method](bad_value))


def test_model_methods_still_take_lists_tuples_and_numpy_arrays():
    for q in ([0.1, -0.2], (0.1, -0.2), np.array([0.1, -0.2]), np.array([0.1, -0.2], dtype=np.float32), [np.float64(0.1), -0.2], [0, 1]):
        assert LEG.mass_matrix(q).shape == (2, 2)
    x = np.array([0.1, -0.2, 0.3, 0.4])
    tau = LEG.inverse_dynamics(x[:2], x[2:], [1.0, 2.0])
    np.testing.assert_allclose(LEG.forward_dynamics(x[:2], x[2:], tau), [1.0, 2.0])
    assert math.isfinite(LEG.energy(list(x)))


# -- 4. references and disturbances called from Python ----------------------------------------------
REFERENCES = {"sine": Sine(), "minimum-jerk": MinimumJerk(), "gait": Gait()}
LOADS = {"constant": Constant(), "sine": SineLoad(), "step": Step(), "gait-moment": GaitMoment()}
BAD_TIMES = {"string": "a", "bool": True, "nan": math.nan, "inf": -math.inf, "complex": 1j, "none": None,
             "list": [0.0], "array": np.zeros(2), "huge": 10**400}
BAD_STATES = {"none": None, "string": "abcd", "short": np.zeros(3), "long": [0.0] * 5, "bools": [True] * 4,
              "complex": [0, 0, 0, 1j], "nan": [0, 0, math.nan, 0], "scalar": 0.0}


@pytest.mark.parametrize("ref", sorted(REFERENCES))
@pytest.mark.parametrize("bad", sorted(BAD_TIMES))
def test_calling_a_reference_refuses_a_bad_time(ref, bad):
    refused(lambda: REFERENCES[ref](BAD_TIMES[bad]), "reference", "t =")


@pytest.mark.parametrize("load", sorted(LOADS))
@pytest.mark.parametrize("bad", sorted(BAD_TIMES))
def test_calling_a_disturbance_refuses_a_bad_time(load, bad):
    refused(lambda: LOADS[load](BAD_TIMES[bad], np.zeros(4)), "disturbance", "t =")


@pytest.mark.parametrize("load", sorted(LOADS))
@pytest.mark.parametrize("bad", sorted(BAD_STATES))
def test_calling_a_disturbance_refuses_a_bad_state(load, bad):
    refused(lambda: LOADS[load](0.0, BAD_STATES[bad]), "disturbance", "x")


def test_references_and_disturbances_take_numpy_scalars():
    assert Sine()(np.float64(1.0)).q.shape == (2,)
    assert MinimumJerk()(np.array(0.5)).q.shape == (2,)
    assert Constant(value=(1.0, 2.0))(np.float32(0.0), (0, 0, 0, 0)).tolist() == [1.0, 2.0]
    assert kneelab.disturbances.total([Constant(value=1.0), Constant(value=2.0)], 0.0, np.zeros(4)).tolist() == [3.0, 3.0]


# -- 5. scenario files ------------------------------------------------------------------------------------
def test_scenario_to_toml_refuses_a_non_scenario():
    refused(lambda: scenario_to_toml(None), "scenario_to_toml takes a kneelab.Scenario", "NoneType")
    refused(lambda: scenario_to_toml("paper-bc.toml"), "load_scenario")


LOAD_CASES = [
    ("too-long", lambda tmp: "x" * 5000, ["is not a usable path", "…"]),
    ("nul", lambda tmp: "a\x00b.toml", ["NUL"]),
    ("directory", lambda tmp: tmp, ["is a directory"]),
    ("missing", lambda tmp: tmp / "nope.toml", ["does not exist"]),
    ("empty-path", lambda tmp: "", ["empty"]),
    ("bytes", lambda tmp: b"x.toml", ["file path"]),
    ("none", lambda tmp: None, ["file path"]),
]


@pytest.mark.parametrize("case", LOAD_CASES, ids=[c[0] for c in LOAD_CASES])
def test_load_scenario_refuses_bad_paths_on_one_line(case, tmp_path):
    _, path, needles = case
    msg = refused(lambda: load_scenario(path(tmp_path)), *needles)
    assert len(msg) < 250


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf[controller]\ntype = 'backstepping'\n[simulation]\nduration = 0.5\n")
    sc = load_scenario(p)
    assert sc.controller.type_name == "backstepping" and sc.duration == 0.5


def test_a_non_utf8_file_names_the_byte(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes("name = 'caf\xe9'\n".encode("latin-1"))
    refused(lambda: load_scenario(p), "not a UTF-8 text file", "line 1", "0xe9")


# -- 6. check_controller --------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", ["x", 1, Scenario, {"duration": 1.0}])
def test_check_controller_refuses_a_non_scenario(bad):
    refused(lambda: check_controller(kneelab.PID, scenario=bad), "check_controller(PID)", "not a kneelab.Scenario")


@pytest.mark.parametrize("bad", ["x", -1.0, math.nan, True, 1e9])
def test_check_controller_refuses_a_bad_duration(bad):
    refused(lambda: check_controller(kneelab.PID, duration=bad), "check_controller(PID)", "duration")


# -- 7. suspicious values -------------------------------------------------------------------------------
SUSPICIOUS = [
    ("initial-angle-1e6", lambda: Scenario(initial_state=(1e6, 0.0, 0.0, 0.0)), ["1e+06 rad", "4 pi", "not degrees"]),
    ("initial-angle-degrees", lambda: Scenario(initial_state=(0.0, -30.0, 0.0, 0.0)), ["30 rad"]),
    ("sine-offset-1e6", lambda: Sine(offset=1e6), ["reference.offset"]),
    ("sine-peak", lambda: Sine(offset=10.0, amplitude=5.0), ["offset", "amplitude", "15"]),
    ("minjerk-end", lambda: MinimumJerk(end=(0.0, 90.0)), ["reference.end"]),
    ("steps-1e12", lambda: Scenario(duration=1e9, dt=1e-3), ["1e+12 steps", f"{MAX_STEPS:.0e}", "days of computing", "TB"]),
    ("steps-2e9", lambda: Scenario(duration=2e5, dt=1e-4), ["2e+09 steps", "of computing"]),
    ("gait-period-1e-6", lambda: Gait(period=1e-6), ["reference.period = 1e-06 s", "0.2"]),
    ("csv-period", lambda: kneelab.references.CsvCycle(path="x.csv", period=0.01), ["reference.period", "0.2"]),
    ("gait-moment-period", lambda: GaitMoment(period=1e-3), ["disturbance.period", "0.2"]),
    ("m2-1e300", lambda: LegParams.paper().replace(m2=1e300), ["LegParams.m2 = 1e+300", "1e4"]),
    ("m1-1e5", lambda: LegParams.paper().replace(m1=1e5), ["LegParams.m1"]),
    ("length-20m", lambda: LegParams.paper().replace(L2=20.0), ["LegParams.L2 = 20", "10"]),
    ("com-20m", lambda: LegParams.paper().replace(L1=30.0, r1=20.0), ["LegParams.L1"]),
    ("inertia-1e6", lambda: LegParams.paper().replace(I1=1e6), ["LegParams.I1", "1e5"]),
    ("gravity-500", lambda: LegParams.paper().replace(g=500.0), ["LegParams.g", "100"]),
    ("mass-huge-int", lambda: LegParams.paper().replace(m2=10**5000), ["LegParams.m2", "too large"]),
]


@pytest.mark.parametrize("case", SUSPICIOUS, ids=[c[0] for c in SUSPICIOUS])
def test_suspicious_values_are_refused(case):
    _, call, needles = case
    refused(call, *needles)


def test_sane_values_near_the_bounds_are_accepted():
    assert Scenario(initial_state=(MAX_ANGLE, -MAX_ANGLE, 0.0, 0.0)).initial_state[0] == MAX_ANGLE
    assert Gait(period=0.2).period == 0.2
    assert Scenario(duration=1e5, dt=1e-4, log_every=1000).n_steps == 10**9
    LegParams.paper().replace(m1=1e4, L1=10.0, I1=1e5, g=100.0)


def test_suspicious_but_possible_values_are_warned_about():
    w = Scenario(initial_state=(4.0, 0.0, 0.0, 0.0)).warnings()
    assert any("beyond +-pi" in x and "degrees" in x for x in w)
    w = Scenario(duration=2e4, dt=1e-4, log_every=1000).warnings()
    assert any("2e+08 steps" in x and "of computing" in x for x in w)
    assert Scenario().warnings() == []


BAD_FILES = {
    "missing": (None, "does not exist"),
    "directory": ("dir", "is a directory"),
    "not-utf8": (b"\xff\xfe[suite]\n", "not a UTF-8 text file"),
    "malformed": (b"[suite\n", "malformed TOML"),
    "huge-integer": (b"[suite]\nseeds = " + b"1" * 4301 + b"\n", "malformed TOML"),
    "nested": (b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested too deeply"),
    "empty": (b"# nothing\n", "has no keys"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
@pytest.mark.parametrize("reader", ["load_scenario", "load_suite", "load_problem"])
def test_one_toml_reader_for_scenario_suite_and_tuning_files(tmp_path, reader, case):
    """The same bad file is the same one-line ConfigError naming it, whichever file kind reads it."""
    from kneelab.compare import load_suite
    from kneelab.tuning.problem import load_problem

    content, msg = BAD_FILES[case]
    p = tmp_path / "bad.toml"
    if content == "dir":
        p.mkdir()
    elif content is not None:
        p.write_bytes(content)
    fn = {"load_scenario": load_scenario, "load_suite": load_suite, "load_problem": load_problem}[reader]
    with pytest.raises(ConfigError) as info:
        fn(p)
    text = str(info.value)
    assert msg in text and "bad.toml" in text and "\n" not in text, text


def test_a_long_path_is_shown_by_its_end(tmp_path):
    """An error cuts a long path at its start, not at its end: the file's name is what tells which file."""
    deep = tmp_path / ("d" * 60) / ("e" * 60)
    deep.mkdir(parents=True)
    with pytest.raises(ConfigError) as info:
        load_scenario(deep / "my-walk.toml")
    text = str(info.value)
    assert "…" in text and "e/my-walk.toml' does not exist" in text and "\n" not in text, text

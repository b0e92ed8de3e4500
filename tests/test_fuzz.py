"""A fuzz suite that stays: malformed scenario files generated from the registry's schema.

Every generated bad file must get the whole promise: exit code 2, one line on stderr that names
the key, no traceback, nothing written. Valid files generated from the same schema must run.
CI runs a few hundred cases; ``KNEELAB_FUZZ_EXAMPLES=5000 pytest tests/test_fuzz.py`` runs a
larger campaign.
"""

import os

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import kneelab
from kneelab.cli import main
from kneelab.schema import REGISTRY, Choice, Flag, Integer, Real, Text, Vector, spec_fields
from kneelab.sensors import Sensors

N = int(os.environ.get("KNEELAB_FUZZ_EXAMPLES", "0")) or None
FUZZ = settings(max_examples=N or 160, deadline=None, suppress_health_check=list(HealthCheck), derandomize=N is None)
VALID = settings(max_examples=(N // 10 if N else 40), deadline=None, suppress_health_check=list(HealthCheck),
                 derandomize=N is None)

POSITIVE_PARAMS = ("m1", "m2", "I1", "I2", "L1", "L2", "r1", "r2")
SIM = {"duration": Real(positive=True), "dt": Real(positive=True), "control_period": Real(positive=True),
       "torque_limit": Real(positive=True), "max_velocity": Real(positive=True),
       "seed": Integer(low=0), "log_every": Integer(low=1)}


def base(controller="backstepping", reference="sine", disturbance="constant"):
    return {
        "name": "fuzz",
        "model": {"preset": "paper", "gravity": "up", "actuated": "both"},
        "controller": {"type": controller},
        "reference": {"type": reference},
        "disturbance": [{"type": disturbance}],
        "sensors": {},
        "simulation": {"duration": 0.05, "dt": 0.001},
    }


def spec_targets():
    """(table path, key, spec) for every key the schema knows."""
    out = []
    for kind, table in (("controller", "controller"), ("reference", "reference"), ("disturbance", "disturbance")):
        for name, cls in REGISTRY[kind].items():
            if not cls.__module__.startswith("kneelab."):
                continue
            for f in spec_fields(cls):
                out.append((table, name, f.name, f.metadata["spec"]))
    for f in spec_fields(Sensors):
        out.append(("sensors", None, f.name, f.metadata["spec"]))
    for k in POSITIVE_PARAMS:
        out.append(("model", None, k, Real(positive=True)))
        out.append(("plant", None, k, Real(positive=True)))
        out.append(("plant.scale", None, k, Real(positive=True)))
    out.append(("model", None, "g", Real(nonnegative=True)))
    for k, spec in SIM.items():
        out.append(("simulation", None, k, spec))
    out.append(("simulation", None, "initial_state", Vector(n=4, broadcast=False)))
    return out


TARGETS = spec_targets()

WRONG_TYPES = st.sampled_from(["x", "", "9", True, False, {"a": 1}, {}, [[1.0]], ["a", "b"], [True, 1.0]])
NONFINITE = st.sampled_from([float("inf"), float("-inf"), float("nan")])
HUGE = st.sampled_from([10**400, -(10**400), 10**309])


def bad_value(spec):
    """A strategy of values the spec must refuse."""
    if isinstance(spec, Real):
        opts = [WRONG_TYPES, NONFINITE, HUGE, st.just([1.0, 2.0])]
        if spec.positive:
            opts.append(st.sampled_from([0, 0.0, -1.0, -1e-300, -(10**30)]))
        elif spec.nonnegative:
            opts.append(st.sampled_from([-1.0, -1e-300]))
        if spec.low is not None:
            opts.append(st.sampled_from([spec.low - 1.0, spec.low / 10 if spec.low > 0 else spec.low - 1e-3, -1e-300]))
        if spec.high is not None:
            opts.append(st.sampled_from([spec.high * 10 + 1.0, 1e300]))
        return st.one_of(*opts)
    if isinstance(spec, Vector):
        wrong_len = st.integers(0, 6).filter(lambda n: n != spec.n).map(lambda n: [1.0] * n)
        elem = st.one_of(WRONG_TYPES, NONFINITE, HUGE)
        bad_elem = st.tuples(st.integers(0, spec.n - 1), elem).map(lambda p: [1.0] * p[0] + [p[1]] + [1.0] * (spec.n - 1 - p[0]))
        opts = [wrong_len, bad_elem, st.sampled_from(["x", True, {"a": 1}])]
        if not spec.broadcast:
            opts.append(st.just(1.0))
        if spec.positive:
            opts.append(st.just([0.0] * spec.n))
        elif spec.nonnegative:
            opts.append(st.just([-1.0] * spec.n))
        if spec.high is not None:
            opts.append(st.just([spec.high * 10 + 1.0] * spec.n))
        return st.one_of(*opts)
    if isinstance(spec, Choice):
        return st.one_of(st.text(min_size=0, max_size=12).filter(lambda s: s not in spec.options),
                         st.sampled_from([1, True, [spec.options[0]], {"x": 1}]))
    if isinstance(spec, Flag):
        return st.sampled_from(["yes", 1, 0, 1.0, [True], {"a": True}])
    if isinstance(spec, Integer):
        opts = [st.sampled_from([1.5, "7", True, [1], {"a": 1}, float("inf"), float("nan")])]
        if spec.low is not None:
            opts.append(st.integers(-(10**6), spec.low - 1))
        if spec.high is not None:
            opts.append(st.integers(spec.high + 1, spec.high * 2 + 10))
        return st.one_of(*opts)
    if isinstance(spec, Text):
        return st.sampled_from([1, True, [1], {"a": 1}])
    raise AssertionError(spec)


def place(d, table, type_name, key, value):
    if table in ("controller", "reference"):
        d[table] = {"type": type_name, key: value}
        if type_name == "csv" and key != "path":
            d[table]["path"] = "cycle.csv"  # required; the bad key is checked before the file is read
    elif table == "disturbance":
        d["disturbance"] = [{"type": type_name, key: value}]
    elif table == "plant.scale":
        d["plant"] = {"scale": {key: value}}
    elif table == "plant":
        d["plant"] = {key: value}
    else:
        d.setdefault(table, {})[key] = value
    if table == "simulation" and key in ("duration", "dt"):
        d["simulation"].pop("control_period", None)
    return d


def assert_refused(code, err, out, names):
    assert code == 2, err
    assert err.startswith("kneelab: error: ") and err.endswith("\n") and err.count("\n") == 1, err
    assert "Traceback" not in err and "\x1b" not in err
    assert any(n in err for n in names), (names, err)
    assert not out.exists()


@FUZZ
@given(data=st.data())
def test_a_bad_value_for_any_key_is_refused_naming_it(tmp_path_factory, data):
    table, type_name, key, spec = data.draw(st.sampled_from(TARGETS))
    value = data.draw(bad_value(spec))
    d = place(base(), table, type_name, key, value)
    tmp = tmp_path_factory.mktemp("fuzz")
    code, err, out = _run_quiet(tmp, tomli_w.dumps(d))
    where = table.split(".")[0] if table != "plant.scale" else "plant.scale"
    assert_refused(code, err, out, [f"{where}.{key}", f"{where}[0].{key}"])


ODD_KEYS = st.one_of(st.text(min_size=1, max_size=10), st.sampled_from(["a\nb", "\x1b[31mred", "type ", "ü", " ", "\t"]))
TABLES = ["scenario", "model", "plant", "controller", "reference", "disturbance[0]", "sensors", "simulation"]


@FUZZ
@given(table=st.sampled_from(TABLES), key=ODD_KEYS)
def test_an_unknown_or_odd_key_is_refused_on_one_line(tmp_path_factory, table, key):
    d = base()
    known = {"scenario": set(d) | {"description", "plant"}, "model": {"preset", "gravity", "actuated", "g", *POSITIVE_PARAMS},
             "plant": {"scale", "g", *POSITIVE_PARAMS}, "controller": {"type", "gains", "form"},
             "reference": {"type", "amplitude", "frequency", "phase", "offset"}, "disturbance[0]": {"type", "value"},
             "sensors": {f.name for f in spec_fields(Sensors)}, "simulation": set(SIM) | {"initial_state"}}
    if key in known[table]:
        return
    if table == "scenario":
        d[key] = 1
    elif table == "disturbance[0]":
        d["disturbance"][0][key] = 1
    else:
        d.setdefault(table, {})[key] = 1
    tmp = tmp_path_factory.mktemp("odd")
    code, err, out = _run_quiet(tmp, tomli_w.dumps(d))
    assert_refused(code, err, out, ["unknown key"])


def _run_quiet(tmp, text, engine="compiled"):
    import io
    import sys

    p = tmp / "case.toml"
    p.write_text(text, encoding="utf-8")
    out = tmp / "out"
    err_buf = io.StringIO()
    old = sys.stderr, sys.stdout
    sys.stderr, sys.stdout = err_buf, io.StringIO()
    try:
        code = main(["simulate", str(p), "--out", str(out), "--quiet", "--engine", engine])
    finally:
        sys.stderr, sys.stdout = old
    return code, err_buf.getvalue(), out


NON_TABLES = st.sampled_from(["backstepping", 1, 1.5, True, [], [1, 2], ["constant"], [[1]]])


@FUZZ
@given(table=st.sampled_from(["model", "plant", "controller", "reference", "disturbance", "sensors", "simulation"]),
       value=NON_TABLES)
def test_a_non_table_where_a_table_belongs_is_refused(tmp_path_factory, table, value):
    d = base()
    d[table] = value
    if table == "disturbance" and value == []:
        return  # no disturbance: valid
    tmp = tmp_path_factory.mktemp("nontable")
    code, err, out = _run_quiet(tmp, tomli_w.dumps(d))
    assert_refused(code, err, out, [table])


RAW_CASES = {
    "duplicate-key": ("[simulation]\nduration = 1.0\nduration = 2.0\n", "duration is given twice"),
    "duplicate-table": ("[model]\ngravity = 'up'\n[model]\ngravity = 'down'\n", "given twice"),
    "deep-nesting": ("x = " + "[" * 500 + "]" * 500 + "\n", "nested too deeply"),
    "empty": ("", "has no keys"),
    "comments-only": ("# nothing here\n\n# at all\n", "has no keys"),
    "not-utf8": (b"\xff\xfe[model]\n", "not a UTF-8 text file"),
    "huge-int": ("[simulation]\nduration = 1" + "0" * 400 + "\n", "simulation.duration"),
    "duration-1e308": ("[simulation]\nduration = 1e308\n", "simulation.duration"),
    "control-period-1e308": ("[simulation]\ncontrol_period = 1e308\n", "simulation.control_period"),
    "control-period-1e20": ("[simulation]\ncontrol_period = 1e20\n", "simulation.control_period"),
    "dt-denormal": ("[simulation]\ndt = 5e-324\n", "steps, more than"),
    "control-period-longer-than-run": ("[simulation]\nduration = 1.0\ncontrol_period = 2.0\ndt = 0.001\n", "longer than the run"),
    "initial-velocity": ("[simulation]\ninitial_state = [0, 0, 200, 0]\n", "above max_velocity"),
    "initial-state-string": ("[simulation]\ninitial_state = [0, 0, 0, 'x']\n", "simulation.initial_state[3]"),
    "initial-state-nested": ("[simulation]\ninitial_state = [0, 0, 0, [0]]\n", "simulation.initial_state[3]"),
    "initial-state-table": ("[simulation]\ninitial_state = {a = 1}\n", "simulation.initial_state"),
    "minjerk-tiny": ("[reference]\ntype = 'minimum-jerk'\nduration = 1e-200\n", "reference.duration"),
    "minjerk-huge": ("[reference]\ntype = 'minimum-jerk'\nduration = 1e200\n", "reference.duration"),
    "preset-list": ("[model]\npreset = ['paper']\n", "model.preset"),
    "type-table": ("[controller]\ntype = {a = 1}\n", "controller.type"),
    "gains-bools": ("[controller]\ntype = 'backstepping'\ngains = [true, true, true, true]\n", "controller.gains[0]"),
    "amplitude-strings": ("[reference]\ntype = 'sine'\namplitude = ['0.5', '0.5']\n", "reference.amplitude[0]"),
    "description-number": ("description = 3\n[controller]\ntype = 'none'\n", "description"),
    "inertia-absurd": ("[model]\nI2 = 1e308\n", "model.I2"),
    "key-with-newline": ('[controller]\ntype = "backstepping"\n"ga\\nins" = 1\n', "unknown key controller.'ga\\nins'"),
    "key-with-esc": ('[controller]\ntype = "backstepping"\n"\\u001b[31m" = 1\n', "unknown key controller."),
    # found by a black-box campaign against the CLI
    "frequency-overflows": ("[controller]\ntype = 'backstepping'\n[reference]\ntype = 'sine'\nfrequency = 1e308\n", "reference.frequency"),
    "log-every-2^64": ("[controller]\ntype = 'backstepping'\n[simulation]\nlog_every = 18446744073709551615\n", "simulation.log_every"),
    "denormal-mass": ("[controller]\ntype = 'backstepping'\n[model]\nm2 = 5e-324\n", "model.m2"),
    "load-frequency-overflows": ("[[disturbance]]\ntype = 'sine'\nfrequency = [1e300, 1]\n", "disturbance[0].frequency"),
    # red-team pass 3: suspicious values that ran silently (with null metrics, or for days)
    "initial-angle-1e6": ("[controller]\ntype = 'backstepping'\n[simulation]\ninitial_state = [1e6, 0, 0, 0]\n", "simulation.initial_state"),
    "initial-angle-degrees": ("[simulation]\ninitial_state = [0, -30, 0, 0]\n", "not degrees"),
    "steps-1e12": ("[controller]\ntype = 'pid'\n[simulation]\nduration = 1e9\ndt = 0.001\nlog_every = 100000\n", "1e+12 steps, more than"),
    "steps-2e9": ("[simulation]\nduration = 2e6\ndt = 0.001\nlog_every = 1000\n", "of computing"),
    "gait-period-tiny": ("[reference]\ntype = 'gait'\nperiod = 1e-6\n", "reference.period"),
    "gait-moment-period-tiny": ("[[disturbance]]\ntype = 'gait-moment'\nperiod = 0.01\n", "disturbance[0].period"),
    "shank-mass-1e300": ("[model]\nm2 = 1e300\n", "model.m2"),
    "thigh-20m": ("[model]\nL1 = 20.0\nr1 = 10.0\n", "model.L1"),
    "plant-shank-scaled-1e300": ("[plant]\nscale = { m2 = 1e300 }\n", "plant.m2"),
    "inertia-1e6": ("[plant]\nI1 = 1e6\n", "plant.I1"),
    "gravity-500": ("[model]\ng = 500\n", "model.g"),
    "reference-offset-1e6": ("[reference]\ntype = 'sine'\noffset = 1e6\n", "reference.offset"),
    "reference-peak-degrees": ("[reference]\ntype = 'sine'\noffset = 10\namplitude = 5\n", "offset"),
    "minjerk-end-degrees": ("[reference]\ntype = 'minimum-jerk'\nend = [0, 90]\n", "reference.end"),
}


@pytest.mark.parametrize("case", sorted(RAW_CASES))
def test_the_campaigns_minimal_inputs_are_refused(case, tmp_path, capsys):
    text, message = RAW_CASES[case]
    p = tmp_path / "case.toml"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    out = tmp_path / "out"
    code = main(["simulate", str(p), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert_refused(code, err, out, [message])


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    code, err, out = _run_quiet(tmp_path, "\ufeff" + tomli_w.dumps(base()))
    assert code == 0, err
    assert (out / "result.csv").exists()


def valid_value(spec):
    if isinstance(spec, Real):
        lo = spec.low if spec.low is not None else 0.1 if spec.positive else 0.0
        return st.floats(lo, min(5.0, spec.high) if spec.high is not None else 5.0)
    if isinstance(spec, Vector):
        lo = 0.1 if spec.positive else (0.0 if spec.nonnegative else -1.0)
        values = st.lists(st.floats(lo, 5.0 if spec.high is None else min(5.0, spec.high)), min_size=spec.n, max_size=spec.n)
        if spec.increasing:  # a range: distinct values in order
            values = values.filter(lambda v: len(set(v)) == len(v)).map(sorted)
        return values
    if isinstance(spec, Choice):
        return st.sampled_from(spec.options)
    if isinstance(spec, Flag):
        return st.booleans()
    if isinstance(spec, Integer):
        return st.integers(max(spec.low or 0, 1), min(spec.high or 100000, 100000))
    raise AssertionError(spec)


COMPONENT_TARGETS = [t for t in TARGETS if t[0] in ("controller", "reference", "disturbance", "sensors")
                     and not isinstance(t[3], Text) and not (t[0] == "reference" and t[1] == "csv")]


@pytest.mark.parametrize("engine", [
    "python",  # every file through the CLI's whole path on the interpreted loop: no compile per combination
    pytest.param("compiled", marks=pytest.mark.slow),  # the same files compiled: one engine per combination drawn
])
@VALID
@given(data=st.data())
def test_valid_files_from_the_schema_run(tmp_path_factory, data, engine):
    """Valid files drawn from the schema run through `kneelab simulate`: exit 0 (or 1, diverged and
    said so), no traceback, result.csv and a strict metrics.json. The interpreted engine runs the
    same loop and kernels as the compiled one (tests/test_python_engine.py: the same bits), so the
    default run checks the files' whole path without compiling an engine per combination; the slow
    set runs them compiled."""
    d = base()
    for _ in range(data.draw(st.integers(1, 3))):
        table, type_name, key, spec = data.draw(st.sampled_from(COMPONENT_TARGETS))
        if table == "reference" and type_name == "minimum-jerk" and key == "duration":
            continue
        if table in ("controller", "reference") and d[table]["type"] != type_name:
            d[table] = {"type": type_name}
        if table == "disturbance" and d["disturbance"][0]["type"] != type_name:
            d["disturbance"] = [{"type": type_name}]
        tgt = d["disturbance"][0] if table == "disturbance" else d[table]
        tgt[key] = data.draw(valid_value(spec))
    if d["reference"]["type"] == "gait" and d["reference"].get("dataset") == "gaitanalysistoolkit":
        d["reference"].pop("speed", None)  # speed classes are schwartz2008's
    if d["reference"]["type"] == "gait" and "speed_profile" not in d["reference"]:
        for k in ("seed", "stride_variability"):  # a walk's stride seed and variability apply with speed_profile only
            d["reference"].pop(k, None)
    if d["controller"].get("transitions") == "phase":  # the FSM switched on the phase needs its estimate
        if d["reference"]["type"] in ("gait", "csv"):
            d["controller"]["reference"] = "phase"
        else:
            d["controller"].pop("transitions")
    tmp = tmp_path_factory.mktemp("valid")
    code, err, out = _run_quiet(tmp, tomli_w.dumps(d), engine)
    assert code in (0, 1), err  # 1: the run diverged, said so, and still wrote its files
    assert "Traceback" not in err
    assert (out / "result.csv").exists() and (out / "metrics.json").exists()
    import json

    json.loads((out / "metrics.json").read_text())  # strict JSON


def test_the_fuzz_targets_cover_every_registered_key():
    keys = {(t[0], t[1], t[2]) for t in TARGETS}
    for kind in ("controller", "reference", "disturbance"):
        for name, cls in REGISTRY[kind].items():
            if cls.__module__.startswith("kneelab."):
                for f in spec_fields(cls):
                    assert (kind, name, f.name) in keys
    assert len(TARGETS) > 60 and np.all([isinstance(t[3], (Real, Vector, Choice, Flag, Integer, Text)) for t in TARGETS])
    assert kneelab.schema.types("controller")


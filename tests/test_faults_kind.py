"""Faults are a registered kind: each [[fault]] type is a frozen dataclass with param() fields,
resolved through the registry like a component (a user's class too, by name or class path), and
the Injector built on them delivers exactly what the closed-enum Injector delivered."""

import math
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kneelab
from kneelab.errors import ConfigError
from kneelab.runtime.faults import (FAULT_TYPES, HAS_MAGNITUDE, NEEDS_JOINT, Fault, Injector, Joint, check_fault,
                                    faults_from_tables, keys_tables, score, types_with)
from kneelab.schema import REGISTRY, ArgumentError, spec_fields

ROOT = Path(__file__).resolve().parents[1]


# -- the closed-enum Injector of before, kept here as the reference the registry's must match -----------
def _old_active(f, t, tick):
    if f.duration > 0:
        return f.time <= t < f.time + f.duration
    if f.type in ("stuck", "drift"):
        return t >= f.time
    return f.time <= t < f.time + tick


class OldInjector:
    def __init__(self, faults, tick, diff_v):
        self.faults, self.tick, self.diff_v = tuple(faults), tick, diff_v
        self._stuck, self._last = {}, None

    def apply(self, t, q, qd, qa):
        late = error = stale = False
        q, qd, qa = list(q), list(qd), list(qa)
        for i, f in enumerate(self.faults):
            if not _old_active(f, t, self.tick):
                continue
            j = (f.joint or 2) - 1
            if f.type == "nan":
                q[j] = math.nan
            elif f.type == "stuck":
                if i not in self._stuck:
                    self._stuck[i] = q[j] if self._last is None else self._last[1][j]
                q[j] = self._stuck[i]
                if self.diff_v:
                    qd[j] = 0.0
            elif f.type == "spike":
                q[j] += f.magnitude
            elif f.type == "drift":
                q[j] += f.magnitude * (t - f.time)
            elif f.type == "dropout":
                stale = self._last is not None
            elif f.type == "deadline-miss":
                late = True
            elif f.type == "controller-error":
                error = True
        if stale:
            ts, q, qd = self._last
            return ts, list(q), list(qd), qa, late, error
        self._last = (t, tuple(q), tuple(qd))
        return t, q, qd, qa, late, error


TICK = 0.002
times = st.integers(0, 40).map(lambda k: k * TICK)


@st.composite
def fault_lists(draw):
    out = []
    for _ in range(draw(st.integers(0, 4))):
        ftype = draw(st.sampled_from(FAULT_TYPES))
        kw = {"type": ftype, "time": draw(times), "duration": draw(st.sampled_from([0.0, TICK, 0.0101, 0.03]))}
        if ftype in NEEDS_JOINT:
            kw["joint"] = draw(st.sampled_from([1, 2]))
        if ftype in HAS_MAGNITUDE:
            kw["magnitude"] = draw(st.floats(-1.0, 1.0).filter(lambda m: m != 0.0))
        out.append(Fault(**kw))
    return out


def _same(a, b):
    """Equal, bit for bit, NaN included."""
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return type(a) is type(b) and a == b


@settings(max_examples=150, deadline=None)
@given(fault_lists(), st.booleans(), st.lists(st.tuples(*[st.floats(-2, 2)] * 6), min_size=50, max_size=50))
def test_the_registry_injector_delivers_what_the_closed_enum_one_did(faults, diff_v, samples):
    new, old = Injector(faults, TICK, diff_v), OldInjector(faults, TICK, diff_v)
    for k, s in enumerate(samples):
        t = k * TICK
        q, qd, qa = [s[0], s[1]], [s[2], s[3]], [s[4], s[5]]
        got, want = new.apply(t, q, qd, qa), old.apply(t, q, qd, qa)
        assert _same(list(got), list(want)), (k, faults, got, want)


def test_the_injector_acts_only_in_each_faults_window():
    spike = Fault(type="spike", time=0.004, duration=0.004, magnitude=0.5)
    inj = Injector([spike], TICK, False)
    q2 = [inj.apply(k * TICK, [0.0, 1.0], [0.0, 0.0], [0.0, 1.0])[1][1] for k in range(6)]
    assert q2 == [1.0, 1.0, 1.5, 1.5, 1.0, 1.0]
    stuck = Fault(type="stuck", time=0.004)  # duration 0: to the end
    inj = Injector([stuck], TICK, True)
    out = [inj.apply(k * TICK, [0.0, 0.1 * k], [0.0, 3.0], [0.0, 0.0]) for k in range(6)]
    assert [o[1][1] for o in out] == [0.0, 0.1, 0.1, 0.1, 0.1, 0.1] and [o[2][1] for o in out] == [3.0, 3.0, 0.0, 0.0, 0.0, 0.0]


# -- the kind ------------------------------------------------------------------------------------------
def test_every_built_in_fault_type_is_registered_and_reads_from_its_table():
    assert set(FAULT_TYPES) <= set(REGISTRY["fault"]) and len(FAULT_TYPES) == 7
    for name in FAULT_TYPES:
        cls = REGISTRY["fault"][name]
        assert issubclass(cls, Fault) and cls.kind == "fault" and cls.type_name == name
        f = faults_from_tables([{"type": name, "time": 0.5}], 10.0)[0]
        assert type(f) is cls and f.type == name and f.detection == name
        assert faults_from_tables([f.to_table()], 10.0) == (f,)
    assert types_with("joint") == NEEDS_JOINT == ("nan", "stuck", "spike", "drift")
    assert types_with("magnitude") == HAS_MAGNITUDE == ("spike", "drift")


def test_fault_called_with_a_type_builds_that_type_and_refuses_no_type():
    assert type(Fault(type="spike", time=1.0)).__name__ == "Spike"
    with pytest.raises(ArgumentError, match="needs type"):
        Fault(time=1.0)
    with pytest.raises(ConfigError, match="fault.type = 'melt' is unknown"):
        Fault(type="melt", time=1.0)
    with pytest.raises(ConfigError, match=r"Dropout\(\) has no key 'joint'"):
        Fault(type="dropout", time=1.0, joint=2)  # a dropout is not on one joint's reading


def test_a_fault_without_inject_or_outside_the_base_is_refused_when_it_is_made():
    @dataclass(frozen=True, eq=False)
    class Silent(Fault):
        """does nothing"""

    with pytest.raises(ConfigError, match=r"does not say what it does; define Silent.inject"):
        Silent(time=1.0)

    @dataclass(frozen=True, eq=False)
    class NotAFault(kneelab.disturbances.Disturbance):
        """a disturbance"""

    with pytest.raises(ConfigError, match="does not derive from kneelab.runtime.faults.Fault"):
        kneelab.register("fault", "test-not-a-fault")(NotAFault)
    assert "test-not-a-fault" not in REGISTRY["fault"]


def test_a_disturbance_named_as_a_fault_type_says_which_kind_it_is():
    with pytest.raises(ConfigError, match=r"Constant is a disturbance, not a fault; use it as a disturbance \(\[\[disturbance\]\]\)"):
        faults_from_tables([{"type": "kneelab.disturbances:Constant", "time": 1.0}], 10.0)


PLUGIN = '''
from dataclasses import dataclass
from kneelab.runtime.faults import Fault, Joint
from kneelab.schema import Real, param


@dataclass(frozen=True, eq=False)
class Offset(Fault):
    """A fixed offset on one joint's angle."""

    joint: int = param(2, Joint(), "the joint")
    offset: float = param(0.1, Real(unit="rad"), "added to the angle")
    detected_as = "spike"

    def inject(self, d, memory):
        d.q[self.joint - 1] += self.offset
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    (tmp_path / "kl_test_faults.py").write_text(textwrap.dedent(PLUGIN))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "kl_test_faults:Offset"
    sys.modules.pop("kl_test_faults", None)
    REGISTRY["fault"].pop("kl_test_faults:Offset", None)


def test_a_users_fault_class_by_class_path_reads_injects_scores_and_writes_back(plugin, tmp_path):
    (f,) = faults_from_tables([{"type": plugin, "time": 0.004, "offset": -0.25, "joint": 1}], 10.0)
    assert type(f).__name__ == "Offset" and f.offset == -0.25 and f.joint == 1 and f.type == plugin
    assert f.to_table() == {"type": plugin, "time": 0.004, "duration": 0.0, "joint": 1, "offset": -0.25}
    with pytest.raises(ConfigError, match=r"fault\[0\].offset = 'x' is not a number"):
        faults_from_tables([{"type": plugin, "time": 0.0, "offset": "x"}], 10.0)
    with pytest.raises(ConfigError, match=r"fault\[0\].magnitude: a kl_test_faults:Offset fault has no size"):
        faults_from_tables([{"type": plugin, "time": 0.0, "magnitude": 1.0}], 10.0)
    inj = Injector([f], TICK, False)
    q1 = [inj.apply(k * TICK, [1.0, 0.0], [0.0, 0.0], [1.0, 0.0])[1][0] for k in range(4)]
    assert q1 == [1.0, 1.0, 0.75, 1.0]  # one tick at t = 0.004
    Event = kneelab.runtime.Event
    ev = [Event(0.006, "spike", 1, 0.25, "safe-mode")]
    assert score([f], ev, TICK)["faults_detected"] == 1 and score([f], ev, TICK)["detection_latency_s"] == [pytest.approx(0.002)]
    # in a scenario file, and back from the resolved file
    text = (ROOT / "examples" / "scenarios" / "walk-knee-free.toml").read_text()
    p = tmp_path / "f.toml"
    p.write_text(text + f'\n[supervisor]\n[[fault]]\ntype = "{plugin}"\ntime = 1.0\noffset = 0.3\n')
    exp = kneelab.load_experiment(p)
    assert exp.faults[0].offset == 0.3
    back = tmp_path / "back.toml"
    back.write_text(kneelab.scenario_to_toml(exp))
    assert kneelab.load_experiment(back).faults == exp.faults


def test_the_docs_fault_tables_are_current():
    doc = (ROOT / "docs" / "scenario-files.md").read_text()
    block = doc.split("<!-- fault-keys -->\n")[1].split("<!-- /fault-keys -->")[0]
    assert block == keys_tables()
    for name in FAULT_TYPES:
        assert f'`type = "{name}"`' in block
        for f in spec_fields(REGISTRY["fault"][name]):
            assert f"| `{f.name}` |" in block


def test_joint_and_time_specs_refuse_what_the_old_checks_refused():
    for bad in (0, 3, True, 1.5, "2"):
        with pytest.raises(ConfigError, match="does not exist; use 1 \\(thigh\\) or 2 \\(knee/shank\\)"):
            Joint().check(bad, "fault.joint")
    for bad in (-1.0, math.inf, math.nan, True, "1", 10**400):
        with pytest.raises(ConfigError, match="must be a finite number of seconds >= 0"):
            faults_from_tables([{"type": "nan", "time": bad}], 10.0)
    with pytest.raises(ConfigError, match="outside the run"):
        faults_from_tables([{"type": "nan", "time": 10.0}], 10.0)


@pytest.mark.parametrize("name", FAULT_TYPES)
def test_every_built_in_fault_type_passes_the_fault_contract(name):
    passed = check_fault(REGISTRY["fault"][name])
    assert len(passed) == 4 and "the same twice" in passed[-1]


def test_the_fault_contract_catches_memory_kept_on_the_class_and_a_lossy_key():
    @kneelab.register("fault", "test-leaky")
    @dataclass(frozen=True, eq=False)
    class Leaky(Fault):
        """Remembers across runs (wrong)."""

        calls = [0]

        def inject(self, d, memory):
            self.calls[0] += 1
            d.q[1] += 1e-3 * self.calls[0]

    try:
        with pytest.raises(ConfigError, match="two runs of the same ticks delivered different samples"):
            check_fault(Leaky)
    finally:
        REGISTRY["fault"].pop("test-leaky")

    @dataclass(frozen=True, eq=False)
    class Unregistered(Fault):
        """Not registered."""

        def inject(self, d, memory):
            d.late = True

    with pytest.raises(ConfigError, match="it is not registered"):
        check_fault(Unregistered)


def test_check_component_checks_a_fault_type_with_the_fault_contract():
    """kneelab.check_component takes a fault type too (it has no kernel): the same passes as check_fault."""
    from kneelab.runtime.faults import StuckReading, check_fault

    assert kneelab.check_component(StuckReading) == check_fault(StuckReading)
    assert kneelab.check_component(StuckReading(time=0.5)) == check_fault(StuckReading(time=0.5))

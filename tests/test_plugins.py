"""Components from outside kneelab: ``type = "package.module:Class"`` and the ``kneelab.components``
entry points, in scenario files, the CLI and fresh processes (pickles, as Dask workers get them).

The plugin is a small package written into ``tmp_path`` with a ``*.dist-info`` folder (METADATA and
entry_points.txt), which ``importlib.metadata`` finds on ``PYTHONPATH`` as it finds an installed one.
"""

import json
import os
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kneelab
from kneelab import ConfigError
from kneelab.schema import ENTRY_POINT_GROUP, REGISTRY, from_table, to_table

PUSH = (1.5, -0.5)  #: the plugin's default load [N m]

PLUGIN = '''
"""A plugin package for kneelab's tests: two disturbances and a reference."""
from dataclasses import dataclass

import numpy as np
from numba import njit

import kneelab
from kneelab.disturbances import Disturbance
from kneelab.references import Reference
from kneelab.schema import Real, Vector, param


@dataclass(frozen=True, eq=False)
class Push(Disturbance):
    """F = value (not registered by this module: kneelab registers it when a file names it)."""

    value: np.ndarray = param({push!r}, Vector(unit="N m"), "load per joint")


@njit
def push_kernel(p, t, x):
    return p[0], p[1]


Push.kernel = push_kernel


@kneelab.register("disturbance", "demo-ramp")
@dataclass(frozen=True, eq=False)
class Ramp(Disturbance):
    """F = rate t (registered by this module, under its own name)."""

    rate: float = param(2.0, Real(unit="N m/s"), "slope")


RATE = Ramp.layout()["rate"].start


@njit
def ramp_kernel(p, t, x):
    return p[RATE] * t, 0.0


Ramp.kernel = ramp_kernel


@dataclass(frozen=True, eq=False)
class Hold(Reference):
    """q_d = angle, at rest."""

    angle: np.ndarray = param((0.2, 0.1), Vector(unit="rad"), "angles")


@njit
def hold_kernel(p, t):
    return p[0], p[1], 0.0, 0.0, 0.0, 0.0


Hold.kernel = hold_kernel


from kneelab.sensors import Sensors


@dataclass(frozen=True, eq=False)
class Biased(Sensors):
    """y = x + bias on the positions: a miscalibrated encoder (the velocities true)."""

    bias: np.ndarray = param((0.01, -0.02), Vector(unit="rad"), "position offset")


BIAS = Biased.layout()["bias"].start


@njit
def biased_kernel(p, s, rng, t, x, T):
    return x[0] + p[BIAS], x[1] + p[BIAS + 1], x[2], x[3]


Biased.kernel = biased_kernel
'''.format(push=PUSH)

ENTRY_POINTS = f"""[{ENTRY_POINT_GROUP}]
demo-push = kneelab_demo_plugin.loads:Push
demo-hold = kneelab_demo_plugin.loads:Hold
demo-ramp = kneelab_demo_plugin.loads:Ramp
demo-biased = kneelab_demo_plugin.loads:Biased
demo-broken = kneelab_demo_plugin.missing:Nothing
"""


@pytest.fixture()
def plugin(tmp_path):
    """The plugin package and its dist-info in ``tmp_path / "site"``; returns that folder."""
    site = tmp_path / "site"
    pkg = site / "kneelab_demo_plugin"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "loads.py").write_text(PLUGIN)
    info = site / "kneelab_demo_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: kneelab-demo-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    return site


def run_py(site, code, *args, cwd=None):
    """Run ``code`` in a fresh Python with ``site`` on PYTHONPATH; returns its stdout (it must exit 0)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *map(str, args)], env=env, cwd=cwd,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return p.stdout


SCENARIO = """name = "plugin-run"
[controller]
type = "backstepping"
form = "vector"
[reference]
type = "{ref}"
[[disturbance]]
type = "{dist}"
[simulation]
duration = 0.2
"""

LOAD_AND_RUN = """
import json, pickle, sys
import numpy as np
import kneelab
sc = kneelab.load_scenario(sys.argv[1])
r = kneelab.simulate(sc)
d = sc.disturbances[0]
with open(sys.argv[2], "wb") as fh:
    pickle.dump((sc, r.x, r.disturbance), fh)
print(json.dumps({"type": type(d).__name__, "type_name": d.type_name, "module": type(d).__module__,
                  "written": kneelab.schema.to_table(d)["type"], "F": r.disturbance[-1].tolist(),
                  "t_end": float(r.t[-1]), "q_ref": r.q_ref[0].tolist(), "success": bool(r.success)}))
"""

UNPICKLE_AND_RUN = """
import json, pickle, sys
import numpy as np
import kneelab
with open(sys.argv[1], "rb") as fh:
    sc, x, f = pickle.load(fh)
r = kneelab.simulate(sc)
d = sc.disturbances[0]
print(json.dumps({"same": bool(np.array_equal(r.x, x) and np.array_equal(r.disturbance, f)),
                  "type_name": d.type_name, "registered": kneelab.schema.REGISTRY["disturbance"].get(d.type_name) is type(d),
                  "written": kneelab.schema.to_table(d)["type"]}))
"""


@pytest.mark.parametrize("dist,ref", [("demo-push", "demo-hold"),
                                      ("kneelab_demo_plugin.loads:Push", "kneelab_demo_plugin.loads:Hold")])
def test_a_plugin_component_loads_by_entry_point_or_class_path_simulates_and_pickles_to_a_fresh_process(plugin, tmp_path, dist, ref):
    f = tmp_path / "plugin.toml"
    f.write_text(SCENARIO.format(dist=dist, ref=ref))
    out = json.loads(run_py(plugin, LOAD_AND_RUN, f, tmp_path / "sc.pkl"))
    assert out["success"] and out["t_end"] == pytest.approx(0.2)
    assert out["type"] == "Push" and out["module"] == "kneelab_demo_plugin.loads"
    assert out["F"] == list(PUSH)  # the plugin's kernel ran in the compiled engine
    assert out["q_ref"] == [0.2, 0.1]  # and the plugin's reference
    assert out["type_name"] == dist and out["written"] == dist  # registered under the name the file used
    # a fresh process (a Dask worker) unpickles the scenario, gets the class registered, and runs the same bits
    back = json.loads(run_py(plugin, UNPICKLE_AND_RUN, tmp_path / "sc.pkl"))
    assert back == {"same": True, "type_name": dist, "registered": True, "written": dist}


def test_a_class_path_to_a_class_its_module_registers_uses_that_class(plugin, tmp_path):
    f = tmp_path / "ramp.toml"
    f.write_text(SCENARIO.format(dist="kneelab_demo_plugin.loads:Ramp", ref="sine"))
    out = json.loads(run_py(plugin, LOAD_AND_RUN, f, tmp_path / "sc.pkl"))
    assert out["type"] == "Ramp" and out["type_name"] == "demo-ramp"
    assert out["written"] == "kneelab_demo_plugin.loads:Ramp"  # written back as the file named it: loads anywhere
    assert out["F"] == [pytest.approx(2.0 * 0.2), 0.0]
    back = json.loads(run_py(plugin, UNPICKLE_AND_RUN, tmp_path / "sc.pkl"))
    assert back["same"] and back["registered"] and back["type_name"] == "demo-ramp"


def test_the_cli_simulates_a_file_with_a_plugin_component(plugin, tmp_path):
    f = tmp_path / "plugin.toml"
    f.write_text(SCENARIO.format(dist="demo-push", ref="kneelab_demo_plugin.loads:Hold"))
    run_py(plugin, "import sys\nfrom kneelab.cli import main\nsys.exit(main(['simulate', sys.argv[1], '--out', sys.argv[2]]))",
           f, tmp_path / "out")
    data = np.genfromtxt(tmp_path / "out" / "result.csv", delimiter=",", names=True)
    assert np.all(data["F1"] == PUSH[0]) and np.all(data["F2"] == PUSH[1])
    assert np.allclose(data["q1_ref"], 0.2) and np.allclose(data["q2_ref"], 0.1)
    written = (tmp_path / "out" / "scenario.toml").read_text()
    assert 'type = "demo-push"' in written and 'type = "kneelab_demo_plugin.loads:Hold"' in written
    # the resolved scenario the CLI wrote loads again in a fresh process
    again = json.loads(run_py(plugin, LOAD_AND_RUN, tmp_path / "out" / "scenario.toml", tmp_path / "sc2.pkl"))
    assert again["F"] == list(PUSH) and again["q_ref"] == [0.2, 0.1]


def test_entry_points_are_listed_when_a_type_is_unknown_and_a_broken_or_wrong_kind_one_is_one_line(plugin):
    code = """
    import kneelab
    from kneelab.schema import from_table
    for kind, t in (("disturbance", "demo-pusj"), ("disturbance", "demo-broken"), ("reference", "demo-push")):
        try:
            from_table(kind, {"type": t})
        except kneelab.ConfigError as e:
            print(str(e).replace("\\n", " "))
    """
    unknown, broken, wrong = run_py(plugin, code).strip().splitlines()
    assert "disturbance.type = 'demo-pusj' is unknown; use one of" in unknown
    assert "'demo-push'" in unknown and "'demo-ramp'" in unknown and "did you mean 'demo-push'" in unknown
    assert "'demo-hold'" not in unknown  # a reference is not listed among the disturbances
    assert "package.module:Class" in unknown
    assert "demo-broken" in broken and "does not load" in broken and "ModuleNotFoundError" in broken
    assert "Push is a disturbance, not a reference" in wrong and "[[disturbance]]" in wrong


# -- class paths in this process: the one-line errors ------------------------------------------------------

@pytest.mark.parametrize("t,words", [
    ("no_such_pkg_xyz.mod:Thing", ["module 'no_such_pkg_xyz.mod' is not found", "PYTHONPATH"]),
    ("kneelab.disturbances:Constnt", ["has no attribute 'Constnt'", "did you mean 'Constant'"]),
    ("kneelab.references:Sine", ["Sine is a reference, not a disturbance", "[reference]"]),
    ("kneelab.schema:param", ["is not a kneelab component", "kneelab.disturbances.Disturbance"]),
    ("kneelab.model:TwoLinkLeg", ["the class TwoLinkLeg is not a kneelab component"]),
    ("kneelab.disturbances:", ["is not a class path", "package.module:Class"]),
])
def test_a_bad_class_path_is_one_line_naming_it_and_the_fix(t, words):
    with pytest.raises(ConfigError) as e:
        from_table("disturbance", {"type": t}, "disturbance[0]")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"disturbance[0].type = {t!r}")
    for w in words:
        assert w in msg


def test_a_class_path_to_a_builtin_is_that_builtin_and_leaves_its_name_alone():
    d = from_table("disturbance", {"type": "kneelab.disturbances:Constant", "value": [1.0, 2.0]})
    assert type(d) is kneelab.disturbances.Constant and d.value.tolist() == [1.0, 2.0]
    assert to_table(d)["type"] == "constant"
    assert "kneelab.disturbances:Constant" not in REGISTRY["disturbance"]  # no alias: the docs' tables list each built-in once
    assert "kneelab.disturbances:Constant" not in kneelab.keydocs.markdown_tables()


def test_a_module_that_fails_on_import_is_one_line(tmp_path, monkeypatch):
    (tmp_path / "kneelab_bad_plugin_xyz.py").write_text("raise RuntimeError('broken on purpose')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError, match=r"importing module 'kneelab_bad_plugin_xyz' failed with RuntimeError: broken on purpose"):
        from_table("disturbance", {"type": "kneelab_bad_plugin_xyz:Thing"})


def test_an_unregistered_class_named_by_path_is_checked_and_registered_under_the_path(tmp_path, monkeypatch):
    (tmp_path / "kneelab_inproc_plugin.py").write_text(textwrap.dedent('''
        from dataclasses import dataclass
        import numpy as np
        from numba import njit
        from kneelab.disturbances import Disturbance
        from kneelab.schema import Vector, param

        @dataclass(frozen=True, eq=False)
        class Push(Disturbance):
            value: np.ndarray = param(1.0, Vector(unit="N m"), "load")

        @njit
        def push_kernel(p, t, x):
            return p[0], 2.0 * p[1]

        Push.kernel = push_kernel

        @dataclass(frozen=True)
        class EqTrue(Disturbance):
            value: np.ndarray = param(1.0, Vector(unit="N m"), "load")
        '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    t = "kneelab_inproc_plugin:Push"
    d = from_table("disturbance", {"type": t, "value": [0.5, 0.25]})
    assert REGISTRY["disturbance"][t] is type(d) and d.type_name == t
    assert d(0.0, [0, 0, 0, 0]).tolist() == [0.5, 0.5]
    assert from_table("disturbance", to_table(d)) == d
    copy = pickle.loads(pickle.dumps(d))
    assert type(copy) is type(d) and copy == d
    # the contract is checked when the file names the class, as at register()
    with pytest.raises(ConfigError, match=r"EqTrue is a dataclass with eq=True.*eq=False"):
        from_table("disturbance", {"type": "kneelab_inproc_plugin:EqTrue"})


# -- the contract, checked at register() and at kernel assignment --------------------------------------------

from dataclasses import dataclass  # noqa: E402

from numba import njit  # noqa: E402

from kneelab.disturbances import Disturbance  # noqa: E402
from kneelab.references import Reference  # noqa: E402
from kneelab.schema import Real, Vector, param  # noqa: E402


@njit
def _dist_ok(p, t, x):
    return p[0], p[1]


def _dist_py(p, t, x):
    return p[0], p[1]


@njit
def _two_args(p, t):
    return p[0], p[1]


def test_a_class_without_dataclass_is_named_with_the_fix():
    class NoDataclass(Disturbance):
        value = param(1.0, Vector(), "load")

    with pytest.raises(ConfigError, match=r"^NoDataclass is not a dataclass: decorate it with @dataclass\(frozen=True, eq=False\)"):
        kneelab.register("disturbance", "test-no-dataclass")(NoDataclass)
    assert "test-no-dataclass" not in REGISTRY["disturbance"]


def test_a_class_that_is_not_frozen_is_named_with_the_fix():
    with pytest.raises(ConfigError, match=r"^NotFrozen is not frozen: decorate it with @dataclass\(frozen=True, eq=False\)"):
        @kneelab.register("disturbance", "test-not-frozen")
        @dataclass(eq=False)
        class NotFrozen(Disturbance):
            value: np.ndarray = param(1.0, Vector(), "load")


def test_eq_true_is_named_with_the_fix_before_numpy_says_truth_value_is_ambiguous():
    with pytest.raises(ConfigError, match=r"^EqTrue is a dataclass with eq=True, .*'truth value is ambiguous'.*eq=False"):
        @kneelab.register("disturbance", "test-eq-true")
        @dataclass(frozen=True)
        class EqTrue(Disturbance):
            value: np.ndarray = param(1.0, Vector(), "load")


def test_a_plain_field_is_named_with_the_fix_instead_of_silently_not_being_a_toml_key():
    with pytest.raises(ConfigError, match=r"^Plain\.gain is a plain dataclass field, so it would not be a TOML key: "
                                          r"make it with kneelab\.schema\.param"):
        @kneelab.register("disturbance", "test-plain-field")
        @dataclass(frozen=True, eq=False)
        class Plain(Disturbance):
            value: np.ndarray = param(1.0, Vector(), "load")
            gain: float = 1.0


def test_private_classvar_and_non_init_fields_are_not_keys_and_allowed():
    from dataclasses import field
    from typing import ClassVar

    @kneelab.register("disturbance", "test-extra-fields")
    @dataclass(frozen=True, eq=False)
    class Extra(Disturbance):
        value: np.ndarray = param(1.0, Vector(), "load")
        _cache: object = None
        table: ClassVar[tuple] = (1, 2)
        derived: float = field(default=0.0, init=False)

    assert [f for f in to_table(Extra())] == ["type", "value"]


def test_a_class_of_the_wrong_base_is_named_with_the_fix():
    with pytest.raises(ConfigError, match=r"^NotADist is registered as a disturbance but does not derive from "
                                          r"kneelab\.disturbances\.Disturbance; write class NotADist\(kneelab\.disturbances\.Disturbance\)"):
        @kneelab.register("disturbance", "test-wrong-base")
        @dataclass(frozen=True, eq=False)
        class NotADist(Reference):
            pass


def test_a_kernel_that_is_not_njit_is_named_when_assigned_and_at_register():
    @kneelab.register("disturbance", "test-py-kernel")
    @dataclass(frozen=True, eq=False)
    class PyKernel(Disturbance):
        value: np.ndarray = param(1.0, Vector(), "load")

    with pytest.raises(ConfigError, match=r"^PyKernel\.kernel = <function _dist_py.*> is not a numba @njit function; "
                                          r"decorate it with @numba\.njit \(a disturbance kernel is dist\(p, t, x\) -> \(F1, F2\)\)"):
        PyKernel.kernel = _dist_py
    assert PyKernel.kernel is None  # refused: not set
    with pytest.raises(ConfigError, match=r"^InBody\.kernel = .* is not a numba @njit function"):
        @kneelab.register("disturbance", "test-py-kernel-body")
        @dataclass(frozen=True, eq=False)
        class InBody(Disturbance):
            kernel = _dist_py


def test_a_kernel_of_the_wrong_arity_is_one_sentence_not_a_70_line_typing_error():
    @kneelab.register("disturbance", "test-arity")
    @dataclass(frozen=True, eq=False)
    class Arity(Disturbance):
        value: np.ndarray = param(1.0, Vector(), "load")

    with pytest.raises(ConfigError) as e:
        Arity.kernel = _two_args
    assert str(e.value) == ("Arity.kernel _two_args(p, t) does not take the 3 arguments of a disturbance kernel; "
                            "write it as dist(p, t, x) -> (F1, F2)")
    Arity.kernel = _dist_ok  # the right one is taken
    assert Arity(value=(3.0, 4.0))(0.0, [0, 0, 0, 0]).tolist() == [3.0, 4.0]


BASES = {"controller": kneelab.Controller, "reference": Reference, "disturbance": Disturbance, "sensors": kneelab.Sensors}
ARITY = {"controller": 7, "reference": 2, "disturbance": 3, "sensors": 6}  # docs/architecture.md, Kernel signatures


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(sorted(BASES)), n=st.integers(0, 9), defaults=st.integers(0, 3))
def test_a_kernel_is_taken_exactly_when_it_can_be_called_with_its_kinds_arguments(kind, n, defaults):
    """n parameters, the last ``defaults`` of them with defaults: callable with the kind's arguments
    exactly when n - defaults <= arity <= n."""
    defaults = min(defaults, n)
    params = [f"a{i}" for i in range(n - defaults)] + [f"a{i}=0.0" for i in range(n - defaults, n)]
    ns = {}
    exec(f"def k({', '.join(params)}):\n    return 0.0\n", ns)
    kernel = njit(ns["k"])
    cls = dataclass(frozen=True, eq=False)(type(f"Test{kind.title()}", (BASES[kind],), {}))
    if n - defaults <= ARITY[kind] <= n:
        cls.kernel = kernel
        assert cls.kernel is kernel
    else:
        with pytest.raises(ConfigError, match=rf"^Test{kind.title()}\.kernel k\(.*\) does not take the {ARITY[kind]} arguments "
                                              rf"of a {kind} kernel; write it as "):
            cls.kernel = kernel
        assert cls.kernel is not kernel


def test_a_missing_kernel_at_use_time_names_the_class_and_the_assignment():
    @kneelab.register("disturbance", "test-no-kernel")
    @dataclass(frozen=True, eq=False)
    class NoKernel(Disturbance):
        value: np.ndarray = param(1.0, Vector(), "load")

    with pytest.raises(ConfigError, match=r"NoKernel has no kernel; set NoKernel\.kernel = <@njit function>"):
        kneelab.scenarios.paper("bc").replace(duration=0.01, disturbances=(NoKernel(),))  # named when the run is built
    with pytest.raises(ConfigError, match=r"NoKernel has no kernel; set NoKernel\.kernel = <@njit function>"):
        NoKernel()(0.0, [0, 0, 0, 0])


# -- the typed compile: check_component and the engine ---------------------------------------------------------

def _dist_class(name, kernel):
    cls = dataclass(frozen=True, eq=False)(type(name, (Disturbance,), {
        "__annotations__": {"value": np.ndarray}, "value": param(1.0, Vector(), "load")}))
    kneelab.register("disturbance", f"test-{name.lower()}")(cls)
    cls.kernel = kernel
    return cls


@njit
def _untypable(p, t, x):
    return p[0] + x.foo, 0.0


@njit
def _three(p, t, x):
    return p[0], p[1], 0.0


@njit
def _ints(p, t, x):
    return p[0], 0


def test_check_component_turns_a_typing_error_into_one_sentence():
    cls = _dist_class("MyDist", _untypable)
    with pytest.raises(ConfigError) as e:
        kneelab.check_component(cls)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith("the kernel of MyDist does not compile for (p, t, x) = (float64 array, float64, 4-tuple of float64): "
                          "Unknown attribute 'foo' of type UniTuple(float64 x 4) (")
    assert "test_plugins.py, line" in msg and "fix the kernel" in msg


def test_the_engine_turns_a_typing_error_into_a_config_error_naming_the_component():
    cls = _dist_class("EngineDist", _untypable)
    sc = kneelab.scenarios.paper("bc").replace(duration=0.01, disturbances=(cls(),))
    with pytest.raises(ConfigError, match=r"^the kernel of EngineDist does not compile for \(p, t, x\).*Unknown attribute 'foo'"):
        kneelab.simulate(sc)


def test_a_kernel_returning_the_wrong_number_of_values_is_named_not_an_index_error():
    cls = _dist_class("ThreeValues", _three)
    with pytest.raises(ConfigError, match=r"^the kernel of ThreeValues returns 3 values .*returns the tuple \(F1, F2\): return 2 floats"):
        kneelab.check_component(cls)
    with pytest.raises(ConfigError, match=r"^the kernel of ThreeValues returned 3 values; a disturbance kernel returns the tuple \(F1, F2\)"):
        cls()(0.0, [0, 0, 0, 0])
    sc = kneelab.scenarios.paper("bc").replace(duration=0.01, disturbances=(cls(),))
    with pytest.raises(ConfigError, match=r"^the kernel of ThreeValues returns 3 values"):
        kneelab.simulate(sc)


def test_a_controller_kernel_with_three_values_is_named_by_step():
    @njit
    def three(p, s, t, y, r, Tc, lim):
        return 0.0, 0.0, 0.0

    cls = dataclass(frozen=True, eq=False)(type("ThreeTorques", (kneelab.Controller,), {}))
    cls.kernel = three
    with pytest.raises(ConfigError, match=r"^the kernel of ThreeTorques returned 3 values; a controller kernel returns the tuple "
                                          r"\(tau1, tau2, b12, b21\)"):
        cls(model=kneelab.TwoLinkLeg()).step(0.0, (0, 0, 0, 0), (0,) * 6, (), 1e-3)


def test_check_controller_gives_the_typing_error_in_one_sentence_too():
    @njit
    def untypable(p, s, t, y, r, Tc, lim):
        return y.foo, 0.0, 0.0, 0.0

    cls = kneelab.register("controller", "test-untypable")(dataclass(frozen=True, eq=False)(type("Untypable", (kneelab.Controller,), {})))
    cls.kernel = untypable
    with pytest.raises(ConfigError, match=r"^the kernel of Untypable does not compile for \(p, s, t, y, r, T, limit\) = "
                                          r"\(float64 array, float64 array, float64, 4-tuple of float64, 6-tuple of float64, "
                                          r"float64, float64\): Unknown attribute 'foo'"):
        kneelab.check_controller(cls)


def test_a_kernel_returning_integers_is_told_to_return_floats():
    cls = _dist_class("IntDist", _ints)
    with pytest.raises(ConfigError, match=r"^the kernel of IntDist returns F2 as Literal\[int\]\(0\), not float64; "
                                          r"return 2 floats \(write 0\.0, not 0\)"):
        kneelab.check_component(cls)


def test_check_component_catches_a_non_deterministic_kernel():
    from numba import njit as _nj

    @_nj
    def noisy(p, t, x):
        return np.random.standard_normal(), 0.0

    cls = _dist_class("Noisy", noisy)
    with pytest.raises(ConfigError, match=r"check_component\(Noisy\): two identical runs differ"):
        kneelab.check_component(cls)


def test_check_component_refuses_what_is_not_a_component():
    with pytest.raises(ConfigError, match=r"check_component\(TwoLinkLeg\): it is not a component class of any kind"):
        kneelab.check_component(kneelab.TwoLinkLeg)
    assert kneelab.check.check_component is kneelab.check_component


def _builtins():
    out = [(kind, name) for kind in ("controller", "reference", "disturbance")
           for name, cls in REGISTRY[kind].items() if cls.__module__.startswith("kneelab.")]
    return out + [("sensors", "sensors")]


@pytest.mark.parametrize("kind,name", _builtins())
def test_check_component_passes_on_every_builtin_of_every_kind(kind, name, tmp_path):
    if kind == "sensors":
        target = kneelab.Sensors
    elif name == "csv":  # needs a file: one gait cycle
        pct = np.linspace(0.0, 100.0, 51)
        rows = [f"{p:g},{20 * np.cos(2 * np.pi * p / 100):.6f},{30 + 25 * np.sin(2 * np.pi * p / 100):.6f}" for p in pct]
        (tmp_path / "c.csv").write_text("percent,hip_deg,knee_deg\n" + "\n".join(rows) + "\n")
        target = REGISTRY[kind][name](path=str(tmp_path / "c.csv"))
    else:
        target = REGISTRY[kind][name]
    passed = kneelab.check_component(target)
    assert any("compiles for" in p for p in passed)
    assert any("deterministic" in p for p in passed)


def test_check_component_passes_on_noisy_sensors():
    passed = kneelab.check_component(kneelab.Sensors(position_noise=1e-3, velocity="measured", velocity_noise=1e-2))
    assert passed[-1] == "a short run with it completes with finite numbers and is deterministic"


def _call_arity(source, name):
    """The number of top-level arguments of the first call ``name(...)`` in ``source``."""
    i = source.index(name + "(") + len(name) + 1
    depth, n = 0, 1
    while depth >= 0:
        c = source[i]
        depth += c in "([{"
        depth -= c in ")]}"
        n += c == "," and depth == 0
        i += 1
    return n


def test_the_declared_signatures_are_the_ones_the_engine_calls():
    """KERNEL_SIGNATURES (what register() and check_component check) against the loop's calls."""
    from kneelab.engine import codegen, template
    from kneelab.schema import KERNEL_SIGNATURES

    src = template.SOURCE
    assert _call_arity(src, "CTRL") == len(KERNEL_SIGNATURES["controller"].params)
    assert _call_arity(src, "REF") == len(KERNEL_SIGNATURES["reference"].params)
    assert _call_arity(src, "SENS") == len(KERNEL_SIGNATURES["sensors"].params)
    dist = codegen._expand_dist("    f1, f2 = DIST(t, x1, x2, v1, v2)", 1)
    assert _call_arity(dist, "D0") == len(KERNEL_SIGNATURES["disturbance"].params)
    assert "t1, t2, b12, b21 = CTRL(" in src and "y1, y2, y3, y4 = SENS(" in src and "dist_a, dist_b = D0(" in dist


def _ctrl_class(name, kernel):
    cls = dataclass(frozen=True, eq=False)(type(name, (kneelab.Controller,), {
        "state_names": ("a",), "initial_state": lambda self: np.zeros(1)}))
    kneelab.register("controller", f"test-{name.lower()}")(cls)
    cls.kernel = kernel
    return cls


@njit
def _writes_out_of_bounds(p, s, t, y, r, Tc, lim):
    for i in range(1000):  # compiled, this overwrites the heap: the process would crash
        s[i + 10_000] = 1e300
    return 0.0, 0.0, 0.0, 0.0


@njit
def _raises_later(p, s, t, y, r, Tc, lim):
    if t > 0.2:
        raise ValueError("gain schedule out of range")
    return -50.0 * (y[0] - r[0]) - 5.0 * y[2], -50.0 * (y[1] - r[1]) - 5.0 * y[3], 0.0, 0.0


@njit
def _dist_out_of_bounds(p, t, x):
    return p[0] + p[5000], 0.0


def test_check_controller_catches_an_out_of_bounds_kernel_before_compiled_code_runs_it():
    """Run in this process: were the compiled kernel called first, the process would crash."""
    cls = _ctrl_class("OutOfBounds", _writes_out_of_bounds)
    with pytest.raises(ConfigError, match=r"^check_controller\(OutOfBounds\): its kernel raised IndexError: index 10000 is "
                                          r"out of bounds .* \(at test_plugins.py:\d+\) in the interpreted engine"):
        kneelab.check_controller(cls)
    with pytest.raises(ConfigError, match=r"^check_component\(Dist_oob\): its kernel raised IndexError"):
        kneelab.check_component(_dist_class("Dist_oob", _dist_out_of_bounds))


def test_a_kernel_that_raises_in_a_compiled_run_is_one_config_error_of_the_check():
    cls = _ctrl_class("RaisesLater", _raises_later)
    with pytest.raises(ConfigError, match=r"^check_controller\(RaisesLater\): its kernel raised ValueError: gain schedule out of "
                                          r"range in a compiled run; run it with kneelab.simulate\(scenario, engine='python'\)"):
        kneelab.check_controller(cls)


SENSED = """
import json, sys
import numpy as np
import kneelab
from kneelab.cli import main
sc = kneelab.load_scenario(sys.argv[1])
r = kneelab.simulate(sc)
code = main(["simulate", sys.argv[1], "--out", sys.argv[2], "--quiet"])
back = kneelab.load_scenario(sys.argv[2] + "/scenario.toml")
print(json.dumps({"code": code, "type": type(sc.sensors).__name__, "offset": (r.measured[:, :2] - r.q).tolist(),
                  "vel": bool(np.array_equal(r.measured[:, 2:], r.qd)), "written": kneelab.schema.to_table(sc.sensors)["type"],
                  "back": type(back.sensors).__name__, "same": bool(back.sensors == sc.sensors)}))
"""


@pytest.mark.parametrize("t", ["demo-biased", "kneelab_demo_plugin.loads:Biased"])
def test_a_users_sensor_model_is_a_component_a_file_names_by_type(plugin, tmp_path, t):
    """[sensors] type = an entry point or a class path: the plugin's kernel measures in the compiled
    engine, the CLI runs it, and the resolved scenario.toml names it and reads back equal."""
    f = tmp_path / "sensed.toml"
    f.write_text(SCENARIO.format(dist="demo-push", ref="sine") + f'[sensors]\ntype = "{t}"\nbias = [0.03, -0.04]\n')
    out = json.loads(run_py(plugin, SENSED, f, tmp_path / "out").splitlines()[-1])
    assert out["code"] == 0 and out["type"] == "Biased" and out["back"] == "Biased" and out["same"]
    np.testing.assert_allclose(np.array(out["offset"]), np.tile([0.03, -0.04], (len(out["offset"]), 1)), atol=1e-12)
    assert out["vel"] and out["written"] == t


def test_the_builtin_sensors_are_the_registered_default_and_written_without_a_type(tmp_path):
    assert REGISTRY["sensors"]["sensors"] is kneelab.Sensors
    sc = kneelab.load_scenario(__import__("pathlib").Path(__file__).resolve().parents[1] / "examples/scenarios/walk-knee-free.toml")
    assert type(sc.sensors) is kneelab.Sensors and "[sensors]\nposition_noise" in kneelab.scenario_to_toml(sc)
    p = tmp_path / "s.toml"
    p.write_text('[controller]\ntype = "backstepping"\n[sensors]\ntype = "nope"\n')
    with pytest.raises(ConfigError, match=r"sensors.type"):
        kneelab.load_scenario(p)


def _const_controller(c, name):
    """A controller class from a factory: its kernel returns the closure's constant ``c``."""
    @njit
    def const_kernel(p, s, t, y, r, Tc, lim):
        return c, c, 0.0, 0.0

    cls = kneelab.register("controller", name)(dataclass(frozen=True, eq=False)(type("Const", (kneelab.Controller,), {})))
    cls.kernel = const_kernel
    return cls


def test_two_kernels_from_one_factory_each_run_their_own_compiled_engine():
    """Same module, name and source, other closure values: each gets a key and an engine of its
    own (before, the second ran the first's compiled code), in either order."""
    from kneelab.engine.codegen import kernel_key

    A, B = _const_controller(0.0, "test-const-a"), _const_controller(5.0, "test-const-b")
    assert kernel_key(A.kernel, "controller") != kernel_key(B.kernel, "controller")
    assert kernel_key(A.kernel, "controller") == kernel_key(A.kernel, "controller")
    base = kneelab.scenarios.paper("bc").replace(duration=0.05)
    for cls, want in ((B, 5.0), (A, 0.0), (B, 5.0)):
        r = kneelab.simulate(base.replace(controller=cls()), throw=False)
        np.testing.assert_array_equal(r.tau[:, 0], want)
        b = kneelab.simulate_batch(base.replace(controller=cls()), seeds=[1, 2])
        np.testing.assert_array_equal(b.rms_torque, np.full((2, 2), want))


def test_a_kernel_that_raises_inside_simulate_or_a_batch_is_one_config_error_naming_it():
    """Compiled, the exception reaches Python through numba (from a parallel batch as a
    SystemError): one ConfigError naming the exception and the user's component; the interpreted
    engine lets the kernel's own exception through, traceback and all."""
    cls = _ctrl_class("RaisesInRun", _raises_later)
    sc = kneelab.scenarios.paper("bc").replace(controller=cls(), duration=0.5)
    want = r"^paper-bc: a kernel raised ValueError: gain schedule out of range during the run \(the kernels of RaisesInRun\)"
    with pytest.raises(ConfigError, match=want):
        kneelab.simulate(sc)
    with pytest.raises(ConfigError, match=want):
        kneelab.simulate_batch(sc, seeds=[1, 2, 3])
    with pytest.raises(ValueError, match="gain schedule out of range"):
        kneelab.simulate(sc, engine="python")

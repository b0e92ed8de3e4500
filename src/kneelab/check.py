"""The contract every component meets (as Gymnasium's ``check_env``): :func:`check_component` for
every kind (controller, reference, disturbance, sensors), :func:`check_controller` for the
controllers' own checks.

The test suite runs them on every built-in; run them on your own component before you trust a
comparison. Each raises :class:`~kneelab.errors.ConfigError` naming the first check that failed
(one sentence naming the class and the fix), and returns the list of checks that passed.
"""

from __future__ import annotations

import contextlib

import numpy as np

from .contract import compile_kernel, engine_error, exception_text  # noqa: F401  (kneelab.check.compile_kernel, as before)
from .errors import ConfigError, SimulationError
from .schema import KERNEL_SIGNATURES, KINDS, REGISTRY, check_class, from_table, spec_fields, to_table
from .text import class_label


def _fail(name, what):
    raise ConfigError(f"check_controller({name}): {what}")


def check_controller(controller, scenario=None, duration: float = 0.5) -> list[str]:
    """Check a controller class or instance against the contract (``docs/architecture.md``):

    1. its defaults are valid (the class builds with no arguments);
    2. it is registered, and its TOML table round-trips losslessly;
    3. an unknown key is refused with a ConfigError;
    4. a short run on the interpreted engine (Python checks every index) raises nothing, before
       any compiled code runs the kernel; its state is a float64 vector as long as
       ``state_names``, and its kernel keeps it so;
    5. its kernel returns four finite numbers;
    6. a run is deterministic (the same bits twice) and the batch engine gives the same metrics;
    7. the compiled and the interpreted engine agree (same kernel, same loop).

    ``scenario`` (default: the paper's, cut to ``duration`` s) is where 4-7 run.
    """
    from .controllers import Controller
    from .engine import simulate, simulate_batch
    from .scenarios import paper

    passed = []
    cls = controller if isinstance(controller, type) else type(controller)
    name = getattr(cls, "__name__", repr(cls))
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        _fail(name, "not a subclass of kneelab.Controller")
    _contract(cls, "controller")  # the class and its kernel typed for the controller signature (check_component lists it)
    try:
        default = cls()
    except Exception as exc:  # the check reports any failure of the user's class
        _fail(name, f"its defaults are not valid: {exc}")
    passed.append("defaults are valid")
    ctrl = default if isinstance(controller, type) else controller
    if REGISTRY["controller"].get(cls.type_name) is not cls:
        _fail(name, "it is not registered: decorate the class with @kneelab.register('controller', 'your-name')")
    table = to_table(ctrl)
    back = from_table("controller", table)
    if back != ctrl.replace(model=None) and back.bind(ctrl.model) != ctrl:
        _fail(name, f"the TOML round-trip lost data: {table} read back as {back!r}")
    passed.append("TOML round-trip is lossless")
    try:
        from_table("controller", {**table, "no_such_key_xyz": 1})
    except ConfigError:
        passed.append("an unknown key is refused")
    else:
        _fail(name, "an unknown key was accepted")
    keys = [f.name for f in spec_fields(cls)]
    if len(set(keys)) != len(keys):
        _fail(name, "two fields share a name")

    from ._validate import scalar
    from .scenario import Scenario
    from .text import brief

    if scenario is not None and not isinstance(scenario, Scenario):
        hint = " (a file: kneelab.load_scenario(path); a built-in: kneelab.scenarios.get(name))" if isinstance(scenario, str) else ""
        _fail(name, f"scenario = {brief(scenario, 40)} is not a kneelab.Scenario{hint}; pass a Scenario or None (the paper's)")
    try:
        duration = scalar(duration, "duration", positive=True, high=1e4)
    except ConfigError as exc:
        _fail(name, f"{exc} [s] (the length of the default scenario's runs)")
    sc = scenario if scenario is not None else paper("bc").replace(duration=duration)
    sc = sc.replace(controller=ctrl, name=f"check-{cls.type_name}")
    c = sc.controller
    rp = _interpreted_first(f"check_controller({name})", sc)
    s0 = np.asarray(c.initial_state())
    if s0.dtype != np.float64 or s0.ndim != 1 or s0.shape[0] != len(cls.state_names):
        _fail(name, f"initial_state() must be a float64 vector of len(state_names) = {len(cls.state_names)}, got {s0.dtype} {s0.shape}")
    with _compiled(f"check_controller({name})"):
        out = c.step(0.0, sc.x0(), sc.reference(0.0), s0, sc.control_period, sc.torque_limit)
    if out.state.shape != s0.shape:
        _fail(name, f"the kernel changed the state's shape from {s0.shape} to {out.state.shape}")
    if not np.all(np.isfinite(out.tau)):
        _fail(name, f"the kernel returned a non-finite torque {out.tau} at t = 0")
    passed.append("state shape and dtype are right; the kernel returns finite numbers")
    with _compiled(f"check_controller({name})"):
        r1 = simulate(sc, throw=False)
        r2 = simulate(sc, throw=False)
        b = simulate_batch(sc, seeds=[sc.seed])
        rc = simulate(sc.replace(duration=min(sc.duration, 0.05)), throw=False)
    if not (np.array_equal(r1.x, r2.x) and np.array_equal(r1.tau, r2.tau) and np.array_equal(r1.controller_state, r2.controller_state)):
        _fail(name, "two identical runs differ: the kernel must depend only on its arguments and state")
    if r1.success != bool(b.success[0]) or (r1.success and not np.array_equal(b.rms_error[0], r1.stats["rms_error"])):
        _fail(name, "the batch engine's run differs from simulate()'s")
    passed.append("runs are deterministic and the batch agrees")
    if rp.x.shape != rc.x.shape or not np.allclose(rp.x, rc.x, rtol=0, atol=1e-9):
        _fail(name, "the compiled and the interpreted engine disagree")
    passed.append("compiled and interpreted engines agree")
    return passed


@contextlib.contextmanager
def _compiled(where: str):
    """A kernel that raises inside a compiled run is one ConfigError naming it."""
    from .contract import KernelRaised

    try:
        yield
    except KernelRaised as exc:  # the engine's one line, said as the check's
        raise ConfigError(f"{where}: its kernel raised {exc.said} in a compiled run; run it with "
                          "kneelab.simulate(scenario, engine='python') to step into it, and fix the kernel") from None
    except (ConfigError, SimulationError):
        raise
    except Exception as exc:  # the check reports any failure of the user's kernel (called from Python: step)
        raise ConfigError(f"{where}: its kernel raised {exception_text(exc, 120)} in a compiled run; run it with "
                          "kneelab.simulate(scenario, engine='python') to step into it, and fix the kernel") from None


def _interpreted_first(where: str, sc):
    """A short run (0.05 s at most) on the interpreted engine, before anything compiled runs the
    kernel: Python checks every index, so a kernel that writes out of bounds (in compiled code a
    corruption of memory or a crash of the process) or raises is one ConfigError here."""
    from .engine import simulate

    try:
        return simulate(sc.replace(duration=min(sc.duration, 0.05)), engine="python", throw=False)
    except ConfigError:
        raise
    except Exception as exc:  # the check reports any failure of the user's kernel
        frame = exc.__traceback__
        while frame is not None and frame.tb_next is not None:
            frame = frame.tb_next
        at = "" if frame is None else f" (at {frame.tb_frame.f_code.co_filename.rsplit('/', 1)[-1]}:{frame.tb_lineno})"
        raise ConfigError(f"{where}: its kernel raised {exception_text(exc, 120)}{at} in the "
                          "interpreted engine, which checks array bounds (compiled, an index out of bounds corrupts "
                          "memory); fix the kernel") from None


def _contract(cls, kind: str) -> list[str]:
    """The checks that run nothing but the compiler: the class's contract and its typed kernel."""
    sig = KERNEL_SIGNATURES[kind]
    check_class(cls, kind)
    compile_kernel(cls)
    return [f"the class is a frozen dataclass with eq=False whose fields are params, deriving from {sig.base_public}",
            f"its kernel is {sig.text()}: it compiles for {sig.types_text()} and returns {len(sig.returns)} float64s"]


def _kind_of_class(cls):
    if not isinstance(cls, type):
        return None
    from .controllers import Controller
    from .disturbances import Disturbance
    from .references import Reference
    from .sensors import Sensors

    for kind, base in (("controller", Controller), ("reference", Reference), ("disturbance", Disturbance), ("sensors", Sensors)):
        if issubclass(cls, base):
            return kind
    return None


def _scenario_arg(name, scenario, duration, where="check_component"):
    from ._validate import scalar
    from .scenario import Scenario
    from .text import brief

    if scenario is not None and not isinstance(scenario, Scenario):
        hint = " (a file: kneelab.load_scenario(path); a built-in: kneelab.scenarios.get(name))" if isinstance(scenario, str) else ""
        raise ConfigError(f"{where}({name}): scenario = {brief(scenario, 40)} is not a kneelab.Scenario{hint}; "
                          "pass a Scenario or None (the paper's)")
    try:
        return scalar(duration, "duration", positive=True, high=1e4)
    except ConfigError as exc:
        raise ConfigError(f"{where}({name}): {exc} [s] (the length of the default scenario's runs)") from None


def check_component(component, scenario=None, duration: float = 0.2) -> list[str]:
    """Check a component class or instance of any kind (controller, reference, disturbance,
    sensors; a fault type gets :func:`kneelab.runtime.faults.check_fault`) against the contract
    (``docs/architecture.md``):

    1. the class: a frozen dataclass with ``eq=False`` deriving from its kind's base, every field
       made with ``kneelab.schema.param``, an ``@njit`` kernel with the kind's arguments;
    2. the kernel compiles for the kind's argument types and returns a tuple of as many float64s
       as the kind's kernel returns (numba's typing error in one sentence);
    3. its defaults are valid (for a class), it is registered (not the sensors), its TOML table
       round-trips losslessly and an unknown key is refused;
    4. a short run on the interpreted engine (bounds checked) raises nothing, before any compiled
       code runs the kernel; called from Python, the kernel gives finite numbers;
    5. a short run (``scenario``, default the paper's cut to ``duration`` s, with this component in
       its place) completes with finite numbers, and a second run gives the same bits.

    A controller then gets :func:`check_controller`'s checks too (state, the batch engine, the
    interpreted engine). Raises :class:`ConfigError` naming the first failure; returns the passed ones.
    """
    cls = component if isinstance(component, type) else type(component)
    name = class_label(cls)
    from .runtime.faults import Fault, check_fault

    if isinstance(cls, type) and issubclass(cls, Fault):  # a fault type has no kernel: its own contract
        return check_fault(component)
    kind = _kind_of_class(cls)
    if kind is None:
        bases = ", ".join(KERNEL_SIGNATURES[k].base_public for k in KERNEL_SIGNATURES)
        raise ConfigError(f"check_component({name}): it is not a component class of any kind; derive it from one of {bases}")
    duration = _scenario_arg(name, scenario, duration)
    passed = _contract(cls, kind)
    if kind == "controller":
        return passed + check_controller(component, scenario, duration)
    try:
        obj = cls() if isinstance(component, type) else component
    except Exception as exc:  # the check reports any failure of the user's class
        raise ConfigError(f"check_component({name}): its defaults are not valid ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); "
                          f"give every required key a default, or pass an instance: check_component({name}(...))") from None
    if isinstance(component, type):
        passed.append("its defaults are valid")
    table = to_table(obj)
    if kind in KINDS:
        if REGISTRY[kind].get(cls.type_name) is not cls:
            raise ConfigError(f"check_component({name}): it is not registered; decorate the class with "
                              f"@kneelab.register({kind!r}, 'your-name')")
        back = from_table(kind, table)
        try:
            from_table(kind, {**table, "no_such_key_xyz": 1})
            refused = False
        except ConfigError:
            refused = True
        if not refused:
            raise ConfigError(f"check_component({name}): an unknown key was accepted; build its fields with kneelab.schema.param")
    else:
        back = cls(**{k: v for k, v in table.items() if k != "type"})
    if back != obj or to_table(back) != table:
        raise ConfigError(f"check_component({name}): the TOML round-trip lost data: {table} read back as {back!r}; "
                          "give every key a Spec that writes what it reads")
    passed.append("its TOML table round-trips losslessly" + (" and an unknown key is refused" if kind in KINDS else ""))
    from .scenarios import paper

    sc = scenario if scenario is not None else paper("bc", form="vector").replace(duration=duration)
    if kind == "reference":
        sc = sc.replace(reference=obj)
    elif kind == "disturbance":
        sc = sc.replace(disturbances=(*(() if scenario is None else sc.disturbances), obj))
    else:
        sc = sc.replace(sensors=obj)
    sc = sc.replace(name=f"check-{cls.type_name}")
    _interpreted_first(f"check_component({name})", sc)
    passed.append("a short run on the interpreted engine (bounds checked) raises nothing")
    ts = np.linspace(0.0, 2.0, 9)
    x = (0.1, -0.2, 0.3, -0.4)
    if kind == "reference":
        vals = [np.concatenate(obj(t)) for t in ts]
    elif kind == "disturbance":
        vals = [obj(t, x) for t in ts]
    else:
        s0 = obj.initial_state(np.array(x))
        vals = [obj.measure(t, x, s0, 1e-3)[0] for t in ts]
    if not np.all(np.isfinite(vals)):
        raise ConfigError(f"check_component({name}): its kernel returned a non-finite value at some t in [0, 2] s "
                          f"(x = {list(x)}); it must return finite numbers")
    passed.append("its kernel, called from Python, returns finite numbers")
    from .engine import simulate

    with _compiled(f"check_component({name})"):
        r1 = simulate(sc, throw=False)
        r2 = simulate(sc, throw=False)
    if not r1.success:
        raise ConfigError(f"check_component({name}): the run with it did not complete ({r1.message}); "
                          "its kernel must keep a stable closed loop stable, or pass a scenario in which it should run")
    if not (np.all(np.isfinite(r1.x)) and np.all(np.isfinite(r1.tau))):
        raise ConfigError(f"check_component({name}): the run with it logged non-finite numbers; its kernel must return finite numbers")
    if not (np.array_equal(r1.x, r2.x) and np.array_equal(r1.tau, r2.tau) and np.array_equal(r1.measured, r2.measured)
            and np.array_equal(r1.disturbance, r2.disturbance)):
        raise ConfigError(f"check_component({name}): two identical runs differ; its kernel must depend only on its "
                          "arguments (and its state, and the rng it is given)")
    passed.append("a short run with it completes with finite numbers and is deterministic")
    return passed

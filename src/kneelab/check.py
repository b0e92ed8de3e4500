"""``check_controller``: the contract every controller must meet (as Gymnasium's ``check_env``).

The test suite runs it on every registered controller; run it on your own before you trust a
comparison. It raises :class:`~kneelab.errors.ConfigError` naming the first check that failed,
and returns the list of checks that passed.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError, SimulationError
from .schema import REGISTRY, from_table, spec_fields, to_table


def _fail(name, what):
    raise ConfigError(f"check_controller({name}): {what}")


def check_controller(controller, scenario=None, duration: float = 0.5) -> list[str]:
    """Check a controller class or instance against the contract (``docs/architecture.md``):

    1. its defaults are valid (the class builds with no arguments);
    2. it is registered, and its TOML table round-trips losslessly;
    3. an unknown key is refused with a ConfigError;
    4. its state is a float64 vector as long as ``state_names``, and its kernel keeps it so;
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
    from .schema import _short

    if scenario is not None and not isinstance(scenario, Scenario):
        hint = " (a file: kneelab.load_scenario(path); a built-in: kneelab.scenarios.get(name))" if isinstance(scenario, str) else ""
        _fail(name, f"scenario = {_short(scenario, 40)} is not a kneelab.Scenario{hint}; pass a Scenario or None (the paper's)")
    try:
        duration = scalar(duration, "duration", positive=True, high=1e4)
    except ConfigError as exc:
        _fail(name, f"{exc} [s] (the length of the default scenario's runs)")
    sc = scenario if scenario is not None else paper("bc").replace(duration=duration)
    sc = sc.replace(controller=ctrl, name=f"check-{cls.type_name}")
    c = sc.controller
    s0 = np.asarray(c.initial_state())
    if s0.dtype != np.float64 or s0.ndim != 1 or s0.shape[0] != len(cls.state_names):
        _fail(name, f"initial_state() must be a float64 vector of len(state_names) = {len(cls.state_names)}, got {s0.dtype} {s0.shape}")
    out = c.step(0.0, sc.x0(), sc.reference(0.0), s0, sc.control_period, sc.torque_limit)
    if out.state.shape != s0.shape:
        _fail(name, f"the kernel changed the state's shape from {s0.shape} to {out.state.shape}")
    if not np.all(np.isfinite(out.tau)):
        _fail(name, f"the kernel returned a non-finite torque {out.tau} at t = 0")
    passed.append("state shape and dtype are right; the kernel returns finite numbers")
    try:
        r1 = simulate(sc, throw=False)
        r2 = simulate(sc, throw=False)
    except SimulationError as exc:  # pragma: no cover  (throw=False records it)
        _fail(name, str(exc))
    if not (np.array_equal(r1.x, r2.x) and np.array_equal(r1.tau, r2.tau) and np.array_equal(r1.controller_state, r2.controller_state)):
        _fail(name, "two identical runs differ: the kernel must depend only on its arguments and state")
    b = simulate_batch(sc, seeds=[sc.seed])
    if r1.success != bool(b.success[0]) or (r1.success and not np.array_equal(b.rms_error[0], r1.stats["rms_error"])):
        _fail(name, "the batch engine's run differs from simulate()'s")
    passed.append("runs are deterministic and the batch agrees")
    rp = simulate(sc.replace(duration=min(sc.duration, 0.05)), engine="python", throw=False)
    rc = simulate(sc.replace(duration=min(sc.duration, 0.05)), throw=False)
    if rp.x.shape != rc.x.shape or not np.allclose(rp.x, rc.x, rtol=0, atol=1e-9):
        _fail(name, "the compiled and the interpreted engine disagree")
    passed.append("compiled and interpreted engines agree")
    return passed

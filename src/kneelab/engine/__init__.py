"""simulate(): one entry point, two engines that must agree.

* ``engine="compiled"``: the numba loop in :mod:`._compiled` (built-in components only).
* ``engine="python"``: :mod:`.python`, which runs any controller/reference/disturbance that
  follows the documented protocols.
* ``engine="auto"`` (default): compiled when every component has a ``compiled_spec``.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import ConfigError, SimulationError
from ..result import Result
from . import python as _python

ENGINES = ("auto", "compiled", "python")


def _check_scenario(scenario):
    from ..scenario import Scenario

    if not isinstance(scenario, Scenario):
        raise ConfigError(
            f"simulate() takes a Scenario, got {type(scenario).__name__}; build one with kneelab.Scenario(...), "
            "kneelab.scenarios.paper(...) or kneelab.load_scenario(path)"
        )


def _compilable(scenario) -> bool:
    parts = [scenario.controller, scenario.reference, *scenario.disturbances]
    return all(hasattr(p, "compiled_spec") for p in parts)


def _specs(scenario):
    from ..disturbances import DIST_CONSTANT, compiled_rows

    codes, gains, gamma, pn, s0 = scenario.controller.compiled_spec()
    ref_kind, rp = scenario.reference.compiled_spec()
    rows = compiled_rows(scenario.disturbances)
    constant = rows[:, 0] == DIST_CONSTANT  # summed once; the rest is evaluated at each RK4 stage
    return dict(
        pp=scenario.model.packed(), codes=codes, gains=gains, gamma=gamma, pn=pn, s0=s0,
        ref_kind=int(ref_kind), rp=np.asarray(rp, dtype=float),
        fc=rows[constant, 1:3].sum(axis=0), rows=np.ascontiguousarray(rows[~constant]),
        x0=scenario.x0(), dt=scenario.dt, N=scenario.n_steps, nsub=scenario.steps_per_control,
        Tc=scenario.control_period, lim=scenario.torque_limit, vmax=scenario.max_velocity,
    )


def _run_compiled(scenario):
    from ._compiled import simulate_loop

    s = _specs(scenario)
    N = s["N"]
    t_log = np.empty(N + 1)
    x_log = np.empty((N + 1, 4))
    r_log = np.empty((N + 1, 4))
    u_log = np.empty((N + 1, 2))
    f_log = np.empty((N + 1, 2))
    s_log = np.empty((N + 1, 2))
    out_x = np.full(4, np.nan)
    rows, failed, _, _ = simulate_loop(
        s["pp"], s["codes"], s["gains"], s["gamma"], s["pn"], s["s0"], s["ref_kind"], s["rp"], s["fc"], s["rows"],
        s["x0"], s["dt"], N, s["nsub"], s["Tc"], s["lim"], s["vmax"],
        True, t_log, x_log, r_log, u_log, f_log, s_log, out_x,
    )
    ns = 2 if s["codes"][0] == 2 else 0
    logs = dict(t=t_log[:rows], x=x_log[:rows], ref=r_log[:rows], tau=u_log[:rows], dist=f_log[:rows], state=s_log[:rows, :ns])
    return logs, ((rows, out_x) if failed else None)


def simulate(scenario, *, engine: str = "auto", throw: bool = True) -> Result:
    """Run a :class:`~kneelab.scenario.Scenario`; returns a :class:`~kneelab.result.Result`.

    A run that diverges (a non-finite state or |qd| > ``scenario.max_velocity``) stops there.
    With ``throw=True`` (default) that raises :class:`SimulationError` (its ``.result`` holds
    what was computed); with ``throw=False`` it is recorded in ``result.success``/``message``.
    """
    _check_scenario(scenario)
    if engine not in ENGINES:
        raise ConfigError(f"engine = {engine!r} is not allowed; use one of {', '.join(map(repr, ENGINES))}")
    if engine == "auto":
        engine = "compiled" if _compilable(scenario) else "python"
    if engine == "compiled":
        if not _compilable(scenario):
            raise ConfigError(
                "engine='compiled' needs built-in components; this scenario has a user-written "
                "controller, reference or disturbance: use engine='python'"
            )
        logs, failure = _run_compiled(scenario)
    else:
        logs, failure = _python.run(scenario)
    if failure is None:
        success, message, ft, fx = True, f"completed {scenario.duration:g} s", None, None
    else:
        k, fx = failure
        success = False
        ft = k * scenario.dt
        fx = np.array(fx, dtype=float)
        why = "a non-finite state" if not np.all(np.isfinite(fx)) else f"|qd| > {scenario.max_velocity:g} rad/s"
        with np.printoptions(precision=4):
            message = f"simulation diverged at t = {ft:.6g} s ({why}): x = {fx} [q1, q2, qd1, qd2]"
    x = logs["x"]
    result = Result(
        t=logs["t"], q=x[:, :2], qd=x[:, 2:], q_ref=logs["ref"][:, :2], qd_ref=logs["ref"][:, 2:],
        tau=logs["tau"], disturbance=logs["dist"], controller_state=logs["state"],
        success=success, message=message, engine=engine, failure_time=ft, failure_state=fx, scenario=scenario,
    )
    if throw and not success:
        raise SimulationError(f"{scenario.name}: {message}", result)
    return result


def simulate_batch(scenario, gains, gamma=None) -> tuple[np.ndarray, np.ndarray]:
    """RMS tracking error (n, 2) [rad] and success (n,) of ``scenario`` run with each row of
    ``gains`` (n, 4) (and ``gamma`` (n, 2) for the adaptive controller), in parallel on all
    cores. A diverging run gets an infinite RMS (what tuning wants), never an exception."""
    from ._compiled import batch_loop

    _check_scenario(scenario)
    if not _compilable(scenario) or scenario.controller.compiled_spec()[0][0] == 0:
        raise ConfigError("simulate_batch needs a built-in backstepping or adaptive-backstepping controller")
    g = np.ascontiguousarray(np.atleast_2d(np.asarray(gains, dtype=float)))
    if g.ndim != 2 or g.shape[1] != 4 or not np.all(np.isfinite(g)) or np.any(g <= 0):
        raise ConfigError(f"gains must be an (n, 4) array of positive finite numbers, got shape {g.shape}")
    s = _specs(scenario)
    if gamma is None:
        gm = np.tile(s["gamma"], (g.shape[0], 1))
    else:
        gm = np.ascontiguousarray(np.atleast_2d(np.asarray(gamma, dtype=float)))
        if gm.shape != (g.shape[0], 2) or np.any(gm < 0):
            raise ConfigError(f"gamma must be an (n, 2) array of non-negative numbers matching gains, got {gm.shape}")
    return batch_loop(
        s["pp"], s["codes"], g, gm, s["pn"], s["s0"], s["ref_kind"], s["rp"], s["fc"], s["rows"],
        s["x0"], s["dt"], s["N"], s["nsub"], s["Tc"], s["lim"], s["vmax"],
    )


def warmup() -> float:
    """Compile (or load from numba's cache) the engine; returns the seconds it took."""
    from ..scenarios import paper

    t0 = time.perf_counter()
    sc = paper("abc").replace(duration=0.01)
    _run_compiled(sc)
    simulate_batch(sc, np.array([[11.0, 12, 15, 20]]))
    return time.perf_counter() - t0


__all__ = ["ENGINES", "simulate", "simulate_batch", "warmup"]

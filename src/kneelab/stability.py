"""Sampled-data stability map of an adaptive controller: for each control rate, the largest
factor on the adaptation gain ``gamma`` for which the run stays stable.

Why it exists: the Lyapunov argument for ABC is for continuous time. The estimate is updated once
per control period by forward Euler, ``F^_{k+1} = F^_k - T Gamma M^-1 e2_k``, and e2 itself responds
to F^ through the plant within the same period, so the discrete loop has a gain margin: above a
gain of order ``1 / (T * |dF^-to-e2 coupling|)`` the estimate overshoots at every sample and rings
at the Nyquist frequency until the run diverges. The limit scales roughly with the control rate,
so a gain tuned at 1 kHz can be unstable on a 200 Hz embedded loop (the Open Source Leg's).

Method: ``stable`` means the scenario's run completes without diverging (``max_velocity``,
non-finite state). For each rate the scenario is re-run with ``control_period = 1/rate`` (and
``dt`` reduced to it when the period is shorter), on a log grid of factors in one batch, then by
bisection between the last stable and the first unstable factor (batches again), to a relative
precision of 1 %. The factor multiplies the scenario's ``gamma`` vector: with ``gamma = [1, 1]``
it is a common gamma.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError

GRID = np.logspace(-3, 6, 46)


def _scenario_at(sc, rate):
    T = 1.0 / rate
    dt = sc.dt
    if T < dt * (1 - 1e-12):
        dt = T
    n = round(T / dt)
    if abs(n * dt - T) > 1e-9 * T:
        raise ConfigError(f"--rates: {rate:g} Hz gives a period of {T:g} s, not a multiple of dt = {dt:g} s; pick rates that divide 1/dt")
    duration = round(sc.duration / dt) * dt
    return sc.replace(control_period=T, dt=dt, duration=duration)


def _stable(sc, gamma0, factors):
    from .backends import run_batch

    g = np.outer(factors, gamma0)
    return run_batch(sc, params={"gamma": g}).success  # in chunks: a Ctrl-C is acted on within about a second


def max_stable_factor(sc, rate, precision=0.01):
    """The largest factor on ``gamma`` that stays stable at ``rate`` Hz (inf if the whole grid is
    stable, 0 if none is): the stable end of :func:`bracket`."""
    return bracket(sc, rate, precision)[0]


def _check_args(sc, rate, precision):
    """The scenario, one rate [Hz] and the precision of :func:`bracket`, checked: ConfigError."""
    from .scenario import Scenario

    sc = getattr(sc, "scenario", sc)  # an Experiment's run (its wrappers are refused by the CLI)
    if not isinstance(sc, Scenario):
        hint = " (a file: kneelab.load_scenario(path))" if isinstance(sc, (str, bytes)) or hasattr(sc, "__fspath__") else ""
        raise ConfigError(f"the stability map takes a kneelab Scenario, got {type(sc).__name__}{hint}")
    (rate,) = check_rates([rate])
    if isinstance(precision, bool) or not isinstance(precision, (int, float, np.integer, np.floating)) \
            or not 1e-6 <= float(precision) <= 1.0:
        raise ConfigError(f"precision = {str(precision)[:40]!r} must be a number from 1e-6 to 1 (the bracket's relative width)")
    return sc, rate, float(precision)


def bracket(sc, rate, precision=0.01) -> tuple[float, float]:
    """``(lo, hi)``: a factor on ``gamma`` whose run is stable and one within ``1 + precision``
    above it whose run diverges, at ``rate`` Hz (``(inf, inf)`` if the whole grid is stable,
    ``(0, GRID[0])`` if none is)."""
    sc, rate, precision = _check_args(sc, rate, precision)
    ctrl = sc.controller
    if "gamma" not in {f for f in type(ctrl).layout()}:
        raise ConfigError(f"controller {ctrl.type_name!r} has no adaptation gain 'gamma'; the stability map is for adaptive controllers")
    gamma0 = np.asarray(ctrl.gamma, dtype=float)
    if not np.any(gamma0 > 0):
        raise ConfigError("controller.gamma is zero: give the gain direction to scale, e.g. gamma = [1, 1]")
    s = _scenario_at(sc, rate)
    ok = _stable(s, gamma0, GRID)
    if ok.all():
        return float("inf"), float("inf")
    first_bad = int(np.argmin(ok))
    if first_bad == 0:
        return 0.0, float(GRID[0])
    lo, hi = GRID[first_bad - 1], GRID[first_bad]
    while hi / lo > 1 + precision:
        f = np.geomspace(lo, hi, 18)[1:-1]
        o = _stable(s, gamma0, f)
        if o.all():
            lo = f[-1]
        else:
            i = int(np.argmin(o))
            hi = f[i]
            if i > 0:
                lo = f[i - 1]
    return float(lo), float(hi)


MAX_RATE_HZ = 1e6


def check_rates(rates) -> list[float]:
    """The control rates [Hz] of a stability map: numbers in (0, 1e6], each once, in the given
    order; a ConfigError names a bad one."""
    if isinstance(rates, (str, bytes)) or not hasattr(rates, "__iter__"):
        raise ConfigError(f"rates = {str(rates)[:60]!r} must be a list of control rates in Hz, e.g. [200, 500, 1000]")
    out = []
    for r in rates:
        if isinstance(r, (bool, np.bool_)) or not isinstance(r, (int, float, np.integer, np.floating)):
            raise ConfigError(f"rate {str(r)[:40]!r} is not a number; give control rates in Hz, e.g. [200, 500, 1000]")
        f = float(r)
        if not 0 < f <= MAX_RATE_HZ:
            raise ConfigError(f"rate {r!r} Hz must be above 0 and at most {MAX_RATE_HZ:g} Hz")
        if f in out:
            raise ConfigError(f"rate {f:g} Hz is given twice; give each rate once")
        out.append(f)
    if not out:
        raise ConfigError("rates is empty; give at least one control rate in Hz, e.g. [200, 500, 1000]")
    return out


def stability_map(sc, rates) -> list[tuple[float, float]]:
    """``[(rate [Hz], the largest stable factor on gamma)]`` per rate (:func:`max_stable_factor`)."""
    rates = check_rates(rates)
    _check_args(sc, rates[0], 0.01)
    return [(r, max_stable_factor(sc, r)) for r in rates]


#: stability.csv's columns: the first two are a contract (the factor on the scenario's gamma);
#: then the absolute gamma of each joint at that factor, in the units of ``controller.gamma``
CSV_COLUMNS = ("control_rate_hz", "max_stable_gamma", "max_stable_gamma_link1", "max_stable_gamma_link2")


def scenario_gamma(sc) -> np.ndarray:
    """The scenario's adaptation gain ``gamma`` per joint, which the map's factor multiplies."""
    sc = getattr(sc, "scenario", sc)
    return np.asarray(sc.controller.gamma, dtype=float)


def absolute_gamma(factor, gamma0) -> np.ndarray:
    """``factor`` x the scenario's gamma per joint (a joint whose gamma is 0 stays 0, even at an
    infinite factor)."""
    g = np.broadcast_to(np.asarray(gamma0, dtype=float), (2,))
    return np.array([0.0 if gj == 0 else float(factor) * gj for gj in g])


def csv_text(rows, gamma0) -> str:
    """stability.csv (:data:`CSV_COLUMNS`): per rate, the largest stable factor and the absolute
    gamma per joint it gives (factor x the scenario's gamma; inf where the whole grid is stable)."""
    out = [",".join(CSV_COLUMNS) + "\n"]
    for r, f in rows:
        out.append(f"{r:g},{f:.6g}," + ",".join(f"{v:.6g}" for v in absolute_gamma(f, gamma0)) + "\n")
    return "".join(out)


def gamma_text(gamma0) -> str:
    g = np.broadcast_to(np.asarray(gamma0, dtype=float), (2,))
    return f"[{g[0]:.4g}, {g[1]:.4g}]"


def plot(rows, title, gamma0=None):
    """The largest stable factor against the control rate; the y label says what it multiplies
    (the scenario's gamma, ``gamma0``, when given)."""
    from .report.figures import plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), layout="constrained")
    r = np.array([a for a, _ in rows])
    g = np.array([b for _, b in rows])
    ax.loglog(r, g, "o-")
    ax.set_xlabel("control rate [Hz]")
    of = r"the scenario's $\gamma$" if gamma0 is None else rf"the scenario's $\gamma$ = {gamma_text(gamma0)}"
    ax.set_ylabel(f"largest stable factor $k$ on {of}\n" + r"(stable gain per joint: $k\,\gamma_i$)", fontsize=9)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    # plain numbers at the rates mapped and at the decades of the factor, no crowded minor labels
    from matplotlib.ticker import FuncFormatter, NullFormatter

    fin = np.isfinite(r) & (r > 0)
    ax.set_xticks(r[fin], [f"{v:g}" for v in r[fin]])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    return fig

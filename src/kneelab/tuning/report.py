"""The tuning report: optimizers ranked at equal budgets (with the spread over seeds and a test
against random search), the tuned gains against the scenario's own (Table II's when they are the
paper's), on the training and the held-out runs. Compute first (``tune.finish``), write here."""

from __future__ import annotations

import math

import numpy as np

P_BEATS = 0.05  #: one-sided Mann-Whitney U p-value below which an optimizer "beats random search"


def _g(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.4g}"


def versus_random(finals: dict) -> dict:
    """{optimizer: (p-value or None, verdict)} of "final best cost lower than random search's"."""
    from scipy.stats import mannwhitneyu

    out = {}
    rnd = finals.get("random")
    for n, f in finals.items():
        if n == "random":
            continue
        if rnd is None:
            out[n] = (None, "random search not run (use --optimizer all)")
            continue
        f, r = np.asarray(f), np.asarray(rnd)
        if len(f) < 2 or len(r) < 2:
            better = np.median(f) < np.median(r)
            out[n] = (None, ("lower median than random search" if better else "does NOT beat random search") + " (one seed: no test)")
            continue
        p = float(mannwhitneyu(f, r, alternative="less").pvalue)
        least = 1.0 / math.comb(len(f) + len(r), len(f))  # every seed of f below every seed of random
        if p < P_BEATS:
            verdict = "beats random search"
        elif least >= P_BEATS and np.max(f) < np.min(r):
            verdict = f"below random search on every seed, but {few_seeds(len(f), len(r))}"
        else:
            verdict = "does NOT beat random search"
        out[n] = (p, verdict)
    return out


def few_seeds(n: int, m: int) -> str:
    """The clause of a test that ``n`` and ``m`` seeds cannot pass, with the least p-value they allow."""
    least = 1.0 / math.comb(n + m, n)
    return f"{n} and {m} seeds cannot reach p < {P_BEATS:g} (the least possible is {least:.3g}): run more seeds"


def table2_name(controller) -> str | None:
    """"BC" or "ABC" when ``controller``'s gains are the paper's Table II gains for that controller
    (backstepping 9/9/9/9, adaptive backstepping 11/12/15/20), else None."""
    from ..scenarios import ABC_GAINS, BC_GAINS

    g = getattr(controller, "gains", None)
    if g is None:
        return None
    g = tuple(float(v) for v in np.ravel(g))
    name = getattr(controller, "type_name", "")
    if name == "backstepping" and g == BC_GAINS:
        return "BC"
    if name == "adaptive-backstepping" and g == ABC_GAINS:
        return "ABC"
    return None


#: the cost's parts as the report names them, with their units
PART_NAMES = (("tracking", "tracking", "rad"), ("torque", "torque", "N m"), ("torque_rate", "torque rate", "N m/s"),
              ("saturation", "saturation", ""))


def tracking_sentence(d: dict, label: str) -> str | None:
    """When the tuned gains track worse than the start on the runs ``d`` (the training or held-out
    numbers, tuned first), a plain sentence saying so and which parts of the cost they win on;
    else None."""
    tt, ts = float(d["tracking"][0]), float(d["tracking"][1])
    if not (math.isfinite(tt) and math.isfinite(ts)) or tt <= ts:
        return None
    wins = []
    for k, name, unit in PART_NAMES[1:]:
        a, b = float(d[k][0]), float(d[k][1])
        if math.isfinite(a) and math.isfinite(b) and a < b:
            wins.append(f"{name} ({_g(a)} against {_g(b)}{' ' + unit if unit else ''})")
    how = ("they win only on " + ", ".join(wins)) if wins else "and they are lower on no other part of the cost either"
    return (f"**The tuned gains track worse than the start on the {label} runs** ({_g(tt)} against {_g(ts)} rad, "
            f"{100 * (tt / ts - 1):+.1f} %): {how}.")


def report_md(summary: dict, problem, fmt: str = "png") -> str:
    names, finals = summary["optimizers"], summary["final_best_cost"]
    L = [f"# Tuning: {summary['controller']} on {problem.path}", ""]
    L += [
        f"- Optimizers: {', '.join(names)}; budget {summary['budget']} evaluations each, {summary['seeds']} seed(s) each, "
        f"{summary['popsize']} agents per generation.",
        f"- One evaluation = {summary['runs_per_evaluation']} run(s): "
        + ", ".join(f"{lb} ({sc.duration:g} s at {1 / sc.control_period:g} Hz control"
                    f"{', sensor noise' if sc.sensors.random else ''}{', plant draws' if sc.uncertainty else ''})"
                    for lb, sc in problem.training) + f", {problem.draws} draw(s) each.",
        "- Cost = " + " + ".join(f"{w:g} x {k}" for k, w in summary["cost_weights"].items() if w)
        + f" (mean over the runs; a diverged run costs {problem.diverged_cost:g} x (2 - t_fail / duration)).",
        "",
        "## Search space", "",
        "| gain | low | high | scale | start | best |", "|---|---|---|---|---|---|",
    ]
    for b in summary["bounds"]:
        n = b["name"]
        L.append(f"| {n} | {b['low']:g} | {b['high']:g} | {b['scale']} | {_g(summary['start']['gains'][n])} | "
                 f"{_g(summary['best']['gains'][n])} |")
    ob = summary["best"]["on_bound"]
    L += ["", ("**On a bound:** " + ", ".join(ob) + ": the optimum may lie outside the search space; widen it.") if ob
          else "No best gain lies on a bound (within 1 % of the range).", ""]

    L += ["## Optimizers at equal budgets", "",
          "Final best cost over seeds (lower is better), ranked by the median.", "",
          "| rank | optimizer | median | min | max | vs random search (Mann-Whitney U, one-sided) |", "|---|---|---|---|---|---|"]
    vr = versus_random(finals)
    order = sorted(names, key=lambda n: (float(np.median(finals[n])), n))
    few = None  # the "too few seeds" clause: said once under the table, not in every row
    for r, n in enumerate(order, 1):
        f = np.asarray(finals[n])
        if n == "random":
            verdict = "(the baseline)"
        else:
            p, v = vr[n]
            clause = few_seeds(len(f), len(finals["random"])) if "random" in finals else None
            if clause is not None and clause in v:
                few = clause
                v = v.replace(", but " + clause, "; too few seeds for a test (below the table)")
            verdict = v + ("" if p is None else f" (p = {p:.3g})")
        L.append(f"| {r} | {n} | {_g(float(np.median(f)))} | {_g(float(f.min()))} | {_g(float(f.max()))} | {verdict} |")
    if few is not None:
        L += ["", f"No optimizer can beat random search detectably here: {few}."]
    b = summary["best"]
    L += ["", f"Best of all: {b['optimizer']}, seed {b['seed']}, cost {_g(b['cost'])}.", ""]

    tr, ho = summary["training"], summary["holdout"]
    t2 = table2_name(problem.controller)
    L += ["## Tuned gains against the scenario's own", "",
          (f"The start is the scenario's own gains, the paper's Table II gains for {t2}." if t2 is not None else
           "The start is the scenario's own gains (not the paper's Table II gains)."), "",
          "| set | gains | cost | tracking [rad] | torque [N m] | torque rate [N m/s] | saturated | diverged runs |",
          "|---|---|---|---|---|---|---|---|"]
    for label, d, n_runs in (("training", tr, problem.n_runs("training")), ("held-out", ho, problem.n_runs("holdout"))):
        if d is None:
            continue
        for i, who in enumerate(("tuned", "start")):
            L.append(f"| {label} | {who} | {_g(d['cost'][i])} | {_g(d['tracking'][i])} | {_g(d['torque'][i])} | "
                     f"{_g(d['torque_rate'][i])} | {_g(d['saturation'][i])} | {int(d['diverged'][i])}/{n_runs} |")
    if tr["cost"][1] > 0:
        L += ["", f"Training cost change, tuned against start: {100 * (tr['cost'][0] / tr['cost'][1] - 1):+.1f} %."]
    if ho is not None and ho["cost"][1] > 0:
        sets = [f"{lb} x {len(seeds)}" for lb, _sc, _pl, seeds in problem._set("holdout")]
        L += [f"Held-out cost change: {100 * (ho['cost'][0] / ho['cost'][1] - 1):+.1f} % (held-out runs: {', '.join(sets)})."]
    plain = [s for s in (tracking_sentence(tr, "training"), ho is not None and tracking_sentence(ho, "held-out")) if s]
    if plain:
        L += [""] + plain
    if ho is None:
        L += ["", "No held-out runs: the training runs are deterministic (no sensor noise, no plant draws) and no "
              "tuning.holdout files are given, so other draws would repeat the training run."]
    L += ["", "A tracking-only cost on an exact model pushes every gain to its upper bound; such a \"win\" over the "
          "hand-tuned gains measures the bounds, not the optimizer. Weigh torque rate and saturation, add plant "
          "draws and sensor noise, and read the on-bound flags above.", "",
          "## Files", "",
          "- `best.toml`: the best gains as a scenario (`kneelab simulate best.toml --out DIR`)"
          + ("" if len(problem.training) == 1 else
             f" on the first training scenario; `best-<scenario>.toml`: on each of the {len(problem.training)} "
             f"({', '.join(lb for lb, _ in problem.training)})"),
          "- `evaluations.csv`: every evaluation (optimizer, seed, index, generation, gains, cost and its parts)",
          f"- `convergence.csv`, `convergence.{fmt}`: best cost against evaluations, median and range over seeds",
          "- `summary.json`: these numbers; `tuning.sqlite`: the log that `--resume` continues", ""]
    return "\n".join(L)


#: the convergence curves' styles: colour, line style and marker all differ from one optimizer to the next
STYLES = (("C0", "-", "o"), ("C1", "--", "s"), ("C2", "-.", "^"), ("C3", ":", "D"), ("C4", (0, (5, 1, 1, 1)), "v"),
          ("C5", (0, (1, 1)), "P"), ("C6", (0, (8, 2)), "X"))


def convergence_figure(curves: dict, start_cost=None, title=None, fmt: str = "png") -> bytes:
    """:func:`convergence_plot` as the bytes of a ``fmt`` file (png, pdf, svg)."""
    from ..report.figures import save

    return save(convergence_plot(curves, start_cost, title), fmt)


def convergence_plot(curves: dict, start_cost=None, title=None):
    """The best cost so far against evaluations, per optimizer (median over seeds, the range
    shaded), each in its own colour, line style and marker, with the start gains' cost as a
    horizontal line; a matplotlib figure."""
    from ..report.figures import plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5), layout="constrained")
    for k, (n, c) in enumerate(curves.items()):
        colour, ls, marker = STYLES[k % len(STYLES)]
        x = np.arange(1, c.shape[1] + 1)
        c = np.where(np.isfinite(c), c, np.nan)
        med = np.nanmedian(c, axis=0) if c.shape[0] > 1 else c[0]
        ax.plot(x, med, color=colour, ls=ls, marker=marker, markevery=max(1, len(x) // 8), ms=5, lw=1.4,
                label=n + (f" (median of {c.shape[0]} seeds)" if c.shape[0] > 1 else ""))
        if c.shape[0] > 1:
            ax.fill_between(x, np.nanmin(c, axis=0), np.nanmax(c, axis=0), color=colour, alpha=0.12)
    if start_cost is not None and math.isfinite(start_cost) and start_cost > 0:
        ax.axhline(start_cost, color="k", lw=1, ls=(0, (3, 3)), label=f"start gains (cost {start_cost:.4g})")
    ax.set_xlabel("evaluations")
    ax.set_ylabel("best cost so far (median; shaded: range over seeds)")
    # the early evaluations, where the curves part, spread out; a log cost axis only over more than a decade
    ax.set_xscale("log")
    finite = np.concatenate([c[np.isfinite(c)] for c in curves.values()] + [np.array([start_cost or np.nan])])
    finite = finite[np.isfinite(finite) & (finite > 0)]
    ax.set_yscale("log" if finite.size and finite.max() / finite.min() > 10.0 else "linear")
    ax.set_title(title or "Convergence: best cost against evaluations")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return fig

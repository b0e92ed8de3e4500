"""The tuning report: optimizers ranked at equal budgets (with the spread over seeds and a test
against random search), the tuned gains against the scenario's own (Table II for the paper's
controllers), on the training and the held-out runs. Compute first (``tune.finish``), write here."""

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
            verdict = (f"below random search on every seed, but {len(f)} and {len(r)} seeds cannot reach "
                       f"p < {P_BEATS:g} (the least possible is {least:.3g}): run more seeds")
        else:
            verdict = "does NOT beat random search"
        out[n] = (p, verdict)
    return out


def report_md(summary: dict, problem) -> str:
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
    for r, n in enumerate(order, 1):
        f = np.asarray(finals[n])
        if n == "random":
            verdict = "(the baseline)"
        else:
            p, v = vr[n]
            verdict = v + ("" if p is None else f" (p = {p:.3g})")
        L.append(f"| {r} | {n} | {_g(float(np.median(f)))} | {_g(float(f.min()))} | {_g(float(f.max()))} | {verdict} |")
    b = summary["best"]
    L += ["", f"Best of all: {b['optimizer']}, seed {b['seed']}, cost {_g(b['cost'])}.", ""]

    tr, ho = summary["training"], summary["holdout"]
    L += ["## Tuned gains against the scenario's own", "",
          "The scenario's own gains are the paper's Table II gains for its BC and ABC scenarios.", "",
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
          "- `convergence.csv`, `convergence.png`: best cost against evaluations, median and range over seeds",
          "- `summary.json`: these numbers; `tuning.sqlite`: the log that `--resume` continues", ""]
    return "\n".join(L)


def convergence_figure(curves: dict) -> bytes:
    from ..report.figures import plt, to_png

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for n, c in curves.items():
        x = np.arange(1, c.shape[1] + 1)
        c = np.where(np.isfinite(c), c, np.nan)
        med = np.nanmedian(c, axis=0) if c.shape[0] > 1 else c[0]
        (line,) = ax.plot(x, med, label=n)
        if c.shape[0] > 1:
            ax.fill_between(x, np.nanmin(c, axis=0), np.nanmax(c, axis=0), color=line.get_color(), alpha=0.15)
    ax.set_xlabel("evaluations")
    ax.set_ylabel("best cost (median, range over seeds)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return to_png(fig)

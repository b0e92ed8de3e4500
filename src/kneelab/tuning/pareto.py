"""The Pareto front of a multi-objective tuning (``[tuning] objectives``), the point chosen from it,
its hypervolume, ``pareto.csv`` and ``pareto.png``. Compute first (:func:`pareto_of`), write after.

The front: the evaluations (of every optimizer and seed of the log) with no diverged training run
that no other such evaluation dominates (pymoo's non-dominated sorting; all objectives minimized;
two evaluations with equal objectives are both on it).

The chosen point (:func:`choose`), by one of two documented rules:

* ``torque_cap`` given: the lowest tracking among the front's points whose torque objective (the
  mean RMS torque, N m, summed over the joints as the cost's part) is at most the cap; if none
  is, the lowest torque (the closest to the cap), and the report says the cap was not met.
* else the knee point: every objective normalized to [0, 1] over the front (its best value -> 0,
  its worst -> 1; an objective constant on the front -> 0), the point with the smallest sum. In two
  objectives that is the point farthest below the line joining the front's two extremes (the
  classic knee). Ties: the lowest (optimizer, seed, index).

The hypervolume: pymoo's ``HV`` of the front against the reference point = the worst value of each
objective over every evaluation with no diverged run (so it measures how much of the searched
range the front dominates; it is comparable between runs of the same problem only when their
reference points agree, which summary.json records).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from .store import csv_text


def nondominated(F: np.ndarray) -> np.ndarray:
    """Indices (ascending) of the rows of ``F`` (n, m) that no other row dominates."""
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    if len(F) == 0:
        return np.zeros(0, dtype=int)
    return np.sort(np.asarray(NonDominatedSorting().do(np.asarray(F, dtype=float), only_non_dominated_front=True), dtype=int))


def choose(F: np.ndarray, objectives, torque_cap=None) -> tuple[int, str]:
    """(row of ``F`` (the front, (j, m), j >= 1) chosen, the rule's sentence); see the module docstring."""
    F = np.asarray(F, dtype=float)
    if len(F) == 0:
        raise ConfigError("an empty Pareto front has no point to choose")
    if torque_cap is not None:
        it, iq = objectives.index("tracking"), objectives.index("torque")
        ok = np.flatnonzero(F[:, iq] <= torque_cap)
        if ok.size:
            i = int(ok[np.argmin(F[ok, it])])
            return i, f"the best tracking with torque <= torque_cap = {torque_cap:g} N m"
        i = int(np.argmin(F[:, iq]))
        return i, (f"no point of the front has torque <= torque_cap = {torque_cap:g} N m (the least is {F[i, iq]:.4g} N m): "
                   "the point of least torque")
    lo, hi = F.min(axis=0), F.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    N = (F - lo) / span
    return int(np.argmin(N.sum(axis=1))), "the knee point (smallest sum of the objectives normalized to [0, 1] over the front)"


def hypervolume(F: np.ndarray, ref: np.ndarray) -> float:
    """pymoo's hypervolume of the points ``F`` against ``ref`` (points not below ``ref`` add nothing)."""
    from pymoo.indicators.hv import HV

    if len(F) == 0:
        return 0.0
    return float(HV(ref_point=np.asarray(ref, dtype=float))(np.asarray(F, dtype=float)))


def pareto_of(problem, evals) -> dict:
    """The front of the log's evaluations (``Store.evals()`` rows), its chosen point and hypervolume.

    Returns ``{"objectives", "rule", "torque_cap", "n_evaluations", "n_stable", "reference_point",
    "hypervolume", "hypervolume_per_seed", "rows", "chosen"}``: ``rows`` the front as
    ``(optimizer, seed, index, generation, x (dim,), objectives (m,), cost)``, sorted by the first
    objective then (optimizer, seed, index); ``chosen`` one of them as a dict (None if no evaluation
    was stable)."""
    from .problem import COST_PARTS

    names = list(problem.objectives)
    cols = [COST_PARTS.index(n) for n in names]
    stable = [e for e in evals if int(e[-1]) == 0 and all(math.isfinite(float(e[6 + c])) for c in cols)]
    F = np.array([[float(e[6 + c]) for c in cols] for e in stable], dtype=float).reshape(len(stable), len(names))
    idx = nondominated(F)
    rows = [(stable[i][0], int(stable[i][1]), int(stable[i][2]), int(stable[i][3]), np.asarray(stable[i][4], dtype=float),
             F[i], float(stable[i][5])) for i in idx]
    rows.sort(key=lambda r: (float(r[5][0]), r[0], r[1], r[2]))
    ref = F.max(axis=0) if len(F) else np.full(len(names), np.nan)
    out = {"objectives": names, "torque_cap": problem.torque_cap, "n_evaluations": len(evals), "n_stable": len(stable),
           "reference_point": [float(v) for v in ref], "hypervolume": hypervolume(F[idx], ref) if len(F) else None,
           "hypervolume_per_seed": {}, "rows": rows, "chosen": None, "rule": None}
    for key in sorted({(e[0], int(e[1])) for e in stable}):
        sel = np.array([(e[0], int(e[1])) == key for e in stable])
        Fs = F[sel]
        out["hypervolume_per_seed"][f"{key[0]} seed {key[1]}"] = hypervolume(Fs[nondominated(Fs)], ref)
    if rows:
        Ff = np.array([r[5] for r in rows])
        i, rule = choose(Ff, names, problem.torque_cap)
        o, s, ix, g, x, f, c = rows[i]
        out["rule"] = rule
        out["chosen"] = {"optimizer": o, "seed": s, "index": ix, "generation": g, "cost": c, "x": x,
                         "gains": dict(zip(problem.space.names, map(float, x))),
                         "objectives": dict(zip(names, map(float, f)))}
    return out


def pareto_csv(problem, p: dict, scen=None) -> str:
    """The front as CSV; ``scen`` ({scenario: (j, m)}, :func:`per_scenario`) adds ``<scenario>:<objective>`` columns."""
    ch = p["chosen"]
    scen = scen or {}
    header = ["optimizer", "seed", "index", "generation", *problem.space.names, *p["objectives"], "cost", "chosen"]
    header += [f"{lb}:{o}" for lb in scen for o in p["objectives"]]
    rows = []
    for j, (o, s, ix, g, x, f, c) in enumerate(p["rows"]):
        chosen = int(ch is not None and (o, s, ix) == (ch["optimizer"], ch["seed"], ch["index"]))
        rows.append([o, s, ix, g, *map(float, x), *map(float, f), float(c), chosen,
                     *(float(v) for F in scen.values() for v in F[j])])
    return csv_text(rows, header)


def pareto_figure(p: dict, all_F: np.ndarray, title: str, fmt: str = "png") -> bytes:
    """The front (points joined in the order of the first objective) over every stable evaluation
    (grey), the chosen point circled; the first two objectives (more are in pareto.csv). The bytes of
    a ``fmt`` (png, pdf, svg) file."""
    from ..report.figures import plt, save

    names = p["objectives"]
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    if len(all_F):
        ax.scatter(all_F[:, 0], all_F[:, 1], s=6, color="0.75", label=f"stable evaluations ({len(all_F)})")
    if p["rows"]:
        Ff = np.array([r[5] for r in p["rows"]])
        ax.plot(Ff[:, 0], Ff[:, 1], "o-", ms=3.5, lw=1.0, label=f"Pareto front ({len(Ff)})")
        c = p["chosen"]["objectives"]
        ax.plot([c[names[0]]], [c[names[1]]], "o", ms=11, mfc="none", mec="C3", mew=2.0, label="chosen")
    else:
        ax.text(0.5, 0.5, "no stable evaluation: no front", transform=ax.transAxes, ha="center")
    unit = {"tracking": "rad", "torque": "N m", "torque_rate": "N m/s", "saturation": "-"}
    ax.set_xlabel(f"{names[0]} [{unit.get(names[0], '')}]")
    ax.set_ylabel(f"{names[1]} [{unit.get(names[1], '')}]")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, fmt)


def per_scenario(problem, V, backend) -> dict:
    """The front's gains ``V`` (j, dim) run again on each training scenario alone: ``{label: (j, m)}``
    objectives, each the mean over that scenario's training runs (a diverged run counts the cost's
    penalty, as in the search)."""
    from .problem import run_cost, run_parts

    if len(V) == 0:
        return {lb: np.zeros((0, len(problem.objectives))) for lb, _ in problem.training}
    results = backend.run(problem.jobs(V, "training"))
    out = {}
    for (label, sc, _pl, seeds), b in zip(problem._set("training"), results):
        per = run_parts(b)
        cols = [run_cost(per, b, sc.duration, {o: 1.0}, problem.diverged_cost).reshape(len(V), len(seeds)).mean(axis=1)
                for o in problem.objectives]
        out[label] = np.column_stack(cols)
    return out


def pareto_files(problem, evals, backend=None, fmt: str = "png") -> tuple[dict, dict]:
    """(:func:`pareto_of`'s dict, {"pareto.csv": text, "pareto.png": bytes, ...}). With several
    training scenarios (and a ``backend``), the front's points are run again on each scenario alone:
    pareto.csv gains the columns ``<scenario>:<objective>``, and ``pareto-<scenario>.png`` draws
    the front's points by that scenario's objectives (the ones non-dominated there joined). ``fmt``:
    the figures' format (png, pdf, svg; the names keep their stem)."""
    from ..compare import file_label
    from .problem import COST_PARTS

    p = pareto_of(problem, evals)
    cols = [COST_PARTS.index(n) for n in p["objectives"]]
    all_F = np.array([[float(e[6 + c]) for c in cols] for e in evals
                      if int(e[-1]) == 0 and all(math.isfinite(float(e[6 + c])) for c in cols)]).reshape(-1, len(cols))
    title = f"{problem.controller.type_name}: " + ", ".join(lb for lb, _ in problem.training)
    files = {f"pareto.{fmt}": pareto_figure(p, all_F, title, fmt)}
    scen = {}
    if len(problem.training) > 1 and backend is not None:
        V = np.array([r[4] for r in p["rows"]]).reshape(len(p["rows"]), problem.space.dim)
        scen = per_scenario(problem, V, backend)
        ch = p["chosen"]
        for label, F in scen.items():
            nd = nondominated(F)
            sub = {"objectives": p["objectives"], "rows": [(*r[:5], F[i], r[6]) for i, r in enumerate(p["rows"]) if i in set(nd)],
                   "chosen": None}
            if ch is not None:
                i = next(i for i, r in enumerate(p["rows"]) if (r[0], r[1], r[2]) == (ch["optimizer"], ch["seed"], ch["index"]))
                sub["chosen"] = {"objectives": dict(zip(p["objectives"], map(float, F[i])))}
            sub["rows"].sort(key=lambda r: float(r[5][0]))
            files[f"pareto-{file_label(label)}.{fmt}"] = pareto_figure(sub, F, f"{problem.controller.type_name} on {label} "
                                                                       "(the search's front, run on this scenario alone)", fmt)
    files["pareto.csv"] = pareto_csv(problem, p, scen)
    return p, files


def pareto_md(p: dict, fmt: str = "png") -> str:
    """The report's section on the front (from summary.json's ``pareto``)."""
    L = ["", "## Pareto front", "",
         f"- Objectives (each the mean over the training runs, minimized): {', '.join(p['objectives'])}.",
         f"- {p['n_front']} non-dominated of {p['n_stable']} stable evaluations ({p['n_evaluations']} in all; "
         "an evaluation with a diverged training run is not on the front)."]
    if p["hypervolume"] is not None:
        L.append(f"- Hypervolume (pymoo) {p['hypervolume']:.6g} against the reference point "
                 f"({', '.join(f'{v:.4g}' for v in p['reference_point'])}) (the worst stable value of each objective); per seed: "
                 + ", ".join(f"{k} {v:.6g}" for k, v in p["hypervolume_per_seed"].items()) + ".")
    c = p["chosen"]
    if c is None:
        L.append("- No stable evaluation: no point chosen; best.toml holds the lowest weighted cost.")
    else:
        L.append(f"- Chosen by {p['rule']}: {c['optimizer']} seed {c['seed']} evaluation {c['index']}, "
                 + ", ".join(f"{k} {v:.4g}" for k, v in c["objectives"].items()) + "; its gains are best.toml's.")
    L += ["- `pareto.csv`: the front (gains, objectives, cost, the chosen row marked; with several training scenarios also "
          "each scenario's objectives, `<scenario>:<objective>`, from the front's points run on it alone); "
          f"`pareto.{fmt}`: the front over every stable evaluation; `pareto-<scenario>.{fmt}`: the front's points on each "
          "training scenario.", ""]
    return "\n".join(L)

"""``tune()``: run optimizers on a tuning problem at equal budgets and seeds, log every evaluation,
resume after an interruption, and write the best gains, the evaluations, the convergence curves
and a report.

Every generation of every (optimizer, seed) is asked first, and all of their candidates are
evaluated in *one* batch call (all cores, or the dask cluster), then told back.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .. import provenance
from ..errors import ConfigError
from ..text import brief as _shown
from .problem import COST_PARTS, Problem, fingerprint_diff, load_problem
from .store import STORE_NAME, LogLock, Store, bad_state, csv_text, read_evals, read_fingerprint, read_log

ALL = "all"
MAX_SEEDS = 1000
MAX_EVALUATIONS = 2_000_000  #: evaluations of one tuning (every one is kept in memory for the report)
MAX_BUDGET = MAX_EVALUATIONS
MAX_GENERATION_RUNS = 1_000_000  #: simulations in one batch call (a generation, or the report's held-out runs)
MAX_WORKERS = 1024


def optimizer_names(spec) -> list[str]:
    """``"bat"``, ``"bat,gwo"`` or ``"all"`` (the single-objective ones) -> the list of optimizer names (validated)."""
    from .optimizers import MULTI_OBJECTIVE, OPTIMIZERS

    if isinstance(spec, str):
        names = [s.strip() for s in spec.split(",") if s.strip()]
    elif isinstance(spec, (list, tuple)):
        names = list(spec)
    else:
        raise ConfigError(f"optimizers = {str(spec)[:40]!r} must be a name, a comma-separated string or a list of names; "
                          f"use one of {', '.join(OPTIMIZERS)} or all")
    if names == [ALL]:
        return list(OPTIMIZERS)
    if not names:
        raise ConfigError(f"--optimizer is empty; use one of {', '.join(OPTIMIZERS)} or all")
    for n in names:
        if n not in OPTIMIZERS and n not in MULTI_OBJECTIVE:
            raise ConfigError(f"--optimizer {str(n)[:80]!r} is unknown; use one of {', '.join(OPTIMIZERS)}, a comma-separated list, or all "
                              f"(or {', '.join(MULTI_OBJECTIVE)} with [tuning] objectives)")
    if len(set(names)) != len(names):
        raise ConfigError(f"--optimizer {','.join(names)} names one twice; give each once")
    return names


def _whole(flag, v, lo, hi) -> int:
    """``v`` as an int if it is a whole number (int or numpy integer) from lo to hi, else ConfigError."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
        shown = repr(v) if isinstance(v, (int, np.integer)) else _shown(v)
        raise ConfigError(f"{flag} {shown if len(shown) <= 40 else shown[:40] + '…'} must be a whole number from {lo} to {hi}")
    return int(v)


def _check_counts(problem: Problem, budget, seeds):
    budget = _whole("--budget", budget, 1, MAX_BUDGET)
    seeds = _whole("--seeds", seeds, 1, MAX_SEEDS)
    if budget < problem.popsize:
        raise ConfigError(
            f"--budget {budget} is below one population of {problem.popsize} (tuning.popsize); "
            f"raise --budget to at least {problem.popsize} or lower tuning.popsize"
        )
    return budget, seeds


def _check_sizes(problem: Problem, names, budget, seeds):
    """Refuse up front what cannot fit: too many evaluations in all, or too many simulations in one
    batch (a generation of every optimizer and seed, or the report's held-out runs)."""
    total = budget * seeds * len(names)
    if total > MAX_EVALUATIONS:
        raise ConfigError(f"--budget {budget} x --seeds {seeds} x {len(names)} optimizer(s) is {total} evaluations, more than "
                          f"the {MAX_EVALUATIONS} a tuning keeps in memory for its report; lower --budget or --seeds, or tune fewer optimizers")
    runs = problem.n_runs("training")
    gen = len(names) * seeds * problem.popsize * runs
    if gen > MAX_GENERATION_RUNS:
        raise ConfigError(f"one generation would be {gen} simulations (tuning.popsize {problem.popsize} x {runs} runs per evaluation "
                          f"(tuning.draws x scenarios) x {seeds} seed(s) x {len(names)} optimizer(s)), more than the "
                          f"{MAX_GENERATION_RUNS} one batch holds in memory; lower tuning.popsize, tuning.draws or --seeds")
    hold = 2 * problem.n_runs("holdout")
    if hold > MAX_GENERATION_RUNS:
        raise ConfigError(f"the report's held-out batch would be {hold} simulations, more than the {MAX_GENERATION_RUNS} one batch "
                          "holds in memory; lower tuning.holdout_draws or give fewer holdout files")


def _check_workers(workers) -> int:
    return _whole("workers", workers, 1, MAX_WORKERS)


def _make(name, problem, budget, seed):
    from .optimizers import MULTI_OBJECTIVE, make_optimizer

    opts = {"n_obj": len(problem.objectives)} if name in MULTI_OBJECTIVE else {}
    return make_optimizer(name, dim=problem.space.dim, popsize=problem.popsize, budget=budget, seed=seed, **opts)


def check_objectives(problem: Problem, names) -> None:
    """A multi-objective problem takes only the multi-objective optimizers, and they only it."""
    from .optimizers import MULTI_OBJECTIVE

    where = problem.path
    for n in names:
        if problem.objectives and n not in MULTI_OBJECTIVE:
            raise ConfigError(f"{where}: tuning.objectives = {list(problem.objectives)} asks for a Pareto front, which the "
                              f"single-objective {n!r} cannot search; use --optimizer nsga2 (or remove tuning.objectives to "
                              "tune the weighted cost)")
        if not problem.objectives and n in MULTI_OBJECTIVE:
            raise ConfigError(f"{where}: --optimizer {n} searches a Pareto front; give [tuning] objectives = "
                              "[\"tracking\", \"torque\"] (two or more of the cost's parts), or use a single-objective optimizer")


def prepare(path, out_dir, optimizers="bat", budget=3000, seeds=5, resume=False):
    """Validate everything (nothing is written): (problem, names, fingerprint, store path, resuming).
    ``path``: a tuning file, or a :class:`Problem` already read (``kneelab benchmark``'s)."""
    from .._io import check_out_dir

    out = check_out_dir(out_dir)
    problem = path if isinstance(path, Problem) else load_problem(path)
    names = optimizer_names(optimizers)
    check_objectives(problem, names)
    budget, seeds = _check_counts(problem, budget, seeds)
    _check_sizes(problem, names, budget, seeds)
    for n in names:  # the optimizers' own checks (e.g. DE's smallest population), before anything is written
        _make(n, problem, budget, 0)
    fp = {**problem.fingerprint(), "optimizers": names, "budget": int(budget), "seeds": int(seeds)}
    store = out / STORE_NAME
    return problem, names, fp, store, _check_store(out, fp, resume)


def _check_store(out, fp, resume) -> bool:
    """Whether ``out`` holds a log to resume: refused without ``resume``, or if it is not a log of
    this problem. The log is read read-only, so a refused file is left as it was."""
    store = out / STORE_NAME
    if not store.exists():
        return False
    if not resume:
        raise ConfigError(
            f"{str(out)!r} already holds a tuning log ({STORE_NAME}); add --resume to continue it, or choose another --out"
        )
    old = read_fingerprint(store)
    diff = fingerprint_diff(old, fp)
    if diff:
        detail = "; ".join(f"{k}: log {brief(old.get(k))} vs now {brief(fp.get(k))}" for k in diff)
        raise ConfigError(f"--resume: the log in {str(out)!r} is of a different problem ({', '.join(diff)} differ: {detail}); "
                          "rerun with the same file and options, or choose another --out")
    return True


def restore(problem: Problem, names, budget, seeds, store_path):
    """The optimizers of every (optimizer, seed) and their generation counts, restored from the log
    ``store_path`` (read-only; every state and evaluation row checked: ConfigError naming the
    first that is not what this problem wrote)."""
    from .optimizers import StateError, state_from_json

    opts = {(n, s): _make(n, problem, budget, s) for n in names for s in range(seeds)}
    gens = {k: 0 for k in opts}
    states, counts = read_log(store_path, problem.space.dim)
    for (o, s), (gen, blob) in sorted(states.items()):
        if (o, s) not in opts:
            raise bad_state(store_path, str(o)[:40], s, "no such optimizer and seed in this run")
        opt = opts[(o, s)]
        try:
            opt.set_state(state_from_json(blob), same_settings=True)
        except StateError as exc:
            raise bad_state(store_path, o, s, exc.reason) from None
        if gen != opt.iteration:
            raise bad_state(store_path, o, s, f"its row says generation {gen}, its state {opt.iteration}")
        gens[(o, s)] = gen
    for key in sorted(set(counts) | set(opts), key=str):
        n = opts[key].n_evals if key in opts else None
        if counts.get(key, 0) != n:
            o, s = key
            raise ConfigError(f"{str(store_path)!r} is not a consistent tuning log ({counts.get(key, 0)} evaluations of "
                              f"{str(o)[:40]} seed {s}, its state says {n}); remove it or choose another --out")
    _check_evals(problem, opts, gens, store_path)
    return opts, gens


def _check_evals(problem, opts, gens, store_path):
    """The evaluation rows against the problem and the states (the log is untrusted input): gains
    finite and inside the bounds, costs finite, generations 1 .. the state's in order, and the
    lowest cost and its gains the state's best. Else one ConfigError naming the first bad row."""
    space = problem.space
    lo = np.array([c.low for c in space.coords])
    hi = np.array([c.high for c in space.coords])
    slack = 1e-9 * (hi - lo)
    for (o, s), (g, x, c) in sorted(read_evals(store_path, space.dim).items()):
        opt = opts[(o, s)]

        def bad(i, what):
            return ConfigError(f"{str(store_path)!r}: evaluation {i} of {o} seed {s} {what}: the log was not written by this "
                               "problem's run (or was altered); remove it or choose another --out")

        out = ~np.all(np.isfinite(x) & (x >= lo - slack) & (x <= hi + slack), axis=1)
        if out.any():
            i = int(np.argmax(out))
            raise bad(i, f"has gains {brief(x[i].tolist())} outside the bounds")
        if not np.all(np.isfinite(c)):
            raise bad(int(np.argmax(~np.isfinite(c))), "has a cost that is not a finite number")
        prev = np.concatenate([[1], g[:-1]])
        order = (g < prev) | (g > prev + 1) | (g > gens[(o, s)])
        order[0] = g[0] != 1
        if order.any() or g[-1] != gens[(o, s)]:
            i = int(np.argmax(order)) if order.any() else len(g) - 1
            raise bad(i, f"is in generation {int(g[i])}, out of the order 1 .. {gens[(o, s)]}")
        if problem.objectives:  # NSGA-II's best is its first objective's, not the log's weighted cost
            continue
        i = int(np.argmin(c))
        if c[i] != opt.best_f or not np.array_equal(space.values(opt.best_x[None, :])[0], x[i]):
            raise bad(i, f"has the lowest cost {c[i]:.6g}, but the state's best is {opt.best_f:.6g}")


def brief(v, n=100) -> str:
    t = json.dumps(v)
    return t if len(t) <= n else t[: n - 1] + "…"


def tune(path, out_dir, optimizers="bat", budget: int = 3000, seeds: int = 5, backend: str = "local", scheduler=None,
         resume: bool = False, progress: bool = False, workers: int = 2, fmt: str = "png") -> dict:
    """Tune the controller of the scenario/suite file ``path``; write the outputs into ``out_dir``.

    Returns the summary (also ``summary.json``). Interrupt it at any time: ``resume=True`` continues
    from ``out_dir/tuning.sqlite`` to the same result, bit for bit. ``budget``, ``seeds`` and
    ``workers`` (the dask ``LocalCluster``'s processes, >= 1) are whole numbers: ``int`` or a numpy
    integer. Everything is checked before anything is written; while it runs it holds
    ``out_dir/tuning.lock``, and a second ``tune`` into the same folder is refused. ``fmt`` (png,
    pdf or svg) is the convergence figure's format; it is not part of the log's fingerprint.
    """
    from ..backends import Backend
    from ..cliutil import figure_format_error

    if figure_format_error(fmt):  # checked before the lock, without importing matplotlib
        raise ConfigError(figure_format_error(fmt))
    workers = _check_workers(workers)
    problem, names, fp, store_path, resuming = prepare(path, out_dir, optimizers, budget, seeds, resume)
    budget, seeds = fp["budget"], fp["seeds"]
    with Backend(backend, scheduler, workers=workers) as be:
        store_path.parent.mkdir(parents=True, exist_ok=True)
        with LogLock(store_path.parent):
            resuming = _check_store(store_path.parent, fp, resume)  # again, holding the lock
            restored = restore(problem, names, budget, seeds, store_path) if resuming else None
            try:
                with Store(store_path, create=True) as store:
                    if not resuming:
                        store.set_meta(fp)
                    run_optimizers(problem, names, budget, seeds, be, store, progress, restored)
                    evals = list(store.evals())
            except Exception:
                if not resuming:
                    _remove_if_empty(store_path)  # a new log without one generation would only block a rerun
                raise
            summary, files = finish(problem, names, budget, seeds, evals, be, fmt)
            _write(out_dir, files)
    return summary


def _remove_if_empty(store_path):
    try:
        with Store(store_path, create=False) as s:
            empty = s.count() == 0
    except Exception:  # noqa: BLE001 - leave a log that cannot even be counted as it is
        return
    if empty:
        for suffix in ("", "-wal", "-shm"):
            Path(str(store_path) + suffix).unlink(missing_ok=True)


def _write(out_dir, files):
    from .._io import Staged

    with Staged(out_dir) as st:
        for k, v in files.items():
            st.write(k, v)
        st.commit()


def run_optimizers(problem: Problem, names, budget, seeds, backend, store, progress=False, restored=None):
    """Ask every unfinished (optimizer, seed), evaluate all their candidates in one batch, tell,
    and log the generation in one transaction; until every optimizer has spent its budget.
    ``restored``: :func:`restore`'s (optimizers, generations) to continue from (None: start)."""
    if restored is None:
        opts = {(n, s): _make(n, problem, budget, s) for n in names for s in range(seeds)}
        gens = {k: 0 for k in opts}
    else:
        opts, gens = restored
    total = len(opts) * budget
    done0 = sum(o.n_evals for o in opts.values())
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=total, initial=done0, unit="eval", desc="tune", leave=False, disable=not sys.stderr.isatty())
    best = min((o.best_f for o in opts.values() if o.n_evals), default=math.inf)
    try:
        while True:
            live = [k for k, o in opts.items() if not o.done]
            if not live:
                break
            asks = [(k, opts[k].ask()) for k in live]
            U = np.concatenate([u for _, u in asks])
            V = problem.space.values(U)
            res = problem.evaluate(V, backend)
            rows, states, a = [], {}, 0
            for k, u in asks:
                b = a + len(u)
                o = opts[k]
                first = o.n_evals
                o.tell(u, res["objectives"][a:b] if problem.objectives else res["cost"][a:b])
                gens[k] += 1
                for j in range(len(u)):
                    rows.append((k[0], k[1], first + j, gens[k], V[a + j], {p: res[p][a + j] for p in ("cost", *COST_PARTS, "diverged")}))
                states[k] = (gens[k], o.get_state())
                a = b
            store.save_generation(rows, states)
            best = min(best, float(np.min(res["cost"])))
            if bar is not None:
                bar.update(len(U))
                bar.set_postfix_str(f"best {best:.4g}")
    finally:
        if bar is not None:
            bar.close()


# --------------------------------------------------------------------- results
def _curves(evals, names, seeds, budget):
    """{optimizer: (seeds, budget) best-so-far cost after each evaluation}."""
    out = {n: np.full((seeds, budget), np.nan) for n in names}
    for o, s, i, _g, _x, cost, *_ in evals:
        if o in out and s < seeds and i < budget:
            out[o][s, i] = cost
    return {n: np.fmin.accumulate(np.where(np.isnan(c), np.inf, c), axis=1) for n, c in out.items()}


def finish(problem: Problem, names, budget, seeds, evals, backend, fmt="png"):
    """The summary and the output files from the complete log (convergence.<fmt>: png, pdf or svg)."""
    from ..config import scenario_to_toml

    space = problem.space
    header = ["optimizer", "seed", "index", "generation", *space.names, "cost", *COST_PARTS, "diverged"]
    rows = [[o, s, i, g, *map(float, x), float(c), *map(float, parts), int(dv)] for o, s, i, g, x, c, *parts, dv in evals]
    files = {"evaluations.csv": csv_text(rows, header)}
    curves = _curves(evals, names, seeds, budget)
    conv = []
    for n, c in curves.items():
        for i in range(budget):
            col = c[:, i]
            conv.append([n, i + 1, float(np.median(col)), float(np.min(col)), float(np.max(col))])
    files["convergence.csv"] = csv_text(conv, ["optimizer", "evaluations", "best_cost_median", "best_cost_min", "best_cost_max"])

    finals = {n: c[:, -1] for n, c in curves.items()}
    per_run_best = {}
    for o, s, _i, _g, x, c, *_ in evals:
        if (o, s) not in per_run_best or c < per_run_best[(o, s)][0]:
            per_run_best[(o, s)] = (c, x)
    (bo, bs), (bc, bx) = min(per_run_best.items(), key=lambda kv: (kv[1][0], kv[0]))
    pareto = None
    if problem.objectives:
        from .pareto import pareto_files

        pareto, pfiles = pareto_files(problem, evals, backend, fmt)
        files.update(pfiles)
        if pareto["chosen"] is not None:
            ch = pareto["chosen"]
            bo, bs, bc, bx = ch["optimizer"], ch["seed"], ch["cost"], np.array(ch["x"])
    start = space.start()
    V = np.vstack([bx, start])
    train = problem.evaluate(V, backend, "training")
    if not math.isclose(float(train["cost"][0]), float(bc), rel_tol=1e-9, abs_tol=1e-300):
        raise ConfigError(f"the log's best evaluation ({bo} seed {bs}) costs {bc:.9g} by the log but {train['cost'][0]:.9g} run "
                          "again: the log was altered or written by another version; remove it or choose another --out")
    hold = problem.evaluate(V, backend, "holdout") if problem.n_runs("holdout") else None
    head = (f"# kneelab tune: the best gains of {names if len(names) > 1 else names[0]} over {seeds} seed(s), "
            f"budget {budget}; cost {bc:.6g} (start: {train['cost'][1]:.6g})\n")
    tuned = space.controller(bx)
    for i, (label, sc) in enumerate(problem.training):
        text = scenario_to_toml(sc.replace(controller=tuned, name=f"{sc.name}-tuned"))
        if i == 0:
            more = "" if len(problem.training) == 1 else (
                f"# the first of {len(problem.training)} training scenarios ({label}); each of them with these gains: "
                + ", ".join(best_file(lb) for lb, _ in problem.training) + "\n")
            files["best.toml"] = head + more + text
        if len(problem.training) > 1:
            files[best_file(label)] = head + f"# training scenario {label}\n" + text
    summary = {
        "problem": problem.path, "controller": problem.controller.type_name, "optimizers": names, "budget": budget,
        "seeds": seeds, "popsize": problem.popsize, "runs_per_evaluation": problem.n_runs("training"),
        "bounds": space.describe(), "cost_weights": problem.weights,
        "best": {"optimizer": bo, "seed": int(bs), "cost": float(bc), "gains": dict(zip(space.names, map(float, bx))),
                 "on_bound": space.on_bound(bx)},
        "start": {"gains": dict(zip(space.names, map(float, start))), "cost": float(train["cost"][1])},
        "training": {k: [float(v) for v in train[k]] for k in ("cost", *COST_PARTS, "diverged")},
        "holdout": None if hold is None else {k: [float(v) for v in hold[k]] for k in ("cost", *COST_PARTS, "diverged")},
        "final_best_cost": {n: [float(v) for v in f] for n, f in finals.items()},
    }
    if pareto is not None:
        summary["pareto"] = {k: v for k, v in pareto.items() if k not in ("chosen", "rows")}
        summary["pareto"]["n_front"] = len(pareto["rows"])
        summary["pareto"]["chosen"] = None if pareto["chosen"] is None else {
            k: v for k, v in pareto["chosen"].items() if k != "x"}
    from .report import convergence_figure, report_md

    files["report.md"] = report_md(summary, problem, fmt)
    if pareto is not None:
        from .pareto import pareto_md

        files["report.md"] += pareto_md(summary["pareto"], fmt)
    title = f"{problem.controller.type_name}: best cost against evaluations ({seeds} seed(s), budget {budget})"
    files[f"convergence.{fmt}"] = convergence_figure(curves, float(train["cost"][1]), title, fmt)
    block = provenance.provenance()  # in the files only: the returned summary is the same run to run
    files["report.md"] = provenance.with_line(files["report.md"], block)
    from ..report.html import tune_page

    files["report.html"] = tune_page(summary, evals, curves, pareto, files["report.md"], COST_PARTS, provenance=block).write
    files["summary.json"] = json.dumps(provenance.stamped(_clean(summary), block), indent=2, allow_nan=False) + "\n"
    return summary, files


def best_file(label: str) -> str:
    """The file of a training scenario with the tuned gains, for a suite of several:
    ``best-<label>.toml`` (a "/" in the label, from scenarios that share a file stem, as "--")."""
    from ..compare import file_label

    return f"best-{file_label(label)}.toml"


def _clean(v):
    """JSON-safe: NaN and infinities become null."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


__all__ = ["tune", "prepare", "optimizer_names", "restore", "run_optimizers", "finish"]

"""``kneelab benchmark SUITE --budget N --seeds S --out DIR [--optimizer cmaes] [--backend dask]
[--resume]``: a fair comparison of a suite's controllers.

1. **Tuning, the same for every controller.** Each ``[[controller]]`` of the suite is tuned by
   ``kneelab tune`` (its store, resume and backends) with the same optimizer, budget, seeds, cost
   and training runs: the suite's scenarios, its ``[uncertainty]`` plants and ``suite.seeds``
   draws (``tuning.draws``). The suite's ``[tuning]`` table is tune's, except that ``bounds`` is a
   table per controller label (``[tuning.bounds.PID] kp2 = [10.0, 1000.0]``); a controller
   without one gets :func:`default_bounds`. Each tuning's files are in ``DIR/tune/<label>/``.
2. **Judging, on held-out runs.** Every controller at its given gains (``"<label> given"``) and
   tuned (``"<label> tuned"``) runs through ``kneelab compare``'s machinery
   (:func:`kneelab.compare.run_suite`: summary.csv, pairs.csv, runs.csv, report.md, figures) on
   the held-out conditions: each training scenario with other plants (the uncertainty's seed + 1)
   and other sensor noise (the scenario's seed + 1), and each ``tuning.holdout`` scenario file
   (drawn the same way), ``tuning.holdout_draws`` runs each (default 10). No held-out run is one
   the tuning saw.

Bad input (a suite without controllers, bounds for a label no controller has, an unknown
objective, a budget below one generation, ...) is refused in one sentence before anything is
written. The same seeds give byte-identical summary.csv, pairs.csv and pareto.csv; an interrupted
benchmark continues with ``--resume`` (every finished tuning generation is in its store; the
held-out runs are run again, deterministically).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import logging
import math
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..text import brief, kind_of, printable_key
from ..schema import Integer, Names, Table, keys_from_table, param
from .problem import TuningKeys
from .store import csv_text

DEFAULT_BOX = 10.0  #: a default bound is [v / 10, 10 v] around the controller's given value v
#: units of elements no default bound searches: angles, times, rates of thresholds and boundary
#: layers, filter cut-offs and phases of the gait cycle (settings of a state machine or a filter, not gains)
NOT_GAIN_UNITS = ("rad", "s", "rad/s", "Hz", "cycle")
DEFAULT_HOLDOUT_DRAWS = 10
TUNE_DIR = "tune"


def _joint_of(field_spec, index: int, size: int) -> int | None:
    """The joint (1 or 2) an element acts on, or None when its field is not per joint: per-link
    vectors ("link 1, link 2"), and the backstepping family's c1 .. c4 (c1, c2: link 1; c3, c4:
    link 2, Table II's order)."""
    names = [s.strip() for s in (getattr(field_spec, "names", "") or "").split(",")]
    if names == ["link 1", "link 2"]:
        return index + 1
    if names == ["c1", "c2", "c3", "c4"]:
        return 1 if index < 2 else 2
    return None


def default_bounds(ctrl, knee_only: bool) -> dict:
    """The bounds of a controller that ``[tuning.bounds]`` does not name, derived from its registry
    fields: every element of a numeric field whose unit is not in :data:`NOT_GAIN_UNITS`, whose
    given value v is > 0 and (knee-only scenarios) which does not act on joint 1 (the thigh follows
    the wearer there, so its gains change nothing) gets ``[v / DEFAULT_BOX, v * DEFAULT_BOX]``
    (searched on a log scale), narrowed to what the field accepts. An element with v = 0 keeps 0
    (no box scales from it): name it in ``[tuning.bounds.<label>]`` to search it.
    Returns ``{element name: [low, high]}`` in the fields' order."""
    from ..schema import spec_fields
    from .space import SearchSpace, element_names

    inv = {v: k for k, v in element_names(ctrl).items()}
    out = {}
    for f in spec_fields(ctrl):
        spec = f.metadata["spec"]
        if not spec.numeric or spec.size < 1 or (spec.unit or "") in NOT_GAIN_UNITS:
            continue
        vals = np.asarray(getattr(ctrl, f.name), dtype=float).reshape(-1)
        for i, v in enumerate(vals):
            if not (math.isfinite(v) and v > 0):
                continue
            if knee_only and _joint_of(spec, i, spec.size) == 1:
                continue
            name = inv.get((f.name, i), f.name)
            lo, hi = float(v) / DEFAULT_BOX, float(v) * DEFAULT_BOX
            high = getattr(spec, "high", None)
            if high is not None and math.isfinite(high) and hi > high:
                hi = float(high)
            try:
                SearchSpace(ctrl, {name: [lo, hi]})
            except ConfigError:
                continue  # a field that refuses the box's ends (its own range): left at its value
            out[name] = [lo, hi]
    return out


@dataclasses.dataclass
class Benchmark:
    """A benchmark file, read and checked (:func:`load_benchmark`)."""

    path: Path
    name: str
    controllers: list  #: [(label, controller at its given gains)]
    problems: list  #: [(label, tuning Problem)]
    bounds_from: dict  #: {label: "file" | "default"}
    holdout: list  #: [(label, Experiment)] the held-out scenarios (other draws already set)
    holdout_draws: int
    unc: object  #: the held-out plants' Uncertainty (or None: each scenario's own, seed + 1)
    training_labels: list


@dataclasses.dataclass(frozen=True)
class BenchmarkTuning(TuningKeys):
    """A benchmark suite's ``[tuning]``: tune's keys (:class:`kneelab.tuning.problem.TuningKeys`),
    with ``bounds`` a table per controller label and held-out runs of the benchmark's own."""

    bounds: dict | None = param(None, Table(what="a table per controller label, e.g. [tuning.bounds.PID] kp2 = [10.0, 1000.0]",
                                            optional=True),
                                "`[tuning.bounds.<label>]` per controller label: the gains searched and their ranges; "
                                "a label without one: default boxes")
    holdout: tuple = param((), Names(item="scenario file name", example='["walk-very-fast.toml"]'),
                           "held-out scenario files (relative to this file), drawn like the training scenarios' other draws")
    holdout_draws: int = param(DEFAULT_HOLDOUT_DRAWS, Integer(low=1, high=100_000,
                                                              what="a whole number from 1 to 100000 (the held-out runs per scenario)"),
                               "runs per held-out scenario (the judging's, not the tuning's)")


def _read(path):
    from ..config import read_toml

    return read_toml(path, "a benchmark suite", what="suite file", fix="give the path of a suite .toml file",
                     empty="give a [suite] table, [[controller]] tables and a [tuning] table")[0]


def _other_draws(exp):
    """``exp`` with other sensor noise (its seed + 1) and, if it has an uncertainty, other plants (seed + 1)."""
    changes = {"seed": exp.seed + 1}
    if exp.uncertainty is not None:
        changes["uncertainty"] = dataclasses.replace(exp.uncertainty, seed=exp.uncertainty.seed + 1)
    return exp.replace(**changes)


def load_benchmark(path) -> Benchmark:
    """Read a benchmark suite (see the module docstring); bad input raises one ConfigError."""
    from ..compare import suite_from_dict
    from .problem import holdout_files, problem_from_dict

    path = Path(path)
    where = str(path)
    d = _read(path)
    t = d.get("tuning", {})
    if not isinstance(t, dict):
        raise ConfigError(f"{where}: tuning must be a table, got {kind_of(t)}")
    keys = keys_from_table(BenchmarkTuning, t, "tuning", where)
    suite_only = {k: v for k, v in d.items() if k != "tuning"}
    name, scenarios, _seeds, controllers, unc = suite_from_dict(suite_only, path)
    tables = d["controller"] if isinstance(d["controller"], list) else [d["controller"]]
    labels = [lb for lb, _ in controllers]
    bounds = keys.bounds or {}
    for lb, b in bounds.items():
        if lb not in labels:
            raise ConfigError(f"{where}: tuning.bounds.{printable_key(lb)} names no [[controller]] label; the labels are "
                              f"{', '.join(labels)}")
        if not isinstance(b, dict) or not b:
            raise ConfigError(f"{where}: tuning.bounds.{printable_key(lb)} must be a table of gain = [low, high], got {brief(b)}")
    knee_only = all(sc.model.actuated == "knee" for _, sc in scenarios)
    problems, bounds_from = [], {}
    for (label, ctrl), table in zip(controllers, tables):
        if label in bounds:
            b, bounds_from[label] = bounds[label], "file"
        else:
            b, bounds_from[label] = default_bounds(ctrl, knee_only), "default"
            if not b:
                raise ConfigError(f"{where}: controller {label!r} ({ctrl.type_name}) has no gain a default bound can search "
                                  f"(every one is 0 or a threshold); give [tuning.bounds.{label}]")
        tt = {k: v for k, v in t.items() if k not in ("bounds", "holdout", "holdout_draws")}
        tt.update(bounds=b, holdout=[], holdout_draws=0)  # the held-out runs are the benchmark's own (compare's)
        one = {**copy.deepcopy(suite_only), "controller": [dict(table)], "tuning": tt}
        try:
            problems.append((label, problem_from_dict(one, path)))
        except ConfigError as exc:
            msg = str(exc)
            if label in bounds and "tuning.bounds." in msg:
                msg = msg.replace("tuning.bounds.", f"tuning.bounds.{label}.", 1)
            raise ConfigError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    hd = keys.holdout_draws
    held = []
    for lb, sc in scenarios:
        if unc is not None:
            sc = sc.replace(uncertainty=unc)
        if sc.sensors.random or sc.uncertainty is not None:
            held.append((f"{lb}-other-draws", _other_draws(sc)))
    for f, exp in holdout_files(keys.holdout, path, where, "kneelab benchmark"):
        if unc is not None:
            exp = exp.replace(uncertainty=unc)
        exp = _other_draws(exp)
        for label, ctrl in controllers:
            try:
                exp.replace(controller=ctrl)
            except ConfigError as exc:
                raise ConfigError(f"{where}: held-out scenario {f!r} cannot run controller {label!r}: {exc}") from None
        held.append((Path(f).stem, exp))
    if not held:
        raise ConfigError(f"{where}: no held-out runs: the training scenarios are deterministic (no sensor noise, no "
                          "[uncertainty]) and tuning.holdout names no file; give held-out scenarios")
    return Benchmark(path, name, controllers, problems, bounds_from, held, hd, None, [lb for lb, _ in scenarios])


def benchmark(path, out_dir, optimizer=None, budget: int = 300, seeds: int = 3, backend: str = "local", scheduler=None,
              resume: bool = False, progress: bool = False, say=None, fmt: str = "png") -> dict:
    """Run the benchmark of the suite ``path`` into ``out_dir`` (see the module docstring).
    ``fmt``: the figures' format (png, pdf, svg), compare's and each tuning's.
    ``optimizer``: default ``"nsga2"`` when ``[tuning] objectives`` is given, else ``"cmaes"``.
    ``say(text)`` hears the progress (default: the ``kneelab`` logger at INFO).
    Returns ``{"rows", "pairs", "tuned": {label: tune's summary}, "seconds"}``."""
    from .._io import check_out_dir
    from ..compare import file_label, run_suite
    from ..report.html import benchmark_part
    from .tune import prepare, tune

    from ..cliutil import figure_format_error

    if figure_format_error(fmt):  # before any work, without importing matplotlib
        raise ConfigError(figure_format_error(fmt))
    t0 = time.monotonic()
    say = say or logging.getLogger("kneelab").info  # the CLI passes its stdout; a library call logs its progress
    out = check_out_dir(out_dir)
    bench = load_benchmark(path)
    mo = bool(bench.problems[0][1].objectives)
    opt = optimizer if optimizer is not None else ("nsga2" if mo else "cmaes")
    dirs = {label: out / TUNE_DIR / file_label(label) for label, _ in bench.problems}
    for label, problem in bench.problems:  # everything checked before anything is written
        try:
            prepare(problem, dirs[label], opt, budget, seeds, resume)
        except ConfigError as exc:
            raise ConfigError(f"controller {label!r}: {exc}") from None
    tuned, summaries = {}, {}
    for i, (label, problem) in enumerate(bench.problems, 1):
        say(f"[{i}/{len(bench.problems)}] tuning {label} ({problem.controller.type_name}): {problem.space.dim} gain(s) "
            f"({bench.bounds_from[label]} bounds), {opt}, budget {budget} x {seeds} seed(s), "
            f"{problem.n_runs('training')} run(s) per evaluation")
        s = tune(problem, dirs[label], opt, budget, seeds, backend=backend, scheduler=scheduler, resume=resume, progress=progress,
                 fmt=fmt)
        summaries[label] = s
        x = np.array([s["best"]["gains"][n] for n in problem.space.names])
        tuned[label] = problem.space.controller(x)
    controllers = []
    for label, ctrl in bench.controllers:
        controllers += [(f"{label} given", ctrl), (f"{label} tuned", tuned[label])]
    extra = {"gains.csv": gains_csv(bench, summaries)}
    if mo:
        extra["pareto.csv"] = pareto_csv(bench, dirs)
    say(f"held-out runs: {len(controllers)} controllers x {len(bench.holdout)} scenario(s) x {bench.holdout_draws} draws")
    res = run_suite(out, bench.name, bench.holdout, bench.holdout_draws, controllers, None, backend, scheduler, progress,
                    extra_files=extra, appendix=appendix_md(bench, summaries, opt, budget, seeds),
                    html_parts=[benchmark_part(bench, summaries, dirs)], fmt=fmt)
    res["tuned"] = summaries
    res["seconds"] = time.monotonic() - t0
    return res


def gains_csv(bench: Benchmark, summaries: dict) -> str:
    rows = []
    for label, problem in bench.problems:
        s = summaries[label]
        on = {x.split(" ")[0] for x in s["best"]["on_bound"]}
        for b in s["bounds"]:
            n = b["name"]
            rows.append([label, problem.controller.type_name, n, float(s["start"]["gains"][n]), float(s["best"]["gains"][n]),
                         float(b["low"]), float(b["high"]), b["scale"], bench.bounds_from[label], int(n in on)])
    return csv_text(rows, ["controller", "type", "gain", "given", "tuned", "low", "high", "scale", "bounds", "on_bound"])


def pareto_csv(bench: Benchmark, dirs: dict) -> str:
    """Every controller's front (its tune/<label>/pareto.csv) in one table; the gains as ``name=value`` pairs."""
    rows, objectives = [], None
    for label, problem in bench.problems:
        with open(dirs[label] / "pareto.csv", newline="") as fh:
            r = list(csv.DictReader(fh))
        objectives = list(problem.objectives)
        for row in r:
            gains = "; ".join(f"{n}={row[n]}" for n in problem.space.names)
            rows.append([label, row["optimizer"], int(row["seed"]), int(row["index"]), int(row["generation"]),
                         *(row[o] for o in objectives), row["cost"], int(row["chosen"]), gains])
    return csv_text(rows, ["controller", "optimizer", "seed", "index", "generation", *objectives, "cost", "chosen", "gains"])


def appendix_md(bench: Benchmark, summaries: dict, opt: str, budget: int, seeds: int) -> str:
    p0 = bench.problems[0][1]
    L = ["", "## How the controllers were tuned (kneelab benchmark)", "",
         f"- Every controller tuned by {opt} with a budget of {budget} evaluations x {seeds} seed(s), "
         f"{p0.popsize} per generation, on the same training runs: {', '.join(bench.training_labels)}, "
         f"{p0.draws} draw(s) each (plants and sensor noise), {p0.n_runs('training')} run(s) per evaluation.",
         "- Cost: " + (f"the Pareto front of {', '.join(p0.objectives)} (NSGA-II), one point chosen per controller "
                       f"({'best tracking with torque <= ' + format(p0.torque_cap, 'g') + ' N m' if p0.torque_cap else 'the knee point'})"
                       if p0.objectives else " + ".join(f"{w:g} x {k}" for k, w in p0.weights.items() if w)) + ".",
         "- Held-out (the tables above): every scenario with other plants and other sensor noise than the tuning's, "
         f"{bench.holdout_draws} run(s) each: {', '.join(lb for lb, _ in bench.holdout)}.",
         f"- Default bounds (a controller without [tuning.bounds.<label>]): [v / {DEFAULT_BOX:g}, {DEFAULT_BOX:g} v] around "
         "each given gain v > 0 (angles, times, thresholds and filter cut-offs excluded; knee-only: the knee's only).", "",
         "| controller | bounds | gains searched | training cost given | training cost tuned | diverged (tuned) | on a bound |",
         "|---|---|---|---|---|---|---|"]
    for label, problem in bench.problems:
        s = summaries[label]
        tr = s["training"]
        L.append(f"| {label} | {bench.bounds_from[label]} | {', '.join(problem.space.names)} | {tr['cost'][1]:.4g} | "
                 f"{tr['cost'][0]:.4g} | {int(tr['diverged'][0])}/{problem.n_runs('training')} | "
                 f"{', '.join(s['best']['on_bound']) or '-'} |")
    L += ["", "- `gains.csv`: every searched gain, given and tuned, with its bounds; `tune/<label>/`: each tuning's log "
          "(`tuning.sqlite`, which `--resume` continues), evaluations and report"
          + ("; `pareto.csv`: every controller's Pareto front." if p0.objectives else "."), ""]
    return "\n".join(L)


# --------------------------------------------------------------------------------------------- the command line
def add_parser(sub, func) -> None:
    from ..cliutil import add_figure_format, number_flag

    b = sub.add_parser("benchmark", help="tune every controller of a suite with the same budget, then compare them on "
                       "held-out runs (docs/benchmark.md)")
    b.add_argument("suite", help="a suite .toml file with [[controller]] tables and a [tuning] table")
    b.add_argument("--budget", type=number_flag("--budget", int), default=300, help="evaluations per controller and seed (default 300)")
    b.add_argument("--seeds", type=number_flag("--seeds", int), default=3, help="optimizer seeds per controller (default 3)")
    b.add_argument("--out", required=True, help="output directory")
    b.add_argument("--optimizer", default=None, help="the optimizer for every controller (default cmaes; nsga2 with [tuning] objectives)")
    b.add_argument("--backend", default="local", choices=["local", "dask"], help="local (all cores) or a dask cluster")
    b.add_argument("--scheduler", default=None, help="address of a dask scheduler")
    b.add_argument("--resume", action="store_true", help="continue an interrupted benchmark in --out")
    b.add_argument("--quiet", action="store_true", help="no progress bars")
    add_figure_format(b)
    b.set_defaults(func=func)


def run(args, say) -> int:
    res = benchmark(args.suite, args.out, args.optimizer, args.budget, args.seeds, backend=args.backend,
                    scheduler=args.scheduler, resume=args.resume, progress=not args.quiet, say=say, fmt=args.format)
    for r in res["rows"]:
        say(f"{r['scenario']:<28} {r['controller']:<30} diverged {r['diverged']:>3}/{r['runs']:<4} "
            f"knee RMS p50 {r['rms_knee_deg_p50']:.3g} deg")
    say(f"wrote summary.csv, pairs.csv, gains.csv, report.md and tune/ to {args.out}/")
    say(f"total time {res['seconds']:.1f} s")
    return 0


def keys_table() -> str:
    """The keys of a benchmark suite's ``[tuning]`` as Markdown (``docs/tuning.md``'s ``<!-- benchmark-tuning-keys -->``)."""
    from ..schema import keys_markdown

    return keys_markdown(BenchmarkTuning) + "\n"

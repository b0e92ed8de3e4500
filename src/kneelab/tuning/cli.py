"""``kneelab tune FILE --optimizer bat|gwo|de|cmaes|random|nsga2|all --budget N --seeds K --out DIR
[--backend local|dask] [--scheduler ADDRESS] [--resume]`` (the command line's part of tuning)."""

from __future__ import annotations


def add_parser(sub, func) -> None:
    from ..cliutil import number_flag

    t = sub.add_parser("tune", help="tune a controller's gains (Bat, Grey Wolf, DE, CMA-ES, random search; NSGA-II for a Pareto front "
                       "of [tuning] objectives); docs/tuning.md")
    t.add_argument("file", help="a scenario or suite .toml file with a [tuning] table")
    t.add_argument("--optimizer", default="bat", help="bat, gwo, de, cmaes, random, a comma-separated list, or all (default bat); "
                   "nsga2 with [tuning] objectives (a Pareto front: pareto.csv, pareto.png)")
    t.add_argument("--budget", type=number_flag("--budget", int), default=3000, help="evaluations per optimizer and seed (default 3000)")
    t.add_argument("--seeds", type=number_flag("--seeds", int), default=5, help="independent seeds per optimizer: 0 .. K-1 (default 5)")
    t.add_argument("--out", required=True, help="output directory; it keeps the log tuning.sqlite that --resume continues")
    t.add_argument("--backend", default="local", choices=["local", "dask"], help="local (all cores) or a dask cluster")
    t.add_argument("--scheduler", default=None, help="address of a dask scheduler (default: a LocalCluster of 2 workers)")
    t.add_argument("--resume", action="store_true", help="continue the log in --out (the same file and options)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    from ..cliutil import add_figure_format

    add_figure_format(t)
    t.set_defaults(func=func)


def run(args, say) -> int:
    """The command; KeyboardInterrupt (Ctrl-C, SIGTERM, SIGHUP) is left to the caller: the log keeps
    every finished generation."""
    from .tune import tune

    s = tune(args.file, args.out, args.optimizer, args.budget, args.seeds, backend=args.backend,
             scheduler=args.scheduler, resume=args.resume, progress=not args.quiet,
             fmt=args.format)
    b = s["best"]
    gains = ", ".join(f"{k} = {v:.4g}" for k, v in b["gains"].items())
    say(f"best: {b['optimizer']} seed {b['seed']}: cost {b['cost']:.6g} (start {s['start']['cost']:.6g}); {gains}")
    if b["on_bound"]:
        say(f"on a bound: {', '.join(b['on_bound'])}")
    p = s.get("pareto")
    if p is not None:
        say(f"Pareto front: {p['n_front']} point(s), hypervolume {p['hypervolume']:.6g}; chosen: {p['rule']}"
            if p["chosen"] is not None else "Pareto front: no stable evaluation")
    more = ", pareto.csv/png" if p is not None else ""
    say(f"wrote best.toml, evaluations.csv, convergence.csv, convergence.{args.format}{more}, summary.json and report.md "
        f"to {args.out}/")
    return 0

"""``kneelab warmup [FILES]``: compile ahead of time every engine the given files need, so that the
first real run (a lab machine before an experiment, a CI image, a notebook) loads them from
numba's cache instead of compiling for seconds or minutes.

A file is read as the command that takes it would read it:

- a scenario file: its run as ``kneelab simulate`` and ``kneelab run`` make it (the supervised
  tick with ``[supervisor]``/``[[fault]]``, else the simulation loop) and the same scenario in
  batch form (``simulate_batch``, what ``compare``, ``tune`` and the benchmark call);
- a suite (``[suite]``): every scenario with every ``[[controller]]``, in both forms (compare's
  runs, and the runs it draws again for its figures);
- a tuning file (a scenario or a suite with ``[tuning]``): its training and held-out scenarios
  with the controller to tune, in both forms; a suite of several controllers with ``[tuning]``
  that ``kneelab tune`` does not take is read as ``kneelab benchmark`` reads it (every
  controller's training runs, and the held-out runs of every controller).

Each is run for a few control periods only (the compiled code does not depend on the duration;
if a shorter run is refused, e.g. a fault after its end, the full one is run), with nothing
written, except that result.csv's formatter is compiled too (:mod:`kneelab.csvtext`: a short
run's table does without it on a new installation, a long one's needs it). With no files: the
built-in scenarios (``kneelab scenario``) and the shipped example scenarios and fault files
(``examples/scenarios``, ``examples/faults``).

:func:`warmup` returns one row per run made: the file, the scenario and controller, the form,
the seconds it took and the engine modules it compiled (empty: they were in the cache already).
A bad file is a :class:`~kneelab.errors.ConfigError` before anything is compiled.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ConfigError

SHORT_PERIODS = 10  #: a warm-up run lasts this many control periods
EXAMPLE_FOLDERS = ("scenarios", "faults")  #: the example folders warmed when no file is given


@dataclass
class Item:
    """One thing to warm: a label and an Experiment (its scenario with the controller set)."""

    file: str
    label: str
    experiment: object
    batch: bool = True  #: also the batch form (not for a supervised run: it is one tick loop)


@dataclass
class Row:
    file: str
    label: str
    form: str  #: "simulate", "batch" or "supervised"
    seconds: float
    compiled: list = field(default_factory=list)  #: the engine functions compiled by this run ("module.function")


def example_files() -> list[Path]:
    """The shipped example scenario and fault files (:func:`kneelab.scenarios.examples_root`: the
    package's ``examples/``, in a checkout the repository's)."""
    from .scenarios import examples_root

    root = Path(str(examples_root()))
    out = []
    for folder in EXAMPLE_FOLDERS:
        d = root / folder
        if d.is_dir():
            out += sorted(p for p in d.glob("*.toml") if p.is_file())
    return out


def _read(path: Path) -> dict:
    from .config import read_toml

    return read_toml(path, "kneelab warmup", what="scenario, suite or tuning file",
                     fix="give the path of a scenario, suite or tuning .toml file")[0]


def _suite_items(path: Path) -> list[Item]:
    """compare's runs: every scenario with every controller."""
    from .compare import load_suite

    _name, scenarios, _seeds, controllers, _unc = load_suite(path)
    return [Item(str(path), f"{slabel} / {clabel}", sc.replace(controller=ctrl))
            for slabel, sc in scenarios for clabel, ctrl in controllers]


def _tuning_items(path: Path, d: dict) -> list[Item]:
    """tune's training and held-out runs; for a suite of several controllers, the benchmark's."""
    from .tuning.problem import load_problem

    try:
        problem = load_problem(path)
    except ConfigError:
        ctrls = d.get("controller")
        if "suite" not in d or not isinstance(ctrls, list) or len(ctrls) < 2:
            raise
        from .tuning.benchmark import load_benchmark

        bench = load_benchmark(path)
        items = [Item(str(path), f"{label} / {lb}", exp) for label, pr in bench.problems for lb, exp in pr.training]
        items += [Item(str(path), f"{hl} / {cl}", exp.replace(controller=ctrl))
                  for hl, exp in bench.holdout for cl, ctrl in bench.controllers]
        return items
    return [Item(str(path), label, exp) for label, exp in [*problem.training, *problem.holdout]]


def _scenario_items(path: Path) -> list[Item]:
    from .config import load_experiment

    exp = load_experiment(path)
    return [Item(str(path), exp.scenario.name, exp, batch=not exp.supervised)]


def plan(files=()) -> list[Item]:
    """What :func:`warmup` runs for ``files`` (all read and checked first: a bad one raises)."""
    items = []
    if not files:
        from .experiment import as_experiment
        from .scenarios import REGISTRY, get

        for name in sorted(REGISTRY):
            items.append(Item(f"built-in {name}", name, as_experiment(get(name))))
        for p in example_files():
            d = _read(p)
            items += _scenario_items(p) if "suite" not in d and "tuning" not in d else []
        return items
    for f in files:
        p = Path(f)
        d = _read(p)
        if "tuning" in d:
            items += _tuning_items(p, d)
        elif "suite" in d:
            items += _suite_items(p)
        else:
            items += _scenario_items(p)
    return items


def _short(exp):
    sc = exp.scenario
    short = SHORT_PERIODS * sc.control_period
    if short >= sc.duration:
        return exp
    try:
        return exp.replace(duration=short)
    except ConfigError:  # e.g. a fault after the short run's end: the whole run, then
        return exp


def _timed(fn):
    from .engine import notice

    n0 = len(notice.COMPILED)
    t0 = time.perf_counter()
    fn()
    took = time.perf_counter() - t0
    return took, [f"{m}.{f}" for m, f, _s in notice.COMPILED[n0:]]


def _csv_formatter():
    """Compile (or load) result.csv's formatter: a short run's table is formatted by Python's ``%``
    while numba has not compiled it (:func:`kneelab.csvtext.use_compiled`), a long one by the
    formatter, which must then not compile either."""
    import numpy as np

    from .csvtext import format_block

    format_block(np.zeros((1, 1)))


def _supervised(exp):
    """The supervised run and the files ``kneelab run`` writes of it (their writers compile too)."""
    from . import metrics

    run = exp.run(throw=False)
    metrics.summary(run.result)
    run.result.to_csv()
    _csv_formatter()
    run.events_csv()
    run.timing_csv()


def _simulated(sc):
    """The run and what ``kneelab simulate`` writes of it."""
    from . import metrics
    from .engine import simulate

    result = simulate(sc, throw=False)
    metrics.summary(result)
    result.to_csv()
    _csv_formatter()


def warmup(files=(), say=None) -> list[Row]:
    """Compile (or load) every engine ``files`` need (module doc); ``say(text)`` hears one line per
    run made (default: the ``kneelab`` logger at INFO). Returns the rows."""
    from .engine import codegen, notice, simulate_batch

    notice.install(codegen.cache_dir)
    items = plan(files)
    say = say or logging.getLogger("kneelab").info
    rows = []
    for it in items:
        exp = _short(it.experiment)
        if exp.supervised:
            forms = [("supervised", lambda e=exp: _supervised(e))]
        else:
            sc = exp.scenario
            forms = [("simulate", lambda s=sc: _simulated(s))]
            if it.batch:
                forms.append(("batch", lambda s=sc: simulate_batch(s, seeds=[0, 1])))
        for form, fn in forms:
            took, compiled = _timed(fn)
            row = Row(it.file, it.label, form, took, compiled)
            rows.append(row)
            what = f"compiled {', '.join(compiled)}" if compiled else "already cached"
            say(f"{it.label} [{form}]: {what}, {took:.1f} s")
    return rows


def summary_line(rows: list[Row]) -> str:
    from .engine.codegen import cache_dir

    n = sum(len(r.compiled) for r in rows)
    total = sum(r.seconds for r in rows)
    return f"warmup: {len(rows)} run(s), {n} engine function(s) compiled, {total:.1f} s in all; cached in {cache_dir()}"


__all__ = ["warmup", "plan", "example_files", "summary_line", "Item", "Row"]

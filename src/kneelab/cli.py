"""The command line: a thin layer over the Python API.

Exit codes (also in ``kneelab --help``): 0 success; 1 the run failed (a simulation diverged, its
files still written, or the outputs could not be written: disk full, file too large, standard
output closed; nothing replaced); 2 bad input or usage, including a bad ``--out`` (checked before
the run; one line on stderr, no traceback, nothing written); 130 Ctrl-C (SIGINT), 143 SIGTERM,
129 SIGHUP (128 + the signal number: the staging folder removed, the old outputs whole).
Heavy imports are done inside ``main()``, so an interruption there is handled too.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import re
import signal
import sys
from pathlib import Path

from . import provenance
from .cliutil import add_figure_format, number_flag
from .errors import ConfigError, KneelabError

EXIT_CODES = """\
exit codes:
  0    success
  1    the run failed: a simulation diverged (its files are still written), or the
       outputs could not be written (disk full, file too large, standard output
       closed; nothing was replaced)
  2    bad input or usage: an unknown option, a bad scenario or suite file, a bad
       --out (checked before the run); one line on stderr, nothing written
  130  interrupted by Ctrl-C (SIGINT)
  143  stopped by SIGTERM, 129 by SIGHUP (128 + the signal number)
  An interrupted command removes its staging folder and leaves the old outputs whole.
"""


def _cmd_reproduce(args) -> int:
    from .report import reproduce, summary_lines

    from ._io import check_out_dir

    check_out_dir(args.out)
    data = reproduce(args.out, args.format)
    _say("\n".join(summary_lines(data)))
    _say(f"wrote Table III, figures ({args.format}), report.md and report.html to {Path(args.out)}/")
    return 0


def _cmd_simulate(args) -> int:
    import json

    import numpy as np

    from . import metrics
    from ._io import Staged, check_out_dir
    from .config import load_experiment, scenario_to_toml

    check_out_dir(args.out)
    experiment = load_experiment(args.scenario)
    scenario = experiment.scenario
    budget = _bytes(args.max_memory, "--max-memory")
    if experiment.supervised:  # tick by tick (kneelab.runtime.sil): a row per tick, its own estimate
        from .runtime import sil

        need = sil.memory_estimate(experiment)
    else:
        need = estimate_bytes(scenario)
    if need > budget and experiment.supervised:
        raise ConfigError(
            f"{scenario.name}: this run needs about {need / 2**30:.2f} GiB (a row per tick, behind the supervisor), more "
            f"than --max-memory {budget / 2**30:.2f} GiB; shorten the run or raise --max-memory")
    if need > budget:
        raise ConfigError(
            f"{scenario.name}: this run needs about {need / 2**30:.2f} GiB (its logs), more than --max-memory "
            f"{budget / 2**30:.2f} GiB; set [simulation] log_every (e.g. {max(2, int(np.ceil(need / budget)))}), "
            "shorten the run, or raise --max-memory"
        )
    warnings = scenario.warnings()
    for w in warnings:
        print(f"kneelab: warning: {_shorten(_line(w))}", file=sys.stderr)
    resolved = scenario_to_toml(experiment)
    extra = {}
    if experiment.uncertainty is not None and not args.quiet:
        print(f"kneelab: note: {_line(scenario.name)} has [uncertainty]: this is its one run on the nominal plant; "
              "kneelab compare and kneelab tune draw the plants", file=sys.stderr)
    if experiment.supervised and args.engine != "compiled":
        raise ConfigError("--engine python does not apply to a scenario with [supervisor] or [[fault]] (it runs tick by tick)")
    # what the file says (kneelab.Experiment.run): behind a supervisor, with faults, tick by tick
    # on simulated time (kneelab.runtime.sil); otherwise the one run
    run = experiment.run(engine=args.engine, throw=False, progress=not args.quiet)
    if experiment.supervised:
        result = run.result
        extra["events.csv"] = run.events_csv()
    else:
        result = run
    summary = metrics.summary(result)
    if extra:
        summary.update(run.fault_metrics)
        summary["events"] = len(run.events)
    summary["warnings"] = warnings
    from .result import RESULT_FILES

    with Staged(args.out) as st:
        st.write(RESULT_FILES[args.format], result.writer(args.format))
        for name in RESULT_FILES.values():  # the other format's file, from an earlier run, would be stale
            if name != RESULT_FILES[args.format]:
                st.remove(name)
        block = provenance.provenance()
        st.write("metrics.json", json.dumps(provenance.stamped(summary, block), indent=2, allow_nan=False) + "\n")
        st.write("scenario.toml", resolved)
        for name, text in extra.items():
            st.write(name, text)
        if args.plot:  # Result.plot(), beside result.csv
            st.write("plot.png", lambda fh: result.plot().savefig(fh, format="png", dpi=110))
        else:  # an earlier run's figure would be stale
            st.remove("plot.png")
        from .report.html import run_page

        st.write("report.html", run_page(result, scenario.name, summary, experiment.faults, run.events if experiment.supervised else (),
                                          provenance=block).write)
        rms = ", ".join("non-finite" if v is None else f"{v:.4g}" for v in summary["rms_error"])
        _say(f"{_line(scenario.name)}: {_line(result.message)}; RMS error [{rms}] rad")  # stdout works
        st.commit()
    _say(f"wrote {_line(args.out)}/")  # only once the files are in place
    if not result.success:
        print(f"kneelab: {_shorten(_line(result.message))}", file=sys.stderr)
        return 1
    return 0


def estimate_bytes(scenario) -> int:
    """Peak memory of ``kneelab simulate`` for ``scenario``: the logs (:func:`kneelab.engine.memory_estimate`)
    and the bounded buffers of the result file's writer (:func:`kneelab.result.stream_bytes`, either
    format); both checked against a measured peak."""
    from .engine import memory_estimate
    from .result import CSV_COLUMNS, MEASURED_COLUMNS, stream_bytes

    width = len(CSV_COLUMNS) + len(scenario.controller.state_names) + len(MEASURED_COLUMNS) + 1
    return int(memory_estimate(scenario) + stream_bytes(width))


def _bytes(text: str, flag: str) -> int:
    units = {"": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}
    t = str(text).strip().lower().removesuffix("ib").removesuffix("b")
    num, unit = (t[:-1], t[-1]) if t and t[-1] in "kmgt" else (t, "")
    try:
        v = float(num) * units[unit]
    except (ValueError, KeyError):
        raise ConfigError(f"{flag} {text!r} is not a size; write e.g. 4G, 512M or 1.5G") from None
    if not v >= 1024 or v == float("inf"):
        raise ConfigError(f"{flag} {text!r} must be a positive size, e.g. 4G")
    return int(v)


def _say(text: str) -> None:
    """Print to stdout now, so that a failing stdout stops the command before files are moved in."""
    if sys.stdout is None:
        raise OSError("standard output is closed")
    print(text)
    sys.stdout.flush()


def _cmd_compare(args) -> int:
    from .compare import compare

    out = compare(args.suite, args.out, backend=args.backend, scheduler=args.scheduler, progress=not args.quiet,
                  fmt=args.format)
    rows = out["rows"]
    for r in rows:
        _say(f"{r['scenario']:<24} {r['controller']:<28} runs {r['runs']:>5}  diverged {r['diverged']:>4}  "
             f"knee RMS p50 {r['rms_knee_deg_p50']:.3g} deg  p95 {r['rms_knee_deg_p95']:.3g} deg")
    _say(f"wrote summary.csv, runs.csv, report.md and figures ({args.format}) to {args.out}/")
    return 0


def _cmd_benchmark(args) -> int:
    from .tuning.benchmark import run

    return run(args, _say)


def _cmd_tune(args) -> int:
    from pathlib import Path

    from .tuning.cli import run
    from .tuning.store import STORE_NAME

    try:
        return run(args, _say)
    except KeyboardInterrupt:
        log = Path(args.out) / STORE_NAME
        if not log.exists():
            raise
        signum = _stopped_by[0] if _stopped_by else signal.SIGINT
        how = "interrupted" if signum == signal.SIGINT else f"stopped by {_SIGNAL_NAMES.get(signum, signum)}"
        _err(f"kneelab: {how}; the finished generations are kept in {_shorten(_line(log))}: rerun with --resume to continue")
        return 128 + int(signum)


def _cmd_run(args) -> int:
    import json

    from . import metrics
    from ._io import Staged, check_out_dir
    from .config import load_experiment, scenario_to_toml
    from .runtime import sil
    from .runtime.sil import check_rate, preflight, simulate_sil

    check_out_dir(args.out)
    exp = load_experiment(args.scenario)
    if args.rate is not None:
        check_rate(args.rate, exp.scenario)
    sc = exp.replace(**({"control_period": 1.0 / args.rate} if args.rate is not None else {}),
                     **({"duration": args.duration} if args.duration is not None else {}))
    budget = _bytes(args.max_memory, "--max-memory")
    need = sil.memory_estimate(sc)
    if need > budget:  # refused before the run, with the duration that fits
        s0 = sc.scenario
        fit_ticks = (budget - sil.MEMORY_BASE) // sil.memory_per_tick(s0) - 1
        fix = (f"shorten the run (--duration {_down2(fit_ticks * s0.control_period):g} fits) or raise --max-memory"
               if fit_ticks >= 1 else "raise --max-memory (a run needs at least 4 MiB besides its rows)")
        raise ConfigError(
            f"{_line(s0.name)}: {sil.ticks_of(s0)} ticks need about {need / 2**30:.2f} GiB (a row per tick in "
            f"result.csv and timing.csv), more than --max-memory {budget / 2**30:.2f} GiB; {fix}"
        )
    if args.realtime:
        preflight(sc.scenario, sc.supervisor)  # refuses a rate this machine cannot hold, before the run
    run = simulate_sil(sc.scenario, supervisor=sc.supervisor, faults=sc.faults, realtime=args.realtime, progress=not args.quiet)
    summary = metrics.summary(run.result)
    summary.update(run.fault_metrics)
    summary["events"] = len(run.events)
    timing = run.timing()
    summary["timing"] = timing
    with Staged(args.out) as st:
        st.write("result.csv", run.result.write_csv)
        block = provenance.provenance()
        st.write("metrics.json", json.dumps(provenance.stamped(summary, block), indent=2, allow_nan=False) + "\n")
        st.write("scenario.toml", scenario_to_toml(sc))
        st.write("events.csv", run.events_csv())
        st.write("timing.csv", run.timing_csv())
        from .report.html import run_page

        st.write("report.html", run_page(run.result, sc.name, summary, sc.faults, run.events, timing, run.log, kind="run",
                                          provenance=block).write)
        _say(f"{_line(sc.name)}: {timing['ticks']} ticks at {1 / timing['period_s']:g} Hz "
             f"({'real time' if args.realtime else 'simulated clock'}); jitter p50 {timing['jitter_p50_s'] * 1e6:.0f} us, "
             f"p99 {timing['jitter_p99_s'] * 1e6:.0f} us, max {timing['jitter_max_s'] * 1e6:.0f} us; missed deadlines "
             f"{timing['missed_deadlines']}; loop CPU share {100 * timing['cpu_share']:.1f} %; supervisor events {len(run.events)}")
        st.commit()
    _say(f"wrote {_line(args.out)}/")
    if not run.result.success:
        print(f"kneelab: {_shorten(_line(run.result.message))}", file=sys.stderr)
        return 1
    return 0


def _down2(v: float) -> float:
    """``v`` > 0 rounded down to two significant digits (a duration that still fits)."""
    import math

    e = math.floor(math.log10(v)) - 1
    return math.floor(v / 10.0**e) * 10.0**e


def _cmd_stability_map(args) -> int:
    from . import stability
    from ._io import check_out_dir, write_all
    from .config import load_experiment
    from .experiment import refuse_wrappers
    from .report import figures

    check_out_dir(args.out)
    exp = load_experiment(args.scenario)
    refuse_wrappers(exp, "kneelab stability-map", allowed=("uncertainty",))  # its nominal loop; the plants are compare's
    sc = exp.scenario
    try:
        rates = [float(x) for x in args.rates.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--rates {args.rates!r} must be comma-separated numbers in Hz, e.g. 200,500,1000") from None
    try:
        rates = stability.check_rates(rates)
    except ConfigError as exc:
        raise ConfigError(f"--rates {args.rates!r}: {exc}") from None
    rows = stability.stability_map(sc, rates)
    gamma0 = stability.scenario_gamma(sc)
    text = stability.csv_text(rows, gamma0)
    fig_name = figures.figure_name("stability.png", args.format)
    data = figures.save(stability.plot(rows, f"{sc.name}: sampled adaptation loop", gamma0), args.format)
    for r, g in rows:
        _say(f"{r:>8g} Hz  largest stable factor on gamma = {stability.gamma_text(gamma0)}: {g:.4g} "
             f"(gamma {stability.gamma_text(stability.absolute_gamma(g, gamma0))})")
    from .report.html import stability_page

    block = provenance.provenance()
    page = stability_page(sc.name, rows, getattr(sc.controller, "gamma", None), provenance=block).write
    write_all(args.out, {"stability.csv": text, fig_name: data, "provenance.json": provenance.json_text(block), "report.html": page})
    _say(f"wrote stability.csv, {fig_name}, provenance.json and report.html to {args.out}/")
    return 0


def _cmd_animate(args) -> int:
    from .report.animate import animate

    out = Path(args.out)
    ext = f".{args.format}"
    if not str(args.out).strip() or out.is_dir():
        raise ConfigError(f"--out {args.out!r} must be a file name such as leg{ext}")
    if out.suffix.lower() != ext:
        raise ConfigError(f"--out {args.out!r} must end in {ext}" + ("" if args.format == "mp4" else " (or give --format mp4 for a .mp4)"))
    if not out.parent.is_dir() and str(out.parent):
        raise ConfigError(f"--out {args.out!r}: the folder {str(out.parent)!r} does not exist")
    n = animate(args.result_dir, out, fps=args.fps, fmt=args.format)
    _say(f"wrote {out} ({n} frames)")
    return 0


def _cmd_warmup(args) -> int:
    from .warmup import summary_line, warmup

    rows = warmup(args.files, say=_say)
    _say(summary_line(rows))
    return 0


def _cmd_scenario(args) -> int:
    from . import scenarios

    given = [flag for flag, v in (("NAME", args.name), ("--list", args.list), ("--copy", args.copy)) if v]
    if len(given) != 1:
        raise ConfigError("kneelab scenario takes one of NAME, --list or --copy DIR"
                          + (f", not {' and '.join(given)}" if given else "") + "; e.g. 'kneelab scenario --list'")
    if args.list:
        rows = scenarios.listing()
        width = max(len(n) for n, _ in rows)
        _say("\n".join(f"{n:<{width}}  {_line(d)}".rstrip() for n, d in rows))
        return 0
    if args.copy:
        names = scenarios.copy_examples(args.copy)
        _say(f"copied {len(names)} example files to {_line(args.copy)}/ (e.g. kneelab simulate "
             f"{_line(Path(args.copy) / 'scenarios' / 'paper-bc.toml')} --out run)")
        return 0
    kind, key = scenarios.lookup(args.name)
    if kind == "builtin":
        from .config import scenario_to_toml

        print(scenario_to_toml(scenarios.get(key)), end="")
    else:
        sys.stdout.write(scenarios.example_text(key))
    return 0


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"kneelab: error: {message} (see 'kneelab --help')\n")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _Parser(prog="kneelab", description="Prosthetic-leg control: simulate, compare, reproduce.",
                epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"kneelab {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("reproduce", help="write the paper's Table III, figures and a report")
    r.add_argument("--out", default="paper-results", help="output directory (default: paper-results)")
    add_figure_format(r)
    r.set_defaults(func=_cmd_reproduce)
    s = sub.add_parser("simulate", help="run a scenario TOML file; writes result.csv (or result.npz), metrics.json and the resolved scenario.toml")
    s.add_argument("scenario", help="path of the scenario .toml file (docs/scenario-files.md)")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--max-memory", default="4G", help="refuse runs that need more memory than this (default 4G)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--engine", default="compiled", choices=["compiled", "python"],
                   help="compiled (default) or python: the same loop, uncompiled, for debugging")
    s.add_argument("--format", default="csv", choices=["csv", "npz"],
                   help="result.csv (default) or result.npz: numpy arrays, the same numbers, written faster "
                        "(kneelab.Result.from_dir reads either)")
    s.add_argument("--plot", action="store_true",
                   help="also write plot.png: each link's angle and its reference [deg] and torque (kneelab.Result.plot)")
    s.set_defaults(func=_cmd_simulate)
    m = sub.add_parser("compare", help="run every controller of a suite on every scenario and seed; writes a report")
    m.add_argument("suite", help="path of the suite .toml file (docs/compare.md)")
    m.add_argument("--out", required=True, help="output directory")
    m.add_argument("--backend", default="local", choices=["local", "dask"], help="local (all cores) or a dask cluster")
    m.add_argument("--scheduler", default=None, help="address of a dask scheduler (default: a LocalCluster)")
    m.add_argument("--quiet", action="store_true", help="no progress bar")
    add_figure_format(m)
    m.set_defaults(func=_cmd_compare)
    rn = sub.add_parser("run", help="run a scenario's controller tick by tick behind the supervisor, on the simulated "
                                    "leg (software in the loop); --realtime paces it by the wall clock (docs/hardware.md)")
    rn.add_argument("scenario", help="path of the scenario .toml file")
    rn.add_argument("--out", required=True, help="output directory (result.csv, metrics.json, events.csv, timing.csv)")
    rn.add_argument("--realtime", action="store_true", help="run at wall-clock pace (default: a simulated clock, as fast as possible)")
    rn.add_argument("--rate", type=number_flag("--rate"), default=None, help="control rate [Hz] (default: the scenario's)")
    rn.add_argument("--duration", type=number_flag("--duration"), default=None, help="seconds (default: the scenario's)")
    rn.add_argument("--max-memory", default="4G", help="refuse runs that need more memory than this (default 4G)")
    rn.add_argument("--quiet", action="store_true", help="no progress bar")
    rn.set_defaults(func=_cmd_run)
    from .tuning.cli import add_parser as add_tune

    add_tune(sub, _cmd_tune)
    from .tuning.benchmark import add_parser as add_benchmark

    add_benchmark(sub, _cmd_benchmark)
    sm = sub.add_parser("stability-map", help="largest stable adaptation gain per control rate (docs/stability.md)")
    sm.add_argument("scenario", help="scenario .toml file with an adaptive controller")
    sm.add_argument("--rates", default="100,200,500,1000,2000,5000,10000", help="control rates in Hz, comma-separated")
    sm.add_argument("--out", required=True, help="output directory")
    add_figure_format(sm)
    sm.set_defaults(func=_cmd_stability_map)
    an = sub.add_parser("animate", help="draw a simulated run as a stick-figure GIF, the reference as a ghost")
    an.add_argument("result_dir", help="a folder written by 'kneelab simulate'")
    an.add_argument("--out", required=True, help="the file to write: a .gif (or a .mp4 with --format mp4)")
    an.add_argument("--fps", type=number_flag("--fps"), default=None,
                    help="frames per second (default 25; a GIF shows each frame a whole number of 1/100 s, "
                         "and the motion plays at real time whatever the rate)")
    an.add_argument("--format", default="gif", choices=["gif", "mp4"], help="gif (default) or mp4 (needs ffmpeg on the PATH)")
    an.set_defaults(func=_cmd_animate)
    w = sub.add_parser("warmup", help="compile ahead of time the engines that the given scenario, suite or tuning files need "
                       "(default: the built-in and example scenarios); prints what it compiled and how long")
    w.add_argument("files", nargs="*", help="scenario, suite or tuning .toml files (default: the built-in and example scenarios)")
    w.set_defaults(func=_cmd_warmup)
    c = sub.add_parser("scenario", help="print a built-in scenario as TOML, or any shipped example (--list names them; "
                                        "--copy DIR copies the examples/ folder out)")
    c.add_argument("name", nargs="?", default=None,
                   help="a built-in scenario (paper-bc, ...) or a shipped example: scenarios/walk-knee-free, "
                        "examples/suites/paper.toml, or a bare name such as walk-knee-free")
    c.add_argument("--list", action="store_true", help="list the built-in scenarios and every shipped example")
    c.add_argument("--copy", metavar="DIR", default=None,
                   help="copy the shipped examples into the new or empty folder DIR (e.g. --copy examples)")
    c.set_defaults(func=_cmd_scenario)
    return p


def _line(text: str) -> str:
    """One terminal line: newlines and control characters (ESC...) shown escaped, never raw."""
    out = []
    for ch in str(text):
        if ch == "\n":
            out.append("\\n")
        elif ch.isprintable() or ch == " ":
            out.append(ch)
        else:
            out.append(ch.encode("unicode_escape").decode("ascii"))
    return "".join(out)


_LONG = 100  # a word or quoted value longer than this is shortened in a message
_HEAD, _TAIL = 80, 20
_MAX_MESSAGE = 1000


# a quoted value: the quote opens after a space, '=', '(' ... and closes before one (not prose between two values)
_QUOTED = re.compile(r"""(?:(?<=[\s=(\[{,:])|^)(?:'[^']{%d,}'|"[^"]{%d,}")(?=[\s,;:.)\]}]|$)""" % (_LONG, _LONG))


def _cut(text: str) -> str:
    return text[:_HEAD] + "\u2026" + text[-_TAIL:]


def _shorten(text: str) -> str:
    """A message with each over-long value (a word or a quoted string of more than 100 characters)
    cut to its first 80 and last 20 characters around an ellipsis; the start of the message, the
    end of each value (a file name) and the advice that follows are kept."""
    text = str(text)
    if len(text) <= _LONG:
        return text
    text = _QUOTED.sub(lambda m: _cut(m.group(0)), text)
    text = re.sub(r"\S{%d,}" % (_LONG + 1), lambda m: _cut(m.group(0)), text)
    if len(text) > _MAX_MESSAGE:
        text = text[:_MAX_MESSAGE - 300] + " \u2026 " + text[-250:]
    return text


_BAD_PATH_ERRNOS = {errno.ENAMETOOLONG, errno.ENOTDIR, errno.ELOOP}
_SIGNAL_NAMES = {getattr(signal, n): n for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)}
_stopped_by: list[int] = []


def _stop(signum, frame):
    _stopped_by.append(signum)
    raise KeyboardInterrupt


def _install_handlers() -> dict:
    """SIGTERM and SIGHUP end the command like Ctrl-C (unless they are ignored, as under nohup)."""
    old = {}
    try:
        for name in ("SIGTERM", "SIGHUP"):
            s = getattr(signal, name, None)
            if s is None:
                continue
            prev = signal.getsignal(s)
            if prev in (signal.SIG_IGN, None):
                continue
            old[s] = prev
            signal.signal(s, _stop)
    except ValueError:  # not the main thread: leave the signals alone
        return old
    return old


def _restore_handlers(old: dict) -> None:
    for s, prev in old.items():
        with contextlib.suppress(ValueError, TypeError):
            signal.signal(s, prev)


def _err(text: str) -> None:
    with contextlib.suppress(OSError, ValueError, AttributeError):  # the terminal is gone (SIGHUP)
        print(text, file=sys.stderr)
        sys.stderr.flush()


def _interrupted(committed: list) -> int:
    signum = _stopped_by[0] if _stopped_by else signal.SIGINT
    how = "interrupted" if signum == signal.SIGINT else f"stopped by {_SIGNAL_NAMES.get(signum, signum)}"
    if committed:
        where = ", ".join(f"{_line(p)}/" for p in committed)
        _err(f"kneelab: {how} after the outputs were written to {_shorten(where)}")
    else:
        _err(f"kneelab: {how}; nothing was written")
    return 128 + int(signum)


def _begin(argv):
    """This command's line for the outputs' provenance, and its compile notice on stderr
    (kneelab.engine.notice)."""
    from .engine import codegen, notice
    from .provenance import set_command

    return set_command(sys.argv[1:] if argv is None else argv), notice.cli_start(codegen.cache_dir)


def _end(session) -> None:
    if session is not None:
        from .engine import notice
        from .provenance import reset_command

        reset_command(session[0])
        notice.cli_end(session[1])


def main(argv=None) -> int:
    _stopped_by.clear()
    old = {}
    committed_before = None
    session = None
    try:
        try:
            old = _install_handlers()
            from . import _io

            committed_before = len(_io.COMMITTED)
            parser = build_parser()
            args = parser.parse_args(argv)
            session = _begin(argv)
            return args.func(args)
        finally:
            _restore_handlers(old)
            _end(session)
    except KeyboardInterrupt:
        committed = []
        if committed_before is not None:
            from . import _io

            committed = _io.COMMITTED[committed_before:]
        return _interrupted(committed)
    except ConfigError as exc:
        _err(f"kneelab: error: {_shorten(_line(exc))}")
        return 2
    except KneelabError as exc:
        _err(f"kneelab: {_shorten(_line(exc))}")
        return 1
    except OSError as exc:
        where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
        _err(f"kneelab: error: {_shorten(_line(exc.strerror or exc) + _line(where))}")
        # a path that cannot name a file (too long, through a file, a symlink loop) is bad input
        return 2 if exc.errno in _BAD_PATH_ERRNOS and where else 1


if __name__ == "__main__":
    sys.exit(main())

"""Cold and warm start of what a new user runs first (issue 21), each command in a fresh process:

* ``kneelab simulate examples/scenarios/paper-bc.toml``   (the paper's BC run)
* ``kneelab run examples/faults/stuck.toml``              (the fault example: the supervised tick)
* ``kneelab.check_controller`` on the PID                 (a controller's contract check)

    python benchmarks/bench_cold.py [--cases simulate,run,check] [--numba-cache fresh|shared] [--warmup]

Cold: a fresh, empty ``KNEELAB_CACHE_DIR`` (the generated engines and numba's cache of them); with
``--numba-cache fresh`` (the default) also a fresh ``NUMBA_CACHE_DIR``, so that numba's cache of
kneelab's own helpers (the CSV writer, the components' kernels) is empty too, as after a new
install; ``shared`` leaves that one as it is (warm after any run on this installation, as
``bench_engine.py``'s cold start). Warm: the same command again, with the caches the cold run
filled. ``--warmup``: a third measurement, in fresh caches again: ``kneelab warmup FILE`` first
(timed apart), then the command, which must then not compile. For each run it prints the seconds
of the whole process, its CPU seconds (user + system: steadier on a busy machine) and whether the
command said it compiled (a ``kneelab: compiling the engine ...`` or ``kneelab: compiling
kneelab's numba helpers ...`` line, kneelab.engine.notice). Seconds are wall-clock on whatever else
the machine is doing: read them with its load in mind.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SIMULATE = ROOT / "examples" / "scenarios" / "paper-bc.toml"
FAULT = ROOT / "examples" / "faults" / "stuck.toml"
#: a library call: the notice comes through the "kneelab" logger, shown here as a user would show it
CHECK = ("import logging; logging.basicConfig(level=logging.INFO, format='kneelab: %(message)s'); "
         "import kneelab; kneelab.check_controller(kneelab.controllers.CONTROLLERS['pid'])")
NOTICE = "kneelab: compiling "  #: the engine's notice or the helpers' (kneelab.engine.notice)


def _cases(out: Path) -> dict:
    """{name: (label, argv, the file kneelab warmup takes or None)}."""
    cli = [sys.executable, "-m", "kneelab"]
    return {
        "simulate": (f"kneelab simulate {SIMULATE.relative_to(ROOT)}", [*cli, "simulate", str(SIMULATE), "--out", str(out), "--quiet"],
                     SIMULATE),
        "run": (f"kneelab run {FAULT.relative_to(ROOT)}", [*cli, "run", str(FAULT), "--out", str(out), "--quiet"], FAULT),
        "check": ("kneelab.check_controller(PID)", [sys.executable, "-c", CHECK], None),
    }


def _env(d: Path, numba_cache: str) -> dict:
    env = dict(os.environ, KNEELAB_CACHE_DIR=str(d / "kneelab-cache"))
    if numba_cache == "fresh":
        env["NUMBA_CACHE_DIR"] = str(d / "numba-cache")
    return env


def timed(argv, env) -> tuple[float, bool, float]:
    """(seconds of the whole process, whether it said it compiled, its CPU seconds: user + system,
    steadier than the wall clock on a busy machine); raises if it failed."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=err, cwd=ROOT)
        _, status, usage = os.wait4(p.pid, 0)
        took = time.perf_counter() - t0
        code = os.waitstatus_to_exitcode(status)
        err.seek(0)
        stderr = err.read().decode("utf-8", "replace")
    if code not in (0, 1):  # 1: a run that diverged still wrote its files (none of these does)
        raise RuntimeError(f"{' '.join(map(str, argv))} exited with {code}: {stderr.strip()[-2000:]}")
    return took, NOTICE in stderr, usage.ru_utime + usage.ru_stime


def measure(name: str, numba_cache: str, with_warmup: bool) -> dict:
    with tempfile.TemporaryDirectory(prefix="kneelab-cold-") as tmp:
        d = Path(tmp)
        label, argv, file = _cases(d / "out")[name]
        env = _env(d / "a", numba_cache)
        cold, cold_said, cold_cpu = timed(argv, env)
        warm, warm_said, warm_cpu = timed(argv, env)
        row = {"label": label, "cold": cold, "cold_said": cold_said, "warm": warm, "warm_said": warm_said,
               "cold_cpu": cold_cpu, "warm_cpu": warm_cpu}
        if with_warmup and file is not None:
            env = _env(d / "b", numba_cache)
            row["warmup"], _, _ = timed([sys.executable, "-m", "kneelab", "warmup", str(file)], env)
            row["after"], row["after_said"], row["after_cpu"] = timed(argv, env)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="simulate,run,check", help="comma-separated: simulate, run, check")
    ap.add_argument("--numba-cache", default="fresh", choices=["fresh", "shared"],
                    help="fresh: a new NUMBA_CACHE_DIR too (a new install); shared: numba's cache of kneelab's helpers as it is")
    ap.add_argument("--warmup", action="store_true", help="also: kneelab warmup FILE in fresh caches, then the command")
    args = ap.parse_args(argv)
    names = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [n for n in names if n not in ("simulate", "run", "check")]
    if bad or not names:
        ap.error(f"--cases {args.cases!r}: use simulate, run and/or check")
    print(f"cold and warm start, each a fresh process ({os.cpu_count()} CPUs; load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}; numba cache {args.numba_cache})")
    print(f"  {'command':<48} {'cold [s]':>9} {'warm [s]':>9} {'cold/warm':>9} {'CPU cold':>9} {'CPU warm':>9}"
          "  said it compiles (cold, warm)")
    for n in names:
        r = measure(n, args.numba_cache, args.warmup)
        said = f"{'yes' if r['cold_said'] else 'no'}, {'yes' if r['warm_said'] else 'no'}"
        print(f"  {r['label']:<48} {r['cold']:9.1f} {r['warm']:9.1f} {r['cold'] / r['warm']:9.1f} {r['cold_cpu']:9.1f}"
              f" {r['warm_cpu']:9.1f}  {said}")
        if "after" in r:
            print(f"  {'  after kneelab warmup (' + format(r['warmup'], '.1f') + ' s)':<48} {'':>9} {r['after']:9.1f} {'':>9}"
                  f" {'':>9} {r['after_cpu']:9.1f}  {'yes' if r['after_said'] else 'no'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

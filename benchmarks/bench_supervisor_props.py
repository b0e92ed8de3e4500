"""The supervisor's output guarantee as a campaign: the properties of tests/test_supervisor_props.py
(every torque that leaves ``supervise`` and ``RuntimeController.step`` is finite and within the
tighter of the scenario's torque_limit and max_torque_Nm, in every mode) over many more sequences
than CI runs.

    python benchmarks/bench_supervisor_props.py [--sequences 10000]

Half the sequences go through the kernel (``supervise``, with arbitrary controller torques), half
through ``RuntimeController.step`` (a controller whose torque is huge, infinite, NaN or an
exception). Printed: the sequences and ticks checked, the ticks in the normal and the safe mode,
and the first counterexample if there is one (then the exit status is 1).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _props():
    spec = importlib.util.spec_from_file_location("kneelab_supervisor_props", ROOT / "tests" / "test_supervisor_props.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def campaign(sequences: int = 10_000) -> dict:
    """Run ``sequences`` generated sequences (half per property); returns the counts. Raises the
    property's AssertionError (hypothesis's shrunk counterexample) if the guarantee fails."""
    mod = _props()
    half = max(1, sequences // 2)
    mod.supervise_property(half)()
    mod.step_property(sequences - half)()
    return dict(mod.COUNT)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=10_000)
    args = ap.parse_args(argv)
    if args.sequences < 2:
        ap.error("--sequences must be at least 2")
    t0 = time.perf_counter()
    try:
        c = campaign(args.sequences)
    except AssertionError as exc:
        print(f"supervisor output guarantee: COUNTEREXAMPLE\n{exc}")
        sys.exit(1)
    print(f"supervisor output guarantee: {c['sequences']} sequences ({c['step-sequences']} through RuntimeController.step), "
          f"{c['ticks']} ticks ({c['normal']} in the normal mode, {c['safe']} in the safe mode): every torque finite and "
          f"within min(torque_limit, max_torque_Nm): ok")
    print(f"  ({time.perf_counter() - t0:.0f} s; load average {os.getloadavg()[0]:.2f})")


if __name__ == "__main__":
    main()

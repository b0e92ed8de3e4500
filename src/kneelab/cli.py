"""The command line: a thin layer over the Python API.

Exit codes: 0 success, 1 a simulation diverged, 2 bad input (one line on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import ConfigError, KneelabError


def _cmd_reproduce(args) -> int:
    from .report import reproduce, summary_lines

    data = reproduce(args.out)
    print("\n".join(summary_lines(data)))
    print(f"wrote Table III, figures and report.md to {Path(args.out)}/")
    return 0


def _cmd_simulate(args) -> int:
    from . import metrics
    from ._io import write_all
    from .config import load_scenario, scenario_to_toml
    from .engine import simulate

    scenario = load_scenario(args.scenario)
    resolved = scenario_to_toml(scenario)
    result = simulate(scenario, engine=args.engine, throw=False)
    summary = metrics.summary(result)
    write_all(args.out, {"result.csv": result.to_csv(), "metrics.json": json.dumps(summary, indent=2, allow_nan=False) + "\n",
                         "scenario.toml": resolved})
    rms = summary["rms_error"]
    print(f"{scenario.name}: {result.message}; RMS error [{rms[0]:.4g}, {rms[1]:.4g}] rad; wrote {args.out}/")
    if not result.success:
        print(f"kneelab: {result.message}", file=sys.stderr)
        return 1
    return 0


def _cmd_scenario(args) -> int:
    from .config import scenario_to_toml
    from .scenarios import get

    print(scenario_to_toml(get(args.name)), end="")
    return 0


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"kneelab: error: {message} (see 'kneelab --help')\n")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _Parser(prog="kneelab", description="Prosthetic-leg control: simulate, compare, reproduce.")
    p.add_argument("--version", action="version", version=f"kneelab {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("reproduce", help="write the paper's Table III, figures and a report")
    r.add_argument("--out", default="paper-results", help="output directory (default: paper-results)")
    r.set_defaults(func=_cmd_reproduce)
    s = sub.add_parser("simulate", help="run a scenario TOML file; writes result.csv, metrics.json and the resolved scenario.toml")
    s.add_argument("scenario", help="path of the scenario .toml file (docs/scenario-files.md)")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--engine", default="compiled", choices=["compiled", "python"],
                   help="compiled (default) or python: the same loop, uncompiled, for debugging")
    s.set_defaults(func=_cmd_simulate)
    c = sub.add_parser("scenario", help="print a built-in scenario as TOML")
    from .scenarios import REGISTRY

    c.add_argument("name", choices=sorted(REGISTRY))
    c.set_defaults(func=_cmd_scenario)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"kneelab: error: {exc}", file=sys.stderr)
        return 2
    except KneelabError as exc:
        print(f"kneelab: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"kneelab: error: {exc.strerror or exc}: {exc.filename or ''}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

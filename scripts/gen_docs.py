"""The generated blocks of the docs, regenerated from the code.

Each block sits between ``<!-- NAME -->`` and ``<!-- /NAME -->`` in a Markdown file and is the
output of one function (the registry's key tables, the supervisor's keys, the tuning bound names, the suite, [tuning] and optimizer keys).
``python scripts/gen_docs.py`` lists the blocks that are stale (exit 1 if any), ``--write``
rewrites them in place; ``tests/test_gen_docs.py`` fails while one is stale.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def blocks() -> list[tuple[str, str, object]]:
    """``[(file relative to the repository, block name, function giving the block's text)]``."""
    import kneelab
    from kneelab.compare import keys_tables as suite_keys
    from kneelab.runtime.faults import keys_tables as fault_keys
    from kneelab.runtime.supervisor import keys_table
    from kneelab.tuning.benchmark import keys_table as benchmark_tuning_keys
    from kneelab.tuning.optimizers import options_tables
    from kneelab.tuning.problem import keys_tables as tuning_keys
    from kneelab.tuning.space import bound_names_table

    return [
        ("docs/scenario-files.md", "keys", kneelab.keydocs.markdown_tables),
        ("docs/scenario-files.md", "fault-keys", fault_keys),
        ("docs/hardware.md", "supervisor-keys", keys_table),
        ("docs/tuning.md", "bound-names", bound_names_table),
        ("docs/compare.md", "suite-keys", suite_keys),
        ("docs/tuning.md", "tuning-keys", tuning_keys),
        ("docs/tuning.md", "benchmark-tuning-keys", benchmark_tuning_keys),
        ("docs/tuning.md", "optimizer-options", options_tables),
    ]


def _split(text: str, name: str, where: str) -> tuple[str, str, str]:
    start, end = f"<!-- {name} -->\n", f"<!-- /{name} -->"
    if text.count(start) != 1 or text.count(end) != 1:
        raise SystemExit(f"{where}: needs exactly one {start.strip()} and one {end}")
    head, rest = text.split(start)
    body, tail = rest.split(end)
    return head + start, body, end + tail


def stale(write: bool = False) -> list[str]:
    """The blocks whose text differs from their function's (rewritten first with ``write``)."""
    out = []
    for rel, name, fn in blocks():
        path = ROOT / rel
        head, body, tail = _split(path.read_text(), name, rel)
        want = fn()
        if body != want:
            out.append(f"{rel}: <!-- {name} -->")
            if write:
                path.write_text(head + want + tail)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="rewrite the stale blocks in place")
    args = ap.parse_args(argv)
    found = stale(write=args.write)
    for s in found:
        print(("rewrote " if args.write else "stale: ") + s)
    if not found:
        print("every generated block is current")
    return 1 if found and not args.write else 0


if __name__ == "__main__":
    sys.exit(main())

"""Fingerprints of what ``kneelab simulate`` writes for every built-in and example scenario.

``python scripts/fingerprints.py`` prints the sha256 of each run's ``result.csv`` and
``metrics.json`` (without its ``provenance`` block, which differs from run to run:
:func:`kneelab.provenance.without`); ``--write`` stores them in ``tests/data/fingerprints.json``, which
``tests/test_fingerprints.py`` checks: a refactor that changes one bit of any output fails it.
Regenerate only for a change that is meant to change the numbers, and say so in the commit.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STORE = ROOT / "tests" / "data" / "fingerprints.json"
FILES = ("result.csv", "metrics.json")


def cases() -> dict[str, Path | str]:
    """``{label: scenario}``: a built-in's name or an example file (relative to the repository)."""
    import kneelab

    out: dict[str, Path | str] = {f"builtin/{name}": name for name in kneelab.scenarios.REGISTRY}
    for folder in ("scenarios", "faults", "tuning"):
        for p in sorted((ROOT / "examples" / folder).glob("*.toml")):
            if "suite" not in tomllib.loads(p.read_text()):  # a tuning suite is not one run
                out[f"{folder}/{p.name}"] = p
    return out


def fingerprint(case: Path | str, workdir: Path) -> dict[str, str]:
    """Run ``kneelab simulate`` on ``case`` in this process; the sha256 of each output file."""
    from kneelab import provenance
    from kneelab.cli import main
    from kneelab.config import scenario_to_toml

    if isinstance(case, str):
        import kneelab

        path = workdir / f"{case}.toml"
        path.write_text(scenario_to_toml(kneelab.scenarios.get(case)))
    else:
        path = case
    out = workdir / f"out-{path.stem}"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = main(["simulate", str(path), "--out", str(out), "--quiet"])
    digests = {"exit": str(code)}
    for name in FILES:
        data = (out / name).read_bytes()
        if name.endswith(".json"):  # the same run on another day, machine or command line: provenance only differs
            data = provenance.without(data).encode("utf-8")
        digests[name] = hashlib.sha256(data).hexdigest()
    return digests


def all_fingerprints() -> dict[str, dict[str, str]]:
    with tempfile.TemporaryDirectory() as d:
        return {label: fingerprint(case, Path(d)) for label, case in cases().items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"store them in {STORE.relative_to(ROOT)}")
    args = ap.parse_args(argv)
    fps = all_fingerprints()
    text = json.dumps(fps, indent=1, sort_keys=True) + "\n"
    if args.write:
        STORE.parent.mkdir(parents=True, exist_ok=True)
        STORE.write_text(text)
        print(f"wrote {len(fps)} fingerprints to {STORE.relative_to(ROOT)}")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

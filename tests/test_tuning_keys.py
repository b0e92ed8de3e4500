"""The ``[tuning]`` and ``[tuning.cost]`` tables described by Spec fields (issue 16), and the resume
fingerprints they must not change.

``tests/data/tuning_fingerprints.json`` holds :meth:`kneelab.tuning.problem.Problem.fingerprint`
of every example tuning file and of every benchmark suite's problems, computed on main before the
tables were described by Specs; a log written before that change must still resume. Regenerate it
(only for a change meant to make old logs unresumable, and say so in the commit) with::

    python tests/test_tuning_keys.py --write
"""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STORE = ROOT / "tests" / "data" / "tuning_fingerprints.json"


def fingerprints() -> dict:
    """``{file relative to the repository [+ " " + controller label]: fingerprint}``."""
    from kneelab.tuning.benchmark import load_benchmark
    from kneelab.tuning.problem import load_problem

    out = {}
    for p in sorted((ROOT / "examples" / "tuning").glob("*.toml")):
        if "tuning" in tomllib.loads(p.read_text()):
            out[str(p.relative_to(ROOT))] = load_problem(p).fingerprint()
    for p in sorted((ROOT / "examples" / "benchmarks").glob("*.toml")):
        d = tomllib.loads(p.read_text())
        if "tuning" in d and "suite" in d:
            for label, prob in load_benchmark(p).problems:
                out[f"{p.relative_to(ROOT)} {label}"] = prob.fingerprint()
    return out


def test_example_fingerprints_are_the_ones_logs_were_written_with():
    want = json.loads(STORE.read_text())
    got = json.loads(json.dumps(fingerprints()))
    assert sorted(got) == sorted(want)
    for key in want:
        assert got[key] == want[key], key


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    STORE.write_text(json.dumps(fingerprints(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {STORE}")

"""Same bits: every built-in and example scenario writes the same ``result.csv`` and
``metrics.json`` bytes as when ``tests/data/fingerprints.json`` was made
(``python scripts/fingerprints.py --write``, only for a change meant to change numbers)."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("kneelab_fingerprints", ROOT / "scripts" / "fingerprints.py")
fingerprints = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fingerprints)

STORED = json.loads(fingerprints.STORE.read_text())
CASES = fingerprints.cases()


def test_every_case_is_stored():
    assert sorted(CASES) == sorted(STORED), "new or removed scenario: regenerate with scripts/fingerprints.py --write"


@pytest.mark.parametrize("label", sorted(CASES))
def test_same_bits(label, tmp_path):
    assert fingerprints.fingerprint(CASES[label], tmp_path) == STORED[label]


def test_fingerprint_sees_a_tiny_change(tmp_path, monkeypatch):
    """The check can fail: moving the initial angles by 1e-12 rad changes result.csv's digest."""
    import kneelab
    from kneelab.config import scenario_to_toml

    sc = kneelab.scenarios.get("paper-bc")
    shifted = tmp_path / "shifted.toml"
    shifted.write_text(scenario_to_toml(sc.replace(initial_state=[*(sc.x0()[:2] + 1e-12), *sc.x0()[2:]])))
    got = fingerprints.fingerprint(shifted, tmp_path)
    assert got["result.csv"] != STORED["builtin/paper-bc"]["result.csv"]

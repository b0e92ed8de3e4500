"""Every generated block of the docs is what its function gives today (scripts/gen_docs.py)."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("kneelab_gen_docs", ROOT / "scripts" / "gen_docs.py")
gen_docs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gen_docs)


def test_every_generated_block_is_current():
    assert gen_docs.stale() == [], "regenerate with: python scripts/gen_docs.py --write"


def test_a_stale_block_is_found_and_rewritten(tmp_path, monkeypatch):
    doc = tmp_path / "docs" / "x.md"
    doc.parent.mkdir()
    doc.write_text("intro\n<!-- b -->\nold\n<!-- /b -->\nafter\n")
    monkeypatch.setattr(gen_docs, "ROOT", tmp_path)
    monkeypatch.setattr(gen_docs, "blocks", lambda: [("docs/x.md", "b", lambda: "new\n")])
    assert gen_docs.stale() == ["docs/x.md: <!-- b -->"]
    assert gen_docs.main(["--write"]) == 0
    assert doc.read_text() == "intro\n<!-- b -->\nnew\n<!-- /b -->\nafter\n"
    assert gen_docs.stale() == [] and gen_docs.main([]) == 0

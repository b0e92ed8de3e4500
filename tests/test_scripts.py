"""The scripts whose output the docs quote run and print what the docs say they print."""

import runpy
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script, argv, capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", [str(ROOT / "scripts" / script), *argv])
    try:
        runpy.run_path(str(ROOT / "scripts" / script), run_name="__main__")
    except SystemExit as exc:  # a script that ends with raise SystemExit(main())
        assert exc.code in (0, None), exc.code
    return capsys.readouterr().out


def test_gait_model_report_prints_the_fit_table(capsys, monkeypatch):
    out = _run("gait_model_report.py", [], capsys, monkeypatch)
    assert "<- chosen" in out and "| free |" in out and "LOSO RMS thigh / knee" in out


@pytest.mark.slow
def test_stance_load_table_ranks_the_controllers_as_docs_gait_says(capsys, monkeypatch):
    out = _run("stance_load_table.py", [], capsys, monkeypatch)
    rows = {line.split()[0]: [float(v) for v in line.split()[1:]] for line in out.splitlines()[1:]}
    assert "52.8 kg (derived)" in out.splitlines()[0]
    bc, abc, bsmc = rows["backstepping"], rows["adaptive-backstepping"], rows["backstepping-sliding-mode"]
    for j in (0, 1):  # derived mass and 70 kg
        assert abc[j] < 0.2 * bc[j] and bsmc[j] < 0.3 * bc[j]
    assert all(r[0] < r[1] for r in rows.values())  # the lighter wearer's load is the smaller error

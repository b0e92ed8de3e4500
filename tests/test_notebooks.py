"""The notebooks in notebooks/ run from top to bottom (nbclient, a fresh kernel each) and print what
they promise, so that they cannot rot. They are committed without outputs. Skipped, with the
reason, where nbclient or ipykernel is not installed (both are in the test extra, so CI runs them)."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
TIMEOUT_S = 600  #: per cell; a cold compile cache is the slow case


def test_there_are_three_notebooks_committed_without_outputs():
    assert [p.name for p in NOTEBOOKS] == ["01-reproduce-the-paper.ipynb", "02-compare-controllers-walking.ipynb",
                                           "03-write-your-own-controller.ipynb"]
    for p in NOTEBOOKS:
        nb = json.loads(p.read_text(encoding="utf-8"))
        for cell in nb["cells"]:
            if cell["cell_type"] == "code":
                assert cell["outputs"] == [] and cell["execution_count"] is None, p.name


def _run(path: Path, cwd: Path):
    """The notebook executed: (its cells, all the text it printed or returned)."""
    nbformat = pytest.importorskip("nbformat", reason="nbformat is not installed (pip install 'kneelab[test]')")
    nbclient = pytest.importorskip("nbclient", reason="nbclient is not installed (pip install 'kneelab[test]')")
    pytest.importorskip("ipykernel", reason="ipykernel is not installed (pip install 'kneelab[test]')")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=TIMEOUT_S, kernel_name="python3", resources={"metadata": {"path": str(cwd)}})
    client.execute()  # raises CellExecutionError, with the cell and its traceback, if a cell fails
    text = []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            assert out["output_type"] != "error", out
            if out["output_type"] == "stream":
                text.append(out["text"])
            elif "data" in out and "text/plain" in out["data"]:
                text.append(out["data"]["text/plain"])
    return nb.cells, "".join(text)


def _images(cells) -> int:
    return sum("image/png" in out.get("data", {}) for c in cells for out in c.get("outputs", []))


def test_reproduce_the_paper(tmp_path):
    cells, text = _run(NOTEBOOKS[0], tmp_path)
    from kneelab import paper

    t3 = paper.table3()
    for ctrl in ("bc", "abc"):
        for j in range(2):
            assert f"{ctrl.upper()} RMS link {j + 1} [rad]: {t3[ctrl + '_rms'][j]!r}\n" in text
    assert re.search(r"ABC +2 +5\.072e-05", text)  # the printed table's value beside ours
    assert "Result('paper-abc', controller='adaptive-backstepping', 10001 samples over 10 s, ok" in text
    assert _images(cells) >= 1  # Result.plot() shows in a notebook


def test_compare_controllers_walking(tmp_path):
    cells, text = _run(NOTEBOOKS[1], tmp_path)
    assert "walk-knee-free - adaptive-backstepping 2 s" in text
    assert "runs: 4 per controller, diverged: 0" in text
    for name in ("ABC (the file's)", "BC", "BSMC", "PID"):
        assert re.search(rf"^{re.escape(name)} +BatchResult\('walk-knee-free', 4 runs, 0 diverged, varied: seeds", text, re.M), name
    m = re.search(r"best: (.+?) - Result\('walk-knee-free'", text)
    assert m and m.group(1) in ("ABC (the file's)", "BC", "BSMC", "PID")
    assert _images(cells) >= 1


def test_write_your_own_controller(tmp_path):
    cells, text = _run(NOTEBOOKS[2], tmp_path)
    m = re.search(r"check_controller: (\d+) checks passed", text)
    assert m and int(m.group(1)) >= 5
    rms = {name: [float(v) for v in vals.split()] for name, vals in
           re.findall(r"^(PD \+ gravity \(yours\)|BC \(vector\)) +RMS error \[rad\] (\S+ \S+)$", text, re.M)}
    assert set(rms) == {"PD + gravity (yours)", "BC (vector)"} and np.all(np.isfinite(sum(rms.values(), [])))
    assert "BatchResult('paper-abc', 16 runs, 0 diverged, varied: kp" in text
    assert re.search(r"best kp = \[[\d.]+, [\d.]+\], RMS [\d.e+-]+ rad", text)
    assert _images(cells) >= 1

"""The runnable examples run (and print what they promise)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_custom_controller_example_runs():
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "custom_controller.py")], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert lines[0] == "check_controller: 6 checks passed"
    assert len(lines) == 6 and lines[2].startswith("PD + gravity comp. (yours)")
    rms = {line[:28].strip(): [float(v) for v in line[28:].split()[:2]] for line in lines[2:5]}
    # under the heavier plant, the adaptive controller beats the two fixed-gain ones on both links
    abc = rms["ABC (vector, Lyapunov law)"]
    for other in ("PD + gravity comp. (yours)", "BC (vector)"):
        assert abc[0] < rms[other][0] and abc[1] < rms[other][1]
    assert lines[5].startswith("batch: 64 runs of 10 s")


DOC_BLOCKS = [(p.name, i, code) for p in sorted((ROOT / "docs").glob("*.md"))
              for i, code in enumerate(re.findall(r"```python\n(.*?)```", p.read_text(), flags=re.S))]


@pytest.mark.parametrize("name,i,code", DOC_BLOCKS, ids=[f"{n}-{i}" for n, i, _ in DOC_BLOCKS])
def test_documented_python_examples_run(name, i, code, tmp_path):
    script = tmp_path / f"doc_example_{i}.py"
    script.write_text(code)
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr

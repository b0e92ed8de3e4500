"""The README's Python block runs as written."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_python_example_runs(monkeypatch):
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks
    monkeypatch.chdir(ROOT)
    for code in blocks:
        namespace = {}
        exec(compile(code, "README.md", "exec"), namespace)
    r = namespace["result"]
    assert r.success and namespace["scenario"].name == "paper-bc"


def test_readme_shell_commands_run_as_written(tmp_path):
    """Every `kneelab` line of the README's shell block, in order, in a scratch folder (the tune,
    reproduce and benchmark lines have their own tests: tests/test_tuning.py, tests/test_paper.py,
    tests/test_benchmark.py)."""
    import subprocess
    import sys

    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Use it from the shell\n\n```bash\n(.*?)```", text, flags=re.S).group(1)
    lines = [x.split("#")[0].split() for x in block.splitlines() if x.startswith("kneelab ")]
    assert len(lines) >= 8
    ran = 0
    for args in lines:
        if args[1] in ("tune", "reproduce", "benchmark"):
            continue
        args = [str(ROOT / a) if a.startswith("examples/") else a for a in args[1:]]
        r = subprocess.run([sys.executable, "-m", "kneelab", *args, *(["--quiet"] if args[0] in ("simulate", "compare", "run") else [])],
                           capture_output=True, text=True, cwd=tmp_path, timeout=600)
        assert r.returncode == 0, (args, r.stderr)
        ran += 1
    assert ran >= 7
    assert (tmp_path / "fault" / "events.csv").read_text().splitlines()[1].split(",")[1] == "stuck"
    assert (tmp_path / "sil" / "timing.csv").exists() and (tmp_path / "leg.gif").exists()

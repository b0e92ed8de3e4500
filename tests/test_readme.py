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

"""The runnable examples run (and print what they promise)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_custom_controller_example_runs():
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "custom_controller.py")], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 4 and "python" in lines[1] and "compiled" in lines[2]

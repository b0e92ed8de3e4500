"""Packaging (issue 21): a PEP 639 license expression that covers the code and the shipped data,
license files for each, classifiers, keywords, py.typed in the package; the wheel's METADATA says so
(the slow test builds the wheel)."""

import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PROJECT = PYPROJECT["project"]
GAIT = ROOT / "src" / "kneelab" / "data" / "gait"


def test_the_license_expression_names_the_code_s_and_the_data_s():
    lic = PROJECT["license"]
    assert isinstance(lic, str), "PEP 639: an SPDX expression, not a table"
    terms = set(lic.split(" AND "))
    assert terms == {"MIT", "CC-BY-SA-4.0", "Apache-2.0"}
    assert "MIT License" in (ROOT / "LICENSE").read_text()
    # every license the data's own files state is in the expression
    data_readme = (GAIT / "README.md").read_text()
    assert "CC BY-SA 4.0" in data_readme and "Apache-2.0" in data_readme
    assert not any(c.startswith("License ::") for c in PROJECT["classifiers"])  # PEP 639: the expression only


def test_license_files_match_the_code_s_and_each_data_license():
    matched = set()
    for pattern in PROJECT["license-files"]:
        hits = sorted(ROOT.glob(pattern))
        assert hits, f"license-files pattern {pattern!r} matches nothing"
        matched |= {p.relative_to(ROOT).as_posix() for p in hits}
    want = {"LICENSE"} | {p.relative_to(ROOT).as_posix() for p in GAIT.glob("LICENSE-*.txt")}
    assert len(want) == 3 and matched == want


def test_build_system_classifiers_keywords_and_py_typed():
    req = PYPROJECT["build-system"]["requires"]
    assert any(r.replace(" ", "").startswith("setuptools>=") and int(r.split(">=")[1].split(".")[0]) >= 77 for r in req)
    cls = PROJECT["classifiers"]
    assert "Typing :: Typed" in cls and "Programming Language :: Python :: 3 :: Only" in cls
    assert len(set(cls)) == len(cls)
    assert PROJECT["keywords"] and all(isinstance(k, str) and k for k in PROJECT["keywords"])
    assert (ROOT / "src" / "kneelab" / "py.typed").is_file()
    assert "py.typed" in PYPROJECT["tool"]["setuptools"]["package-data"]["kneelab"]


@pytest.mark.slow
def test_the_wheel_carries_the_license_metadata_and_py_typed(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "-w", str(tmp_path), "--no-deps", "-q"],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    whl = next(tmp_path.glob("kneelab-*.whl"))
    with zipfile.ZipFile(whl) as z:
        names = z.namelist()
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    assert "License-Expression: MIT AND CC-BY-SA-4.0 AND Apache-2.0" in meta.splitlines()
    files = [ln.split(": ", 1)[1] for ln in meta.splitlines() if ln.startswith("License-File: ")]
    assert sorted(Path(f).name for f in files) == ["LICENSE", "LICENSE-GaitAnalysisToolKit.txt", "LICENSE-Schwartz2008.txt"]
    assert "kneelab/py.typed" in names
    assert "Classifier: Typing :: Typed" in meta

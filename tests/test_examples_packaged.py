"""The examples ship with the package (kneelab/examples, read through importlib.resources):
`kneelab scenario --list` names every one, `kneelab scenario NAME` prints any of them as the file
holds it, `--copy DIR` copies them out all or nothing. One slow test builds the wheel, installs it in
a fresh virtual environment and runs the README's lines from a copied examples/ folder."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from kneelab import scenarios
from kneelab.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _repo_files() -> dict:
    """{path below examples/: bytes} of the repo's examples (the one source of the shipped ones)."""
    return {p.relative_to(EXAMPLES).as_posix(): p.read_bytes() for p in sorted(EXAMPLES.rglob("*"))
            if p.is_file() and "__pycache__" not in p.parts}


REPO = _repo_files()
KEYS = sorted(k.rsplit(".", 1)[0] for k in REPO)


def test_the_shipped_examples_are_the_repos_examples():
    shipped = scenarios.example_files()
    assert sorted(shipped) == KEYS and len(KEYS) >= 30
    for key, f in shipped.items():
        rel = f"{key}.{f.name.rsplit('.', 1)[1]}"
        assert f.read_bytes() == REPO[rel], rel


def test_list_names_every_example_and_the_paper_scenarios(capsys):
    assert main(["scenario", "--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in lines]
    assert names == [*scenarios.REGISTRY, *KEYS]
    for line in lines:  # each with a one-line description
        assert len(line.split(None, 1)) == 2, line
    desc = dict(line.split(None, 1) for line in lines)
    assert desc["faults/nan"] == "Fault injection: the knee encoder reads NaN for one tick."
    assert desc["scenarios/open-loop-10deg"] == "The paper's Fig. 3: no control, both links released at 10 degrees (0.17453 rad)."
    assert desc["custom_controller"].startswith("Write your own controller outside kneelab")
    assert desc["paper-bc"].startswith("Table III, BC column")


@pytest.mark.parametrize("rel", sorted(REPO))
def test_each_example_prints_as_the_file_holds_it(rel, capsys):
    key = rel.rsplit(".", 1)[0]
    for name in (key, f"examples/{rel}", rel):
        assert main(["scenario", name]) == 0
        assert capsys.readouterr().out.encode("utf-8") == REPO[rel], name


def test_a_bare_name_finds_the_scenarios_folder_first(capsys):
    assert main(["scenario", "walk-knee-free"]) == 0  # also in benchmarks/: the scenarios/ one
    assert capsys.readouterr().out.encode() == REPO["scenarios/walk-knee-free.toml"]
    assert main(["scenario", "benchmarks/walk-knee-free"]) == 0
    assert capsys.readouterr().out.encode() == REPO["benchmarks/walk-knee-free.toml"]
    assert main(["scenario", "nan"]) == 0
    assert capsys.readouterr().out.encode() == REPO["faults/nan.toml"]


def test_a_builtin_name_is_the_builtin_scenario(capsys):
    import tomllib

    assert main(["scenario", "paper-bc"]) == 0
    text = capsys.readouterr().out
    assert text.encode() != REPO["scenarios/paper-bc.toml"] and tomllib.loads(text)["name"] == "paper-bc"


def test_an_unknown_name_is_one_line_with_close_matches(capsys):
    assert main(["scenario", "walk-kne-free"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and len(out.err.strip().splitlines()) == 1
    assert "'walk-kne-free'" in out.err and "close matches: walk-knee-free" in out.err and "--list" in out.err
    assert main(["scenario", "zzzz"]) == 2
    assert "close matches" not in capsys.readouterr().err


def test_scenario_takes_one_of_name_list_copy(capsys, tmp_path):
    assert main(["scenario"]) == 2
    assert main(["scenario", "paper-bc", "--list"]) == 2
    assert "not NAME and --list" in capsys.readouterr().err
    assert main(["scenario", "--list", "--copy", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


def _tree(d: Path) -> dict:
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_copy_writes_the_examples_tree(tmp_path, capsys):
    out = tmp_path / "new" / "examples"
    assert main(["scenario", "--copy", str(out)]) == 0
    assert f"copied {len(REPO)} example files to {out}/" in capsys.readouterr().out
    assert _tree(out) == REPO
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == ["examples"]  # no staging folder left
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["scenario", "--copy", str(empty)]) == 0 and _tree(empty) == REPO


def test_copy_refuses_a_folder_that_holds_anything(tmp_path, capsys):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("keep me")
    assert main(["scenario", "--copy", str(d)]) == 2
    assert "is not empty" in capsys.readouterr().err
    assert _tree(d) == {"notes.txt": b"keep me"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # nothing staged beside it
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["scenario", "--copy", str(f)]) == 2 and f.read_text() == "x"
    hidden = tmp_path / "hidden"
    hidden.mkdir()
    (hidden / ".git").mkdir()
    assert main(["scenario", "--copy", str(hidden)]) == 2


def test_copy_leaves_nothing_when_it_fails(tmp_path, monkeypatch):
    """All or nothing: an error while writing removes the staging folder and the parents it made."""
    from pathlib import Path as P

    real = P.write_bytes
    calls = []

    def failing(self, data):
        calls.append(self)
        if len(calls) == 5:
            raise OSError(28, "No space left on device")
        return real(self, data)

    monkeypatch.setattr(P, "write_bytes", failing)
    from kneelab._io import OutputError

    with pytest.raises(OutputError, match="No space left on device; nothing was written"):
        scenarios.copy_examples(tmp_path / "a" / "b")
    assert list(tmp_path.iterdir()) == []


def test_describe():
    assert scenarios.describe("# One. Two.\n# three\nname = 'x'\n") == "One."
    assert scenarios.describe("# Fig. 3 of the paper, and more\n# on a second line\n") == "Fig. 3 of the paper, and more on a second line"
    assert scenarios.describe('"""A module.\n\nMore."""\n') == "A module."
    assert scenarios.describe('[x]\nname = "walk"\n') == "walk"
    assert scenarios.describe("[x]\n") == ""
    long = scenarios.describe("# " + "word " * 60)
    assert len(long) == scenarios.DESCRIPTION_CHARS and long.endswith("\u2026")


@pytest.mark.slow
def test_a_wheel_installed_in_a_fresh_venv_runs_the_readme_lines(tmp_path):
    """Build the wheel from a copy of the checkout, install it (without its dependencies, which this
    environment's site-packages lends) into a new virtual environment, and from an empty folder:
    list, copy the examples out, simulate the README's paper-bc and a suite's relative paths resolve."""
    import sysconfig
    import venv

    src = tmp_path / "src"
    shutil.copytree(ROOT, src, symlinks=True,
                    ignore=shutil.ignore_patterns(".git", "build", "dist", "*.egg-info", "__pycache__", ".hypothesis",
                                                  ".pytest_cache", ".ci-venv*", "paper-results"))
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(wheels), str(src)],
                   check=True, capture_output=True, text=True, timeout=600)
    (wheel,) = wheels.glob("kneelab-*.whl")
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "--quiet", str(wheel)], check=True,
                   capture_output=True, text=True, timeout=600)
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], check=True,
                          capture_output=True, text=True).stdout.strip()
    # the dependencies from this environment (a .pth line: its own .pth files, the editable kneelab's, are not read)
    Path(site, "zz_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = tmp_path / "user"
    work.mkdir()
    env = {**os.environ, "PYTHONNOUSERSITE": "1"}
    env.pop("PYTHONPATH", None)
    kneelab = [str(py), "-m", "kneelab"]

    def run(*args):
        proc = subprocess.run([*kneelab, *args], cwd=work, env=env, capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, proc.stderr
        return proc.stdout

    where = subprocess.run([str(py), "-c", "import kneelab; print(kneelab.__file__)"], cwd=work, env=env, check=True,
                           capture_output=True, text=True).stdout.strip()
    assert where.startswith(site), where  # the wheel's kneelab, not the checkout's
    names = [line.split()[0] for line in run("scenario", "--list").splitlines()]
    assert names == [*scenarios.REGISTRY, *KEYS]
    assert run("scenario", "walk-knee-free").encode() == REPO["scenarios/walk-knee-free.toml"]
    run("scenario", "--copy", "examples")
    assert _tree(work / "examples") == REPO
    out = run("simulate", "examples/scenarios/paper-bc.toml", "--out", "run")
    assert "paper-bc" in out and (work / "run" / "result.csv").is_file()
    proc = subprocess.run([*kneelab, "scenario", "--copy", "examples"], cwd=work, env=env, capture_output=True, text=True)
    assert proc.returncode == 2 and "is not empty" in proc.stderr


def test_every_key_and_path_finds_its_example():
    for key, f in scenarios.example_files().items():
        rel = f"{key}.{f.name.rsplit('.', 1)[1]}"
        assert scenarios.lookup(key) == scenarios.lookup(rel) == scenarios.lookup(f"examples/{rel}") == ("example", key)
    for name in scenarios.REGISTRY:
        assert scenarios.lookup(name) == ("builtin", name)



@settings(max_examples=200, deadline=None)
@given(st.text(st.characters(blacklist_categories=("Cs",)), max_size=400))
def test_a_description_is_one_short_line_whatever_the_file(text):
    d = scenarios.describe(text)
    assert "\n" not in d and "\r" not in d and len(d) <= scenarios.DESCRIPTION_CHARS
    assert d == d.strip()

"""kneelab compare's inputs: scenario labels are unique, a file listed twice and bad backends
are refused with one line, and the Python entry point checks its arguments."""

import contextlib
import io
from pathlib import Path

import pytest

from kneelab.cli import main
from kneelab.compare import compare, load_suite, scenario_labels
from kneelab.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
BC = ROOT / "examples" / "scenarios" / "paper-bc.toml"


def _cli(*argv):
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        return main([*map(str, argv)]), err.getvalue()


def test_labels_are_stems_unless_two_files_share_one():
    assert scenario_labels(["walk-free.toml", "../s/walk-fast.toml"]) == ["walk-free", "walk-fast"]
    assert scenario_labels(["x/a.toml", "y/a.toml", "b.toml"]) == ["x/a", "y/a", "b"]
    assert scenario_labels(["p/x/a.toml", "q/x/a.toml"]) == ["p/x/a", "q/x/a"]
    # y/a and y--a would both be written y--a in a file name (tracking_y--a.png, best-y--a.toml)
    labels = scenario_labels(["x/a.toml", "y/a.toml", "y--a.toml"])
    assert labels == ["x/a#0", "y/a#1", "y--a#2"]
    from kneelab.compare import file_label

    assert len({file_label(lb) for lb in labels}) == 3


def _short_copy(folder: Path) -> Path:
    folder.mkdir()
    p = folder / "a.toml"
    p.write_text(BC.read_text().replace("duration = 10.0", "duration = 0.5"))
    return p


def test_two_scenarios_with_one_stem_stay_apart(tmp_path):
    _short_copy(tmp_path / "x")
    b = _short_copy(tmp_path / "y")
    b.write_text(b.read_text().replace("value = [1.212, 0.5843]", "value = [5.0, 2.0]"))
    suite = tmp_path / "suite.toml"
    suite.write_text('[suite]\nscenarios = ["x/a.toml", "y/a.toml"]\nseeds = 2\n[[controller]]\ntype = "backstepping"\n')
    _, scenarios, *_ = load_suite(suite)
    assert [lb for lb, _ in scenarios] == ["x/a", "y/a"]
    out = compare(suite, tmp_path / "cmp")
    rows = {r["scenario"]: r for r in out["rows"]}
    assert set(rows) == {"x/a", "y/a"} and rows["x/a"]["rms_q1_deg_p50"] != rows["y/a"]["rms_q1_deg_p50"]
    assert (tmp_path / "cmp" / "tracking_x--a.png").is_file() and (tmp_path / "cmp" / "tracking_y--a.png").is_file()


def test_a_file_listed_twice_is_refused(tmp_path):
    _short_copy(tmp_path / "x")
    suite = tmp_path / "suite.toml"
    suite.write_text('[suite]\nscenarios = ["x/a.toml", "./x/a.toml"]\nseeds = 2\n[[controller]]\ntype = "backstepping"\n')
    code, err = _cli("compare", suite, "--out", tmp_path / "cmp", "--quiet")
    assert code == 2 and "twice" in err and "Traceback" not in err and not (tmp_path / "cmp").exists()


@pytest.mark.parametrize("scheduler", ["nonsense", "foo://x:1", "tcp://", "127.0.0.1"])
def test_a_bad_scheduler_address_is_one_line(tmp_path, scheduler):
    pytest.importorskip("distributed")
    suite = ROOT / "examples" / "suites" / "paper.toml"
    code, err = _cli("compare", suite, "--out", tmp_path / "cmp", "--backend", "dask", "--scheduler", scheduler, "--quiet")
    assert code == 2 and "tcp://HOST:PORT" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "cmp").exists()


def test_the_python_entry_point_checks_its_path(tmp_path):
    with pytest.raises(ConfigError, match="file path"):
        compare(3, tmp_path / "out")
    assert not (tmp_path / "out").exists()

"""Provenance (kneelab.provenance): a block in every JSON file kneelab writes and one line at the end
of every report.md, with the right keys and types; read without running git outside a checkout;
never failing; and ignored wherever two runs' outputs are compared (the fingerprints, tune's resume)."""

import datetime
import importlib.util
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import kneelab
from kneelab import provenance
from kneelab.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAPER_BC = ROOT / "examples" / "scenarios" / "paper-bc.toml"


def check_block(b: dict, command_has=()):
    """The block's keys (in order) and types; the versions are the installed ones."""
    assert list(b) == list(provenance.FIELDS)
    assert b["kneelab"] == kneelab.__version__
    assert b["git_commit"] is None or re.fullmatch(r"[0-9a-f]{40}", b["git_commit"])
    assert b["git_dirty"] in (None, True, False)
    if b["git_commit"] is None:
        assert b["git_dirty"] is None
    assert isinstance(b["python"], str) and b["python"].split()[0].count(".") == 2
    assert list(b["packages"]) == list(provenance.PACKAGES)
    assert b["packages"]["numpy"] == np.__version__
    import numba

    assert b["packages"]["numba"] == numba.__version__
    assert all(v is None or isinstance(v, str) for v in b["packages"].values())
    assert isinstance(b["command"], str)
    for part in command_has:
        assert part in b["command"], (part, b["command"])
    datetime.datetime.strptime(b["date_utc"], "%Y-%m-%dT%H:%M:%SZ")  # ISO 8601, UTC, to the second
    assert isinstance(b["platform"], str) and b["platform"]
    assert isinstance(b["machine"], str)
    assert isinstance(b["cpu_count"], int) and b["cpu_count"] >= 1


def check_report(text: str, command_has=()):
    """One provenance line, the last line of the report, naming the version and the command."""
    lines = text.splitlines()
    prov = [ln for ln in lines if ln.startswith(provenance.LINE_PREFIX)]
    assert len(prov) == 1 and lines[-1] == prov[0] and text.endswith("\n")
    assert f"kneelab {kneelab.__version__}" in prov[0] and f"numpy {np.__version__}" in prov[0]
    assert re.search(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", prov[0])
    for part in command_has:
        assert part in prov[0], (part, prov[0])


# ------------------------------------------------------------------------------------- the block itself
def test_the_block_has_every_key_with_its_type():
    check_block(provenance.provenance())


def test_the_commit_of_this_checkout_is_git_s(monkeypatch):
    root = provenance._checkout(Path(provenance.__file__).parent)
    git = shutil.which("git")
    if root is None or git is None:
        pytest.skip("not run from a git checkout with git installed")
    head = subprocess.run([git, "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert provenance.read_commit(root) == head
    assert provenance.provenance()["git_commit"] == head


def _repo(tmp_path, head="ref: refs/heads/main\n"):
    g = tmp_path / "repo" / ".git"
    (g / "refs" / "heads").mkdir(parents=True)
    (g / "HEAD").write_text(head)
    return tmp_path / "repo", g


def test_read_commit_follows_loose_and_packed_refs_and_worktrees(tmp_path):
    a, b = "a" * 40, "0123456789abcdef0123456789abcdef01234567"
    root, g = _repo(tmp_path)
    assert provenance.read_commit(root) is None  # the branch has no commit yet
    (g / "packed-refs").write_text(f"# pack-refs with: peeled\n{b} refs/heads/other\n{a} refs/heads/main\n")
    assert provenance.read_commit(root) == a
    (g / "refs" / "heads" / "main").write_text(b + "\n")  # a loose ref wins over the packed one
    assert provenance.read_commit(root) == b
    (g / "HEAD").write_text(a + "\n")  # detached
    assert provenance.read_commit(root) == a
    (g / "HEAD").write_text("garbage\n")
    assert provenance.read_commit(root) is None
    # a worktree: .git is a file naming its folder, whose commondir holds the shared refs
    (g / "HEAD").write_text("ref: refs/heads/main\n")
    wt_git = g / "worktrees" / "wt"
    wt_git.mkdir(parents=True)
    (wt_git / "HEAD").write_text("ref: refs/heads/feature\n")
    (wt_git / "commondir").write_text("../..\n")
    (g / "refs" / "heads" / "feature").write_text(a + "\n")
    wt = tmp_path / "wt"
    wt.mkdir()
    (wt / ".git").write_text(f"gitdir: {wt_git}\n")
    assert provenance.read_commit(wt) == a
    (wt / ".git").write_text("not a gitdir line\n")
    assert provenance.read_commit(wt) is None


def test_outside_a_checkout_git_is_not_run_and_nothing_fails(monkeypatch):
    """An installed kneelab (site-packages): no commit, no git process; a failing platform call is null."""
    site = Path("/nonexistent/site-packages/kneelab")
    assert provenance._checkout(site) is None

    def no_git(*a, **k):
        raise AssertionError("git was run outside a checkout")

    monkeypatch.setattr(provenance, "_checkout", lambda start: None)
    monkeypatch.setattr(provenance.subprocess, "run", no_git)
    monkeypatch.setattr(provenance.platform, "platform", lambda: 1 / 0)
    provenance._static.cache_clear()
    try:
        b = provenance.provenance()
    finally:
        provenance._static.cache_clear()
    assert b["git_commit"] is None and b["git_dirty"] is None and b["platform"] is None
    assert b["kneelab"] == kneelab.__version__


def test_source_date_epoch_sets_the_date(monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "86400")
    assert provenance.provenance()["date_utc"] == "1970-01-02T00:00:00Z"
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "not a number")  # ignored: the clock
    assert provenance.provenance()["date_utc"].startswith(str(datetime.datetime.now(datetime.timezone.utc).year))


def test_the_command_is_the_cli_s_while_it_runs():
    token = provenance.set_command(["simulate", "a b.toml", "--out", "o"])
    try:
        assert provenance.command_line() == "kneelab simulate 'a b.toml' --out o"
    finally:
        provenance.reset_command(token)
    assert not provenance.command_line().startswith("kneelab simulate")


# ------------------------------------------------------------------------------------- without()
json_values = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=False)
                           | st.text(max_size=8), lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
                           max_leaves=10)


@given(st.dictionaries(st.text(max_size=6).filter(lambda k: k != "provenance"), json_values, max_size=5))
def test_without_gives_back_the_exact_bytes_written_before(payload):
    plain = json.dumps(payload, indent=2) + "\n"
    stamped = json.dumps(provenance.stamped(payload), indent=2) + "\n"
    assert provenance.without(stamped) == plain
    assert provenance.without(plain) == plain  # nothing to remove: unchanged


@given(st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=60))
def test_a_report_without_its_line_is_the_report(report):
    back = provenance.without(provenance.with_line(report))
    assert back == report.rstrip("\n") + "\n"


def test_without_still_sees_every_other_change():
    a = json.dumps(provenance.stamped({"rms_error": [0.1, 0.2]}), indent=2) + "\n"
    b = json.dumps(provenance.stamped({"rms_error": [0.1, 0.2000001]}), indent=2) + "\n"
    assert provenance.without(a) != provenance.without(b)
    r = provenance.with_line("# report\n\nBC 0.0914 rad\n")
    assert provenance.without(r) != provenance.without(r.replace("0.0914", "0.0915"))


# ------------------------------------------------------------------------------------- every output
def test_simulate_writes_the_block_into_metrics_json(tmp_path):
    out = tmp_path / "o"
    assert main(["simulate", str(PAPER_BC), "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    check_block(m["provenance"], command_has=("kneelab simulate", str(PAPER_BC), str(out)))
    assert list(m)[-1] == "provenance" and m["success"] is True
    assert kneelab.Result.from_dir(out).success  # the reader does not mind it


def test_the_fingerprints_ignore_provenance(tmp_path, monkeypatch):
    """scripts/fingerprints.py: two runs a day apart, with other --out folders, give the stored digests."""
    spec = importlib.util.spec_from_file_location("kneelab_fp", ROOT / "scripts" / "fingerprints.py")
    fp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fp)
    stored = json.loads(fp.STORE.read_text())["scenarios/paper-bc.toml"]
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    one = fp.fingerprint(PAPER_BC, tmp_path / "a")
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "86400")
    two = fp.fingerprint(PAPER_BC, tmp_path / "b")
    assert one == two == stored
    a, b = (tmp_path / d / "out-paper-bc" / "metrics.json" for d in "ab")
    assert a.read_bytes() != b.read_bytes() and provenance.content(a) == provenance.content(b)


def test_run_writes_the_block_into_metrics_json(tmp_path):
    out = tmp_path / "o"
    f = ROOT / "examples" / "faults" / "stuck.toml"
    assert main(["run", str(f), "--out", str(out), "--quiet", "--duration", "2.5"]) in (0, 1)  # the fault at 2 s
    m = json.loads((out / "metrics.json").read_text())
    check_block(m["provenance"], command_has=("kneelab run", "--duration 2.5"))
    assert "timing" in m


def test_stability_map_writes_provenance_json(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[controller]\ntype = 'adaptive-backstepping'\ngamma = [1, 1]\n[simulation]\nduration = 0.5\n")
    assert main(["stability-map", str(p), "--rates", "1000", "--out", str(tmp_path / "o")]) == 0
    j = json.loads((tmp_path / "o" / "provenance.json").read_text())
    assert list(j) == ["provenance"]
    check_block(j["provenance"], command_has=("kneelab stability-map", "--rates 1000"))


def test_reproduce_stamps_table3_json_and_report_md(tmp_path):
    out = tmp_path / "paper"
    assert main(["reproduce", "--out", str(out)]) == 0
    j = json.loads((out / "table3.json").read_text())
    check_block(j["provenance"], command_has=("kneelab reproduce",))
    check_report((out / "report.md").read_text(), command_has=("kneelab reproduce",))
    assert j["provenance"]["date_utc"] in (out / "report.md").read_text()  # one block for both files


def _short_suite(tmp_path):
    text = PAPER_BC.read_text().replace("duration = 10.0", "duration = 0.3")
    (tmp_path / "a.toml").write_text(text)
    suite = tmp_path / "suite.toml"
    suite.write_text('[suite]\nscenarios = ["a.toml"]\nseeds = 2\n[[controller]]\nlabel = "BC"\ntype = "backstepping"\n'
                     '[[controller]]\ntype = "pid"\n[uncertainty]\nm1 = 0.3\nseed = 2\n')
    return suite


def test_compare_ends_its_report_with_the_line(tmp_path):
    suite = _short_suite(tmp_path)
    assert main(["compare", str(suite), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    check_report((tmp_path / "o" / "report.md").read_text(), command_has=("kneelab compare", str(suite)))


def _short_tuning(tmp_path):
    text = (ROOT / "examples" / "tuning" / "paper-bc.toml").read_text()
    text = text.replace("duration = 10.0", "duration = 0.3").replace("popsize = 30", "popsize = 10")
    text = text.replace("draws = 2 ", "draws = 1 ").replace("holdout_draws = 8", "holdout_draws = 1")
    f = tmp_path / "bc.toml"
    f.write_text(text)
    return f


def test_tune_stamps_summary_json_and_report_md_and_resume_ignores_them(tmp_path, monkeypatch):
    from kneelab.tuning.store import read_fingerprint

    f = _short_tuning(tmp_path)
    out = tmp_path / "o"
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")
    assert main(["tune", str(f), "--optimizer", "random", "--budget", "10", "--seeds", "1", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    check_block(s["provenance"], command_has=("kneelab tune", "--budget 10"))
    check_report((out / "report.md").read_text(), command_has=("kneelab tune",))
    assert "provenance" not in json.dumps(read_fingerprint(out / "tuning.sqlite"))  # the resume key holds none
    first = {n: provenance.content(out / n) for n in ("summary.json", "report.md")}
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "86400")  # another day: the resume is accepted, and says so
    assert main(["tune", str(f), "--optimizer", "random", "--budget", "10", "--seeds", "1", "--out", str(out), "--quiet",
                 "--resume"]) == 0
    assert json.loads((out / "summary.json").read_text())["provenance"]["date_utc"] == "1970-01-02T00:00:00Z"
    assert {n: provenance.content(out / n) for n in ("summary.json", "report.md")} == first


BENCH_SCENARIO = """[model]
gravity = 'down'
actuated = 'knee'
[reference]
type = 'gait'
speed = '{speed}'
[simulation]
duration = 0.2
control_period = 0.002
"""

BENCH_SUITE = """[suite]
name = "tiny"
scenarios = ["walk.toml"]
seeds = 1
[[controller]]
label = "PID"
type = "pid"
[[controller]]
label = "BC"
type = "backstepping"
[uncertainty]
m2 = 0.2
seed = 1
[tuning]
popsize = 8
holdout = ["fast.toml"]
holdout_draws = 1
[tuning.bounds.BC]
c3 = [1.0, 60.0]
c4 = [1.0, 60.0]
"""


def test_benchmark_ends_its_report_and_its_tunings_with_provenance(tmp_path):
    (tmp_path / "walk.toml").write_text(BENCH_SCENARIO.format(speed="free"))
    (tmp_path / "fast.toml").write_text(BENCH_SCENARIO.format(speed="fast"))
    suite = tmp_path / "suite.toml"
    suite.write_text(BENCH_SUITE)
    out = tmp_path / "o"
    assert main(["benchmark", str(suite), "--budget", "8", "--seeds", "1", "--out", str(out), "--quiet"]) == 0
    report = (out / "report.md").read_text()
    check_report(report, command_has=("kneelab benchmark",))
    assert "How the controllers were tuned" in report
    for label in ("PID", "BC"):
        check_block(json.loads((out / "tune" / label / "summary.json").read_text())["provenance"],
                    command_has=("kneelab benchmark",))
        check_report((out / "tune" / label / "report.md").read_text())

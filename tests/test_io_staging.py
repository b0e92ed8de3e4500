"""Third red-team pass on the staged output (kneelab._io) and the CLI around it: cross-device
output folders, stale staging folders, an all-or-nothing commit under interruption, long names,
"wrote" only after the commit, --out checked before the run, exit codes, signals, long values in
messages."""

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import kneelab.cli
import kneelab.engine
import kneelab.report
import kneelab.stability
from kneelab import _io
from kneelab._io import Staged, write_all
from kneelab.cli import main
from kneelab.engine.notice import strip_notice

ROOT = Path(__file__).resolve().parents[1]
PAPER_BC = ROOT / "examples" / "scenarios" / "paper-bc.toml"
OLD = {"a.txt": "old a\n", "b.txt": "old b\n", "c.txt": "old c\n"}
NEW = {"a.txt": "new a\n", "b.txt": "new b\n", "c.txt": "new c\n"}


def staging_left(*folders):
    return [p for f in folders if f.is_dir() for p in f.iterdir() if p.name.startswith(_io.TMP_PREFIX)]


def contents(out):
    return {p.name: p.read_text() for p in sorted(out.iterdir())}


def no_run(*a, **k):
    pytest.fail("the simulation ran although --out is bad")


# -- 1. an output folder on another file system ---------------------------------------------------
def fake_mount(monkeypatch, mount: Path):
    """Everything under ``mount`` is on another file system: renames and links across it fail."""
    mount = os.path.realpath(mount)

    def under(p):
        p = os.path.realpath(os.path.join(os.path.dirname(os.fspath(p)) or ".", ""))
        return p == mount or p.startswith(mount + os.sep)

    for fname in ("rename", "replace", "link"):
        real = getattr(os, fname)

        def fake(src, dst, *a, _real=real, **k):
            if under(src) != under(dst):
                raise OSError(errno.EXDEV, os.strerror(errno.EXDEV), os.fspath(src), None, os.fspath(dst))
            return _real(src, dst, *a, **k)

        monkeypatch.setattr(os, fname, fake)


def test_an_out_folder_that_is_a_mount_point_is_written(tmp_path, monkeypatch):
    out = tmp_path / "mnt"
    write_all(out, OLD)
    fake_mount(monkeypatch, out)
    write_all(out, NEW)
    assert contents(out) == NEW and not staging_left(tmp_path, out)


def test_a_mount_point_out_through_the_cli(tmp_path, monkeypatch, capsys):
    out = tmp_path / "mnt"
    out.mkdir()
    fake_mount(monkeypatch, out)
    assert main(["simulate", str(PAPER_BC), "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "report.html", "result.csv", "scenario.toml"]


def test_exdev_on_the_folder_rename_falls_back_to_moving_the_files(tmp_path, monkeypatch):
    out = tmp_path / "new"
    real = os.rename

    def rename(src, dst, *a, **k):
        if os.fspath(dst) == os.fspath(out):
            raise OSError(errno.EXDEV, os.strerror(errno.EXDEV))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "rename", rename)
    write_all(out, NEW)
    assert contents(out) == NEW and not staging_left(tmp_path, out)


# -- 2. stale staging folders: exact name, dead owner ---------------------------------------------
def dead_pid():
    pid = 4_000_000
    while _io._pid_alive(pid):
        pid -= 1
    return pid


def test_stale_cleanup_matches_the_name_exactly(tmp_path):
    dead = dead_pid()
    out = tmp_path / "sweep"
    key, short = _io._key(out), _io._short(out)
    new_dead = tmp_path / f"{_io.TMP_PREFIX}{short}~{key}~{dead}~0123abcd"
    new_live = tmp_path / f"{_io.TMP_PREFIX}{short}~{key}~{os.getppid()}~0123abcd"
    other_key = _io._key(tmp_path / "sweep-5000")
    new_other = tmp_path / f"{_io.TMP_PREFIX}{short}~{other_key}~{dead}~0123abcd"
    for p in (new_dead, new_live, new_other):
        p.mkdir()
        (p / "result.csv").write_text("half")
    write_all(out, {"x": "1"})
    assert not new_dead.exists()  # its own, of a dead process: removed
    assert new_live.exists() and new_other.exists()  # a live process's, and another --out's: left alone


def test_stale_staging_inside_an_existing_out_is_removed(tmp_path):
    out = tmp_path / "o"
    write_all(out, OLD)
    stale = out / f"{_io.TMP_PREFIX}{_io._short(out)}~{_io._key(out)}~{dead_pid()}~00ff00ff"
    stale.mkdir()
    write_all(out, NEW)
    assert not stale.exists() and contents(out) == NEW


# -- 3. the commit is all or nothing -------------------------------------------------------------
def replace_hook(monkeypatch, on_call: int, action):
    real, calls = os.replace, []

    def replace(src, dst, *a, **k):
        calls.append(dst)
        if len(calls) == on_call:
            action()
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", replace)
    return calls


def test_ctrl_c_between_renames_finishes_the_commit_then_stops(tmp_path, monkeypatch):
    out = tmp_path / "o"
    write_all(out, OLD)
    replace_hook(monkeypatch, 2, lambda: signal.raise_signal(signal.SIGINT))
    with pytest.raises(KeyboardInterrupt):
        write_all(out, NEW)
    assert contents(out) == NEW and not staging_left(tmp_path, out)
    assert _io.COMMITTED[-1] == out


def test_an_interruption_that_cannot_be_held_rolls_back(tmp_path, monkeypatch):
    out = tmp_path / "o"
    write_all(out, {"a.txt": "old a\n"})  # b.txt and c.txt are new files: removed again

    def boom():
        raise KeyboardInterrupt

    replace_hook(monkeypatch, 3, boom)
    with pytest.raises(KeyboardInterrupt):
        write_all(out, NEW)
    assert contents(out) == {"a.txt": "old a\n"} and not staging_left(tmp_path, out)


def test_a_failing_rename_rolls_back_and_says_so(tmp_path, monkeypatch):
    out = tmp_path / "o"
    write_all(out, OLD)

    def fail():
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    replace_hook(monkeypatch, 3, fail)
    with pytest.raises(_io.OutputError, match="put back"):
        write_all(out, NEW)
    assert contents(out) == OLD and not staging_left(tmp_path, out)


def test_a_new_out_appears_whole_by_one_rename(tmp_path, monkeypatch):
    out = tmp_path / "a" / "b" / "new"
    seen = []
    real = os.rename

    def rename(src, dst, *a, **k):
        seen.append(sorted(os.listdir(src)))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "rename", rename)
    monkeypatch.setattr(os, "replace", lambda *a, **k: pytest.fail("files moved one by one"))
    write_all(out, NEW)
    assert seen == [sorted(NEW)] and contents(out) == NEW
    assert sorted(p.name for p in (tmp_path / "a" / "b").iterdir()) == ["new"]


def test_a_failed_commit_leaves_no_new_parent_folders(tmp_path, monkeypatch):
    out = tmp_path / "a" / "b" / "new"

    def fail(*a, **k):
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    monkeypatch.setattr(os, "rename", fail)
    with pytest.raises(_io.OutputError):
        write_all(out, NEW)
    assert list(tmp_path.iterdir()) == []


# -- 4. long output folder names -----------------------------------------------------------------
@pytest.mark.parametrize("n", [230, 255])
def test_long_out_names_fit_the_staging_name(n, tmp_path):
    out = tmp_path / ("r" * n)
    write_all(out, OLD)
    write_all(out, NEW)
    assert contents(out) == NEW and not staging_left(tmp_path, out)


def test_a_name_too_long_for_the_file_system_is_bad_input(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(kneelab.engine, "simulate", no_run)
    assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path / ("r" * 256))]) == 2
    err = capsys.readouterr().err
    assert "256 bytes" in err and "shorter --out" in err and err.count("\n") == 1


# -- 5. "wrote" only after the commit -----------------------------------------------------------
def test_wrote_is_printed_only_after_a_successful_commit(tmp_path, monkeypatch, capsys):
    def fail(self):
        raise _io.OutputError("could not move 'result.csv': disk on fire")

    monkeypatch.setattr(Staged, "commit", fail)
    assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path / "o"), "--quiet"]) == 1
    cap = capsys.readouterr()
    assert "wrote" not in cap.out and "disk on fire" in cap.err
    monkeypatch.undo()
    assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"wrote {tmp_path / 'o'}/"


# -- 6. a bad --out is refused before the run ---------------------------------------------------
def bad_outs(tmp_path):
    (tmp_path / "file").write_text("x")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    return {
        "parent-is-a-file": (tmp_path / "file" / "o", "is a file, not a folder"),
        "grandparent-is-a-file": (tmp_path / "file" / "a" / "o", "is a file, not a folder"),
        "dangling-symlink": (tmp_path / "dangling", "dangling symbolic link"),
        "below-a-dangling-symlink": (tmp_path / "dangling" / "o", "dangling symbolic link"),
        "existing-file": (tmp_path / "file", "exists and is not a folder"),
    }


@pytest.mark.parametrize("case", ["parent-is-a-file", "grandparent-is-a-file", "dangling-symlink",
                                  "below-a-dangling-symlink", "existing-file"])
@pytest.mark.parametrize("command", ["simulate", "stability-map", "reproduce"])
def test_a_bad_out_is_refused_before_the_run(case, command, tmp_path, monkeypatch, capsys):
    out, message = bad_outs(tmp_path)[case]
    before = sorted(os.listdir(tmp_path))
    monkeypatch.setattr(kneelab.engine, "simulate", no_run)
    monkeypatch.setattr(kneelab.report, "compute", no_run)
    monkeypatch.setattr(kneelab.stability, "stability_map", no_run)
    argv = {"simulate": ["simulate", str(PAPER_BC)], "stability-map": ["stability-map", str(PAPER_BC)],
            "reproduce": ["reproduce"]}[command]
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and str(out) in err and "--out" in err and err.count("\n") == 1
    assert sorted(os.listdir(tmp_path)) == before


def test_an_unwritable_out_is_refused_before_the_run(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(kneelab.engine, "simulate", no_run)
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **k: False if str(p) == str(tmp_path) else real(p, mode, **k))
    assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "not writable" in err and str(tmp_path) in err and err.count("\n") == 1
    assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path)]) == 2
    assert "not writable" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_a_read_only_folder_is_refused_before_the_run(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(kneelab.engine, "simulate", no_run)
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o555)
    try:
        assert main(["simulate", str(PAPER_BC), "--out", str(ro / "o")]) == 2
        assert "not writable" in capsys.readouterr().err
    finally:
        ro.chmod(0o755)


# -- 7. exit codes -------------------------------------------------------------------------------
def test_help_documents_the_exit_codes(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "exit codes:" in out
    for code in ("0    success", "1    the run failed", "2    bad input", "130", "143", "129"):
        assert code in out


def test_a_too_long_scenario_path_is_bad_input_on_one_short_line(tmp_path, capsys):
    p = tmp_path / ("d" * 5000) / "s.toml"
    assert main(["simulate", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) < 300 and "\u2026" in err


# -- 8. SIGTERM and SIGHUP end the command like Ctrl-C -------------------------------------------
@pytest.mark.parametrize("sig,code,name", [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGHUP, 129, "SIGHUP")])
def test_sigterm_and_sighup_are_handled_like_ctrl_c(sig, code, name, tmp_path, monkeypatch, capsys):
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}

    def killed(*a, **k):
        if signal.getsignal(sig) in (signal.SIG_DFL, None):
            pytest.fail(f"no handler for {name}: it would kill the process")
        signal.raise_signal(sig)
        time.sleep(1)
        pytest.fail("the signal did not stop the run")

    monkeypatch.setattr(kneelab.engine, "simulate", killed)
    assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path / "o")]) == code
    assert capsys.readouterr().err == f"kneelab: stopped by {name}; nothing was written\n"
    assert list(tmp_path.iterdir()) == []
    assert {s: signal.getsignal(s) for s in before} == before  # handlers restored


def test_a_signal_during_the_commit_is_acted_on_after_it(tmp_path, monkeypatch, capsys):
    out = tmp_path / "o"
    real = os.rename

    def rename(src, dst, *a, **k):
        if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
            pytest.fail("no handler for SIGTERM: it would kill the process")
        signal.raise_signal(signal.SIGTERM)
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "rename", rename)
    assert main(["simulate", str(PAPER_BC), "--out", str(out), "--quiet"]) == 143
    cap = capsys.readouterr()
    assert cap.err == f"kneelab: stopped by SIGTERM after the outputs were written to {out}/\n"
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "report.html", "result.csv", "scenario.toml"]


def test_ctrl_c_during_an_import_inside_main(tmp_path, monkeypatch, capsys):
    class Interrupt:
        def find_spec(self, name, path=None, target=None):
            if name == "kneelab.config":
                raise KeyboardInterrupt

    monkeypatch.delitem(sys.modules, "kneelab.config")
    monkeypatch.setattr(sys, "meta_path", [Interrupt(), *sys.meta_path])
    assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path / "o")]) == 130
    assert capsys.readouterr().err == "kneelab: interrupted; nothing was written\n"


def test_sigterm_to_a_running_process(tmp_path):
    p = tmp_path / "long.toml"
    p.write_text("[controller]\ntype = 'backstepping'\n[simulation]\nduration = 100000.0\nlog_every = 10000\n")
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "kneelab.cli", "simulate", str(p), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tick = os.sysconf("SC_CLK_TCK")
    deadline = time.monotonic() + 60  # past the imports and into the run, however loaded the machine
    while time.monotonic() < deadline and proc.poll() is None:
        fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        if (int(fields[11]) + int(fields[12])) / tick > 2.0:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert strip_notice(err) == "kneelab: stopped by SIGTERM; nothing was written\n"  # compiling, on a cold cache
    assert not out.exists() and not staging_left(tmp_path)


# -- 9. long values in messages ------------------------------------------------------------------
def test_a_huge_value_in_an_error_is_shortened(tmp_path, capsys):
    assert main(["simulate", str(PAPER_BC), "--out", str(tmp_path / "o"), "--max-memory", "x" * 5000]) == 2
    err = capsys.readouterr().err
    assert err.startswith("kneelab: error: --max-memory 'xxxx") and err.endswith("write e.g. 4G, 512M or 1.5G\n")
    assert len(err) < 200 and "\u2026" in err and err.count("\n") == 1


def test_shorten_keeps_short_messages_and_the_ends_of_long_values():
    msg = "model.m1 = -5.28 must be positive"
    assert kneelab.cli._shorten(msg) == msg
    path = "/" + "p" * 4000 + "/scenario.toml"
    s = kneelab.cli._shorten(f"scenario file {path!r} does not exist; give the path of a .toml file")
    assert s.startswith("scenario file '/ppp") and "scenario.toml'" in s and s.endswith("of a .toml file")
    assert len(s) < 200
    spaced = kneelab.cli._shorten("value '" + "a b " * 2000 + "' is bad; fix it")
    assert len(spaced) < 200 and spaced.endswith("is bad; fix it")


# -- 10. a UTF-8 byte-order mark ------------------------------------------------------------------
def test_a_scenario_file_with_a_byte_order_mark(tmp_path, capsys):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + PAPER_BC.read_bytes())
    assert main(["simulate", str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 0, capsys.readouterr().err


def test_a_new_out_folder_respects_the_umask(tmp_path):
    import stat

    old = os.umask(0o022)
    try:
        write_all(tmp_path / "o", NEW)
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "o").stat().st_mode) == 0o755
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o644 for p in (tmp_path / "o").iterdir())

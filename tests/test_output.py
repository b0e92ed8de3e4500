"""Long runs' output: the compiled "%.17g" formatter gives numpy.savetxt's text exactly, result.csv
is streamed in chunks with the same bytes, result.npz holds the same bits, Result.from_dir reads
either, and a failed write leaves nothing half-written."""

import errno
import io
import json
import os
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import kneelab
from kneelab import ConfigError, Result, csvtext
from kneelab._io import OutputError, Staged
from kneelab.cli import main
from kneelab.engine.notice import strip_notice
from kneelab.result import stream_bytes

ROOT = Path(__file__).resolve().parents[1]
PAPER_ABC = ROOT / "examples" / "scenarios" / "paper-abc.toml"
WALK = ROOT / "examples" / "scenarios" / "walk-knee-free.toml"
ARRAYS = ("t", "q", "qd", "q_ref", "qd_ref", "tau", "disturbance", "controller_state", "measured")


def savetxt(a) -> bytes:
    """The text the writer always gave (numpy's savetxt, Python's "%" per number)."""
    buf = io.StringIO()
    np.savetxt(buf, a, delimiter=",", fmt="%.17g")
    return buf.getvalue().encode()


def same_bits(x, y) -> bool:
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return x.shape == y.shape and np.array_equal(x.view(np.uint64), y.view(np.uint64))


def scenario_file(tmp_path, src, duration, name="s.toml"):
    p = tmp_path / name
    p.write_text(kneelab.scenario_to_toml(kneelab.load_experiment(src).replace(duration=duration)))
    return p


# -- the formatter -------------------------------------------------------------------------------
def hard_numbers() -> np.ndarray:
    """Ties at the 18th digit (2^-25 = 2.98023223876953125e-08), powers of ten and their
    neighbours (where log10 is one off), both ends of the compiled range, subnormals, huge values,
    signed zeros, infinities, NaN (with its sign bit set too)."""
    xs = [0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 5e-324, 2.2250738585072014e-308, 1e-300, 1e300,
          1.7976931348623157e308, csvtext.LO, csvtext.HI, 0.1, 0.5, 1.0, 1e-5, 1e-4, 0.00012345, 123456.789,
          9007199254740993.0, 0.58430000000000004, 1.212]
    for k in range(-45, 25):
        p = 10.0 ** k
        xs += [p, np.nextafter(p, 0), np.nextafter(p, np.inf)]
    for k in range(-140, 60):
        xs += [2.0 ** k, 3 * 2.0 ** k, 2.0 ** k * (1 + 2 ** -52), 5 * 2.0 ** k]
    a = np.array(xs)
    return np.concatenate([a, -a])


def test_the_formatter_gives_savetxts_text_for_the_hard_numbers():
    a = hard_numbers()
    a = a[: len(a) // 4 * 4].reshape(-1, 4)
    assert bytes(csvtext.format_block(a)) == savetxt(a)
    # the tie rounds half to even, as "%.17g" does: ...5312, not ...5313
    assert bytes(csvtext.format_block(np.array([[2.0 ** -25]]))) == b"2.9802322387695312e-08\n"


@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, max_side=12),
                  elements=st.floats(allow_nan=True, allow_infinity=True, width=64)))
def test_the_formatter_gives_savetxts_text_for_any_float64(a):
    assert bytes(csvtext.format_block(a)) == savetxt(a)


@given(st.lists(st.integers(0, 2 ** 64 - 1), min_size=1, max_size=60))
def test_the_formatter_gives_savetxts_text_for_any_bit_pattern(words):
    a = np.array(words, dtype=np.uint64).view(np.float64).reshape(-1, 1)
    assert bytes(csvtext.format_block(a)) == savetxt(a)


def test_the_formatter_on_many_random_numbers_of_every_magnitude():
    rng = np.random.default_rng(7)
    a = rng.standard_normal((20000, 6)) * 10.0 ** rng.integers(-45, 25, (20000, 6))
    assert bytes(csvtext.format_block(a)) == savetxt(a)


def test_the_formatter_reuses_its_buffer_and_reads_back_the_same_bits():
    rng = np.random.default_rng(3)
    a = rng.standard_normal((50, 3))
    buf = np.empty(csvtext.buffer_size(50, 3), np.uint8)
    view = csvtext.format_block(a, buf)
    assert view.obj is buf  # no new buffer
    assert same_bits(np.loadtxt(io.BytesIO(bytes(view)), delimiter=","), a)


def test_the_formatter_refuses_to_guess_when_its_fallbacks_are_missing(monkeypatch):
    """A number outside the compiled range with no fallback text is an error, never a read past the
    texts or a hole in the file."""
    monkeypatch.setattr(csvtext, "_fallbacks", lambda a: (np.zeros(0, np.uint8), np.zeros(1, np.int64)))
    with pytest.raises(RuntimeError, match="fallback"):
        csvtext.format_block(np.array([[1.0, 1e-300]]))
    assert bytes(csvtext.format_block(np.array([[1.0, 0.5]]))) == b"1,0.5\n"


def test_the_formatter_uncompiled_is_the_same(tmp_path):
    """NUMBA_DISABLE_JIT=1 runs the formatter as Python: the same text, no overflow warnings."""
    code = ("import io, numpy as np; from kneelab.csvtext import format_block\n"
            "rng = np.random.default_rng(5)\n"
            "a = np.concatenate([rng.standard_normal((30, 4)) * 10.0 ** rng.integers(-45, 20, (30, 4)),"
            " np.array([[0.0, -0.0, np.nan, -np.inf], [2.0 ** -25, 5e-324, 1e300, 1e-5]])])\n"
            "b = io.StringIO(); np.savetxt(b, a, delimiter=',', fmt='%.17g')\n"
            "assert bytes(format_block(a)) == b.getvalue().encode(), 'differs'\n")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    p = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-c", code], env=env, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr


def test_pythons_formatter_gives_savetxts_text_for_the_hard_numbers():
    """The path of a short table on a new installation (no compiled formatter yet): Python's "%"."""
    a = hard_numbers()
    a = a[: len(a) // 4 * 4].reshape(-1, 4)
    assert bytes(csvtext.format_block(a, compiled=False)) == savetxt(a)
    assert bytes(csvtext.format_block(a, compiled=False)) == bytes(csvtext.format_block(a))
    assert bytes(csvtext.format_block(np.zeros((3, 0)), compiled=False)) == bytes(csvtext.format_block(np.zeros((3, 0))))


@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, max_side=12),
                  elements=st.floats(allow_nan=True, allow_infinity=True, width=64)),
       st.integers(1, 5))
def test_pythons_formatter_gives_savetxts_text_for_any_float64_in_any_slices(a, rows):
    assert csvtext._python_text(np.ascontiguousarray(a), rows) == savetxt(a)


def test_the_formatter_has_one_signature_whatever_it_is_given():
    """Numbers outside the compiled range (their fallback texts) and a read-only block take the same
    argument types: one compilation of the formatter, not one per kind of input."""
    ro = np.array([[1.0, 1e-300], [5e-324, 2.0]])
    ro.flags.writeable = False
    for a in (ro, np.array([[1.0, 0.5]]), np.asfortranarray(np.ones((3, 2))), np.ones((2, 2), np.float32)):
        assert bytes(csvtext.format_block(a)) == savetxt(a)
    assert len(csvtext._format.signatures) == 1
    assert csvtext._format.signatures[0] == csvtext._signature()


def test_a_small_table_compiles_the_formatter_only_if_numba_has_it(monkeypatch):
    monkeypatch.setattr(csvtext, "compiled_ready", lambda: False)
    assert not csvtext.use_compiled(csvtext.COMPILE_ABOVE - 1)
    assert csvtext.use_compiled(csvtext.COMPILE_ABOVE)  # a long table: the compilation pays
    monkeypatch.setattr(csvtext, "compiled_ready", lambda: True)
    assert csvtext.use_compiled(1)


def test_the_formatter_is_found_in_numbas_cache_without_compiling(tmp_path):
    """A new NUMBA_CACHE_DIR: not ready until it is compiled once; a later process finds it in the
    cache and loads it with no compilation (numba's "numba:compile" event never fires)."""
    code = ("import sys, numpy as np\n"
            "from numba.core import event\n"
            "from kneelab import csvtext\n"
            "seen = []\n"
            "class L(event.Listener):\n"
            "    def on_start(self, e): seen.append(e.data['dispatcher'].py_func.__name__)\n"
            "    def on_end(self, e): pass\n"
            "event.register('numba:compile', L())\n"
            "first = sys.argv[1] == 'first'\n"
            "assert csvtext.compiled_ready() is not first, 'ready before'\n"
            "assert seen == [], seen\n"
            "assert bytes(csvtext.format_block(np.array([[0.5, -2.0]]))) == b'0.5,-2\\n'\n"
            "assert seen[:1] == (['_format'] if first else []), seen  # (numba's own helpers inside it after)\n"
            "assert csvtext.compiled_ready()\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    env.pop("NUMBA_DISABLE_JIT", None)
    for which in ("first", "later"):
        p = subprocess.run([sys.executable, "-c", code, which], env=env, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, (which, p.stderr)


# -- result.csv: streamed, the same bytes ----------------------------------------------------------
@pytest.fixture(scope="module")
def runs():
    """Two short runs: ABC (controller states, a constant load) and the knee-only walk (a gait
    reference: the percent column; noisy sensors)."""
    return {"abc": kneelab.load_experiment(PAPER_ABC).replace(duration=1.0).run(),
            "walk": kneelab.load_experiment(WALK).replace(duration=1.3).run()}


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("which", ["abc", "walk"])
@pytest.mark.parametrize("rows", [1, 7, 1000, 8192])
def test_write_csv_in_chunks_gives_savetxts_bytes(runs, which, rows, compiled, monkeypatch):
    """Either formatter (the compiled one, or Python's "%" that a short table on a new installation
    gets): the same bytes."""
    monkeypatch.setattr(csvtext, "use_compiled", lambda numbers: compiled)
    if not compiled:
        monkeypatch.setattr(csvtext, "_format", None)  # never called
    r = runs[which]
    ref = io.StringIO()
    np.savetxt(ref, r.table(), delimiter=",", header=",".join(r.columns()), comments="", fmt="%.17g")
    buf = io.BytesIO()
    r.write_csv(buf, chunk_rows=rows)
    assert buf.getvalue() == ref.getvalue().encode()
    assert r.to_csv() == ref.getvalue()
    assert ("percent" in r.columns()) == (which == "walk")


def test_an_empty_and_a_diverged_result_write_and_read_back(tmp_path):
    """No rows (the header alone), and a run that diverged (success False, its failure time)."""
    p = tmp_path / "nan.toml"
    p.write_text("[controller]\ntype = 'backstepping'\n[[disturbance]]\ntype = 'step'\nvalue = 1e308\ntime = 0.5\n"
                 "[simulation]\nduration = 1.0\ntorque_limit = 1e300\n")
    for fmt in ("csv", "npz"):
        assert main(["simulate", str(p), "--out", str(tmp_path / fmt), "--quiet", "--format", fmt]) == 1
        r = Result.from_dir(tmp_path / fmt)
        assert r.success is False and r.failure_time == pytest.approx(0.5, abs=0.01) and "diverged" in r.message
    a, b = Result.from_dir(tmp_path / "csv"), Result.from_dir(tmp_path / "npz")
    assert all(same_bits(getattr(a, k), getattr(b, k)) for k in ARRAYS)
    assert same_bits(a.failure_state, b.failure_state)
    r = kneelab.load_experiment(PAPER_ABC).replace(duration=1.0).run()
    empty = Result(*(np.zeros((0,) + getattr(r, k).shape[1:]) for k in ARRAYS), success=True, message="",
                   engine="compiled", state_names=r.state_names)
    assert empty.to_csv() == ",".join(empty.columns()) + "\n"


# -- the command: --format, from_dir, the same bits --------------------------------------------------
@pytest.mark.parametrize("src", [PAPER_ABC, WALK], ids=["abc", "walk"])
def test_simulate_csv_and_npz_read_back_bit_for_bit(src, tmp_path, capsys):
    sc = scenario_file(tmp_path, src, 1.5)
    mine = kneelab.load_experiment(sc).run()
    for fmt in ("csv", "npz"):
        assert main(["simulate", str(sc), "--out", str(tmp_path / fmt), "--quiet", "--format", fmt]) == 0
        assert sorted(p.name for p in (tmp_path / fmt).iterdir()) == ["metrics.json", "report.html", f"result.{fmt}", "scenario.toml"]
    got = {fmt: Result.from_dir(tmp_path / fmt) for fmt in ("csv", "npz")}
    for fmt, r in got.items():
        for k in ARRAYS:
            assert same_bits(getattr(r, k), getattr(mine, k)), (fmt, k)
        assert r.state_names == mine.state_names and r.success is True and r.message == mine.message
        assert r.engine == "compiled" and r.scenario is None
        assert same_bits(r.rms_error, mine.rms_error) and r.rms_knee_error == mine.rms_knee_error
        assert r.stats["samples"] == mine.stats["samples"]
        assert (r.percent is None) == (mine.percent is None)
        if mine.percent is not None:
            assert same_bits(r.percent, mine.percent)
        assert r.to_csv() == (tmp_path / "csv" / "result.csv").read_text()  # round trip: the same text
    # the file itself is numpy's: plain np.load, no pickles
    with np.load(tmp_path / "npz" / "result.npz", allow_pickle=False) as z:
        assert same_bits(z["q"], mine.q) and list(z["state_names"]) == list(mine.state_names)


def test_a_bad_format_is_refused_on_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["simulate", str(PAPER_ABC), "--out", str(tmp_path / "o"), "--format", "parquet"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--format" in err and "'parquet'" in err and "csv" in err and "npz" in err
    assert not (tmp_path / "o").exists()


def test_the_other_formats_stale_file_is_removed(tmp_path, capsys):
    sc = scenario_file(tmp_path, PAPER_ABC, 0.5)
    out = tmp_path / "o"
    assert main(["simulate", str(sc), "--out", str(out), "--quiet"]) == 0
    assert main(["simulate", str(sc), "--out", str(out), "--quiet", "--format", "npz"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "report.html", "result.npz", "scenario.toml"]
    assert Result.from_dir(out).t[-1] == 0.5
    assert main(["simulate", str(sc), "--out", str(out), "--quiet", "--format", "csv"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "report.html", "result.csv", "scenario.toml"]


def test_from_dir_refuses_what_it_cannot_read(tmp_path, capsys):
    sc = scenario_file(tmp_path, PAPER_ABC, 0.2)
    out = tmp_path / "o"
    assert main(["simulate", str(sc), "--out", str(out), "--quiet", "--format", "npz"]) == 0

    def refused(path, *words, **kw):
        with pytest.raises(ConfigError) as e:
            Result.from_dir(path, **kw)
        msg = str(e.value)
        assert "\n" not in msg and all(w in msg for w in words), msg

    refused(tmp_path / "nowhere", "not a folder")
    (tmp_path / "empty").mkdir()
    refused(tmp_path / "empty", "neither result.csv nor result.npz")
    refused(out, "no result.csv", "--format csv", format="csv")
    refused(out, "'json'", "csv or npz", format="json")
    # both: refused unless told which (kneelab simulate never leaves both)
    (out / "result.csv").write_text(Result.from_dir(out).to_csv())
    refused(out, "both result.csv and result.npz", "format='csv'")
    assert same_bits(Result.from_dir(out, format="csv").q, Result.from_dir(out, format="npz").q)
    (out / "result.csv").unlink()
    # a pickled object array is not read (allow_pickle=False)
    good = (out / "result.npz").read_bytes()
    with np.load(out / "result.npz") as z:
        arrays = dict(z)
    arrays["state_names"] = np.array(["Fhat1", None], dtype=object)
    with open(out / "result.npz", "wb") as fh:
        np.savez(fh, **arrays)
    refused(out, "not a kneelab result.npz", "pickle")
    arrays["state_names"] = np.array(["Fhat1", "Fhat2"])
    arrays["q"] = arrays["q"][:-1]
    with open(out / "result.npz", "wb") as fh:
        np.savez(fh, **arrays)
    refused(out, "not a kneelab result.npz", "q has shape")
    (out / "result.npz").write_bytes(good[:1000])
    refused(out, "not a kneelab result.npz")
    (out / "result.npz").write_bytes(good)
    (out / "metrics.json").unlink()
    refused(out, "no metrics.json")
    (out / "metrics.json").write_text("[1, 2]")
    refused(out, "not kneelab's metrics.json")
    (out / "metrics.json").write_text(json.dumps({"success": True, "message": "m", "rms_error": ["x", 1]}))
    refused(out, "not kneelab's metrics.json")
    # a csv with a header that is not kneelab's, and rows of the wrong width
    (out / "result.npz").unlink()
    (out / "metrics.json").write_text(json.dumps({"success": True, "message": "m"}))
    (out / "result.csv").write_text("a,b\n1,2\n")
    refused(out, "not a kneelab result.csv", "header")
    r = kneelab.load_experiment(sc).run()
    (out / "result.csv").write_text(",".join(r.columns()) + "\n1,2,3\n")
    refused(out, "not a kneelab result.csv")


# -- all or nothing ------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["csv", "npz"])
def test_a_write_failing_midway_leaves_the_old_outputs_whole(fmt, tmp_path, monkeypatch, capsys):
    """The disk fills after the first chunk: exit 1 naming the file, the old folder untouched (the
    old result file of the other format too), no staging folder left."""
    sc = scenario_file(tmp_path, PAPER_ABC, 0.5)
    out = tmp_path / "o"
    assert main(["simulate", str(sc), "--out", str(out), "--quiet", "--format", "npz" if fmt == "csv" else "csv"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real_open = open
    written = []

    class Full:
        def __init__(self, fh):
            self.fh = fh

        def write(self, data):
            if written:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            written.append(len(data))
            return self.fh.write(data)

        def __getattr__(self, name):
            return getattr(self.fh, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return self.fh.__exit__(*exc)

    def fake_open(path, mode="r", *a, **k):
        fh = real_open(path, mode, *a, **k)
        return Full(fh) if str(path).endswith(f"result.{fmt}") and "w" in mode else fh

    import builtins

    monkeypatch.setattr(builtins, "open", fake_open)
    assert main(["simulate", str(sc), "--out", str(out), "--quiet", "--format", fmt]) == 1
    monkeypatch.undo()
    err = capsys.readouterr().err
    assert f"result.{fmt}" in err and "No space left" in err and strip_notice(err).count("\n") == 1
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".kneelab-tmp-")]


def test_a_file_size_limit_fails_the_npz_cleanly(tmp_path):
    out = tmp_path / "o"
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, (100 * 1024, 100 * 1024)); "
            "from kneelab.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.run([sys.executable, "-c", code, "simulate", str(PAPER_ABC), "--out", str(out), "--format",
                           "npz", "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    assert "result.npz" in proc.stderr and "File too large" in proc.stderr and strip_notice(proc.stderr).count("\n") == 1
    assert not out.exists() and not [q for q in tmp_path.iterdir() if q.name.startswith(".kneelab-tmp-")]


def test_a_removal_is_rolled_back_with_the_rest(tmp_path, monkeypatch):
    """Staged.remove: the old files leave only with a complete commit; a failure after a removal
    (here: of the second file to remove) puts back the removed file and the replaced one."""
    out = tmp_path / "o"
    out.mkdir()
    old = {"result.csv": "old csv\n", "metrics.json": "old metrics\n", "stale.txt": "old stale\n"}
    for name, text in old.items():
        (out / name).write_text(text)
    real = os.replace

    def failing(src, dst, *a, **k):
        if Path(src) == out / "stale.txt":
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(OutputError, match="put back"), Staged(out) as stg:
        stg.write("result.npz", b"new npz")
        stg.write("metrics.json", "new metrics\n")
        stg.remove("result.csv")
        stg.remove("stale.txt")
        stg.commit()
    monkeypatch.undo()
    assert {p.name: p.read_text() for p in out.iterdir()} == old
    with Staged(out) as stg:
        stg.write("result.npz", lambda fh: fh.write(b"streamed"))
        stg.remove("result.csv")
        stg.remove("absent.txt")  # nothing to remove: nothing happens
        stg.commit()
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "result.npz", "stale.txt"]
    assert (out / "result.npz").read_bytes() == b"streamed"


# -- bounded memory ------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["csv", "npz", "csv by Python"])
def test_writing_takes_bounded_memory(fmt, tmp_path, monkeypatch):
    """The writer's own peak (traced beyond the result's arrays) is within stream_bytes, a small
    fraction of what the whole table and text would take for a 60 s run; with either CSV formatter."""
    if fmt == "csv by Python":
        fmt = "csv"
        monkeypatch.setattr(csvtext, "use_compiled", lambda numbers: False)
    r = kneelab.load_experiment(PAPER_ABC).replace(duration=60.0).run()
    r.t  # the arrays, made before tracing
    width = len(r.columns())
    with open(tmp_path / "warm", "wb") as fh:  # compiled before tracing
        r.writer(fmt)(fh)
    tracemalloc.start()
    try:
        with open(tmp_path / f"result.{fmt}", "wb") as fh:
            r.writer(fmt)(fh)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    whole = len(r.t) * width * (8 + 20)  # the table and its text, had they been made at once
    assert peak <= stream_bytes(width)
    if fmt == "csv":
        assert peak < whole / 3
    assert (tmp_path / f"result.{fmt}").stat().st_size > 0


def test_the_memory_estimate_counts_the_logs_and_the_writer():
    from kneelab.cli import estimate_bytes

    sc = kneelab.load_scenario(PAPER_ABC).replace(duration=1000.0)
    assert sc.memory_bytes() < estimate_bytes(sc) <= sc.memory_bytes() + stream_bytes(len(sc.controller.state_names) + 18) + 2**20


# -- the benchmark's check -----------------------------------------------------------------------
def test_bench_output_check_csv_and_npz_agree(capsys):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_output
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    assert bench_output.main(["--check", "--duration", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "the same bits" in out and "MISMATCH" not in out

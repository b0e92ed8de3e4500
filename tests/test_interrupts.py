"""Interrupts and memory (issue 17): local batches run in chunks, bit for bit the unchunked batch,
so that Ctrl-C during compare, tune, stability-map and animate ends the command with 130 within
about a second, no traceback and the old outputs whole."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kneelab
from kneelab import backends
from kneelab.backends import Backend, Job, run_batch
from kneelab.engine import simulate_batch

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("success", "failure_time", "rms_error", "max_abs_error", "rms_torque", "rms_torque_rate",
          "saturated_fraction", "seeds", "rms_knee_error")


def noisy(duration=0.3):
    sc = kneelab.load_scenario(ROOT / "examples" / "scenarios" / "walk-knee-free.toml")
    assert sc.sensors.random
    return sc.replace(duration=duration)


def same_bits(a, b):
    for f in FIELDS:
        x, y = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), f
    for d in ("params", "plant"):
        da, db = getattr(a, d), getattr(b, d)
        assert sorted(da) == sorted(db)
        for k in da:
            assert np.asarray(da[k]).tobytes() == np.asarray(db[k]).tobytes(), (d, k)


def chunk_sizes(monkeypatch):
    """Record the number of runs of every simulate_batch call."""
    sizes = []
    real = backends._run

    def spy(job):
        out = real(job)
        sizes.append(len(out))
        return out

    monkeypatch.setattr(backends, "_run", spy)
    return sizes


def test_a_chunked_batch_is_the_whole_batch_bit_for_bit(monkeypatch):
    """Noisy sensors without given seeds (run i keeps the whole batch's child seed i), a varied
    gain, a varied plant, some runs diverging: chunks of one run per thread give the same bits."""
    sc = noisy(duration=1.0)
    n = 9
    gamma = np.outer(np.logspace(0, 8, n), [1.0, 1.0])  # the largest ones diverge
    plant = {"m2": np.linspace(2.0, 2.6, n)}
    whole = simulate_batch(sc, params={"gamma": gamma}, plant=plant)
    assert not whole.success.all() and whole.success.any()
    sizes = chunk_sizes(monkeypatch)
    monkeypatch.setattr(backends, "_threads", lambda: 2)
    got = run_batch(sc, params={"gamma": gamma}, plant=plant, chunk_seconds=0.0)
    assert sizes == [2, 2, 2, 2, 1]
    same_bits(whole, got)


_WHOLE = {}


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 11), threads=st.integers(1, 4), noisy_seeds=st.booleans())
def test_any_cut_of_a_batch_gives_its_bits(n, threads, noisy_seeds):
    """Whatever the number of threads (the chunk size) and runs: the whole batch's bits, the
    seeds given or derived from the scenario's."""
    sc = noisy(duration=0.2)
    seeds = np.arange(7, 7 + n) * 1_000_003 if noisy_seeds else None
    key = (n, noisy_seeds)
    if key not in _WHOLE:
        _WHOLE[key] = simulate_batch(sc, plant={"m2": np.linspace(2.0, 2.5, n)}, seeds=seeds)
    with pytest.MonkeyPatch.context() as mp:
        sizes = chunk_sizes(mp)
        mp.setattr(backends, "_threads", lambda: threads)
        got = run_batch(sc, plant={"m2": np.linspace(2.0, 2.5, n)}, seeds=seeds, chunk_seconds=0.0)
    assert sum(sizes) == n and all(k == threads for k in sizes[:-1]) and (n <= threads or len(sizes) > 1)
    same_bits(_WHOLE[key], got)


def test_the_backend_runs_a_job_in_chunks_with_its_seeds(monkeypatch):
    sc = noisy()
    seeds = np.arange(100, 107)
    job = Job(sc, plant={"I2": np.linspace(0.08, 0.1, 7)}, seeds=seeds)
    whole = simulate_batch(sc, plant=job.plant, seeds=seeds)
    sizes = chunk_sizes(monkeypatch)
    monkeypatch.setattr(backends, "_threads", lambda: 3)
    monkeypatch.setattr(backends, "CHUNK_SECONDS", 0.0)
    done = []
    with Backend("local") as be:
        (got,) = be.run([job], progress=done.append)
    assert sizes == [3, 3, 1] and done == [3, 3, 1]
    same_bits(whole, got)


def test_chunks_grow_to_the_target_time_and_stay_bounded_by_a_full_length_run():
    from types import SimpleNamespace as NS

    sc = noisy(duration=1.0)  # 1000 steps
    full = NS(success=np.array([True, True]), failure_time=np.array([np.nan, np.nan]))
    # two full runs on 2 threads in 1 ms: 1 us per step and thread, 1 ms per run
    assert backends._next_size(sc, full, 1e-3, 2, 2, 0.25) == 16  # at most 8 times the chunk
    assert backends._next_size(sc, full, 1e-3, 2, 200, 0.25) == 500  # 250 rounds of 2 in 0.25 s
    assert backends._next_size(sc, full, 10.0, 2, 200, 0.25) == 2  # a slow run: one round
    assert backends._next_size(sc, full, 1e-9, 2, 4000, 0.25) == backends.MAX_CHUNK_RUNS
    # two runs that diverged at their first step in 2 us: the next runs are counted at full length
    early = NS(success=np.array([False, False]), failure_time=np.array([0.001, 0.001]))
    assert backends._next_size(sc, early, 2e-6, 2, 200, 0.25) == 250  # 2 us per step: 125 rounds


def test_bad_values_in_a_later_chunk_are_named_by_their_index_in_the_batch(monkeypatch):
    sc = noisy()
    m2 = np.linspace(2.0, 2.6, 7)
    m2[5] = -1.0
    with pytest.raises(kneelab.ConfigError) as whole:
        simulate_batch(sc, plant={"m2": m2})
    monkeypatch.setattr(backends, "_threads", lambda: 2)
    with pytest.raises(kneelab.ConfigError) as chunked:
        run_batch(sc, plant={"m2": m2}, chunk_seconds=0.0)
    assert str(chunked.value) == str(whole.value) and "[5]" in str(whole.value)


def test_a_keyboard_interrupt_between_chunks_stops_the_batch(monkeypatch):
    sc = noisy()
    sizes = chunk_sizes(monkeypatch)
    monkeypatch.setattr(backends, "_threads", lambda: 2)

    def interrupt(k):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_batch(sc, seeds=np.arange(20), progress=interrupt, chunk_seconds=0.0)
    assert sizes == [2]


# -- animate: result.csv read block by block ---------------------------------------------------------

def write_run(folder, rows, dt=1e-3, header="t,q1,q2,qd1,qd2,q1_ref,q2_ref,tau1,tau2"):
    """A result folder: ``rows`` rows of a smooth motion, and the scenario.toml animate reads."""
    folder.mkdir(parents=True, exist_ok=True)
    cols = header.split(",")
    t = np.arange(rows) * dt
    data = np.empty((rows, len(cols)))
    for i, c in enumerate(cols):
        data[:, i] = t if c == "t" else np.sin(t * (i + 1) * 0.7) * 0.5
    with open(folder / "result.csv", "w") as fh:
        fh.write(header + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.17g")
    (folder / "scenario.toml").write_text("name = 'synthetic'\n[model]\nL1 = 0.302\nL2 = 0.332\ngravity = 'up'\n")
    return data, cols


def frames_of_the_whole_file(data, cols, max_frames=300):
    """What animate drew before it streamed: the whole table read, the first row at or after each frame time."""
    from kneelab.report.animate import NEED, _frame_times

    t = data[:, 0]
    ft, speed = _frame_times(t[0], t[-1], max_frames)
    idx = np.searchsorted(t, ft).clip(0, len(t) - 1)
    return ft, {c: data[idx, cols.index(c)] for c in NEED}, speed


@pytest.mark.parametrize("rows,block", [(20_000, 1500), (20_000, 1 << 22), (7, 10), (12_345, 333)])
def test_animate_draws_the_rows_the_whole_file_gives(tmp_path, monkeypatch, rows, block):
    from kneelab.report import animate

    data, cols = write_run(tmp_path / "run", rows)
    monkeypatch.setattr(animate, "BLOCK_BYTES", block)
    ft, col, speed = animate.read_frames(tmp_path / "run" / "result.csv")
    ft0, col0, speed0 = frames_of_the_whole_file(data, cols)
    assert ft.tobytes() == ft0.tobytes() and speed == speed0
    for c in col0:
        assert col[c].tobytes() == col0[c].tobytes(), c


def test_animate_reads_a_long_run_in_bounded_memory(tmp_path):
    import tracemalloc

    from kneelab.report import animate

    write_run(tmp_path / "run", 300_000)  # about 36 MB of text
    size = (tmp_path / "run" / "result.csv").stat().st_size
    tracemalloc.start()
    try:
        animate.read_frames(tmp_path / "run" / "result.csv")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert size > 30e6 and peak < 8 * animate.BLOCK_BYTES < size  # a few blocks, not the file


@pytest.mark.parametrize("text,says", [
    ("", "it is empty"),
    ("t,q1,q2,qd1,qd2,q1_ref,q2_ref\n", "a header and no rows"),
    ("t,q1,q2,qd1,qd2,q1_ref,q2_ref\n\n\n", "a header and no rows"),
    ("t,q1,q2,qd1,qd2,q1_ref,q2_ref\n0,0,0,0,0,0,0\n", "two rows"),
    ("t,q1,q2,qd1,qd2\n0,0,0,0,0\n1,0,0,0,0\n", "no q1_ref, q2_ref"),
    ("t,q1,q2,qd1,qd2,q1_ref,q2_ref\n0,0,0,0,0,0,0\n1,0,0,0,0,0\n", "last row has 6 values"),
    ("t,q1,q2,qd1,qd2,q1_ref,q2_ref\n0,0,0,0,0,0,0\n0.5,x,0,0,0,0,0\n1,0,0,0,0,0,0\n", "not all 7 numbers"),
    ("t,q1,q2,qd1,qd2,q1_ref,q2_ref\n0,0,0,0,0,0,0\n2,0,0,0,0,0,0\n1,0,0,0,0,0,0\n3,0,0,0,0,0,0\n", "goes backwards"),
])
def test_animate_of_a_bad_result_csv_is_one_line_and_no_numpy_warning(tmp_path, capsys, text, says):
    import warnings

    from kneelab.cli import main

    write_run(tmp_path / "run", 3)
    (tmp_path / "run" / "result.csv").write_text(text)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = main(["animate", str(tmp_path / "run"), "--out", str(tmp_path / "leg.gif")])
    err = capsys.readouterr().err
    assert code == 2 and not caught
    assert err.count("\n") == 1 and err.startswith("kneelab: error: ") and says in err, err
    assert not (tmp_path / "leg.gif").exists()


# -- Ctrl-C to a running command -------------------------------------------------------------------
#: the most seconds from SIGINT to the exit: the target is 2 s; the slack is for this loaded
#: machine (2 cores shared by several test runs), where a chunk of runs and the interpreter's exit
#: take several times longer than alone. Before chunking, compare took 94 s to exit.
EXIT_WITHIN_S = 4.0
STAGING = ".kneelab-tmp-"


def kneelab_cli(*args, times=2, timeout=600):
    """Run the command to its end, ``times`` times: the first compiles and caches its engines, the
    second measures what its start-up takes. Returns (returncode, stderr, CPU seconds of the last)."""
    import resource

    for _ in range(times):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        r = subprocess.run([sys.executable, "-m", "kneelab", *map(str, args)], capture_output=True, text=True, timeout=timeout)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if r.returncode:
            break
    return r.returncode, r.stderr, (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)


def cpu_seconds(pid) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def interrupt(args, ready, limit_s=300):
    """Start ``kneelab ARGS``, send SIGINT once ``ready(pid)`` says it is at its work, and return
    (returncode, stderr, seconds from the signal to the exit)."""
    proc = subprocess.Popen([sys.executable, "-m", "kneelab", *map(str, args)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + limit_s
        while not ready(proc.pid):
            assert proc.poll() is None, f"the command ended before it was interrupted: {proc.stderr.read()}"
            assert time.monotonic() < deadline, "the command never got to its work"
            time.sleep(0.05)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=120)[1]
        return proc.returncode, err, time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def busy_for(cpu_s):
    """ready() once the process has used ``cpu_s`` CPU seconds: past a warmed-up run's imports and loading."""
    return lambda pid: cpu_seconds(pid) > cpu_s


def files_of(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def no_staging(*folders):
    return [p for f in folders if f.is_dir() for p in f.iterdir() if p.name.startswith(STAGING)]


def long_walk(tmp_path, duration):
    text = (ROOT / "examples" / "scenarios" / "walk-knee-free.toml").read_text()
    p = tmp_path / "walk.toml"
    p.write_text(text.replace("duration = 9.0", f"duration = {duration}"))
    return p


@pytest.mark.slow
def test_ctrl_c_during_compare_exits_130_at_once_with_the_old_outputs_whole(tmp_path):
    long_walk(tmp_path, 30.0)
    suite = tmp_path / "suite.toml"
    text = "[suite]\nname = 'long'\nscenarios = ['walk.toml']\nseeds = {}\n[[controller]]\ntype = 'backstepping'\n"
    suite.write_text(text.format(2))
    out = tmp_path / "out"
    code, err, warm_cpu = kneelab_cli("compare", suite, "--out", out, "--quiet")  # compiles, and the old outputs
    assert code == 0, err
    old = files_of(out)
    suite.write_text(text.format(2000))  # about 2000 x 13 ms on two cores here
    code, err, took = interrupt(["compare", suite, "--out", out, "--quiet"], busy_for(warm_cpu + 3.0))
    assert code == 130 and err == "kneelab: interrupted; nothing was written\n", err
    assert took < EXIT_WITHIN_S, f"exit {took:.1f} s after the signal"
    assert files_of(out) == old and not no_staging(out, tmp_path)


@pytest.mark.slow
def test_ctrl_c_during_stability_map_exits_130_at_once_with_the_old_outputs_whole(tmp_path):
    sc = tmp_path / "abc.toml"
    text = (ROOT / "examples" / "scenarios" / "paper-abc.toml").read_text()
    sc.write_text(text.replace("duration = 10.0", "duration = 1.0"))
    out = tmp_path / "out"
    rates = "200,500,1000,2000"
    code, err, warm_cpu = kneelab_cli("stability-map", sc, "--rates", rates, "--out", out)
    assert code == 0, err
    old = files_of(out)
    sc.write_text(text.replace("duration = 10.0", "duration = 2000.0"))  # a stable run: about 1 s here
    # past the first chunk (two stable runs of a few CPU seconds), into the first rate's grid
    code, err, took = interrupt(["stability-map", sc, "--rates", rates, "--out", out], busy_for(warm_cpu + 6.0))
    assert code == 130 and err == "kneelab: interrupted; nothing was written\n", err
    assert took < EXIT_WITHIN_S, f"exit {took:.1f} s after the signal"
    assert files_of(out) == old and not no_staging(out, tmp_path)


def evaluations_in(log: Path) -> int:
    import sqlite3

    if not log.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{log}?mode=ro", uri=True, timeout=0.1) as db:
            return db.execute("SELECT COUNT(*) FROM evals").fetchone()[0]
    except sqlite3.Error:
        return 0


@pytest.mark.slow
def test_ctrl_c_during_tune_exits_130_at_once_keeping_the_finished_generations(tmp_path):
    long_walk(tmp_path, 30.0)
    f = tmp_path / "tune.toml"
    text = (ROOT / "examples" / "tuning" / "walk-knee-abc.toml").read_text()
    text = text.replace('scenarios = ["walk-knee-slow.toml", "../scenarios/walk-knee-free.toml"]', 'scenarios = ["walk.toml"]')
    f.write_text(text.replace('holdout = ["walk-knee-fast.toml"]\n', ""))
    code, err, _cpu = kneelab_cli("tune", f, "--optimizer", "gwo", "--budget", "20", "--seeds", "1", "--out",
                                  tmp_path / "warm", "--quiet", times=1)
    assert code == 0, err
    out = tmp_path / "out"
    seeds = 10  # a generation: 10 seeds x 20 candidates x 3 plants = 600 runs of 30 s, about 8 s here
    args = ["tune", f, "--optimizer", "gwo", "--budget", "3000", "--seeds", seeds, "--out", out, "--quiet"]
    log = out / "tuning.sqlite"
    code, err, took = interrupt(args, lambda pid: evaluations_in(log) > 0)  # in its second generation
    assert code == 130 and "--resume" in err and "Traceback" not in err and err.count("\n") == 1, err
    assert took < EXIT_WITHIN_S, f"exit {took:.1f} s after the signal"
    assert evaluations_in(log) % (20 * seeds) == 0 and not no_staging(out, tmp_path)  # whole generations only


@pytest.mark.slow
def test_ctrl_c_during_animate_exits_130_at_once_with_the_old_gif_whole(tmp_path):
    write_run(tmp_path / "short", 100)
    gif = tmp_path / "leg.gif"
    code, err, _cpu = kneelab_cli("animate", tmp_path / "short", "--out", gif, times=1)
    assert code == 0, err
    old = gif.read_bytes()
    write_run(tmp_path / "long", 200_000)  # 300 frames: about 20 s to draw here

    def drawing(pid):
        return bool(no_staging(tmp_path)) and cpu_seconds(pid) > 0  # its temporary GIF is open: it is drawing

    code, err, took = interrupt(["animate", tmp_path / "long", "--out", gif], drawing)
    assert code == 130 and err == "kneelab: interrupted; nothing was written\n", err
    assert took < EXIT_WITHIN_S, f"exit {took:.1f} s after the signal"
    assert gif.read_bytes() == old and not no_staging(tmp_path)


# -- compare's figures: decimated runs ---------------------------------------------------------------

def test_a_figure_run_is_the_run_decimated_to_a_few_thousand_rows():
    from kneelab.compare import FIGURE_ROWS, figure_scenario
    from kneelab.engine import simulate

    sc = noisy(duration=12.0)  # 12000 steps
    fig = figure_scenario(sc)
    assert fig.log_every == 3 and fig.n_log_rows == 4001 <= FIGURE_ROWS
    full, dec = simulate(sc), simulate(fig)
    for name in ("t", "q", "qd", "q_ref", "tau"):
        assert getattr(dec, name).tobytes() == getattr(full, name)[::3].tobytes(), name
    assert dec.rms_error.tobytes() == full.rms_error.tobytes()  # over every sample, whatever is logged
    short = noisy(duration=1.0)
    assert figure_scenario(short) is short  # a short run as it is


def test_compare_draws_its_figures_from_decimated_runs(tmp_path, monkeypatch):
    from kneelab import engine
    from kneelab.cli import main
    from kneelab.compare import FIGURE_ROWS

    long_walk(tmp_path, 60.0)  # 60000 rows at log_every = 1: 10 MB of logs per run
    suite = tmp_path / "suite.toml"
    suite.write_text("[suite]\nscenarios = ['walk.toml']\nseeds = 1\n[[controller]]\ntype = 'backstepping'\n")
    rows = []
    real = engine.simulate

    def spy(sc, **kw):
        rows.append(sc.n_log_rows)
        return real(sc, **kw)

    monkeypatch.setattr(engine, "simulate", spy)
    assert main(["compare", str(suite), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert rows and max(rows) <= FIGURE_ROWS
    assert (tmp_path / "o" / "tracking_walk.png").stat().st_size > 10_000


# -- kneelab run: --max-memory and no per-tick Python objects ----------------------------------------
WALK = ROOT / "examples" / "scenarios" / "walk-knee-free.toml"


def test_run_refuses_up_front_a_run_over_max_memory(tmp_path, capsys, monkeypatch):
    from kneelab.cli import main
    from kneelab.runtime import sil

    def no_run(*a, **k):
        pytest.fail("the run started although it cannot fit")

    monkeypatch.setattr(sil, "simulate_sil", no_run)
    out = tmp_path / "o"
    assert main(["run", str(WALK), "--duration", "19999", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "9999501 ticks" in err and "--max-memory 4.00 GiB" in err, err
    fits = float(err.split("--duration ")[1].split()[0])
    assert not out.exists()
    exp = kneelab.load_experiment(WALK)
    assert sil.memory_estimate(exp.replace(duration=fits)) <= 4 * 2**30 < sil.memory_estimate(exp.replace(duration=fits * 1.1))
    assert main(["run", str(WALK), "--duration", "100", "--max-memory", "64M", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    fits = float(err.split("--duration ")[1].split()[0])
    assert "--max-memory 0.06 GiB" in err and sil.memory_estimate(exp.replace(duration=fits)) <= 64 * 2**20
    assert main(["run", str(WALK), "--max-memory", "2M", "--out", str(out), "--quiet"]) == 2
    assert "; raise --max-memory (a run needs at least 4 MiB besides its rows)\n" in capsys.readouterr().err
    assert main(["run", str(WALK), "--max-memory", "lots", "--out", str(out), "--quiet"]) == 2
    assert "--max-memory 'lots' is not a size" in capsys.readouterr().err


def test_run_within_max_memory_runs(tmp_path, capsys):
    from kneelab.cli import main

    assert main(["run", str(WALK), "--duration", "2", "--max-memory", "64M", "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert len((tmp_path / "o" / "result.csv").read_text().splitlines()) == 1 + 1001


def test_the_estimate_bounds_the_measured_peak_of_kneelab_run(tmp_path, capsys):
    import tracemalloc

    from kneelab.cli import main
    from kneelab.runtime import sil

    main(["run", str(WALK), "--duration", "0.5", "--out", str(tmp_path / "warm"), "--quiet"])  # imports, compiles
    exp = kneelab.load_experiment(WALK).replace(duration=20.0)
    tracemalloc.start()
    try:
        assert main(["run", str(WALK), "--duration", "20", "--out", str(tmp_path / "o"), "--quiet"]) == 0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    need = sil.memory_estimate(exp)
    per_tick = sil.memory_per_tick(exp)
    ticks = sil.ticks_of(exp)
    assert ticks == 10001 and peak <= need
    assert peak > 0.4 * ticks * per_tick  # an estimate, not a blanket: the rows are most of the peak


def test_the_loop_keeps_arrays_not_python_objects_per_tick():
    import tracemalloc

    from kneelab.runtime.core import RuntimeController
    from kneelab.runtime.sil import SimClock, SimulatedLeg, run_loop

    sc = kneelab.load_scenario(WALK).replace(duration=20.0)
    ctl, leg = RuntimeController(sc), SimulatedLeg(sc)
    run_loop(ctl, leg, 0.1, clock=SimClock())  # warm
    ctl.reset()
    leg.reset()
    tracemalloc.start()
    try:
        log = run_loop(ctl, leg, sc.duration, clock=SimClock())
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    ticks = 10001
    assert len(log.t) == len(log.f) == ticks and log.cs.shape == (ticks, 2)
    assert log.nbytes() == ticks * 8 * (1 + 4 + 4 + 2 + 2 + 2 + 2 + 1 + 1)
    assert peak < log.nbytes() + 2**20  # the old lists took about 1.5 kB a tick (15 MB here)


def test_simulate_of_a_supervised_scenario_is_estimated_tick_by_tick(tmp_path, capsys, monkeypatch):
    """kneelab simulate of a [[fault]] file runs tick by tick: its refusal uses the tick-by-tick
    estimate (a row per tick, about 1 KB), not the compiled engine's logs (about 8 times less), and
    names no log_every, which a tick-by-tick run does not take."""
    from kneelab.cli import estimate_bytes, main
    from kneelab.runtime import sil

    stuck = ROOT / "examples" / "faults" / "stuck.toml"
    exp = kneelab.load_experiment(stuck).replace(duration=400.0)
    assert sil.memory_estimate(exp) > 3 * estimate_bytes(exp.scenario)
    budget = (sil.memory_estimate(exp) + estimate_bytes(exp.scenario)) // 2  # between the two estimates
    p = tmp_path / "long.toml"
    p.write_text(stuck.read_text().replace("duration = 4.0", "duration = 400.0"))
    monkeypatch.setattr(sil, "simulate_sil", lambda *a, **k: pytest.fail("the run started although it cannot fit"))
    assert main(["simulate", str(p), "--out", str(tmp_path / "o"), "--max-memory", str(budget), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a row per tick, behind the supervisor" in err and "log_every" not in err, err
    assert not (tmp_path / "o").exists()

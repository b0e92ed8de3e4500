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

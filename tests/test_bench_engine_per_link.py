"""The per-link C twins of benchmarks/bench_engine.py (paper("bc"), paper("abc") in benchmarks/c/loop.c):
the same runs as kneelab's, bit for bit, before anything is timed, and a check that can fail."""

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"


def _bench():
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    return importlib.import_module("bench_engine")


@pytest.fixture(scope="module")
def cloop(tmp_path_factory):
    be = _bench()
    c = be.CLoop(tmp_path_factory.mktemp("cloop"))
    yield c
    c.close()


def test_per_link_twins_agree_bit_for_bit(cloop, capsys):
    be = _bench()
    assert be.check_per_link(cloop) == 0
    out = capsys.readouterr().out
    lines = [x for x in out.splitlines() if "per-link C twin vs kneelab" in x]
    assert len(lines) == 2 and 'paper("bc")' in lines[0] and 'paper("abc")' in lines[1], out
    for x in lines:  # every difference printed is exactly zero
        assert "MISMATCH" not in x and x.count("0.0e+00") == 4, out


def test_the_sweep_varies_the_gains_on_both_sides(cloop):
    """The gain sweep's agreement means something: each run has its own gains, and its own metrics."""
    import kneelab

    be = _bench()
    tw = be.PerLinkTwin(cloop, "bc")
    rows = tw.sweep(3)
    assert np.allclose(rows[:, :4] / np.asarray(tw.sc.controller.gains), [[0.5], [1.0], [1.5]])
    acc, xs = np.empty((3, be.NACC_C)), np.empty((3, 4))
    tw.run_rows(rows, acc, xs)
    assert len({float(a[0]) for a in acc}) == 3  # three different sums of e1^2
    kb = kneelab.simulate_batch(tw.sc, params={"gains": rows[:, :4]})
    np.testing.assert_array_equal(np.sqrt(acc[:, 0:2] / acc[:, 11:12]), kb.rms_error)
    # run 1's gains are the paper's: the same run as the twin with its gains compiled in
    a1, x1 = tw.run()
    np.testing.assert_array_equal(a1, acc[1])
    np.testing.assert_array_equal(x1, xs[1])


def test_a_last_bit_difference_is_a_mismatch(tmp_path, capsys, monkeypatch):
    """The check can fail: the loop solver's W22 computed with 1/det instead of a division (a change
    in the last bits only) is reported for both twins."""
    be = _bench()
    src = be.C_SOURCE.read_text()
    old = "W22 = -B21 * M12 / det;"
    assert src.count(old) == 1
    mutant = tmp_path / "loop.c"
    mutant.write_text(src.replace(old, "W22 = -B21 * M12 * (1.0 / det);"))
    monkeypatch.setattr(be, "C_SOURCE", mutant)
    c = be.CLoop(tmp_path)
    try:
        assert be.check_per_link(c) == 2
    finally:
        c.close()
    out = capsys.readouterr().out
    assert out.count("MISMATCH with its C twin") == 2, out

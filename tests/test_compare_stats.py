"""kneelab compare's statistics: the bootstrap intervals cover what they claim, the paired
differences have the right sign and Wilcoxon p-values are scipy's on the same plants, Holm's
correction matches a hand-worked example, report.md's verdict follows the rules, and the same seed
gives the same bytes."""

import csv
import io
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from kneelab.compare import (PAIRS_COLUMNS, SUMMARY_BASE_COLUMNS, SUMMARY_CI_COLUMNS, SUMMARY_COLUMNS, compare,
                             verdict)
from kneelab.provenance import content
from kneelab.report import stats

ROOT = Path(__file__).resolve().parents[1]
BC = ROOT / "examples" / "scenarios" / "paper-bc.toml"


def _read(path):
    return list(csv.DictReader(io.StringIO(Path(path).read_text())))


def _suite(tmp_path, seeds=8, seed_line="", two=False):
    """The paper's scenario (both joints driven), 0.5 s, BC and PID on plants with +-30 % link masses;
    ``two``: and b.toml, the same with twice the load."""
    text = BC.read_text().replace("duration = 10.0", "duration = 0.5")
    (tmp_path / "a.toml").write_text(text.replace("[simulation]\n", f"[simulation]\n{seed_line}"))
    (tmp_path / "b.toml").write_text(text.replace("value = [1.212, 0.5843]", "value = [2.424, 1.1686]"))
    suite = tmp_path / "suite.toml"
    files = '"a.toml", "b.toml"' if two else '"a.toml"'
    suite.write_text(f'[suite]\nscenarios = [{files}]\nseeds = {seeds}\n[[controller]]\nlabel = "BC"\ntype = "backstepping"\n'
                     '[[controller]]\ntype = "pid"\n[uncertainty]\nm1 = 0.3\nm2 = 0.3\nseed = 2\n')
    return suite


# -- the statistics themselves ---------------------------------------------------------------------


@pytest.mark.parametrize("dist,median", [("normal", 0.0), ("lognormal", 1.0)])
def test_the_median_interval_covers_the_true_median_about_95_percent_of_the_time(dist, median):
    rng = np.random.default_rng(20)
    reps, n, hits = 300, 40, 0
    for k in range(reps):
        x = rng.standard_normal(n) if dist == "normal" else rng.lognormal(0.0, 1.0, n)
        lo, hi = stats.percentile_ci(x, (50,), stats.generator(k, dist))
        hits += bool(lo[0] <= median <= hi[0])
    assert 0.90 <= hits / reps <= 0.99, hits / reps


def test_the_interval_is_scipys_percentile_bootstrap_and_metrics_resampled_together_match_alone():
    x = np.random.default_rng(1).lognormal(size=(3, 25))
    lo, hi = stats.percentile_ci(x, (50, 95), stats.generator(7, "m"))
    assert lo.shape == hi.shape == (2, 3)
    for j in range(3):
        r = scipy.stats.bootstrap((x[j],), lambda s, axis=-1: np.percentile(s, 50, axis=axis), n_resamples=stats.RESAMPLES,
                                  confidence_level=0.95, method="percentile", rng=stats.generator(7, "m"))
        assert (lo[0, j], hi[0, j]) == (r.confidence_interval.low, r.confidence_interval.high)
        lo1, hi1 = stats.percentile_ci(x[j], (50, 95), stats.generator(7, "m"))
        assert np.array_equal(lo1, lo[:, j]) and np.array_equal(hi1, hi[:, j])
    assert np.all(lo < np.percentile(x, [50, 95], axis=1)) and np.all(np.percentile(x, [50, 95], axis=1) < hi)
    one = stats.percentile_ci(np.array([2.0]), (50, 95), stats.generator(0))
    assert np.all(np.isnan(one[0])) and np.all(np.isnan(one[1]))
    same = stats.percentile_ci(np.full(6, 3.0), (50,), stats.generator(0))
    assert same[0][0] == same[1][0] == 3.0


def test_holm_on_a_hand_worked_example():
    # sorted: 0.005 (x4 = 0.02), 0.01 (x3 = 0.03), 0.03 (x2 = 0.06), 0.04 (x1 = 0.04, raised to 0.06: step-down is monotone)
    np.testing.assert_allclose(stats.holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02], rtol=1e-12)
    # NaN is no member of the family (m = 2, not 3): 0.02 x 2 = 0.04, 0.5 x 1 = 0.5
    out = stats.holm([0.5, np.nan, 0.02])
    assert np.isnan(out[1]) and out[0] == 0.5 and out[2] == pytest.approx(0.04)
    np.testing.assert_array_equal(stats.holm([0.6, 0.7]), [1.0, 1.0])  # 1.2 capped at 1; 0.7 raised to 1
    assert stats.holm([0.2])[0] == 0.2 and stats.holm([]).size == 0


def test_the_least_holm_p_and_the_plants_it_takes():
    from kneelab.compare import least_holm_p, plants_needed

    assert least_holm_p(6, 1) == 2 / 64 and least_holm_p(5, 1) == 2 / 32 and least_holm_p(10, 150) == pytest.approx(0.293, abs=1e-3)
    assert least_holm_p(3, 10) == 1.0
    assert plants_needed(1) == 6 and plants_needed(2) == 7 and plants_needed(30) == 11 and plants_needed(150) == 13
    # the exact test on n differences of one sign gives that least p
    assert scipy.stats.wilcoxon(np.arange(1.0, 7.0)).pvalue == pytest.approx(least_holm_p(6, 1))


def test_wilcoxon_p_is_scipys():
    d = np.array([1.2, -0.3, 2.5, 0.7, 1.9, -0.1, 3.3, 0.4])
    assert stats.wilcoxon_p(d) == scipy.stats.wilcoxon(d).pvalue == pytest.approx(2 * 5 / 256)
    assert stats.wilcoxon_p(np.zeros(5)) == 1.0 and np.isnan(stats.wilcoxon_p(np.array([])))
    assert stats.wilcoxon_p(-d) == stats.wilcoxon_p(d)


# -- compare's files -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("stats")
    suite = _suite(tmp, two=True)
    return compare(suite, tmp / "o"), tmp


def test_summary_keeps_its_columns_and_adds_the_intervals_after_them(run):
    out, tmp = run
    header = (tmp / "o" / "summary.csv").read_text().splitlines()[0].split(",")
    assert header == list(SUMMARY_COLUMNS) and header[:len(SUMMARY_BASE_COLUMNS)] == list(SUMMARY_BASE_COLUMNS)
    assert SUMMARY_BASE_COLUMNS[:4] == ("controller", "scenario", "runs", "diverged")
    assert SUMMARY_CI_COLUMNS[:4] == ("rms_q1_deg_p50_lo", "rms_q1_deg_p50_hi", "rms_q1_deg_p95_lo", "rms_q1_deg_p95_hi")
    assert "rms_torque_Nm_p50_lo" in SUMMARY_CI_COLUMNS and "rms_torque_Nm_p95_lo" not in SUMMARY_CI_COLUMNS
    for r in out["rows"]:
        runs = np.array([x["rms_knee_deg"] for x in out["runs"] if (x["controller"], x["scenario"]) == (r["controller"], r["scenario"])])
        assert len(runs) == 8 and np.ptp(runs) > 0
        for c in ("rms_knee_deg_p50", "rms_knee_deg_p95", "rms_q1_deg_p50"):
            assert r[f"{c}_lo"] <= r[c] <= r[f"{c}_hi"] and r[f"{c}_lo"] < r[f"{c}_hi"]
        assert runs.min() <= r["rms_knee_deg_p50_lo"] and r["rms_knee_deg_p50_hi"] <= runs.max()
        # 8 runs: p95 lies between the two largest, and its interval's upper end is the largest run (report.md says so)
        assert r["rms_knee_deg_p95_hi"] == runs.max() and np.sort(runs)[-2] <= r["rms_knee_deg_p95"] <= runs.max()
    assert "fewer than 20" in (tmp / "o" / "report.md").read_text()


def test_pairs_are_the_paired_differences_with_scipys_wilcoxon(run):
    out, tmp = run
    rows = _read(tmp / "o" / "pairs.csv")
    assert tuple(rows[0]) == PAIRS_COLUMNS and PAIRS_COLUMNS[:9] == (
        "scenario", "controller_a", "controller_b", "metric", "diff_p50", "diff_lo", "diff_hi", "p_value", "p_holm")
    # both joints are driven here: the knee and the thigh
    assert [(r["scenario"], r["controller_a"], r["controller_b"], r["metric"]) for r in rows] == [
        (s, "BC", "pid", m) for s in ("a", "b") for m in ("rms_knee_deg", "rms_q1_deg")]
    by = {(r["scenario"], r["controller"], r["run"]): r for r in out["runs"]}
    for p in out["pairs"]:
        sc = p["scenario"]
        a = np.array([by[(sc, "BC", i)][p["metric"]] for i in range(8)])
        b = np.array([by[(sc, "pid", i)][p["metric"]] for i in range(8)])
        assert [by[(sc, "BC", i)]["plant_m1"] for i in range(8)] == [by[(sc, "pid", i)]["plant_m1"] for i in range(8)]
        d = a - b  # controller_a - controller_b, plant by plant
        assert p["n"] == 8 and p["diff_p50"] == np.median(d)
        assert p["diff_p50"] > 0 and p["diff_lo"] > 0  # BC's error is the larger, on every plant
        assert p["p_value"] == scipy.stats.wilcoxon(d).pvalue == pytest.approx(2 / 256)
        assert p["p_holm"] == pytest.approx(2 * p["p_value"])  # a family per scenario: its two rows, not all four
        lo, hi = stats.percentile_ci(d, (50,), stats.generator(0, "pairs", sc, "BC", "pid", p["metric"]))
        assert (p["diff_lo"], p["diff_hi"]) == (lo[0], hi[0])


def test_the_report_names_the_winner_with_the_paired_difference(run):
    out, tmp = run
    report = (tmp / "o" / "report.md").read_text()
    p = out["pairs"][0]
    assert "**pid** is the best here, judged on both joints" in report
    # read as pid - BC: the sign and the interval flipped
    flipped = f"knee RMS pid - BC {-p['diff_p50']:+.3g} deg (paired median; 95 % CI {-p['diff_hi']:+.3g} to {-p['diff_lo']:+.3g}"
    assert f"**pid** is better than BC: {flipped}" in report
    assert "thigh (q1) RMS pid - BC" in report and "x better" not in report


def test_the_same_seed_gives_the_same_bytes_and_another_seed_other_intervals(tmp_path):
    suite = _suite(tmp_path, seeds=6)
    compare(suite, tmp_path / "one")
    compare(suite, tmp_path / "two")
    for f in ("summary.csv", "pairs.csv", "report.md"):  # report.md: but for its provenance line
        assert content(tmp_path / "one" / f) == content(tmp_path / "two" / f)
    other = tmp_path / "b"
    other.mkdir()
    compare(_suite(other, seeds=6, seed_line="seed = 11\n"), tmp_path / "three")  # the scenario's seed: the bootstrap's
    a, b = _read(tmp_path / "one" / "summary.csv"), _read(tmp_path / "three" / "summary.csv")
    assert [r["rms_knee_deg_p50"] for r in a] == [r["rms_knee_deg_p50"] for r in b]  # no noise: the same runs
    assert [r[c] for r in a for c in SUMMARY_CI_COLUMNS] != [r[c] for r in b for c in SUMMARY_CI_COLUMNS]


# -- the verdict's rules ---------------------------------------------------------------------------


def _pair(metric="rms_knee_deg", d=-1.0, lo=-1.5, hi=-0.5, ph=0.01, n=10, da=0, db=0, runs=10):
    return {"scenario": "s", "controller_a": "A", "controller_b": "B", "metric": metric, "diff_p50": d, "diff_lo": lo,
            "diff_hi": hi, "p_value": ph / 2, "p_holm": ph, "n": n, "runs": runs, "diverged_a": da, "diverged_b": db}


def test_verdict_rules():
    w, s = verdict([_pair()])
    assert w == "A" and s.startswith("**A** is better than B: knee RMS A - B -1 deg (paired median; 95 % CI -1.5 to -0.5, Holm p = 0.01")
    w, s = verdict([_pair(d=2.0, lo=1.0, hi=3.0)])
    assert w == "B" and "**B** is better than A: knee RMS B - A -2 deg (paired median; 95 % CI -3 to -1" in s
    assert verdict([_pair(lo=-1.5, hi=0.2)])[0] is None  # the interval covers 0
    w, s = verdict([_pair(ph=0.06)])  # the interval excludes 0, but Holm's p does not pass
    assert w is None and "no detectable difference" in s
    # A tracks closer but diverged more: never declared better; the counts are said
    w, s = verdict([_pair(da=3, db=1)])
    assert w is None and "A diverged in 3 of 10 runs, B in 1" in s and "Neither is declared better" in s
    # fewer divergences and no detectable tracking difference: better, and why
    w, s = verdict([_pair(lo=-1.0, hi=0.5, ph=0.3, da=0, db=2)])
    assert w == "A" and "fewer divergences" in s and "A diverged in 0 of 10 runs, B in 2." in s
    # both joints: better on the knee and worse on the thigh is a trade-off
    w, s = verdict([_pair(), _pair("rms_q1_deg", d=0.4, lo=0.2, hi=0.6)])
    assert w is None and "trade off" in s and "A is better on knee RMS, B on thigh (q1) RMS" in s
    w, s = verdict([_pair(), _pair("rms_q1_deg", d=0.1, lo=-0.2, hi=0.3, ph=0.5)])
    assert w == "A" and "thigh (q1) RMS A - B +0.1 deg" in s


_num = st.floats(-3, 3, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(_num, _num, _num, st.floats(0, 1)), min_size=1, max_size=2), st.integers(0, 5), st.integers(0, 5))
def test_a_winner_never_diverged_more_nor_is_detectably_worse(metrics, da, db):
    ps = []
    for (d, x, y, ph), metric in zip(metrics, ("rms_knee_deg", "rms_q1_deg")[: len(metrics)], strict=True):
        lo, hi = min(x, y), max(x, y)
        ps.append(_pair(metric, d=d, lo=lo, hi=hi, ph=ph, da=da, db=db))
    w, s = verdict(ps)
    if w is None:
        return
    mine, theirs = (da, db) if w == "A" else (db, da)
    assert mine <= theirs
    for p in ps:
        against = p["diff_lo"] > 0 if w == "A" else p["diff_hi"] < 0  # detectably in the loser's favour
        assert not (against and p["p_holm"] < 0.05)
    if mine == theirs:  # without a divergence advantage, a detectable difference on some metric
        assert any(p["p_holm"] < 0.05 and (p["diff_hi"] < 0 if w == "A" else p["diff_lo"] > 0) for p in ps)


class _Batch:
    """What summarize and pairs_rows read of a BatchResult: per-run metrics [rad, N m] and success."""

    def __init__(self, knee_deg, q1_deg, success):
        n = len(knee_deg)
        rad = np.pi / 180
        self.rms_knee_error = np.asarray(knee_deg, float) * rad
        self.rms_error = np.stack([np.asarray(q1_deg, float) * rad, np.ones(n)], axis=1)
        self.max_abs_error = 2 * self.rms_error
        self.rms_torque = self.rms_torque_rate = self.saturated_fraction = np.ones((n, 2))
        self.success = np.asarray(success, bool)

    def __len__(self):
        return len(self.success)


def _meta(label, scenario, actuated="both", seed=3):
    from types import SimpleNamespace

    return (label, scenario, SimpleNamespace(model=SimpleNamespace(actuated=actuated), seed=seed))


def test_a_plant_on_which_either_controller_diverged_leaves_the_pair():
    from kneelab.compare import pairs_rows, summarize

    a = _Batch([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], [1.0] * 8, [1, 1, 0, 1, 1, 1, 1, 1])
    b = _Batch([1.5, 2.9, 3.0, 4.2, 5.8, 6.1, 7.7, 0.0], [2.0] * 8, [1, 1, 1, 1, 1, 1, 1, 0])
    k1, k2 = _Batch([1.0] * 8, [1.0] * 8, [1] * 8), _Batch([2.0] * 8, [0.0] * 8, [1] * 8)
    results = [a, b, k1, k2]
    meta = [_meta("A", "s"), _meta("B", "s"), _meta("A", "knee", "knee"), _meta("B", "knee", "knee")]
    rows = summarize(results, meta)
    assert [(r["diverged"], r["runs"]) for r in rows] == [(1, 8), (1, 8), (0, 8), (0, 8)]
    assert rows[0]["rms_knee_deg_p50"] == pytest.approx(np.median([1, 2, 4, 5, 6, 7, 8]))  # the completed runs only
    pairs = pairs_rows(results, meta, rows)
    # knee-only: the knee alone; both joints: the knee and the thigh
    assert [(p["scenario"], p["metric"]) for p in pairs] == [("s", "rms_knee_deg"), ("s", "rms_q1_deg"), ("knee", "rms_knee_deg")]
    knee = pairs[0]
    keep = [0, 1, 3, 4, 5, 6]  # plant 2 diverged for A, plant 7 for B
    d = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])[keep] - np.array([1.5, 2.9, 3.0, 4.2, 5.8, 6.1, 7.7, 0.0])[keep]
    assert (knee["n"], knee["runs"], knee["diverged_a"], knee["diverged_b"]) == (6, 8, 1, 1)
    assert knee["diff_p50"] == pytest.approx(np.median(d)) and knee["p_value"] == pytest.approx(scipy.stats.wilcoxon(d).pvalue)
    # Holm per scenario: s's two rows are one family, knee's row its own
    np.testing.assert_allclose([p["p_holm"] for p in pairs[:2]], stats.holm([p["p_value"] for p in pairs[:2]]))
    assert pairs[2]["p_holm"] == pairs[2]["p_value"] == pytest.approx(2 / 256)
    assert pairs[2]["diff_p50"] == pytest.approx(-1.0) and pairs[2]["diff_lo"] == pairs[2]["diff_hi"] == pytest.approx(-1.0)

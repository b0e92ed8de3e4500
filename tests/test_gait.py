"""Gait-cycle references: the periodic fit, its derivatives, the mapping, the CSV reader's errors."""

import json

import numpy as np
import pytest

import kneelab
from kneelab import ConfigError
from kneelab.cli import main
from kneelab.references.gait import DEG, CsvCycle, fit_fourier, fourier_kernel, to_absolute


def knee_like_cycle(n=51):
    """A smooth, gait-shaped synthetic cycle (degrees): hip 30 -> -10 -> 35, knee with two peaks."""
    pct = np.linspace(0, 100, n)
    phi = 2 * np.pi * pct / 100
    hip = 12 + 22 * np.cos(phi) + 4 * np.sin(2 * phi)
    knee = 25 - 18 * np.cos(phi - 4.4) + 12 * np.cos(2 * phi - 2.5) + 3 * np.sin(3 * phi)
    return pct, hip, knee


def write_csv(path, pct, hip, knee, header="percent,hip_deg,knee_deg"):
    rows = [header] + [f"{p:g},{h:.6f},{k:.6f}" for p, h, k in zip(pct, hip, knee)]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_mapping_to_absolute_angles():
    th = to_absolute([20.0, -10.0], [5.0, 60.0], [10.0, 10.0])
    np.testing.assert_allclose(th / DEG, [[10.0, 5.0], [-20.0, -80.0]])


def test_fit_recovers_a_trigonometric_polynomial_and_the_kernel_differentiates_it(tmp_path):
    pct, hip, knee = knee_like_cycle()
    ref = CsvCycle(path=str(write_csv(tmp_path / "c.csv", pct, hip, knee)), period=1.2)
    rep = ref.report()
    assert rep["harmonics"] == 3  # the synthetic cycle has three harmonics: the fewest within 0.5 deg
    assert max(rep["fit_max_deg"]) < 1e-5
    p = ref.pack()
    T = 1.2
    for t in np.linspace(0.0, 2 * T, 23):
        r = fourier_kernel(p, t)
        phase = 100 * (t % T) / T
        phi = 2 * np.pi * phase / 100
        h = 12 + 22 * np.cos(phi) + 4 * np.sin(2 * phi)
        k = 25 - 18 * np.cos(phi - 4.4) + 12 * np.cos(2 * phi - 2.5) + 3 * np.sin(3 * phi)
        np.testing.assert_allclose([r[0], r[1]], [h * DEG, (h - k) * DEG], atol=1e-7)
        eps = 1e-6  # the analytic derivatives against central differences of the kernel itself
        a, b = fourier_kernel(p, t - eps), fourier_kernel(p, t + eps)
        np.testing.assert_allclose(r[2:4], [(b[0] - a[0]) / (2 * eps), (b[1] - a[1]) / (2 * eps)], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(r[4:6], [(b[2] - a[2]) / (2 * eps), (b[3] - a[3]) / (2 * eps)], rtol=1e-5, atol=1e-5)


def test_a_rough_cycle_needs_more_harmonics_and_the_tolerance_is_met():
    pct = np.linspace(0, 100, 51)
    sq = np.clip(40 * np.sin(2 * np.pi * pct / 100), -20, 20)  # flattened tops: many harmonics
    c, fit = fit_fourier(pct[:-1], sq[:-1] * DEG, 12)
    assert np.max(np.abs(fit - sq[:-1] * DEG)) < np.max(np.abs(fit_fourier(pct[:-1], sq[:-1] * DEG, 3)[1] - sq[:-1] * DEG))


def test_a_csv_walking_scenario_runs_knee_only_with_a_percent_column(tmp_path, capsys):
    pct, hip, knee = knee_like_cycle()
    write_csv(tmp_path / "cycle.csv", pct, hip, knee)
    sc = tmp_path / "walk.toml"
    sc.write_text("[model]\ngravity = 'down'\nactuated = 'knee'\n[controller]\ntype = 'backstepping'\n"
                  "[reference]\ntype = 'csv'\npath = 'cycle.csv'\nperiod = 1.1\n[simulation]\nduration = 2.2\n")
    out = tmp_path / "o"
    assert main(["simulate", str(sc), "--out", str(out)]) == 0
    head = (out / "result.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(out / "result.csv", delimiter=",", skiprows=1)
    col = {h: data[:, i] for i, h in enumerate(head)}
    np.testing.assert_allclose(col["percent"], 100 * np.mod(col["t"], 1.1) / 1.1, atol=1e-9)
    assert col["percent"].min() == 0.0 and col["percent"].max() < 100.0
    np.testing.assert_array_equal(col["q1"], col["q1_ref"])  # the thigh follows the wearer's hip exactly
    assert np.max(np.abs(col["q2"] - col["q2_ref"])) < 0.05
    m = json.loads((out / "metrics.json").read_text())
    assert m["reference"]["harmonics"] == 3 and max(m["reference"]["fit_rms_deg"]) < 1e-5
    # the written scenario holds the resolved absolute path and reproduces the run from elsewhere
    assert main(["simulate", str(out / "scenario.toml"), "--out", str(tmp_path / "o2")]) == 0
    assert (out / "result.csv").read_bytes() == (tmp_path / "o2" / "result.csv").read_bytes()


BAD_CSV = {
    "missing-column": ("percent,hip_deg\n0,1\n50,2\n100,1\n", "column 'knee_deg' is missing"),
    "not-monotonic": (None, "row 5, column 'percent'"),
    "nan": (None, "row 4, column 'knee_deg': 'nan' is not finite"),
    "beyond-180": (None, "row 3, column 'hip_deg': 200 deg is beyond +-180 deg"),
    "radians": (None, "look like radians"),
    "not-0-100": (None, "must run from 0 to 100"),
    "text": (None, "row 6, column 'hip_deg': 'abc' is not a number"),
    "duplicated-column": (None, "names column 'knee_deg' 2 times"),
    "huge-cell": (None, "not a readable CSV file (field larger than field limit"),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_gait_csv_one_line_naming_file_row_column_exit_2(case, tmp_path, capsys):
    pct, hip, knee = knee_like_cycle(11)
    text, msg = BAD_CSV[case]
    if text is None:
        lines = ["percent,hip_deg,knee_deg"] + [f"{p:g},{h:.3f},{k:.3f}" for p, h, k in zip(pct, hip, knee)]
        if case == "not-monotonic":
            lines[4] = "15," + lines[4].split(",", 1)[1]
        elif case == "nan":
            lines[3] = lines[3].rsplit(",", 1)[0] + ",nan"
        elif case == "beyond-180":
            lines[2] = f"{pct[1]:g},200,10"
        elif case == "radians":
            lines = ["percent,hip_deg,knee_deg"] + [f"{p:g},{h * DEG:.5f},{k * DEG:.5f}" for p, h, k in zip(pct, hip, knee)]
        elif case == "not-0-100":
            lines[-1] = "90," + lines[-1].split(",", 1)[1]
        elif case == "text":
            lines[5] = f"{pct[4]:g},abc,1"
        elif case == "duplicated-column":
            lines = [ln + ",1" for ln in lines]
            lines[0] = "percent,hip_deg,knee_deg,knee_deg"
        elif case == "huge-cell":
            lines[3] = f"{pct[2]:g},{'1' * 200_000},10"
        text = "\n".join(lines) + "\n"
    (tmp_path / "c.csv").write_text(text)
    sc = tmp_path / "s.toml"
    sc.write_text("[reference]\ntype = 'csv'\npath = 'c.csv'\n[controller]\ntype = 'backstepping'\n")
    code = main(["simulate", str(sc), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert msg in err and "c.csv" in err, err
    assert not (tmp_path / "o").exists()


def test_a_csv_reference_needs_its_path(tmp_path, capsys):
    sc = tmp_path / "s.toml"
    sc.write_text("[reference]\ntype = 'csv'\n[controller]\ntype = 'backstepping'\n")
    assert main(["simulate", str(sc), "--out", str(tmp_path / "o")]) == 2
    assert "reference.path is required for type 'csv'" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="is not a readable file"):
        CsvCycle(path=str(tmp_path / "nope.csv"))
    assert kneelab.references.REFERENCES["csv"] is CsvCycle


SPEEDS = ["very-slow", "slow", "free", "fast", "very-fast"]


@pytest.mark.parametrize("dataset,speed", [("schwartz2008", s) for s in SPEEDS] + [("gaitanalysistoolkit", "free")])
def test_vendored_cycles_fit_within_half_a_degree_with_the_fewest_harmonics(dataset, speed):
    from kneelab.references.gait import choose_harmonics, dataset_cycle

    g = kneelab.references.Gait(dataset=dataset, speed=speed)
    rep = g.report()
    assert max(rep["fit_max_deg"]) <= 0.5
    c = dataset_cycle(dataset, speed)
    H = rep["harmonics"]
    if H > 1:  # one harmonic fewer misses the tolerance somewhere
        assert max(choose_harmonics(c, H - 1)[3]) > 0.5 * DEG
    # the kernel reproduces the data at the samples (t = 0 is heel strike)
    for i in range(0, len(c.percent), 5):
        r = fourier_kernel(g.pack(), c.percent[i] / 100 * g.period)
        np.testing.assert_allclose(r[:2], c.theta[i], atol=0.5 * DEG)


def test_schwartz_free_speed_matches_the_published_ranges():
    """docs: hip -5.8..36.7 deg, knee 4.0..59.1 deg peaking at 72 %, thigh from vertical -17.6..24.4 deg."""
    from kneelab.references.gait import dataset_cycle

    c = dataset_cycle("schwartz2008", "free")
    thigh = c.theta[:, 0] / DEG
    knee = (c.theta[:, 0] - c.theta[:, 1]) / DEG
    np.testing.assert_allclose([thigh.min(), thigh.max()], [-17.6, 24.4], atol=0.1)
    np.testing.assert_allclose([knee.min(), knee.max()], [4.0, 59.1], atol=0.1)
    assert c.percent[np.argmax(knee)] == 72.0
    # the knee's swing peak rises with speed (44.7 -> 61.9 deg)
    peaks = [np.max(dataset_cycle("schwartz2008", s).theta @ [1, -1]) / DEG for s in SPEEDS]
    assert np.all(np.diff(peaks) > 0) and abs(peaks[0] - 44.7) < 0.1 and abs(peaks[-1] - 61.9) < 0.1


def test_default_periods():
    """Schwartz gives a dimensionless stride time t* = t / sqrt(l/g): scaled to the paper's leg
    (l = L1 + L2 = 0.634 m); GaitAnalysisToolKit's is the measured mean of its two strides."""
    free = kneelab.references.Gait(speed="free")
    np.testing.assert_allclose(free.period, 3.54111 * np.sqrt(0.634 / 9.81), rtol=1e-4)
    periods = [kneelab.references.Gait(speed=s).period for s in SPEEDS]
    assert np.all(np.diff(periods) < 0) and 0.6 < periods[-1] < periods[0] < 1.6
    np.testing.assert_allclose(kneelab.references.Gait(dataset="gaitanalysistoolkit").period, 1.1957, atol=1e-3)
    assert kneelab.references.Gait(period=1.05).period == 1.05


def test_gait_reference_keys_are_checked():
    with pytest.raises(ConfigError, match="speed"):
        kneelab.references.Gait(speed="jog")
    with pytest.raises(ConfigError, match="'schwartz2008' only"):
        kneelab.references.Gait(dataset="gaitanalysistoolkit", speed="fast")
    with pytest.raises(ConfigError, match="harmonics"):
        kneelab.references.Gait(harmonics=0)


@pytest.mark.parametrize("actuated,gravity", [("knee", "down"), ("both", "down"), ("both", "up")])
def test_walking_with_backstepping_tracks_the_gait(actuated, gravity):
    sc = kneelab.Scenario(model=kneelab.TwoLinkLeg(gravity=gravity, actuated=actuated),
                          controller=kneelab.AdaptiveBackstepping(), reference=kneelab.references.Gait(), duration=3.0)
    r = kneelab.simulate(sc)
    assert np.all(np.degrees(kneelab.metrics.rms_error(r)) < 0.1)
    assert np.all(kneelab.metrics.saturated_fraction(r) == 0)
    pct = r.percent
    assert pct[0] == 0 and np.all((pct >= 0) & (pct < 100))


@pytest.mark.parametrize("dataset,speed", [("schwartz2008", "free"), ("schwartz2008", "very-fast"), ("gaitanalysistoolkit", "free")])
def test_gait_moment_is_the_datas_knee_moment_in_stance_and_zero_in_swing(dataset, speed):
    from kneelab.references.gait import dataset_metadata, dataset_cycle

    d = kneelab.disturbances.GaitMoment(body_mass=80.0, dataset=dataset, speed=speed)
    c = dataset_cycle(dataset, speed)
    key = f"schwartz2008_{speed}" if dataset == "schwartz2008" else "gaitanalysistoolkit_trial"
    stance = np.mean(dataset_metadata()["files"][key]["stance_percent"])
    T = d.period
    for k in (0, 3, 7, 11):  # at the data's own samples in stance: exactly -mass * moment (flexor positive)
        for cycle in (0, 2):
            F = d(cycle * T + c.percent[k] / 100 * T, np.zeros(4))
            assert F[0] == 0.0
            np.testing.assert_allclose(F[1], -80.0 * c.knee_moment[k], rtol=1e-9, atol=1e-9)
    swing = np.linspace(stance + 0.5, 99.5, 9)
    assert all(d(p / 100 * T, np.zeros(4))[1] == 0.0 for p in swing)
    # early stance: the knee extensor moment (negative, flexor-positive) loads the knee into flexion
    peak = min(range(len(c.percent)), key=lambda i: c.knee_moment[i] if c.percent[i] < 25 else 1e9)
    assert c.knee_moment[peak] < 0 and d(c.percent[peak] / 100 * T, np.zeros(4))[1] > 0


def test_under_the_stance_load_adaptation_pays_off():
    """Knee-only walking with the stance load: the adaptive and observer-based controllers keep
    the knee much closer to the data than fixed-gain backstepping (the paper's claim, on gait)."""
    d = kneelab.disturbances.GaitMoment()
    base = kneelab.Scenario(model=kneelab.TwoLinkLeg(gravity="down", actuated="knee"), reference=kneelab.references.Gait(),
                            disturbances=(d,), duration=4.5)
    assert base.warnings() == []
    rms = {}
    for c in (kneelab.Backstepping(), kneelab.AdaptiveBackstepping(), kneelab.BacksteppingSlidingMode()):
        rms[c.type_name] = kneelab.metrics.rms_error(kneelab.simulate(base.replace(controller=c)))[1]
    assert rms["adaptive-backstepping"] < 0.2 * rms["backstepping"]
    assert rms["backstepping-sliding-mode"] < 0.3 * rms["backstepping"]
    assert base.replace(disturbances=(kneelab.disturbances.GaitMoment(period=1.0),)).warnings()


def test_a_csv_path_to_another_file_does_not_echo_its_content(tmp_path, capsys):
    secret = tmp_path / "secret.txt"
    secret.write_text("name,password\nroot,hunter2-very-secret\n")
    sc = tmp_path / "s.toml"
    sc.write_text(f"[reference]\ntype = 'csv'\npath = '{secret}'\n[controller]\ntype = 'backstepping'\n")
    assert main(["simulate", str(sc), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "secret.txt" in err and "column 'percent' is missing" in err
    assert "hunter2" not in err and "password" not in err


def test_other_columns_are_ignored_even_text(tmp_path):
    """docs/gait.md: columns besides percent, hip_deg and knee_deg are ignored, text included."""
    pct, hip, knee = knee_like_cycle()
    plain = CsvCycle(path=str(write_csv(tmp_path / "a.csv", pct, hip, knee)), period=1.2)
    rows = ["subject,percent,hip_deg,note,knee_deg"] + [f"S1,{p:g},{h:.6f},heel strike?,{k:.6f}" for p, h, k in zip(pct, hip, knee)]
    (tmp_path / "b.csv").write_text("\n".join(rows) + "\n")
    extra = CsvCycle(path=str(tmp_path / "b.csv"), period=1.2)
    assert np.array_equal(plain.pack(), extra.pack())


def test_a_symlink_loop_is_one_line(tmp_path, capsys):
    loop = tmp_path / "loop.csv"
    loop.symlink_to(tmp_path / "loop.csv")
    sc = tmp_path / "s.toml"
    sc.write_text("[reference]\ntype = 'csv'\npath = 'loop.csv'\n[controller]\ntype = 'backstepping'\n")
    code = main(["simulate", str(sc), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err and "loop.csv" in err, err


def test_a_csv_cycle_saved_with_a_byte_order_mark_reads_as_without(tmp_path):
    """Excel's "CSV UTF-8" starts the file with a BOM: the header's first column is still 'percent'."""
    from kneelab.references.gait import read_cycle_csv

    pct = np.linspace(0.0, 100.0, 51)
    body = "percent,hip_deg,knee_deg\n" + "".join(f"{p:g},{20 * np.cos(p / 16):.6f},{30 + 25 * np.sin(p / 16):.6f}\n" for p in pct)
    (tmp_path / "plain.csv").write_text(body, encoding="utf-8")
    (tmp_path / "bom.csv").write_text(body, encoding="utf-8-sig")
    assert (tmp_path / "bom.csv").read_bytes()[:3] == b"\xef\xbb\xbf"
    a, b = read_cycle_csv(tmp_path / "plain.csv"), read_cycle_csv(tmp_path / "bom.csv")
    assert np.array_equal(a.percent, b.percent) and np.array_equal(a.theta, b.theta)

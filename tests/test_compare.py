"""kneelab compare: the suite contract, fairness (same plants and noise for every controller),
reproducible Monte Carlo draws, the dask backend giving the local backend's runs."""

import csv
import io
from pathlib import Path

import numpy as np
import pytest

import kneelab
from kneelab.cli import main
from kneelab.compare import SUMMARY_COLUMNS, load_suite
from kneelab.uncertainty import Uncertainty

ROOT = Path(__file__).resolve().parents[1]


def write_suite(tmp_path, seeds=6, extra=""):
    (tmp_path / "walk.toml").write_text(
        "[model]\ngravity = 'down'\nactuated = 'knee'\n[reference]\ntype = 'gait'\n"
        "[[disturbance]]\ntype = 'gait-moment'\n[sensors]\nposition_noise = 0.0005\n[simulation]\nduration = 1.8\n")
    (tmp_path / "suite.toml").write_text(
        f"[suite]\nname = 'walking'\nscenarios = ['walk.toml']\nseeds = {seeds}\n"
        "[[controller]]\nlabel = 'BC'\ntype = 'backstepping'\n[[controller]]\ntype = 'adaptive-backstepping'\n"
        "[uncertainty]\ndistribution = 'uniform'\nm2 = 0.2\nI2 = 0.2\nseed = 4\n" + extra)
    return tmp_path / "suite.toml"


def read(path):
    return list(csv.DictReader(io.StringIO(Path(path).read_text())))


def test_compare_writes_the_contract_files_and_is_fair(tmp_path, capsys):
    suite = write_suite(tmp_path)
    out = tmp_path / "o"
    assert main(["compare", str(suite), "--out", str(out), "--quiet"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert {"summary.csv", "summary.md", "runs.csv", "report.md", "box_rms_knee_deg.png", "tracking_walk.png"} <= set(names)
    summary = read(out / "summary.csv")
    assert list(summary[0]) == list(SUMMARY_COLUMNS) and len(summary) == 2
    runs = read(out / "runs.csv")
    assert len(runs) == 12 and {r["controller"] for r in runs} == {"BC", "adaptive-backstepping"}
    bc = [r for r in runs if r["controller"] == "BC"]
    abc = [r for r in runs if r["controller"] != "BC"]
    for a, b in zip(bc, abc):  # the same plant and the same sensor noise for both controllers
        assert a["seed"] == b["seed"] and a["plant_m2"] == b["plant_m2"] and a["plant_I2"] == b["plant_I2"]
    m2 = np.array([float(r["plant_m2"]) for r in bc])
    assert np.all(np.abs(m2 / 2.23 - 1) <= 0.2) and np.std(m2) > 0.05
    # the percentiles are those of the runs
    knee = np.array([float(r["rms_knee_deg"]) for r in bc])
    row = next(r for r in summary if r["controller"] == "BC")
    np.testing.assert_allclose(float(row["rms_knee_deg_p50"]), np.percentile(knee, 50), rtol=1e-5)
    assert "adaptive-backstepping" in (out / "report.md").read_text()
    # a run of runs.csv is the single run with that plant and seed
    sc = kneelab.load_scenario(tmp_path / "walk.toml")
    plant = kneelab.TwoLinkLeg(sc.model.params.replace(m2=float(bc[2]["plant_m2"]), I2=float(bc[2]["plant_I2"])),
                               gravity="down", actuated="knee")
    r = kneelab.simulate(sc.replace(controller=kneelab.Backstepping(), plant=plant, seed=int(bc[2]["seed"])))
    np.testing.assert_allclose(np.degrees(kneelab.metrics.rms_knee_error(r)), float(bc[2]["rms_knee_deg"]), rtol=1e-5)


def test_uncertainty_draws_are_reproducible_and_bounded():
    leg = kneelab.TwoLinkLeg()
    u = Uncertainty("normal", {"m2": 0.2, "r2": 0.3}, seed=9)
    a, b = u.draw(leg, 500), u.draw(leg, 500)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert np.all(a["m2"] > 0) and np.all(a["r2"] <= a["L2"]) and np.all(a["m1"] == leg.params.m1)
    np.testing.assert_allclose(np.std(a["m2"] / leg.params.m2), 0.2, rtol=0.15)
    assert not np.array_equal(Uncertainty("normal", {"m2": 0.2}, seed=10).draw(leg, 5)["m2"], a["m2"][:5])


@pytest.mark.parametrize("text,match", [
    ("[suite]\nscenarios = ['nope.toml']\n[[controller]]\ntype = 'backstepping'\n", "'nope.toml', which does not exist"),
    ("[suite]\nscenarios = ['walk.toml']\nsedes = 3\n[[controller]]\ntype = 'backstepping'\n", "unknown key suite.sedes; allowed keys"),
    ("[suite]\nscenarios = ['walk.toml']\n", "at least one [[controller]]"),
    ("[suite]\nscenarios = ['walk.toml']\nseeds = 0\n[[controller]]\ntype = 'backstepping'\n", "suite.seeds = 0"),
    ("[suite]\nscenarios = ['walk.toml']\n[[controller]]\ntype = 'fuzzy'\n", "controller[0].type = 'fuzzy' is unknown"),
    ("[suite]\nscenarios = ['walk.toml']\n[[controller]]\ntype = 'pid'\n[uncertainty]\nmass = 0.2\n", "unknown key uncertainty.mass"),
    ("[suite]\nscenarios = ['walk.toml']\n[[controller]]\ntype = 'pid'\n[uncertainty]\ndistribution = 'cauchy'\n", "uncertainty.distribution"),
    ("[suite]\nscenarios = ['walk.toml']\n[[controller]]\ntype = 'pid'\n[[controller]]\ntype = 'pid'\n", "two controllers are labelled 'pid'"),
])
def test_bad_suites_are_refused_on_one_line(text, match, tmp_path, capsys):
    write_suite(tmp_path)
    (tmp_path / "bad.toml").write_text(text)
    assert main(["compare", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_the_dask_backend_gives_the_local_backends_runs(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    suite = write_suite(tmp_path, seeds=70)  # two chunks per controller
    assert main(["compare", str(suite), "--out", str(tmp_path / "local"), "--quiet"]) == 0
    assert main(["compare", str(suite), "--out", str(tmp_path / "dask"), "--backend", "dask", "--quiet"]) == 0
    assert (tmp_path / "local" / "runs.csv").read_bytes() == (tmp_path / "dask" / "runs.csv").read_bytes()
    assert (tmp_path / "local" / "summary.csv").read_bytes() == (tmp_path / "dask" / "summary.csv").read_bytes()


@pytest.mark.parametrize("suite", sorted((ROOT / "examples" / "suites").glob("*.toml")), ids=lambda p: p.stem)
def test_example_suites_load(suite):
    name, scenarios, seeds, controllers, unc = load_suite(suite)
    assert scenarios and controllers and seeds >= 1


def test_the_paper_suite_runs(tmp_path, capsys):
    assert main(["compare", str(ROOT / "examples" / "suites" / "paper.toml"), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    rows = read(tmp_path / "o" / "summary.csv")
    bc = next(r for r in rows if r["controller"] == "BC (Table II)")
    abc = next(r for r in rows if r["controller"].startswith("ABC"))
    np.testing.assert_allclose(float(bc["rms_q1_deg_p50"]), np.degrees(0.027446), rtol=1e-3)  # Table III, BC
    np.testing.assert_allclose(float(abc["rms_q2_deg_p50"]), np.degrees(5.0719e-5), rtol=1e-3)


#: the longest campaigns run in the slow set: knee-200hz (4 controllers x 2 knee scenarios x 10 plants, its own
#: 200 Hz engines), walking-speeds (6 controllers x 5 speeds x 10 plants: bench_compare's campaign, also slow),
#: knee-uncertain (the README's compare line, which tests/test_readme.py runs as written in the default set) and
#: speed-changes (its controllers two by two in tests/test_speed_walks.py's default set)
SLOW_SUITES = ("knee-200hz", "walking-speeds", "knee-uncertain", "speed-changes")
SUITES = [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW_SUITES else p
          for p in sorted((ROOT / "examples" / "suites").glob("*.toml"))]


@pytest.mark.parametrize("suite", SUITES, ids=lambda p: p.stem)
def test_every_example_suite_runs(suite, tmp_path, capsys):
    name, scenarios, seeds, controllers, unc = load_suite(suite)
    assert main(["compare", str(suite), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    rows = read(tmp_path / "o" / "summary.csv")
    assert len(rows) == len(scenarios) * len(controllers)
    assert all(int(r["runs"]) == seeds for r in rows)
    assert len(read(tmp_path / "o" / "runs.csv")) == seeds * len(rows)

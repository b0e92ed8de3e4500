"""Result and BatchResult as a user meets them: a short repr, to_pandas() with result.csv's columns and
numbers, plot(), and BatchResult.result(i) re-running one member with the batch's metrics, bit for bit."""

import io
import sys
from pathlib import Path

import numpy as np
import pytest

import kneelab
from kneelab.errors import ConfigError
from kneelab.result import BATCH_METRICS

DEG = 180.0 / np.pi
WALK = Path(__file__).resolve().parents[1] / "examples" / "scenarios" / "walk-knee-free.toml"
METRICS = ("rms_error", "max_abs_error", "rms_torque", "rms_torque_rate", "saturated_fraction", "rms_knee_error")


@pytest.fixture(scope="module")
def run():
    return kneelab.simulate(kneelab.scenarios.paper("abc").replace(duration=0.5))


@pytest.fixture(scope="module")
def walk():
    """A gait run (result.csv has its percent column) with noisy sensors."""
    return kneelab.simulate(kneelab.load_scenario(WALK).replace(duration=0.3))


def _csv_frame(result):
    """result.csv's header and numbers, read back the way a user would."""
    text = result.to_csv()
    head = text.split("\n", 1)[0].split(",")
    return head, np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2)


# ----- repr


def test_repr_is_short_and_says_what_the_run_was(run):
    text = repr(run)
    assert len(text) <= 240 and "\n" not in text
    assert "'paper-abc'" in text and "controller='adaptive-backstepping'" in text
    assert f"{len(run.t)} samples over 0.5 s" in text and ", ok," in text
    assert f"{run.rms_error[0]:.4g}" in text and f"{run.rms_torque[1]:.4g}" in text
    assert "array(" not in text


def test_repr_of_a_diverged_run_says_where():
    # open loop from 10 deg, the inverted leg falls: |qd| passes 1 rad/s within 2 s
    r = kneelab.simulate(kneelab.scenarios.paper("open-loop").replace(max_velocity=1.0), throw=False)
    assert not r.success
    text = repr(r)
    assert f"diverged at t = {r.failure_time:.6g} s" in text and ", ok," not in text and len(text) <= 240
    assert "'paper-open-loop'" in text


def test_repr_of_a_result_read_from_a_folder(run, tmp_path):
    from kneelab.metrics import summary
    import json

    (tmp_path / "result.csv").write_text(run.to_csv())
    (tmp_path / "metrics.json").write_text(json.dumps(summary(run)))
    back = kneelab.Result.from_dir(tmp_path)
    text = repr(back)
    assert text.startswith("Result(from a file, ") and len(text) <= 240 and f"{len(run.t)} samples" in text


# ----- to_pandas


@pytest.mark.parametrize("which", ["run", "walk"])
def test_to_pandas_has_result_csvs_columns_and_numbers(which, request):
    r = request.getfixturevalue(which)
    df = r.to_pandas()
    head, table = _csv_frame(r)
    assert list(df.columns) == head
    assert df.shape == table.shape
    assert np.array_equal(df.to_numpy(), table)  # a shifted or reordered column differs
    assert np.array_equal(df["t"].to_numpy(), r.t) and np.array_equal(df["q2"].to_numpy(), r.q[:, 1])
    assert np.array_equal(df["tau1"].to_numpy(), r.tau[:, 0]) and np.array_equal(df["q1_ref"].to_numpy(), r.q_ref[:, 0])
    assert list(df.index) == list(range(len(r.t)))


def test_to_pandas_names_the_extra_when_pandas_is_missing(run, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # "import pandas" raises ImportError
    with pytest.raises(ConfigError, match=r"pip install 'kneelab\[pandas\]'"):
        run.to_pandas()
    b = kneelab.simulate_batch(kneelab.scenarios.paper("bc").replace(duration=0.05), seeds=[0])
    with pytest.raises(ConfigError, match=r"BatchResult.to_pandas\(\) needs pandas.*kneelab\[pandas\]"):
        b.to_pandas()


# ----- plot


def test_plot_draws_the_angles_in_degrees_and_the_torque(run):
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    before = plt.get_fignums()
    fig = run.plot()
    assert isinstance(fig, Figure) and plt.get_fignums() == before  # not left in pyplot's list
    axes = fig.get_axes()
    assert len(axes) == 4
    top = [a for a in axes if a.get_ylabel().startswith(r"$\theta")]
    bottom = [a for a in axes if a.get_ylabel().startswith(r"$\tau")]
    assert len(top) == 2 and len(bottom) == 2
    for j, a in enumerate(sorted(top, key=lambda a: a.get_ylabel())):
        assert a.get_ylabel() == rf"$\theta_{j + 1}$ [deg]"
        q, qd = a.get_lines()
        assert np.array_equal(q.get_xdata(), run.t)
        assert np.allclose(q.get_ydata(), run.q[:, j] * DEG, rtol=0, atol=1e-12)
        assert np.allclose(qd.get_ydata(), run.q_ref[:, j] * DEG, rtol=0, atol=1e-12)
        assert "$" in q.get_label() and "$" in qd.get_label()
    for j, a in enumerate(sorted(bottom, key=lambda a: a.get_ylabel())):
        (tau,) = a.get_lines()
        assert np.array_equal(tau.get_ydata(), run.tau[:, j])
        assert a.get_xlabel() == r"$t$ [s]"
    assert "paper-abc" in fig._suptitle.get_text()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")  # headless, no pyplot
    assert buf.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_notebook_shows_the_plot_without_pyplot(run):
    """IPython shows an object with _repr_png_; a Figure made without pyplot has no other display hook."""
    import pickle

    fig = run.plot()
    png = fig._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    back = pickle.loads(pickle.dumps(fig))  # the class is importable: kneelab.result.ResultFigure
    assert type(back) is kneelab.result.ResultFigure and len(back.get_axes()) == 4


# ----- BatchResult


@pytest.fixture(scope="module")
def sweep():
    sc = kneelab.scenarios.paper("abc").replace(duration=0.5)
    gains = np.array([[11.0, 12.0, 15.0, 20.0], [5.0, 6.0, 7.0, 8.0], [20.0, 20.0, 30.0, 30.0]])
    return kneelab.simulate_batch(sc, params={"gains": gains, "gamma": np.array([765.1, 300.0, 50.0])})


@pytest.fixture(scope="module")
def monte_carlo():
    """Noisy sensors, plants drawn around the scenario's leg, and per-run seeds."""
    sc = kneelab.load_scenario(WALK).replace(duration=0.4)
    from kneelab.uncertainty import Uncertainty

    plants = Uncertainty("uniform", {"m2": 0.3, "I2": 0.2}, seed=5).draw(sc.true_plant, 4)
    return kneelab.simulate_batch(sc, plant={k: plants[k] for k in ("m2", "I2", "r2")}, seeds=np.array([3, 17, 29, 31]))


def _assert_member(b, i):
    r = b.result(i)
    assert r.success and b.success[i]
    for name in METRICS:
        assert np.array_equal(np.asarray(getattr(r, name)), np.asarray(getattr(b, name))[i]), name
    return r


def test_result_i_of_a_gain_sweep_has_its_rows_metrics(sweep):
    r1, r2 = _assert_member(sweep, 1), _assert_member(sweep, 2)
    assert np.array_equal(r1.scenario.controller.gains, [5.0, 6.0, 7.0, 8.0])
    assert np.allclose(r2.scenario.controller.gamma, [50.0, 50.0])
    assert r1.q.shape == (sweep.scenario.n_log_rows, 2)
    assert not np.array_equal(sweep.rms_error[1], sweep.rms_error[2])  # not vacuous: the members differ
    assert np.array_equal(sweep.result(-1).rms_error, sweep.rms_error[2])


def test_result_i_of_a_seeded_monte_carlo_has_its_rows_metrics(monte_carlo):
    b = monte_carlo
    r0, r3 = _assert_member(b, 0), _assert_member(b, 3)
    assert r3.scenario.seed == 31 and r3.scenario.true_plant.params.m2 == b.plant["m2"][3]
    assert r0.scenario.model.params == b.scenario.model.params  # the controller keeps the nominal model
    assert not np.array_equal(b.rms_error[0], b.rms_error[3])


def test_a_member_with_the_wrong_seed_or_plant_would_differ(monte_carlo):
    """What the test above relies on: the seed and the plant each change the metrics."""
    b = monte_carlo
    sc = b.scenario_of(3)
    other_seed = kneelab.simulate(sc.replace(seed=30))
    assert not np.array_equal(other_seed.rms_error, b.rms_error[3])
    assert not np.array_equal(kneelab.simulate(b.scenario_of(2).replace(seed=31)).rms_error, b.rms_error[3])


def test_result_i_refuses_a_run_that_is_not_there(sweep):
    for bad in (3, -4, 1.0, True, "1"):
        with pytest.raises(ConfigError, match="is not in this batch of 3 runs"):
            sweep.result(bad)


def test_a_batch_without_its_scenario_says_so(sweep):
    import dataclasses

    bare = dataclasses.replace(sweep, scenario=None, rerun=None)
    with pytest.raises(ConfigError, match="does not carry the scenario"):
        bare.result(0)


def test_batch_to_pandas_has_a_row_per_run(sweep, monte_carlo):
    df = sweep.to_pandas()
    assert len(df) == 3 and list(df["run"]) == [0, 1, 2]
    for name in BATCH_METRICS:
        assert np.array_equal(df[f"{name}_1"].to_numpy(), getattr(sweep, name)[:, 0])
        assert np.array_equal(df[f"{name}_2"].to_numpy(), getattr(sweep, name)[:, 1])
    assert np.array_equal(df["rms_knee_error"].to_numpy(), sweep.rms_knee_error)
    assert [c for c in df.columns if c.startswith("gains_")] == ["gains_1", "gains_2", "gains_3", "gains_4"]
    assert np.array_equal(df["gains_3"].to_numpy(), [15.0, 7.0, 30.0]) and np.array_equal(df["gamma"], [765.1, 300.0, 50.0])
    assert df["success"].dtype == bool and df["success"].all()
    mc = monte_carlo.to_pandas()
    assert list(mc["seed"]) == [3, 17, 29, 31] and np.array_equal(mc["plant_m2"].to_numpy(), monte_carlo.plant["m2"])
    assert list(mc.columns[:4]) == ["run", "seed", "success", "failure_time"]


def test_batch_repr_is_short(sweep, monte_carlo):
    text = repr(sweep)
    assert len(text) <= 200 and "\n" not in text and "array(" not in text
    assert "'paper-abc', 3 runs, 0 diverged, varied: gains, gamma" in text
    med = np.median(sweep.rms_error, axis=0)
    assert f"{med[0]:.4g}" in text
    assert "varied: m2, I2, r2, seeds" in repr(monte_carlo)


# ----- kneelab simulate --plot


def test_simulate_plot_writes_plot_png_beside_result_csv(tmp_path, capsys):
    from kneelab.cli import main
    from kneelab.config import scenario_to_toml

    f = tmp_path / "bc.toml"
    f.write_text(scenario_to_toml(kneelab.scenarios.paper("bc").replace(duration=0.2)))
    out = tmp_path / "run"
    assert main(["simulate", str(f), "--out", str(out), "--plot", "--quiet"]) == 0
    said = capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "plot.png", "report.html", "result.csv", "scenario.toml"]
    png = (out / "plot.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    from PIL import Image

    with Image.open(out / "plot.png") as im:
        w, h = im.size
        assert w > 600 and h > 400 and len(im.convert("L").getcolors(maxcolors=256 ** 2) or ()) > 16  # drawn, not blank
    assert said.splitlines()[-1] == f"wrote {out}/"
    assert main(["simulate", str(f), "--out", str(out), "--quiet"]) == 0  # without --plot: the old figure goes
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "report.html", "result.csv", "scenario.toml"]


def test_join_keeps_what_result_needs():
    """Chunks of one batch (kneelab.backends cuts long batches) joined: the whole batch, bit for bit,
    and any member re-runs."""
    import dataclasses

    sc = kneelab.load_scenario(WALK).replace(duration=0.2)
    kp = np.array([[11.0, 12.0, 15.0, 20.0], [9.0, 9.0, 9.0, 9.0], [14.0, 12.0, 15.0, 25.0]])
    seeds = np.array([4, 5, 6])
    whole = kneelab.simulate_batch(sc, params={"gains": kp}, seeds=seeds)
    parts = [kneelab.simulate_batch(sc, params={"gains": kp[a:b]}, seeds=seeds[a:b]) for a, b in ((0, 1), (1, 3))]
    joined = kneelab.BatchResult.join(parts)
    for f in dataclasses.fields(kneelab.BatchResult):
        a, b = getattr(whole, f.name), getattr(joined, f.name)
        if f.name in ("params", "plant"):
            assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
        elif f.name in ("scenario", "rerun"):
            assert b is getattr(parts[0], f.name)
        else:
            assert np.array_equal(a, b, equal_nan=True), f.name
    assert np.array_equal(joined.result(2).rms_error, whole.rms_error[2])
    with pytest.raises(ConfigError, match="vary different params keys"):
        kneelab.BatchResult.join([parts[0], kneelab.simulate_batch(sc, seeds=[1])])


def test_a_chunked_batch_re_runs_any_member():
    """kneelab.backends.run_batch (compare's and tune's path) joins its chunks with the scenario kept:
    result(i) of a member of a later chunk is that member's run, bit for bit."""
    import numpy as np

    import kneelab
    from kneelab.backends import run_batch

    sc = kneelab.scenarios.paper("bc").replace(duration=0.3)
    gains = np.linspace(5.0, 15.0, 24)[:, None] * np.ones(4)
    b = run_batch(sc, params={"gains": gains}, chunk_seconds=1e-9)  # the smallest chunks: several parts
    assert len(b) == 24
    r = b.result(21)
    assert float(r.rms_error[0]) == float(b.rms_error[21, 0]) and float(r.rms_error[1]) == float(b.rms_error[21, 1])
    assert np.array_equal(np.asarray(r.scenario.controller.gains), gains[21])

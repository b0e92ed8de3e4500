"""The sampled-data stability map: the limit it finds is where kneelab simulate changes its mind."""

import numpy as np
import pytest

import kneelab
from kneelab import ConfigError, stability
from kneelab.cli import main
from kneelab.stability import max_stable_factor

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scenario():
    return kneelab.scenarios.paper("abc", form="vector").replace(
        controller=kneelab.AdaptiveBackstepping((11, 12, 15, 20), gamma=(1.0, 1.0)), duration=4.0, dt=2.5e-4)


@pytest.mark.parametrize("rate", [200.0, 1000.0])
def test_the_map_agrees_with_simulate_at_0_9_and_1_1_times_the_limit(scenario, rate):
    g = max_stable_factor(scenario, rate)
    assert np.isfinite(g) and g > 0
    sc = scenario.replace(control_period=1.0 / rate)
    below = kneelab.simulate(sc.replace(controller=kneelab.AdaptiveBackstepping((11, 12, 15, 20), gamma=(0.9 * g,) * 2)), throw=False)
    above = kneelab.simulate(sc.replace(controller=kneelab.AdaptiveBackstepping((11, 12, 15, 20), gamma=(1.1 * g,) * 2)), throw=False)
    assert below.success and not above.success


def test_the_limit_scales_with_the_control_rate(scenario):
    """Forward-Euler adaptation: the gain margin is of order 1/T, so the limit is about
    proportional to the rate (measured: 123 at 1 kHz against 25 at 200 Hz on the paper's scenario)."""
    g200, g1000 = max_stable_factor(scenario, 200.0), max_stable_factor(scenario, 1000.0)
    assert 4.0 < g1000 / g200 < 6.0
    assert 100 < g1000 < 150  # the "about 125" at 1 kHz


def test_cli_writes_the_map(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text("[controller]\ntype = 'adaptive-backstepping'\ngamma = [1, 1]\n[[disturbance]]\ntype = 'constant'\n"
                 "value = [1.212, 0.5843]\n[simulation]\nduration = 2.0\n")
    assert main(["stability-map", str(p), "--rates", "200,1000", "--out", str(tmp_path / "o")]) == 0
    lines = (tmp_path / "o" / "stability.csv").read_text().splitlines()
    # the contract's two columns first, then the absolute gamma per joint (factor x the scenario's [1, 1])
    assert lines[0] == "control_rate_hz,max_stable_gamma,max_stable_gamma_link1,max_stable_gamma_link2" and len(lines) == 3
    assert all(r.split(",")[1] == r.split(",")[2] == r.split(",")[3] for r in lines[1:])
    assert (tmp_path / "o" / "stability.png").stat().st_size > 1000
    assert main(["stability-map", str(p), "--rates", "fast", "--out", str(tmp_path / "x")]) == 2
    p.write_text("[controller]\ntype = 'backstepping'\n")
    assert main(["stability-map", str(p), "--out", str(tmp_path / "y")]) == 2
    assert "adaptive" in capsys.readouterr().err


def test_the_bracket_is_stable_below_and_diverges_above_within_one_percent(scenario):
    from kneelab.stability import bracket

    lo, hi = bracket(scenario, 1000.0)
    assert lo < hi <= lo * 1.01
    sc = scenario.replace(control_period=1e-3)
    runs = [kneelab.simulate(sc.replace(controller=kneelab.AdaptiveBackstepping((11, 12, 15, 20), gamma=(f, f))), throw=False)
            for f in (lo, hi)]
    assert runs[0].success and not runs[1].success
    assert max_stable_factor(scenario, 1000.0) == lo


@pytest.mark.parametrize("rates, says", [
    ("1000", "must be a list"), (["200"], "is not a number"), ([0], "must be above 0"), ([-5.0], "must be above 0"),
    ([1000, 1000.0], "given twice"), ([], "is empty"), ([True], "is not a number"), ([2e6], "at most"),
])
def test_bad_rates_are_refused_before_any_run(scenario, rates, says):
    from kneelab.errors import ConfigError
    from kneelab.stability import stability_map

    with pytest.raises(ConfigError, match=says):
        stability_map(scenario, rates)


def test_cli_refuses_a_repeated_rate(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text("[controller]\ntype = 'adaptive-backstepping'\ngamma = [1, 1]\n[simulation]\nduration = 1.0\n")
    assert main(["stability-map", str(p), "--rates", "1000,1000", "--out", str(tmp_path / "o")]) == 2
    assert "given twice" in capsys.readouterr().err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("call, match", [
    (lambda sc: stability.max_stable_factor(sc, "200"), r"rate '200' is not a number"),
    (lambda sc: stability.max_stable_factor(sc, 0), r"rate 0 Hz must be above 0"),
    (lambda sc: stability.bracket(sc, -5), r"rate -5 Hz must be above 0"),
    (lambda sc: stability.bracket(sc, 200, precision="x"), r"precision = 'x' must be a number"),
    (lambda sc: stability.stability_map("file.toml", [200]), r"takes a kneelab Scenario, got str \(a file: kneelab.load_scenario"),
])
def test_the_python_entry_points_refuse_bad_arguments_in_one_line(call, match):
    sc = kneelab.scenarios.paper("abc", form="vector").replace(duration=0.3)
    with pytest.raises(ConfigError, match=match):
        call(sc)


def test_compare_and_tune_refuse_an_output_folder_that_is_not_a_path():
    from kneelab.compare import compare
    from kneelab.tuning.tune import tune

    for call in (lambda: compare(ROOT / "examples/suites/paper.toml", 3), lambda: tune(ROOT / "examples/tuning/paper-bc.toml", 3)):
        with pytest.raises(ConfigError, match=r"the output folder must be a path \(str or pathlib.Path\), got int '3'"):
            call()
    with pytest.raises(ConfigError, match=r"optimizers = '3' must be a name"):
        tune(ROOT / "examples/tuning/paper-bc.toml", "/nonexistent-kneelab-out", 3, 8, 1)

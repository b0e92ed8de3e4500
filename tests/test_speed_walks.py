"""Walks whose speed changes (issue 20, docs/phase.md): the speed_profile reference and its true phase
and speed, the phase- and time-referenced controllers, scoring against intent, the TOML keys and the
speed-changes suite."""

from __future__ import annotations

import math
import pickle
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kneelab
from kneelab.config import load_scenario, scenario_from_dict, scenario_to_toml
from kneelab.controllers.phase_reference import Referenced, controller_from_table
from kneelab.errors import ConfigError
from kneelab.metrics import phase_error_pct, rms_intent_knee_deg
from kneelab.phase import PhaseEKF
from kneelab.references import Gait
from kneelab.references.gait_model import fit_gait_model
from kneelab.references.walk import GRID_STEP
from kneelab.result import Result

ROOT = Path(__file__).resolve().parents[1]
MODEL = fit_gait_model()
DEG = math.pi / 180


def scenario(mode="phase", profile=(("0", "free"),), ctrl="backstepping", duration=6.0, sensors=None, **ref):
    d = {"model": {"gravity": "down", "actuated": "knee"},
         "controller": {"type": ctrl, "gains": [11, 12, 15, 20], "reference": mode},
         "reference": {"type": "gait", "speed_profile": [[float(t), v] for t, v in profile], **ref},
         "simulation": {"duration": duration, "dt": 0.001, "control_period": 0.002}}
    if sensors:
        d["sensors"] = sensors
    return scenario_from_dict(d)


# -- the reference and its truth ------------------------------------------------------------------

def test_constant_speed_phase_is_time_over_the_model_period():
    """At one speed the true phase is t / T(v) wrapped: a one-sample shift of the column fails."""
    r = kneelab.simulate(scenario("time", duration=3.0))
    T = MODEL.period("free")
    want = np.mod(r.t / T, 1.0)
    d = r.phase - want
    d -= np.round(d)
    assert np.max(np.abs(d)) < 1e-9
    shifted = np.mod((r.t - 0.001) / T, 1.0) - want
    assert np.max(np.abs(shifted - np.round(shifted))) > 1e-4
    np.testing.assert_allclose(r.speed, MODEL.speed("free"), rtol=0, atol=1e-12)


def test_profile_rate_follows_the_speed_and_speed_interpolates():
    g = Gait(speed_profile=[[0, "slow"], [4, "fast"]])
    t = np.linspace(0.0, 6.0, 3001)
    ph, v = g.truth(t)
    np.testing.assert_allclose(v, np.interp(t, [0, 4], [MODEL.speed("slow"), MODEL.speed("fast")]), atol=1e-12)
    s = np.unwrap(2 * np.pi * ph) / (2 * np.pi)
    rate = np.gradient(s, t)
    want = np.array([MODEL.rate(x) for x in v])
    np.testing.assert_allclose(rate[5:-5], want[5:-5], rtol=2e-3)
    # the intent's angles are the model's at that phase and speed
    q = np.array([g(ti).q for ti in t[::100]])
    np.testing.assert_allclose(q, MODEL.evaluate(ph[::100], v[::100]).q, atol=1e-9)


def test_kernel_derivatives_match_finite_differences():
    g = Gait(speed_profile=[[0, "slow"], [3, "very-fast"], [6, 0.8]], stride_variability=0.1, seed=4)
    for t in (0.73, 2.2, 4.41, 5.05):
        a, e = g(t), 1e-5
        b, c = g(t + e), g(t - e)
        np.testing.assert_allclose((b.q - c.q) / (2 * e), a.qd, atol=1e-5)
        np.testing.assert_allclose((b.qd - c.qd) / (2 * e), a.qdd, atol=0.05 * max(1.0, np.max(np.abs(a.qdd))))


def _strides(g, duration=50.0):
    t = np.arange(0, duration, 0.001)
    ph, _ = g.truth(t)
    heel = t[1:][np.diff(ph) < -0.5]
    return np.diff(heel)


def test_stride_variability_is_seeded_and_of_the_given_size():
    a = _strides(Gait(speed_profile=[[0, "free"]], stride_variability=0.1, seed=1))
    b = _strides(Gait(speed_profile=[[0, "free"]], stride_variability=0.1, seed=1))
    c = _strides(Gait(speed_profile=[[0, "free"]], stride_variability=0.1, seed=2))
    none = _strides(Gait(speed_profile=[[0, "free"]]))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:20], c[:20])
    assert np.std(none) < 1e-3 * np.mean(none)
    cv = np.std(a) / np.mean(a)
    assert 0.06 < cv < 0.14
    assert abs(np.median(a) - MODEL.period("free")) < 0.05 * MODEL.period("free")


def test_gait_moment_follows_the_true_phase():
    sc = load_scenario(ROOT / "examples" / "scenarios" / "walk-speed-changes.toml")
    load = sc.disturbances[0]
    stance = load.pack()[2]
    t = np.linspace(0.0, 14.0, 1401)
    ph, _ = sc.reference.truth(t)
    F2 = np.array([load(ti, (0, 0, 0, 0))[1] for ti in t])
    loaded = 100 * ph < stance
    assert np.all(F2[~loaded] == 0.0)
    assert np.mean(F2[loaded] != 0.0) > 0.95


# -- the controllers ------------------------------------------------------------------------------

def test_phase_referenced_bc_tracks_the_intent_as_well_as_the_known_period():
    """Perfect sensors, one speed: the EKF's phase gives the knee what the known period gives."""
    phase = kneelab.simulate(scenario("phase"))
    time = kneelab.simulate(scenario("time"))  # the time cycle at the profile's mean speed: the walk's own period
    a, b = rms_intent_knee_deg(phase), rms_intent_knee_deg(time)
    assert a < 0.1 and b < 0.1
    assert a < 1.5 * b
    assert phase_error_pct(phase) < 0.5


def test_time_referenced_controller_drifts_on_a_ramp():
    prof = (("0", "slow"), ("6", "fast"))
    phase = kneelab.simulate(scenario("phase", prof))
    time = kneelab.simulate(scenario("time", prof))
    intent = kneelab.simulate(scenario("intent", prof))
    assert rms_intent_knee_deg(time) > 10.0 * rms_intent_knee_deg(phase)
    assert rms_intent_knee_deg(phase) < 1.0
    assert rms_intent_knee_deg(intent) <= rms_intent_knee_deg(phase)


def test_intent_mode_is_the_plain_controller_bit_for_bit():
    """reference = "intent" feeds the inner kernel the scenario's reference: on a fixed gait cycle it is
    the plain controller, bit for bit."""
    plain = load_scenario(ROOT / "examples" / "scenarios" / "walk-knee-free.toml")
    wrapped = plain.replace(controller=controller_from_table({"type": "adaptive-backstepping", "gains": [11, 12, 15, 20],
                                                              "gamma": [10, 10], "reference": "intent"}))
    a, b = kneelab.simulate(plain), kneelab.simulate(wrapped)
    assert a.x.tobytes() == b.x.tobytes() and a.tau.tobytes() == b.tau.tobytes()


def test_the_wrapper_runs_the_phase_ekf_on_the_measured_thigh():
    """The logged phase_hat is PhaseEKF (started from the first sample, run on the logged measured thigh
    angle and velocity) predicted one control period ahead: an independent run of the estimator."""
    sens = {"position_noise": 0.0005, "encoder_counts": 16384, "velocity": "differentiated", "velocity_cutoff_hz": 40.0}
    sc = scenario("phase", (("0", "slow"), ("4", "fast")), sensors=sens, duration=4.0)
    r = kneelab.simulate(sc)
    Tc, every = sc.control_period, sc.steps_per_control
    y = r.measured[::every][:, [0, 2]]
    ekf = PhaseEKF(MODEL)
    est, _ = ekf.run(ekf.start(y[0, 0], y[0, 1]), Tc, y[1:])
    logged = r.state("phase_hat")[::every]
    rate = r.state("rate_hat")[::every]
    np.testing.assert_allclose(rate[2:], est[:-1, 1], rtol=1e-12)
    want = np.mod(est[:-1, 0] + est[:-1, 1] * Tc, 1.0)
    d = logged[2:] - want
    assert np.max(np.abs(d - np.round(d))) < 1e-12
    assert phase_error_pct(r) < 3.0


def test_a_fixed_gait_cycle_gets_the_two_state_filter():
    sc = load_scenario(ROOT / "examples" / "scenarios" / "walk-knee-free.toml")
    c = controller_from_table({"type": "adaptive-backstepping", "gains": [11, 12, 15, 20], "gamma": [10, 10], "reference": "phase"})
    s2 = sc.replace(controller=c)
    assert s2.controller.gait.fixed and s2.controller.state_names[-7:] == ("ekf0", "ekf1", "ekf2", "ekf3", "ekf4", "ekf5", "ekf_started")
    r = kneelab.simulate(s2)
    ph = np.mod(r.t / sc.reference.period, 1.0)
    d = r.state("phase_hat")[r.t > 1.0] - ph[r.t > 1.0]
    d -= np.round(d)
    assert np.sqrt(np.mean(d**2)) < 0.03


def test_wrapped_controllers_pickle_and_compare_equal():
    sc = load_scenario(ROOT / "examples" / "scenarios" / "walk-speed-changes.toml")
    c = pickle.loads(pickle.dumps(sc.controller))
    assert isinstance(c, Referenced) and c == sc.controller
    np.testing.assert_array_equal(c.engine_pack(0.002), sc.controller.engine_pack(0.002))


# -- files ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["phase", "time", "intent"])
def test_toml_round_trip(mode, tmp_path):
    text = (ROOT / "examples" / "scenarios" / "walk-speed-changes.toml").read_text()
    text = text.replace('reference = "phase"', f'reference = "{mode}"')
    if mode != "phase":
        head, _, tail = text.partition("[controller.estimator]")
        text = head + "[reference]" + tail.partition("[reference]")[2]
    p = tmp_path / "w.toml"
    p.write_text(text.replace("duration = 14.0", "duration = 2.0"))
    sc = load_scenario(p)
    out = scenario_to_toml(sc)
    again = scenario_from_dict(tomllib.loads(out), name=sc.name)
    assert scenario_to_toml(again) == out
    d = tomllib.loads(out)
    assert d["controller"]["reference"] == mode and d["reference"]["speed_profile"][1] == [2.0, "slow"]
    assert ("estimator" in d["controller"]) == (mode == "phase") and ("time_speed" in d["controller"]) == (mode == "time")
    a, b = kneelab.simulate(sc), kneelab.simulate(again)
    assert a.x.tobytes() == b.x.tobytes() and a.tau.tobytes() == b.tau.tobytes()


def test_result_files_carry_phase_and_speed(tmp_path):
    from kneelab.cli import main

    p = tmp_path / "w.toml"
    p.write_text((ROOT / "examples" / "scenarios" / "walk-speed-changes.toml").read_text().replace("duration = 14.0", "duration = 3.0"))
    for fmt in ("csv", "npz"):
        assert main(["simulate", str(p), "--out", str(tmp_path / fmt), "--format", fmt, "--quiet"]) == 0
        back = Result.from_dir(tmp_path / fmt)
        r = kneelab.simulate(load_scenario(p))
        np.testing.assert_array_equal(back.phase, r.phase)
        np.testing.assert_array_equal(back.speed, r.speed)
        np.testing.assert_array_equal(back.controller_state, r.controller_state)
    head = (tmp_path / "csv" / "result.csv").read_text().splitlines()[0].split(",")
    assert head[-2:] == ["phase", "speed"]
    import json

    m = json.loads((tmp_path / "csv" / "metrics.json").read_text())
    assert m["rms_intent_knee_deg"] == pytest.approx(np.degrees(m["rms_knee_error"]))
    assert 0 <= m["phase_error_pct"] < 5


def test_scenarios_without_a_profile_have_no_new_columns():
    r = kneelab.simulate(load_scenario(ROOT / "examples" / "scenarios" / "walk-knee-free.toml").replace(duration=0.5))
    assert r.phase is None and "phase" not in r.columns()
    assert "rms_intent_knee_deg" not in kneelab.metrics.summary(r)


BAD = [
    ({"reference": {"speed_profile": [[0, "slow"], [0, "fast"]]}}, r"reference\.speed_profile\[1\]\[0\] = 0 s does not come after"),
    ({"reference": {"speed_profile": [[2, "slow"], [1, "fast"]]}}, r"reference\.speed_profile\[1\]\[0\]"),
    ({"reference": {"speed_profile": [[0, "brisk"]]}}, r"reference\.speed_profile\[0\]\[1\] = 'brisk' is not a named speed"),
    ({"reference": {"speed_profile": [[0, -0.5]]}}, r"reference\.speed_profile\[0\]\[1\] = -0\.5 m/s is negative"),
    ({"reference": {"speed_profile": [[0, 5.0]]}}, r"reference\.speed_profile\[0\]\[1\] = 5 m/s is outside"),
    ({"reference": {"speed_profile": []}}, r"reference\.speed_profile = \[\] must be"),
    ({"reference": {"speed_profile": [[0, "free", 1]]}}, r"reference\.speed_profile\[0\] .* is not a \[t, v\] pair"),
    ({"reference": {"speed_profile": [[0, "free"]], "period": 1.0}}, r"reference\.period does not apply with speed_profile"),
    ({"reference": {"speed_profile": None, "stride_variability": 0.1}}, r"reference\.stride_variability applies with speed_profile only"),
    ({"reference": {"speed_profile": [[0, "free"]], "stride_variability": 0.5}}, r"reference\.stride_variability = 0\.5"),
    ({"controller": {"reference": "phasee"}}, r"controller\.reference = 'phasee' is not allowed"),
    ({"controller": {"reference": "time", "estimator": {}}}, r"\[controller\.estimator\] applies with reference = 'phase'"),
    ({"controller": {"reference": "phase", "estimator": {"phase_nois": 1}}}, r"unknown key controller\.estimator\.phase_nois"),
    ({"controller": {"reference": "phase", "estimator": {"rate_noise": -1}}}, r"controller\.estimator\.rate_noise = -1"),
    ({"controller": {"reference": "phase", "time_speed": 1.0}}, r"controller\.time_speed applies with reference = 'time'"),
    ({"controller": {"reference": "time", "time_speed": 1.0}, "reference": {"speed_profile": None}},
     r"controller\.time_speed applies to a gait reference with a speed_profile"),
    ({"controller": {"reference": "phase"}, "reference": {"type": "sine"}}, r"controller\.reference = 'phase' needs a reference of type"),
]


@pytest.mark.parametrize("change,match", BAD, ids=[m[:40] for _, m in BAD])
def test_bad_values_are_one_line_naming_the_key(change, match, tmp_path):
    import tomli_w

    d = {"model": {"gravity": "down", "actuated": "knee"},
         "controller": {"type": "backstepping"},
         "reference": {"type": "gait", "speed_profile": [[0, "slow"], [4, "fast"]]},
         "simulation": {"duration": 1.0}}
    for k, v in change.items():
        d[k] = {**d[k], **v} if k != "reference" or v.get("type") is None else v
    d["reference"] = {k: v for k, v in d["reference"].items() if v is not None}
    p = tmp_path / "bad.toml"
    p.write_text(tomli_w.dumps(d))
    with pytest.raises(ConfigError, match=match) as info:
        load_scenario(p)
    assert "\n" not in str(info.value)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(0.01, 5.0), st.floats(0.43, 1.73)), min_size=1, max_size=5),
       st.floats(0.0, 0.3), st.integers(0, 2**31))
def test_truth_is_a_valid_phase_and_the_profile_speed(steps, var, seed):
    t_pts = np.cumsum([a for a, _ in steps]) - steps[0][0]
    prof = [[float(t), float(v)] for t, (_, v) in zip(t_pts, steps)]
    g = Gait(speed_profile=prof, stride_variability=var, seed=seed)
    t = np.linspace(0.0, float(t_pts[-1]) + 2.0, 500)
    ph, v = g.truth(t)
    assert np.all((ph >= 0) & (ph < 1))
    vp = [b for _, b in prof]
    slope = max([abs(vp[i + 1] - vp[i]) / (t_pts[i + 1] - t_pts[i]) for i in range(len(vp) - 1)], default=0.0)
    # the table samples the profile every GRID_STEP: off by at most slope * GRID_STEP next to a point
    np.testing.assert_allclose(v, np.interp(t, t_pts, vp), atol=1e-9 + slope * GRID_STEP)
    s = np.unwrap(2 * np.pi * ph) / (2 * np.pi)
    assert np.all(np.diff(s) > 0)  # the walker's phase only advances


# -- the suite ------------------------------------------------------------------------------------

@pytest.mark.parametrize("families", [
    ("BC",),  # one controller fed both ways (four engines)
    pytest.param(("BC", "ABC", "BSMC"), marks=pytest.mark.slow),  # the whole suite (about 20 engines)
])
def test_the_speed_changes_suite_scores_against_intent(tmp_path, families):
    """The suite, shorter and with fewer seeds: the intent columns are appended, the phase error is
    given for the phase-referenced controllers only, and the time-based references drift."""
    import csv
    import tomllib

    import tomli_w

    from kneelab.cli import main
    from kneelab.compare import INTENT_COLUMNS, SUMMARY_COLUMNS

    walk = (ROOT / "examples" / "scenarios" / "walk-speed-changes.toml").read_text()
    walk = walk.replace("[[0, \"slow\"], [2, \"slow\"], [7, \"fast\"], [9, \"fast\"], [14, \"slow\"]]", "[[0, \"slow\"], [4, \"fast\"]]")
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "walk-speed-changes.toml").write_text(walk.replace("duration = 14.0", "duration = 5.0"))
    (tmp_path / "suites").mkdir()
    suite = tomllib.loads((ROOT / "examples" / "suites" / "speed-changes.toml").read_text())
    suite["suite"]["seeds"] = 2
    keep = {f"{c} {m}" for c in families for m in ("time", "phase")}
    if len(families) == 3:
        keep |= {c["label"] for c in suite["controller"]}
    suite["controller"] = [c for c in suite["controller"] if c["label"] in keep]
    (tmp_path / "suites" / "s.toml").write_text(tomli_w.dumps(suite))
    assert main(["compare", str(tmp_path / "suites" / "s.toml"), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    text = (tmp_path / "o" / "summary.csv").read_text()
    head = text.splitlines()[0].split(",")
    assert tuple(head) == SUMMARY_COLUMNS and tuple(head[-4:]) == INTENT_COLUMNS
    rows = {r["controller"]: r for r in csv.DictReader(text.splitlines())}
    assert set(rows) == keep
    for label, r in rows.items():
        assert r["rms_intent_knee_deg_p95"] != ""
        assert (r["phase_error_pct_p50"] != "") == (" phase" in label)
    for c in families:
        assert float(rows[f"{c} time"]["rms_intent_knee_deg_p50"]) > 2 * float(rows[f"{c} phase"]["rms_intent_knee_deg_p50"])
        assert float(rows[f"{c} phase"]["phase_error_pct_p95"]) < 3.0


@pytest.mark.parametrize("mode", ["phase", "time"])
def test_compiled_python_and_batch_engines_agree(mode):
    """The wrapper kernel on the interpreted engine (Python checks every index), the compiled one and
    the batch: the same bits."""
    sens = {"position_noise": 0.0005, "velocity": "differentiated", "velocity_cutoff_hz": 40.0}
    sc = scenario(mode, (("0", "slow"), ("1", "fast")), ctrl="adaptive-backstepping", sensors=sens, duration=0.4)
    a = kneelab.simulate(sc)
    b = kneelab.simulate(sc, engine="python")
    assert a.x.tobytes() == b.x.tobytes() and a.controller_state.tobytes() == b.controller_state.tobytes()
    batch = kneelab.simulate_batch(sc, seeds=[sc.seed, sc.seed])
    assert batch.rms_knee_error[0] == a.rms_knee_error and batch.rms_knee_error[1] == a.rms_knee_error


def test_a_phase_referenced_run_replays_through_the_runtime_bit_for_bit():
    """kneelab.runtime's tick-by-tick controller runs the same wrapper kernel: the same torques and states."""
    from kneelab.runtime import RuntimeController, Supervisor

    sc = load_scenario(ROOT / "examples" / "scenarios" / "walk-speed-changes.toml").replace(duration=2.0)
    r = kneelab.simulate(sc)
    transparent = Supervisor(knee_limits_rad=[-100, 100], thigh_limits_rad=[-100, 100], max_velocity_rad_s=1e9,
                             max_torque_slew_Nm_s=1e15, spike_margin_rad=1e9, stuck_ticks=100_000, max_torque_Nm=100.0)
    now = [0.0]
    ctl = RuntimeController(sc, supervisor=transparent, clock=lambda: now[0])
    ks = np.arange(0, len(r.t), sc.steps_per_control)
    out, states = [], []
    for k in ks:
        now[0] = r.t[k]
        out.append(ctl.step(r.t[k], r.measured[k, :2], r.measured[k, 2:]))
        states.append(ctl.controller_state)
    assert np.array_equal(np.array(out)[:, 1], r.tau[ks][:, 1])
    assert np.array_equal(np.array(states)[:-1], r.controller_state[ks[1:]])


# -- the phase reference behind the supervisor, with faults, and in tune ---------------------------

@pytest.mark.parametrize("fault", ["stuck", "spike"])
def test_a_phase_referenced_controller_behind_the_supervisor_detects_faults_without_false_alarms(fault):
    """The fault examples with the knee fed the gait model at the EKF's phase: the fault is detected
    (within the bound tests/test_sil.py holds the time-based runs to), no false alarm before it, the
    safe mode takes over and the torque stays within the limit."""
    from kneelab.runtime.sil import simulate_sil

    exp = kneelab.load_experiment(ROOT / "examples" / "faults" / f"{fault}.toml")
    ctrl = wrap_phase(exp.scenario.controller)
    exp = exp.replace(controller=ctrl)
    assert isinstance(exp.scenario.controller, Referenced) and exp.scenario.controller.reference == "phase"
    run = simulate_sil(exp)
    fm = run.fault_metrics
    assert fm["faults_injected"] == 1 and fm["faults_detected"] == 1 and fm["false_alarms"] == 0, run.events
    f = exp.faults[0]
    bound = {"stuck": 30, "spike": 0}[fault] * exp.scenario.control_period + 1e-12
    assert fm["detection_latency_s"][0] <= bound
    assert run.events[0].kind == fault and run.events[0].t >= f.time - 1e-12
    assert any(e.action == "safe-mode" for e in run.events)
    s = run.result
    assert np.all(np.isfinite(s.tau[:, 1])) and np.all(np.abs(s.tau[:, 1]) <= exp.scenario.torque_limit)
    # before the fault the estimate has locked on: it tracks the true phase of the fixed cycle
    T = exp.scenario.reference.period
    hat = s.controller_state[:, list(exp.scenario.controller.state_names).index("phase_hat")]
    before = (s.t > T) & (s.t < f.time - 0.01)
    d = hat[before] - np.mod(s.t[before] + exp.scenario.control_period, T) / T
    assert np.max(np.abs(d - np.round(d))) < 0.03


def wrap_phase(ctrl):
    from kneelab.controllers.phase_reference import wrap

    return wrap(ctrl, "phase")


def test_tune_keeps_the_phase_reference_and_its_best_replays(tmp_path):
    """A tuning file whose controller is phase-referenced: the batch evaluates the wrapper (a logged
    cost that one simulate of best.toml reproduces), and best.toml keeps reference = "phase" and the
    estimator's table."""
    from kneelab.tuning.tune import tune

    walk = (ROOT / "examples" / "scenarios" / "walk-speed-changes.toml").read_text()
    walk = walk.replace("[[0, \"slow\"], [2, \"slow\"], [7, \"fast\"], [9, \"fast\"], [14, \"slow\"]]", "[[0, \"slow\"], [2, \"fast\"]]")
    (tmp_path / "walk.toml").write_text(walk.replace("duration = 14.0", "duration = 2.5"))
    suite = tmp_path / "suite.toml"
    suite.write_text('[suite]\nscenarios = ["walk.toml"]\nseeds = 1\n'
                     '[[controller]]\ntype = "backstepping"\ngains = [11, 12, 15, 20]\nreference = "phase"\n'
                     '[controller.estimator]\nphase_noise = 0.05\n'
                     '[tuning]\nbounds = { c3 = [5.0, 40.0], c4 = [5.0, 40.0] }\npopsize = 4\n'
                     '[tuning.cost]\ntracking = 1.0\n')
    out = tune(suite, tmp_path / "o", optimizers="random", budget=4, seeds=1)
    best = kneelab.load_experiment(tmp_path / "o" / "best.toml")
    c = best.scenario.controller
    assert isinstance(c, Referenced) and c.reference == "phase" and c.estimator.phase_noise == 0.05
    assert [float(g) for g in c.gains[2:]] == [out["best"]["gains"]["c3"], out["best"]["gains"]["c4"]]
    from kneelab.seeds import child_seeds

    sc = best.scenario
    r = kneelab.simulate(sc.replace(seed=int(child_seeds(sc.seed, 1, 0)[0])))  # tune's one sensor draw (docs/tuning.md)
    assert r.success
    assert out["training"]["tracking"][0] == pytest.approx(_tracking(r), rel=1e-9)
    assert out["training"]["tracking"][0] != pytest.approx(_tracking(kneelab.simulate(sc)), rel=1e-4)  # the draw matters


def _tracking(r):
    """The tuning cost's tracking part of one run (docs/tuning.md): the RMS of both joints' errors, summed."""
    e = r.q - r.q_ref
    return float(np.sum(np.sqrt(np.mean(e ** 2, axis=0))))

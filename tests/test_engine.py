"""The simulator against an independent plain-numpy simulator, sampling and logging, divergence,
sensors, seeds, model mismatch, batch runs."""

import numpy as np
import pytest
from reference_sim import dist_numpy, ref_numpy, replay_numpy, simulate_numpy

import kneelab
from kneelab import ConfigError, Scenario, SimulationError, TwoLinkLeg
from kneelab.controllers import AdaptiveBackstepping, Backstepping, ComputedTorque
from kneelab.disturbances import Constant, Sine as SineLoad, Step
from kneelab.references import MinimumJerk, Sine

CASES = {
    "paper-bc": lambda: kneelab.scenarios.paper("bc").replace(duration=3.0),
    "paper-abc": lambda: kneelab.scenarios.paper("abc").replace(duration=3.0),
    "paper-abc-vector": lambda: kneelab.scenarios.paper("abc", form="vector").replace(duration=3.0),
    # control period 2 dt: F^ must advance by the control period, not by dt
    "abc-vector-lyapunov-2ms": lambda: kneelab.scenarios.paper("abc", form="vector").replace(
        controller=AdaptiveBackstepping((11, 12, 15, 20), gamma=(100, 20)), control_period=2e-3, duration=2.0),
    # a fast time-varying load: the disturbance must be evaluated at the RK4 stage times
    "bc-per-link-saturating": lambda: kneelab.scenarios.paper("bc").replace(
        torque_limit=6.0, disturbances=(Constant((4.0, -2.0)), SineLoad((3.0, 1.0), (1.5, 3.0))), duration=2.0),
    # minimum jerk with T != 1: its acceleration is divided by T^2
    "abc-per-link-lyapunov-minjerk-down": lambda: Scenario(
        model=TwoLinkLeg(gravity="down"), controller=AdaptiveBackstepping(form="per-link", gamma=(200, 40)),
        reference=MinimumJerk(start=(0, 0), end=(0.4, -0.6), duration=0.7, t0=0.3),
        disturbances=(Step((2.0, 1.0), (0.5, 1.0)),), duration=2.0, initial_state=(0.05, -0.05, 0.0, 0.0)),
    "bc-vector-saturating-both": lambda: kneelab.scenarios.paper("bc", form="vector").replace(
        torque_limit=2.0, duration=1.0, initial_state=(0.3, -0.3, 0.0, 0.0)),
    "computed-torque-mismatch": lambda: kneelab.scenarios.paper("bc").replace(
        controller=ComputedTorque(), plant=TwoLinkLeg(kneelab.LegParams.paper().replace(m2=2.9, I2=0.04)), duration=2.0),
}


@pytest.fixture(scope="module")
def runs():
    return {name: (kneelab.simulate(f(), throw=False), simulate_numpy(f())) for name, f in CASES.items()}


@pytest.mark.parametrize("name", sorted(CASES))
def test_engine_agrees_with_the_independent_numpy_simulator(runs, name):
    r, ref = runs[name]
    assert len(r.t) == len(ref["t"])
    np.testing.assert_array_equal(r.t, ref["t"])
    # identical algorithm, independent code: only round-off differs
    assert np.max(np.abs(r.x - ref["x"])) < 1e-10
    np.testing.assert_allclose(r.tau, ref["tau"], rtol=0, atol=1e-8)
    if r.state_names:
        np.testing.assert_allclose(r.controller_state, ref["state"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", sorted(CASES))
def test_logged_torques_replayed_through_the_numpy_plant_give_the_logged_states(runs, name):
    r, _ = runs[name]
    sc = r.scenario
    # one RK4 step of the numpy plant from each logged state with that row's torque gives the
    # next logged state (step by step, so that the open-loop unstable leg cannot amplify
    # round-off); a torque or load shifted by one sample moves it by ~dt^2 |d tau| / M >> 1e-12
    for k in range(0, len(r.t) - 1, 7):
        x = replay_numpy(sc.true_plant, sc.disturbances, r.x[k], r.tau[k:k + 2], sc.dt, t0=r.t[k])
        assert np.max(np.abs(x[1] - r.x[k + 1])) < 1e-12
    for k in (0, len(r.t) // 2, len(r.t) - 1):  # the logged load and reference are those of t[k]
        np.testing.assert_allclose(r.disturbance[k], dist_numpy(sc.disturbances, r.t[k]), atol=1e-14)
        q, qd, _ = ref_numpy(sc.reference, r.t[k])
        np.testing.assert_allclose(np.concatenate([r.q_ref[k], r.qd_ref[k]]), np.concatenate([q, qd]), atol=1e-14)


def test_logged_estimate_is_the_one_in_force():
    """Row k holds the F^ the torque at t_k used: recomputed from the logged e2 with the paper's
    law, F^_{k+1} = F^_k - gamma T e2_k. A log one sample late (or early) breaks this."""
    r = kneelab.simulate(kneelab.scenarios.paper("abc").replace(duration=1.0))
    c = r.scenario.controller
    K1 = np.array([c.gains[0], c.gains[2]])
    e2 = r.qd - r.qd_ref + K1 * r.error
    Fhat = np.zeros_like(e2)
    for k in range(1, len(r.t)):
        Fhat[k] = Fhat[k - 1] - c.gamma * 1e-3 * e2[k - 1]
    np.testing.assert_allclose(r.estimate, Fhat, rtol=0, atol=1e-12)
    assert np.max(np.abs(Fhat[1:] - Fhat[:-1])) > 1e-4  # it moves: a shift would show


@pytest.mark.parametrize("ref", [Sine(amplitude=(0.3, -0.2), frequency=(0.7, 1.3), phase=(0.1, 2.0), offset=(0.2, -0.5)),
                                 MinimumJerk(start=(0.1, -0.2), end=(0.5, -0.9), duration=0.7, t0=0.2)])
def test_reference_derivatives_are_consistent(ref):
    """qd is the derivative of q and qdd of qd (central differences, error O(h^2))."""
    h = 1e-5
    for t in np.linspace(0.013, 1.19, 41):  # not on the minimum jerk's kinks (its jerk jumps there)
        a, b, c = ref(t - h), ref(t), ref(t + h)
        np.testing.assert_allclose((c.q - a.q) / (2 * h), b.qd, atol=1e-6)
        np.testing.assert_allclose((c.qd - a.qd) / (2 * h), b.qdd, atol=1e-4)


def test_saturating_scenarios_do_saturate(runs):
    r, _ = runs["bc-per-link-saturating"]
    assert 0 < kneelab.metrics.saturated_fraction(r)[0] < 1
    assert np.max(np.abs(r.tau)) <= 6.0
    r, _ = runs["bc-vector-saturating-both"]
    assert np.all(kneelab.metrics.saturated_fraction(r) > 0)


def test_same_scenario_gives_the_same_bits():
    sc = kneelab.scenarios.paper("abc")
    a, b = kneelab.simulate(sc), kneelab.simulate(sc)
    assert a.q.tobytes() == b.q.tobytes() and a.tau.tobytes() == b.tau.tobytes()


def test_interpreted_engine_runs_the_same_loop():
    sc = kneelab.scenarios.paper("abc").replace(duration=0.3)
    a, b = kneelab.simulate(sc), kneelab.simulate(sc, engine="python")
    assert b.engine == "python"
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-13)


def test_torque_is_held_between_control_samples():
    sc = kneelab.scenarios.paper("abc").replace(dt=5e-4, control_period=2e-3, duration=1.0)
    r = kneelab.simulate(sc)
    blocks = r.tau[:-1].reshape(-1, 4, 2)
    assert np.all(blocks == blocks[:, :1, :])
    assert np.any(np.diff(blocks[:, 0, 0]) != 0)
    est = r.estimate[:-1].reshape(-1, 4, 2)  # the estimate is updated once per sample too
    assert np.all(est == est[:, :1, :])


@pytest.mark.parametrize("cp,dt", [(1.5e-3, 1e-3), (1e-4, 1e-3), (2.5e-3, 1e-3)])
def test_control_period_must_be_a_multiple_of_dt(cp, dt):
    with pytest.raises(ConfigError, match="not an integer multiple"):
        kneelab.scenarios.paper("bc").replace(control_period=cp, dt=dt)


def test_log_every_keeps_every_kth_row_and_metrics_over_every_sample():
    sc = kneelab.scenarios.paper("abc").replace(duration=2.0)
    full = kneelab.simulate(sc)
    thin = kneelab.simulate(sc.replace(log_every=10))
    assert len(thin.t) == 201
    np.testing.assert_array_equal(thin.x, full.x[::10])
    np.testing.assert_array_equal(thin.controller_state, full.controller_state[::10])
    for m in (kneelab.metrics.rms_error, kneelab.metrics.max_abs_error, kneelab.metrics.rms_torque,
              kneelab.metrics.rms_torque_rate, kneelab.metrics.saturated_fraction):
        np.testing.assert_array_equal(m(thin), m(full))
    # with every sample logged the engine's sums equal the statistics of the arrays
    np.testing.assert_allclose(kneelab.metrics.rms_error(full), np.sqrt(np.mean(full.error**2, axis=0)), rtol=1e-12)
    np.testing.assert_allclose(kneelab.metrics.max_abs_error(full), np.max(np.abs(full.error), axis=0), rtol=0)
    np.testing.assert_allclose(kneelab.metrics.rms_torque(full), np.sqrt(np.mean(full.tau**2, axis=0)), rtol=1e-12)
    knee = full.error[:, 0] - full.error[:, 1]
    np.testing.assert_allclose(kneelab.metrics.rms_knee_error(full), np.sqrt(np.mean(knee**2)), rtol=1e-12)
    assert kneelab.metrics.rms_knee_error(thin) == kneelab.metrics.rms_knee_error(full)
    rate = np.diff(full.tau, axis=0) / sc.control_period
    np.testing.assert_allclose(kneelab.metrics.rms_torque_rate(full), np.sqrt(np.mean(rate**2, axis=0)), rtol=1e-12)


def test_divergence_is_reported_with_time_and_state():
    sc = kneelab.scenarios.paper("open-loop").replace(max_velocity=3.0)
    with pytest.raises(SimulationError, match=r"diverged at t = [0-9.]+ s .*\|qd\| > 3 rad/s.*x = \[") as info:
        kneelab.simulate(sc)
    r = info.value.result
    assert not r.success and r.failure_time > 0
    assert np.all(np.isfinite(r.q)) and np.all(np.abs(r.qd) <= 3.0)
    assert np.max(np.abs(r.failure_state[2:])) > 3.0
    assert r.t[-1] < r.failure_time
    r2 = kneelab.simulate(sc, throw=False)
    assert r2.message == r.message and not r2.success


def test_divergence_to_nan_is_caught():
    sc = kneelab.scenarios.paper("bc").replace(controller=Backstepping(form="vector"), torque_limit=1e300,
                                               duration=1.0, disturbances=(Step(1e308, 0.5),))
    r = kneelab.simulate(sc, throw=False)
    assert not r.success and "non-finite" in r.message
    assert np.all(np.isfinite(r.x)) and 0.49 < r.failure_time <= 0.502


def test_model_mismatch_needs_the_plant_and_model_to_differ():
    heavy = TwoLinkLeg(kneelab.LegParams.paper().replace(m2=3.0))
    base = kneelab.scenarios.paper("bc", form="vector")
    matched = kneelab.simulate(base.replace(model=heavy))
    assert matched.scenario.controller.model == heavy
    mismatched = kneelab.simulate(base.replace(plant=heavy))
    assert mismatched.scenario.controller.model == TwoLinkLeg() and mismatched.scenario.true_plant == heavy
    # a controller that underestimates the shank's weight lets it sag: link 2's error grows
    assert kneelab.metrics.rms_error(mismatched)[1] > 1.5 * kneelab.metrics.rms_error(matched)[1]


def test_replacing_the_model_rebinds_only_a_controller_without_its_own_model():
    heavy = TwoLinkLeg(kneelab.LegParams.paper().replace(m2=3.0))
    sc = kneelab.scenarios.paper("bc").replace(model=heavy)
    assert sc.controller.model == heavy
    nominal = TwoLinkLeg()
    own = kneelab.scenarios.paper("bc").replace(controller=Backstepping(model=nominal)).replace(model=heavy)
    assert own.controller.model == nominal and own.model == heavy


def test_plant_must_share_gravity_and_actuation():
    with pytest.raises(ConfigError, match="gravity_convention"):
        Scenario(plant=TwoLinkLeg(gravity="down"))
    with pytest.raises(ConfigError, match="actuated"):
        Scenario(plant=TwoLinkLeg(actuated="knee"))


# -- sensors and seeds ------------------------------------------------------------------------------
NOISY = kneelab.Sensors(position_noise=(1e-3, 2e-3), velocity="measured", velocity_noise=(0.01, 0.02))


def test_sensor_noise_is_the_documented_stream():
    """Per control sample: position noise joint 1, 2, then velocity noise joint 1, 2, drawn from
    the run's stream seeded with seed32(seed): numpy's SFC64 from that state and its ziggurat
    normals (Generator.standard_normal) give the same numbers (to the tables' round-off)."""
    sc = kneelab.scenarios.paper("bc").replace(sensors=NOISY, seed=7, duration=0.5)
    r = kneelab.simulate(sc)
    from kneelab.engine.rng import stream
    from kneelab.scenario import seed32

    bg = np.random.SFC64()
    state = bg.state
    state["state"]["state"] = stream(seed32(7))
    bg.state = state
    z = np.random.Generator(bg).standard_normal((len(r.t), 4))
    noise = (r.measured - r.x) / np.array([1e-3, 2e-3, 0.01, 0.02])
    np.testing.assert_allclose(noise, z, atol=1e-9)
    # one sample late (or early) would not match
    assert np.max(np.abs(noise[1:] - z[:-1])) > 1.0


SENSOR_SETTINGS = [
    dict(),
    dict(position_noise=(1e-3, 2e-3)),
    dict(encoder_counts=4096),
    dict(position_noise=1e-3, encoder_counts=4096, velocity="differentiated", velocity_cutoff_hz=(30.0, 60.0)),
    dict(velocity="measured", velocity_noise=(0.01, 0.0)),
    dict(position_noise=(0.0, 1e-3), velocity="measured"),
    dict(velocity="differentiated"),
    dict(velocity="measured"),  # no noise: the true velocity, the same kernel as perfect sensors
    dict(encoder_counts=4096, velocity="differentiated"),
]


@pytest.mark.parametrize("settings", SENSOR_SETTINGS)
def test_the_engines_sensor_kernel_gives_sensor_kernels_numbers(settings):
    """Sensors.engine_kernel() fixes sensor_kernel's switches for a model that draws nothing
    (specialised_kernel) and is sensor_kernel for one that draws: over 200 samples from random
    states, the same y, the same sensor state and the same draws from the stream (the stream's
    words after the samples) as sensor_kernel, bit for bit."""
    from kneelab.engine.rng import stream
    from kneelab.sensors import sensor_kernel

    sens = kneelab.Sensors(**settings)
    fast = sens.engine_kernel()
    assert (fast is sensor_kernel) == sens.random
    assert (fast is kneelab.sensors.perfect_kernel) == sens.perfect
    p = sens.engine_pack(1e-3)
    xs = np.random.default_rng(4).normal(scale=(0.5, 0.5, 3.0, 3.0), size=(200, 4))
    out = []
    for k in (sensor_kernel, fast):
        s, rng, ys = sens.initial_state(xs[0]), stream(11), []
        for i, x in enumerate(xs):
            ys.append(k(p, s, rng, i * 1e-3, tuple(x), 1e-3))
        out.append((np.array(ys).tobytes(), s.tobytes(), rng.tobytes()))
    assert out[0] == out[1]


def test_same_seed_same_bits_other_seed_other_noise():
    sc = kneelab.scenarios.paper("abc").replace(sensors=NOISY, duration=1.0)
    a, b, c = kneelab.simulate(sc), kneelab.simulate(sc), kneelab.simulate(sc.replace(seed=1))
    assert a.x.tobytes() == b.x.tobytes() and a.measured.tobytes() == b.measured.tobytes()
    assert not np.array_equal(a.x, c.x)


def test_quantization_rounds_to_the_nearest_count():
    counts = 4096
    sc = kneelab.scenarios.paper("bc").replace(sensors=kneelab.Sensors(encoder_counts=counts), duration=0.5)
    r = kneelab.simulate(sc)
    step = 2 * np.pi / counts
    k = r.measured[:, :2] / step
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    assert np.max(np.abs(r.measured[:, :2] - r.q)) <= step / 2 + 1e-15
    assert np.max(np.abs(r.measured[:, :2] - r.q)) > 0.3 * step


def test_differentiated_velocity_is_the_filtered_backward_difference():
    fc, T = 20.0, 1e-3
    sc = kneelab.scenarios.paper("bc").replace(sensors=kneelab.Sensors(velocity="differentiated", velocity_cutoff_hz=fc),
                                               duration=1.0)
    r = kneelab.simulate(sc)
    a = 1 - np.exp(-2 * np.pi * fc * T)
    v = r.qd[0].copy()
    expect = [v.copy()]
    for k in range(1, len(r.t)):
        v = v + a * ((r.q[k] - r.q[k - 1]) / T - v)
        expect.append(v.copy())
    np.testing.assert_allclose(r.measured[:, 2:], np.array(expect), atol=1e-10)
    # a first-order filter lags a 1 rad/s sine by about 1/(2 pi fc) s: visibly, but boundedly
    lag = np.max(np.abs(r.measured[100:, 2:] - r.qd[100:]))
    assert 0.5 * 0.5 / (2 * np.pi * fc) < lag < 2 * 0.5 / (2 * np.pi * fc)


def test_controllers_see_the_measurement_not_the_state():
    clean = kneelab.scenarios.paper("bc").replace(duration=1.0)
    noisy = clean.replace(sensors=kneelab.Sensors(position_noise=1e-2))
    assert not np.array_equal(kneelab.simulate(clean).tau, kneelab.simulate(noisy).tau)


# -- batch -------------------------------------------------------------------------------------------
def test_batch_matches_single_runs():
    sc = kneelab.scenarios.paper("abc").replace(duration=2.0)
    gains = np.array([[11, 12, 15, 20], [5, 6, 7, 8], [20, 20, 20, 20.0]])
    gamma = np.array([[765.1, 989.0], [300, 300], [100, 50.0]])
    b = kneelab.simulate_batch(sc, params={"gains": gains, "gamma": gamma}, plant={"m2": [2.23, 2.5, 2.0]})
    for i in range(3):
        c = AdaptiveBackstepping(gains[i], gamma=gamma[i], adaptive_law="paper", form="per-link")
        plant = TwoLinkLeg(kneelab.LegParams.paper().replace(m2=[2.23, 2.5, 2.0][i]))
        r = kneelab.simulate(sc.replace(controller=c, plant=plant))
        np.testing.assert_array_equal(b.rms_error[i], kneelab.metrics.rms_error(r))
        np.testing.assert_array_equal(b.rms_torque_rate[i], kneelab.metrics.rms_torque_rate(r))
        np.testing.assert_array_equal(b.saturated_fraction[i], kneelab.metrics.saturated_fraction(r))
    assert b.success.all() and b.status == ["ok"] * 3


def test_batch_seeds_are_the_documented_child_seeds():
    sc = kneelab.scenarios.paper("bc").replace(sensors=NOISY, duration=1.0, seed=3)
    b = kneelab.simulate_batch(sc, seeds=None, params={"gains": np.full((3, 4), 9.0)})
    expect = np.random.SeedSequence(3).generate_state(3, np.uint32)
    np.testing.assert_array_equal(b.seeds, expect)
    for i in range(3):
        r = kneelab.simulate(sc.replace(seed=int(b.seeds[i])))
        np.testing.assert_array_equal(b.rms_error[i], kneelab.metrics.rms_error(r))
    assert len(set(map(tuple, b.rms_error))) == 3


def test_batch_records_diverging_runs():
    sc = kneelab.scenarios.paper("abc").replace(duration=3.0)
    b = kneelab.simulate_batch(sc, params={"gamma": [[765.1, 989.0], [5000, 5000.0]]})
    assert b.success.tolist() == [True, False] and b.n_diverged == 1
    assert np.isnan(b.failure_time[0]) and 0 < b.failure_time[1] < 3.0
    assert np.all(np.isnan(b.rms_error[1])) and np.all(np.isfinite(b.rms_error[0]))
    assert b.status[1].startswith("diverged at t = ")


@pytest.mark.parametrize("params,plant,match", [
    ({"gains": [[9, 9, 9]]}, None, "shape"),
    ({"gains": [[9, -9, 9, 9]]}, None, "> 0"),
    ({"form": ["vector"]}, None, "not numeric"),
    ({"nope": [1.0]}, None, "no key 'nope'"),
    (None, {"m2": [-1.0]}, "m2"),
    (None, {"r2": [0.5]}, "r2 exceeds L2"),
    (None, {"mass": [1.0]}, "no parameter 'mass'"),
    ({"gains": np.ones((2, 4))}, {"m2": [1.0, 2.0, 3.0]}, "same first dimension"),
])
def test_batch_rejects_bad_input(params, plant, match):
    with pytest.raises(ConfigError, match=match):
        kneelab.simulate_batch(kneelab.scenarios.paper("bc"), params=params, plant=plant)


def test_simulate_needs_a_scenario():
    with pytest.raises(ConfigError, match="load_scenario"):
        kneelab.simulate("examples/scenarios/paper-bc.toml")


def test_a_run_in_chunks_gives_the_same_bits(monkeypatch):
    """Long runs are taken in chunks (for progress and Ctrl-C): the carried state, held torque,
    measurement, controller state in force and random stream must make that invisible."""
    sc = kneelab.scenarios.paper("abc", form="vector").replace(
        controller=AdaptiveBackstepping(gamma=(10, 10)), duration=3.0,
        sensors=kneelab.Sensors(position_noise=1e-3, velocity="differentiated", encoder_counts=8192))
    whole = kneelab.simulate(sc)
    monkeypatch.setattr(kneelab.engine, "CHUNK_STEPS", 777)
    chunked = kneelab.simulate(sc)
    for name in ("x", "tau", "controller_state", "measured", "disturbance"):
        assert getattr(whole, name).tobytes() == getattr(chunked, name).tobytes(), name
    assert whole.stats["rms_error"].tobytes() == chunked.stats["rms_error"].tobytes()


def test_a_reused_log_block_never_aliases_a_live_result():
    """simulate() writes into the scenario's previous log block only when nothing holds it."""
    import threading

    sc = kneelab.scenarios.paper("abc").replace(duration=0.3)
    a = kneelab.simulate(sc)
    qa = a.q.copy()
    b = kneelab.simulate(sc)  # a is alive: another block
    assert a.q.base is not b.q.base and np.array_equal(a.q, qa)
    q = b.q
    del b
    c = kneelab.simulate(sc)  # a view of b is alive: another block
    assert c.q.base is not q.base and np.array_equal(q, qa)
    del c, q
    d = kneelab.simulate(sc)
    blk = id(d.q.base)
    del d
    assert id(kneelab.simulate(sc).q.base) == blk  # nothing held it: reused, same numbers
    out = []

    def go():
        for _ in range(10):
            out.append(kneelab.simulate(sc))

    threads = [threading.Thread(target=go) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len({id(r.q.base) for r in out}) == len(out)
    assert all(r.x.tobytes() == a.x.tobytes() for r in out)


def test_batch_restores_the_callers_parallel_chunksize():
    """simulate_batch hands out runs one at a time per thread and then puts numba's setting back."""
    import numba

    old = numba.set_parallel_chunksize(3)
    try:
        sc = kneelab.scenarios.paper("bc").replace(duration=0.05)
        b = kneelab.simulate_batch(sc, seeds=np.arange(4))
        assert numba.get_parallel_chunksize() == 3
        assert b.rms_error.tobytes() == np.tile(kneelab.simulate(sc).stats["rms_error"], (4, 1)).tobytes()
    finally:
        numba.set_parallel_chunksize(old)


_BATCH_OVERLOAD_SCRIPT = """
import numpy as np
import kneelab
from kneelab.engine import _engine, _run_signature, engine_module

sc = kneelab.scenarios.paper("bc").replace(duration=0.05, sensors=kneelab.Sensors(position_noise=1e-3), seed=5)
b = kneelab.simulate_batch(sc, seeds=[1, 2])
p, mod = _engine(sc)
assert list(mod.run.overloads) == [_run_signature(sc, p)], list(mod.run.overloads)
r = kneelab.simulate(sc.replace(seed=2))
assert b.rms_error[1].tobytes() == np.asarray(r.stats["rms_error"]).tobytes()
print("one batch overload")
"""


def test_batch_calls_the_run_overload_loaded_before_it(tmp_path):
    """simulate_batch loads run() for the arguments batch passes it before batch itself, so that
    batch's call resolves to that code in every process (engine._load_batch_run). In a process that
    compiles the engine from scratch (a new cache folder), batch then finds exactly that overload:
    a signature that differs from the one batch types (a constant typed as a literal, a shifted
    index) would make batch compile a second one, and cached processes would run batch's relinked
    copy of the loop."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, KNEELAB_CACHE_DIR=str(tmp_path))
    p = subprocess.run([sys.executable, "-c", _BATCH_OVERLOAD_SCRIPT], capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "one batch overload" in p.stdout

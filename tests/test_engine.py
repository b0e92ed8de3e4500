"""The simulator: compiled vs reference engine, sampling, divergence, user controllers, batch."""

import numpy as np
import pytest

import kneelab
from kneelab import ConfigError, ControlOutput, Scenario, SimulationError, TwoLinkLeg
from kneelab.controllers import AdaptiveBackstepping, Backstepping
from kneelab.disturbances import Constant, Sine as SineLoad, Step
from kneelab.engine import simulate_batch
from kneelab.references import MinimumJerk, Sine

EXTRA = {
    "abc-vector-lyapunov-2ms": lambda: kneelab.scenarios.paper("abc", form="vector").replace(
        controller=AdaptiveBackstepping((11, 12, 15, 20), gamma=(100, 20)), control_period=2e-3, duration=3.0),
    "bc-per-link-saturating": lambda: kneelab.scenarios.paper("bc").replace(
        torque_limit=6.0, disturbances=(Constant((4.0, -2.0)), SineLoad((3.0, 1.0), (1.5, 3.0))), duration=3.0),
    "abc-per-link-lyapunov-minjerk-down": lambda: Scenario(
        model=TwoLinkLeg(gravity="down"), controller=AdaptiveBackstepping(form="per-link", gamma=(200, 40)),
        reference=MinimumJerk(start=(0, 0), end=(0.4, -0.6), duration=0.7, t0=0.3),
        disturbances=(Step((2.0, 1.0), (0.5, 1.0)),), duration=2.0, initial_state=(0.05, -0.05, 0.0, 0.0)),
    "bc-vector-saturating-both": lambda: kneelab.scenarios.paper("bc", form="vector").replace(
        torque_limit=2.0, duration=2.0, initial_state=(0.3, -0.3, 0.0, 0.0)),
}
ALL = {**kneelab.scenarios.REGISTRY, **EXTRA}


@pytest.mark.parametrize("name", sorted(ALL))
def test_compiled_and_python_engines_agree(name):
    sc = ALL[name]()
    if name == "paper-open-loop":  # chaotic: agreement only before the fall amplifies round-off
        sc = sc.replace(duration=0.5)
    a = kneelab.simulate(sc, engine="compiled", throw=False)
    b = kneelab.simulate(sc, engine="python", throw=False)
    assert a.engine == "compiled" and b.engine == "python"
    assert a.success == b.success and len(a.t) == len(b.t)
    np.testing.assert_array_equal(a.t, b.t)
    assert np.max(np.abs(a.q - b.q)) < 1e-12
    assert np.max(np.abs(a.qd - b.qd)) < 1e-9
    np.testing.assert_allclose(a.tau, b.tau, atol=1e-8)
    np.testing.assert_allclose(a.controller_state, b.controller_state, atol=1e-8)
    np.testing.assert_allclose(a.disturbance, b.disturbance, atol=1e-14)
    np.testing.assert_allclose(a.q_ref, b.q_ref, atol=1e-14)


def test_saturating_scenarios_do_saturate():
    r = kneelab.simulate(EXTRA["bc-per-link-saturating"]())
    assert 0 < kneelab.metrics.saturated_fraction(r)[0] < 1
    assert np.max(np.abs(r.tau)) <= 6.0
    r = kneelab.simulate(EXTRA["bc-vector-saturating-both"](), throw=False)
    assert np.all(kneelab.metrics.saturated_fraction(r) > 0)


def test_same_scenario_gives_the_same_bits():
    sc = kneelab.scenarios.paper("abc")
    a, b = kneelab.simulate(sc), kneelab.simulate(sc)
    assert a.q.tobytes() == b.q.tobytes() and a.tau.tobytes() == b.tau.tobytes()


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


class Broken:
    """A user controller that starts returning NaN at t = 0.5 s."""

    def initial_state(self):
        return np.zeros(0)

    def step(self, t, x, ref, state, period):
        return ControlOutput(np.full(2, np.nan) if t >= 0.5 else np.zeros(2), state)


def test_divergence_to_nan_is_caught():
    sc = kneelab.scenarios.paper("bc").replace(controller=Broken(), torque_limit=1e300, duration=1.0,
                                               model=TwoLinkLeg(gravity="down"))
    r = kneelab.simulate(sc, throw=False)
    assert not r.success and "non-finite" in r.message and "t = 0.501 s" in r.message
    assert np.all(np.isfinite(r.x)) and len(r.t) == 501


def _example_controller():
    """The user-written PD + gravity compensation controller of examples/custom_controller.py."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "custom_controller.py"
    spec = importlib.util.spec_from_file_location("custom_controller", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.GravityCompPD


def test_user_written_controller_runs_in_the_python_engine():
    leg = TwoLinkLeg()
    sc = Scenario(model=leg, controller=_example_controller()(leg), reference=Sine(amplitude=0.0, offset=(0.1, -0.1)),
                  duration=3.0, initial_state=(0.0, 0.0, 0.0, 0.0))
    r = kneelab.simulate(sc)
    assert r.engine == "python"
    np.testing.assert_allclose(r.q[-1], [0.1, -0.1], atol=1e-6)
    with pytest.raises(ConfigError, match="engine='python'"):
        kneelab.simulate(sc, engine="compiled")


def test_user_written_disturbance_depending_on_state():
    viscous = lambda t, x: 0.5 * x[2:]  # noqa: E731  (a damper resisting the motion)
    base = kneelab.scenarios.paper("bc").replace(duration=2.0)
    r = kneelab.simulate(base.replace(disturbances=(viscous,)))
    assert r.engine == "python"
    np.testing.assert_allclose(r.disturbance, 0.5 * r.qd, atol=1e-15)


def test_batch_matches_single_runs():
    sc = kneelab.scenarios.paper("abc").replace(duration=2.0)
    gains = np.array([[11, 12, 15, 20], [5, 6, 7, 8], [20, 20, 20, 20.0]])
    gamma = np.array([[765.1, 989.0], [300, 300], [100, 50.0]])
    rms, ok = simulate_batch(sc, gains, gamma)
    for i in range(3):
        c = AdaptiveBackstepping(gains[i], gamma=gamma[i], adaptive_law="paper", form="per-link")
        r = kneelab.simulate(sc.replace(controller=c))
        np.testing.assert_allclose(rms[i], kneelab.metrics.rms_error(r), rtol=1e-12)
    assert ok.all()


def test_batch_marks_diverging_runs_with_infinite_cost():
    sc = kneelab.scenarios.paper("abc").replace(duration=3.0)
    rms, ok = simulate_batch(sc, np.array([[11, 12, 15, 20.0], [11, 12, 15, 20.0]]), np.array([[765.1, 989.0], [5000, 5000.0]]))
    assert ok.tolist() == [True, False]
    assert np.all(np.isinf(rms[1])) and np.all(np.isfinite(rms[0]))


def test_batch_rejects_bad_gains():
    sc = kneelab.scenarios.paper("bc")
    with pytest.raises(ConfigError, match="gains"):
        simulate_batch(sc, np.array([[9, 9, 9]]))
    with pytest.raises(ConfigError, match="gains"):
        simulate_batch(sc, np.array([[9, -9, 9, 9]]))


def test_reference_kernels_match_python():
    rng = np.random.default_rng(3)
    from kneelab.engine._compiled import dist_eval, ref_eval
    from kneelab.disturbances import compiled_rows

    refs = [Sine(amplitude=(0.3, -0.2), frequency=(0.7, 1.3), phase=(0.1, 2.0), offset=(0.2, -0.5)),
            MinimumJerk(start=(0.1, -0.2), end=(0.5, -0.9), duration=0.8, t0=0.2)]
    loads = (Constant((1.0, -2.0)), SineLoad((0.5, 0.2), (2.0, 3.0), (0.3, 0.0)), Step((3.0, 4.0), (0.5, 0.9)))
    rows = compiled_rows(loads)
    for t in rng.uniform(0, 1.5, 200):
        for ref in refs:
            kind, rp = ref.compiled_spec()
            got = ref_eval(kind, rp, t)
            r = ref(t)
            np.testing.assert_allclose(got, [*r.q, *r.qd, *r.qdd], rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(dist_eval(rows, t), kneelab.disturbances.total(loads, t, None), atol=1e-14)


def test_replacing_the_plant_rebinds_only_a_controller_without_its_own_model():
    heavy = TwoLinkLeg(kneelab.LegParams.paper().replace(m2=3.0))
    sc = kneelab.scenarios.paper("bc").replace(model=heavy)
    assert sc.controller.model == heavy  # it took the plant as nominal, so it takes the new plant
    nominal = TwoLinkLeg()
    own = kneelab.scenarios.paper("bc").replace(controller=Backstepping(model=nominal)).replace(model=heavy)
    assert own.controller.model == nominal and own.model == heavy  # model mismatch is kept


def test_model_mismatch_changes_the_result():
    heavy = TwoLinkLeg(kneelab.LegParams.paper().replace(m2=3.0))
    matched = kneelab.simulate(kneelab.scenarios.paper("bc", form="vector").replace(model=heavy))
    mismatched = kneelab.simulate(kneelab.scenarios.paper("bc", form="vector").replace(
        controller=Backstepping((9, 9, 9, 9), model=TwoLinkLeg()), model=heavy))
    e_m, e_x = kneelab.metrics.rms_error(matched), kneelab.metrics.rms_error(mismatched)
    # a controller that underestimates the shank's weight lets it sag: link 2's error doubles
    assert e_x[1] > 1.5 * e_m[1]


class Mutating:
    """Breaks the protocol by writing into the state it is given."""

    def initial_state(self):
        return np.zeros(2)

    def step(self, t, x, ref, state, period):
        state += 1.0
        return ControlOutput(np.zeros(2), state)


def test_a_controller_that_mutates_its_input_state_is_stopped():
    sc = kneelab.scenarios.paper("bc").replace(controller=Mutating(), duration=0.1)
    with pytest.raises(ValueError, match="read-only"):
        kneelab.simulate(sc)


def test_simulate_needs_a_scenario():
    with pytest.raises(ConfigError, match="load_scenario"):
        kneelab.simulate("examples/scenarios/paper-bc.toml")

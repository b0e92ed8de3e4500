"""Tests that fail on one-line mutants of the physics and the algorithms that the rest of the suite
let through (issue 17's list): each names the mutant it kills."""

import numpy as np
import pytest

import kneelab
from kneelab.controllers.pid import _pid_joint
from kneelab.uncertainty import Uncertainty

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_pid_anti_windup_stops_integrating_only_when_the_error_pushes_further_into_saturation():
    """Kills ``tau * e < 0``: saturated at +100 with e > 0 the integrator holds; with e < 0 (the
    error pulls back out of saturation) it integrates; unsaturated it always integrates."""
    kw = dict(kp=0.0, ki=1.0, kd=0.0, a=1.0, ed=0.0, D=0.0, Tc=1e-3, g=0.0, lim=100.0)
    tau, I, _ = _pid_joint(e=1.0, I=200.0, **kw)
    assert tau == 200.0 and I == 200.0
    _, I, _ = _pid_joint(e=-1.0, I=200.0, **kw)
    assert I == 200.0 - 1e-3
    _, I, _ = _pid_joint(e=1.0, I=50.0, **kw)
    assert I == 50.0 + 1e-3


def test_pid_integrator_stays_bounded_while_saturated_in_closed_loop():
    """The same in a run: a 5 N m limit the paper's sine cannot be tracked within; the integrator
    of a joint held at its limit by the error does not wind up."""
    sc = kneelab.scenarios.paper("bc").replace(controller=kneelab.PID(), torque_limit=5.0, duration=4.0)
    r = kneelab.simulate(sc, throw=False)
    assert r.saturated_fraction.max() > 0.3
    I = np.column_stack([r.state("I1"), r.state("I2")])
    assert np.max(np.abs(I)) < 1.0  # rad s: 1790 N m/(rad s) x 1 rad s = 1790 N m would be windup


def test_bsmc_observer_sees_the_applied_not_the_commanded_torque():
    """Kills feeding the observer the unsaturated torque: under a 5 N m limit that saturates most of
    the run, the estimate stays at the true constant disturbance (1.212, 0.5843) N m."""
    sc = kneelab.scenarios.paper("bc").replace(controller=kneelab.BacksteppingSlidingMode(), torque_limit=5.0, duration=4.0)
    r = kneelab.simulate(sc, throw=False)
    assert r.saturated_fraction.max() > 0.5
    assert np.all(np.max(np.abs(r.estimate), axis=0) < 3 * np.array([1.212, 0.5843]))
    np.testing.assert_allclose(r.estimate[-1], [1.212, 0.5843], rtol=0.05)


def test_plant_scale_multiplies_the_models_value(tmp_path):
    """Kills ``[plant] scale`` dividing: scale.m2 = 2 is twice the model's shank mass."""
    p = tmp_path / "s.toml"
    p.write_text("[controller]\ntype = 'backstepping'\n[plant.scale]\nm2 = 2.0\nI2 = 0.5\n")
    sc = kneelab.load_scenario(p)
    nominal = kneelab.LegParams.paper()
    assert sc.true_plant.params.m2 == 2.0 * nominal.m2 and sc.true_plant.params.I2 == 0.5 * nominal.I2
    assert sc.model.params.m2 == nominal.m2


@pytest.mark.parametrize("distribution", ["uniform", "normal"])
def test_uncertainty_draws_are_centred_on_the_nominal_plant(distribution):
    """Kills ``uniform(0, 1)`` for ``uniform(-1, 1)`` (every plant heavier): the factors of 4000
    draws have mean 1 within 4 standard errors and fall on both sides; the uniform ones fill +-s."""
    s, n = 0.2, 4000
    plants = Uncertainty(distribution, {"m2": s}, seed=11).draw(kneelab.TwoLinkLeg(), n)
    f = plants["m2"] / kneelab.LegParams.paper().m2
    sd = s / np.sqrt(3) if distribution == "uniform" else s
    assert abs(f.mean() - 1.0) < 4 * sd / np.sqrt(n)
    assert f.min() < 1.0 < f.max()
    if distribution == "uniform":
        assert f.min() < 1 - 0.95 * s and f.max() > 1 + 0.95 * s and np.all(np.abs(f - 1) <= s)


def test_compare_summary_percentiles_are_the_runs_percentiles(tmp_path):
    """Kills p95 computed as p50: summary.csv's p50 and p95 are numpy's percentiles of runs.csv."""
    import csv

    from kneelab.compare import compare

    scen = tmp_path / "a.toml"
    scen.write_text((ROOT / "examples" / "scenarios" / "paper-bc.toml").read_text().replace("duration = 10.0", "duration = 1.0"))
    suite = tmp_path / "suite.toml"
    suite.write_text('[suite]\nscenarios = ["a.toml"]\nseeds = 12\n[[controller]]\ntype = "backstepping"\n'
                     '[uncertainty]\nm1 = 0.3\nm2 = 0.3\nseed = 2\n')
    compare(suite, tmp_path / "o")
    runs = list(csv.DictReader((tmp_path / "o" / "runs.csv").open()))
    summary = next(csv.DictReader((tmp_path / "o" / "summary.csv").open()))
    x = np.array([float(r["rms_q1_deg"]) for r in runs])
    assert len(x) == 12 and np.ptp(x) > 0
    assert float(summary["rms_q1_deg_p50"]) == pytest.approx(np.percentile(x, 50), rel=1e-5)  # the CSVs hold 6 digits
    assert float(summary["rms_q1_deg_p95"]) == pytest.approx(np.percentile(x, 95), rel=1e-5)
    assert float(summary["rms_q1_deg_p95"]) > float(summary["rms_q1_deg_p50"])


def test_knee_only_rk4_takes_the_wearer_load_at_each_stage_time():
    """Kills the knee-only step's last RK4 stage taking the stance load at ``t + h`` instead of
    ``t + dt`` (``engine/loop_template.py``): one RK4 step of the shank's equation written here in numpy
    (M22 qdd2 = tau2 - F2(t) - n2 - M12 qdd1, the thigh on the reference), from each logged state
    with the logged knee torque and the load evaluated at the stage times, gives the next logged
    knee state to round-off. Shifting one stage's load time by h moves it by about dt h |dF/dt| / M22."""
    from kneelab.disturbances.gait_moment import gait_moment_kernel

    sc = kneelab.load_scenario(ROOT / "examples/scenarios/walk-knee-free.toml").replace(duration=1.0)
    r = kneelab.simulate(sc)
    plant, dt = sc.true_plant, sc.dt
    (load,) = sc.disturbances
    pl, ref, pr = load.pack(), type(sc.reference).kernel, sc.reference.pack()

    def f(t, z, tau2):
        rq = np.asarray(ref(pr, t), dtype=float)
        q, qd = np.array([rq[0], z[0]]), np.array([rq[2], z[1]])
        M, n = plant.mass_matrix(q), plant.bias(q, qd)
        F2 = gait_moment_kernel.py_func(pl, t, None)[1]
        return np.array([z[1], (tau2 - F2 - n[1] - M[1, 0] * rq[4]) / M[1, 1]])

    moving = 0
    for k in range(0, len(r.t) - 1, 5):
        t, z, tau2 = r.t[k], np.array([r.q[k, 1], r.qd[k, 1]]), r.tau[k, 1]
        k1 = f(t, z, tau2)
        k2 = f(t + dt / 2, z + dt / 2 * k1, tau2)
        k3 = f(t + dt / 2, z + dt / 2 * k2, tau2)
        k4 = f(t + dt, z + dt * k3, tau2)
        z1 = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        assert np.max(np.abs(z1 - [r.q[k + 1, 1], r.qd[k + 1, 1]])) < 1e-11, (k, t)
        moving += gait_moment_kernel.py_func(pl, t + dt, None)[1] != gait_moment_kernel.py_func(pl, t + dt / 2, None)[1]
    assert moving > 50  # the load changes within a step on most of the stance: a shifted stage would show

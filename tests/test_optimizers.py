"""kneelab.tuning.optimizers: the ask/tell optimizers on [0, 1]^d (bat, gwo, de, cmaes, random)."""

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kneelab.errors import ConfigError
from kneelab.tuning import (
    OPTIMIZERS,
    StateError,
    BatAlgorithm,
    GreyWolf,
    make_optimizer,
    minimize,
    optimizer_from_state,
    state_from_json,
    state_to_json,
)

NAMES = ["bat", "gwo", "de", "cmaes", "random"]
SMART = ["bat", "gwo", "de", "cmaes"]

# ---------------------------------------------------------------------------------------------
# benchmark functions on [0, 1]^5, optimum shifted off the centre and off the diagonal

D = 5
OPT = np.array([0.3, 0.62, 0.41, 0.27, 0.71])


def sphere(X):
    return np.sum((X - OPT) ** 2, axis=1)


def rosenbrock(X):
    Z = 1.0 + 4.0 * (X - OPT)  # minimum 0 at X = OPT (Z = 1)
    return np.sum(100.0 * (Z[:, 1:] - Z[:, :-1] ** 2) ** 2 + (1.0 - Z[:, :-1]) ** 2, axis=1)


def rastrigin(X):
    Z = 10.24 * (X - OPT)  # about 10 local minima per axis in the box
    return 10.0 * D + np.sum(Z * Z - 10.0 * np.cos(2.0 * np.pi * Z), axis=1)


FUNCTIONS = {"sphere": sphere, "rosenbrock": rosenbrock, "rastrigin": rastrigin}
BUDGET, POP, SEEDS = 3000, 20, range(7)


def test_benchmark_optimum_is_off_centre():
    for fn in FUNCTIONS.values():
        assert fn(OPT[None])[0] == pytest.approx(0.0, abs=1e-12)
        for corner in (np.full((1, D), 0.5), np.zeros((1, D)), np.ones((1, D))):
            assert fn(corner)[0] > 0.1  # far above what the optimizers reach (see below)


@pytest.fixture(scope="module")
def medians():
    """Median best cost over SEEDS, same budget and popsize for every optimizer."""
    out = {}
    for fname, fn in FUNCTIONS.items():
        for name in NAMES:
            out[fname, name] = float(np.median([minimize(fn, D, name, POP, BUDGET, s)[1] for s in SEEDS]))
    return out


# Measured (d=5, budget 3000, popsize 20): over 30 seeds the bat algorithm's median best on Rastrigin
# is 21.06 against random search's 21.35 (50 % of bat runs below random's median): it does not
# genuinely beat random search there (it collapses onto the first local minimum it finds), so that
# pair is not asserted; with these 7 seeds it happens to be 18.2 vs 21.2.
NOT_BETTER_THAN_RANDOM = {("rastrigin", "bat")}


@pytest.mark.parametrize("fname, name", [(f, n) for f in FUNCTIONS for n in SMART if (f, n) not in NOT_BETTER_THAN_RANDOM])
def test_beats_random_search(medians, fname, name):
    assert medians[fname, name] < medians[fname, "random"], (fname, name, medians)


def test_easy_functions_are_solved_well(medians):
    # far better than random, not just better: guards against a barely-working optimizer
    for name in SMART:
        assert medians["sphere", name] < 1e-2 * medians["sphere", "random"], name
    for name in ("de", "cmaes"):
        assert medians["rosenbrock", name] < 0.1 * medians["rosenbrock", "random"], name


# ---------------------------------------------------------------------------------------------
# helpers


def run(opt, fn, record=None):
    """Drive opt to the end; return the best-so-far history (one entry per evaluation)."""
    hist = []
    best = math.inf
    while not opt.done:
        X = opt.ask()
        if record is not None:
            record.append(X.copy())
        f = fn(X)
        opt.tell(X, f)
        for v in np.where(np.isnan(f), np.inf, f):
            best = min(best, v)
            hist.append(best)
    return np.array(hist)


# ---------------------------------------------------------------------------------------------
# grey wolf


def test_gwo_a_decreases_linearly_from_2_to_0():
    opt = GreyWolf(3, 10, 205, seed=0)  # T = 20 full generations and a remainder of 5
    assert opt.n_iterations == 20
    a = [opt.a]
    while not opt.done:
        X = opt.ask()
        opt.tell(X, sphere3(X))
        a.append(opt.a)
    assert a[0] == 2.0
    assert a[5] == pytest.approx(1.5)
    assert a[10] == pytest.approx(1.0)
    assert a[15] == pytest.approx(0.5)
    assert a[20] == 0.0 and a[21] == 0.0  # the remainder generation does not go negative
    assert np.allclose(np.diff(a[:21]), -0.1)


def sphere3(X):
    return np.sum((X - 0.3) ** 2, axis=1)


def test_gwo_leader_demotion():
    opt = GreyWolf(2, 4, 100, seed=1)
    X0 = opt.ask()
    opt.tell(X0, np.array([5.0, 3.0, 4.0, 10.0]))
    assert np.array_equal(opt.alpha[0], X0[1]) and opt.alpha[1] == 3.0
    assert np.array_equal(opt.beta[0], X0[2]) and opt.beta[1] == 4.0
    assert np.array_equal(opt.delta[0], X0[0]) and opt.delta[1] == 5.0
    X1 = opt.ask()
    opt.tell(X1, np.array([100.0, 100.0, 1.0, 100.0]))  # a new best arrives
    assert np.array_equal(opt.alpha[0], X1[2]) and opt.alpha[1] == 1.0
    assert np.array_equal(opt.beta[0], X0[1]) and opt.beta[1] == 3.0  # the old alpha
    assert np.array_equal(opt.delta[0], X0[2]) and opt.delta[1] == 4.0  # the old beta
    X2 = opt.ask()
    opt.tell(X2, np.array([2.0, 100.0, 100.0, 100.0]))  # lands between alpha and beta
    assert opt.alpha[1] == 1.0 and np.array_equal(opt.beta[0], X2[0]) and opt.beta[1] == 2.0
    assert np.array_equal(opt.delta[0], X0[1]) and opt.delta[1] == 3.0
    assert opt.best_f == 1.0 and np.array_equal(opt.best_x, X1[2])


def test_gwo_two_improvements_in_one_generation_rank_properly():
    opt = GreyWolf(2, 4, 100, seed=2)
    X0 = opt.ask()
    opt.tell(X0, np.array([5.0, 6.0, 7.0, 8.0]))
    X1 = opt.ask()
    opt.tell(X1, np.array([2.0, 1.0, 9.0, 9.0]))
    assert list(opt.leader_f) == [1.0, 2.0, 5.0]
    assert np.array_equal(opt.leader_x, np.stack([X1[1], X1[0], X0[0]]))


def test_gwo_step_is_the_papers_update_on_a_seeded_step():
    """One move recomputed wolf by wolf from the paper's equations (3.1)-(3.7), with the same
    random numbers (drawn in the optimizer's documented order: r1 for the three leaders, then r2):
    A = 2 a r1 - a, C = 2 r2, D = |C X_p - X|, X_j = X_p - A D, X(t+1) = (X_1 + X_2 + X_3) / 3."""
    opt = GreyWolf(3, 6, 60, seed=4)
    X0 = opt.ask()
    opt.tell(X0, sphere3(X0))
    X1 = opt.ask()
    opt.tell(X1, sphere3(X1) + 0.05)
    a = opt.a
    assert 0 < a < 2
    rng = np.random.default_rng()
    rng.bit_generator.state = opt.rng.bit_generator.state
    r1 = rng.random((3, 6, 3))
    r2 = rng.random((3, 6, 3))
    expect = np.empty((6, 3))
    for i in range(6):
        moves = []
        for j in range(3):
            L = opt.leader_x[j]
            A = 2.0 * a * r1[j, i] - a
            C = 2.0 * r2[j, i]
            D = np.abs(C * L - opt.positions[i])
            moves.append(L - A * D)
        expect[i] = np.clip((moves[0] + moves[1] + moves[2]) / 3.0, 0.0, 1.0)
    got = opt.ask()
    assert np.allclose(got, expect, rtol=0, atol=1e-15)


def test_gwo_c_is_uniform_on_0_2():
    """Draw-order free: every leader at 0.5, every wolf at 0 and a = 0.5, so each coordinate moves to
    0.5 - mean_j(A_j C_j) / 2 with A ~ U(-a, a) and C ~ U(0, 2) independent: mean 0.5 and variance
    (1/3) (1/4) (a^2/3) E[C^2], E[C^2] = 4/3 (C = r2 would give 1/3, a quarter of it)."""
    n, d = 400, 50
    opt = GreyWolf(d, n, 4 * n, seed=11)  # T = 4 generations: a = 2 - 2 * 3/4 = 0.5 at t = 3
    state = opt.get_state()
    state.update(iteration=3, n_evals=3 * n, best_x={"dtype": "float64", "shape": [d], "data": [0.5] * d}, best_f=0.0)
    state["algo"]["positions"]["data"] = [0.0] * (n * d)
    state["algo"]["leader_x"]["data"] = [0.5] * (3 * d)
    state["algo"]["leader_f"]["data"] = [0.0, 0.0, 0.0]
    state["algo"]["leader_set"]["data"] = [True, True, True]
    opt.set_state(state)
    assert opt.a == 0.5
    X = opt.ask()
    assert np.all((X > 0.0) & (X < 1.0))  # nothing clipped
    expected = (1 / 3) * 0.25 * (0.5**2 / 3) * (4 / 3)
    assert abs(X.mean() - 0.5) < 0.01
    assert X.var() == pytest.approx(expected, rel=0.1)
    dev = np.abs(X - 0.5).max()
    assert 0.25 < dev <= 0.5 * 2.0 * 0.5  # |A C| / 2 <= a * 2 / 2; above a * 1 / 2 only if C exceeds 1


# ---------------------------------------------------------------------------------------------
# bat


def _bat_after_init(n=12, seed=3, A0=1.0):
    opt = BatAlgorithm(3, n, 40 * n, seed=seed, A0=A0)
    X = opt.ask()
    opt.tell(X, np.zeros(n))  # every bat has cost 0
    return opt


def test_bat_acceptance_updates_loudness_and_pulse_rate():
    opt = _bat_after_init()
    a, g, r0 = opt.opts["alpha"], opt.opts["gamma"], opt.opts["r0"]
    assert np.all(opt.loudness == 1.0) and np.all(opt.pulse_rate == 0.0)
    # generation t=1, every candidate improves; rand < A_i = 1 always, so every move is accepted
    X = opt.ask()
    opt.tell(X, np.full(12, -1.0))
    assert np.allclose(opt.loudness, a)
    assert np.allclose(opt.pulse_rate, r0 * (1 - np.exp(-g * 1)))
    assert np.array_equal(opt.positions, X) and np.all(opt.fitness == -1.0)
    # later generations: each improving bat is accepted iff rand < A_i
    accepted_any = rejected_any = False
    for t in range(2, 8):
        A_before, r_before, P_before = opt.loudness.copy(), opt.pulse_rate.copy(), opt.positions.copy()
        X = opt.ask()
        opt.tell(X, np.full(12, -float(t)))
        moved = np.all(opt.positions == X, axis=1) & np.any(P_before != X, axis=1)
        for i in range(12):
            if moved[i]:
                accepted_any = True
                assert opt.loudness[i] == pytest.approx(a * A_before[i])
                assert opt.pulse_rate[i] == pytest.approx(r0 * (1 - np.exp(-g * t)))
                assert opt.pulse_rate[i] > r_before[i]
                assert opt.loudness[i] < A_before[i]
            else:
                rejected_any = True
                assert opt.loudness[i] == A_before[i] and opt.pulse_rate[i] == r_before[i]
                assert np.array_equal(opt.positions[i], P_before[i])
    assert accepted_any and rejected_any


def test_bat_worse_candidates_are_never_accepted():
    opt = _bat_after_init()
    P = opt.positions.copy()
    for _ in range(5):
        X = opt.ask()
        opt.tell(X, np.full(12, 1.0))
    assert np.array_equal(opt.positions, P) and np.all(opt.loudness == 1.0) and np.all(opt.pulse_rate == 0.0)


def test_bat_silent_bats_never_accept():
    # Yang: accept iff rand < A_i. With A_i = 0 nothing is ever accepted, however good the move;
    # the reversed rule of niapy (random() > A) would accept every improvement here.
    opt = _bat_after_init(A0=0.0)
    P = opt.positions.copy()
    for t in range(1, 10):
        X = opt.ask()
        opt.tell(X, np.full(12, -float(t)))
    assert np.array_equal(opt.positions, P)
    assert np.all(opt.fitness == 0.0) and np.all(opt.loudness == 0.0) and np.all(opt.pulse_rate == 0.0)
    # ... but the attractor x* still follows the best evaluated point
    assert opt.f_star == -9.0 and opt.best_f == -9.0


def test_bat_global_best_is_updated_even_without_acceptance():
    opt = _bat_after_init()
    opt.loudness[:] = 0.0
    X = opt.ask()
    f = np.full(12, 1.0)
    f[4] = -3.0
    opt.tell(X, f)
    assert np.array_equal(opt.x_star, X[4]) and opt.f_star == -3.0
    assert np.array_equal(opt.best_x, X[4])


# ---------------------------------------------------------------------------------------------
# budget, bounds, determinism


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(NAMES), dim=st.integers(1, 4), popsize=st.integers(4, 13), extra=st.integers(0, 40),
       seed=st.integers(0, 2**32))
def test_budget_is_exact_and_points_in_box(name, dim, popsize, extra, seed):
    budget = popsize + extra
    opt = make_optimizer(name, dim, popsize, budget, seed)
    total = 0
    while not opt.done:
        X = opt.ask()
        assert X.ndim == 2 and X.shape[1] == dim and 1 <= X.shape[0] <= popsize
        assert np.all(X >= 0.0) and np.all(X <= 1.0)
        total += X.shape[0]
        opt.tell(X, sphere3(X))
    assert total == budget == opt.n_evals
    with pytest.raises(RuntimeError):
        opt.ask()


@pytest.mark.parametrize("name", NAMES)
def test_one_dimension(name):  # cma 4.6 itself crashes in 1-D once sigma hits its cap
    x, f, _ = minimize(lambda X: (X[:, 0] - 0.3) ** 2, 1, name, 6, 300, 0)
    assert x.shape == (1,) and f < 1e-3


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_bits_different_seed_different(name):
    def asks(seed):
        rec = []
        opt = make_optimizer(name, 4, 8, 203, seed)
        hist = run(opt, rastrigin4, rec)
        return rec, hist, opt.best_x

    a, b, c = asks(11), asks(11), asks(12)
    assert len(a[0]) == len(b[0])
    assert all(x.tobytes() == y.tobytes() for x, y in zip(a[0], b[0]))
    assert a[1].tobytes() == b[1].tobytes() and a[2].tobytes() == b[2].tobytes()
    assert not np.array_equal(a[0][0], c[0][0])
    assert not np.array_equal(a[0][-1], c[0][-1])


def rastrigin4(X):
    Z = 10.24 * (X - 0.37)
    return 10.0 * X.shape[1] + np.sum(Z * Z - 10.0 * np.cos(2.0 * np.pi * Z), axis=1)


@pytest.mark.parametrize("name", NAMES)
def test_global_numpy_random_state_neither_used_nor_disturbed(name):
    def go(disturb):
        rec = []
        opt = make_optimizer(name, 3, 6, 120, 5)
        while not opt.done:
            if disturb:
                np.random.seed(int(disturb.integers(2**31)))
                np.random.random(int(disturb.integers(1, 50)))
            before = np.random.get_state()
            X = opt.ask()
            rec.append(X)
            opt.tell(X, sphere3(X))
            after = np.random.get_state()
            assert before[1].tobytes() == after[1].tobytes() and before[2] == after[2]
        return rec

    ref = go(None)
    other = go(np.random.default_rng(99))
    assert all(x.tobytes() == y.tobytes() for x, y in zip(ref, other))


# ---------------------------------------------------------------------------------------------
# resume


@pytest.mark.parametrize("name", NAMES)
def test_resume_after_any_tell_is_bit_identical(name):
    dim, pop, budget, seed = 3, 10, 95, 7  # 10 generations, the last one truncated to 5
    ref_asks = []
    ref_opt = make_optimizer(name, dim, pop, budget, seed)
    ref_hist = run(ref_opt, rastrigin4, ref_asks)
    assert len(ref_asks) == 10 and ref_asks[-1].shape == (5, dim)
    for k in range(len(ref_asks)):
        opt = make_optimizer(name, dim, pop, budget, seed)
        hist = []
        best = math.inf
        for _ in range(k):
            X = opt.ask()
            f = rastrigin4(X)
            opt.tell(X, f)
            for v in f:
                best = min(best, v)
                hist.append(best)
        state = pickle.loads(pickle.dumps(opt.get_state()))
        if k == 3:
            state = state_from_json(state_to_json(state))
        del opt
        fresh = make_optimizer(name, dim, pop, budget, seed=12345)  # a different seed: the state must win
        fresh.set_state(state)
        rest = []
        tail = run(fresh, rastrigin4, rest)
        assert all(x.tobytes() == y.tobytes() for x, y in zip(rest, ref_asks[k:])) and len(rest) == 10 - k
        full = np.concatenate([np.array(hist), np.minimum(best, tail)])
        assert full.tobytes() == ref_hist.tobytes()
        assert fresh.best_x.tobytes() == ref_opt.best_x.tobytes() and fresh.best_f == ref_opt.best_f
        assert fresh.n_evals == budget


@pytest.mark.parametrize("name", NAMES)
def test_state_is_a_snapshot_and_resumes_via_optimizer_from_state(name):
    opt = make_optimizer(name, 2, 6, 60, 3)
    for _ in range(3):
        X = opt.ask()
        opt.tell(X, sphere3(X))
    state = opt.get_state()
    blob = pickle.dumps(state)
    X = opt.ask()
    opt.tell(X, sphere3(X))  # advancing opt must not change the snapshot
    assert pickle.dumps(state) == blob
    again = optimizer_from_state(pickle.loads(blob))
    assert type(again) is OPTIMIZERS[name]
    Y = again.ask()
    assert Y.tobytes() == X.tobytes()


def test_state_of_another_optimizer_is_refused():
    state = make_optimizer("de", 2, 6, 60, 3).get_state()
    with pytest.raises(ConfigError, match="'de'"):
        make_optimizer("gwo", 2, 6, 60, 3).set_state(state)


# ---------------------------------------------------------------------------------------------
# inf / nan costs


def nasty(X):
    f = sphere3(X)
    f[X[:, 0] > 0.6] = np.nan
    f[X[:, 1] > 0.7] = np.inf
    f[X[:, 2] < 0.1] = 1e300  # a large finite penalty
    return f


@pytest.mark.parametrize("name", NAMES)
def test_inf_and_nan_costs(name):
    opt = make_optimizer(name, 3, 8, 400, 0)
    seen = []
    while not opt.done:
        X = opt.ask()
        f = nasty(X)
        if opt.iteration == 0:
            f[:] = np.nan  # a whole generation of failures first
            f[-1] = np.inf
        opt.tell(X, f)
        seen.append(f)
    seen = np.concatenate(seen)
    finite = seen[np.isfinite(seen)]
    assert finite.size > 0
    assert np.isfinite(opt.best_f) and opt.best_f == finite.min()
    assert np.isfinite(nasty(opt.best_x[None])[0])


@pytest.mark.parametrize("name", NAMES)
def test_all_costs_nan(name):
    opt = make_optimizer(name, 2, 5, 53, 0)
    while not opt.done:
        X = opt.ask()
        opt.tell(X, np.full(X.shape[0], np.nan))
    assert opt.best_f == math.inf and opt.best_x.shape == (2,)


def test_inf_never_beats_finite():
    opt = make_optimizer("random", 2, 4, 8, 0)
    X = opt.ask()
    opt.tell(X, [np.inf, 3.0, np.nan, np.inf])
    assert opt.best_f == 3.0 and np.array_equal(opt.best_x, X[1])
    X = opt.ask()
    opt.tell(X, [np.nan, np.inf, np.inf, np.nan])
    assert opt.best_f == 3.0


# ---------------------------------------------------------------------------------------------
# protocol and input errors


def test_protocol_errors():
    opt = make_optimizer("de", 2, 5, 20, 0)
    with pytest.raises(RuntimeError, match="without a pending ask"):
        opt.tell(np.zeros((5, 2)), np.zeros(5))
    X = opt.ask()
    with pytest.raises(RuntimeError, match="twice"):
        opt.ask()
    with pytest.raises(ConfigError, match=r"shape \(5,\)"):
        opt.tell(X, np.zeros(4))
    with pytest.raises(ConfigError, match="ask"):
        opt.tell(X + 0.01, np.zeros(5))
    opt.tell(X, np.zeros(5))  # still usable after refused tells


@pytest.mark.parametrize("args, match", [
    (("nelder", 3, 30, 300, 0), r"unknown optimizer 'nelder'; choose one of: bat, cmaes, de, gwo, random"),
    (("gwo", 3, 30, 10, 0), r"budget 10 is below one population of 30; raise --budget to at least 30"),
    (("de", 0, 30, 300, 0), r"dim 0 is below the minimum of 1"),
    (("de", 3, 3, 300, 0), r"popsize 3 is below the minimum of 4 for de.*raise --popsize to at least 4"),
    (("gwo", 3, 2, 300, 0), r"popsize 2 is below the minimum of 3 for gwo"),
    (("de", 3, 30.0, 300, 0), r"popsize must be an integer, got 30\.0"),
    (("de", 3, 30, 300.5, 0), r"budget must be an integer, got 300\.5"),
    (("de", 2.5, 30, 300, 0), r"dim must be an integer, got 2\.5"),
    (("de", 3, 30, "300", 0), r"budget must be an integer, got '300'"),
    (("de", 3, True, 300, 0), r"popsize must be an integer, got True"),
    (("de", 3, 30, 300, None), r"seed must be an integer, got None"),
    (("de", 3, 30, 300, -1), r"seed -1 is below the minimum of 0"),
])
def test_bad_input_raises_config_error(args, match):
    with pytest.raises(ConfigError, match=match) as err:
        make_optimizer(*args)
    assert isinstance(err.value, ValueError)


def test_bad_options():
    with pytest.raises(ConfigError, match=r"unknown option 'Fx' for de; allowed options: CR, F"):
        make_optimizer("de", 3, 10, 100, 0, Fx=0.5)
    with pytest.raises(ConfigError, match=r"option CR = 1\.5 must be a number from 0 to 1"):
        make_optimizer("de", 3, 10, 100, 0, CR=1.5)
    with pytest.raises(ConfigError, match=r"alpha"):
        make_optimizer("bat", 3, 10, 100, 0, alpha=0.0)
    with pytest.raises(ConfigError, match=r"unknown option 'x' for random; allowed options: none"):
        make_optimizer("random", 3, 10, 100, 0, x=1)
    make_optimizer("de", 3, 10, 100, 0, F=(0.5, 1.0))  # dither is accepted


def test_numpy_integers_are_accepted():
    opt = make_optimizer("gwo", np.int64(2), np.int32(5), np.int64(12), np.uint8(4))
    assert (opt.dim, opt.popsize, opt.budget, opt.seed) == (2, 5, 12, 4)


# ---------------------------------------------------------------------------------------------
# minimize


@pytest.mark.parametrize("name", NAMES)
def test_minimize_history(name):
    x, f, hist = minimize(sphere3, 2, name, 6, 100, 1)
    assert hist.shape == (100,) and np.all(np.diff(hist) <= 0)
    assert hist[-1] == f == sphere3(x[None])[0]


def test_minimize_rejects_wrong_cost_shape():
    with pytest.raises(ConfigError, match="shape"):
        minimize(lambda X: np.zeros((X.shape[0], 1)), 2, "de", 6, 30, 0)


# ---------------------------------------------------------------------------------------------
# states are JSON and untrusted


@pytest.mark.parametrize("name", NAMES)
def test_state_is_strict_json_and_resumes_bit_identically_after_every_tell(name):
    import json

    dim, pop, budget, seed = 3, 10, 95, 4
    ref_asks = []
    run(make_optimizer(name, dim, pop, budget, seed), nasty, ref_asks)
    opt = make_optimizer(name, dim, pop, budget, seed)
    for k in range(len(ref_asks)):
        text = state_to_json(opt.get_state())
        assert json.loads(text) == opt.get_state()  # plain JSON: no pickle, no NaN/Infinity literals
        fresh = make_optimizer(name, dim, pop, budget, seed=99)
        fresh.set_state(state_from_json(text))
        assert state_to_json(fresh.get_state()) == text
        X = fresh.ask()
        assert X.tobytes() == ref_asks[k].tobytes(), k
        Y = opt.ask()
        opt.tell(Y, nasty(Y))
    text = state_to_json(opt.get_state())
    fresh = make_optimizer(name, dim, pop, budget, seed=99)
    fresh.set_state(state_from_json(text))
    assert fresh.done and fresh.best_x.tobytes() == opt.best_x.tobytes() and state_to_json(fresh.get_state()) == text


def test_cmaes_resumes_across_restarts():
    """A flat cost makes cma stop every few generations: the state after restarts replays only the
    current strategy's history and resumes to the same asks."""
    flat = lambda X: np.ones(X.shape[0])  # noqa: E731
    ref_asks, ref = [], make_optimizer("cmaes", 2, 6, 300, 1)
    run(ref, flat, ref_asks)
    assert ref.n_restarts >= 3
    opt = make_optimizer("cmaes", 2, 6, 300, 1)
    restarts_seen = set()
    for k in range(len(ref_asks)):
        state = state_from_json(state_to_json(opt.get_state()))
        restarts_seen.add(state["algo"]["n_restarts"])
        assert state["algo"]["told"]["shape"][0] <= k
        fresh = make_optimizer("cmaes", 2, 6, 300, 5)
        fresh.set_state(state)
        assert fresh.ask().tobytes() == ref_asks[k].tobytes(), k
        X = opt.ask()
        opt.tell(X, flat(X))
    assert len(restarts_seen) >= 3


def test_state_from_json_refuses_a_pickle_without_loading_it(tmp_path):
    import os

    class Boom:
        def __reduce__(self):
            return (os.system, (f"touch {tmp_path / 'marker'}",))

    with pytest.raises(StateError, match="it is a pickle"):
        state_from_json(pickle.dumps(Boom()))
    with pytest.raises(StateError, match="not JSON"):
        state_from_json("{'a': 1}")
    with pytest.raises(StateError, match="NaN"):
        state_from_json('{"a": NaN}')
    assert not (tmp_path / "marker").exists()


@pytest.mark.parametrize("name", NAMES)
def test_a_refused_state_leaves_the_optimizer_as_it_was(name):
    opt = make_optimizer(name, 2, 6, 60, 3)
    X = opt.ask()
    opt.tell(X, sphere3(X))
    good = opt.get_state()
    target = make_optimizer(name, 2, 6, 60, 8)
    before = state_to_json(target.get_state())
    for bad in ({**good, "best_f": "1e3"}, {**good, "iteration": True}, {**good, "rng": {"bit_generator": "MT19937"}},
                {**good, "opts": {**good["opts"], "nope": 1}}, {**good, "format": 1}, {**good, "algo": []}, [good]):
        with pytest.raises(StateError) as err:
            target.set_state(bad)
        assert isinstance(err.value, ConfigError) and "\n" not in str(err.value)
        assert state_to_json(target.get_state()) == before


def test_cmaes_history_that_does_not_replay_is_refused():
    opt = make_optimizer("cmaes", 3, 6, 120, 2)
    for _ in range(4):
        X = opt.ask()
        opt.tell(X, sphere3(X))
    opt.ask()
    state = opt.get_state()
    told = state["algo"]["told"]["data"]
    told[:6] = told[:6][::-1]  # the first generation's ranking reversed: another search path
    with pytest.raises(StateError, match="replaying its CMA-ES history does not"):
        make_optimizer("cmaes", 3, 6, 120, 2).set_state(state)


def _leaves(v, path=()):
    """Every (path, value) of a JSON value's leaves and containers."""
    yield path, v
    if isinstance(v, dict):
        for k, x in v.items():
            yield from _leaves(x, (*path, k))
    elif isinstance(v, list):
        for i, x in enumerate(v[:4]):
            yield from _leaves(x, (*path, i))


_JSON = st.recursive(st.none() | st.booleans() | st.integers(min_value=-(2**130), max_value=2**130) | st.floats()
                     | st.text(max_size=8) | st.sampled_from(["inf", "-inf", "nan", "float64", "bool", "PCG64"]),
                     lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=3), max_leaves=8)


@settings(max_examples=150, deadline=None)
@given(name=st.sampled_from(NAMES), tells=st.integers(0, 4), pick=st.integers(0, 10**6), value=_JSON)
def test_any_edit_of_a_state_is_refused_as_a_state_error_or_resumes(name, tells, pick, value):
    """One leaf (or table) of a valid state replaced by any JSON value: set_state raises StateError
    (leaving the optimizer as it was) or accepts it, and then the optimizer still runs; nothing else."""
    import copy as _copy

    opt = make_optimizer(name, 2, 5, 40, 1)
    for _ in range(tells):
        X = opt.ask()
        opt.tell(X, sphere3(X))
    state = opt.get_state()
    paths = [p for p, _ in _leaves(state) if p]
    path = paths[pick % len(paths)]
    bad = _copy.deepcopy(state)
    node = bad
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    target = make_optimizer(name, 2, 5, 40, 2)
    before = state_to_json(target.get_state())
    try:
        target.set_state(bad)
    except StateError:
        assert state_to_json(target.get_state()) == before
        return
    while not target.done:
        X = target.ask()
        target.tell(X, sphere3(X))

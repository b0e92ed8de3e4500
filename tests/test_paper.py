"""The paper's Table III, reproduced from the reconstructed scenario; and the reproduce command."""

import json

import numpy as np
import pytest

import kneelab
from kneelab.paper import (SINE_LOAD_AMPLITUDE, SINE_LOAD_GAMMA, TABLE3_ABC, TABLE3_BC, TABLE3_PRINTED_RATES,
                           fit_common_gamma, fit_table3, fit_table3_sine, sine_load, table3, table3_sine)
from kneelab.scenarios import PAPER_DISTURBANCE, PAPER_GAMMA


@pytest.fixture(scope="module")
def table():
    return table3("per-link")


def test_table3_reproduced(table):
    """The shipped constants are the fit rounded to 4 digits: the four RMS values agree to a few
    1e-4 (measured: at most 2.4e-4). The enhancement is ~99.9 %, so it is compared as 1 - rate =
    ABC/BC, where a 10 % error in any RMS value is a 10 % error."""
    np.testing.assert_allclose(table["bc_rms"], TABLE3_BC, rtol=1e-3)
    np.testing.assert_allclose(table["abc_rms"], TABLE3_ABC, rtol=1e-3)
    one_minus_rate = 1 - np.asarray(table["enhancement_pct"]) / 100
    np.testing.assert_allclose(one_minus_rate, TABLE3_ABC / TABLE3_BC, rtol=2e-3)
    np.testing.assert_allclose(one_minus_rate, np.divide(table["abc_rms"], table["bc_rms"]), rtol=1e-9)


def test_shipped_constants_are_what_the_fit_gives():
    """The preset's disturbance and gamma are not typed in: re-running the fit gives them."""
    fit = fit_table3("per-link")
    np.testing.assert_allclose(fit["disturbance"], PAPER_DISTURBANCE, rtol=5e-4)
    np.testing.assert_allclose(fit["gamma"], PAPER_GAMMA, rtol=5e-4)
    # per-link BC is linear in F: the unit-load RMS is the analytic low-pass of a step,
    # close to 1/(M_ii (1 + c1 c2)) (the steady error) since the transient lasts ~0.5 s of 10 s
    M = np.diag(kneelab.TwoLinkLeg().mass_matrix([0, 0]))
    np.testing.assert_allclose(fit["bc_rms_per_unit_F"], 1 / (M * 82), rtol=0.02)


def test_bc_ratio_between_links_forces_the_disturbance_ratio():
    """Per-link BC, same gains on both links: RMS_2/RMS_1 = (F2/M22)/(F1/M11) for any load shape."""
    M = np.diag(kneelab.TwoLinkLeg().mass_matrix([0, 0]))
    for loads in ((kneelab.disturbances.Constant((1.0, 1.0)),),
                  (kneelab.disturbances.Sine((1.0, 1.0), (0.7, 0.7)),)):
        r = kneelab.simulate(kneelab.scenarios.paper("bc").replace(disturbances=loads))
        rms = kneelab.metrics.rms_error(r)
        np.testing.assert_allclose(rms[1] / rms[0], M[0] / M[1], rtol=2e-3)
    ratio = (TABLE3_BC[1] / TABLE3_BC[0]) * M[1] / M[0]
    np.testing.assert_allclose(PAPER_DISTURBANCE[1] / PAPER_DISTURBANCE[0], ratio, rtol=1e-3)


def test_no_common_adaptation_gain_fits_both_links_under_the_constant_load():
    """A finding of the constant-load fit, not an input: with the constant load, gamma1 = gamma2
    cannot give both ABC values within 8 % (the minimax gain, about 868, misses both by 10.6 %)."""
    sc = kneelab.scenarios.paper("abc")
    g = np.linspace(300, 1400, 111)
    b = kneelab.simulate_batch(sc, params={"gamma": np.column_stack([g, g])})
    assert b.success.all()
    worst = np.max(np.abs(b.rms_error / TABLE3_ABC - 1), axis=1)
    assert worst.min() > 0.08
    assert 800 < g[np.argmin(worst)] < 950
    best = fit_common_gamma(sc)
    assert 860 < best["gamma"] < 875
    np.testing.assert_allclose(best["max_relative_deviation"], 0.106, atol=0.002)
    assert worst.min() >= best["max_relative_deviation"] - 1e-9  # the grid cannot beat the minimax


@pytest.fixture(scope="module")
def sine_fit():
    return fit_table3_sine("per-link")


def test_shipped_sine_load_constants_are_what_the_fit_gives(sine_fit):
    np.testing.assert_allclose(sine_fit["amplitude"], SINE_LOAD_AMPLITUDE, rtol=5e-4)
    np.testing.assert_allclose(sine_fit["gamma"], SINE_LOAD_GAMMA, rtol=5e-4)
    # the minimax: the two ABC errors are equal and opposite
    r = sine_fit["relative_deviation_abc"]
    np.testing.assert_allclose(r[0], -r[1], atol=1e-6)


def test_a_sinusoidal_load_fits_table3_with_one_common_gain(sine_fit):
    """The constant-load finding has a scope: F = A sin(t) with gamma1 = gamma2 matches all four
    values within 1 % (measured 0.96 %), as well as the constant load with two gains."""
    assert sine_fit["max_relative_deviation"] < 0.01
    t = table3_sine()
    np.testing.assert_allclose(t["bc_rms"], TABLE3_BC, rtol=1e-3)
    np.testing.assert_allclose(t["abc_rms"], TABLE3_ABC, rtol=0.011)
    # the BC ratio forces the same amplitude ratio as for the constant load
    np.testing.assert_allclose(SINE_LOAD_AMPLITUDE[1] / SINE_LOAD_AMPLITUDE[0],
                               PAPER_DISTURBANCE[1] / PAPER_DISTURBANCE[0], rtol=2e-3)
    # gains fitted per link on this load are nearly equal (constant load: 765 vs 989)
    sc = sine_load("abc", gamma=(SINE_LOAD_GAMMA, SINE_LOAD_GAMMA))
    g = np.linspace(780, 830, 51)
    b = kneelab.simulate_batch(sc, params={"gamma": np.column_stack([g, g])})
    root = [np.interp(0.0, -(b.rms_error[:, i] / TABLE3_ABC[i] - 1), g) for i in range(2)]
    assert abs(root[0] / root[1] - 1) < 0.03


def test_the_common_gain_fit_is_not_special_to_one_sine_frequency():
    """At half the reference's frequency a common gain fits too (a different one): the gain is
    not identified by Table III, it trades off against the unknown load."""
    fit = fit_table3_sine(frequency=0.5 / (2 * np.pi))
    assert fit["max_relative_deviation"] < 0.015
    assert abs(fit["gamma"] / SINE_LOAD_GAMMA - 1) > 0.3


def test_printed_rates_drop_a_nine_and_abstract_rates_are_differences():
    """Errata arithmetic: Table III's rates are the RMS-derived ones with one "9" dropped from
    the digits (not transposed); the abstract's improvement rates are differences of percentages."""
    true = 1 - TABLE3_ABC / TABLE3_BC
    assert f"{true[0]:.6f}" == "0.994887" and f"{TABLE3_PRINTED_RATES[0]:.5f}" == "0.94887"
    assert f"{true[1]:.7f}" == "0.9991857" and f"{TABLE3_PRINTED_RATES[1]:.6f}" == "0.991857"
    for t, p in ((f"{true[0]:.6f}"[2:], f"{TABLE3_PRINTED_RATES[0]:.5f}"[2:]),
                 (f"{true[1]:.7f}"[2:], f"{TABLE3_PRINTED_RATES[1]:.6f}"[2:])):
        drops = {t[:k] + t[k + 1:] for k in range(len(t)) if t[k] == "9"}
        assert p in drops
        assert len(p) == len(t) - 1  # a digit is missing: no transposition could give it
    assert round(9 - 1.16, 10) == 7.84 and round(7.4 - 1.65, 10) == 5.75
    assert abs(9 / 1.16 - 7.84) > 0.05 and abs(7.4 / 1.65 - 5.75) > 1


def test_eq13_force_terms_are_generalized_forces_of_vertical_loads():
    """Virtual work of vertical forces F1 at the knee, F2 at the ankle (eq. 1's coordinates, y up):
    Q = J^T f. Pointing down (along gravity) they give Q = [L1 (F1+F2) sin th1, L2 F2 sin th2],
    which in tau = M qdd + C qd + G - Q has the paper's sign (that of its -m2 g r2 sin th2)."""
    sp = pytest.importorskip("sympy")
    th1, th2, F1, F2, L1, L2, m2, r2, g = sp.symbols("th1 th2 F1 F2 L1 L2 m2 r2 g")
    q = sp.Matrix([th1, th2])
    knee = sp.Matrix([L1 * sp.sin(th1), L1 * sp.cos(th1)])
    ankle = knee + sp.Matrix([L2 * sp.sin(th2), L2 * sp.cos(th2)])
    com2 = knee + sp.Matrix([r2 * sp.sin(th2), r2 * sp.cos(th2)])
    down = lambda f: sp.Matrix([0, -f])  # noqa: E731
    Q = knee.jacobian(q).T * down(F1) + ankle.jacobian(q).T * down(F2)
    assert sp.simplify(Q - sp.Matrix([L1 * (F1 + F2) * sp.sin(th1), L2 * F2 * sp.sin(th2)])) == sp.zeros(2, 1)
    # gravity on m2 is a downward force too: its -Q is the paper's "- m2 g r2 sin th2" in (13)
    Qg = com2.jacobian(q).T * down(m2 * g)
    assert sp.simplify(-Qg[1] - (-m2 * g * r2 * sp.sin(th2))) == 0


def test_eq12_theta2_coefficient_is_the_relative_angle_m12():
    """Eq. (12)'s theta2'' coefficient I2 + m2 r2^2 + m2 L1 r2 cos(th1 - th2) is M12 in relative
    coordinates (th1, phi = th2 - th1), I2 + m2 r2 (r2 + L1 cos phi), not eq. (1)'s absolute M12."""
    sp = pytest.importorskip("sympy")
    t = sp.symbols("t")
    m1, m2, I1, I2, L1, r1, r2 = sp.symbols("m1 m2 I1 I2 L1 r1 r2", positive=True)
    th1, phi = sp.Function("th1")(t), sp.Function("phi")(t)
    th2 = th1 + phi
    X1, Y1 = r1 * sp.sin(th1), r1 * sp.cos(th1)
    X2, Y2 = L1 * sp.sin(th1) + r2 * sp.sin(th2), L1 * sp.cos(th1) + r2 * sp.cos(th2)
    KE = (m1 * (sp.diff(X1, t) ** 2 + sp.diff(Y1, t) ** 2) + I1 * sp.diff(th1, t) ** 2
          + m2 * (sp.diff(X2, t) ** 2 + sp.diff(Y2, t) ** 2) + I2 * sp.diff(th2, t) ** 2) / 2
    w1, w2, x1, x2 = sp.symbols("w1 w2 x1 x2")
    ke = sp.expand(KE.subs({sp.diff(th1, t): w1, sp.diff(phi, t): w2}))
    M12_rel = sp.diff(ke, w1, w2).subs({phi: x2 - x1, th1: x1})
    printed = m2 * r2**2 + I2 + m2 * L1 * r2 * sp.cos(x1 - x2)
    assert sp.simplify(M12_rel - printed) == 0
    M12_abs = m2 * L1 * r2 * sp.cos(x1 - x2)  # eq. (1)'s absolute angles (tests/test_derivation.py)
    assert sp.simplify(printed - M12_abs) != 0
    # the printed theta1'' coefficient is neither coordinate system's M11
    M11_rel = sp.diff(ke, w1, 2).subs({phi: x2 - x1, th1: x1})
    M11_abs = I1 + m1 * r1**2 + m2 * L1**2
    printed11 = I1 + m1 * r1**2 + m2 * L1**2 - m2 * L1 * r2 * sp.cos(x1 - x2)
    assert sp.simplify(M11_rel - (I1 + I2 + m1 * r1**2 + m2 * (L1**2 + r2**2 + 2 * L1 * r2 * sp.cos(x1 - x2)))) == 0
    assert sp.simplify(printed11 - M11_rel) != 0 and sp.simplify(printed11 - M11_abs) != 0


def test_vector_form_differs_from_per_link_on_the_same_scenario(table):
    v = table3("vector")
    assert abs(v["bc_rms"][0] / table["bc_rms"][0] - 1) > 0.2


def test_reproduce_writes_everything(tmp_path, capsys):
    from kneelab.cli import main

    out = tmp_path / "paper-results"
    assert main(["reproduce", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Table III" in printed and "kneelab ABC" in printed
    names = {p.name for p in out.iterdir()}
    for n in ("table3.csv", "table3.md", "table3.json", "report.md", "fig3_open_loop.png", "fig6_torque_link1.png",
              "fig7_torque_link2.png", "fig8_position_link1.png", "fig9_position_link2.png",
              "fig10_velocity_link1.png", "fig11_velocity_link2.png", "fig_disturbance_estimate.png"):
        assert n in names
    j = json.loads((out / "table3.json").read_text())
    np.testing.assert_allclose(j["bc_rms"], TABLE3_BC, rtol=1e-3)
    np.testing.assert_allclose(j["abc_rms"], TABLE3_ABC, rtol=1e-3)
    assert len(j["enhancement_pct"]) == 2 and "vector_form" in j
    np.testing.assert_allclose(j["sine_load"]["abc_rms"], TABLE3_ABC, rtol=0.011)
    np.testing.assert_allclose(j["sine_load"]["gamma"], SINE_LOAD_GAMMA)
    report = (out / "report.md").read_text()
    for n in names - {"report.md"}:
        if n.endswith(".png"):
            assert f"]({n})" in report
    assert "fitted" in report.lower()
    assert "sinusoidal load" in report and "must have used different" not in report
    assert "match none" not in report and "9 - 1.16 = 7.84" in report
    # one number format per column, and no "-0.000 %" (issue 21)
    assert "-0.000" not in report and "94.8870" not in report and "| 94.887 % |" in report
    assert (out / "fig3_open_loop.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

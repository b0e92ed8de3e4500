"""The paper's Table III, reproduced from the reconstructed scenario; and the reproduce command."""

import json

import numpy as np
import pytest

import kneelab
from kneelab.paper import TABLE3_ABC, TABLE3_BC, fit_table3, table3
from kneelab.scenarios import PAPER_DISTURBANCE, PAPER_GAMMA


@pytest.fixture(scope="module")
def table():
    return table3("per-link")


def test_table3_reproduced_within_5_percent(table):
    np.testing.assert_allclose(table["bc_rms"], TABLE3_BC, rtol=0.05)
    np.testing.assert_allclose(table["abc_rms"], TABLE3_ABC, rtol=0.05)
    np.testing.assert_allclose(table["enhancement_pct"], 100 * (1 - TABLE3_ABC / TABLE3_BC), rtol=1e-3)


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


def test_no_common_adaptation_gain_fits_both_links():
    """A finding of the fit, not an input: gamma1 = gamma2 cannot give both ABC values within 5 %."""
    sc = kneelab.scenarios.paper("abc")
    g = np.linspace(300, 1400, 111)
    b = kneelab.simulate_batch(sc, params={"gamma": np.column_stack([g, g])})
    rms = b.rms_error
    assert b.success.all()
    worst = np.max(np.abs(rms / TABLE3_ABC - 1), axis=1)
    assert worst.min() > 0.08
    assert 800 < g[np.argmin(worst)] < 950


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
    np.testing.assert_allclose(j["bc_rms"], TABLE3_BC, rtol=0.05)
    np.testing.assert_allclose(j["abc_rms"], TABLE3_ABC, rtol=0.05)
    assert len(j["enhancement_pct"]) == 2 and "vector_form" in j
    report = (out / "report.md").read_text()
    for n in names - {"report.md"}:
        if n.endswith(".png"):
            assert f"]({n})" in report
    assert "fitted" in report.lower()
    assert (out / "fig3_open_loop.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

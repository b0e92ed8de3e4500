"""gait-moment's default body mass is derived from the simulated leg's thigh (Winter: m1 / 0.100)."""

import numpy as np
import pytest

import kneelab
from kneelab.config import load_scenario, scenario_to_toml
from kneelab.disturbances import GaitMoment
from kneelab.disturbances.gait_moment import THIGH_MASS_FRACTION, body_mass_of

WALK = ("[model]\ngravity = 'down'\nactuated = 'knee'\n{model}\n{plant}[reference]\ntype = 'gait'\n"
        "[[disturbance]]\ntype = 'gait-moment'\n{mass}[simulation]\nduration = 0.5\n")


def scenario(tmp_path, model="", plant="", mass=""):
    p = tmp_path / "walk.toml"
    p.write_text(WALK.format(model=model, plant=plant, mass=mass))
    return load_scenario(p)


def test_the_paper_legs_thigh_gives_52_8_kg(tmp_path):
    assert THIGH_MASS_FRACTION == 0.100
    assert body_mass_of(kneelab.LegParams.paper()) == pytest.approx(52.8, abs=1e-12)
    assert scenario(tmp_path).disturbances[0].body_mass == pytest.approx(52.8, abs=1e-12)


def test_the_simulated_thigh_decides_the_plant_over_the_model(tmp_path):
    assert scenario(tmp_path, model="m1 = 4.0").disturbances[0].body_mass == pytest.approx(40.0)
    assert scenario(tmp_path, model="m1 = 4.0", plant="[plant]\nm1 = 6.5\n").disturbances[0].body_mass == pytest.approx(65.0)
    # the shank (the prosthesis) does not change the wearer
    assert scenario(tmp_path, plant="[plant]\nm2 = 3.0\n").disturbances[0].body_mass == pytest.approx(52.8)


def test_a_given_body_mass_is_kept(tmp_path):
    assert scenario(tmp_path, model="m1 = 4.0", mass="body_mass = 70.0\n").disturbances[0].body_mass == 70.0


def test_the_load_scales_with_the_derived_mass(tmp_path):
    d = scenario(tmp_path, model="m1 = 4.0").disturbances[0]
    ref = GaitMoment(body_mass=1.0)
    ts = np.linspace(0.0, 0.5, 41)
    f = np.array([d(t, np.zeros(4))[1] for t in ts])
    g = np.array([ref(t, np.zeros(4))[1] for t in ts])
    assert np.any(g != 0.0)
    np.testing.assert_allclose(f, 40.0 * g, rtol=1e-13, atol=0.0)


def test_a_written_scenario_names_its_mass_and_simulates_the_same(tmp_path):
    sc = scenario(tmp_path, model="m1 = 4.0")
    text = scenario_to_toml(sc)
    assert "body_mass = 40.0" in text
    (tmp_path / "again.toml").write_text(text)
    again = load_scenario(tmp_path / "again.toml")
    a = kneelab.simulate(sc.replace(controller=kneelab.PID()))
    b = kneelab.simulate(again.replace(controller=kneelab.PID()))
    assert np.array_equal(a.q, b.q)


def test_unbound_in_python_uses_the_default_leg_and_says_so_on_another():
    d = GaitMoment()
    assert d.body_mass is None and d.mass() == pytest.approx(52.8)
    assert d.for_leg(kneelab.LegParams.paper().replace(m1=3.0)).body_mass == pytest.approx(30.0)
    assert GaitMoment(body_mass=70.0).for_leg(kneelab.LegParams.paper()).body_mass == 70.0
    leg = kneelab.TwoLinkLeg(gravity="down", actuated="knee")
    ok = kneelab.Scenario(model=leg, reference=kneelab.references.Gait(), disturbances=(d,), duration=0.5)
    assert ok.warnings() == []
    other = ok.replace(model=kneelab.TwoLinkLeg(kneelab.LegParams.paper().replace(m1=3.0), gravity="down", actuated="knee"))
    assert any("body_mass" in w and "30 kg" in w for w in other.warnings())
    bound = other.replace(disturbances=(d.for_leg(other.model),))
    assert bound.warnings() == []

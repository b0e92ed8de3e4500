"""A suite's ``[suite]`` and ``[[controller]]`` ``label`` described by param() fields (issue 16):
read as before for every example suite, each refusal one sentence naming the key."""

import tomllib
from pathlib import Path

import pytest

from kneelab.compare import SUITE_KEYS, suite_from_dict
from kneelab.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
SUITES = sorted((ROOT / "examples" / "suites").glob("*.toml"))
PAPER = ROOT / "examples" / "suites" / "paper.toml"


@pytest.mark.parametrize("path", SUITES, ids=lambda p: p.name)
def test_every_example_suite_reads_its_keys_as_written(path):
    d = tomllib.loads(path.read_text())
    name, scenarios, seeds, controllers, _unc = suite_from_dict(d, path)
    s = d["suite"]
    assert name == s.get("name", path.stem) and seeds == s.get("seeds", 1) and type(seeds) is int
    assert len(scenarios) == len(s["scenarios"])
    tables = d["controller"] if isinstance(d["controller"], list) else [d["controller"]]
    assert [lb for lb, _ in controllers] == [t.get("label", t["type"]) for t in tables]


def _read(suite=None, controller=None):
    d = tomllib.loads(PAPER.read_text())
    if suite is not None:
        d["suite"] = {**d["suite"], **suite}
    if controller is not None:
        d["controller"] = [controller]
    return suite_from_dict(d, PAPER)


@pytest.mark.parametrize("suite, controller, match", [
    ({"seeds": 0}, None, r"suite.seeds = 0 must be a whole number from 1 to 100000"),
    ({"seeds": 2.0}, None, r"suite.seeds = 2.0 must be a whole number from 1 to 100000"),
    ({"seeds": True}, None, r"suite.seeds = True must be"),
    ({"scenarios": []}, None, r"suite.scenarios = \[\] has no scenario file names; give one or more"),
    ({"scenarios": "walk.toml"}, None, r"suite.scenarios = 'walk.toml' must be a list of scenario file names, e.g. \[\"walk-free.toml\"\]"),
    ({"scenarios": ["a.toml", 3]}, None, r"suite.scenarios = \['a.toml', 3\] must be a list of scenario file names"),
    ({"name": 3}, None, r"suite.name = 3 must be a string"),
    ({"description": ["x"]}, None, r"suite.description = \['x'\] must be a string"),
    ({"sedes": 3}, None, r"unknown key suite.sedes; allowed keys: name, scenarios, seeds, description"),
    (None, {"type": "pid", "label": 3}, r"controller\[0\].label = 3 must be a string"),
    (None, {"label": "x"}, r"\[controller\[0\]\] needs a type; use one of 'none', 'backstepping'"),
    (None, {"kp": 1.0}, r"controller\[0\] needs a type \(or a label and a type\)"),
])
def test_each_bad_suite_key_is_one_sentence_naming_it(suite, controller, match):
    with pytest.raises(ConfigError, match=match) as err:
        _read(suite, controller)
    assert str(err.value).startswith(f"{PAPER}: ") and "\n" not in str(err.value)


def test_scenarios_is_required_and_said_so():
    d = tomllib.loads(PAPER.read_text())
    del d["suite"]["scenarios"]
    with pytest.raises(ConfigError, match=r"suite.scenarios is required: a list of one or more scenario file names, e.g. "):
        suite_from_dict(d, PAPER)


def test_a_description_is_accepted_and_the_keys_are_the_fields():
    assert _read({"description": "the paper's conditions"})[0] == "paper"
    assert SUITE_KEYS == ("name", "scenarios", "seeds", "description")

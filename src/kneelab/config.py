"""Scenario files (TOML): load, validate, and write. Every key is documented in
``docs/scenario-files.md``; unknown keys are errors (a typo must not be silently ignored)."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np

from . import controllers, disturbances, references
from .errors import ConfigError
from .model import GRAVITY_CONVENTIONS, LegParams, TwoLinkLeg
from .scenario import Scenario

_TOP = {"name", "description", "model", "controller", "reference", "disturbance", "simulation"}
_MODEL = {"preset", "gravity", *LegParams.__dataclass_fields__}
_CONTROLLER = {
    "backstepping": {"type", "gains", "form"},
    "adaptive-backstepping": {"type", "gains", "gamma", "adaptive_law", "form", "initial_estimate"},
    "none": {"type"},
}
_REFERENCE = {
    "sine": {"type", "amplitude", "frequency", "phase", "offset"},
    "minimum-jerk": {"type", "start", "end", "duration", "t0"},
}
_DISTURBANCE = {
    "constant": {"type", "value"},
    "sine": {"type", "amplitude", "frequency", "phase"},
    "step": {"type", "value", "time"},
}
_SIMULATION = {"duration", "dt", "control_period", "torque_limit", "initial_state", "max_velocity"}
PRESETS = {"paper": LegParams.paper}


def _check_keys(table: dict, allowed: set, where: str):
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}] must be a table, got {type(table).__name__}")
    for key in table:
        if key not in allowed:
            raise ConfigError(f"unknown key {where}.{key}; allowed keys: {', '.join(sorted(allowed))}")


def _typed(table: dict, where: str, registry: dict, default=None):
    kind = table.get("type", default)
    if kind is None:
        raise ConfigError(f"[{where}] needs a type; use one of {', '.join(map(repr, registry))}")
    if kind not in registry:
        raise ConfigError(f"{where}.type = {kind!r} is unknown; use one of {', '.join(map(repr, registry))}")
    _check_keys(table, registry[kind], where)
    return kind, {k: v for k, v in table.items() if k != "type"}


def scenario_from_dict(d: dict, name: str = "scenario") -> Scenario:
    """Build and validate a Scenario from the parsed TOML table ``d``."""
    _check_keys(d, _TOP, "scenario")
    model_t = d.get("model", {})
    _check_keys(model_t, _MODEL, "model")
    preset = model_t.get("preset", "paper")
    if preset not in PRESETS:
        raise ConfigError(f"model.preset = {preset!r} is unknown; use one of {', '.join(map(repr, PRESETS))}")
    gravity = model_t.get("gravity", "up")
    if gravity not in GRAVITY_CONVENTIONS:
        raise ConfigError(f"model.gravity = {gravity!r} is not allowed; use 'up' (the paper's) or 'down'")
    overrides = {k: v for k, v in model_t.items() if k not in ("preset", "gravity")}
    params = PRESETS[preset]()
    if overrides:
        for k, v in overrides.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"model.{k} = {v!r} is not a number")
        try:
            params = params.replace(**overrides)
        except ConfigError as exc:
            raise ConfigError(str(exc).replace("LegParams.", "model.")) from None
    plant = TwoLinkLeg(params, gravity=gravity)

    ctrl_t = d.get("controller", {"type": "none"})
    kind, kw = _typed(ctrl_t, "controller", _CONTROLLER)
    ctrl = controllers.make_controller(kind, **kw)

    ref_t = d.get("reference", {"type": "sine"})
    kind, kw = _typed(ref_t, "reference", _REFERENCE)
    ref = references.make_reference(kind, **kw)

    dist_t = d.get("disturbance", [])
    if isinstance(dist_t, dict):
        dist_t = [dist_t]
    if not isinstance(dist_t, list):
        raise ConfigError("disturbance must be written as [[disturbance]] tables")
    dists = []
    for i, table in enumerate(dist_t):
        kind, kw = _typed(table, f"disturbance[{i}]", _DISTURBANCE)
        dists.append(disturbances.make_disturbance(kind, **kw))

    sim_t = d.get("simulation", {})
    _check_keys(sim_t, _SIMULATION, "simulation")
    nm = d.get("name", name)
    if not isinstance(nm, str):
        raise ConfigError(f"name = {nm!r} must be a string")
    return Scenario(model=plant, controller=ctrl, reference=ref, disturbances=tuple(dists), name=nm, **sim_t)


def load_scenario(path) -> Scenario:
    """Read a scenario TOML file (``docs/scenario-files.md``); raises ConfigError on bad input."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"scenario file {str(path)!r} does not exist; give the path of a .toml file")
    try:
        d = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: malformed TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a UTF-8 text file") from None
    try:
        return scenario_from_dict(d, name=path.stem)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    except TypeError as exc:  # a wrong value type reaching a constructor
        raise ConfigError(f"{path}: {exc}") from None


def _fmt(v):
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, str):
        return '"' + v + '"'
    return repr(float(v)) if isinstance(v, float) else repr(v)


def _fields(obj) -> list[str]:
    """``key = value`` lines for a built-in reference or disturbance (its dataclass fields)."""
    return [f"{f.name} = {_fmt(getattr(obj, f.name))}" for f in dataclasses.fields(obj)]


def scenario_to_toml(sc: Scenario) -> str:
    """A TOML text that ``load_scenario`` reads back into an equivalent scenario (built-ins only)."""
    lines = [f"name = {_fmt(sc.name)}", "", "[model]"]
    paper = LegParams.paper()
    lines.append('preset = "paper"')
    lines.append(f"gravity = {_fmt(sc.model.gravity_convention)}")
    for k, v in sc.model.params.as_dict().items():
        if v != getattr(paper, k):
            lines.append(f"{k} = {_fmt(v)}")
    c = sc.controller
    lines += ["", "[controller]", f"type = {_fmt(c.name)}"]
    if c.name != "none":
        lines += [f"gains = {_fmt(c.gains)}", f"form = {_fmt(c.form)}"]
    if c.name == "adaptive-backstepping":
        lines += [f"gamma = {_fmt(c.gamma)}", f"adaptive_law = {_fmt(c.adaptive_law)}"]
    ref_names = {cls: name for name, cls in references.REFERENCES.items()}
    lines += ["", "[reference]", f"type = {_fmt(ref_names[type(sc.reference)])}"] + _fields(sc.reference)
    dist_names = {cls: name for name, cls in disturbances.DISTURBANCES.items()}
    for dist in sc.disturbances:
        lines += ["", "[[disturbance]]", f"type = {_fmt(dist_names[type(dist)])}"] + _fields(dist)
    lines += ["", "[simulation]"] + [f"{k} = {_fmt(getattr(sc, k))}" for k in ("duration", "dt", "control_period", "torque_limit", "max_velocity")]
    lines.append(f"initial_state = {_fmt(sc.initial_state)}")
    return "\n".join(lines) + "\n"

"""Scenario files (TOML): load, validate, and write. Every key is documented in
``docs/scenario-files.md``. The component tables (``[controller]``, ``[reference]``,
``[[disturbance]]``, ``[sensors]``, ``[[fault]]``), ``[supervisor]`` and ``[simulation]`` (the
Scenario's ``param()`` fields) are read and written from the schema (:mod:`kneelab.schema`), so a
new component or key needs no edit here. Unknown keys are errors.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from .errors import ConfigError
from .model import ACTUATION, GRAVITY_CONVENTIONS, LegParams, TwoLinkLeg
from .controllers.phase_reference import controller_from_table, controller_table
from .scenario import Scenario
from .schema import fields_table, from_table, spec_fields, to_table
from .text import brief, kind_of, printable_key
from .sensors import Sensors

TOP_KEYS = ("name", "description", "model", "plant", "controller", "reference", "disturbance", "sensors", "simulation",
            "uncertainty", "supervisor", "fault", "tuning")  #: [tuning] is kneelab tune's (docs/tuning.md); a scenario ignores it
PARAM_KEYS = tuple(LegParams.__dataclass_fields__)
MODEL_KEYS = ("preset", "gravity", "actuated", *PARAM_KEYS)
PLANT_TABLE_KEYS = (*PARAM_KEYS, "scale")
SIMULATION_KEYS = tuple(f.name for f in spec_fields(Scenario))  #: the [simulation] keys: the Scenario's param() fields
PRESETS = {"paper": LegParams.paper}


def _table(d, where: str) -> dict:
    if not isinstance(d, dict):
        raise ConfigError(f"[{where}] must be a table, got {kind_of(d)}")
    return d


def _check_keys(table: dict, allowed, where: str):
    _table(table, where)
    for key in table:
        if key not in allowed:
            raise ConfigError(f"unknown key {where}.{printable_key(key)}; allowed keys: {', '.join(sorted(allowed))}")


def _params(base: LegParams, overrides: dict, where: str) -> LegParams:
    from .schema import Real

    vals = {k: Real().check(v, f"{where}.{k}") for k, v in overrides.items()}
    try:
        return base.replace(**vals) if vals else base
    except ConfigError as exc:
        raise ConfigError(str(exc).replace("LegParams.", f"{where}.")) from None


def _choice(table, key, allowed, default, where):
    v = table.get(key, default)
    if not isinstance(v, str) or v not in allowed:
        raise ConfigError(f"{where}.{key} = {v!r} is not allowed; use one of {', '.join(map(repr, allowed))}")
    return v


WRAPPER_TABLES = {"uncertainty": "[uncertainty]", "supervisor": "[supervisor]", "fault": "[[fault]]"}


def _refuse_wrappers(d: dict, reader: str) -> None:
    found = [t for k, t in WRAPPER_TABLES.items() if k in d]
    if found:
        runs = ("run it with experiment.run(), as kneelab simulate does" if any(k in d for k in ("supervisor", "fault")) else
                "experiment.scenario is its nominal run, experiment.uncertainty the plants kneelab compare and kneelab tune draw")
        raise ConfigError(f"{' and '.join(found)} {'are' if len(found) > 1 else 'is'} not part of a Scenario (one run) but of what "
                          f"wraps it; read the file with kneelab.{reader}(...) and {runs}")


def scenario_from_dict(d: dict, name: str = "scenario", base_dir=None) -> Scenario:
    """Build and validate a Scenario (one run) from the parsed TOML table ``d``; relative file
    paths in it (a csv reference's ``path``) are taken relative to ``base_dir`` (the scenario
    file's folder). A table with ``[uncertainty]``, ``[supervisor]`` or ``[[fault]]`` is refused:
    read it with :func:`experiment_from_dict`."""
    _check_keys(d, TOP_KEYS, "scenario")
    _refuse_wrappers(d, "experiment_from_dict")
    return experiment_from_dict(d, name, base_dir).scenario


def experiment_from_dict(d: dict, name: str = "scenario", base_dir=None):
    """Build and validate a :class:`kneelab.Experiment` (the run and its ``[uncertainty]``,
    ``[supervisor]`` and ``[[fault]]``) from the parsed TOML table ``d``."""
    from .experiment import Experiment

    _check_keys(d, TOP_KEYS, "scenario")
    if "tuning" in d:  # kneelab tune's table, which a run ignores: still a table, not a stray value
        _table(d["tuning"], "tuning")
    model_t = _table(d.get("model", {}), "model")
    _check_keys(model_t, MODEL_KEYS, "model")
    preset = model_t.get("preset", "paper")
    if not isinstance(preset, str) or preset not in PRESETS:
        raise ConfigError(f"model.preset = {preset!r} is unknown; use one of {', '.join(map(repr, PRESETS))}")
    gravity = _choice(model_t, "gravity", GRAVITY_CONVENTIONS, "up", "model")
    actuated = _choice(model_t, "actuated", ACTUATION, "both", "model")
    params = _params(PRESETS[preset](), {k: v for k, v in model_t.items() if k in PARAM_KEYS}, "model")
    model = TwoLinkLeg(params, gravity=gravity, actuated=actuated)

    plant = None
    if "plant" in d:
        plant_t = _table(d["plant"], "plant")
        _check_keys(plant_t, PLANT_TABLE_KEYS, "plant")
        absolute = {k: v for k, v in plant_t.items() if k in PARAM_KEYS}
        pp = _params(params, absolute, "plant")
        scale = plant_t.get("scale", {})
        _check_keys(scale, PARAM_KEYS, "plant.scale")
        scaled = {}
        for k, v in scale.items():
            from .schema import Real

            f = Real(positive=True).check(v, f"plant.scale.{k}")
            if k in absolute:
                raise ConfigError(f"plant.{k} and plant.scale.{k} are both given; give one of them")
            scaled[k] = getattr(params, k) * f
        pp = _params(pp, scaled, "plant")
        plant = TwoLinkLeg(pp, gravity=gravity, actuated=actuated)

    ctrl = controller_from_table(d.get("controller", {"type": "none"}), "controller")
    ref_t = d.get("reference", {"type": "sine"})
    if isinstance(ref_t, dict) and isinstance(ref_t.get("path"), str) and base_dir is not None:
        try:
            p = Path(ref_t["path"])
            if not p.is_absolute():
                ref_t = {**ref_t, "path": str((Path(base_dir) / p).resolve())}
        except (ValueError, OSError, RuntimeError) as exc:  # RuntimeError: a symlink loop (Path.resolve)
            raise ConfigError(f"reference.path = {ref_t['path'][:80]!r} is not a usable file path ({exc})") from None
    ref = from_table("reference", ref_t, "reference", default_type=None)

    dist_t = d.get("disturbance", [])
    if isinstance(dist_t, dict):
        dist_t = [dist_t]
    if not isinstance(dist_t, list):
        raise ConfigError(f"disturbance must be written as [[disturbance]] tables, got {kind_of(dist_t)}")
    dists = tuple(from_table("disturbance", t, f"disturbance[{i}]") for i, t in enumerate(dist_t))
    leg = model if plant is None else plant  # a load derived from the leg (gait-moment's body mass) takes the simulated one
    dists = tuple(x.for_leg(leg) if hasattr(x, "for_leg") else x for x in dists)

    sensors = from_table("sensors", _table(d.get("sensors", {}), "sensors"), "sensors", default_type="sensors")

    sim_t = _table(d.get("simulation", {}), "simulation")
    _check_keys(sim_t, SIMULATION_KEYS, "simulation")
    nm = d.get("name", name)
    if not isinstance(nm, str):
        raise ConfigError(f"name = {nm!r} must be a string")
    desc = d.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError(f"description = {desc!r} must be a string")
    unc = None
    if "uncertainty" in d:
        from .uncertainty import Uncertainty

        unc = Uncertainty.from_table(d["uncertainty"])
    sup = None
    if "supervisor" in d:
        from .runtime.supervisor import Supervisor

        sup_t = _table(d["supervisor"], "supervisor")
        _check_keys(sup_t, [f.name for f in spec_fields(Supervisor)], "supervisor")
        sup = Supervisor(**sup_t)
    faults = ()
    if "fault" in d:
        from .runtime.faults import faults_from_tables

        faults = faults_from_tables(d["fault"], math.inf)
    sc = Scenario(model=model, plant=plant, controller=ctrl, reference=ref, disturbances=dists, sensors=sensors,
                  name=nm, description=desc, **sim_t)
    return Experiment(sc, uncertainty=unc, supervisor=sup, faults=faults)


def _show_path(path) -> str:
    """A path as an error message shows it: one line, at most 80 characters: a longer one keeps its
    end (the file's name, what tells the user which file it is) behind a leading '…'."""
    s = str(path)
    return s if len(s) <= 80 else "…" + s[-79:]


def load_scenario(path) -> Scenario:
    """Read a scenario TOML file that is one run (``docs/scenario-files.md``; UTF-8, a byte-order
    mark is allowed); raises ConfigError on bad input. A file with ``[uncertainty]``,
    ``[supervisor]`` or ``[[fault]]`` says more than one run: it is refused, naming
    :func:`load_experiment`, which reads it."""
    d, shown, path = read_toml(path, "load_scenario", empty=NO_KEYS)
    try:
        _refuse_wrappers(d, "load_experiment")
    except ConfigError as exc:
        raise ConfigError(f"{shown}: {exc}") from None
    return _experiment(d, shown, path).scenario


def load_experiment(path):
    """Read any scenario TOML file into a :class:`kneelab.Experiment`: its run
    (``.scenario``) and what wraps it (``.uncertainty``, ``.supervisor``, ``.faults``);
    ``.run()`` does what ``kneelab simulate`` does with the file."""
    d, shown, path = read_toml(path, "load_experiment", empty=NO_KEYS)
    return _experiment(d, shown, path)


def _experiment(d: dict, shown: str, path: Path):
    try:
        return experiment_from_dict(d, name=path.stem, base_dir=path.parent)
    except ConfigError as exc:
        raise ConfigError(f"{shown}: {exc}") from None


def read_toml(path, reader: str, what: str = "scenario file", fix: str = "give the path of a .toml file",
              empty: str | None = None) -> tuple[dict, str, Path]:
    """(the parsed table, the file's name as messages show it, the path) of a kneelab TOML file:
    the one reader of scenario, suite and tuning files. Every failure (not a path, missing, a
    directory, too large, not UTF-8, malformed TOML, a 4300-digit integer, nesting too deep) is
    one ConfigError naming the file; ``reader`` names the function in a wrong-type message, ``what``
    the kind of file, ``fix`` what to give instead; ``empty`` (if given) is the message for a file
    without keys."""
    if isinstance(path, bytes) or not isinstance(path, (str, Path)):
        raise ConfigError(f"{reader} takes a file path (str or pathlib.Path), got {kind_of(path)} {brief(path, 40)}")
    shown = _show_path(path)
    if str(path) == "":
        raise ConfigError(f"{reader}: the path is empty; {fix}")
    if "\x00" in str(path):
        raise ConfigError(f"{what} {shown!r} is not a usable path (it has a NUL byte); {fix}")
    try:
        path = Path(path)
        is_dir = path.is_dir()
        is_file = path.is_file()
    except ValueError:  # an embedded NUL byte
        raise ConfigError(f"{what} {shown!r} is not a usable path (it has a NUL byte); {fix}") from None
    except OSError as exc:  # e.g. File name too long
        raise ConfigError(f"{what} {shown!r} is not a usable path ({exc.strerror or exc}); {fix}") from None
    if is_dir:
        raise ConfigError(f"{what} {shown!r} is a directory; {fix}")
    if not is_file:
        raise ConfigError(f"{what} {shown!r} does not exist; {fix}")
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ConfigError(f"{printable_key(shown)}: {size} bytes is not a {what} (at most {MAX_FILE_BYTES} bytes)")
        text = path.read_bytes().decode("utf-8-sig")  # a UTF-8 byte-order mark (Windows editors) is allowed
    except UnicodeDecodeError as exc:
        raw = path.read_bytes()
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(f"{printable_key(shown)}: not a UTF-8 text file (line {line} has the byte 0x{raw[exc.start]:02x}, which is not UTF-8); "
                          "save it as UTF-8") from None
    except OSError as exc:
        raise ConfigError(f"{printable_key(shown)}: cannot be read: {exc.strerror or exc}") from None
    shown = printable_key(shown)  # the file's name heads every message below: control characters escaped
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{shown}: {_toml_message(str(exc), text)}") from None
    except RecursionError:
        raise ConfigError(f"{shown}: malformed TOML: arrays or tables nested too deeply") from None
    except ValueError as exc:  # e.g. an integer literal of more than 4300 digits
        raise ConfigError(f"{shown}: malformed TOML: {str(exc).splitlines()[0][:200]}") from None
    if not d and empty is not None:
        raise ConfigError(f"{shown}: the file has no keys (empty, or comments only); {empty}")
    return d, shown, path


MAX_FILE_BYTES = 1_000_000
NO_KEYS = "it would run the uncontrolled default leg. Give at least a [controller] table (docs/scenario-files.md)"


def _toml_message(msg: str, text: str) -> str:
    """tomllib's message, with the key named for a duplicate."""
    import re

    m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
    t = re.search(r"Cannot declare \((.*?)\) twice", msg)
    if m and t:
        name = ".".join(part.strip().strip("'\"") for part in t.group(1).split(",") if part.strip())
        return f"malformed TOML: line {m.group(1)}: table [{printable_key(name)}] is given twice (a key or table may appear once)"
    if m and "overwrite" in msg.lower():
        lines = text.splitlines()
        n = int(m.group(1))
        line = lines[n - 1] if 0 < n <= len(lines) else ""
        key = line.split("=", 1)[0].strip() if "=" in line else line.strip()
        return f"malformed TOML: line {n}: {printable_key(key)} is given twice (a key or table may appear once)"
    return f"malformed TOML: {msg}"


def _need_scenario(sc, where: str):
    from .experiment import Experiment

    if not isinstance(sc, (Scenario, Experiment)):
        hint = " (read a file with kneelab.load_scenario first)" if isinstance(sc, (str, Path)) else ""
        raise ConfigError(f"{where} takes a kneelab.Scenario, got {type(sc).__name__} {brief(sc, 40)}{hint}; "
                          "build one with kneelab.Scenario(...) or kneelab.scenarios.get('paper-bc')")


def _leg_table(leg: TwoLinkLeg) -> dict:
    return {k: float(v) for k, v in leg.params.as_dict().items()}


def scenario_to_dict(sc) -> dict:
    """The fully resolved scenario (a Scenario, or an Experiment with its wrapper tables) as TOML
    tables, every default explicit."""
    from .experiment import as_experiment

    _need_scenario(sc, "scenario_to_dict")
    exp = as_experiment(sc)
    sc = exp.scenario
    nominal = sc.controller.model
    d = {"name": sc.name}
    if sc.description:
        d["description"] = sc.description
    d["model"] = {"preset": "paper", "gravity": nominal.gravity_convention, "actuated": nominal.actuated, **_leg_table(nominal)}
    plant = sc.true_plant
    if plant != nominal:
        d["plant"] = _leg_table(plant)
    d["controller"] = controller_table(sc.controller)
    d["reference"] = to_table(sc.reference)
    if sc.disturbances:
        d["disturbance"] = [to_table(x) for x in sc.disturbances]
    sens = to_table(sc.sensors)
    if type(sc.sensors) is Sensors:
        sens.pop("type")  # the built-in model: [sensors] without a type, as files write it
    d["sensors"] = sens
    d["simulation"] = fields_table(sc)
    if exp.uncertainty is not None:
        d["uncertainty"] = exp.uncertainty.to_table()
    if exp.supervisor is not None:
        sup = to_table(exp.supervisor)
        sup.pop("type")
        d["supervisor"] = sup
    if exp.faults:
        d["fault"] = [f.to_table() for f in exp.faults]
    return d


def scenario_to_toml(sc) -> str:
    """A TOML text that ``load_scenario`` (``load_experiment`` for an Experiment) reads back into
    one that simulates the same, bit for bit (every default explicit). ``[model]`` is the controller's nominal model, ``[plant]``
    the simulated leg when it differs."""
    _need_scenario(sc, "scenario_to_toml")
    return tomli_w.dumps(to_plain(scenario_to_dict(sc)))


def to_plain(v):
    if isinstance(v, dict):
        return {k: to_plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [to_plain(x) for x in v]
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, np.integer):
        return int(v)
    return v

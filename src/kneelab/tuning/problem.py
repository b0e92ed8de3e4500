"""A tuning problem: what is searched (``[tuning] bounds``), what it costs (``[tuning.cost]``), and
on which runs (the training set), read from a scenario or a suite file with a ``[tuning]`` table.

Keys (``docs/tuning.md``; ``bounds`` and ``cost`` are a contract)::

    [tuning]
    bounds = { c1 = [1.0, 50.0], c2 = [1.0, 50.0], c3 = [1.0, 50.0], c4 = [1.0, 50.0] }
    popsize = 30          # agents per generation
    draws = 1             # Monte Carlo runs per training scenario (plants from [uncertainty], noise
                          # seeds); a suite's default is its suite.seeds
    holdout = []          # held-out scenario files (relative to this file), evaluated on the result only
    holdout_draws = 10    # Monte Carlo runs per scenario on the held-out set
    diverged_cost = 1000.0
    [tuning.cost]         # weights of the cost's parts; absent parts weigh 0
    tracking = 1.0        # RMS tracking error, rad (sum over joints)
    torque = 0.0          # RMS torque, N m (sum over joints)
    torque_rate = 1e-4    # RMS torque rate, N m/s (sum over joints)
    saturation = 1.0      # fraction of samples saturated (the larger of the joints)

Several objectives (``optimizer = "nsga2"``, docs/tuning.md)::

    [tuning]
    objectives = ["tracking", "torque"]   # two or more of the cost's parts, each minimized
    torque_cap = 4.0                      # optional, N m (RMS): choose the best tracking with torque <= it

Each objective of a gain vector is the mean over the training runs of that part, where a diverged
run counts ``diverged_cost * (2 - t_fail / duration)`` (as in the cost), so NSGA-II is steered
towards stable gains; the Pareto front is then taken among the evaluations with no diverged run.

The cost of one gain vector is the mean over the training runs of the per-run cost (the weighted
parts); a run that diverged costs ``diverged_cost * (2 - t_fail / duration)``: always more than
``diverged_cost``, and less the later it diverged, so the search is steered towards stable gains
and never crashes. Every candidate sees the *same* training runs (the same plants and sensor
noise: common random numbers), so costs are deterministic and comparable.

The held-out set is the held-out scenario files, plus the training scenarios with other plants
(the uncertainty's seed + 1) and other sensor noise (the next ``holdout_draws`` child seeds),
where a training scenario has either (a deterministic one would only repeat itself).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..backends import Job
from ..errors import ConfigError
from ..text import brief, kind_of, printable_key
from ..seeds import child_seeds
from .space import SearchSpace

TUNING_KEYS = ("bounds", "cost", "popsize", "draws", "holdout", "holdout_draws", "diverged_cost", "objectives", "torque_cap")
COST_PARTS = ("tracking", "torque", "torque_rate", "saturation")
DEFAULT_WEIGHTS = {"tracking": 1.0}  #: with no [tuning.cost] table
DEFAULT_POPSIZE = 30
DEFAULT_DIVERGED_COST = 1000.0
MAX_DRAWS = 10_000


def _finite(v) -> bool:
    """A finite float (a TOML integer too large for a float is not: no OverflowError)."""
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _int(t, key, default, low, high, where):
    v = t.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise ConfigError(f"{where}.{key} = {brief(v)} must be a whole number from {low} to {high}")
    return v


@dataclass
class Problem:
    """Everything a tuning needs except the optimizer; built by :func:`load_problem`."""

    path: str
    training: list  #: [(label, kneelab.Experiment)] with the controller to tune (its uncertainty: the plant draws)
    holdout: list  #: [(label, kneelab.Experiment)]
    space: SearchSpace
    weights: dict
    popsize: int = DEFAULT_POPSIZE
    draws: int = 1
    holdout_draws: int = 10
    diverged_cost: float = DEFAULT_DIVERGED_COST
    objectives: tuple = ()  #: the cost's parts searched as separate objectives (empty: one weighted cost)
    torque_cap: float | None = None  #: N m: the chosen point is the best tracking with torque <= it
    _runs: dict = field(default_factory=dict, repr=False)

    @property
    def controller(self):
        return self.space.ctrl

    # ----------------------------------------------------------------- the runs
    def _set(self, which: str) -> list:
        """[(label, scenario, plants, seeds)]: the fixed runs of the training or held-out set."""
        if which in self._runs:
            return self._runs[which]
        out = []
        if which == "training":
            for label, sc in self.training:
                out.append((label, sc, *_draws(sc, self.draws, 0)))
        else:
            for label, sc in self.training:
                if sc.sensors.random or sc.uncertainty is not None:  # else other draws are the same run again
                    out.append((f"{label} (other draws)", sc, *_draws(sc, self.holdout_draws, self.draws, other_plants=True)))
            for label, sc in self.holdout:
                out.append((label, sc, *_draws(sc, self.holdout_draws, 0)))
        self._runs[which] = out
        return out

    def n_runs(self, which: str = "training") -> int:
        """Runs per evaluated gain vector."""
        return sum(len(s[3]) for s in self._set(which))

    def jobs(self, V, which: str = "training") -> list[Job]:
        """The batch jobs that evaluate the gain vectors ``V`` (k, dim): one Job per scenario with
        k x draws runs, candidate-major (runs i*draws .. (i+1)*draws-1 belong to candidate i)."""
        V = np.atleast_2d(np.asarray(V, dtype=float))
        k = V.shape[0]
        params = self.space.params(V)
        jobs = []
        for _label, sc, plants, seeds in self._set(which):
            d = len(seeds)
            jobs.append(Job(
                sc.scenario,
                params={f: np.repeat(a, d, axis=0) for f, a in params.items()},
                plant={p: np.tile(v, k) for p, v in plants.items()},
                seeds=np.tile(seeds, k),
            ))
        return jobs

    def costs(self, V, results, which: str = "training") -> dict:
        """Per-candidate cost (k,) and its parts (means over the set's runs) from the jobs' results."""
        V = np.atleast_2d(V)
        k = V.shape[0]
        total = np.zeros(k)
        parts = {p: np.zeros(k) for p in COST_PARTS}
        objs = np.zeros((k, len(self.objectives)))
        diverged = np.zeros(k, dtype=int)
        n = 0
        for (_label, sc, _pl, seeds), b in zip(self._set(which), results):
            d = len(seeds)
            per = run_parts(b)
            c = run_cost(per, b, sc.duration, self.weights, self.diverged_cost)
            total += c.reshape(k, d).sum(axis=1)
            for p in COST_PARTS:
                x = per[p].reshape(k, d)
                parts[p] += np.where(np.isfinite(x), x, 0.0).sum(axis=1)
            diverged += (~b.success).reshape(k, d).sum(axis=1)
            for j, p in enumerate(self.objectives):  # a diverged run counts the cost's penalty in every objective
                x = run_cost(per, b, sc.duration, {p: 1.0}, self.diverged_cost)
                objs[:, j] += x.reshape(k, d).sum(axis=1)
            n += d
        out = {"cost": total / n, "diverged": diverged}
        for p in COST_PARTS:
            ok = np.maximum(n - diverged, 1)
            out[p] = np.where(diverged < n, parts[p] / ok, np.nan)  # mean over the runs that completed
        if self.objectives:
            out["objectives"] = objs / n
        return out

    def evaluate(self, V, backend, which: str = "training") -> dict:
        V = np.atleast_2d(np.asarray(V, dtype=float))
        return self.costs(V, backend.run(self.jobs(V, which)), which)

    # ----------------------------------------------------------------- identity
    def fingerprint(self) -> dict:
        """What defines the problem, as plain data: a resume must match it exactly. Numbers are
        exact (``repr``: ``50.00001`` is not ``50``), and a file a scenario reads (a csv reference's
        ``path``) counts by its content (sha256 of its bytes), not its path, so an edited file is
        another problem and a moved folder the same one."""
        return {
            "scenarios": [scenario_digest(sc) for _label, sc in self.training],
            "controller": self.controller.type_name,
            "bounds": [f"{c['name']} in [{c['low']!r}, {c['high']!r}] ({c['scale']})" for c in self.space.describe()],
            "cost": ", ".join(f"{k} x {w!r}" for k, w in sorted(self.weights.items())),
            "popsize": self.popsize,
            "draws": self.draws,
            "diverged_cost": self.diverged_cost,
            **({"objectives": list(self.objectives), "torque_cap": self.torque_cap} if self.objectives else {}),
        }


def _file_digest(value) -> str | None:
    """``"sha256:<hex>"`` of the bytes of the file ``value`` names, or None if it names none."""
    try:
        p = Path(value)
        if not p.is_file():
            return None
        h = hashlib.sha256()
        with open(p, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except (OSError, ValueError):
        return None
    return "sha256:" + h.hexdigest()


def scenario_digest(sc) -> str:
    """A short hash of everything the scenario ``sc`` simulates: its full TOML (every default
    explicit, floats exact), with each file-valued key (a ``Text`` field naming a file, e.g. the csv
    reference's ``path``) replaced by the sha256 of the file's bytes."""
    import tomli_w

    from ..config import to_plain, scenario_to_dict
    from ..schema import Text, spec_fields

    d = scenario_to_dict(sc)
    pairs = [(sc.controller, d.get("controller")), (sc.reference, d.get("reference")), (sc.sensors, d.get("sensors"))]
    pairs += list(zip(sc.disturbances, d.get("disturbance", [])))
    for comp, table in pairs:
        if not isinstance(table, dict):
            continue
        for f in spec_fields(comp):
            v = table.get(f.name)
            if isinstance(f.metadata["spec"], Text) and isinstance(v, str):
                digest = _file_digest(v)
                if digest is not None:
                    table[f.name] = digest
    return hashlib.sha256(tomli_w.dumps(to_plain(d)).encode()).hexdigest()[:16]


def _draws(sc, n, offset, other_plants=False):
    """(plants {key: (n,)}, seeds (n,)) for n Monte Carlo runs of ``sc``: the plants drawn from its
    uncertainty (none: its own plant) and the sensor seeds ``kneelab.seeds.child_seeds(sc.seed, n, offset)``
    (the same convention as ``kneelab compare``)."""
    u = sc.uncertainty
    plants = {}
    if u is not None and n > 0:
        if other_plants:
            u = replace(u, seed=u.seed + 1)
        plants = u.draw(sc.true_plant, n)  # around the simulated leg ([plant], else [model]), as compare draws
    if sc.sensors.random:
        seeds = child_seeds(sc.seed, n, offset)
    else:
        seeds = np.full(n, sc.seed, dtype=np.int64)
    return plants, seeds


def run_parts(b) -> dict:
    """The cost's parts per run of a BatchResult (NaN where the run diverged)."""
    return {
        "tracking": np.sum(b.rms_error, axis=1),
        "torque": np.sum(b.rms_torque, axis=1),
        "torque_rate": np.sum(b.rms_torque_rate, axis=1),
        "saturation": np.max(b.saturated_fraction, axis=1),
    }


def run_cost(per, b, duration, weights, diverged_cost) -> np.ndarray:
    c = np.zeros(len(b.success))
    for p, w in weights.items():
        if w:
            c = c + w * per[p]
    bad = ~b.success | ~np.isfinite(c)
    ft = np.where(np.isfinite(b.failure_time), b.failure_time, 0.0)
    return np.where(bad, diverged_cost * (2.0 - np.clip(ft / duration, 0.0, 1.0)), c)


# --------------------------------------------------------------------- reading the file
def _read(path: Path) -> dict:
    from ..config import read_toml

    return read_toml(path, "the tuning file", what="tuning file", fix="give a scenario or suite .toml with a [tuning] table",
                     empty="give a scenario or a suite with a [tuning] table (docs/tuning.md)")[0]


def load_problem(path) -> Problem:
    """Read a scenario file or a suite file that has a ``[tuning]`` table (see the module docstring)."""
    path = Path(path) if isinstance(path, (str, Path)) else path
    return problem_from_dict(_read(path), path)


def problem_from_dict(d: dict, path) -> Problem:
    """:func:`load_problem` on the parsed table ``d`` of the file ``path`` (its files are found
    relative to it); ``d`` is not changed. ``kneelab benchmark`` builds one per controller."""
    from ..compare import suite_from_dict
    from ..config import experiment_from_dict
    from ..experiment import refuse_wrappers

    path = Path(path)
    d = copy.deepcopy(d)
    where = str(path)
    t = d.pop("tuning", None)
    if t is None:
        raise ConfigError(
            f"{where}: no [tuning] table; add one with the bounds to search, e.g.\n"
            "  [tuning]\n  bounds = { c1 = [1.0, 50.0], c2 = [1.0, 50.0], c3 = [1.0, 50.0], c4 = [1.0, 50.0] }"
        )
    if not isinstance(t, dict):
        raise ConfigError(f"{where}: tuning must be a table, got {kind_of(t)}")
    for k in t:
        if k not in TUNING_KEYS:
            raise ConfigError(f"{where}: unknown key tuning.{printable_key(k)}; allowed keys: {', '.join(TUNING_KEYS)}")
    suite_seeds = 1
    try:
        if "suite" in d:
            _name, scenarios, suite_seeds, controllers, unc = suite_from_dict(d, path)
            if len(controllers) > 1:
                raise ConfigError(
                    f"{where}: a tuning suite tunes one controller; it has {len(controllers)} [[controller]] tables "
                    f"({', '.join(lb for lb, _ in controllers)}): keep one"
                )
            training = []
            for label, sc in scenarios:
                changes = {}
                if controllers:
                    changes["controller"] = controllers[0][1]
                if unc is not None:
                    changes["uncertainty"] = unc
                training.append((label, sc.replace(**changes) if changes else sc))
        else:
            exp = experiment_from_dict(copy.deepcopy(d), name=path.stem, base_dir=path.parent)
            refuse_wrappers(exp, "kneelab tune", allowed=("uncertainty",))
            training = [(path.stem, exp)]
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    types = {sc.controller.type_name for _, sc in training}
    if len(types) > 1:
        raise ConfigError(f"{where}: the training scenarios use different controllers ({', '.join(sorted(types))}); give one [[controller]]")
    ctrl = training[0][1]._given_controller
    if ctrl.type_name == "none":
        raise ConfigError(f"{where}: the scenario has no controller to tune; give a [controller] table")
    try:
        space = SearchSpace(ctrl, t.get("bounds"))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    cost_t = t.get("cost", None)
    if cost_t is None:
        weights = dict(DEFAULT_WEIGHTS)
    else:
        if not isinstance(cost_t, dict):
            raise ConfigError(f"{where}: tuning.cost must be a table of part = weight, got {kind_of(cost_t)}")
        weights = {}
        for k, v in cost_t.items():
            if k not in COST_PARTS:
                raise ConfigError(f"{where}: unknown cost part tuning.cost.{printable_key(k)}; the parts are {', '.join(COST_PARTS)}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v) or v < 0:
                raise ConfigError(f"{where}: tuning.cost.{k} = {brief(v)} must be a finite weight >= 0")
            weights[k] = float(v)
        if not any(weights.values()):
            raise ConfigError(f"{where}: every tuning.cost weight is 0; give at least one part a weight > 0")
    popsize = _int(t, "popsize", DEFAULT_POPSIZE, 4, 10_000, f"{where}: tuning")
    draws = _int(t, "draws", suite_seeds, 1, MAX_DRAWS, f"{where}: tuning")
    hdraws = _int(t, "holdout_draws", 10, 0, MAX_DRAWS, f"{where}: tuning")
    dc = t.get("diverged_cost", DEFAULT_DIVERGED_COST)
    if isinstance(dc, bool) or not isinstance(dc, (int, float)) or not (_finite(dc) and dc > 0):
        raise ConfigError(f"{where}: tuning.diverged_cost = {brief(dc)} must be a finite number > 0")
    objectives, cap = _objectives(t, where)
    holdout = []
    for f, sc in holdout_files(t, path, where, "kneelab tune", "walk-fast.toml"):
        try:
            sc = sc.replace(controller=ctrl)
        except ConfigError as exc:
            raise ConfigError(f"{where}: held-out scenario {f!r} cannot run the tuned controller: {exc}") from None
        holdout.append((Path(f).stem, sc))
    return Problem(str(path), training, holdout, space, weights, popsize, draws, hdraws, float(dc), objectives, cap)


def holdout_files(t: dict, path, where: str, command: str, example: str) -> list:
    """``[(name, Experiment)]``: the files ``tuning.holdout`` names (relative to ``path``'s folder),
    each checked (a list of names, files that exist) and read, with no wrapper table but
    ``[uncertainty]``; ``command`` names the reader in the refusal, ``example`` is a file name for
    the fix."""
    from ..config import load_experiment
    from ..experiment import refuse_wrappers

    hold = t.get("holdout", [])
    if not isinstance(hold, list) or not all(isinstance(f, str) for f in hold):
        raise ConfigError(f'{where}: tuning.holdout must be a list of scenario file names, e.g. ["{example}"]')
    out = []
    for f in hold:
        p = Path(f) if Path(f).is_absolute() else Path(path).parent / f
        if not p.is_file():
            raise ConfigError(f"{where}: tuning.holdout names {f[:200]!r}, which does not exist (looked for {str(p)[:200]!r})")
        exp = load_experiment(p)
        refuse_wrappers(exp, f"{command}'s held-out scenario {f!r}", allowed=("uncertainty",))
        out.append((f, exp))
    return out


def _objectives(t: dict, where: str):
    """``tuning.objectives`` (a tuple of two or more distinct cost parts, or () when absent) and
    ``tuning.torque_cap`` (N m or None), checked."""
    obj = t.get("objectives")
    cap = t.get("torque_cap")
    if obj is None:
        if cap is not None:
            raise ConfigError(f"{where}: tuning.torque_cap chooses a point of a Pareto front; give tuning.objectives = "
                              "[\"tracking\", \"torque\"] with it, or remove it")
        return (), None
    if not isinstance(obj, list) or not all(isinstance(o, str) for o in obj):
        raise ConfigError(f"{where}: tuning.objectives = {brief(obj)} must be a list of the cost's parts, e.g. [\"tracking\", \"torque\"]")
    for o in obj:
        if o not in COST_PARTS:
            raise ConfigError(f"{where}: tuning.objectives names {brief(o)}, which is not a part of the cost; the parts are "
                              f"{', '.join(COST_PARTS)}")
    if len(set(obj)) != len(obj):
        raise ConfigError(f"{where}: tuning.objectives = {brief(obj)} names a part twice; give each once")
    if len(obj) < 2:
        raise ConfigError(f"{where}: tuning.objectives = {brief(obj)} has one part; give two or more for a Pareto front "
                          "(one part is tuning.cost with that weight)")
    if cap is not None:
        if isinstance(cap, bool) or not isinstance(cap, (int, float)) or not (_finite(cap) and cap > 0):
            raise ConfigError(f"{where}: tuning.torque_cap = {brief(cap)} must be a finite RMS torque > 0 in N m")
        if "torque" not in obj or "tracking" not in obj:
            raise ConfigError(f"{where}: tuning.torque_cap chooses the best tracking under a torque cap; "
                              "tuning.objectives must name both \"tracking\" and \"torque\"")
        cap = float(cap)
    return tuple(obj), cap


def fingerprint_diff(old: dict, new: dict) -> list[str]:
    """The top-level keys whose values differ, e.g. ``["bounds", "optimizers"]``."""
    keys = sorted(set(old) | set(new))
    return [k for k in keys if json.dumps(old.get(k), sort_keys=True) != json.dumps(new.get(k), sort_keys=True)]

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
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..backends import Job
from ..errors import ConfigError
from ..schema import Integer, Names, Real, Table, check_fields, keys_from_table, param
from ..text import kind_of
from ..seeds import child_seeds
from .space import SearchSpace

COST_PARTS = ("tracking", "torque", "torque_rate", "saturation")
DEFAULT_WEIGHTS = {"tracking": 1.0}  #: with no [tuning.cost] table
DEFAULT_POPSIZE = 30
DEFAULT_DIVERGED_COST = 1000.0
MAX_DRAWS = 10_000


@dataclass(frozen=True)
class TuningKeys:
    """The ``[tuning]`` table of a scenario or suite file, each key checked by its Spec
    (:func:`kneelab.schema.check_fields`); :func:`load_problem` adds what needs the file's runs
    (the bounds against the controller, the held-out files, the objectives' cross-checks)."""

    bounds: dict | None = param(None, Table(what="a table of gain = [low, high]", optional=True),
                                "the gains searched and their ranges (required; docs: the bound names below)")
    cost: dict | None = param(None, Table(what="a table of part = weight", optional=True),
                              "the weights of the cost's parts (`[tuning.cost]`, below); absent: tracking = 1")
    popsize: int = param(DEFAULT_POPSIZE, Integer(low=4, high=10_000, what="a whole number from 4 to 10000"),
                         "agents per generation")
    draws: int | None = param(None, Integer(low=1, high=MAX_DRAWS, optional=True, what=f"a whole number from 1 to {MAX_DRAWS}"),
                              "Monte Carlo runs per training scenario (plants from [uncertainty], noise seeds); "
                              "absent: a suite's suite.seeds, else 1")
    holdout: tuple = param((), Names(item="scenario file name", example='["walk-fast.toml"]'),
                           "held-out scenario files (relative to this file), evaluated on the result only")
    holdout_draws: int = param(10, Integer(low=0, high=MAX_DRAWS, what=f"a whole number from 0 to {MAX_DRAWS}"),
                               "Monte Carlo runs per scenario on the held-out set")
    diverged_cost: float = param(DEFAULT_DIVERGED_COST, Real(positive=True, what="a finite number > 0"),
                                 "the cost of a diverged run (times 2 - t_fail / duration)")
    objectives: tuple | None = param(None, Names(item="part", options=COST_PARTS, among="the cost", distinct=True, at_least=2,
                                                 example='["tracking", "torque"]', optional=True,
                                                 why="for a Pareto front (one part is tuning.cost with that weight)"),
                                     "the cost's parts searched as separate objectives (optimizer nsga2); absent: one weighted cost")
    torque_cap: float | None = param(None, Real(positive=True, optional=True,
                                                what="a finite RMS torque > 0 in N m"),
                                     "with objectives naming tracking and torque: the chosen point is the best tracking "
                                     "with RMS torque <= it")

    def __post_init__(self):
        check_fields(self, "tuning")


@dataclass(frozen=True)
class CostWeights:
    """The ``[tuning.cost]`` table: the weight of each part of the per-run cost; a part it does not name weighs 0."""

    tracking: float | None = param(None, Real(nonnegative=True, optional=True, what="a finite weight >= 0"),
                                   "RMS tracking error, rad (sum over joints)")
    torque: float | None = param(None, Real(nonnegative=True, optional=True, what="a finite weight >= 0"),
                                 "RMS torque, N m (sum over joints)")
    torque_rate: float | None = param(None, Real(nonnegative=True, optional=True, what="a finite weight >= 0"),
                                      "RMS torque rate, N m/s (sum over joints)")
    saturation: float | None = param(None, Real(nonnegative=True, optional=True, what="a finite weight >= 0"),
                                     "fraction of samples saturated (the larger of the joints)")

    def __post_init__(self):
        check_fields(self, "tuning.cost")


def tuning_keys(t, where: str) -> TuningKeys:
    """``[tuning]`` (the dict ``t``) checked by :class:`TuningKeys`; a message starts with ``where``."""
    if not isinstance(t, dict):
        raise ConfigError(f"{where}: tuning must be a table, got {kind_of(t)}")
    return keys_from_table(TuningKeys, t, "tuning", where)


def cost_weights(cost_t, where: str) -> dict:
    """``{part: weight}`` of ``[tuning.cost]`` (``cost_t``, None: :data:`DEFAULT_WEIGHTS`), in the
    file's order (the cost sums its parts in that order), checked by :class:`CostWeights`."""
    if cost_t is None:
        return dict(DEFAULT_WEIGHTS)
    w = keys_from_table(CostWeights, cost_t, "tuning.cost", where, unknown="unknown cost part", allowed="the parts are")
    weights = {k: getattr(w, k) for k in cost_t}
    if not any(weights.values()):
        raise ConfigError(f"{where}: every tuning.cost weight is 0; give at least one part a weight > 0")
    return weights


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
    keys = tuning_keys(t, where)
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
        space = SearchSpace(ctrl, keys.bounds)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    weights = cost_weights(keys.cost, where)
    draws = keys.draws if keys.draws is not None else suite_seeds
    objectives, cap = _objectives(keys, where)
    holdout = []
    for f, sc in holdout_files(keys.holdout, path, where, "kneelab tune"):
        try:
            sc = sc.replace(controller=ctrl)
        except ConfigError as exc:
            raise ConfigError(f"{where}: held-out scenario {f!r} cannot run the tuned controller: {exc}") from None
        holdout.append((Path(f).stem, sc))
    return Problem(str(path), training, holdout, space, weights, keys.popsize, draws, keys.holdout_draws, keys.diverged_cost,
                   objectives, cap)


def holdout_files(hold, path, where: str, command: str) -> list:
    """``[(name, Experiment)]``: the files ``hold`` (``tuning.holdout``, checked by
    :class:`TuningKeys`) names, relative to ``path``'s folder, each an existing file read with no
    wrapper table but ``[uncertainty]``; ``command`` names the reader in the refusal."""
    from ..config import load_experiment
    from ..experiment import refuse_wrappers

    out = []
    for f in hold:
        p = Path(f) if Path(f).is_absolute() else Path(path).parent / f
        if not p.is_file():
            raise ConfigError(f"{where}: tuning.holdout names {f[:200]!r}, which does not exist (looked for {str(p)[:200]!r})")
        exp = load_experiment(p)
        refuse_wrappers(exp, f"{command}'s held-out scenario {f!r}", allowed=("uncertainty",))
        out.append((f, exp))
    return out


def _objectives(keys: TuningKeys, where: str):
    """``tuning.objectives`` (a tuple of two or more distinct cost parts, or () when absent) and
    ``tuning.torque_cap`` (N m or None), each checked by :class:`TuningKeys`, checked together."""
    obj, cap = keys.objectives, keys.torque_cap
    if obj is None:
        if cap is not None:
            raise ConfigError(f"{where}: tuning.torque_cap chooses a point of a Pareto front; give tuning.objectives = "
                              "[\"tracking\", \"torque\"] with it, or remove it")
        return (), None
    if cap is not None and ("torque" not in obj or "tracking" not in obj):
        raise ConfigError(f"{where}: tuning.torque_cap chooses the best tracking under a torque cap; "
                          "tuning.objectives must name both \"tracking\" and \"torque\"")
    return obj, cap


def fingerprint_diff(old: dict, new: dict) -> list[str]:
    """The top-level keys whose values differ, e.g. ``["bounds", "optimizers"]``."""
    keys = sorted(set(old) | set(new))
    return [k for k in keys if json.dumps(old.get(k), sort_keys=True) != json.dumps(new.get(k), sort_keys=True)]


def keys_tables() -> str:
    """The keys of ``[tuning]`` and ``[tuning.cost]`` as Markdown (``docs/tuning.md``'s ``<!-- tuning-keys -->``)."""
    from ..schema import keys_markdown

    return (f"### `[tuning]`\n\n{keys_markdown(TuningKeys)}\n\n"
            f"### `[tuning.cost]`\n\n(no table: `tracking = 1`; a part the table does not name weighs 0; at least one "
            f"weight must be > 0)\n\n{keys_markdown(CostWeights)}\n")

"""Experiment: what a scenario file says, one run and what wraps it.

A :class:`~kneelab.scenario.Scenario` is one pure run: model, plant, controller, reference,
disturbances, sensors and the simulation settings, which :func:`kneelab.simulate` runs. A file may
say more: ``[uncertainty]`` (the Monte Carlo plants that ``kneelab compare`` and ``kneelab tune``
draw), ``[supervisor]`` and ``[[fault]]`` (run tick by tick behind the safety supervisor, faults
injected: :func:`kneelab.runtime.sil.simulate_sil`). An ``Experiment`` holds the scenario and those
wrappers, so that one file means one thing to the API and to the command line:

* ``kneelab.load_experiment(path)`` reads any scenario file; ``experiment.run()`` does what
  ``kneelab simulate`` does with it (supervised when it has a supervisor or faults; otherwise the
  scenario's one run, on its nominal plant: the uncertainty is for compare and tune);
* ``kneelab.load_scenario(path)`` reads a file that is one run and refuses one with wrapper tables,
  naming ``load_experiment``; ``kneelab.simulate`` takes only a Scenario.

The scenario's fields are readable on the experiment (``experiment.duration``), and
``experiment.replace(...)`` takes the fields of both.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from .errors import ConfigError
from .scenario import Scenario, tuple_of
from .schema import ArgumentError, CheckedCall, closest
from .text import brief
from .uncertainty import Uncertainty

#: the tables of a scenario file that wrap its run, and what runs each
WRAPPERS = {
    "uncertainty": "kneelab compare / kneelab tune (Monte Carlo plants)",
    "supervisor": "experiment.run() or kneelab.runtime.sil.simulate_sil (tick by tick, supervised)",
    "faults": "experiment.run() or kneelab.runtime.sil.simulate_sil (faults injected)",
}
_SCENARIO_FIELDS = frozenset(f.name for f in dataclasses.fields(Scenario))


@dataclass(frozen=True, eq=False)
class Experiment(metaclass=CheckedCall):
    """One run (``scenario``) and what wraps it: ``uncertainty`` (a
    :class:`kneelab.uncertainty.Uncertainty` or None), ``supervisor`` (a
    :class:`kneelab.runtime.Supervisor` or None) and ``faults`` (a tuple of
    :class:`kneelab.runtime.faults.Fault`, each within the run's duration)."""

    scenario: Scenario
    uncertainty: object = None
    supervisor: object = None
    faults: tuple = ()

    positional_keys = ("scenario",)

    def __post_init__(self):
        from .runtime.faults import Fault
        from .runtime.supervisor import Supervisor

        if isinstance(self.scenario, Experiment):
            raise ConfigError("Experiment.scenario is an Experiment; give its .scenario")
        if not isinstance(self.scenario, Scenario):
            raise ConfigError(f"Experiment.scenario must be a kneelab.Scenario, got {type(self.scenario).__name__}")
        if self.uncertainty is not None and not isinstance(self.uncertainty, Uncertainty):
            raise ConfigError(f"uncertainty must be a kneelab.uncertainty.Uncertainty or None, got {type(self.uncertainty).__name__}")
        if self.supervisor is not None and not isinstance(self.supervisor, Supervisor):
            raise ConfigError(f"supervisor must be a kneelab.runtime.Supervisor or None, got {type(self.supervisor).__name__}")
        faults = tuple_of(self.faults, Fault, "faults", "faults=(f,)", "is not a kneelab.runtime.faults.Fault")
        object.__setattr__(self, "faults", faults)
        for i, f in enumerate(faults):
            if f.time >= self.scenario.duration:
                raise ConfigError(f"fault[{i}].time = {f.time:g} s is outside the run (duration = {self.scenario.duration:g} s); "
                                  "give a time before the end")

    @property
    def not_a_scenario(self) -> str:
        """What simulate() says when given this experiment (the engine does not import this module)."""
        return (f"{self.scenario.name}: simulate takes a Scenario (one run); this is an Experiment with "
                f"{', '.join(self.wrappers()) or 'no wrappers'}: run it with experiment.run() (what kneelab simulate does), "
                "or simulate experiment.scenario for the bare run")

    @property
    def supervised(self) -> bool:
        """Whether the file's run is tick by tick behind a supervisor (a supervisor or faults)."""
        return self.supervisor is not None or bool(self.faults)

    def wrappers(self) -> list[str]:
        """The wrapper tables this experiment has (``uncertainty``, ``supervisor``, ``faults``)."""
        return [k for k in WRAPPERS if getattr(self, k) not in (None, ())]

    def __getattr__(self, name):  # the scenario's fields and properties, read through
        if name.startswith("__") or name == "scenario":
            raise AttributeError(name)
        if hasattr(Scenario, name) or name in _SCENARIO_FIELDS or name == "_given_controller":
            return getattr(self.scenario, name)
        raise AttributeError(f"Experiment has no attribute {name!r}")

    def replace(self, **changes) -> "Experiment":
        """A copy with fields of the experiment (``uncertainty``, ``supervisor``, ``faults``,
        ``scenario``) or of its scenario (``duration``, ``controller``, ...) changed."""
        own = {k: changes.pop(k) for k in list(changes) if k in ("scenario", "uncertainty", "supervisor", "faults")}
        unknown = sorted(set(changes) - _SCENARIO_FIELDS)
        if unknown:
            names = _SCENARIO_FIELDS | {"scenario", "uncertainty", "supervisor", "faults"}
            raise ArgumentError(f"Experiment has no field {brief(unknown[0], 40)}{closest(unknown[0], names)}; "
                                f"fields: {', '.join(sorted(names))}")
        sc = own.pop("scenario", self.scenario)
        if changes:
            sc = sc.replace(**changes)
        return dataclasses.replace(self, scenario=sc, **own)

    def run(self, *, engine: str = "compiled", throw: bool = True, progress: bool = False):
        """What ``kneelab simulate`` runs for this file: with a supervisor or faults, the
        supervised tick-by-tick run (a :class:`kneelab.runtime.sil.SilRun`, on simulated time);
        otherwise ``kneelab.simulate(self.scenario)`` (a :class:`kneelab.Result`; the nominal plant:
        ``uncertainty`` is drawn by compare and tune, not here)."""
        if self.supervised:
            if engine != "compiled":
                raise ConfigError(f"engine = {engine!r} does not apply to a run with a supervisor or faults (it runs tick by tick); "
                                  "leave the engine at 'compiled'")
            from .runtime.sil import simulate_sil

            return simulate_sil(self.scenario, supervisor=self.supervisor, faults=self.faults, progress=progress)
        from .engine import simulate

        return simulate(self.scenario, engine=engine, throw=throw, progress=progress)


def as_experiment(x) -> Experiment:
    """``x`` as an Experiment (a Scenario is wrapped with no uncertainty, supervisor or faults)."""
    return x if isinstance(x, Experiment) else Experiment(x)


def refuse_wrappers(exp: Experiment, what: str, allowed=()) -> None:
    """A ConfigError when ``exp`` has wrapper tables that ``what`` does not run (so none is ignored)."""
    extra = [k for k in exp.wrappers() if k not in allowed]
    if extra:
        tables = ", ".join("[[fault]]" if k == "faults" else f"[{k}]" for k in extra)
        raise ConfigError(f"{exp.scenario.name}: {what} does not run {tables}; remove {'them' if len(extra) > 1 else 'it'}, "
                          f"or run the file with {WRAPPERS[extra[0]]}")

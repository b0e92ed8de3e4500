"""kneelab: model, control, tune and stress-test powered prosthetic-leg controllers.

Conventions (docs/conventions.md): q = [theta1, theta2] absolute link angles from the vertical
(the paper's eq. 1), x = [q, qd], arrays time-first (N, 2), SI units throughout.
"""

from . import controllers, disturbances, keydocs, metrics, references, runtime, scenarios, schema, seeds
from .check import check_component, check_controller
from .config import experiment_from_dict, load_experiment, load_scenario, scenario_from_dict, scenario_to_toml
from .controllers import (
    PID,
    AdaptiveBackstepping,
    Backstepping,
    BacksteppingSlidingMode,
    ComputedTorque,
    ControlOutput,
    Controller,
    SlidingMode,
    ZeroTorque,
)
from .engine import simulate, simulate_batch
from .errors import ConfigError, KneelabError, SimulationError
from .experiment import Experiment
from .model import LegParams, TwoLinkLeg
from .references import RefSample
from .result import BatchResult, Result
from .scenario import Scenario
from .schema import register
from .sensors import Sensors

__version__ = "0.2.0"

__all__ = [
    "PID",
    "AdaptiveBackstepping",
    "Backstepping",
    "BacksteppingSlidingMode",
    "BatchResult",
    "ComputedTorque",
    "ConfigError",
    "ControlOutput",
    "Controller",
    "Experiment",
    "KneelabError",
    "LegParams",
    "RefSample",
    "Result",
    "Scenario",
    "Sensors",
    "SimulationError",
    "SlidingMode",
    "TwoLinkLeg",
    "ZeroTorque",
    "check_component",
    "check_controller",
    "controllers",
    "disturbances",
    "experiment_from_dict",
    "keydocs",
    "load_experiment",
    "load_scenario",
    "metrics",
    "references",
    "register",
    "runtime",
    "scenario_from_dict",
    "scenario_to_toml",
    "scenarios",
    "schema",
    "seeds",
    "simulate",
    "simulate_batch",
]

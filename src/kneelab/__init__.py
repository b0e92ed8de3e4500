"""kneelab: model, control, tune and stress-test powered prosthetic-leg controllers.

Conventions (docs/conventions.md): q = [theta1, theta2] absolute link angles from the vertical
(the paper's eq. 1), x = [q, qd], arrays time-first (N, 2), SI units throughout.
"""

from . import controllers, disturbances, metrics, references, scenarios
from .config import load_scenario, scenario_from_dict, scenario_to_toml
from .controllers import AdaptiveBackstepping, Backstepping, ControlOutput, Controller, ZeroTorque
from .engine import simulate, simulate_batch
from .errors import ConfigError, KneelabError, SimulationError
from .model import LegParams, TwoLinkLeg
from .references import RefSample
from .result import Result
from .scenario import Scenario

__version__ = "0.1.0"

__all__ = [
    "AdaptiveBackstepping",
    "Backstepping",
    "ConfigError",
    "ControlOutput",
    "Controller",
    "KneelabError",
    "LegParams",
    "RefSample",
    "Result",
    "Scenario",
    "SimulationError",
    "TwoLinkLeg",
    "ZeroTorque",
    "controllers",
    "disturbances",
    "load_scenario",
    "metrics",
    "references",
    "scenario_from_dict",
    "scenario_to_toml",
    "scenarios",
    "simulate",
    "simulate_batch",
]

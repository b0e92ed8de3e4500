"""The leg model: parameters and the equations of motion."""

from .leg import ACTUATION, GRAVITY_CONVENTIONS, TwoLinkLeg
from .params import LegParams

__all__ = ["ACTUATION", "GRAVITY_CONVENTIONS", "LegParams", "TwoLinkLeg"]

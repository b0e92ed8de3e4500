"""The leg model: parameters and the equations of motion."""

from .leg import GRAVITY_CONVENTIONS, TwoLinkLeg
from .params import LegParams

__all__ = ["GRAVITY_CONVENTIONS", "LegParams", "TwoLinkLeg"]

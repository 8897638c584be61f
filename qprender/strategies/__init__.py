"""Rendering strategies: each one a QP on its decision variable and a closed form."""

from .actuator_space import ActuatorSpace
from .base import Strategy
from .force_space import ForceSpace
from .naive import Naive
from .operational_space import OperationalSpace, StiffnessEstimator

__all__ = [
    "ActuatorSpace",
    "ForceSpace",
    "Naive",
    "OperationalSpace",
    "StiffnessEstimator",
    "Strategy",
]

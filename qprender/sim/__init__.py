"""The pure-kinematic simulator (device kind ``sim``)."""

from .finger import RELAXED, FingerModel, UserSpring, UserTorque, holding, relaxed
from .sensors import SensorModel
from .simulator import SimTruth, Simulator

__all__ = ["RELAXED", "FingerModel", "SensorModel", "SimTruth", "Simulator", "UserSpring",
           "UserTorque", "holding", "relaxed"]

"""The pure-kinematic simulator (device kind ``sim``)."""

from .finger import FingerModel, UserTorque, relaxed
from .sensors import SensorModel
from .simulator import SimTruth, Simulator

__all__ = ["FingerModel", "SensorModel", "SimTruth", "Simulator", "UserTorque", "relaxed"]

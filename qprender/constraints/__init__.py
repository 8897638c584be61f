"""Constraints: inequality rows written once against the actuator (or pose) map."""

from .actuator_rate_limit import ActuatorRateLimit
from .actuator_saturation import ActuatorSaturation
from .base import Constraint, RowContext
from .energy_tank import EnergyTank
from .observer import PassivityObserver
from .passivity_controller import PassivityController
from .proxy_joint_limits import ProxyJointLimits

__all__ = [
    "ActuatorRateLimit",
    "ActuatorSaturation",
    "Constraint",
    "EnergyTank",
    "PassivityController",
    "PassivityObserver",
    "ProxyJointLimits",
    "RowContext",
]

"""Device kinematics: finger pose from input joints, J = ∂x/∂q (actuated columns first)."""

from .base import Kinematics
from .constant import ConstantJacobian
from .hand import Hand
from .surrogate_finger import FingerGeometry, SurrogateFinger

__all__ = ["ConstantJacobian", "FingerGeometry", "Hand", "Kinematics", "SurrogateFinger"]

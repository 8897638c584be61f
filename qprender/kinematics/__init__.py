"""Device kinematics: finger pose from input joints, J = ∂x/∂q (actuated columns first)."""

from .base import FingerChain, Kinematics
from .hand import Hand
from .surrogate_finger import FingerGeometry, SurrogateFinger

__all__ = ["FingerChain", "FingerGeometry", "Hand", "Kinematics", "SurrogateFinger"]

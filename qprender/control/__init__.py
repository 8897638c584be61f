"""Control: the force loop (and, with the control-loop issue, the controller and safety)."""

from .force_loop import ForceLoop

__all__ = ["ForceLoop"]

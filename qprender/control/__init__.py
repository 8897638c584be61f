"""Control: the force loop, one control step and a simulated-clock run."""

from .force_loop import ForceLoop
from .loop import LoopState, StepRecord, control_step, run

__all__ = ["ForceLoop", "LoopState", "StepRecord", "control_step", "run"]

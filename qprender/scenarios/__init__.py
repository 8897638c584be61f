"""Scenarios: what the renderer should render, and what a simulated user does."""

from .base import Scenario
from .free_motion import FreeMotion
from .grasp_and_release import GraspAndRelease
from .trajectory_tracking import TrajectoryTracking
from .virtual_grasp import VirtualGrasp

__all__ = ["FreeMotion", "GraspAndRelease", "Scenario", "TrajectoryTracking", "VirtualGrasp"]

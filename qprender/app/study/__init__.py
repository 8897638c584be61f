"""Reproduce the paper's experiments in simulation: virtual grasping and trajectory tracking
with simulated subjects, a stiffness sweep, statistics and figures (``qprender study``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from .conditions import CONDITIONS
from .config import Study, StudyConfig, load_study
from .metrics import paired_t, rms_ratio
from .reachable import reachable_set
from .results import PairedTest, ReachableSet, StudyResult, Task, TaskResult, Trace, Trajectory
from .runner import compute_study, run_tasks, tasks
from .settings import Settings
from .subjects import Population, Subject, sample_subjects


def run_study(study: Study, out: Path, jobs: int = 1, backend: str = "joblib",
              scheduler: str | None = None,
              progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run every trial of ``study`` and compute its statistics
    (:func:`~qprender.app.study.runner.compute_study`), then write tables, figures and the
    summary to ``out`` (:func:`~qprender.app.study.report.write`)."""
    from .report import write

    return write(compute_study(study, jobs, backend, scheduler, progress), out)


__all__ = [
    "CONDITIONS", "PairedTest", "Population", "ReachableSet", "Settings", "Study",
    "StudyConfig", "StudyResult", "Subject", "Task", "TaskResult", "Trace", "Trajectory",
    "compute_study", "load_study", "paired_t", "reachable_set", "rms_ratio", "run_study",
    "run_tasks", "sample_subjects", "tasks",
]

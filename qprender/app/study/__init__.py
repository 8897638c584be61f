"""Reproduce the paper's experiments in simulation: virtual grasping and trajectory tracking
with simulated subjects, a stiffness sweep, statistics and figures (``qprender study``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from .conditions import CONDITIONS
from .config import Study, StudyConfig, load_study
from .experiment import Trace
from .metrics import PairedTest, paired_t, rms_ratio
from .reachable import ReachableSet, reachable_set
from .runner import Task, TaskResult, run_tasks, tasks
from .settings import Settings
from .subjects import Population, Subject, sample_subjects


def run_study(study: Study, out: Path, jobs: int = 1, backend: str = "joblib",
              scheduler: str | None = None,
              progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run every trial of ``study`` and write tables, figures and the summary to ``out``."""
    from .report import write

    results = run_tasks(study, tasks(study), jobs, backend, scheduler, progress)
    return write(study, results, out)


__all__ = [
    "CONDITIONS", "PairedTest", "Population", "ReachableSet", "Settings", "Study",
    "StudyConfig", "Subject", "Task", "TaskResult", "Trace", "load_study", "paired_t",
    "reachable_set", "rms_ratio", "run_study", "run_tasks", "sample_subjects", "tasks",
]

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
from .results import (
    PairedTest,
    ReachableSet,
    StudyResult,
    Task,
    TaskResult,
    Trace,
    Trajectory,
    rows,
)
from .runner import StudyStopped, compute_study, run_tasks, tasks, trial_keys
from .settings import Settings
from .store import TrialStore
from .subjects import Population, Subject, sample_subjects


def run_study(study: Study, out: Path, jobs: int = 1, backend: str = "joblib",
              scheduler: str | None = None,
              progress: Callable[[int, int], None] | None = None,
              stop: Callable[[], bool] | None = None, resume: bool = True,
              engine: str = "batch") -> dict[str, Any]:
    """Run every trial of ``study`` and compute its statistics
    ([`compute_study()`][qprender.app.study.runner.compute_study]), then write tables, figures and
    the
    summary to ``out`` (`write()`).

    Each finished trial is stored in ``out/trials/`` as it ends
    ([`TrialStore`][qprender.app.study.store.TrialStore]); trials stored there by an earlier run
    of the same study (same trial, same inputs, same code) are taken, not run again.

    Args:
        stop: asked after each trial; once true, the study writes a partial report (the
            finished trials' metrics.csv and a summary.md marked partial) and raises
            [`StudyStopped`][qprender.app.study.runner.StudyStopped].
        resume: ``False`` forgets the stored trials first and runs every trial.
        engine: ``"batch"`` (a scenario's trials together, every subject and condition) or
            ``"trial"`` (one at a time); see
            [`run_tasks()`][qprender.app.study.runner.run_tasks].

    Raises:
        StudyStopped: ``stop()`` turned true before the last trial ended (the partial
            report is written).
    """
    from .report import write, write_partial

    store = TrialStore(out)
    if not resume:
        store.clear()
    try:
        result = compute_study(study, jobs, backend, scheduler, progress, store, stop,
                               engine)
    except StudyStopped as stopped:
        write_partial(study, rows(stopped.trials), stopped.total, out)
        store.mark_partial(True)
        raise
    summary = write(result, out, jobs)
    store.mark_partial(False)
    return summary


__all__ = [
    "CONDITIONS", "PairedTest", "Population", "ReachableSet", "Settings", "Study",
    "StudyConfig", "StudyResult", "StudyStopped", "Subject", "Task", "TaskResult", "Trace",
    "Trajectory", "TrialStore", "compute_study", "load_study", "paired_t", "reachable_set",
    "rms_ratio", "run_study", "run_tasks", "sample_subjects", "tasks", "trial_keys",
]

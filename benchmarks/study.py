"""Study throughput: a study's trials on the batch engine, condition by condition, beside the
trial engine on the same trials' first subject, in the same run.

Each (experiment, trajectory, stiffness, condition) group of the study is one batch of all
its subjects, timed inside the worker that runs it (its trials' set-up included); the
trial engine runs the group's first subject alone, timed the same way. A row reports the
simulated trial-seconds per wall second of both, on one core, and their ratio; the
report's total is the whole study on the batch engine with ``jobs`` processes (as
``qprender study`` groups it: one batch per scenario), wall time from the first task to
the last.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from qprender.app.study import runner
from qprender.app.study.config import Study, load_study


@dataclass
class ConditionRow:
    """One condition of one scenario: its trials on the batch engine and the first
    subject's on the trial engine."""

    experiment: str
    trajectory: str
    stiffness: float
    condition: str
    trials: int
    trial_seconds: float
    batch_s: float
    batch_rate: float  #: simulated trial-seconds per wall second, one core
    trial_s: float  #: the first subject's trial on the trial engine [s]
    trial_rate: float
    speedup: float


@dataclass
class StudyBench:
    config: str
    trials: int
    trial_seconds: float
    jobs: int
    wall_s: float  #: the whole study's trials on the batch engine, ``jobs`` processes
    rate: float  #: trial-seconds per wall second over the whole study
    rows: list[ConditionRow]

    def table(self) -> list[dict[str, Any]]:
        return [asdict(r) for r in self.rows]


def _duration(study: Study, task: runner.Task, centers: dict[str, Any]) -> float:
    return float(runner._scenario(study, task, centers)[1])


def _timed_batch(study: Study, group: list[runner.Task], centers: dict[str, Any]
                 ) -> float:
    start = time.perf_counter()
    runner.run_batch(study, group, centers)
    return time.perf_counter() - start


def _timed_trial(study: Study, task: runner.Task, centers: dict[str, Any]) -> float:
    start = time.perf_counter()
    runner.run_task(study, task, centers)
    return time.perf_counter() - start


def bench_study(config: str | Path, jobs: int = 2, subjects: int | None = None,
                trial_engine: bool = True) -> StudyBench:
    """Time ``config``'s trials (see the module docstring); ``subjects`` overrides the
    configuration's, ``trial_engine=False`` leaves the trial engine's column out."""
    from joblib import Parallel, delayed

    study = load_study(config)
    if subjects is not None:
        study = study.with_subjects(subjects)
    centers = runner.trajectories(study)
    todo = runner.tasks(study)
    groups: dict[tuple[Any, ...], list[runner.Task]] = {}
    for t in todo:
        groups.setdefault((t.experiment, t.trajectory, t.stiffness, t.condition), []).append(t)
    parallel = Parallel(n_jobs=jobs, backend="loky")
    batch_times = parallel(delayed(_timed_batch)(study, g, centers) for g in groups.values())
    trial_times = (parallel(delayed(_timed_trial)(study, g[0], centers)
                            for g in groups.values()) if trial_engine
                   else [float("nan")] * len(groups))
    rows = []
    for (experiment, trajectory, k, condition), group, b, t in zip(
            groups.keys(), groups.values(), batch_times, trial_times, strict=True):
        seconds = _duration(study, group[0], centers)
        rows.append(ConditionRow(experiment, trajectory, k, condition, len(group),
                                 seconds * len(group), b, seconds * len(group) / b, t,
                                 seconds / t, (seconds * len(group) / b) / (seconds / t)))
    units = runner.work_units(todo, range(len(todo)), "batch")
    start = time.perf_counter()
    parallel(delayed(runner.run_unit)(study, todo, u, centers, "batch") for u in units)
    wall = time.perf_counter() - start
    total = sum(_duration(study, t, centers) for t in todo)
    return StudyBench(str(config), len(todo), total, jobs, wall, total / wall, rows)


def to_markdown(report: StudyBench) -> str:
    """The report as a Markdown table (docs/benchmarks.md's form)."""
    lines = [f"`{Path(report.config).name}`: {report.trials} trials, "
             f"{report.trial_seconds:.0f} simulated trial-seconds; the whole study on the "
             f"batch engine with {report.jobs} processes: {report.wall_s:.1f} s wall, "
             f"{report.rate:.0f} trial-s per s.", "",
             "| experiment | condition | trials | batch [trial-s/s] | trial engine "
             "[trial-s/s] | × |", "|---|---|---|---|---|---|"]
    for r in report.rows:
        where = r.experiment + (f" {r.trajectory}" if r.trajectory else "") + (
            f" k={r.stiffness:g}" if r.experiment == "sweep" else "")
        lines.append(f"| {where} | {r.condition} | {r.trials} | {r.batch_rate:.1f} | "
                     f"{r.trial_rate:.2f} | {r.speedup:.0f} |")
    return "\n".join(lines) + "\n"

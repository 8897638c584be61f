"""The study's trials as independent tasks, and running them in parallel.

Each task is a pure function of the study and the task (subjects are seeded per subject
index, the simulator per subject), so the numbers do not depend on how many processes run
them or in what order. joblib runs them on local processes; ``backend="dask"`` hands them to
a Dask cluster (a local one unless a scheduler address is given).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from functools import partial
from typing import Any

import numpy as np

from ...arrays import FloatArray
from ...scenarios import Scenario, TrajectoryTracking
from ...sim import FingerModel
from ..config import BuildContext
from .analysis import study_tests
from .config import Study
from .experiment import finger_modules, simulate, trace_metrics
from .reachable import reachable_set
from .results import ReachableSet, StudyResult, Task, TaskResult, Trajectory, rows
from .subjects import sample_hand


def tasks(study: Study) -> list[Task]:
    """Every trial of the study, in a fixed order."""
    s = study.spec
    out: list[Task] = []
    subjects = range(s.subjects)
    if s.grasp is not None:
        out += [Task("grasp", "", c, i, s.stiffness) for c in s.grasp.conditions
                for i in subjects]
    if s.cycle is not None:
        out += [Task("cycle", "", c, i, s.stiffness) for c in s.cycle.conditions
                for i in subjects]
    if s.tracking is not None:
        out += [Task("tracking", traj, c, i, s.stiffness) for traj in ("inside", "beyond")
                for c in s.tracking.conditions for i in subjects]
    if s.sweep is not None:
        out += [Task("sweep", s.sweep.trajectory, c, i, k) for k in s.sweep.stiffness
                for c in s.sweep.conditions for i in subjects]
    return out


def nominal_reachable(study: Study) -> ReachableSet:
    """The reachable curve of the population's nominal subject (relaxed, at rest pose), on
    the device's first finger module (every module of a hand has the same geometry)."""
    kin = finger_modules(study.device.kinematics)[0]
    lo, hi = kin.x_range
    nominal = study.spec.population.build().nominal(kin.n)
    rest = FingerModel.default(kin.n, lo, hi).rest
    return reachable_set(kin, nominal.stiffness_matrix, rest, study.settings.force_limit)


def inside_trajectory(study: Study, curve: ReachableSet) -> tuple[FloatArray, FloatArray]:
    """Center and amplitude [rad] of the sinusoid along the nominal reachable curve: the PIP
    line is fitted to the curve over the MCP swing."""
    assert study.spec.tracking is not None
    inside = study.spec.tracking.inside
    c1, a1 = np.radians(inside.mcp_center_deg), np.radians(inside.mcp_amplitude_deg)
    x1 = np.linspace(c1 - a1, c1 + a1, 21)
    slope, offset = np.polyfit(x1, curve.second_joint(x1), 1)
    return np.array([c1, slope * c1 + offset]), np.array([a1, slope * a1])


def trajectories(study: Study, curve: ReachableSet | None = None) -> dict[
        str, tuple[FloatArray, FloatArray]]:
    """(center, amplitude) [rad] of the tracking trajectories 'inside' (along ``curve``,
    by default the nominal subject's reachable curve) and 'beyond'; empty without
    tracking."""
    tracking = study.spec.tracking
    if tracking is None:
        return {}
    curve = nominal_reachable(study) if curve is None else curve
    return {"inside": inside_trajectory(study, curve),
            "beyond": (np.radians(tracking.beyond.center_deg),
                       np.radians(tracking.beyond.amplitude_deg))}


def _scenario(study: Study, task: Task,
              centers: dict[str, tuple[FloatArray, FloatArray]]) -> tuple[
                  Callable[[], Scenario], float, float]:
    """The scenario factory, duration [s] and the user's active stiffness of a task. Poses
    are given for one finger and repeated on every finger of a hand."""
    s = study.spec
    n = study.device.kinematics.n

    def joints(pose: Any) -> FloatArray:
        return np.resize(np.asarray(pose, dtype=np.float64), n)

    ctx = BuildContext(study.path, study.device, task.experiment)
    if task.experiment == "grasp":
        g = s.grasp
        assert g is not None
        return partial(g.virtual_grasp, ctx), g.duration, g.active_stiffness
    if task.experiment == "cycle":
        cy = s.cycle
        assert cy is not None
        return partial(cy.grasp_and_release, ctx), cy.duration, cy.active_stiffness
    assert s.tracking is not None
    cycles = s.tracking.cycles if task.experiment == "tracking" else (
        s.sweep.cycles if s.sweep is not None else 1)
    center, amplitude = (joints(v) for v in centers[task.trajectory])
    period = s.tracking.period

    def track() -> Scenario:
        return TrajectoryTracking(center, amplitude, period, cycles)

    return track, period * cycles, 0.0


def run_task(study: Study, task: Task,
             centers: dict[str, tuple[FloatArray, FloatArray]]) -> TaskResult:
    """Run one trial and measure it (a top-level function: it is sent to workers)."""
    modules = finger_modules(study.device.kinematics)
    subjects = sample_hand(study.spec.population.build(), study.spec.seed, task.subject,
                           len(modules), modules[0].n)
    factory, duration, active = _scenario(study, task, centers)
    settings = replace(study.settings, stiffness=task.stiffness)
    trace = simulate(study.device, subjects, task.condition, factory, duration, settings,
                     active, study.conditions.get(task.condition))
    return TaskResult(task, subjects, trace_metrics(trace, len(modules)),
                      trace if task.keep_trace else None)


def compute_study(study: Study, jobs: int = 1, backend: str = "joblib",
                  scheduler: str | None = None,
                  progress: Callable[[int, int], None] | None = None) -> StudyResult:
    """Run every trial of ``study`` (as :func:`run_tasks`) and compute all that the report
    shows: the table of trials, the tracking trajectories with their distance from the
    holdable curve, that curve, and every paired test (adjusted over the study)."""
    trials = run_tasks(study, tasks(study), jobs, backend, scheduler, progress)
    table = rows(trials)
    curve = nominal_reachable(study) if study.spec.tracking is not None else None
    paths: dict[str, Trajectory] = {}
    if curve is not None:
        sine = np.sin(np.linspace(0, 2 * np.pi, 100))[:, None]
        for name, (center, amplitude) in trajectories(study, curve).items():
            distance = curve.distance(center[None, :] + amplitude[None, :] * sine)
            paths[name] = Trajectory(center, amplitude, float(distance.max()))
    return StudyResult(study, trials, table, paths, curve, study_tests(study, table, list(paths)))


def run_tasks(study: Study, todo: Sequence[Task], jobs: int = 1, backend: str = "joblib",
              scheduler: str | None = None,
              progress: Callable[[int, int], None] | None = None) -> list[TaskResult]:
    """Run tasks with joblib (``jobs`` processes) or on a Dask cluster; results in task
    order."""
    centers = trajectories(study)
    if backend == "joblib":
        return _run_joblib(study, todo, jobs, centers, progress)
    if backend == "dask":
        return _run_dask(study, todo, jobs, scheduler, centers, progress)
    raise ValueError(f"unknown backend {backend!r}: joblib or dask")


def _run_joblib(study: Study, todo: Sequence[Task], jobs: int,
                centers: dict[str, Any],
                progress: Callable[[int, int], None] | None) -> list[TaskResult]:
    from joblib import Parallel, delayed

    out: list[TaskResult] = []
    parallel = Parallel(n_jobs=jobs, backend="loky", return_as="generator")
    for i, r in enumerate(parallel(delayed(run_task)(study, t, centers) for t in todo)):
        out.append(r)
        if progress is not None:
            progress(i + 1, len(todo))
    return out


def _run_dask(study: Study, todo: Sequence[Task], jobs: int, scheduler: str | None,
              centers: dict[str, Any],
              progress: Callable[[int, int], None] | None) -> list[TaskResult]:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise RuntimeError("the dask backend needs the optional extra: pip install "
                           "'qprender[dask]'") from exc
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=max(jobs, 1), threads_per_worker=1,
                               processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        futures = [client.submit(run_task, study, t, centers, pure=False) for t in todo]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[TaskResult | None] = [None] * len(futures)
        for done, future in enumerate(as_completed(futures)):
            results[index[future.key]] = future.result()
            if progress is not None:
                progress(done + 1, len(todo))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    assert all(r is not None for r in results)
    return [r for r in results if r is not None]

"""The study's trials as independent tasks, and running them in parallel.

Each task is a pure function of the study and the task (subjects are seeded per subject
index, the simulator per subject), so the numbers do not depend on how many processes run
them or in what order. joblib runs them on local processes; ``backend="dask"`` hands them to
a Dask cluster (a local one unless a scheduler address is given).
"""

from __future__ import annotations

import os
import signal
import warnings
from collections.abc import Callable, Generator, Sequence
from dataclasses import replace
from functools import partial
from typing import Any

import numpy as np

from ...arrays import FloatArray
from ...device_description import DeviceFile
from ...errors import ConfigurationError
from ...scenarios import Scenario, TrajectoryTracking
from ...sim import FingerModel
from ...yamlio import validate_file
from ..config import BuildContext
from .analysis import above_zero, study_intervals, study_tests
from .config import Study
from .experiment import finger_modules, simulate, trace_metrics
from .reachable import reachable_set
from .results import ReachableSet, StudyResult, Task, TaskResult, Trace, Trajectory, rows
from .store import TrialStore, trial_key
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
        out += [Task("tracking", traj, c, i, s.stiffness) for traj in s.tracking.trajectories
                for c in s.tracking.conditions for i in subjects]
    if s.sweep is not None:
        out += [Task("sweep", s.sweep.trajectory, c, i, k) for k in s.sweep.stiffness
                for c in s.sweep.conditions for i in subjects]
    return out


#: Reachable sets already computed, by what they depend on (a study plans, then runs and
#: reports: one computation, not three), and how many are kept.
_REACHABLE: dict[tuple[str, str, float], ReachableSet] = {}
_REACHABLE_KEPT = 8


def nominal_reachable(study: Study) -> ReachableSet:
    """The reachable curve of the population's nominal subject (relaxed, at rest pose), on
    the device's first finger module (every module of a hand has the same geometry).
    Computed once per device description, population and force limit."""
    key = (study.device.path.read_text(encoding="utf-8") if study.device.path.is_file()
           else str(study.device.path), study.spec.population.model_dump_json(),
           float(study.settings.force_limit))
    if key not in _REACHABLE:
        kin = finger_modules(study.device.kinematics)[0]
        lo, hi = kin.x_range
        nominal = study.spec.population.build().nominal(kin.n)
        rest = FingerModel.default(kin.n, lo, hi).rest
        if len(_REACHABLE) >= _REACHABLE_KEPT:
            _REACHABLE.pop(next(iter(_REACHABLE)))
        _REACHABLE[key] = reachable_set(kin, nominal.stiffness_matrix, rest,
                                        study.settings.force_limit)
    return _REACHABLE[key]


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
    """(center, amplitude) [rad] of the trajectories the study tracks or sweeps: 'inside'
    (along ``curve``, by default the nominal subject's reachable curve) and 'beyond';
    empty without tracking."""
    tracking = study.spec.tracking
    if tracking is None:
        return {}
    used = set(tracking.trajectories)
    if study.spec.sweep is not None:
        used.add(study.spec.sweep.trajectory)
    curve = nominal_reachable(study) if curve is None else curve
    out: dict[str, tuple[FloatArray, FloatArray]] = {}
    if "inside" in used:
        out["inside"] = inside_trajectory(study, curve)
    if "beyond" in used:
        out["beyond"] = (np.radians(tracking.beyond.center_deg),
                         np.radians(tracking.beyond.amplitude_deg))
    return out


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


def trial_inputs(study: Study, task: Task, centers: dict[str, tuple[FloatArray, FloatArray]],
                 device: Any) -> dict[str, Any]:
    """Everything the numbers of ``task`` depend on besides the code (the key of its stored
    result, `trial_key()`): the task, its subject's fingers,
    its condition, its scenario, the shared settings and ``device`` (the device
    description as validated)."""
    s = study.spec
    modules = finger_modules(study.device.kinematics)
    scenario: Any
    if task.experiment in ("grasp", "cycle"):
        section = s.grasp if task.experiment == "grasp" else s.cycle
        assert section is not None
        scenario = section.model_dump(exclude={"conditions"})
    else:
        assert s.tracking is not None
        cycles = s.tracking.cycles if task.experiment == "tracking" else (
            s.sweep.cycles if s.sweep is not None else 1)
        scenario = {"center": centers[task.trajectory][0],
                    "amplitude": centers[task.trajectory][1], "period": s.tracking.period,
                    "cycles": cycles}
    return {"task": task, "keep_trace": task.keep_trace, "device": device,
            "subjects": sample_hand(s.population.build(), s.seed, task.subject, len(modules),
                                    modules[0].n),
            "condition": study.conditions.get(task.condition), "scenario": scenario,
            "settings": replace(study.settings, stiffness=task.stiffness)}


def trial_keys(study: Study, todo: Sequence[Task],
               centers: dict[str, tuple[FloatArray, FloatArray]] | None = None) -> list[str]:
    """The store's key of each task (`trial_key()`)."""
    centers = trajectories(study) if centers is None else centers
    device = validate_file(DeviceFile, study.device_path).model_dump(mode="json")
    return [trial_key(trial_inputs(study, t, centers, device)) for t in todo]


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


#: The engines that run a study's trials: ``batch`` (the trials of one scenario
#: together, [`qprender.app.study.batched`][qprender.app.study.batched]) and
#: ``trial`` (one trial at a time through the control loop's objects: the oracle).
ENGINES = ("batch", "trial")
#: The most trials one batch runs (its traces are held until it ends).
BATCH_SIZE = 128


def run_batch(study: Study, group: Sequence[Task],
              centers: dict[str, tuple[FloatArray, FloatArray]]) -> list[TaskResult]:
    """Run trials of one scenario and stiffness (any subjects and conditions) as one
    batch; a trial the batch flags, or a batch the batch engine cannot run (a plugin
    strategy or constraint, a user who is not a spring), runs on the trial engine
    (`run_task()`)."""
    from .batched import BatchTrial, simulate_batch

    task = group[0]
    modules = finger_modules(study.device.kinematics)
    hands = [sample_hand(study.spec.population.build(), study.spec.seed, t.subject,
                         len(modules), modules[0].n) for t in group]
    factory, duration, active = _scenario(study, task, centers)
    settings = replace(study.settings, stiffness=task.stiffness)
    trials = [BatchTrial(h, t.condition, study.conditions.get(t.condition))
              for h, t in zip(hands, group, strict=True)]
    try:
        traces: list[Trace | None] = simulate_batch(study.device, trials, factory, duration,
                                                    settings, active)
    except ConfigurationError:
        traces = [None] * len(group)
    out = []
    for t, subjects, trace in zip(group, hands, traces, strict=True):
        if trace is None:
            out.append(run_task(study, t, centers))
        else:
            out.append(TaskResult(t, subjects, trace_metrics(trace, len(modules)),
                                  trace if t.keep_trace else None))
    return out


def work_units(todo: Sequence[Task], left: Sequence[int], engine: str) -> list[list[int]]:
    """The tasks of ``left`` (indices into ``todo``) as units of work: one task each on
    the trial engine; on the batch engine, the tasks of one scenario and stiffness (every
    subject and condition) together, at most `BATCH_SIZE` a unit."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}: {' or '.join(ENGINES)}")
    if engine == "trial":
        return [[i] for i in left]
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i in left:
        t = todo[i]
        groups.setdefault((t.experiment, t.trajectory, t.stiffness), []).append(i)
    return [g[k:k + BATCH_SIZE] for g in groups.values() for k in range(0, len(g), BATCH_SIZE)]


def run_unit(study: Study, todo: Sequence[Task], unit: Sequence[int],
             centers: dict[str, tuple[FloatArray, FloatArray]],
             engine: str) -> list[tuple[int, TaskResult]]:
    """(index, result) of each task of a unit of work (`work_units()`)."""
    if engine == "trial" or len(unit) == 0:
        return [(i, run_task(study, todo[i], centers)) for i in unit]
    results = run_batch(study, [todo[i] for i in unit], centers)
    return list(zip(unit, results, strict=True))


def _worker_unit(study: Study, todo: Sequence[Task], unit: Sequence[int],
                 centers: dict[str, tuple[FloatArray, FloatArray]], engine: str,
                 parent: int) -> list[tuple[int, TaskResult]]:
    """`run_unit()` in a worker process, which leaves Ctrl-C to the study's own
    process: a terminal's SIGINT reaches every process of its group, and a worker that
    died of it would lose its trials instead of letting the parent stop in order."""
    if os.getpid() != parent:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return run_unit(study, todo, unit, centers, engine)


class StudyStopped(Exception):
    """A stop was asked for before every trial had run.

    Attributes:
        trials: the trials that had finished (stored or run), in task order.
        total: how many trials the study has.
    """

    def __init__(self, trials: list[TaskResult], total: int) -> None:
        super().__init__(f"stopped after {len(trials)} of {total} trials")
        self.trials, self.total = trials, total


def compute_study(study: Study, jobs: int = 1, backend: str = "joblib",
                  scheduler: str | None = None,
                  progress: Callable[[int, int], None] | None = None,
                  store: TrialStore | None = None,
                  stop: Callable[[], bool] | None = None,
                  engine: str = "batch") -> StudyResult:
    """Run every trial of ``study`` (as `run_tasks()`) and compute all that the report
    shows: the table of trials, the tracking trajectories with their distance from the
    holdable curve, that curve, and every paired test (adjusted over the study).

    Raises:
        StudyStopped: ``stop()`` turned true before the last trial ended.
    """
    trials = run_tasks(study, tasks(study), jobs, backend, scheduler, progress, store, stop,
                       engine)
    table = rows(trials)
    curve = nominal_reachable(study) if study.spec.tracking is not None else None
    paths: dict[str, Trajectory] = {}
    if curve is not None:
        sine = np.sin(np.linspace(0, 2 * np.pi, 100))[:, None]
        tracked = study.spec.tracking.trajectories if study.spec.tracking is not None else []
        for name, (center, amplitude) in trajectories(study, curve).items():
            if name not in tracked:
                continue  # the sweep's alone: no tracking trials to report
            distance = curve.distance(center[None, :] + amplitude[None, :] * sine)
            paths[name] = Trajectory(center, amplitude, float(distance.max()))
    return StudyResult(study, trials, table, paths, curve,
                       study_tests(study, table, list(paths)), study_intervals(table),
                       above_zero(table) if study.spec.cycle is not None else [])


def run_tasks(study: Study, todo: Sequence[Task], jobs: int = 1, backend: str = "joblib",
              scheduler: str | None = None,
              progress: Callable[[int, int], None] | None = None,
              store: TrialStore | None = None,
              stop: Callable[[], bool] | None = None,
              engine: str = "batch") -> list[TaskResult]:
    """Run tasks with joblib (``jobs`` processes) or on a Dask cluster, on the ``engine``
    (`ENGINES`); results in task order.

    Args:
        progress: called with (trials done, all trials) after each trial, and once before
            the first with the trials taken from ``store``.
        store: trials it holds are taken from it, not run; each trial run is stored in it
            as it ends.
        stop: asked after each unit of work (a trial, or a batch of them: its trials are
            kept first); once true, no further unit is waited for (those in flight are
            cancelled) and `StudyStopped` is raised.
        engine: ``"batch"`` runs a scenario's trials together (`work_units()`),
            ``"trial"`` one at a time; their metrics are equal (to 1e-9 relative), and a
            trial stored by one is taken by the other.

    Raises:
        StudyStopped: ``stop()`` turned true before the last trial ended.
    """
    centers = trajectories(study)
    keys = trial_keys(study, todo, centers) if store is not None else []
    done: dict[int, TaskResult] = {}
    if store is not None:
        for i, key in enumerate(keys):
            stored = store.load(key)
            if stored is not None:
                done[i] = stored
    if progress is not None:
        progress(len(done), len(todo))
    left = [i for i in range(len(todo)) if i not in done]
    units = work_units(todo, left, engine)
    if backend == "joblib":
        finished = _run_joblib(study, todo, units, jobs, centers, engine)
    elif backend == "dask":
        finished = _run_dask(study, todo, units, jobs, scheduler, centers, engine)
    else:
        raise ValueError(f"unknown backend {backend!r}: joblib or dask")
    stopped = False
    try:
        for unit in finished:  # every trial of a unit that ended is kept, then the stop
            for i, result in unit:
                done[i] = result
                if store is not None:
                    store.save(keys[i], result)
                if progress is not None:
                    progress(len(done), len(todo))
            if stop is not None and stop() and len(done) < len(todo):
                stopped = True
                break
    finally:
        with warnings.catch_warnings():  # joblib warns of the trials it cancels
            warnings.simplefilter("ignore", UserWarning)
            finished.close()
    if stopped or (stop is not None and stop() and len(done) < len(todo)):
        raise StudyStopped([done[i] for i in sorted(done)], len(todo))
    return [done[i] for i in range(len(todo))]


def _run_joblib(study: Study, todo: Sequence[Task], units: Sequence[Sequence[int]],
                jobs: int, centers: dict[str, Any], engine: str
                ) -> Generator[list[tuple[int, TaskResult]], None, None]:
    """The (index, result) of each task of a unit of ``units``, as the unit ends; closing
    the generator cancels the rest."""
    from joblib import Parallel, delayed

    if not units:
        return
    parallel = Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")
    results = parallel(delayed(_worker_unit)(study, todo, unit, centers, engine, os.getpid())
                       for unit in units)
    try:
        yield from results
    finally:
        results.close()


def _run_dask(study: Study, todo: Sequence[Task], units: Sequence[Sequence[int]], jobs: int,
              scheduler: str | None, centers: dict[str, Any], engine: str
              ) -> Generator[list[tuple[int, TaskResult]], None, None]:
    """The (index, result) of each task of a unit of ``units``, as the unit ends, on a
    Dask cluster (a local one unless ``scheduler`` names one); closing the generator
    cancels the rest."""
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise RuntimeError("the dask backend needs the optional extra: pip install "
                           "'qprender[dask]'") from exc
    if not units:
        return
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=max(jobs, 1), threads_per_worker=1,
                               processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        futures = [client.submit(run_unit, study, todo, unit, centers, engine, pure=False)
                   for unit in units]
        for future in as_completed(futures):
            yield future.result()
    finally:
        client.cancel(futures)
        client.close()
        if cluster is not None:
            cluster.close()

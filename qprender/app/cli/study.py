"""``qprender study``: the paper's experiments in simulation."""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
from rich import box
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from ...batch.render import EXACT_SOLVERS
from ...control.signals import StopSignals
from ...yamlio import ConfigFileError
from .. import entry
from .common import Force, app, console, errors, fail, output_folder

#: Seconds from a stop signal to the forced exit (a second signal: 2 s). The trials in flight
#: end first when they run in this process (``--jobs 1``); every finished trial is kept.
STOP_DEADLINE = 120.0


class StudyEngine(str, enum.Enum):
    """How `qprender study` runs its trials."""

    BATCH = "batch"
    TRIAL = "trial"


class StudyBackend(str, enum.Enum):
    """Where the trials of `qprender study` run."""

    JOBLIB = "joblib"
    DASK = "dask"


@app.command()
def study(
    config: Annotated[Path, typer.Argument(help="study configuration (YAML), or a shipped "
                                                "one's name, e.g. index_finger/study")],
    subjects: Annotated[int | None, typer.Option(min=2, help="simulated subjects "
                                                 "(default: the config's)")] = None,
    cycles: Annotated[int | None, typer.Option(min=1, help="tracking cycles (default: "
                                               "the config's)")] = None,
    jobs: Annotated[int, typer.Option(help="parallel processes (workers with --backend "
                                      "dask); -1: one per core, -2: all but one (joblib's "
                                      "rule); more than the cores is clamped")] = 1,
    backend: Annotated[StudyBackend, typer.Option(
        help="joblib (local processes) or dask")] = StudyBackend.JOBLIB,
    scheduler: Annotated[str | None, typer.Option(help="a Dask scheduler address (default: "
                                                  "a local cluster)")] = None,
    engine: Annotated[StudyEngine, typer.Option(
        help="batch: a scenario's trials (every subject and condition) run together; "
             "trial: one at a time (the same metrics, to 1e-9)")] = StudyEngine.BATCH,
    out: Annotated[Path, typer.Option(help="folder for tables, figures and summary")] = Path(
        "qprender-study"),
    force: Force = False,
    fresh: Annotated[bool, typer.Option(
        "--fresh", help="run every trial again: forget those OUT/trials/ keeps from an "
                        "earlier run")] = False,
) -> None:
    """Reproduce the paper's experiments in simulation: virtual grasping and trajectory
    tracking over simulated subjects, a stiffness sweep, paired t-tests and figures.

    Every finished trial is kept in OUT/trials/ as it ends. Ctrl-C (or SIGTERM) stops the
    study after the trials in flight, with a partial report (metrics.csv of the finished
    trials, summary.md marked partial); running the same command again resumes, and a
    changed configuration runs again only the trials it changes."""
    if scheduler is None:  # local processes: at most one per core
        jobs, note = worker_count(jobs, cpu_count())
    else:  # a cluster's workers are its own
        jobs, note = worker_count(jobs, max(jobs, 1))
    from ..study.report import STUDY_FILES
    from ..study.store import TrialStore

    store = TrialStore(out)
    # before the trials, even the imports: a partial report is this command's to replace
    output_folder(out, "--out", () if store.partial else STUDY_FILES, force)
    from ..study import StudyStopped, run_study

    if scheduler is not None and backend is not StudyBackend.DASK:
        raise fail(2, "--scheduler: a Dask scheduler needs --backend dask")
    backend_name = backend.value
    try:
        planned = entry.plan_study(config, store, subjects, cycles, fresh)
    except ConfigFileError as exc:
        raise fail(2, str(exc)) from None
    spec, total, stored = planned.spec, planned.trials, planned.already_done
    dask = backend is StudyBackend.DASK
    unit = ("worker" if dask else "process") + ("" if jobs == 1 else ("s" if dask else "es"))
    if note:
        console.print(note, highlight=False)
    if engine is StudyEngine.BATCH and spec.settings.solver not in EXACT_SOLVERS:
        console.print(f"solver {spec.settings.solver} cannot batch (the batch engine's "
                      "answers are the exact ones, as closed-form's or daqp's): every trial "
                      "runs on the trial engine", highlight=False)
    console.print(f"{spec.path.name}: {spec.spec.subjects} subjects, {total} trials, "
                  f"{jobs} {unit} ({backend_name}, {engine.value} engine)", highlight=False)
    if stored == total:
        console.print(f"all {total} trials already done (kept in {store.folder}/): "
                      "writing the report", highlight=False)
    elif stored:
        console.print(f"resuming: {stored} of {total} trials already done (kept in "
                      f"{store.folder}/); running the {total - stored} left", highlight=False)
    # a log that is not a terminal: a line per 10 %
    every_tenth = ProgressLines(total, already=stored)
    signals = StopSignals(hard_deadline=STOP_DEADLINE, late="ignore",
                          consequence="the finished trials are kept; rerun to resume")
    with signals, Progress(TextColumn("{task.description}"), BarColumn(),
                           MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
                           console=console, transient=True) as progress:
        bar = progress.add_task("trials", total=total, completed=stored)

        def advance(done: int, _n: int) -> None:
            progress.update(bar, completed=done)
            if not console.is_terminal:
                line = every_tenth.line(done)
                if line:
                    console.print(line, highlight=False)

        try:
            result = run_study(spec, out, jobs, backend_name, scheduler, progress=advance,
                               stop=signals.requested, resume=not fresh,
                               engine=engine.value)
        except RuntimeError as exc:
            raise fail(2, str(exc)) from None
        except StudyStopped as stopped:
            received = signals.received
            assert received is not None
            done = len(stopped.trials)
            errors.print(f"stopped by {received.name}: {done} of {stopped.total} trials "
                         f"done, kept in {store.folder}/; wrote a partial report to {out}/ "
                         "(summary.md, metrics.csv). Run the same command again to resume.",
                         highlight=False)
            raise typer.Exit(128 + int(received)) from None
    console.print(_study_digest(result["rows"]))
    lines = len((out / "summary.md").read_text(encoding="utf-8").splitlines())
    console.print(f"wrote {out}/: summary.md ({lines} lines: every metric, the t-tests, the "
                  "sweep), metrics.csv (one row per trial), ttests.csv, figures",
                  highlight=False)


class ProgressLines:
    """One line per tenth of the trials, for a log that is not a terminal (where the bar
    is not drawn): ``trials 36/352 (10 %), 1 min 4 s elapsed, about 9 min 38 s left``.
    ``already`` trials were done before (a resumed study): the time left is estimated
    from the pace of the others."""

    def __init__(self, total: int, steps: int = 10,
                 clock: Callable[[], float] = time.monotonic, already: int = 0) -> None:
        self.total, self.steps, self.clock = total, steps, clock
        self.already = already
        self.start = clock()
        self._said = already * steps // max(total, 1)

    def line(self, done: int) -> str:
        """The line to print after ``done`` trials, or "" (not a new tenth yet)."""
        tenth = done * self.steps // max(self.total, 1)
        if tenth <= self._said:
            return ""
        self._said = tenth
        elapsed = self.clock() - self.start
        ran = done - self.already
        left = elapsed * (self.total - done) / ran if ran > 0 else float("nan")
        tail = f", about {_duration(left)} left" if done < self.total else ""
        return (f"trials {done}/{self.total} ({100 * done // max(self.total, 1)} %), "
                f"{_duration(elapsed)} elapsed{tail}")


def _duration(seconds: float) -> str:
    """``1 h 2 min``, ``3 min 4 s`` or ``5 s``."""
    if not math.isfinite(seconds):
        return "?"
    s = round(seconds)
    if s >= 3600:
        return f"{s // 3600} h {s % 3600 // 60} min"
    if s >= 60:
        return f"{s // 60} min {s % 60} s"
    return f"{s} s"


def cpu_count() -> int:
    """The cores this process may use (joblib's count: affinity and cgroup quotas)."""
    from joblib import cpu_count as joblib_cpu_count

    return max(int(joblib_cpu_count()), 1)


def worker_count(jobs: int, cpus: int) -> tuple[int, str]:
    """``--jobs`` as a number of workers and a note when it was clamped
    ([`qprender.app.entry.worker_count()`][qprender.app.entry.worker_count]), or a one-line error
    (exit 2)."""
    try:
        return entry.worker_count(jobs, cpus, "--jobs")
    except ValueError as exc:
        raise fail(2, str(exc)) from None


def _study_digest(rows: list[dict[str, Any]]) -> Table:
    """The headline numbers of a study, per condition, in a table that fits 80 columns:
    means over subjects (and trajectories) of the grasp's torque error and net energy, the
    closed cycle's true net energy and the tracking's torque and pose errors. ``rows``: one
    per trial (metrics.csv)."""
    from ..study.results import by_condition

    columns = (("grasp", "torque_error", "grasp τ", 1.0),
               ("grasp", "delivered_energy", "grasp mJ", 1e3),
               ("cycle", "true_energy", "cycle mJ", 1e3),
               ("tracking", "torque_error", "track τ", 1.0),
               ("tracking", "pose_error", "track x", 1.0))
    order = list(dict.fromkeys(row["condition"] for row in rows))
    means: dict[tuple[str, str, str], float] = {}
    for experiment, metric, _, _ in columns:
        chosen = [r for r in rows if r["experiment"] == experiment and metric in r]
        for condition, values in by_condition(chosen, metric).items():
            finite = [v for v in values if math.isfinite(v)]
            if finite:
                means[(condition, experiment, metric)] = sum(finite) / len(finite)
    table = Table(title="study: means over subjects", box=box.SIMPLE_HEAD, pad_edge=False,
                  caption="τ: RMS torque error / RMS desired; x: RMS pose error / RMS "
                          "reference; mJ: net energy the actuators delivered in the grasp, "
                          "and over the closed cycle (true; > 0: active)")
    table.add_column("condition", no_wrap=True)
    for _, _, label, _ in columns:
        table.add_column(label, justify="right", no_wrap=True)
    for condition in order:
        cells = [f"{scale * means[(condition, e, m)]:.3g}" if (condition, e, m) in means
                 else "–" for e, m, _, scale in columns]
        table.add_row(condition, *cells)
    return table


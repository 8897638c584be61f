"""One call from Python: `run()` runs a configuration's control loop as ``qprender
run`` does and returns what it measured (`RunResult`); `run_study()` runs a
study as ``qprender study`` does.

``qprender run`` is this module's `open_run()` and `execute()` with a progress bar
and the printing around them: the command and the call share one implementation.
"""

from __future__ import annotations

import hashlib
import os
import signal
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import __version__, outputs
from ..can.calibration import description_hash
from ..can.device import CanDevice
from ..can.protocol import DatabaseIdentity, Protocol
from ..control import Controller, MonotonicClock, SafetyMode, StepRecord
from ..control.runner import RunStats, run_realtime, run_simulated
from ..control.safety import SafetyEvent
from ..control.scheduling import scheduled
from ..control.signals import StopSignals
from ..control.summary import RunSummary
from ..device import Device
from ..resources import default_config, resolve_config
from ..sim import Simulator
from ..stiffness import identification
from .assembly import build_controller, build_device
from .bus_options import BusOptions
from .config import Run, load_config
from .live import LiveView
from .log import RunLog
from .schemas.base import MAX_SECONDS

if TYPE_CHECKING:
    from .study.config import Study
    from .study.store import TrialStore

#: What names a configuration: a path, a shipped one's name (``"index_finger/grasp-os"``)
#: or one already loaded.
ConfigLike = str | os.PathLike[str] | Run


def check_duration(duration: float | None, dt: float | None = None,
                   name: str = "duration") -> None:
    """Hold a run length to ``control.duration``'s bound (> 0 s, ≤ `MAX_SECONDS`; NaN
    fails) and, given the period ``dt``, to at least one period.

    Raises:
        ValueError: ``name: …``, saying the bound.
    """
    if duration is None:
        return
    if not 0 < duration <= MAX_SECONDS:
        raise ValueError(f"{name}: must be > 0 s and ≤ {MAX_SECONDS:g} s (got {duration!r})")
    if dt is not None and round(duration / dt) < 1:
        raise ValueError(f"{name}: {duration!r} s is shorter than one period ({dt:g} s)")


def message_database(cfg: Run, device: Any) -> DatabaseIdentity | None:
    """The identity of the CAN message database the run speaks (``None`` off CAN)."""
    protocol = getattr(device, "protocol", None)
    if isinstance(protocol, Protocol):
        return protocol.identity
    return None if cfg.dbc is None else Protocol(cfg.dbc).identity


def provenance(cfg: Run, device: Any) -> dict[str, Any]:
    """What else decides a run besides its config: the device description, the CAN message
    database and the calibration applied (their SHA-256 enter the log's config hash) and
    the version."""
    calibration = getattr(device, "calibration", None)
    cal_file = cfg.calibration_file
    database = message_database(cfg, device)
    return {
        "device_description": str(cfg.device.path),
        "device_sha256": description_hash(cfg.device),
        "dbc": None if cfg.dbc is None else str(cfg.dbc),
        "dbc_sha256": None if database is None else database.sha256,
        "dbc_version": None if database is None else database.describe(),
        "calibration_sha256": (hashlib.sha256(cal_file.read_bytes()).hexdigest()
                               if calibration is not None and cal_file.is_file() else None),
        "qprender": __version__,
    }


def load(config: ConfigLike | None, bus: BusOptions | None = None) -> Run:
    """A configuration as `run()` takes it: a path, a shipped one's name, or a loaded
    ``Run`` (returned as it is); ``None``: the shipped default. ``bus``: CAN options over
    its device fields ([`qprender.app.bus_options`][qprender.app.bus_options]).

    Raises:
        ConfigFileError: naming the file, the line and the field.
        ValueError: ``bus`` for a device not on CAN, or a bad ``--bus-kwargs`` pair.
    """
    if isinstance(config, Run):
        return config
    path = default_config() if config is None else resolve_config(Path(config))
    return load_config(path, bus)


@dataclass
class OpenRun:
    """A configuration's loop assembled and not started (`open_run()`): the device is
    open; `execute()` runs it and closes it (or close `stack` to give it up).

    Attributes:
        config: the configuration, its duration set.
        device: the open device.
        sim: the simulator (``None`` on hardware).
        controller: the loop's controller, `summary` and `log` its listeners.
        summary: the run's errors and energy, counted step by step.
        log: the MCAP log being written (``None``: none).
        pace: the loop is paced at the control rate (always on hardware).
        stack: closes the device (sending its final zero-force frame).
        live: the live view serving the run's channels (``None``: none).
    """

    config: Run
    device: Device
    sim: Simulator | None
    controller: Controller
    summary: RunSummary
    log: RunLog | None
    pace: bool
    stack: ExitStack
    live: LiveView | None = None


def open_run(config: ConfigLike | None = None, duration: float | None = None,
             seed: int | None = 0, log: str | os.PathLike[str] | None = None, *,
             realtime: bool | None = None, records: bool = False,
             force: bool = False, live: int | None = None) -> OpenRun:
    """Load ``config``, open its device and assemble its loop, checking every input before
    the device is opened (see `run()` for the arguments).

    Raises:
        ConfigFileError: the configuration, naming the file, line and field.
        ValueError: ``duration`` or ``realtime`` out of what the run can do.
        OutputPathError: ``log`` cannot be written (or exists, without ``force``).
        QPRenderError: the device cannot be opened (a
            `CalibrationError` when its calibration does
            not match).
    """
    cfg = load(config)
    check_duration(duration, cfg.dt)
    if duration is not None:
        cfg.duration = duration
    log_path = None if log is None else outputs.output_file(Path(log), "log", force)
    stack = ExitStack()
    run_log: RunLog | None = None
    view: LiveView | None = None
    try:
        device, sim = build_device(cfg, seed, stack)
        controller = build_controller(cfg, device, sim)
        pace = cfg.spec.control.realtime if realtime is None else realtime
        if sim is None:
            pace = True  # real hardware (or an emulator of its own) is always paced
        elif isinstance(device, CanDevice) and pace:
            raise ValueError("realtime: the in-process emulator runs in lockstep on the "
                             "simulated clock")
        # pushed to the listeners and not kept, unless asked: memory stays flat
        controller.records = [] if records else None
        summary = RunSummary()
        controller.add_listener(summary)
        run_log = None if log_path is None else RunLog(log_path, {
            "file": str(cfg.path), "config": cfg.spec.model_dump(mode="json"),
            "duration": cfg.duration, "seed": None if sim is None else sim.seed,
            **provenance(cfg, device)}, device_description=cfg.device.path,
            device_name=cfg.device.name, chains=cfg.device.kinematics.chains(),
            message_database=(None if cfg.dbc is None else
                              (cfg.dbc, message_database(cfg, device))))
        if live is not None:  # the run's channels, served until the listeners stop
            view = LiveView(cfg.device.kinematics.chains(), live)
            controller.add_listener(view.channels)
    except BaseException:  # before the first period: nothing was commanded
        stack.close()
        if view is not None:
            view.stop()
        if run_log is not None:  # it holds no step: nothing to keep
            run_log.close()
            run_log.path.unlink(missing_ok=True)
        raise
    if run_log is not None:
        controller.add_listener(run_log)  # every step and event, as it happens
    return OpenRun(cfg, device, sim, controller, summary, run_log, pace, stack, view)


@dataclass(frozen=True)
class RunResult:
    """What a run measured (`run()`).

    Attributes:
        config: the configuration run.
        summary: per-joint RMS torque and pose errors and the delivered energy
            ([`RunSummary`][qprender.control.summary.RunSummary]).
        stats: the controller step's times, the lateness and the deadline misses.
        records: every step's record when asked (``records=True``), else ``None``.
        log: the MCAP log written (``None``: none).
        log_lost: why the log is not to be read (``""``: it is complete).
        safety_events: what the safety filter did, in order.
        interrupted: the stop signal that ended the run early (``None``: none came).
        final_frame_sent: the device was sent its final zero-force frame as it closed.
        identification: how the K_st estimate fared (``None``: no estimator).
        wall: the run's wall time [s].
        safe_state: the safety filter latched the safe state (the run ended there; the
            last of `safety_events` says why).
    """

    config: Run
    summary: RunSummary
    stats: RunStats
    records: list[StepRecord] | None
    log: Path | None
    log_lost: str
    safety_events: tuple[SafetyEvent, ...]
    interrupted: signal.Signals | None
    final_frame_sent: bool
    identification: dict[str, float] | None
    wall: float
    safe_state: bool

    @property
    def device_time(self) -> float:
        """The device time the run covered [s]."""
        return self.summary.device_time(self.config.dt)


def execute(opened: OpenRun, progress: Callable[[int], None] | None = None,
            signals: StopSignals | None = None,
            placed: Callable[[list[str]], None] | None = None) -> RunResult:
    """Run an opened loop to its end, close its device and its listeners.

    The loop ends early at a stop signal (SIGINT, SIGTERM, SIGHUP: the device is sent zero
    force and closed, `RunResult.interrupted` says which) or when the safety filter
    latches the safe state.

    Args:
        opened: from `open_run()`.
        progress: called with each step's index.
        signals: the stop signals' handlers (default: a
            [`StopSignals`][qprender.control.signals.StopSignals] that gives the previous
            handlers back at the end, after a stop signal too).
        placed: called with what the loop's thread was given (its CPU, its real-time
            priority) when ``control.cpu`` or ``control.realtime_priority`` asked.

    Raises:
        SchedulingError: ``control.cpu`` or ``control.realtime_priority`` cannot be had
            (before the first period).
        QPRenderError: a runtime fault of the device.
    """
    cfg, controller = opened.config, opened.controller
    signals = StopSignals(late="return") if signals is None else signals
    steps = cfg.steps

    def stop() -> bool:  # a stop signal, or the safe state latched: end, close
        return signals.requested() or controller.safety.mode is SafetyMode.SAFE

    tick = progress if progress is not None else (lambda _i: None)
    start = time.perf_counter()
    try:
        with signals, opened.stack:
            control = cfg.spec.control
            with scheduled(control.cpu, control.realtime_priority, opened.pace) as where:
                if where and placed is not None:
                    placed(list(where))
                if opened.pace:
                    stats = run_realtime(controller, steps, cfg.dt, MonotonicClock(), tick,
                                         stop)
                else:
                    stats = run_simulated(controller, steps, tick, stop)
            # a signal from here on (the close) came after the loop had ended
            interrupted = signals.received
    finally:
        controller.stop_listeners()  # after the device's close: its final frame is logged
    wall = time.perf_counter() - start
    records = controller.records
    return RunResult(
        config=cfg, summary=opened.summary, stats=stats,
        records=None if records is None else list(records),
        log=None if opened.log is None else opened.log.path,
        log_lost="" if opened.log is None else opened.log.lost(),
        safety_events=tuple(controller.safety.events), interrupted=interrupted,
        final_frame_sent=opened.device.final_frame_sent,
        identification=identification(controller.estimator), wall=wall,
        safe_state=controller.safety.mode is SafetyMode.SAFE)


def run(config: ConfigLike | None = None, duration: float | None = None,
        seed: int | None = 0, log: str | os.PathLike[str] | None = None, *,
        realtime: bool | None = None, records: bool = False, force: bool = False,
        progress: Callable[[int], None] | None = None) -> RunResult:
    """Run a configuration's control loop, as ``qprender run`` does, and return what it
    measured.

    Args:
        config: a run configuration's path, a shipped one's name as ``qprender configs``
            lists it, or a loaded [`Run`][qprender.app.config.Run] (``None``: the
            shipped default, the simulated finger).
        duration: the run's length [s] (``None``: the configuration's).
        seed: the simulated sensor noise's seed (``None``: fresh entropy).
        log: an MCAP file to log every step to (``None``: no log).
        realtime: pace at the control rate (``None``: the configuration's; hardware is
            always paced).
        records: keep every step's record in `RunResult.records`.
        force: ``log`` may replace an existing file.
        progress: called with each step's index.

    Returns:
        the run's `RunResult`. A run that ends in the safe state returns too
        (`RunResult.safe_state`); so does one a stop signal ended.

    Raises:
        ConfigFileError, ValueError, OutputPathError: a bad input, before the device opens.
        QPRenderError: the device cannot be opened, or failed while running.
    """
    opened = open_run(config, duration, seed, log, realtime=realtime, records=records,
                      force=force)
    return execute(opened, progress)


@dataclass(frozen=True)
class StudyReport:
    """What `run_study()` wrote.

    Attributes:
        out: the folder of its tables, figures and ``summary.md``.
        summary: the numbers ``summary.md`` states, by section.
        trials: the study's trials.
        already_done: those an earlier run had kept and this one took.
    """

    out: Path
    summary: dict[str, Any]
    trials: int
    already_done: int


def worker_count(jobs: int, cpus: int, name: str = "jobs") -> tuple[int, str]:
    """``jobs`` as a number of workers, and a note when it was clamped: joblib's rule (-1
    is every core, -2 all but one, …), at most ``cpus``. ``name``: how the caller named it,
    for the messages.

    Raises:
        ValueError: 0, or fewer than one worker left.
    """
    plural = "s" if cpus != 1 else ""
    if jobs == 0:
        raise ValueError(f"{name}: 0 runs nothing; give 1 or more, or -1 for one per core")
    count = cpus + 1 + jobs if jobs < 0 else jobs
    if count < 1:
        raise ValueError(f"{name}: {jobs} leaves no worker on {cpus} core{plural} (-1 is "
                         "one per core)")
    if count > cpus:
        return cpus, (f"{name} {jobs}: this machine has {cpus} core{plural}; running "
                      f"{cpus} processes")
    return count, ""


def run_study(config: str | os.PathLike[str], out: str | os.PathLike[str] = "qprender-study",
              jobs: int = 1, *, subjects: int | None = None, cycles: int | None = None,
              force: bool = False, fresh: bool = False, engine: str = "batch",
              progress: Callable[[int, int], None] | None = None) -> StudyReport:
    """Run a study, as ``qprender study`` does, on local processes, and write its report.

    Every finished trial is kept in ``out/trials/``: a study stopped by a signal
    ([`StudyStopped`][qprender.app.study.runner.StudyStopped], after a partial report) resumes when
    called again, and a changed configuration runs again only the trials it changes.

    Args:
        config: a study configuration's path or a shipped one's name
            (``"index_finger/study-quick"``).
        out: the folder for its tables, figures and summary.
        jobs: parallel processes (joblib's rule: -1 is one per core; more than the cores
            is clamped).
        subjects: simulated subjects (``None``: the configuration's).
        cycles: tracking cycles (``None``: the configuration's).
        force: ``out`` may hold files of another study, which are replaced.
        fresh: forget the trials kept from an earlier run and run every one.
        engine: ``"batch"`` (the default: a scenario's trials, every subject and
            condition, run together) or ``"trial"`` (one trial at a time through the
            control loop's objects); their metrics are equal to 1e-9.
        progress: called with (trials done, trials) as each ends.

    Raises:
        ConfigFileError, ValueError, OutputPathError: a bad input, before any trial.
        StudyStopped: a stop signal came before the last trial ended.
    """
    from joblib import cpu_count

    from .study import run_study as write_study
    from .study.report import STUDY_FILES
    from .study.runner import ENGINES
    from .study.store import TrialStore

    if engine not in ENGINES:
        raise ValueError(f"engine: must be {' or '.join(map(repr, ENGINES))} (got "
                         f"{engine!r})")
    jobs, _ = worker_count(jobs, max(int(cpu_count()), 1))
    folder = Path(out)
    store = TrialStore(folder)
    outputs.output_folder(folder, "out", () if store.partial else STUDY_FILES, force)
    planned = plan_study(config, store, subjects, cycles, fresh)
    with StopSignals(hard_deadline=None, late="return") as signals:
        summary = write_study(planned.spec, folder, jobs, progress=progress,
                              stop=signals.requested, resume=not fresh, engine=engine)
    return StudyReport(folder, summary, planned.trials, planned.already_done)


@dataclass(frozen=True)
class PlannedStudy:
    """A study loaded and counted, before any trial (`plan_study()`).

    Attributes:
        spec: the study, with the subjects and cycles asked for.
        trials: its trials.
        already_done: those the store keeps from an earlier run (0 when ``fresh``).
    """

    spec: Study
    trials: int
    already_done: int


def plan_study(config: str | os.PathLike[str], store: TrialStore,
               subjects: int | None = None, cycles: int | None = None,
               fresh: bool = False) -> PlannedStudy:
    """Load a study (a path or a shipped one's name), set its subjects and cycles, and
    count its trials and those ``store`` already keeps, as ``qprender study`` and
    `run_study()` announce them.

    Raises:
        ConfigFileError: naming the file, the line and the field.
    """
    from .study import load_study, tasks, trial_keys

    spec = load_study(resolve_config(Path(config)))
    if subjects is not None:
        spec = spec.with_subjects(subjects)
    if cycles is not None:
        spec = spec.with_cycles(cycles)
    todo = tasks(spec)
    return PlannedStudy(spec, len(todo), 0 if fresh else store.count(trial_keys(spec, todo)))

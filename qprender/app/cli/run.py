"""``qprender run``, ``validate``, ``info`` and ``configs``: run a configuration, check one,
show what is installed, start from a shipped one."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from ... import __version__
from ...can.calibration import CalibrationError
from ...control import Controller, Fault
from ...control.runner import RunStats
from ...control.scheduling import SchedulingError
from ...control.signals import StopSignals
from ...device_description import shipped_devices
from ...errors import QPRenderError
from ...registry import BUILT_IN
from ...resources import (
    config_name,
    default_config,
    devices_dir,
    resolve_config,
    shipped_configs,
)
from ...solvers import available_solvers
from ...yamlio import ConfigFileError, is_study, read_yaml
from .. import entry
from ..config import Run
from ..layout import LAYOUT_FILE
from ..live import DEFAULT_PORT, LiveViewError
from ..log import RunLog
from ..schemas import REGISTRIES
from .common import (
    Bitrate,
    BusKwargs,
    CanLog,
    Channel,
    Interface,
    PythonCanConfig,
    app,
    bus_options,
    checked_can_log,
    checked_duration,
    console,
    fail,
    load_run,
    output_file,
)


def _summary(controller: Controller, result: entry.RunResult) -> Table:
    summary, stats = result.summary, result.stats
    table = Table(title="run summary", show_header=True, header_style="bold")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    t_err, p_err = summary.torque_error_ratio(), summary.pose_error_deg()
    overall = summary.torque_error_overall()
    if t_err is not None and p_err is not None and overall is not None:
        table.add_row(escape("RMS torque error / RMS desired (lower is better)"),
                      f"{overall:.3f}")
        table.add_row(escape("  per joint (large where little is asked)"),
                      ", ".join(f"{v:.3f}" for v in t_err))
        table.add_row(escape("RMS pose error per joint [deg]"),
                      ", ".join(f"{v:.2f}" for v in p_err))
    table.add_row(escape("energy delivered by the actuators [J]"), f"{summary.energy:.4g}")
    s = stats.summary()
    table.add_row(escape("controller step median / p99 / max [µs]"),
                  f"{s['compute_median_us']:.0f} / {s['compute_p99_us']:.0f} / "
                  f"{s['compute_max_us']:.0f}")
    table.add_row(escape("lateness median / p99 [µs]"),
                  f"{s['lateness_median_us']:.0f} / {s['lateness_p99_us']:.0f}")
    table.add_row("deadline misses", f"{stats.deadline_misses}")
    faults: dict[str, int] = {}
    for event in result.safety_events:
        faults[event.fault.value] = faults.get(event.fault.value, 0) + 1
    table.add_row("safety events", ", ".join(f"{k} ×{v}" for k, v in faults.items()) or "none")
    device_faults = [e.what for e in controller.device.events if e.fault]
    if device_faults:
        table.add_row("device faults", "; ".join(device_faults))
    table.add_row("device / wall time", f"{result.device_time:.2f} s / {result.wall:.2f} s")
    if result.identification is not None:
        table.add_row("K_st estimate", describe_identification(result.identification))
    return table


def describe_identification(ident: dict[str, float]) -> str:
    """One line on how the K_st estimate fared: updates, excitation, and whether the
    rendering used the prior all along."""
    excitation = ident["excitation"]
    peak = "" if math.isnan(excitation) else f", excitation {excitation:.2g}×"
    if ident["identified"]:
        return f"identified: {ident['accepted']:.0f}/{ident['samples']:.0f} updates{peak}"
    return f"NOT identified, prior used{peak}"


@app.command()
def run(
    config: Annotated[Path | None, typer.Argument(help="run configuration (YAML) or a shipped "
                                                      "one's name; default: "
                                                      "the simulated finger, virtual grasp, "
                                                      "ForceSpace")] = None,
    duration: Annotated[float | None, typer.Option(help="run length [s]")] = None,
    realtime: Annotated[bool | None, typer.Option("--realtime/--no-realtime",
                                                  help="pace at the control rate")] = None,
    seed: Annotated[int | None, typer.Option(help="seed of the simulated sensor noise")] = None,
    log: Annotated[Path | None, typer.Option(help="MCAP log file (default: "
                                                  "`qprender-logs/<config>-<time>.mcap`)")] = None,
    no_log: Annotated[bool, typer.Option("--no-log", help="write no log")] = False,
    force: Annotated[bool, typer.Option("--force", help="overwrite the --log (and "
                                                         "--can-log) file if it "
                                                         "exists")] = False,
    live: Annotated[bool, typer.Option(
        "--live", help="serve the run live to Foxglove (WebSocket, 127.0.0.1)")] = False,
    port: Annotated[int, typer.Option(help="the live view's port (0: any free one)")]
        = DEFAULT_PORT,
    interface: Interface = None,
    channel: Channel = None,
    bitrate: Bitrate = None,
    bus_kwargs: BusKwargs = None,
    python_can_config: PythonCanConfig = False,
    can_log: CanLog = None,
) -> None:
    """Run the control loop of a configuration, log it, and print a summary."""
    if not 0 <= port <= 65535:
        raise fail(2, f"--port: must be 0-65535 (got {port})")
    cfg = load_run(config, bus_options(interface, channel, bitrate, bus_kwargs,
                                       python_can_config, can_log))
    checked_can_log(cfg, can_log is not None, force)
    duration = checked_duration(duration, cfg.dt)
    log_path = None if no_log else output_file(log or _default_log(cfg), "--log", force)
    try:
        opened = entry.open_run(cfg, duration, seed, log_path, realtime=realtime,
                                force=True,  # --log was checked with --force above
                                live=port if live else None)
    except CalibrationError as exc:
        raise fail(2, str(exc)) from None
    except LiveViewError as exc:
        raise fail(2, f"--port: {exc}") from None
    except ValueError as exc:  # realtime: the only one left after the checks above
        raise fail(2, f"--{exc}") from None
    except QPRenderError as exc:
        raise fail(1, f"cannot open the device: {exc}") from None
    except OSError as exc:  # before the first period: nothing was commanded
        raise fail(2, f"--log: cannot write {log_path}: {exc.strerror or exc}") from None
    pace, steps = opened.pace, cfg.steps
    console.print(f"[bold]qprender {__version__}[/] {cfg.path}: {cfg.spec.strategy.name} on "
                  f"{cfg.device.name}, {cfg.spec.scenario.name}, solver {cfg.solver}, "
                  f"{cfg.duration:g} s at {1 / cfg.dt:g} Hz"
                  f"{' (real time)' if pace else ' (simulated clock)'}", highlight=False)
    if opened.live is not None:
        console.print(f"live: {opened.live.url} (Foxglove: Open connection → Foxglove "
                      f"WebSocket; layout: {LAYOUT_FILE} in the repository, or python -m "
                      "qprender.app.layout FILE)", highlight=False)
    signals = StopSignals(late="ignore")  # after the loop: only the report is left
    try:
        with Progress(TextColumn("[progress.description]{task.description}"), BarColumn(),
                      TextColumn("{task.completed}/{task.total} steps"),
                      TimeRemainingColumn(), console=console, transient=True) as progress:
            task = progress.add_task("running", total=steps)

            def tick(i: int) -> None:
                if i % 50 == 49 or i == steps - 1:
                    progress.update(task, completed=i + 1)

            result = entry.execute(opened, tick, signals,
                                   placed=lambda where: progress.console.print(
                                       ", ".join(where), highlight=False))
    except SchedulingError as exc:  # before the first period: nothing was commanded
        raise fail(2, f"{cfg.path}: {exc}") from None
    except QPRenderError as exc:
        raise fail(1, f"runtime fault: {exc}{_log_note(opened.log)}") from None
    where = _log_note(opened.log)
    if result.interrupted is not None:
        closing = ("the device was sent zero force and closed" if result.final_frame_sent
                   else "the final zero-force frame could not be sent: the device's "
                   "watchdog must stop it")
        raise fail(1, f"interrupted by {result.interrupted.name}: {closing}{where}")
    console.print(_summary(opened.controller, result))
    ident = result.identification
    if ident is not None and not ident["identified"]:
        console.print("[yellow]warning:[/] the K_st estimate never left its initial value: "
                      "OperationalSpace rendered with the prior all run. The motion spanned "
                      "too few directions: its largest excitation was "
                      f"{ident['excitation']:.2g}× the estimator's threshold "
                      "(user_stiffness.min_excitation_deg2).", highlight=False)
    if result.log is not None and not result.log_lost:
        console.print(f"log: {result.log} (opens in Foxglove; figures: qprender plot "
                      f"{result.log})", highlight=False)
    if result.safe_state:
        last = result.safety_events[-1]
        when = (f"at t = {last.t:.3f} s" if math.isfinite(last.t) else
                "with no device time (no measurement came)")
        detail = (f": {last.detail}" if last.fault is Fault.LISTENER_ERROR and not
                  result.log_lost else "")  # else the note says it
        raise fail(1, f"the safety filter latched the safe state {when}: "
                       f"{last.fault.value} ({last.action}{detail}){where}"
                       f"{_advice(last.fault, result.stats, cfg.dt)}")
    if where.startswith(" (the log"):
        raise fail(1, f"the run ended, but {where.strip()[1:-1]}")


def _default_log(cfg: Run) -> Path:
    """``qprender-logs/<config>-<time>.mcap``, with ``-2``, ``-3``… added when a run of the
    same second wrote that name (a default never replaces a log)."""
    import time

    stem = f"{cfg.path.stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    folder = Path("qprender-logs")
    path, k = folder / f"{stem}.mcap", 1
    while path.exists():
        k += 1
        path = folder / f"{stem}-{k}.mcap"
    return path


def _log_note(run_log: RunLog | None) -> str:
    """Where the log is, for a message: `` (log: PATH)``, or why there is none to read."""
    if run_log is None:
        return ""
    lost = run_log.lost()
    return f" (the log {run_log.path}: {lost}; nothing was kept)" if lost else \
        f" (log: {run_log.path})"


def _advice(fault: Fault, stats: RunStats, dt: float) -> str:
    """What to try after a safe state, when the cause says it (deadline misses: what was
    measured against the period)."""
    if fault is not Fault.DEADLINE_MISSES:
        return ""
    s = stats.summary()
    return (f". This machine missed {stats.deadline_misses} deadlines of {1e6 * dt:.0f} µs "
            f"(controller step p99 {s['compute_p99_us']:.0f} µs, lateness p99 "
            f"{s['lateness_p99_us']:.0f} µs). Try a lower control.rate_hz, control.cpu and "
            "control.realtime_priority (docs/control-loop.md), fewer other processes, or the "
            "simulated clock (--no-realtime)")


@app.command()
def validate(config: Annotated[Path, typer.Argument(
        help="run or study configuration (YAML), or a shipped one's name as `qprender "
             "configs` lists it")]) -> None:
    """Check a run or study configuration: every field, the device file, the solver."""
    config = resolve_config(config)
    try:
        data, _ = read_yaml(config)
    except ConfigFileError as exc:
        raise fail(2, str(exc)) from None
    if is_study(data):
        from ..study import load_study, tasks

        try:
            st = load_study(config)
        except ConfigFileError as exc:
            raise fail(2, str(exc)) from None
        console.print(f"[green]ok[/] {st.path}: study on {st.device.name}, "
                      f"{st.spec.subjects} subjects, {len(tasks(st))} trials", highlight=False)
        return
    cfg = load_run(config)
    console.print(f"[green]ok[/] {cfg.path}: {cfg.spec.strategy.name} on {cfg.device.name}, "
                  f"{len(cfg.constraints)} constraint(s), solver {cfg.solver}, "
                  f"{cfg.spec.scenario.name}, {cfg.steps} steps", highlight=False)
    database = entry.message_database(cfg, None)
    if database is not None:  # what the handshake will compare with the firmware's
        console.print(f"message database {database.describe()}", highlight=False)
        console.print(f"  from {cfg.dbc}", highlight=False, soft_wrap=True)  # a path, whole


@app.command()
def info() -> None:
    """Version, solvers available here, devices known."""
    table = Table(show_header=False)
    table.add_column(no_wrap=True)
    table.add_column(overflow="fold")  # paths are folded, never cut with "…"
    table.add_row("qprender", __version__)
    table.add_row("solvers", ", ".join(available_solvers()))
    for label, registry in REGISTRIES.items():
        names = [e.name if e.origin == BUILT_IN else f"{e.name} ({e.origin})"
                 for e in registry.entries()]
        table.add_row(label, ", ".join(names))
    table.add_row("device descriptions", f"{', '.join(shipped_devices())} (in {devices_dir()})")
    table.add_row("default run", str(default_config()))
    console.print(table)


def copy_config(source: Path, folder: Path) -> Path:
    """Copy a configuration into ``folder``, its relative paths (the device description,
    the message database) made absolute so that the copy works where it lands."""
    text = source.read_text(encoding="utf-8")
    data, _ = read_yaml(source)
    device = data.get("device")
    relative = [device] if isinstance(device, str) else [
        device.get(key) for key in ("description", "dbc") if isinstance(device, dict)]
    for value in relative:
        if isinstance(value, str) and not Path(value).is_absolute():
            absolute = str((source.parent / value).resolve()).replace("\\", "\\\\")
            text = re.sub(rf"(:\s*){re.escape(value)}(\s|$)", rf"\g<1>{absolute}\g<2>", text,
                          count=1)
    target = folder / source.name
    target.write_text(text, encoding="utf-8")
    return target


@app.command()
def configs(
    copy: Annotated[str | None, typer.Option(
        help="copy this one (e.g. `index_finger/grasp-force-space.yaml`) into `--to`, as a "
             "starting point")] = None,
    to: Annotated[Path, typer.Option(help="folder to copy into")] = Path("."),
    force: Annotated[bool, typer.Option("--force", help="overwrite a file of the same "
                                                        "name")] = False,
) -> None:
    """List the shipped configurations, or copy one into a folder of yours."""
    folder = devices_dir()
    names = {config_name(p): p for p in shipped_configs()}
    if copy is None:
        console.print(f"shipped configurations (in {folder}):", highlight=False, soft_wrap=True)
        for name in names:
            console.print(f"  {name}", highlight=False)
        console.print("copy one to start from: qprender configs --copy NAME", highlight=False)
        return
    source = names.get(copy) or names.get(copy.removesuffix(".yaml") + ".yaml")
    if source is None:
        raise fail(2, f"--copy: no shipped configuration {copy!r}; `qprender configs` "
                       "lists them")
    target = to / source.name
    if target.exists() and not force:
        raise fail(2, f"{target} exists (--force to overwrite)")
    try:
        to.mkdir(parents=True, exist_ok=True)
        written = copy_config(source, to)
    except OSError as exc:
        raise fail(1, f"cannot write {target}: {exc.strerror}") from None
    command = "study" if is_study(read_yaml(written)[0]) else "run"
    console.print(f"wrote {written} (try it: qprender {command} {written})", highlight=False)


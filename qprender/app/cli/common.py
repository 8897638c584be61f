"""What every command shares: the Typer application, the consoles, one-line errors and
loading a run configuration."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.logging import RichHandler
from rich.markup import escape

from ... import __version__, outputs
from ...errors import OutputPathError
from ...yamlio import ConfigFileError
from ..bus_options import BusOptions
from ..config import Run
from ..entry import check_duration, load

# Markdown help: units in brackets ("[s]") stay text (rich markup would eat them); no
# arguments prints the help instead of "Missing command."
app = typer.Typer(add_completion=True,
                  help="The qprender command line: run a configuration, validate one, show "
                       "what is installed.",
                  pretty_exceptions_enable=False, rich_markup_mode="markdown",
                  no_args_is_help=True)
console = Console()
errors = Console(stderr=True, soft_wrap=True)


def _version(value: bool) -> None:
    if value:
        console.print(f"qprender {__version__}", highlight=False)
        raise typer.Exit()


#: ``-v`` counts → the level of qprender's and python-can's ``logging`` messages on stderr.
LEVELS = (logging.WARNING, logging.INFO, logging.DEBUG)


def configure_logging(verbose: int, quiet: bool) -> int:
    """Send the ``logging`` messages of qprender and python-can (loggers ``qprender.*``,
    ``can.*``) to stderr at a level: warnings by default, ``-v`` info, ``-vv`` debug,
    ``--quiet`` errors only. Returns the level."""
    level = logging.ERROR if quiet else LEVELS[min(verbose, len(LEVELS) - 1)]
    handler = RichHandler(console=errors, show_path=False, show_time=False,
                          markup=False, rich_tracebacks=False)
    handler.setFormatter(logging.Formatter("%(name)s: %(message)s"))
    for name in ("qprender", "can"):
        logger = logging.getLogger(name)
        for old in [h for h in logger.handlers if getattr(h, "_qprender_cli", False)]:
            logger.removeHandler(old)
        handler._qprender_cli = True  # type: ignore[attr-defined]  # replaced next time
        logger.addHandler(handler)
        logger.setLevel(level)
    return level


@app.callback()
def _root(
    version: Annotated[bool | None, typer.Option(
        "--version", callback=_version, is_eager=True,
        help="print the version and exit")] = None,
    verbose: Annotated[int, typer.Option(
        "--verbose", "-v", count=True,
        help="more messages on stderr through logging (qprender's and python-can's): -v "
             "info, -vv debug")] = 0,
    quiet: Annotated[bool, typer.Option(
        "--quiet", "-q", help="only errors from logging on stderr")] = False,
) -> None:
    """qprender: rendering strategies for underactuated hand exoskeletons."""
    if verbose and quiet:
        raise fail(2, "--quiet and --verbose: give one")
    configure_logging(verbose, quiet)



def fail(code: int, message: str) -> typer.Exit:
    """Print ``error: message`` on stderr and return the exit to raise (code 2: bad usage or
    configuration; 1: a runtime fault)."""
    errors.print(f"[bold red]error:[/] {escape(message)}", highlight=False)
    return typer.Exit(code)


def checked_duration(duration: float | None, dt: float | None = None) -> float | None:
    """``--duration`` held to the bound of ``control.duration`` and, given the period
    ``dt``, to one period at least
    ([`qprender.app.entry.check_duration()`][qprender.app.entry.check_duration]), or a
    one-line error (exit 2)."""
    try:
        check_duration(duration, dt, "--duration")
    except ValueError as exc:
        raise fail(2, str(exc)) from None
    return duration


def load_run(path: Path | None, bus: BusOptions | None = None) -> Run:
    """The run configuration at ``path`` or of that shipped name
    ([`resolve_config()`][qprender.resources.resolve_config]; default: the shipped default run),
    with
    the CAN bus options given over it, or a one-line error (exit 2)."""
    try:
        return load(path, bus)
    except (ConfigFileError, ValueError) as exc:
        raise fail(2, str(exc)) from None


def output_file(path: Path, option: str, force: bool = False) -> Path:
    """``path`` checked as a file to write before any work
    ([`qprender.outputs.output_file()`][qprender.outputs.output_file]:
    its folder made and writable, not a folder, not there unless ``force``), or a one-line
    error (exit 2)."""
    try:
        return outputs.output_file(path, option, force)
    except OutputPathError as exc:
        raise fail(2, str(exc)) from None


def output_folder(path: Path, option: str, writes: Iterable[str] = (),
                  force: bool = False) -> Path:
    """``path`` checked as the folder of a command's files before any work
    ([`qprender.outputs.output_folder()`][qprender.outputs.output_folder]), or a one-line error
    (exit 2)."""
    try:
        return outputs.output_folder(path, option, writes, force)
    except OutputPathError as exc:
        raise fail(2, str(exc)) from None


#: ``--force``, as every command that writes takes it.
Force = Annotated[bool, typer.Option("--force", help="overwrite files already there")]


# --- the CAN bus, as python-can's tools take it ------------------------------------------
Interface = Annotated[str | None, typer.Option(
    "--interface", "-i", rich_help_panel="CAN bus",
    help="python-can interface (socketcan, slcan, pcan, …), over device.interface")]
Channel = Annotated[str | None, typer.Option(
    "--channel", "-c", rich_help_panel="CAN bus",
    help="the interface's channel (can0, /dev/ttyACM0, …), over device.channel")]
Bitrate = Annotated[int | None, typer.Option(
    "--bitrate", "-b", min=1, rich_help_panel="CAN bus", help="bit/s, over device.bitrate")]
BusKwargs = Annotated[list[str] | None, typer.Option(
    "--bus-kwargs", metavar="NAME=VALUE", rich_help_panel="CAN bus",
    help="an option for the interface, over device.options; repeat the option for more")]
PythonCanConfig = Annotated[bool, typer.Option(
    "--python-can-config", rich_help_panel="CAN bus",
    help="take the bus from python-can's own configuration first (~/.canrc, can.conf, "
         "CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE); the options above still win")]
CanLog = Annotated[Path | None, typer.Option(
    "--can-log", rich_help_panel="CAN bus",
    help="write every CAN frame sent and received, for python-can's tools (.blf, .asc, "
         ".log, .csv, .trc, .mf4)")]


def bus_options(interface: str | None, channel: str | None, bitrate: int | None,
                bus_kwargs: list[str] | None, python_can_config: bool,
                can_log: Path | None) -> BusOptions:
    """The CAN options a command was given (``--can-log`` made absolute: the config's own
    ``device.can_log`` is relative to the config)."""
    return BusOptions(interface, channel, bitrate, tuple(bus_kwargs or ()),
                      python_can_config, None if can_log is None else str(can_log.absolute()))


def checked_can_log(cfg: Run, given: bool, force: bool) -> None:
    """The run's CAN log (``--can-log`` when ``given``, else ``device.can_log``) checked as
    a file to write before any work, or a one-line error (exit 2)."""
    where = getattr(cfg.spec.device, "can_log_file", None)
    path = None if where is None else where(cfg.path)
    if path is not None:
        output_file(path, "--can-log" if given else "device.can_log", force)


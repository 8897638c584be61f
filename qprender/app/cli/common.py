"""What every command shares: the Typer application, the consoles, one-line errors and
loading a run configuration."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape

from ... import __version__, outputs
from ...errors import OutputPathError
from ...resources import default_config, resolve_config
from ...yamlio import ConfigFileError
from ..config import Run, load_config
from ..entry import check_duration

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


@app.callback()
def _root(
    version: Annotated[bool | None, typer.Option(
        "--version", callback=_version, is_eager=True,
        help="print the version and exit")] = None,
) -> None:
    """qprender: rendering strategies for underactuated hand exoskeletons."""



def fail(code: int, message: str) -> typer.Exit:
    """Print ``error: message`` on stderr and return the exit to raise (code 2: bad usage or
    configuration; 1: a runtime fault)."""
    errors.print(f"[bold red]error:[/] {escape(message)}", highlight=False)
    return typer.Exit(code)


def checked_duration(duration: float | None, dt: float | None = None) -> float | None:
    """``--duration`` held to the bound of ``control.duration`` and, given the period
    ``dt``, to one period at least (:func:`qprender.app.entry.check_duration`), or a
    one-line error (exit 2)."""
    try:
        check_duration(duration, dt, "--duration")
    except ValueError as exc:
        raise fail(2, str(exc)) from None
    return duration


def load_run(path: Path | None) -> Run:
    """The run configuration at ``path`` or of that shipped name
    (:func:`~qprender.resources.resolve_config`; default: the shipped default run), or a
    one-line error (exit 2)."""
    try:
        return load_config(resolve_config(path) if path is not None else default_config())
    except ConfigFileError as exc:
        raise fail(2, str(exc)) from None


def output_file(path: Path, option: str, force: bool = False) -> Path:
    """``path`` checked as a file to write before any work (:func:`qprender.outputs.output_file`:
    its folder made and writable, not a folder, not there unless ``force``), or a one-line
    error (exit 2)."""
    try:
        return outputs.output_file(path, option, force)
    except OutputPathError as exc:
        raise fail(2, str(exc)) from None


def output_folder(path: Path, option: str, writes: Iterable[str] = (),
                  force: bool = False) -> Path:
    """``path`` checked as the folder of a command's files before any work
    (:func:`qprender.outputs.output_folder`), or a one-line error (exit 2)."""
    try:
        return outputs.output_folder(path, option, writes, force)
    except OutputPathError as exc:
        raise fail(2, str(exc)) from None


#: ``--force``, as every command that writes takes it.
Force = Annotated[bool, typer.Option("--force", help="overwrite files already there")]

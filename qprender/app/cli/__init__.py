"""The ``qprender`` command line: run a configuration, validate one, show what is installed.

One module per command group, each adding its commands to the one Typer application of
`.common`: `.run` (run, validate, info, configs), `.can` (emulate,
calibrate), `.bench`, `.logs` (plot, export, recover) and `.study`.

Exit codes: 0 ok; 2 bad usage or configuration (a message, no traceback); 1 a runtime
fault (the safety filter latched the safe state, or the device failed).
"""

from __future__ import annotations

from importlib import import_module

from .common import app

#: The command groups, in the order ``qprender --help`` lists their commands (importing a
#: group registers its commands).
GROUPS = ("run", "can", "bench", "logs", "study")
for _group in GROUPS:
    import_module(f".{_group}", __name__)


def main() -> None:
    """Entry point of the ``qprender`` command."""
    app()


__all__ = ["GROUPS", "app", "main"]

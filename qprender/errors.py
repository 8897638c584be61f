"""The exception hierarchy of qprender: every error class it defines, under one root
(`QPRenderError`). The modules that raise them import them from here.

Errors are raised only at the boundary (construction of states, strategies, constraints and
renderers, or an unknown solver name). Numeric trouble inside `qprender.Renderer.step()`
is never an exception: it is a [`qprender.Status`][qprender.Status] on the returned
[`qprender.Proxy`][qprender.Proxy].
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path


class QPRenderError(Exception):
    """Base class of every error qprender raises on purpose."""


class InvalidStateError(QPRenderError, ValueError):
    """A [`RenderState`][qprender.RenderState] argument has the wrong shape or a non-finite entry.

    Attributes:
        argument: name of the offending argument (``"x"``, ``"J_a"``, ...).
    """

    def __init__(self, argument: str, message: str) -> None:
        super().__init__(f"{argument}: {message}")
        self.argument = argument


class ConfigurationError(QPRenderError, ValueError):
    """A strategy, constraint or renderer was built with an invalid parameter.

    Attributes:
        field: name of the offending parameter.
        message: what is wrong with it.
        value: the value that was given.
    """

    def __init__(self, field: str, message: str, value: object = None) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message
        self.value = value


class SolverNotFound(QPRenderError, ValueError):
    """The solver name is unknown or its package is not installed.

    Attributes:
        name: the requested name.
        available: the names that work on this machine.
    """

    def __init__(self, name: str, available: Sequence[str], hint: str = "") -> None:
        listed = ", ".join(available)
        text = f"unknown or unavailable solver {name!r}; available here: {listed}."
        text += " Install more QP solvers with `pip install qprender[solvers]`"
        text += " (adds proxqp, quadprog, piqp through qpsolvers)."
        if hint:
            text += f" {hint}"
        super().__init__(text)
        self.name = name
        self.available = tuple(available)


class UnsupportedProblem(QPRenderError):
    """The chosen solver cannot solve this problem exactly (e.g. ``closed-form`` with coupled
    inequality rows). The message names the solvers that can.

    Attributes:
        solver: the solver that refused.
        suggestions: solver names that handle the problem.
    """

    def __init__(self, solver: str, reason: str, suggestions: Sequence[str]) -> None:
        names = ", ".join(suggestions)
        super().__init__(
            f"solver {solver!r} cannot solve this problem: {reason}. Use one of: {names}")
        self.solver = solver
        self.suggestions = tuple(suggestions)


class NonFiniteInput(QPRenderError):
    """Raised inside a strategy when a per-step input (target pose, user stiffness) is NaN/inf.

    [`Renderer`][qprender.Renderer] catches it and returns a zero-force proxy with status
    ``INVALID_INPUT``; it never escapes `step()`.
    """


class KinematicsError(QPRenderError, ValueError):
    """A closure solve failed: no converged solution, or one outside the device workspace.

    Attributes:
        q: the input-joint vector of the failed solve (forward), if known.
        x: the finger pose of the failed solve (inverse), if known.
    """

    def __init__(self, message: str, q: object = None, x: object = None) -> None:
        super().__init__(message)
        self.q = q
        self.x = x


class DeviceError(QPRenderError):
    """A device failed, or was used after ``close()``."""


class ProtocolError(DeviceError):
    """A frame that cannot be trusted.

    Attributes:
        kind: ``unknown_id``, ``wrong_length`` or ``out_of_range``.
        frame_id: the frame's id.
    """

    def __init__(self, kind: str, frame_id: int, message: str) -> None:
        super().__init__(f"frame 0x{frame_id:03x}: {message}")
        self.kind, self.frame_id = kind, frame_id


class CalibrationError(QPRenderError):
    """Calibration failed, or a run found it missing or stale."""


class ConfigFileError(QPRenderError, ValueError):
    """A file could not be read or validated.

    The message reads ``file:line: field.path: what was expected (got value)``.

    Attributes:
        file: the file's path.
        line: 1-based line of the offending entry (``None`` when unknown).
        field: dotted path of the offending field ('' for the whole file).
    """

    def __init__(self, file: str | Path, line: int | None, field: str, message: str,
                 more: tuple[str, ...] = ()) -> None:
        where = f"{file}:{line}" if line is not None else f"{file}"
        text = f"{where}: {field}: {message}" if field else f"{where}: {message}"
        super().__init__("\n".join((text, *more)))
        self.file, self.line, self.field = str(file), line, field
        #: the further errors of the same file, one ``file:line: field: message`` each
        self.more = more


class SchedulingError(ConfigurationError):
    """A CPU or priority the configuration asks for cannot be had on this machine."""


class PluginError(ConfigurationError):
    """A registered component cannot be loaded (its module fails to import, or the
    attribute is missing). The message names the plugin that declared it."""


class LogWriteError(QPRenderError, OSError):
    """A run's log could not be written (a full disk, a removed folder): raised once, at the
    first failed write; the log writes nothing after it."""


class LiveViewError(QPRenderError, OSError):
    """The live view's server cannot start (its port is in use or not allowed): raised
    before the first period, never during a run."""


class LogFormatError(QPRenderError, ValueError):
    """A file that is not a qprender MCAP log."""


class OutputPathError(QPRenderError, OSError):
    """A command's output cannot be written where it was asked to (checked before the
    work starts: [`qprender.outputs`][qprender.outputs]).

    Attributes:
        option: how the user named the destination (``"--out"``, ``"--log"``).
    """

    def __init__(self, option: str, message: str) -> None:
        super().__init__(f"{option}: {message}")
        self.option = option

"""Stop signals for the control loop: SIGINT, SIGTERM and SIGHUP all unwind the loop the
way Ctrl-C does (a ``KeyboardInterrupt``), so that every device is closed, and its final
disable frame sent, on the way out.

Only the first signal unwinds. From then on, and while the devices are being closed after
a normal end (:meth:`StopSignals.shield`), further signals are counted and ignored: a
second Ctrl-C, or a SIGTERM right after a SIGHUP, can never interrupt the shutdown before
the final frame has gone out.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType
from typing import Any

#: The signals that stop a run (SIGHUP: a closed terminal or a dropped SSH connection).
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, name))


class StopSignals:
    """A context manager that installs the handlers and, when no stop signal came,
    restores the previous ones on exit (after a stop signal the stop signals are ignored
    from then on: the process is ending, and a late second signal must not change how).

    Outside the main thread Python allows no handlers: nothing is installed there (Ctrl-C
    and exceptions still close the devices).

    Attributes:
        received: the first stop signal received (``None`` when none came).
        ignored: how many signals came after it, or during the shielded shutdown.
    """

    def __init__(self) -> None:
        self.received: signal.Signals | None = None
        self.ignored = 0
        self._shielded = False
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self._shielded:
            self.ignored += 1
            return
        self._shielded = True  # before raising: a second signal finds the shield up
        self.received = signal.Signals(signum)
        raise KeyboardInterrupt

    def shield(self) -> None:
        """From now on, ignore stop signals (call it before closing the devices)."""
        self._shielded = True

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.received is not None:
            # the process is on its way out: a late second signal must neither raise nor
            # kill it (changing its exit code) after the final frame; ignored at the OS
            # level, which also lasts through the interpreter's shutdown
            for sig in self._previous:
                signal.signal(sig, signal.SIG_IGN)
            self._previous.clear()
            return
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous.clear()

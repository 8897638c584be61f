"""Stop signals for the control loop: SIGINT, SIGTERM and SIGHUP ask the loop to stop.

A handler never raises into library code: it only records the signal (`StopSignals.
received`); the loop runners read `StopSignals.requested()` between periods, end the
loop, and the devices are closed on the way out (each sends its final disable frame). A
``KeyboardInterrupt`` raised wherever the main thread happened to be (inside python-can's
virtual bus, with its queue's lock held) could leave the process hung and still sending
enabled frames; a flag cannot.

The shutdown is bounded: the first stop signal starts a hard deadline
(`HARD_DEADLINE` seconds) after which the process writes one line to stderr and exits
with `EXIT_HARD_DEADLINE`, whatever it is doing (the firmware's watchdog then stops the
actuators). A second signal can only shorten that deadline, to `SECOND_SIGNAL_DEADLINE`
from then (long enough for every final frame: three tries of 0.1 s per node), never
interrupt what is running. A handler only assigns values (the main thread may hold any lock
when it runs); the deadline is kept by a thread that polls it.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from types import FrameType, TracebackType
from typing import Any, Literal

#: The signals that stop a run (SIGHUP: a closed terminal or a dropped SSH connection).
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, name))
#: Seconds from the first stop signal to the forced exit, when the shutdown has not ended.
HARD_DEADLINE = 5.0
#: Seconds from a second stop signal to the forced exit (it never lengthens the deadline).
SECOND_SIGNAL_DEADLINE = 2.0
#: The exit status of a forced exit.
EXIT_HARD_DEADLINE = 3
#: How often the forced exit's thread looks at the deadline [s].
WATCH_PERIOD = 0.05
#: The stop signals whoever started this process ignored (``nohup``: SIGHUP), as they were
#: when this module was first imported: no block takes them. (One that a block left ignored
#: as it ended is taken by the next.)
INHERITED_IGNORED = frozenset(sig for sig in STOP_SIGNALS
                              if signal.getsignal(sig) is signal.SIG_IGN)


class StopSignals:
    """A context manager that installs the handlers and restores the previous ones on exit
    (after a stop signal the stop signals stay ignored, unless ``late="return"``: the
    process is ending, and a late signal must not change how).

    Outside the main thread Python allows no handlers: nothing is installed there. A
    signal that whoever started the process ignored stays ignored (the Unix convention:
    ``nohup`` ignores SIGHUP, a non-interactive shell's ``&`` SIGINT), so a study started
    with ``nohup`` does not stop when its terminal closes; one that an earlier block of
    this process left ignored is taken again.

    Args:
        hard_deadline: seconds from the first signal to the forced exit (``None``: none;
            tests in a process that must survive pass ``None``).
        late: what a stop signal does after the guarded block has ended with none received:
            ``"restore"`` gives the previous handlers back (their default: end the
            process); ``"ignore"`` ignores it, for a command whose work after the block is
            only its report, so that a signal arriving then cannot change its exit status
            (seen: a run that had latched the safe state by itself, killed by a late SIGHUP
            while printing why, exited −1 instead of 1). ``"return"`` gives them back
            even after a stop signal, for a call that returns to its caller
            ([`qprender.app.run()`][qprender.app.run] in a notebook, whose Ctrl-C must work again).
        consequence: what the forced exit's line says follows from it.

    Attributes:
        received: the first stop signal received (``None`` when none came).
        ignored: how many stop signals came after it.
        deadline: the forced exit's time on ``time.monotonic()`` (``None``: none running).
    """

    def __init__(self, hard_deadline: float | None = HARD_DEADLINE,
                 late: Literal["restore", "ignore", "return"] = "restore",
                 consequence: str = "the device's watchdog stops the actuators") -> None:
        if late not in ("restore", "ignore", "return"):
            raise ValueError(f"late: 'restore', 'ignore' or 'return' (got {late!r})")
        self.late = late
        self.consequence = consequence
        self.received: signal.Signals | None = None
        self.ignored = 0
        self.hard_deadline = hard_deadline
        self.deadline: float | None = None
        self._previous: dict[int, Any] = {}
        self._done = threading.Event()  # set by __exit__ (the main thread), never a handler

    def requested(self) -> bool:
        """True once a stop signal has come (the loop ends after its current period)."""
        return self.received is not None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        # A handler runs between two bytecodes of the main thread, which may hold any lock
        # at that moment (an Event's, a queue's): it only assigns plain values. Taking a
        # lock here deadlocked a run whose second signal came inside Event.set.
        if self.received is None:
            self.received = signal.Signals(signum)
            seconds = self.hard_deadline
        else:
            self.ignored += 1
            seconds = SECOND_SIGNAL_DEADLINE
        if seconds is not None and self.hard_deadline is not None:
            at = time.monotonic() + seconds
            if self.deadline is None or at < self.deadline:  # only ever shortened
                self.deadline = at

    def _watch(self) -> None:
        """The forced exit: polls the deadline the handlers set (no lock is shared with
        them), until the guarded block ends."""
        while not self._done.wait(WATCH_PERIOD):
            deadline = self.deadline
            if deadline is not None and time.monotonic() >= deadline:
                name = self.received.name if self.received is not None else "a stop signal"
                os.write(2, f"error: the shutdown after {name} did not end within its "
                            f"deadline: exiting ({self.consequence})\n".encode())
                os._exit(EXIT_HARD_DEADLINE)

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            if self.hard_deadline is not None:
                threading.Thread(target=self._watch, name="qprender-stop-deadline",
                                 daemon=True).start()
            for sig in STOP_SIGNALS:
                if sig in INHERITED_IGNORED:
                    continue  # ignored by whoever started us (nohup, a shell's `&`): kept
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._done.set()  # the block this guarded has ended: no forced exit
        if self.late != "return" and (self.received is not None or self.late == "ignore"):
            # the process is on its way out: a late signal must neither interrupt nor kill
            # it (changing its exit code); ignored at the OS level, which also lasts
            # through the interpreter's shutdown
            for sig in self._previous:
                signal.signal(sig, signal.SIG_IGN)
            self._previous.clear()
            return
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous.clear()

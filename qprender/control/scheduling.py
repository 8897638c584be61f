"""Where and how urgently the paced loop runs: CPU affinity and real-time priority.

Both are off by default and set only for a paced (real-time) run: ``control.cpu`` pins the
process to one CPU (``os.sched_setaffinity``), ``control.realtime_priority`` runs it under
``SCHED_FIFO`` at that priority (``os.sched_setscheduler``), so that ordinary processes no
longer preempt the loop. A loop at real-time priority that never sleeps would starve the
machine, so the priority is refused on the simulated clock (which runs flat out). When the
OS does not allow a setting, `scheduled()` raises `SchedulingError` naming the
field and what would allow it; the previous settings are restored when the loop ends.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

from ..errors import SchedulingError as SchedulingError  # defined in the one hierarchy, used here

#: SCHED_FIFO priorities Linux accepts.
PRIORITIES = range(1, 100)




@contextlib.contextmanager
def scheduled(cpu: int | None = None, priority: int | None = None,
              paced: bool = True) -> Iterator[list[str]]:
    """Run the body pinned to ``cpu`` and at SCHED_FIFO ``priority`` (each when not
    ``None``); yields what was set, as text for the user. Restores the previous affinity
    and scheduler on exit.

    Raises:
        SchedulingError: the field that cannot be applied, and why.
    """
    done: list[str] = []
    undo: list[tuple[str, object]] = []
    try:
        if cpu is not None:
            if not hasattr(os, "sched_setaffinity"):
                raise SchedulingError("control.cpu", "CPU affinity is not supported on this "
                                      "system", cpu)
            allowed = os.sched_getaffinity(0)
            if cpu not in allowed:
                raise SchedulingError("control.cpu", f"CPU {cpu} is not available to this "
                                      f"process (allowed: {sorted(allowed)})", cpu)
            os.sched_setaffinity(0, {cpu})
            undo.append(("affinity", allowed))
            done.append(f"pinned to CPU {cpu}")
        if priority is not None:
            if not paced:
                raise SchedulingError("control.realtime_priority", "needs a paced run "
                                      "(realtime: true): a loop on the simulated clock never "
                                      "sleeps and would starve the machine", priority)
            if priority not in PRIORITIES or not hasattr(os, "sched_setscheduler"):
                raise SchedulingError("control.realtime_priority", "must be 1–99 on a "
                                      "system with SCHED_FIFO", priority)
            policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            except PermissionError:
                raise SchedulingError(
                    "control.realtime_priority",
                    f"SCHED_FIFO priority {priority} is not permitted for this user (allow "
                    "it with an rtprio limit in /etc/security/limits.conf, or the "
                    "CAP_SYS_NICE capability), or remove the field", priority) from None
            undo.append(("scheduler", (policy, param)))
            done.append(f"SCHED_FIFO priority {priority}")
        yield done
    finally:
        for kind, previous in reversed(undo):
            with contextlib.suppress(OSError):
                if kind == "affinity":
                    os.sched_setaffinity(0, previous)  # type: ignore[arg-type]
                else:
                    policy, param = previous  # type: ignore[misc]
                    os.sched_setscheduler(0, policy, param)

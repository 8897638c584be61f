"""Stop signals (qprender.control.signals): a signal sets a flag and never raises into library
code; the loop ends between periods; the shutdown has a hard deadline that a second signal
can only shorten. In-process, with the handlers given back afterwards; the hard deadline in
a child process of its own."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator

import can
import numpy as np
import pytest

import qprender as qr
from qprender.control import Controller
from qprender.control.runner import run_simulated
from qprender.control.signals import (
    EXIT_HARD_DEADLINE,
    SECOND_SIGNAL_DEADLINE,
    STOP_SIGNALS,
    StopSignals,
)
from qprender.scenarios import TrajectoryTracking
from qprender.sim import Simulator

from .helpers import ROOT


@pytest.fixture(autouse=True)
def restore_handlers() -> Iterator[None]:
    saved = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


@pytest.mark.parametrize("first,second", [(signal.SIGTERM, signal.SIGINT),
                                          (signal.SIGHUP, signal.SIGTERM),
                                          (signal.SIGINT, signal.SIGINT)])
def test_a_signal_sets_the_flag_and_never_raises(first: signal.Signals,
                                                 second: signal.Signals) -> None:
    """Failed first: the handler raised KeyboardInterrupt wherever the main thread was."""
    stops = StopSignals(hard_deadline=None)
    with stops:
        os.kill(os.getpid(), first)  # handled before kill returns, in this thread
        assert stops.requested() and stops.received is first
        os.kill(os.getpid(), second)
    assert stops.received is first and stops.ignored == 1
    # after a stop signal they stay ignored (the process is ending)
    assert all(signal.getsignal(sig) is signal.SIG_IGN for sig in STOP_SIGNALS)


IGNORED_AT_START = """
import os, signal
from qprender.control.signals import StopSignals
stops = StopSignals(hard_deadline=None, late="ignore")
with stops:
    os.kill(os.getpid(), signal.SIGHUP)
    assert not stops.requested(), "SIGHUP, ignored by nohup, stopped the block"
    os.kill(os.getpid(), signal.SIGTERM)
    assert stops.received is signal.SIGTERM, "SIGTERM did not stop the block"
again = StopSignals(hard_deadline=None)
with again:
    os.kill(os.getpid(), signal.SIGINT)
    assert again.received is signal.SIGINT, "SIGINT, left ignored by the first, not taken"
print("ok")
"""


def test_a_signal_ignored_by_whoever_started_the_process_stays_ignored() -> None:
    """``nohup`` ignores SIGHUP: a run or a study under it goes on when its terminal
    closes, and the other stop signals still stop it; a signal that an earlier block left
    ignored as it ended is taken by the next (a second study from the same Python).
    Failed first: the handler was installed over the inherited SIG_IGN, and the hang-up
    stopped the block."""
    import subprocess
    import sys

    def nohup() -> None:
        signal.signal(signal.SIGHUP, signal.SIG_IGN)

    done = subprocess.run([sys.executable, "-c", IGNORED_AT_START], capture_output=True,
                          text=True, timeout=60, preexec_fn=nohup)
    assert done.returncode == 0 and done.stdout == "ok\n", done.stderr


def test_a_quiet_run_restores_the_handlers() -> None:
    before = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    with StopSignals(hard_deadline=None) as stops:
        pass
    assert stops.received is None and not stops.requested()
    assert {sig: signal.getsignal(sig) for sig in STOP_SIGNALS} == before


def test_a_command_ignores_stop_signals_after_its_block() -> None:
    """late="ignore": after a quiet block only the command's report is left, and a stop
    signal then is ignored at the OS level (tests/test_cli.py sends one to a run)."""
    with StopSignals(hard_deadline=None, late="ignore") as stops:
        pass
    assert stops.received is None
    assert all(signal.getsignal(sig) is signal.SIG_IGN for sig in STOP_SIGNALS)
    with pytest.raises(ValueError, match="late"):
        StopSignals(late="forget")  # type: ignore[arg-type]


def test_a_call_gives_the_handlers_back_even_after_a_stop_signal() -> None:
    """late="return" (qprender.app.run): the caller's process goes on after the signal
    that ended the loop, and its own Ctrl-C must work again. Failed first: the signals
    stayed ignored, and a notebook could no longer be interrupted."""
    before = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    with StopSignals(hard_deadline=None, late="return") as stops:
        os.kill(os.getpid(), signal.SIGINT)
    assert stops.received is signal.SIGINT
    assert {sig: signal.getsignal(sig) for sig in STOP_SIGNALS} == before


def test_a_signal_inside_a_virtual_bus_read_interrupts_nothing() -> None:
    """The main thread waits in python-can's virtual bus (queue.get) when the signal comes:
    the read returns as it would, the bus still works (failed first: KeyboardInterrupt was
    raised inside queue.get, which once left its lock held and the run hung)."""
    a = can.Bus(interface="virtual", channel="signals")
    b = can.Bus(interface="virtual", channel="signals")
    try:
        with StopSignals(hard_deadline=None) as stops:
            threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
            assert a.recv(timeout=0.3) is None
            assert stops.received is signal.SIGINT
            b.send(can.Message(arbitration_id=1, data=b"\x01", is_extended_id=False))
            msg = a.recv(timeout=1.0)
            assert msg is not None and bytes(msg.data) == b"\x01"
    finally:
        a.shutdown()
        b.shutdown()


def test_the_loop_ends_after_the_period_the_signal_came_in() -> None:
    device = qr.load_device(ROOT / "devices" / "index_finger" / "device.yaml")
    sim = Simulator(device, seed=0)
    renderer = qr.Renderer(qr.ForceSpace(0.5), [qr.ActuatorSaturation(25.0)])
    scenario = TrajectoryTracking(center=np.radians([20, 15]), amplitude=np.radians([8, 4]))
    controller = Controller(sim, renderer, scenario, 1e-3)

    def progress(i: int) -> None:
        if i == 9:
            os.kill(os.getpid(), signal.SIGTERM)

    with StopSignals(hard_deadline=None) as stops:
        stats = run_simulated(controller, 1000, progress, stops.requested)
    assert stats.steps == 10


def test_a_stop_asked_before_the_first_period_commands_nothing() -> None:
    device = qr.load_device(ROOT / "devices" / "index_finger" / "device.yaml")
    sim = Simulator(device, seed=0)
    controller = Controller(sim, qr.Renderer(qr.ForceSpace(0.5)),
                            TrajectoryTracking(center=np.radians([20, 15]),
                                               amplitude=np.radians([8, 4])), 1e-3)
    stats = run_simulated(controller, 100, stop=lambda: True)
    assert stats.steps == 0 and sim.t == 0.0


HANG = """
import os, signal, sys, time
from qprender.control.signals import StopSignals
with StopSignals(hard_deadline={deadline}):
    sys.stdout.write(f"{{time.monotonic()!r}}\\n"); sys.stdout.flush()
    os.kill(os.getpid(), signal.SIGINT)
    {second}
    time.sleep(60)  # a shutdown that never ends
"""


def hang(deadline: float, second: str = "pass") -> tuple[subprocess.CompletedProcess[str],
                                                         float]:
    """Run a child whose shutdown hangs; (its result, seconds from its first signal to its
    end, on the machine's monotonic clock, which both processes share)."""
    code = textwrap.dedent(HANG.format(deadline=deadline, second=second))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    return done, time.monotonic() - float(done.stdout.split()[0])


def test_a_shutdown_that_hangs_ends_at_the_hard_deadline_non_zero() -> None:
    """It ends no sooner than the deadline, and not long after (load may delay the exit
    itself: 5 s of slack for that, the deadline being the promise)."""
    done, wall = hang(0.5)
    assert done.returncode == EXIT_HARD_DEADLINE, done
    assert "did not end within its deadline" in done.stderr
    assert 0.5 <= wall < 0.5 + 5


def test_a_second_signal_only_shortens_the_deadline() -> None:
    done, wall = hang(60.0, "os.kill(os.getpid(), signal.SIGTERM)")
    assert done.returncode == EXIT_HARD_DEADLINE, done
    assert SECOND_SIGNAL_DEADLINE <= wall < SECOND_SIGNAL_DEADLINE + 5  # not the first's 60 s


def test_a_late_second_signal_never_lengthens_it() -> None:
    """The first deadline (0.5 s) is earlier than a second signal's at 0.2 s (0.2 + 2 s):
    the exit comes at the first's (the slack for load is under the 1.7 s difference)."""
    done, wall = hang(0.5, "time.sleep(0.2); os.kill(os.getpid(), signal.SIGTERM)")
    assert done.returncode == EXIT_HARD_DEADLINE, done
    assert 0.5 <= wall < 0.2 + SECOND_SIGNAL_DEADLINE


def test_a_handler_takes_no_lock_the_main_thread_may_hold() -> None:
    """The main thread is inside Event.set of the guard when the second signal comes (seen
    in a double-signal trial: the handler's own Event.set waited for that lock forever,
    and so did the deadline's thread). The handlers only assign values: with that lock
    held by the interrupted code, both return."""
    stops = StopSignals(hard_deadline=5.0)
    done: list[bool] = []

    def interrupted() -> None:
        with stops._done._cond:  # what Event.set holds when the handler runs
            stops._handle(signal.SIGINT, None)
            stops._handle(signal.SIGTERM, None)
        done.append(True)

    worker = threading.Thread(target=interrupted, daemon=True)
    worker.start()
    worker.join(10.0)
    assert done == [True], "a handler waited for a lock the interrupted code held"
    assert stops.received is signal.SIGINT and stops.ignored == 1
    assert stops.deadline is not None

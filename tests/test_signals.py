"""Stop signals (qprender.control.signals): the first SIGINT, SIGTERM or SIGHUP unwinds like
Ctrl-C; every later one, and any during a shielded shutdown, is ignored, so it can never
interrupt the final frame. In-process, with the handlers given back afterwards."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator

import pytest

from qprender.control.signals import STOP_SIGNALS, StopSignals


@pytest.fixture(autouse=True)
def restore_handlers() -> Iterator[None]:
    saved = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


@pytest.mark.parametrize("first,second", [(signal.SIGTERM, signal.SIGINT),
                                          (signal.SIGHUP, signal.SIGTERM),
                                          (signal.SIGINT, signal.SIGINT)])
def test_only_the_first_signal_unwinds(first: signal.Signals, second: signal.Signals) -> None:
    stops = StopSignals()
    closed = False
    with pytest.raises(KeyboardInterrupt), stops:
        try:
            os.kill(os.getpid(), first)  # handled before kill returns, in this thread
            raise AssertionError("the first signal did not unwind")
        finally:  # the shutdown: a second signal arrives in the middle of it
            os.kill(os.getpid(), second)
            closed = True
    assert closed and stops.received is first and stops.ignored == 1
    # after a stop signal they stay ignored (the process is ending)
    assert all(signal.getsignal(sig) is signal.SIG_IGN for sig in STOP_SIGNALS)


def test_a_shielded_shutdown_ignores_signals_and_a_quiet_run_restores_the_handlers() -> None:
    before = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    stops = StopSignals()
    with stops:
        stops.shield()  # a normal end: the devices are being closed
        os.kill(os.getpid(), signal.SIGHUP)
    assert stops.received is None and stops.ignored == 1
    assert {sig: signal.getsignal(sig) for sig in STOP_SIGNALS} == before

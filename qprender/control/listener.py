"""Observers of a control loop, shaped like python-can's ``Listener`` (docs/control-loop.md).

A [`Controller`][qprender.control.Controller] pushes to each of its listeners every step's record
(`StepListener.on_step()`, right after the command is written) and every event as it
happens (`StepListener.on_event()`: the safety filter's reactions and what the device did
outside the steps, the handshake and the final frame); `StepListener.stop()` is called
once when the run is over (`stop_listeners()`). A listener
that raises is dropped and the next step trips the safe state (``listener_error``): it never
breaks the step it was called from.

Subclass `Listener` and override what you need, or hand the controller a plain
callable, which is called with every record (`OnStep`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol, TypeAlias, runtime_checkable

from ..device import DeviceEvent
from .safety import SafetyEvent

if TYPE_CHECKING:
    from .controller import StepRecord

#: What `StepListener.on_event()` receives.
LoopEvent: TypeAlias = SafetyEvent | DeviceEvent


@runtime_checkable
class StepListener(Protocol):
    """What a controller calls: see the module docstring."""

    def on_step(self, record: StepRecord) -> None:
        """One control step's record, right after its command was written."""
        ...

    def on_event(self, event: LoopEvent) -> None:
        """A safety reaction ([`SafetyEvent`][qprender.control.SafetyEvent]) or a device event
        ([`DeviceEvent`][qprender.device.DeviceEvent]), as it happens."""
        ...

    def stop(self) -> None:
        """The run is over: release what the listener holds (close a file)."""
        ...


class Listener:
    """A `StepListener` that does nothing: override the methods you need."""

    def on_step(self, record: StepRecord) -> None:
        """Called with every step's record (default: nothing)."""

    def on_event(self, event: LoopEvent) -> None:
        """Called with every event (default: nothing)."""

    def stop(self) -> None:
        """Called once at the end of the run (default: nothing)."""

    def __call__(self, record: StepRecord) -> None:
        """A listener is also a callable of the records, as python-can's is of messages."""
        self.on_step(record)


class OnStep(Listener):
    """A plain callable of the step records as a listener (``controller.add_listener(f)``
    wraps ``f`` in one)."""

    def __init__(self, callback: Callable[[StepRecord], None]) -> None:
        self.callback = callback

    def on_step(self, record: StepRecord) -> None:
        self.callback(record)

    @property
    def name(self) -> str:
        """The callable's name, for a message."""
        return str(getattr(self.callback, "__qualname__", None) or type(self.callback).__name__)


def as_listener(listener: StepListener | Callable[[StepRecord], None]) -> StepListener:
    """``listener`` itself when it has the `StepListener` methods, else the callable
    wrapped in `OnStep`.

    Raises:
        TypeError: neither a listener nor a callable.
    """
    if isinstance(listener, StepListener):
        return listener
    if callable(listener):
        return OnStep(listener)
    raise TypeError(f"a listener has on_step/on_event/stop or is a callable of the step "
                    f"records, got {type(listener).__name__}")


def listener_name(listener: StepListener) -> str:
    """A listener's name, for a message."""
    return listener.name if isinstance(listener, OnStep) else type(listener).__qualname__

"""A device kind: the simulated finger whose measurements arrive late.

``kind: delayed_sim`` is the simulator of ``kind: sim`` with a transport delay of
``delay_periods`` control periods between the sensors and the controller (a slow
fieldbus, a filter's group delay). One class and its schema, as for a strategy or a
scenario.
"""

from __future__ import annotations

from collections import deque
from contextlib import ExitStack
from typing import Annotated, Any, Literal

from pydantic import Field

from qprender.app.config import DeviceSchema, Run
from qprender.app.schemas.devices import SimulationSchema
from qprender.device import Device, Measurement
from qprender.sim import Simulator


class DelayedSimulator(Simulator):
    """The simulator, its measurements held back ``delay_periods`` reads."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.delay_periods = 0
        self._held: deque[Measurement] = deque()

    def _read(self) -> Measurement:
        self._held.append(super()._read())
        if len(self._held) > self.delay_periods + 1:
            self._held.popleft()
        return self._held[0]


class DelayedSimConfig(SimulationSchema, DeviceSchema):
    """The device section of ``kind: delayed_sim``: every field of ``kind: sim`` and the
    delay."""

    kind: Literal["delayed_sim"]
    delay_periods: Annotated[int, Field(ge=0, le=50)] = 2
    simulator_class = DelayedSimulator

    def open(self, run: Run, seed: int | None, stack: ExitStack, *,
             skip_calibration: bool = False,
             relaxed_user: bool = False) -> tuple[Device, Simulator | None]:
        sim = self.simulator(run, seed, relaxed_user)
        assert isinstance(sim, DelayedSimulator)
        sim.delay_periods = self.delay_periods
        stack.enter_context(sim)
        return sim, sim

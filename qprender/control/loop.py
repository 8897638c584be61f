"""One control step and a simulated-clock run: the path of DESIGN §5 without the safety
filter (which comes with the control-loop issue and wraps :func:`control_step`).

measurement → kinematics → scenario target → stiffness estimate → Renderer.step → force
loop (PWM devices) → command.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..device import Command, CommandMode, Device, Measurement
from ..render import Renderer
from ..scenarios.base import Scenario
from ..state import FloatArray, Proxy, RenderState
from .force_loop import ForceLoop


@dataclass
class StepRecord:
    """What one control step saw and did."""

    t: float
    x: FloatArray
    x_d: FloatArray
    proxy: Proxy
    command: Command


@dataclass
class LoopState:
    """What the loop carries between steps."""

    previous: Measurement | None = None
    x: FloatArray | None = None
    records: list[StepRecord] = field(default_factory=list)


def control_step(device: Device, renderer: Renderer, scenario: Scenario, state: LoopState,
                 dt: float, force_loop: ForceLoop | None = None) -> StepRecord:
    """Read, render, command: one period of the loop."""
    kin = device.kinematics
    meas = device.read()
    x = kin.forward(meas.q, state.x)
    J = kin.jacobian(meas.q, x)
    previous = state.previous
    qdot_a = np.zeros(kin.m) if previous is None else (meas.q_a - previous.q_a) / dt
    render_state = RenderState(x, J[:, : kin.m], J[:, kin.m:], qdot_a=qdot_a, dt=dt)
    x_d = scenario.target(meas.t, x)
    proxy = renderer.step(render_state, x_d)
    if device.command_mode is CommandMode.FORCE:
        command = Command(CommandMode.FORCE, proxy.tau_a)
    else:
        if force_loop is None:
            raise ValueError("a PWM device needs a ForceLoop")
        command = Command(CommandMode.PWM, force_loop.update(proxy.tau_a, meas.tau_a, dt))
    device.write(command)
    state.previous, state.x = meas, x
    record = StepRecord(meas.t, x, np.asarray(x_d, dtype=np.float64), proxy, command)
    state.records.append(record)
    return record


def run(device: Device, renderer: Renderer, scenario: Scenario, steps: int, dt: float,
        force_loop: ForceLoop | None = None) -> list[StepRecord]:
    """``steps`` control steps on a simulated clock (as fast as the machine goes)."""
    scenario.reset()
    state = LoopState()
    for _ in range(steps):
        control_step(device, renderer, scenario, state, dt, force_loop)
    return state.records

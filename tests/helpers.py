"""Paths and device descriptions the tests share (one place to derive them)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from qprender.control import Controller, ForceLoop, SafetyFilter, StepRecord
from qprender.control.controller import delivered_works
from qprender.device import Command, CommandMode, Device
from qprender.render import Renderer
from qprender.scenarios import Scenario

#: the repository's root
ROOT = Path(__file__).resolve().parents[1]
#: the shipped device folders
DEVICES = ROOT / "devices"
#: the surrogate index finger: its description, configurations and CAN database
FINGER_DIR = DEVICES / "index_finger"
FINGER_FILE = FINGER_DIR / "device.yaml"
FINGER_CONFIGS = FINGER_DIR / "configs"
FINGER_DBC = FINGER_DIR / "can.dbc"
#: the five-finger hand
HAND_DIR = DEVICES / "hand"
HAND_FILE = HAND_DIR / "device.yaml"
HAND_CONFIGS = HAND_DIR / "configs"


def run(device: Device, renderer: Renderer, scenario: Scenario, steps: int, dt: float,
        force_loop: ForceLoop | None = None, safety: SafetyFilter | None = None,
        estimator: Any = None) -> list[StepRecord]:
    """``steps`` control steps on a simulated clock (as fast as the machine goes), every
    step's record kept."""
    records: list[StepRecord] = []
    controller = Controller(device, renderer, scenario, dt, safety, force_loop, estimator,
                            records)
    controller.start()
    for _ in range(steps):
        controller.step()
    return records


def command(mode: CommandMode | str, value: ArrayLike, enable: bool = True) -> Command:
    """A command from a mode's name and a list of values."""
    return Command(CommandMode(mode), np.asarray(value, dtype=np.float64).reshape(-1), enable)


def delivered_energy(records: Sequence[StepRecord]) -> float:
    """The actuators' work on the finger over a run [J]: the sum of ``delivered_works``."""
    return float(delivered_works(records).sum())

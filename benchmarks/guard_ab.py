"""A/B of the output guard's hot-path command check, in one process: the check switched off
and on, interleaved, for ``Renderer.step`` (one finger and the hand, equality and
saturated, at a workspace pose of the shipped devices) and for the full
``Controller.step`` on the simulator (the grasp configs). Prints Markdown tables, the ones
in docs/benchmarks.md::

    python benchmarks/guard_ab.py
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import ExitStack
from typing import Any

import numpy as np

import qprender as qr
from qprender import guard
from qprender.app.assembly import build_controller, build_device
from qprender.app.config import load_config
from qprender.control.runner import run_simulated
from qprender.control.summary import ComputeTimes
from qprender.resources import devices_dir

CHECK: Callable[..., float] = guard.command_error


def switch(on: bool) -> None:
    """The guard's command check on, or replaced by one that always passes."""
    guard.command_error = CHECK if on else (lambda *args, **kwargs: 0.0)  # type: ignore[assignment]


def renderers() -> dict[str, tuple[qr.Renderer, qr.RenderState, np.ndarray]]:
    cells = {}
    for device in ("index_finger", "hand"):
        kin = qr.load_device(devices_dir() / device / "device.yaml").kinematics
        lo, hi = kin.x_range
        state = kin.render_state(kin.inverse(lo + 0.4 * (hi - lo)))
        x_d = lo + 0.7 * (hi - lo)
        for label, constraints in (("equality", []),
                                   ("saturated", [qr.ActuatorSaturation(0.5)])):
            renderer = qr.Renderer(qr.ForceSpace(0.5), constraints, solver="daqp")
            cells[f"{device}, {label}"] = (renderer, state, x_d)
    return cells


def percentiles(values: list[float]) -> str:
    a = np.asarray(values) * 1e6
    return f"{np.median(a):.0f} / {np.percentile(a, 99):.0f}"


def main(rounds: int = 7, steps: int = 500) -> None:
    cells = renderers()
    times: dict[tuple[str, bool], list[float]] = {}
    for _ in range(rounds):
        for on in (False, True):
            switch(on)
            for name, (renderer, state, x_d) in cells.items():
                for _ in range(steps):
                    t0 = time.perf_counter()
                    renderer.step(state, x_d)
                    times.setdefault((name, on), []).append(time.perf_counter() - t0)
    print("| Renderer.step, daqp, ForceSpace | check off: median / p99 µs "
          "| check on: median / p99 µs | ratio (median) |\n|---|---|---|---|")
    for name in cells:
        off, on_ = times[(name, False)], times[(name, True)]
        print(f"| {name} | {percentiles(off)} | {percentiles(on_)} | "
              f"{np.median(on_) / np.median(off):.2f} |")
    runs: dict[str, Any] = {name: load_config(devices_dir() / device / "configs"
                                              / "grasp-force-space.yaml")
                            for name, device in (("one finger", "index_finger"),
                                                 ("five fingers", "hand"))}
    compute: dict[tuple[str, bool], list[float]] = {}
    for _ in range(3):
        for on in (False, True):
            switch(on)
            for name, run in runs.items():
                step_times = ComputeTimes()
                with ExitStack() as stack:
                    device, sim = build_device(run, None, stack)
                    controller = build_controller(run, device, sim)
                    controller.add_listener(step_times)
                    run_simulated(controller, 1500)
                compute.setdefault((name, on), []).extend(step_times[150:])
    switch(True)
    print("\n| Controller.step, simulator, grasp | check off: median / p99 µs, within 1 ms "
          "| check on: median / p99 µs, within 1 ms |\n|---|---|---|")
    for name in runs:
        row = []
        for on in (False, True):
            values = compute[(name, on)]
            within = 100 * np.mean(np.asarray(values) <= 1e-3)
            row.append(f"{percentiles(values)}, {within:.1f} %")
        print(f"| {name} | {row[0]} | {row[1]} |")


if __name__ == "__main__":
    main()

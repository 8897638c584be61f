"""The passivity controller's rows, the closed grasp cycle, and both on active renderers in
the simulator (the true energy is the simulator's own actuator work)."""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest

import qprender as qr
from qprender.app.assembly import build_controller, build_device
from qprender.app.config import load_config
from qprender.control import run_simulated
from qprender.resources import devices_dir

from .test_observer import state


def controller(initial: float = 0.0) -> qr.PassivityController:
    return qr.PassivityController(2e-5, 25.0, 500.0, trend_margin=1e-6, initial=initial,
                                  window=4)


def test_while_the_energy_is_positive_the_force_scales_with_it() -> None:
    pc = controller(initial=1e-4)
    pc.observe(state(0.0), np.zeros(1))
    lo, hi = pc.bounds(1, 1e-3)
    assert hi[0] == pytest.approx(1e-4 / 2e-5) and lo[0] == pytest.approx(-5.0)


def test_a_deficit_is_dissipated_against_a_trusted_motion_as_computed_by_hand() -> None:
    """2 N pushed along +10 µm per period for four periods: E = −80 µJ. The trend is
    +10 µm, trusted beyond 1 µm: the force is −min(80 µJ / 9 µm, 500 · 9 µm / 1 ms, 25 N)
    = −4.5 N (the damping term)."""
    pc = controller()
    for _ in range(4):
        pc.observe(state(10e-6), np.array([2.0]))
    assert pc.energy == pytest.approx(-80e-6)
    lo, hi = pc.bounds(1, 1e-3)
    assert lo[0] == hi[0] == pytest.approx(-4.5)
    pc.observe(state(-10e-6), np.array([2.0]))  # the motion reverses: trend +5 µm
    lo, hi = pc.bounds(1, 1e-3)
    # E = −60 µJ; trusted 4 µm: min(15 N, 2 N, 25 N) = 2 N against the trend
    assert pc.energy == pytest.approx(-60e-6)
    assert lo[0] == hi[0] == pytest.approx(-2.0)


def test_with_no_trusted_motion_a_deficit_gives_no_force() -> None:
    pc = controller()
    pc.observe(state(10e-6), np.array([2.0]))
    for dq in (-5e-7, 5e-7, -5e-7, 5e-7):  # the window (4) now holds no net motion
        pc.observe(state(dq), np.zeros(1))
    lo, hi = pc.bounds(1, 1e-3)
    assert pc.energy < 0 and lo[0] == hi[0] == 0.0


def test_the_rows_hold_on_every_solver(solver: str) -> None:
    renderer = qr.Renderer(qr.Naive(2.0), [controller(), qr.ActuatorSaturation(25.0)],
                           solver=solver, verify=True)
    pc = renderer.constraints[0]
    assert isinstance(pc, qr.PassivityController)
    for dq in (10e-6,) * 6 + (0.0,) * 3:
        proxy = renderer.step(state(dq), [0.6, 0.5])
        assert proxy.status is qr.Status.OK, proxy.message
        lo, hi = pc.bounds(1, 1e-3)
        assert lo[0] - 1e-6 <= proxy.tau_a[0] <= hi[0] + 1e-6


CYCLE = """
device: {{kind: sim, description: {device}, actuator: force_source, seed: 0}}
strategy: {strategy}
constraints:
  - {{name: actuator_saturation, limit: 25.0}}
{extra}
solver: {{name: daqp}}
scenario: {{name: grasp_and_release, limits_deg: [30.0, 30.0]}}
control: {{rate_hz: 1000}}
safety: {{max_force_N: 25.0, max_slew_N_per_s: 5000.0, engage_time: 0.2}}
"""
WRONG_OS = ("{name: operational_space, stiffness: 0.5, user_stiffness: "
            "{kind: fixed, matrix: [[0.4, 0.2], [0.2, 0.2]]}}")  # the truth is 0.04·I


def cycle_work(tmp_path: Path, strategy: str, extra: str = "") -> float:
    """The true work the actuators did on the finger over one closed cycle [J]."""
    path = tmp_path / "cycle.yaml"
    path.write_text(CYCLE.format(device=devices_dir() / "index_finger" / "device.yaml",
                                 strategy=strategy, extra=extra), encoding="utf-8")
    run = load_config(path)
    with ExitStack() as stack:
        device, sim = build_device(run, 0, stack)
        ctl = build_controller(run, device, sim)
        ctl.records = None
        run_simulated(ctl, round(run.duration / run.dt))
    assert sim is not None
    return float(sim.actuator_work)


#: how far the observer, booking the safety filter's set-point against the quantised,
#: noisy stroke, may be from the simulator's own actuator work over this cycle [J]
#: (measured up to 3.3e-5 J here: the force follows the set-point with a lag, and a
#: force that moves with the sensor noise does not telescope it away)
OBSERVER_ERROR = 5e-5


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["{name: naive, stiffness: 2.0}", WRONG_OS])
def test_the_energy_rows_hold_active_renderers_to_their_initial_energy(
        tmp_path: Path, strategy: str) -> None:
    """Naive and an OperationalSpace whose K_st is badly wrong deliver net energy over a
    closed cycle (0.44 and 0.54 mJ measured); with the passivity controller or the tank
    (0.1 mJ to start) the true net work is at most that 0.1 mJ, within the observer's
    error."""
    initial = 1e-4
    assert cycle_work(tmp_path, strategy) > 3e-4  # active without the rows
    for extra in (f"  - {{name: passivity_controller, initial: {initial}}}",
                  f"  - {{name: energy_tank, capacity: 0.01, initial: {initial}}}"):
        assert cycle_work(tmp_path, strategy, extra) <= initial + OBSERVER_ERROR


def test_the_config_derives_the_margins_from_the_device(tmp_path: Path) -> None:
    """Without ``margin``: the rated stroke per period (0.02 m/s × 1 ms); the controller's
    trend margin adds the sensor's 3σ over the window to 1 % of that over N/2 periods, and
    its limit is the saturation's and its damping reaches it at 2 % of the rated speed;
    a limit above the saturation is refused."""
    path = tmp_path / "c.yaml"
    path.write_text(CYCLE.format(
        device=devices_dir() / "index_finger" / "device.yaml",
        strategy="{name: naive, stiffness: 0.5}",
        extra="  - {name: energy_tank, capacity: 0.01}\n"
              "  - {name: passivity_controller, window: 10}"), encoding="utf-8")
    run = load_config(path)
    tank, pc = run.constraints[1], run.constraints[2]
    assert isinstance(tank, qr.EnergyTank) and isinstance(pc, qr.PassivityController)
    assert tank.margin[0] == pytest.approx(2e-5) and tank.observer.window == 0
    assert pc.margin[0] == pytest.approx(2e-5) and pc.limit[0] == 25.0  # the saturation
    assert pc.damping == pytest.approx(25.0 / (50 * 0.02))
    sensor = 3 * np.sqrt(2 * (5e-6 ** 2 + 1e-5 ** 2 / 12)) / 10
    assert pc.trend_margin[0] == pytest.approx(sensor + 0.01 * 2e-5 * 5)

    path.write_text(CYCLE.format(
        device=devices_dir() / "index_finger" / "device.yaml",
        strategy="{name: naive, stiffness: 0.5}",
        extra="  - {name: passivity_controller, limit: 26.0}"), encoding="utf-8")
    with pytest.raises(qr.ConfigFileError, match=r"constraints.1.limit: 26 N is above"):
        load_config(path)

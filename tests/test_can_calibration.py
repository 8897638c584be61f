"""Calibration: recovers offsets injected into the emulator's sensors; runs apply it and
refuse a real device whose calibration is missing or made for another description."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import qprender as qr
from qprender.app.cli import app
from qprender.can import Protocol
from qprender.can.calibration import (
    CalibrationError,
    calibrate,
    calibration_path,
    load_calibration,
)
from qprender.can.device import CanDevice, open_bus
from qprender.can.emulator import Emulator
from qprender.device import CommandMode
from qprender.sim import Simulator

from .helpers import ROOT

OFFSETS = {"force": [0.4], "pot": [0.02], "fsr": [0.3, -0.2]}


@pytest.fixture
def device_dir(tmp_path: Path) -> Path:
    """A copy of the device folder (calibration writes into it)."""
    folder = tmp_path / "index_finger"
    shutil.copytree(ROOT / "devices" / "index_finger", folder)
    return folder


def test_calibration_recovers_injected_offsets(device_dir: Path) -> None:
    desc = qr.load_device(device_dir / "device.yaml")
    sim = Simulator(desc, seed=1, x_init=np.zeros(2),
                    finger=qr.sim.FingerModel.default(2, *desc.kinematics.x_range, rest=[0, 0]),
                    sensor_offsets=OFFSETS)  # the relaxed finger rests at the reference pose
    protocol = Protocol(device_dir / "can.dbc")
    dev_bus, host_bus = open_bus("virtual", "cal", 1_000_000), open_bus("virtual", "cal", 1_000_000)
    emulator = Emulator(dev_bus, protocol, sim)
    host = CanDevice(desc.kinematics, protocol, host_bus, CommandMode.FORCE,
                     clock=lambda: sim.t, timeout=0.0025, after_write=emulator.step)
    try:
        result = calibrate(host, desc, samples=300)
        # noise: force 0.05 N, pot 0.02°, pads 0.02 N over 300 samples (+ the DBC's steps)
        assert result.force_offset[0] == pytest.approx(0.4, abs=0.02)
        assert result.passive_offset[0] == pytest.approx(0.02, abs=np.radians(0.01))
        np.testing.assert_allclose(result.pad_offset, [0.3, -0.2], atol=0.01)
        host.calibration = result
        readings = np.array([(host.write(qr.device.Command.zero(CommandMode.FORCE, 1, False)),
                              host.read().tau_a[0])[1] for _ in range(200)])
        assert abs(readings.mean()) < 0.02  # the bias is gone
    finally:
        host.close()
        dev_bus.shutdown()
    path = result.save(calibration_path(desc))
    loaded = load_calibration(desc, required=True)
    assert loaded is not None and path.is_file()
    np.testing.assert_allclose(loaded.force_offset, result.force_offset)
    # the description changes: the calibration is stale
    (device_dir / "device.yaml").write_text((device_dir / "device.yaml").read_text()
                                            + "\n# edited\n")
    desc2 = qr.load_device(device_dir / "device.yaml")
    with pytest.raises(CalibrationError, match="another version"):
        load_calibration(desc2, required=True)
    assert load_calibration(desc2, required=False) is None


def can_config(device_dir: Path, emulator: bool, offsets: bool = False) -> Path:
    text = (ROOT / "devices" / "index_finger" / "configs" / "grasp-force-space-can.yaml"
            ).read_text()
    if offsets:
        text = text.replace("    heartbeat_timeout: 0.05",
                            "    heartbeat_timeout: 0.05\n    finger: {rest_deg: [0.0, 0.0]}\n"
                            "    initial_pose_deg: [0.0, 0.0]\n"
                            "    sensor_offsets: {force: [0.4], pot: [0.02], fsr: [0.3, -0.2]}")
    if not emulator:  # a real device: an adapter's interface, and no emulator section
        head, _, _ = text.partition("  emulator:")
        text = head + text.partition("  emulator:")[2].split("\n\n", 1)[1]
        text = text.replace("interface: virtual", "interface: socketcan").replace(
            "channel: qprender-demo", "channel: can0")
    path = device_dir / "configs" / "test-can.yaml"
    path.write_text(text)
    return path


def test_cli_calibrate_then_run(device_dir: Path) -> None:
    runner = CliRunner()
    config = can_config(device_dir, emulator=True, offsets=True)
    result = runner.invoke(app, ["calibrate", str(config), "--yes", "--samples", "200"])
    assert result.exit_code == 0, result.output
    assert (device_dir / "calibration.yaml").is_file() and "force offset [0.4" in result.output
    result = runner.invoke(app, ["run", str(config), "--duration", "0.1", "--no-log"])
    assert result.exit_code == 0, result.output


def test_a_real_device_without_calibration_is_refused(device_dir: Path) -> None:
    config = can_config(device_dir, emulator=False)
    result = CliRunner().invoke(app, ["run", str(config), "--duration", "0.05", "--no-log"])
    assert result.exit_code == 2, result.output
    assert "calibration.yaml: missing" in result.output


def test_calibrate_never_writes_into_the_shipped_devices(tmp_path: Path) -> None:
    shipped = ROOT / "devices" / "index_finger"
    before = (shipped / "calibration.yaml").exists()
    config = shipped / "configs" / "grasp-force-space-can.yaml"
    result = CliRunner().invoke(app, ["calibrate", str(config), "--yes"],
                                env={"COLUMNS": "200"})
    assert result.exit_code == 2 and "--out PATH" in result.output, result.output
    assert "qprender configs --copy index_finger/grasp-force-space-can.yaml" in result.output
    assert (shipped / "calibration.yaml").exists() == before


def test_calibrate_to_a_path_the_config_names_then_run(device_dir: Path) -> None:
    runner = CliRunner()
    config = can_config(device_dir, emulator=True, offsets=True)
    config.write_text(config.read_text().replace(
        "  interface: virtual", "  calibration: my-calibration.yaml\n  interface: virtual"))
    result = runner.invoke(app, ["calibrate", str(config), "--yes", "--samples", "100"])
    assert result.exit_code == 0, result.output
    written = config.parent / "my-calibration.yaml"
    assert written.is_file() and not (device_dir / "calibration.yaml").exists()
    assert "to use it" not in result.output  # the config already names it
    result = runner.invoke(app, ["run", str(config), "--duration", "0.1", "--no-log"])
    assert result.exit_code == 0, result.output


def test_a_finger_off_the_reference_pose_is_not_taken_for_a_mounting_offset(
        device_dir: Path) -> None:
    """A user who was asked to hold the reference pose and did not: the finger rests at
    (20, 30) deg, and its passive joint is far from the pose."""
    desc = qr.load_device(device_dir / "device.yaml")
    sim = Simulator(desc, seed=0, x_init=np.radians([20.0, 30.0]),
                    finger=qr.sim.FingerModel.default(2, *desc.kinematics.x_range,
                                                      rest=np.radians([20.0, 30.0])))
    with pytest.raises(CalibrationError, match="was the finger held"):
        calibrate(sim, desc, samples=50)


def test_the_shipped_can_demo_calibrates_end_to_end(tmp_path: Path) -> None:
    """As a new user: copy the demo, calibrate it (the emulated user holds the pose when
    asked; the file goes beside the copy), name it in the copy, run with it. Failed first:
    the default target was in the shipped devices, the advice said to copy the config,
    which changed nothing; with --out, the relaxed simulated finger rested 3.1 deg off the
    reference pose and the calibration could never succeed."""
    runner = CliRunner()
    copied = runner.invoke(app, ["configs", "--copy", "index_finger/grasp-force-space-can",
                                 "--to", str(tmp_path)])
    assert copied.exit_code == 0, copied.output
    config = tmp_path / "grasp-force-space-can.yaml"
    result = runner.invoke(app, ["calibrate", str(config), "--yes"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert (tmp_path / "calibration.yaml").is_file()
    assert f"set `device.calibration: calibration.yaml` in {config}" in result.output
    config.write_text(config.read_text().replace(
        "  interface: virtual", "  calibration: calibration.yaml\n  interface: virtual"))
    run = runner.invoke(app, ["run", str(config), "--duration", "0.2", "--no-log"])
    assert run.exit_code == 0, run.output
    again = runner.invoke(app, ["calibrate", str(config), "--yes"])
    assert again.exit_code == 2 and "exists" in again.output


def test_a_simulated_user_holds_the_pose_it_is_asked_to() -> None:
    desc = qr.load_device(ROOT / "devices" / "index_finger" / "device.yaml")
    sim = Simulator(desc, seed=0)  # the default finger rests at (13.5, 18) deg
    sim.user = qr.sim.holding(sim.finger, np.zeros(2))
    zero = qr.device.Command.zero(sim.command_mode, sim.m, enable=False)
    for _ in range(500):
        sim.write(zero)
        sim.read()
    rest_distance = np.abs(sim.finger.rest)
    # held to 1/(1 + ratio) of the rest's distance, and still (no oscillation)
    assert np.all(np.abs(sim.truth().x) <= 1.05 * rest_distance
                  / (1 + qr.sim.finger.HOLD_STIFFNESS_RATIO))


def test_both_phases_are_announced(device_dir: Path) -> None:
    sim = Simulator(qr.load_device(device_dir / "device.yaml"), seed=0,
                    x_init=np.zeros(2))
    said: list[str] = []
    calibrate(sim, sim.description, samples=20, hold=said.append)
    assert len(said) == 2 and "tared" in said[0] and "reference pose" in said[1]


def test_calibrate_keeps_a_calibration_unless_forced(device_dir: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """Checked before the device is opened; failed first: a calibration there was
    replaced silently."""
    import qprender.app.cli.can as can_cli

    def no_device(*args: object, **kwargs: object) -> None:
        raise AssertionError("the device was opened before the output was checked")

    config = can_config(device_dir, emulator=True, offsets=True)
    args = ["calibrate", str(config), "--yes", "--samples", "100"]
    assert CliRunner().invoke(app, args).exit_code == 0
    last = (device_dir / "calibration.yaml").read_text()
    monkeypatch.setattr(can_cli, "build_device", no_device)
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output
    assert "device.calibration: " in result.output and "exists (--force" in result.output
    assert (device_dir / "calibration.yaml").read_text() == last
    monkeypatch.undo()
    result = CliRunner().invoke(app, [*args, "--force"])
    assert result.exit_code == 0, result.output
    assert "force_offset_N" in (device_dir / "calibration.yaml").read_text()
    assert [p.name for p in device_dir.iterdir() if p.name.endswith(".partial")] == []

"""The CAN bus as python-can's tools take it (qprender.app.bus_options): --interface,
--channel, --bitrate and --bus-kwargs over the configuration, python-can's own
configuration under them when asked, and -v/--quiet through logging."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from typer.testing import CliRunner

from qprender.app import load_config
from qprender.app.bus_options import BusOptions, apply, parse_bus_kwargs, python_can_settings
from qprender.app.cli import app

from .helpers import FINGER_CONFIGS

CAN_CONFIG = FINGER_CONFIGS / "grasp-force-space-can.yaml"
DEVICE = {"kind": "can", "interface": "virtual", "channel": "demo", "bitrate": 1_000_000,
          "options": {"a": 1}}


@pytest.fixture
def no_python_can_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """python-can's configuration from this test only: no ~/.canrc, can.ini or CAN_*."""
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    return tmp_path


def test_the_options_given_win_over_the_file() -> None:
    section = apply(DEVICE, BusOptions(interface="socketcan", channel="can0",
                                       bitrate=500_000, bus_kwargs=("b=2", "a=x")))
    assert section == {"kind": "can", "interface": "socketcan", "channel": "can0",
                       "bitrate": 500_000, "options": {"a": "x", "b": 2}}
    assert apply(DEVICE, BusOptions()) == DEVICE  # nothing given: the file as it is


def test_bus_kwargs_are_cast_as_python_can_casts_them() -> None:
    assert parse_bus_kwargs(["n=1000", "x=0.5", "on=true", "off=False", "name=pcan_usb",
                             "empty="]) == {"n": 1000, "x": 0.5, "on": True, "off": False,
                                            "name": "pcan_usb", "empty": ""}
    with pytest.raises(ValueError, match="--bus-kwargs: 'serial' is not name=value"):
        parse_bus_kwargs(["serial"])


def test_python_can_configuration_only_when_asked_and_under_the_options(
        no_python_can_config: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """python-can's environment and files give the bus only with --python-can-config, and
    what is given on the command line wins over them."""
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "vcan0")
    monkeypatch.setenv("CAN_BITRATE", "250000")
    assert python_can_settings() == {"interface": "socketcan", "channel": "vcan0",
                                     "bitrate": 250000}
    assert apply(DEVICE, BusOptions(interface="pcan"))["channel"] == "demo"  # not asked
    section = apply(DEVICE, BusOptions(python_can_config=True, channel="vcan1"))
    assert (section["interface"], section["channel"], section["bitrate"]) == \
        ("socketcan", "vcan1", 250000)
    monkeypatch.delenv("CAN_INTERFACE")
    monkeypatch.delenv("CAN_CHANNEL")
    monkeypatch.delenv("CAN_BITRATE")
    with pytest.raises(ValueError, match=r"^--python-can-config: python-can's configuration "
                                         r"gives no bus"):
        python_can_settings()
    (no_python_can_config / ".canrc").write_text(
        "[default]\ninterface = kvaser\nchannel = 0\nbitrate = 125000\n")
    assert python_can_settings() == {"interface": "kvaser", "channel": "0", "bitrate": 125000}


def test_a_simulated_device_refuses_bus_options() -> None:
    with pytest.raises(ValueError, match=r"^--channel: the configuration.s device is not on "
                                         r"a CAN bus"):
        apply({"kind": "sim"}, BusOptions(channel="can0"))
    result = CliRunner().invoke(app, ["run", "--interface", "socketcan", "--no-log"])
    assert result.exit_code == 2 and "--interface: the configuration's device is not on a " \
        "CAN bus (device.kind: sim)" in result.output, result.output


def test_the_options_reach_the_bus_and_are_validated_as_the_file_is(
        no_python_can_config: Path) -> None:
    """--interface moves the demo off the in-process virtual bus: the host alone opens
    the interface named (python-can's own error says it was that one). Failed first: no
    such option."""
    runner = CliRunner()
    result = runner.invoke(app, ["run", str(CAN_CONFIG), "--interface", "no-such-bus",
                                 "--no-log"])
    assert result.exit_code == 1 and "unknown CAN interface 'no-such-bus'" in result.output
    cfg = load_config(CAN_CONFIG, BusOptions(interface="socketcan", channel="vcan9",
                                             bitrate=500_000, bus_kwargs=("fd=true",)))
    device = cfg.spec.device
    assert (device.interface, device.channel, device.bitrate) == ("socketcan", "vcan9",
                                                                 500_000)
    assert device.options == {"fd": True} and not device.in_process
    result = runner.invoke(app, ["run", str(CAN_CONFIG), "--bitrate", "0"])
    assert result.exit_code == 2
    result = runner.invoke(app, ["calibrate", str(CAN_CONFIG), "--bus-kwargs", "serial"])
    assert result.exit_code == 2 and "'serial' is not name=value" in result.output


def test_verbose_and_quiet_set_the_logging_level() -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["-v", "run", str(CAN_CONFIG), "--duration", "0.05",
                                 "--no-log"])
    assert result.exit_code == 0, result.output
    said = " ".join(result.output.split())  # as wrapped at the console's width
    assert "opened python-can interface virtual on qprender-demo" in said
    assert "final disable frame sent to every node" in said
    assert logging.getLogger("can").level == logging.INFO
    result = runner.invoke(app, ["--quiet", "run", str(CAN_CONFIG), "--duration", "0.05",
                                 "--no-log"])
    assert result.exit_code == 0 and "opened python-can" not in result.output
    assert logging.getLogger("qprender").level == logging.ERROR
    result = runner.invoke(app, ["-vv", "run", "--duration", "0.05", "--no-log"])
    assert logging.getLogger("qprender").level == logging.DEBUG
    assert runner.invoke(app, ["-q", "-v", "run"]).exit_code == 2
    runner.invoke(app, ["run", "--duration", "0.01", "--no-log"])  # the default again
    assert logging.getLogger("qprender").level == logging.WARNING

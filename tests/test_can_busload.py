"""The bus-load arithmetic (qprender.can.busload): frame sizes with stuffing at their worst,
one finger and five on a classic bus, and its table run from an installed package."""

from __future__ import annotations

from pathlib import Path

import pytest

from qprender.can import Protocol
from qprender.can.busload import frame_bits, load, traffic

from .helpers import FINGER_DBC

PROTO = Protocol(FINGER_DBC, nodes=5)

def test_bus_load_arithmetic() -> None:
    assert frame_bits(8) == 135  # docs/can-protocol.md's worst case for 8 data bytes
    assert frame_bits(0) == 55
    one = load(traffic(PROTO, 1))
    five = load(traffic(PROTO, 5))
    assert one == pytest.approx(0.349, abs=0.001)
    assert five > 1.0  # five fingers at 1 kHz do not fit one classic bus
    assert load(traffic(PROTO, 5, control_hz=200.0, pads_hz=200.0)) < 0.4


def test_the_bus_load_table_runs_where_the_package_is_installed(tmp_path: Path) -> None:
    """docs/can-protocol.md's `python -m qprender.can.busload`, from a folder that is not
    the repository (an installed package finds its own shipped DBC)."""
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-m", "qprender.can.busload"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "five fingers, everything at 1 kHz" in result.stdout

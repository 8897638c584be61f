"""Where the shipped device descriptions and run configs are.

In a checkout they live in ``devices/`` at the repository's top; an installed wheel ships the
same files as the package ``qprender.devices``.
"""

from __future__ import annotations

from pathlib import Path

#: The run of ``qprender run`` without a config: the simulated finger, virtual grasp,
#: ForceSpace.
DEFAULT_CONFIG = "index_finger/configs/grasp-force-space.yaml"


def devices_dir() -> Path:
    """The folder holding one sub-folder per device."""
    here = Path(__file__).resolve().parent
    checkout = here.parent / "devices"
    if (checkout / "index_finger" / "device.yaml").is_file():
        return checkout
    return here / "devices"  # the wheel installs devices/ as qprender/devices


def default_config() -> Path:
    """The embedded default run configuration."""
    return devices_dir() / DEFAULT_CONFIG

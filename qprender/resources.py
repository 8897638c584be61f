"""Where the shipped device descriptions and run configs are.

In a checkout they live in ``devices/`` at the repository's top; an installed wheel ships the
same files as the package ``qprender.devices``.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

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


def benchmark_module(name: str = "render") -> ModuleType:
    """A module of the benchmarks, always as the package ``qprender.benchmarks``: the wheel
    installs ``benchmarks/`` under that name; in a checkout, where the ``qprender/`` folder
    shadows the installed package, the ``benchmarks/`` folder beside it is registered as
    that package first. Either way the modules import their siblings relatively."""
    package = f"{__package__}.benchmarks"
    checkout = Path(__file__).resolve().parent.parent / "benchmarks"
    if package not in sys.modules and (checkout / "__init__.py").is_file():
        spec = importlib.util.spec_from_file_location(
            package, checkout / "__init__.py", submodule_search_locations=[str(checkout)])
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[package] = module
        spec.loader.exec_module(module)
    return importlib.import_module(f"{package}.{name}")


def default_config() -> Path:
    """The embedded default run configuration."""
    return devices_dir() / DEFAULT_CONFIG

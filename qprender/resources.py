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


def shipped_configs() -> list[Path]:
    """The run and study configurations shipped with qprender (``<device>/configs/*.yaml``)."""
    return sorted(devices_dir().glob("*/configs/*.yaml"))


def config_name(path: Path) -> str:
    """A shipped configuration's name as ``qprender configs`` lists it:
    ``<device>/<file>.yaml``."""
    return f"{path.parent.parent.name}/{path.name}"


def resolve_config(given: str | Path) -> Path:
    """The configuration file a command was given: the file itself when there is one, else
    the shipped configuration of that name, written as ``qprender configs`` lists it
    (``index_finger/grasp-force-space.yaml``), without ``.yaml``, or as its path in a
    checkout (``devices/index_finger/configs/study.yaml``), from any folder. Returns
    ``given`` unchanged when it names neither (the caller reports it missing)."""
    path = Path(given)
    if path.is_file():
        return path
    parts = [p for p in path.parts if p not in (".", "devices", "configs")]
    if len(parts) != 2:
        return path
    device, name = parts
    shipped = devices_dir() / device / "configs" / (name if name.endswith((".yaml", ".yml"))
                                                    else f"{name}.yaml")
    return shipped if shipped.is_file() else path

"""Where the shipped files are (qprender.resources): the device folders, the embedded
default run, and the benchmarks as the package ``qprender.benchmarks``, in a checkout as in
an installed wheel (docs/installation.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

import qprender as qr
from qprender.resources import DEFAULT_CONFIG, benchmark_module, default_config, devices_dir

from .helpers import DEVICES


def test_the_devices_folder_holds_every_shipped_device() -> None:
    folder = devices_dir()
    assert folder.resolve() == DEVICES.resolve()  # a checkout uses its own devices/
    for name in ("index_finger", "hand"):
        assert (folder / name / "device.yaml").is_file(), name
        assert qr.load_device(name).kinematics.n > 0  # and a name loads it


def test_the_default_run_is_the_shipped_force_space_grasp() -> None:
    path = default_config()
    assert path.is_file() and path == devices_dir() / DEFAULT_CONFIG
    assert path.name == "grasp-force-space.yaml" and path.parent.parent.name == "index_finger"


def test_a_benchmark_module_is_loaded_as_the_package_qprender_benchmarks() -> None:
    module = benchmark_module("render")
    assert module.__name__ == "qprender.benchmarks.render"
    assert module.__package__ == "qprender.benchmarks"
    assert benchmark_module("render") is module  # loaded once
    assert benchmark_module().__name__ == "qprender.benchmarks.render"


def test_a_config_name_resolves_to_the_shipped_file_and_a_real_file_comes_first(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from qprender.resources import config_name, resolve_config, shipped_configs

    monkeypatch.chdir(tmp_path)
    shipped = devices_dir() / "index_finger" / "configs" / "study-quick.yaml"
    assert shipped in shipped_configs()
    assert config_name(shipped) == "index_finger/study-quick.yaml"
    for name in ("index_finger/study-quick.yaml", "index_finger/study-quick",
                 "devices/index_finger/configs/study-quick.yaml", "./index_finger/study-quick"):
        assert resolve_config(name) == shipped, name
    (tmp_path / "index_finger").mkdir()
    mine = tmp_path / "index_finger" / "study-quick.yaml"
    mine.write_text("mine")
    assert resolve_config("index_finger/study-quick.yaml") == Path(
        "index_finger/study-quick.yaml")  # the user's own file
    for missing in ("index_finger/nothing", "a/b/c", "nothing.yaml"):
        assert resolve_config(missing) == Path(missing)

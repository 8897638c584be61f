"""Device descriptions: the shipped files load; bad files name the file, line and field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

import qprender as qr
from qprender.yamlio import Yaml12Loader, read_yaml

from .helpers import DEVICES

FINGER_FILE = DEVICES / "index_finger" / "device.yaml"


def test_shipped_descriptions_load() -> None:
    finger = qr.load_device(FINGER_FILE)
    assert finger.name == "index-finger-surrogate"
    assert (finger.kinematics.n, finger.kinematics.m) == (2, 1)
    assert "README.md" in finger.files
    assert finger.sensors.potentiometer.resolution_rad == pytest.approx(np.radians(300) / 4096)
    hand = qr.load_device(DEVICES / "hand" / "device.yaml")
    assert (hand.kinematics.n, hand.kinematics.m) == (10, 5)


def test_a_shipped_device_loads_by_name_from_any_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert qr.load_device("index_finger").path == FINGER_FILE
    assert qr.load_device("hand").kinematics.n == 10
    with pytest.raises(qr.ConfigFileError, match=r"pinky: neither a file nor a shipped device"
                       r" \(shipped: hand, index_finger\)"):
        qr.load_device("pinky")
    (tmp_path / "hand").mkdir()  # a folder of that name here is not a description file
    with pytest.raises(qr.ConfigFileError, match="hand: "):
        qr.load_device("hand")
    with pytest.raises(qr.ConfigFileError, match="file not found"):
        qr.load_device("pinky.yaml")  # a file name is never taken for a device name


def test_the_finger_jacobian_changes_across_the_workspace() -> None:
    kin = qr.load_device(FINGER_FILE).kinematics
    q = kin.workspace_samples(2, seed=5)
    assert np.abs(kin.jacobian(q[0]) - kin.jacobian(q[1])).max() > 0.01


def test_yaml_1_2_numbers_and_booleans() -> None:
    data = yaml.load("a: 1e-6\nb: on\nc: yes\nd: true\ne: 10\nf: .5\ng: -2.5E+3\n",
                     Loader=Yaml12Loader)
    assert data == {"a": 1e-6, "b": "on", "c": "yes", "d": True, "e": 10, "f": 0.5,
                    "g": -2500.0}
    assert isinstance(data["e"], int)


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "device.yaml"
    p.write_text(text, encoding="utf-8")
    return p


GOOD = FINGER_FILE.read_text(encoding="utf-8")


def line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


@pytest.mark.parametrize(
    ("edit", "field", "needle", "words"),
    [
        (("  force_limit_N: 30.0", "  force_limit_N: -1.0"), "actuator.force_limit_N",
         "force_limit_N", "must be > 0 (got -1.0)"),
        (("  force_limit_N: 30.0", "  force_limit_N: thirty"), "actuator.force_limit_N",
         "force_limit_N", "valid number"),
        (("  force_limit_N: 30.0", "  force_limit_N: 30.0\n  colour: red"), "actuator.colour",
         "colour", "unknown field"),
        (("  model: surrogate_finger", "  model: tendon_glove"), "kinematics.model", "model:",
         "tendon_glove"),
        # one actuator vocabulary, the run configuration's: geared or force_source
        (("  kind: geared ", "  kind: geared_linear "), "actuator.kind", "kind: geared_linear",
         "input should be 'geared' or 'force_source' (got 'geared_linear')"),
        (("    crank: 70.0", "    crank: 0.0"), "kinematics.geometry.crank", "crank:",
         "must be > 0"),
        (("    rho: [42.77, 22.59]", "    rho: [42.77]"), "kinematics.geometry.rho", "rho:",
         "at least 2"),
        (("  stroke_m: {min: 0.0, max: 0.02}", "  stroke_m: {min: 0.02, max: 0.0}"),
         "actuator.stroke_m", "stroke_m: {min", "min must be < max"),
        (("  potentiometer: {bits: 12,", "  potentiometer: {bits: on,"),
         "sensors.potentiometer.bits", "potentiometer: {bits", "valid integer"),
        (("  fsr_N: {resolution: 0.01,", "  fsr_N: {resolution: '1e-2',"),
         "sensors.fsr_N.resolution", "fsr_N", "valid number"),
    ],
)
def test_bad_fields_name_file_line_and_field(tmp_path: Path, edit: tuple[str, str], field: str,
                                             needle: str, words: str) -> None:
    old, new = edit
    assert old in GOOD
    text = GOOD.replace(old, new, 1)
    path = write(tmp_path, text)
    with pytest.raises(qr.ConfigFileError) as err:
        qr.load_device(path)
    e = err.value
    assert e.field == field
    assert e.line == line_of(text, needle)
    assert str(e).startswith(f"{path}:{e.line}: {field}: ")
    assert words in str(e)


def test_missing_field(tmp_path: Path) -> None:
    text = GOOD.replace("  max_speed_m_s: 0.02\n", "", 1)
    with pytest.raises(qr.ConfigFileError, match=r"actuator\.max_speed_m_s: required") as err:
        qr.load_device(write(tmp_path, text))
    assert err.value.line == line_of(text, "actuator:")


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [("", 1, "empty"), ("name: [unclosed\n", 2, "not valid YAML"),
     ("a: 1\n  b: 2\n", 2, "not valid YAML")],
)
def test_unreadable_files(tmp_path: Path, text: str, line: int, words: str) -> None:
    with pytest.raises(qr.ConfigFileError, match=words) as err:
        qr.load_device(write(tmp_path, text))
    assert err.value.line == line


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(qr.ConfigFileError, match="file not found") as err:
        qr.load_device(tmp_path / "nope.yaml")
    assert err.value.file.endswith("nope.yaml")


def test_marks_map_every_entry_to_its_line(tmp_path: Path) -> None:
    _, marks = read_yaml(write(tmp_path, "a:\n  b: 1\n  c:\n    - 2\n    - {d: 3}\n"))
    assert marks[("a",)] == 1 and marks[("a", "b")] == 2 and marks[("a", "c", 1, "d")] == 5

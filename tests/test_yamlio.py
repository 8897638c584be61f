"""Reading YAML (qprender.yamlio): a key given twice is refused with both lines, in a run
file and in a device description; a file that is not a configuration (binary, a large
table) gets one line, never itself echoed back."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

import qprender as qr
from qprender.app.cli import app
from qprender.yamlio import ConfigFileError, read_yaml

from .helpers import GOOD, ROOT, write_run

runner = CliRunner()


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Runs write their default logs into the current folder: keep them out of the repo."""
    monkeypatch.chdir(tmp_path)


def test_a_key_given_twice_is_refused_with_both_lines(tmp_path: Path) -> None:
    text = GOOD.replace("  max_force_N: 25.0", "  max_force_N: 25.0\n  max_force_N: 30.0")
    path = write_run(tmp_path, text)
    first = text.splitlines().index("  max_force_N: 25.0") + 1
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2, result.output
    assert f"run.yaml:{first + 1}: safety.max_force_N: given twice (first on line {first})" \
        in result.output.replace("\n", "")
    nested = GOOD.replace("    limit: 25.0", "    limit: 25.0\n    limit: 20.0")
    result = runner.invoke(app, ["validate", str(write_run(tmp_path, nested))])
    assert result.exit_code == 2 and "constraints.0.limit: given twice" in result.output
    # the device description is read the same way
    device = (ROOT / "devices" / "index_finger" / "device.yaml").read_text()
    twice = tmp_path / "twice.yaml"
    twice.write_text(device.replace("name: ", "name: x\nname: ", 1))
    with pytest.raises(ConfigFileError, match="name: given twice"):
        qr.load_device(twice)


def test_files_that_are_not_configurations_get_one_line(tmp_path: Path) -> None:
    log = tmp_path / "x.mcap"
    log.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    result = runner.invoke(app, ["validate", str(log)])
    assert result.exit_code == 2 and "not a text file" in result.output, result.output
    table = tmp_path / "run.csv"
    table.write_text("t,x0,x1\n" + "".join(f"{i},0.1,0.2\n" for i in range(20000)))
    result = runner.invoke(app, ["validate", str(table)])
    assert result.exit_code == 2 and "not a configuration" in result.output, result.output[:300]
    assert len(result.output) < 400  # not the whole file back


def test_yaml_1_2_booleans_and_floats(tmp_path: Path) -> None:
    """YAML 1.2's core schema, not PyYAML's 1.1: ``yes``/``on`` stay strings, ``1e3`` is a
    float (1.1 reads it as a string), integers stay integers."""
    path = tmp_path / "types.yaml"
    path.write_text("a: yes\nb: on\nc: true\nd: 1e3\ne: 25\nf: .inf\ng: -2.5\n")
    data, _ = read_yaml(path)
    assert data == {"a": "yes", "b": "on", "c": True, "d": 1000.0, "e": 25,
                    "f": float("inf"), "g": -2.5}
    assert isinstance(data["d"], float) and isinstance(data["e"], int)


def test_every_entry_has_its_line(tmp_path: Path) -> None:
    path = tmp_path / "lines.yaml"
    path.write_text("top:\n  inner: 1\nitems:\n  - 1\n  - {k: 2}\n")
    _, marks = read_yaml(path)
    assert marks[("top",)] == 1 and marks[("top", "inner")] == 2
    assert marks[("items", 0)] == 4 and marks[("items", 1, "k")] == 5


@pytest.mark.parametrize("text,message,line", [
    ("", "the file is empty", 1),
    ("- a\n- b\n", "the top level must be a mapping of fields, not a list", 1),
    ("a: 1\nb: [1, 2\nc: 3\n", "not valid YAML", 3),
    ("a: 1\na: 2\n", "a: given twice (first on line 1)", 2),
])
def test_a_file_that_is_not_a_configuration_names_why_and_where(
        tmp_path: Path, text: str, message: str, line: int) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigFileError) as err:
        read_yaml(path)
    assert message in str(err.value) and err.value.line == line, str(err.value)


def test_a_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigFileError, match="file not found") as err:
        read_yaml(tmp_path / "absent.yaml")
    assert err.value.line is None


@pytest.mark.parametrize(("written", "named"), [
    ("max-force-N", '"max-force-N"'), ("max force", '"max force"'),
    ("'max:force'", '"max:force"'), ("'a.b'", '"a.b"'), ("Max_Force", "Max_Force")])
def test_an_unknown_key_is_named_as_written_whatever_its_characters(
        written: str, named: str, tmp_path: Path) -> None:
    """Failed first: a key holding '-', a space or ':' was dropped from the name, so a
    `max-force-N` typo read "safety: unknown field" (a dotted key could not be told from
    two keys)."""
    text = GOOD.replace("  max_force_N: 25.0", f"  max_force_N: 25.0\n  {written}: 1.0")
    line = text.splitlines().index(f"  {written}: 1.0") + 1
    result = runner.invoke(app, ["validate", str(write_run(tmp_path, text))])
    assert result.exit_code == 2, result.output
    assert f"run.yaml:{line}: safety.{named}: unknown field" in result.output, result.output

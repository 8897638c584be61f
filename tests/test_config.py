"""Run configurations (qprender.app.config and the component schemas): every shipped one
runs, and a bad one is refused before any work, naming file, line and field: bad values,
limits checked against the device, solvers and settings that cannot serve the loop,
hand-specific rows, scheduling fields."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

import qprender as qr
from qprender.app.cli import app
from qprender.app.config import load_config
from qprender.yamlio import ConfigFileError

from .helpers import DEVICE_NAMES, GOOD, ROOT, RUN_CONFIGS, line_of, write_run

runner = CliRunner()


@pytest.mark.parametrize("device", DEVICE_NAMES)
def test_every_strategy_and_scenario_has_a_shipped_config(device: str) -> None:
    names = {p.stem for p in (ROOT / "devices" / device / "configs").glob("*.yaml")
             if "study" not in p.stem}
    for scenario in ("free", "grasp", "tracking"):
        for strategy in ("force-space", "operational-space", "actuator-space", "naive"):
            assert f"{scenario}-{strategy}" in names
    assert "grasp-force-space-can" in names  # and one over CAN


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Runs write their default logs into the current folder: keep them out of the repo."""
    monkeypatch.chdir(tmp_path)


BAD = [
    # (name, old, new, field, needle, words)
    ("unknown key", "  seed: 0", "  seed: 0\n  colour: red", "device.colour", "colour",
     "unknown field"),
    ("wrong type", "  stiffness: 0.5", "  stiffness: soft", "strategy.stiffness", "stiffness:",
     "(got 'soft')"),
    ("negative stiffness", "  stiffness: 0.5", "  stiffness: -1", "strategy.stiffness",
     "stiffness:", "must be > 0 (got -1)"),
    ("unknown solver", "  name: daqp", "  name: gurobi9", "solver.name", "gurobi9",
     "available here"),
    ("unknown strategy", "  name: force_space", "  name: space_force", "strategy.name",
     "space_force", "must be one of"),
    ("missing device file", "  description: ../device.yaml", "  description: nowhere.yaml",
     "", None, "nowhere.yaml: file not found"),
    ("joint limits on force space", "constraints:\n",
     "constraints:\n  - name: proxy_joint_limits\n    lower_deg: [0, 0]\n    upper_deg: [40, 40]\n",
     "constraints.0.name", "proxy_joint_limits", "needs strategy operational_space"),
    ("yaml syntax", "  seed: 0", "  seed: [0", "", None, "not valid YAML"),
    ("1e-6 as a string", "  engage_time: 0.2", "  engage_time: '1e-6'", "safety.engage_time",
     "engage_time", "valid number"),
    ("yes as a boolean", "  rate_hz: 1000", "  rate_hz: 1000\n  realtime: yes",
     "control.realtime", "realtime", "valid boolean"),
    ("missing safety", "safety:\n  max_force_N: 25.0\n", "safe:\n  max_force_N: 25.0\n",
     "safety", None, "required"),
    ("unknown scenario", "  name: virtual_grasp", "  name: virtual_hug", "scenario.name",
     "virtual_hug", "must be one of"),
    ("zero rate", "  rate_hz: 1000", "  rate_hz: 0", "control.rate_hz", "rate_hz",
     "must be ≥ 1"),
    ("bad actuator", "  actuator: force_source", "  actuator: hydraulic", "device.actuator",
     "hydraulic", "force_source"),
    ("saturation below zero", "    limit: 25.0", "    limit: -2", "constraints.0.limit",
     "limit:", "must be > 0"),
]


@pytest.mark.parametrize(("name", "old", "new", "field", "needle", "words"), BAD,
                         ids=[b[0] for b in BAD])
def test_bad_configs_exit_2_naming_file_line_and_field(tmp_path: Path, name: str, old: str,
                                                       new: str, field: str,
                                                       needle: str | None, words: str) -> None:
    assert old in GOOD, name
    text = GOOD.replace(old, new, 1)
    path = write_run(tmp_path, text)
    for command in ("run", "validate"):
        result = runner.invoke(app, [command, str(path)])
        assert result.exit_code == 2, result.output
        out = result.output
        assert "Traceback" not in out
        assert words in out, out
        if field:
            line = line_of(text, needle) if needle else None
            pattern = rf"{re.escape(str(path))}:{line if line else r'[0-9]+'}: {re.escape(field)}:"
            assert re.search(pattern, out.replace("\n", "")), out


def test_empty_and_missing_files_exit_2(tmp_path: Path) -> None:
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    for path, words in ((empty, "the file is empty"), (tmp_path / "none.yaml", "not found")):
        result = runner.invoke(app, ["validate", str(path)])
        assert result.exit_code == 2 and words in result.output


def test_public_load_config() -> None:
    assert qr.__version__
    run = load_config(RUN_CONFIGS[0])
    assert run.dt == pytest.approx(1e-3)


def test_can_configs_need_explicit_bus_settings(tmp_path: Path) -> None:
    text = (ROOT / "devices" / "index_finger" / "configs" / "grasp-force-space-can.yaml"
            ).read_text()
    path = write_run(tmp_path, text.replace("  bitrate: 1000000\n", ""))
    (tmp_path / "can.dbc").write_text((ROOT / "devices" / "index_finger" / "can.dbc")
                                      .read_text())
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2 and "device.bitrate: required field is missing" in result.output
    # the virtual bus is in-process only: without the emulator nothing answers on it
    path = write_run(tmp_path, re.sub(r"  emulator:\n(    .*\n)+", "", text))
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2 and "device.emulator" in result.output


CAN = (ROOT / "devices" / "index_finger" / "configs" / "grasp-force-space-can.yaml"
       ).read_text()


@pytest.mark.parametrize("text,field", [
    (GOOD.replace("max_force_N: 25.0", "max_force_N: 1000.0"), "safety.max_force_N"),
    (GOOD.replace("limit: 25.0", "limit: 300.0"), "constraints.0.limit"),
    (GOOD.replace("max_force_N: 25.0", "max_force_N: .inf"), "safety.max_force_N"),
    (GOOD.replace("engage_time: 0.2", "engage_time: .inf"), "safety.engage_time"),
    (GOOD.replace("max_force_N: 25.0", "max_force_N: 25.0\n  stale_after: .nan"),
     "safety.stale_after"),
    (GOOD.replace("max_force_N: 25.0", "max_force_N: 25.0\n  hold_periods: 1000000"),
     "safety.hold_periods"),
    (GOOD.replace("max_force_N: 25.0", "max_force_N: 25.0\n  max_deadline_misses: 1000000"),
     "safety.max_deadline_misses"),
    (CAN.replace("heartbeat_timeout: 0.05", "heartbeat_timeout: 1.0e9"),
     "device.emulator.heartbeat_timeout"),
    (CAN.replace("heartbeat_timeout: 0.05", "heartbeat_timeout: .inf"),
     "device.emulator.heartbeat_timeout"),
    (CAN.replace("timeout: 0.0025", "timeout: 100.0"), "device.timeout"),
    (CAN.replace("  timeout: 0.0025", "  timeout: 0.0025\n  heartbeat_period: 0.03"),
     "device.heartbeat_period"),
    (CAN.replace("  timeout: 0.0025", "  timeout: 0.0025\n  heartbeat_period: 0.025")
     .replace("heartbeat_timeout: 0.05", "heartbeat_timeout: 0.04"),
     "device.heartbeat_period"),
    # failed first (issue 29): 1e12 N/s was accepted; a period may move the set-point by at
    # most the rated force (30 N): 30 000 N/s at 1 kHz
    (GOOD.replace("max_slew_N_per_s: 5000.0", "max_slew_N_per_s: 1.0e12"),
     "safety.max_slew_N_per_s"),
    (GOOD.replace("max_slew_N_per_s: 5000.0", "max_slew_N_per_s: 30001"),
     "safety.max_slew_N_per_s"),
], ids=["force-above-rating", "saturation-above-rating", "inf-force", "inf-engage",
        "nan-stale", "hold-1e6", "misses-1e6", "heartbeat-1e9", "heartbeat-inf",
        "can-timeout-100", "heartbeat-period-long", "heartbeat-vs-timeout", "slew-1e12",
        "slew-above-rated-per-period"])
def test_limits_are_checked_against_the_device_and_bounded(tmp_path: Path, text: str,
                                                           field: str) -> None:
    """Each bad limit is refused by `validate` and by `run` (exit 2, the field named) before
    any device is opened."""
    assert text not in (GOOD, CAN)
    path = write_run(tmp_path, text)
    (tmp_path / "can.dbc").write_text((ROOT / "devices" / "index_finger" / "can.dbc")
                                      .read_text())
    for command in (["validate", str(path)], ["run", str(path), "--no-log"]):
        result = runner.invoke(app, command)
        assert result.exit_code == 2, result.output
        assert field in result.output, result.output
        assert "Traceback" not in result.output


def test_a_real_device_needs_saturation(tmp_path: Path) -> None:
    text = re.sub(r"  emulator:\n(    .*\n)+", "", CAN).replace("interface: virtual",
                                                              "interface: socketcan")
    text = re.sub(r"constraints:\n(  - .*\n(    .*\n)*)", "constraints: []\n", text)
    path = write_run(tmp_path, text)
    (tmp_path / "can.dbc").write_text((ROOT / "devices" / "index_finger" / "can.dbc")
                                      .read_text())
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2 and "actuator_saturation" in result.output, result.output


def test_an_unbounded_solver_is_refused_for_the_loop(tmp_path: Path) -> None:
    pytest.importorskip("quadprog", reason="quadprog is in the optional extra [solvers]")
    path = write_run(tmp_path, GOOD.replace("name: daqp", "name: quadprog"))
    assert "quadprog" in path.read_text()
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2, result.output
    assert "quadprog has no iteration or time limit" in result.output


def _hand_config(tmp_path: Path, name: str, constraint: str) -> Path:
    """A shipped hand config on closed-form, with one more constraint, beside a copy of the
    hand's description."""
    hand = (ROOT / "devices" / "hand" / "configs" / name).read_text()
    text = hand.replace("name: daqp", "name: closed-form").replace(
        "constraints:\n", f"constraints:\n{constraint}", 1)
    assert "closed-form" in text and constraint in text
    path = tmp_path / "configs" / "run.yaml"
    path.parent.mkdir()
    path.write_text(text)
    (tmp_path / "device.yaml").write_text((ROOT / "devices" / "hand" / "device.yaml")
                                          .read_text())
    return path


def test_closed_form_on_coupled_rows_of_a_hand_is_refused_at_load(tmp_path: Path) -> None:
    limits = ("  - name: proxy_joint_limits\n    lower_deg: [0.0, 0.0]\n"
              "    upper_deg: [45.0, 60.0]\n")
    path = _hand_config(tmp_path, "grasp-operational-space.yaml", limits)
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2 and "solver.name" in result.output, result.output
    assert "closed-form cannot solve rows that couple" in result.output


def test_closed_form_takes_the_energy_rows_of_a_hand(tmp_path: Path) -> None:
    """The tank's rows are a box on each finger's actuator: the exact clip solves them."""
    path = _hand_config(tmp_path, "grasp-force-space.yaml",
                        "  - name: energy_tank\n    capacity: 1.0\n")
    result = runner.invoke(app, ["run", str(path), "--no-log", "--duration", "0.3"])
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("line,field", [
    ("  cpu: -1", "control.cpu"), ("  realtime_priority: 0", "control.realtime_priority"),
    ("  realtime_priority: 100", "control.realtime_priority"),
])
def test_scheduling_fields_are_bounded(tmp_path: Path, line: str, field: str) -> None:
    path = write_run(tmp_path, GOOD.replace("  rate_hz: 1000", f"  rate_hz: 1000\n{line}"))
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2 and field in result.output, result.output


def test_real_time_priority_is_refused_on_the_simulated_clock(tmp_path: Path) -> None:
    path = write_run(tmp_path, GOOD.replace("  rate_hz: 1000",
                                        "  rate_hz: 1000\n  realtime_priority: 10"))
    result = runner.invoke(app, ["run", str(path), "--no-log", "--duration", "0.05"])
    assert result.exit_code == 2, result.output
    assert "control.realtime_priority" in result.output and "Traceback" not in result.output


@pytest.mark.parametrize("solver,settings", [("osqp", "{bogus: 3}"), ("daqp", "{bogus: 3}"),
                                             ("clarabel", "{bogus: 3}"),
                                             ("closed-form", "{bogus: 3}")])
def test_solver_settings_the_solver_rejects_are_refused(tmp_path: Path, solver: str,
                                                         settings: str) -> None:
    text = GOOD.replace("  name: daqp", f"  name: {solver}\n  settings: {settings}")
    path = write_run(tmp_path, text)
    for command in (["validate", str(path)], ["run", str(path), "--no-log"]):
        result = runner.invoke(app, command)
        assert result.exit_code == 2, result.output
        assert "solver.settings" in result.output and "bogus" in result.output
    # settings the solver takes still pass
    good = GOOD.replace("  name: daqp", "  name: osqp\n  settings: {eps_abs: 1.0e-9}")
    assert runner.invoke(app, ["validate", str(write_run(tmp_path, good))]).exit_code == 0


def test_the_api_refuses_settings_the_solver_rejects() -> None:
    with pytest.raises(qr.ConfigurationError, match=r"solver\.settings: osqp rejects"):
        qr.Renderer(qr.ForceSpace(0.5), [], solver="osqp", bogus=1)


def test_validate_tells_a_run_from_a_study_by_content_not_by_name(tmp_path: Path) -> None:
    study = (ROOT / "devices" / "index_finger" / "configs" / "study-quick.yaml").read_text()
    (tmp_path / "device.yaml").write_text(
        (ROOT / "devices" / "index_finger" / "device.yaml").read_text())
    quick = tmp_path / "quick.yaml"  # a study without "study" in its name
    quick.write_text(study.replace("../device.yaml", "device.yaml"))
    result = runner.invoke(app, ["validate", str(quick)])
    assert result.exit_code == 0 and "study on" in result.output, result.output
    grasp = write_run(tmp_path, GOOD).rename(tmp_path / "my-study-grasp.yaml")  # a run
    result = runner.invoke(app, ["validate", str(grasp)])
    assert result.exit_code == 0 and "force_space on" in result.output, result.output
    result = runner.invoke(app, ["study", str(grasp), "--out", str(tmp_path / "s")])
    assert result.exit_code == 2 and "this is a run configuration" in result.output
    result = runner.invoke(app, ["run", str(quick), "--no-log"])
    assert result.exit_code == 2 and "this is a study configuration" in result.output


def test_every_validation_error_is_shown_with_its_line(tmp_path: Path) -> None:
    text = GOOD.replace("  stiffness: 0.5", "  stiffnes: 0.5")
    path = write_run(tmp_path, text)
    line = next(i for i, row in enumerate(text.splitlines(), 1) if "stiffnes:" in row)
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert "strategy.stiffness: required field is missing" in result.output
    assert f"run.yaml:{line}: strategy.stiffnes: unknown field" in result.output


def test_scenario_poses_outside_the_joint_range_are_refused(tmp_path: Path) -> None:
    path = write_run(tmp_path,
                     GOOD.replace("limits_deg: [30.0, 30.0]", "limits_deg: [300.0, 30.0]"))
    result = runner.invoke(app, ["validate", str(path)])
    text = " ".join(result.output.split())
    assert result.exit_code == 2 and "scenario.limits_deg: 300° on joint 0 is outside" in text
    tracking = (ROOT / "devices" / "index_finger" / "configs" / "tracking-force-space.yaml"
                ).read_text().replace("amplitude_deg: [10.0, 4.0]", "amplitude_deg: [40.0, 4.0]")
    assert "amplitude_deg: [40.0, 4.0]" in tracking
    result = runner.invoke(app, ["validate", str(write_run(tmp_path, tracking))])
    text = " ".join(result.output.split())
    assert result.exit_code == 2 and "(center ± amplitude) on joint 0" in text, text


def test_a_matrix_field_takes_one_fingers_block_on_a_hand(tmp_path: Path) -> None:
    """A 2×2 K_st on the five-finger hand is repeated along its diagonal; a shape that is
    neither n×n nor a divisor block is refused, naming the field."""
    import numpy as np

    source = ROOT / "devices" / "hand" / "configs" / "grasp-operational-space.yaml"
    run = load_config(source)
    K = run.strategy.user_stiffness(10)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(K, np.eye(10) * 0.04)
    bad = tmp_path / "bad.yaml"
    bad.write_text(source.read_text().replace(
        "matrix: [[0.04, 0], [0, 0.04]]", "matrix: [[0.04, 0, 0], [0, 0.04, 0], [0, 0, 0.04]]"
    ).replace("../device.yaml", str(ROOT / "devices" / "hand" / "device.yaml")))
    with pytest.raises(ConfigFileError, match=r"strategy\.user_stiffness\.matrix: must be a "
                                              r"10×10 matrix \(or one finger's block"):
        load_config(bad)


def test_build_strategy_words_its_errors_as_a_config_file_does() -> None:
    """A strategy section built in code (qprender.app.config.build_strategy) is validated
    by the registered schema, and a bad field is named as ``qprender validate`` names it."""
    import numpy as np

    from qprender.app.config import build_strategy
    from qprender.errors import ConfigurationError

    os_ = build_strategy({"name": "operational_space", "stiffness": 0.5}, 2, 1,
                         user_stiffness=np.eye(2) * 0.04)
    np.testing.assert_array_equal(os_.user_stiffness(2), np.eye(2) * 0.04)
    for section, words in (
            ({"name": "force_space", "stiffness": -1.0},
             "strategy.stiffness: must be > 0 (got -1.0)"),
            ({"name": "force_space", "stiffness": 0.5, "bogus": 1},
             "strategy.bogus: unknown field"),
            ({"name": "operational_space", "stiffness": 0.5},
             "strategy.user_stiffness: required field is missing"),
            ({"name": "warp", "stiffness": 0.5}, "strategy.name: unknown strategy 'warp'")):
        with pytest.raises(ConfigurationError) as err:
            build_strategy(section, 2, 1)
        assert str(err.value).startswith(words), str(err.value)
    with pytest.raises(ConfigurationError, match="needs a device description"):
        build_strategy({"name": "actuator_space", "stiffness": 0.5,
                        "actuator_stiffness": "workspace_average"}, 2, 1)


def test_a_field_with_a_union_type_gets_one_line(tmp_path: Path) -> None:
    """``stiffness`` is one value or a list: a bad value is one line naming what was
    expected, not one line per branch of the union ("input should be a valid list")."""
    path = write_run(tmp_path, GOOD.replace("  stiffness: 0.5", "  stiffness: -0.5"))
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "strategy.stiffness: must be > 0 (got -0.5)" in lines[0], lines


# --- docs/configuration.md's defaults are the schemas' ------------------------------------
def _doc_sections() -> dict[str, str]:
    text = (ROOT / "docs" / "configuration.md").read_text(encoding="utf-8")
    parts = re.split(r"^## `(\w+)`\n", text, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2], strict=True))


def _tables(section: str) -> list[list[list[str]]]:
    """Each markdown table of a section: its rows (header first), each a list of cells."""
    tables, rows = [], []
    for line in [*section.splitlines(), ""]:
        if line.startswith("|"):
            if not set(line) <= set("|- "):
                cells = re.split(r"(?<!\\)\|", line.strip().strip("|"))  # not at a \|
                rows.append([c.strip() for c in cells])
        elif rows:
            tables.append(rows)
            rows = []
    return tables


#: a number, alone or before a comma, colon or semicolon ("0.5, before and after")
_NUMBER = re.compile(r"^(-?\d+(?:\.\d+)?(?:e-?\d+)?)(?:$|[,:;])")
_UNSET = object()


def _documented(cell: str) -> Any:
    """A documented default as a value: required, a number, a list, a literal in
    backticks, none; ``_UNSET`` when the text describes a computed default."""
    cell = cell.replace("*", "").strip()
    if cell.startswith("required"):
        return "required"
    if cell.startswith("none"):
        return None
    if cell.startswith("["):
        return [float(v) for v in cell[1:cell.index("]")].split(",")]
    literal = re.fullmatch(r"`([^`]*)`", cell)
    if literal:
        return {"false": False, "true": True, "{}": {}}.get(literal[1], literal[1])
    number = _NUMBER.match(cell)
    return float(number[1]) if number else _UNSET


def _default(model: type[Any], dotted: str) -> Any:
    name, _, rest = dotted.partition(".")
    info = model.model_fields[name]
    if rest:
        return getattr(info.default, rest)
    if info.is_required():
        return "required"
    return info.get_default(call_default_factory=True)


def _same(documented: Any, actual: Any) -> bool:
    if documented == "required" or actual == "required":
        return documented == actual
    if isinstance(documented, float):
        return isinstance(actual, (int, float)) and not isinstance(actual, bool) \
            and math.isclose(documented, actual, rel_tol=1e-12)
    if isinstance(documented, list):
        return np.allclose(documented, actual, rtol=1e-12)
    if documented is None:
        return actual in (None, {}, [])
    return bool(documented == actual)


def _documented_defaults() -> list[tuple[str, type[Any], str, Any]]:
    """(where, schema, field, documented default) of every default the page states: the
    tables with a default column, and the ``field (default)`` lists of the components."""
    from qprender.app.config import ControlConfig, SafetyLimitsSchema, SolverConfig
    from qprender.app.schemas import CONSTRAINTS, ESTIMATORS, SCENARIOS
    from qprender.app.schemas.devices import CanDeviceSchema, SimulatorSchema
    from qprender.app.schemas.estimators import StiffnessLimitsSchema

    sections = _doc_sections()
    found: list[tuple[str, type[Any], str, Any]] = []
    columns = {("device", 0): SimulatorSchema, ("device", 1): CanDeviceSchema,
               ("solver", 0): SolverConfig, ("control", 0): ControlConfig,
               ("safety", 0): SafetyLimitsSchema}
    for (section, index), model in columns.items():
        header, *rows = _tables(sections[section])[index]
        at = header.index("default")
        for row in rows:
            for name in re.findall(r"`([\w.]+)`", row[0]):
                found.append((f"{section} table {index}", model, name, _documented(row[at])))
    registries = {"constraints": CONSTRAINTS, "scenario": SCENARIOS, "strategy": ESTIMATORS}
    for section, registry in registries.items():
        for table in _tables(sections[section]):
            for row in table[1:]:
                component = re.fullmatch(r"`(\w+)`", row[0])
                if component is None or component[1] not in registry:
                    continue
                model = registry.load(component[1])
                for name, seg in re.findall(r"`(\w+)`([^`]*)", row[1]):
                    value = next((v for g in re.findall(r"\(([^()]*)\)", seg)
                                  if (v := _documented(g)) is not _UNSET), _UNSET)
                    if value is not _UNSET and name in model.model_fields:
                        found.append((f"{section}: {component[1]}", model, name, value))
    limits = sections["strategy"].split("`limits` are the regularisation rows", 1)[1]
    for name, seg in re.findall(r"`(\w+)` \(([^)]*)\)", limits.split("\n\n", 1)[0]):
        found.append(("strategy: limits", StiffnessLimitsSchema, name, _documented(seg)))
    return found


def test_the_documented_defaults_are_the_schemas() -> None:
    """Every default docs/configuration.md states is the schema's own (which takes it from
    the class it builds where there is one: default_of)."""
    found = _documented_defaults()
    assert len(found) >= 60, len(found)  # the page's tables were read
    wrong = [f"{where}: {name} documented {doc!r}, schema {_default(model, name)!r}"
             for where, model, name, doc in found
             if doc is not _UNSET and not _same(doc, _default(model, name))]
    assert wrong == []


def test_a_changed_default_is_found() -> None:
    from qprender.app.config import SafetyLimitsSchema

    assert not _same(6.0, _default(SafetyLimitsSchema, "hold_periods"))
    assert _same(5.0, _default(SafetyLimitsSchema, "hold_periods"))
    assert not _same("required", _default(SafetyLimitsSchema, "engage_time"))


@pytest.mark.parametrize("edit,words", [
    (lambda t: t.replace("BO_ 2016 HOST_IDENTITY", "BO_ 2017 HOST_IDENTITY"),
     "HOST_IDENTITY must be id 0x7e0"),
    (lambda t: t.replace("BO_ 144 FAULT: 2 FINGER", "BO_ 144 FAULTS: 2 FINGER"),
     "message FAULT is missing"),
    (lambda t: "not a database\n", "not a readable message database"),
])
def test_a_message_database_the_protocol_cannot_use_is_refused_at_load(
        tmp_path: Path, edit: Any, words: str) -> None:
    """`validate` reads the DBC: a database the host could not speak is a config error
    naming device.dbc (failed first: validate said ok, run ended in a traceback)."""
    path = write_run(tmp_path, CAN)
    (tmp_path / "can.dbc").write_text(edit((ROOT / "devices" / "index_finger" / "can.dbc")
                                           .read_text()))
    result = runner.invoke(app, ["validate", str(path)])
    text = " ".join(result.output.split())
    assert result.exit_code == 2 and "device.dbc" in text and words in text, result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize(("args", "message"), [
    (["--duration", "inf"], "--duration: must be > 0 s and ≤ 1e+06 s (got inf)"),
    (["--duration", "1e308"], "--duration: must be > 0 s and ≤ 1e+06 s (got 1e+308)"),
    (["--duration", "nan"], "--duration: must be > 0 s and ≤ 1e+06 s (got nan)"),
    (["--duration", "1e-320"], "--duration: 1e-320 s is shorter than one period (0.001 s)"),
])
def test_extreme_durations_are_one_line(args: list[str], message: str) -> None:
    """Failed first: inf and 1e308 ended in an OverflowError traceback, 1e-320 ran 0 steps
    and exited 0."""
    result = CliRunner().invoke(app, ["run", *args, "--no-log"])
    assert result.exit_code == 2, result.output
    assert result.output == f"error: {message}\n"


def _numbers(data: Any, where: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """The paths of every number in a YAML mapping (lists included)."""
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in _numbers(v, (*where, k))]
    if isinstance(data, list):
        return [p for i, v in enumerate(data) for p in _numbers(v, (*where, i))]
    return [where] if isinstance(data, int | float) and not isinstance(data, bool) else []


def _with(data: Any, path: tuple[Any, ...], value: float) -> Any:
    import copy

    out = copy.deepcopy(data)
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


@pytest.mark.parametrize("config", ["grasp-force-space", "grasp-operational-space",
                                    "tracking-actuator-space", "grasp-force-space-geared",
                                    "free-naive"])
def test_no_number_ends_in_a_traceback_or_a_nan_summary(config: str, tmp_path: Path) -> None:
    """Every number of a shipped run configuration set to ±1e308, 1e-320 and 0: `validate`
    refuses it in one line naming the field (exit 2), or it is within its bounds and `run`
    ends cleanly (exit 0 with a finite summary, or 1 with the safe state's one line).
    Failed first: `stiffness: 1e308` validated, then ran with numpy warnings, a NaN summary
    and 359 solver fallbacks, exit 0; `control.duration: 1e308` ended in a traceback."""
    import yaml

    source = ROOT / "devices" / "index_finger" / "configs" / f"{config}.yaml"
    data = yaml.safe_load(source.read_text())
    data["device"]["description"] = str(source.parent.parent / "device.yaml")
    runner = CliRunner()
    for path in _numbers(data):
        if path[-1] in ("seed", "rate_hz") or (path[0] == "device" and path[-1] == "seed"):
            continue
        for value in (1e308, -1e308, 1e-320, 0.0):
            bad = tmp_path / "bad.yaml"
            bad.write_text(yaml.safe_dump(_with(data, path, value)))
            result = runner.invoke(app, ["validate", str(bad)])
            where = ".".join(str(p) for p in path)
            assert result.exception is None or isinstance(result.exception, SystemExit), \
                (where, value, result.output)
            if result.exit_code == 2:
                assert result.output.startswith("error: ") and "Traceback" not in result.output
                continue
            assert result.exit_code == 0, (where, value, result.output)
            ran = runner.invoke(app, ["run", str(bad), "--duration", "0.5", "--no-log"],
                                terminal_width=200)
            assert ran.exception is None or isinstance(ran.exception, SystemExit), \
                (where, value, ran.output)
            assert ran.exit_code in (0, 1), (where, value, ran.output)
            assert "nan" not in ran.output.lower(), (where, value, ran.output)


@pytest.mark.parametrize(("old", "new", "field"), [
    ("  stiffness: 0.5", "  stiffness: 1.0e308", "strategy.stiffness: must be ≤ 1000"),
    ("  rate_hz: 1000", "  rate_hz: 1.0e-320", "control.rate_hz: must be ≥ 1"),
    ("  rate_hz: 1000", "  rate_hz: 1000\n  duration: 1.0e308",
     "control.duration: must be ≤ 1e+06"),
    ("  rate_hz: 1000", "  rate_hz: 1000\n  duration: 1.0e-5",
     "control.duration: 1e-05 s is shorter than one period (0.001 s at 1000 Hz)"),
])
def test_what_run_cannot_run_does_not_validate(old: str, new: str, field: str,
                                               tmp_path: Path) -> None:
    """Failed first: `stiffness: 1e308` validated, then a 3 s run printed a NaN summary
    with 1859 solver fallbacks and exited 0; `rate_hz: 1e-320` validated, then `run`
    failed; `control.duration: 1e308` was an OverflowError traceback even in validate."""
    assert old in GOOD
    result = CliRunner().invoke(app, ["validate", str(write_run(tmp_path,
                                                                GOOD.replace(old, new)))])
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert result.exit_code == 2 and field in result.output, result.output

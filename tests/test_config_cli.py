"""Run configurations and the qprender command line."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import tomllib
from typer.testing import CliRunner

import qprender as qr
from qprender.app.cli import app
from qprender.app.config import load_config
from qprender.app.log import read_log
from qprender.resources import default_config
from qprender.yamlio import ConfigFileError

from .helpers import ROOT

DEVICES = ("index_finger", "hand")
# study configs: tests/test_study.py; the two-process bench: tests/test_hil_bench.py
CONFIGS = sorted(p for d in DEVICES for p in (ROOT / "devices" / d / "configs").glob("*.yaml")
                 if "study" not in p.stem and "bench" not in p.stem)
GOOD = (ROOT / "devices" / "index_finger" / "configs" / "grasp-force-space.yaml").read_text()
runner = CliRunner()


@pytest.mark.parametrize("device", DEVICES)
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


@pytest.mark.parametrize("config", CONFIGS, ids=lambda p: f"{p.parent.parent.name}/{p.stem}")
def test_every_shipped_config_runs_and_logs_every_step(config: Path, tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    result = runner.invoke(app, ["run", str(config), "--duration", "0.25", "--log", str(log)])
    assert result.exit_code == 0, result.output
    assert "run summary" in result.output and str(log) in result.output.replace("\n", "")
    data = read_log(log)
    assert data.steps == 250  # duration × rate
    assert data.version == qr.__version__
    if "can" in config.stem:  # the handshake and the final frame are in the log
        what = [e["what"] for e in data.device]
        assert what[0].startswith("armed") and what[-1].startswith("final disable frame sent")
    assert data.config["sha256"] and "strategy" in data.config["resolved_json"]


def test_run_without_argument_runs_the_embedded_default(tmp_path: Path) -> None:
    assert default_config().is_file()
    result = runner.invoke(app, ["run", "--duration", "0.2"])
    assert result.exit_code == 0, result.output
    assert "force_space" in result.output and "virtual_grasp" in result.output
    assert len(list((tmp_path / "qprender-logs").glob("*.mcap"))) == 1


def test_plot_and_export(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    assert runner.invoke(app, ["run", "--duration", "0.3", "--log", str(log)]).exit_code == 0
    result = runner.invoke(app, ["plot", str(log), "--out", str(tmp_path / "fig")])
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (tmp_path / "fig").glob("*.png"))
    assert names == ["actuator.png", "angles.png", "energy.png", "step_times.png",
                     "torques.png"]
    assert all((tmp_path / "fig" / n).stat().st_size > 5000 for n in names)
    csv_path = tmp_path / "run.csv"
    result = runner.invoke(app, ["export", str(log), "--csv", str(csv_path)])
    assert result.exit_code == 0, result.output
    lines = csv_path.read_text().splitlines()
    assert len(lines) == 301 and lines[0].startswith("t,x[0],x[1]")
    pq_path = tmp_path / "run.parquet"
    result = runner.invoke(app, ["export", str(log), "--parquet", str(pq_path)])
    assert result.exit_code == 0, result.output
    import pyarrow.parquet as pq

    table = pq.read_table(pq_path)
    assert table.num_rows == 300 and "gamma_r[1]" in table.column_names
    assert runner.invoke(app, ["export", str(log)]).exit_code == 2
    assert runner.invoke(app, ["plot", str(tmp_path / "none.mcap")]).exit_code == 2


def test_validate_and_info() -> None:
    assert runner.invoke(app, ["validate", str(CONFIGS[0])]).exit_code == 0
    result = runner.invoke(app, ["info"])
    assert result.exit_code == 0 and "daqp" in result.output and "sim" in result.output


def write(tmp_path: Path, text: str) -> Path:
    (tmp_path / "device.yaml").write_text(
        (ROOT / "devices" / "index_finger" / "device.yaml").read_text())
    p = tmp_path / "run.yaml"
    p.write_text(text.replace("../device.yaml", "device.yaml"), encoding="utf-8")
    return p


def line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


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
     "must be > 0"),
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
    path = write(tmp_path, text)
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


def test_bad_duration_option_exits_2() -> None:
    result = runner.invoke(app, ["run", "--duration", "-1"])
    assert result.exit_code == 2 and "--duration" in result.output


def test_a_latched_safe_state_exits_1(monkeypatch: pytest.MonkeyPatch) -> None:
    """The simulated sensors start returning NaN after 20 steps: the filter holds for
    hold_periods, latches the safe state, and the run exits 1 naming the fault."""
    import numpy as np

    from qprender.app.schemas.devices import SimulationSchema
    from qprender.device import Measurement

    build = SimulationSchema.simulator

    def broken(self: SimulationSchema, run: object, seed: int | None = None,
               relaxed_user: bool = False) -> object:
        sim = build(self, run, seed, relaxed_user)  # type: ignore[arg-type]
        read = sim._read

        def bad_read() -> Measurement:
            m = read()
            if sim.t > 0.02:
                return Measurement(m.t, m.q_a * np.nan, m.q_p, m.tau_a, m.pad_forces)
            return m

        sim._read = bad_read  # type: ignore[method-assign]
        return sim

    monkeypatch.setattr(SimulationSchema, "simulator", broken)
    result = runner.invoke(app, ["run", "--duration", "0.1"])
    assert result.exit_code == 1, result.output
    assert "safe state" in result.output and "non_finite_measurement" in result.output


def test_the_package_list_holds_every_package() -> None:
    declared = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                   ["packages"])
    found = {".".join(p.relative_to(ROOT).parts[:-1])
             for p in (ROOT / "qprender").rglob("__init__.py")}
    assert found <= declared
    assert "qprender.devices" in declared


def test_public_load_config() -> None:
    assert qr.__version__
    run = load_config(CONFIGS[0])
    assert run.dt == pytest.approx(1e-3)


def test_sigterm_sends_zero_force_before_the_bus_closes(monkeypatch: pytest.MonkeyPatch) -> None:
    """A SIGTERM in the middle of a CAN run: the device sends its final disable frame, the
    run exits 1 and says so."""
    import os
    import signal

    import can

    from qprender.app.cli import run as cli
    from qprender.can import Protocol
    from qprender.can.device import open_bus

    protocol = Protocol(ROOT / "devices" / "index_finger" / "can.dbc")
    sniffer = open_bus("virtual", "qprender-demo", 1_000_000)
    real = cli.run_simulated

    def interrupted(controller, steps, progress=None, stop=None):  # type: ignore[no-untyped-def]
        def tick(i: int) -> None:
            if progress is not None:
                progress(i)
            if i == 20:
                os.kill(os.getpid(), signal.SIGTERM)

        return real(controller, steps, tick, stop)

    monkeypatch.setattr(cli, "run_simulated", interrupted)
    config = ROOT / "devices" / "index_finger" / "configs" / "grasp-force-space-can.yaml"
    from qprender.control.signals import STOP_SIGNALS

    # after a stop signal, `run` leaves the stop signals ignored (its process is ending);
    # in-process here, so they are given back to pytest afterwards
    saved = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    try:
        result = runner.invoke(app, ["run", str(config), "--no-log"])
        assert result.exit_code == 1, result.output
        assert "interrupted by SIGTERM: the device was sent zero force" in result.output
        frames: list[can.Message] = []
        while (msg := sniffer.recv(timeout=0.0)) is not None:
            frames.append(msg)
        commands = [protocol.decode(f.arbitration_id, bytes(f.data)) for f in frames
                    if f.arbitration_id == 0x100]
        assert len(commands) > 20
        assert commands[-1].values["enable"] == 0 and commands[-1].values["mode"] == 0
        assert all(signal.getsignal(sig) is signal.SIG_IGN for sig in STOP_SIGNALS)
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        sniffer.shutdown()


def test_can_configs_need_explicit_bus_settings(tmp_path: Path) -> None:
    text = (ROOT / "devices" / "index_finger" / "configs" / "grasp-force-space-can.yaml"
            ).read_text()
    path = write(tmp_path, text.replace("  bitrate: 1000000\n", ""))
    (tmp_path / "can.dbc").write_text((ROOT / "devices" / "index_finger" / "can.dbc")
                                      .read_text())
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2 and "device.bitrate: required field is missing" in result.output
    # the virtual bus is in-process only: without the emulator nothing answers on it
    path = write(tmp_path, re.sub(r"  emulator:\n(    .*\n)+", "", text))
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2 and "device.emulator" in result.output


def test_emulate_runs_the_firmware_and_reports_a_silent_host() -> None:
    config = ROOT / "devices" / "index_finger" / "configs" / "grasp-force-space-can.yaml"
    result = runner.invoke(app, ["emulate", str(config), "--duration", "0.08"])
    assert result.exit_code == 0, result.output
    # at most 80 periods in 0.08 s at 1 kHz: a period the process was too late for is
    # skipped, as a firmware timer would (never caught up in a burst)
    periods = int(re.search(r"(\d+) periods", result.output).group(1))  # type: ignore[union-attr]
    assert 0 < periods <= 80 and "never_armed" in result.output
    result = runner.invoke(app, ["emulate", str(CONFIGS[0])])
    assert result.exit_code == 2 and "emulate needs device.kind: can" in result.output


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
    path = write(tmp_path, text)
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
    path = write(tmp_path, text)
    (tmp_path / "can.dbc").write_text((ROOT / "devices" / "index_finger" / "can.dbc")
                                      .read_text())
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2 and "actuator_saturation" in result.output, result.output


def test_an_unbounded_solver_is_refused_for_the_loop(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD.replace("name: daqp", "name: quadprog"))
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
    path = write(tmp_path, GOOD.replace("  rate_hz: 1000", f"  rate_hz: 1000\n{line}"))
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2 and field in result.output, result.output


def test_real_time_priority_is_refused_on_the_simulated_clock(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD.replace("  rate_hz: 1000",
                                        "  rate_hz: 1000\n  realtime_priority: 10"))
    result = runner.invoke(app, ["run", str(path), "--no-log", "--duration", "0.05"])
    assert result.exit_code == 2, result.output
    assert "control.realtime_priority" in result.output and "Traceback" not in result.output


def test_a_key_given_twice_is_refused_with_both_lines(tmp_path: Path) -> None:
    text = GOOD.replace("  max_force_N: 25.0", "  max_force_N: 25.0\n  max_force_N: 30.0")
    path = write(tmp_path, text)
    first = text.splitlines().index("  max_force_N: 25.0") + 1
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2, result.output
    assert f"run.yaml:{first + 1}: safety.max_force_N: given twice (first on line {first})" \
        in result.output.replace("\n", "")
    nested = GOOD.replace("    limit: 25.0", "    limit: 25.0\n    limit: 20.0")
    result = runner.invoke(app, ["validate", str(write(tmp_path, nested))])
    assert result.exit_code == 2 and "constraints.0.limit: given twice" in result.output
    # the device description is read the same way
    device = (ROOT / "devices" / "index_finger" / "device.yaml").read_text()
    twice = tmp_path / "twice.yaml"
    twice.write_text(device.replace("name: ", "name: x\nname: ", 1))
    with pytest.raises(ConfigFileError, match="name: given twice"):
        qr.load_device(twice)


@pytest.mark.parametrize("solver,settings", [("osqp", "{bogus: 3}"), ("daqp", "{bogus: 3}"),
                                             ("clarabel", "{bogus: 3}"),
                                             ("closed-form", "{bogus: 3}")])
def test_solver_settings_the_solver_rejects_are_refused(tmp_path: Path, solver: str,
                                                         settings: str) -> None:
    text = GOOD.replace("  name: daqp", f"  name: {solver}\n  settings: {settings}")
    path = write(tmp_path, text)
    for command in (["validate", str(path)], ["run", str(path), "--no-log"]):
        result = runner.invoke(app, command)
        assert result.exit_code == 2, result.output
        assert "solver.settings" in result.output and "bogus" in result.output
    # settings the solver takes still pass
    good = GOOD.replace("  name: daqp", "  name: osqp\n  settings: {eps_abs: 1.0e-9}")
    assert runner.invoke(app, ["validate", str(write(tmp_path, good))]).exit_code == 0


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
    grasp = write(tmp_path, GOOD).rename(tmp_path / "my-study-grasp.yaml")  # a run
    result = runner.invoke(app, ["validate", str(grasp)])
    assert result.exit_code == 0 and "force_space on" in result.output, result.output
    result = runner.invoke(app, ["study", str(grasp), "--out", str(tmp_path / "s")])
    assert result.exit_code == 2 and "this is a run configuration" in result.output
    result = runner.invoke(app, ["run", str(quick), "--no-log"])
    assert result.exit_code == 2 and "this is a study configuration" in result.output


def test_every_validation_error_is_shown_with_its_line(tmp_path: Path) -> None:
    text = GOOD.replace("  stiffness: 0.5", "  stiffnes: 0.5")
    path = write(tmp_path, text)
    line = next(i for i, row in enumerate(text.splitlines(), 1) if "stiffnes:" in row)
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert "strategy.stiffness: required field is missing" in result.output
    assert f"run.yaml:{line}: strategy.stiffnes: unknown field" in result.output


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


def test_cli_conventions_version_help_units_and_choices() -> None:
    from qprender import __version__

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.strip() == f"qprender {__version__}"
    bare = runner.invoke(app, [])
    assert "Usage" in bare.output and "run" in bare.output and "Missing command" not in \
        bare.output
    assert "run length [s]" in runner.invoke(app, ["run", "--help"]).output
    assert "<config>-<time>" in runner.invoke(app, ["run", "--help"]).output
    quick = str(ROOT / "devices" / "index_finger" / "configs" / "study-quick.yaml")
    bogus = runner.invoke(app, ["study", quick, "--backend", "bogus"])
    assert bogus.exit_code == 2 and "joblib" in bogus.output
    lone = runner.invoke(app, ["study", quick, "--scheduler", "tcp://127.0.0.1:1"])
    assert lone.exit_code == 2 and "--scheduler" in lone.output


def test_shipped_configs_are_listed_and_copied_to_work_anywhere(tmp_path: Path) -> None:
    listed = runner.invoke(app, ["configs"])
    assert listed.exit_code == 0
    for name in ("index_finger/grasp-force-space.yaml", "hand/grasp-force-space-can.yaml",
                 "index_finger/study-quick.yaml"):
        assert name in listed.output
    for name in ("index_finger/grasp-force-space-can", "index_finger/study-quick.yaml"):
        copied = runner.invoke(app, ["configs", "--copy", name, "--to", str(tmp_path)])
        assert copied.exit_code == 0, copied.output
    for copy in ("grasp-force-space-can.yaml", "study-quick.yaml"):
        # the copy's relative paths were made absolute: it validates where it landed
        result = runner.invoke(app, ["validate", str(tmp_path / copy)])
        assert result.exit_code == 0, result.output
    again = runner.invoke(app, ["configs", "--copy", "index_finger/study-quick.yaml", "--to",
                                str(tmp_path)])
    assert again.exit_code == 2 and "--force" in again.output
    unknown = runner.invoke(app, ["configs", "--copy", "nothing.yaml"])
    assert unknown.exit_code == 2 and "qprender configs" in unknown.output


def test_info_folds_long_paths_instead_of_cutting_them() -> None:
    result = CliRunner().invoke(app, ["info"], terminal_width=80)
    assert result.exit_code == 0 and "…" not in result.output


def test_a_safe_state_from_deadline_misses_comes_with_advice() -> None:
    """What was measured against the period, and what to try (no timing in the test: the
    statistics are given)."""
    from qprender.app.cli.run import _advice
    from qprender.control import Fault, RunStats

    stats = RunStats(steps=100, deadline_misses=17)
    for _ in range(100):
        stats.compute.add(1.5e-3)
        stats.lateness.add(4e-6)
    text = _advice(Fault.DEADLINE_MISSES, stats, 1e-3)
    assert "missed 17 deadlines of 1000 µs" in text and "Try a lower control.rate_hz" in text
    assert "step p99 15" in text  # 1.5 ms, to within one bin
    assert _advice(Fault.DEVICE_FAULT, stats, 1e-3) == ""


def test_scenario_poses_outside_the_joint_range_are_refused(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD.replace("limits_deg: [30.0, 30.0]", "limits_deg: [300.0, 30.0]"))
    result = runner.invoke(app, ["validate", str(path)])
    text = " ".join(result.output.split())
    assert result.exit_code == 2 and "scenario.limits_deg: 300° on joint 0 is outside" in text
    tracking = (ROOT / "devices" / "index_finger" / "configs" / "tracking-force-space.yaml"
                ).read_text().replace("amplitude_deg: [10.0, 4.0]", "amplitude_deg: [40.0, 4.0]")
    assert "amplitude_deg: [40.0, 4.0]" in tracking
    result = runner.invoke(app, ["validate", str(write(tmp_path, tracking))])
    text = " ".join(result.output.split())
    assert result.exit_code == 2 and "(center ± amplitude) on joint 0" in text, text


def test_bench_and_study_tables_fit_80_columns(tmp_path: Path) -> None:
    from types import SimpleNamespace

    from rich.console import Console

    from qprender.app.cli.bench import _control_table, _pacing_table, _render_tables
    from qprender.app.cli.study import _study_digest

    cell = SimpleNamespace(problem="index-finger-surrogate (n=2, m=1)",
                           strategy="operational_space", constraints="saturation",
                           solver="qpsolvers:clarabel", median_us=875.0, p99_us=1348.3,
                           build_median_us=1.0, solve_median_us=1.0, iterations=3.0,
                           max_deviation=1e-9, success_rate=1.0, ratio_to_floor=3.0,
                           ratio_to_peer=1.0)
    step = SimpleNamespace(setup="five fingers, CAN (virtual)", solver="daqp", median_us=750,
                           p99_us=1459, max_us=2118, within_1ms=0.853, within_200us=0.0,
                           wall_per_step_us=1950)
    pace = SimpleNamespace(loop="controller (one finger, simulator)", seconds=1, steps=1000,
                           deadline_misses=109, lateness_median_us=1.7,
                           lateness_p99_us=946.8, lateness_max_us=999, compute_p99_us=1773)
    metrics = [  # one row per trial, as metrics.csv
        {"experiment": "grasp", "condition": "operational_space_rls_tank", "subject": 0,
         "torque_error": 1.0, "delivered_energy": 0.016},
        {"experiment": "grasp", "condition": "operational_space_rls_tank", "subject": 1,
         "torque_error": 0.5, "delivered_energy": 0.010},
        {"experiment": "tracking", "condition": "force_space", "subject": 0,
         "torque_error": 0.861, "pose_error": 0.213}]
    console = Console(width=80, record=True)
    for table in (*_render_tables([cell], 80), _control_table([step]),
                  _pacing_table([pace], None), _study_digest(metrics)):
        console.print(table)
    text = console.export_text()
    assert "…" not in text and max(len(line) for line in text.splitlines()) <= 80
    assert "qpsolvers:clarabel" in text and "operational_space_rls_tank" in text
    assert "0.75" in text and "13" in text  # the grasp means: torque error, energy in mJ
    wide = Console(width=160, record=True)
    wide.print(*_render_tables([cell], 160))
    assert "÷ floor" in wide.export_text()  # a wide terminal gets every column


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
    path = write(tmp_path, GOOD.replace("  stiffness: 0.5", "  stiffness: -0.5"))
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "strategy.stiffness: must be > 0 (got -0.5)" in lines[0], lines


def test_a_log_that_cannot_be_written_stops_the_run_with_one_line(tmp_path: Path) -> None:
    """`run --log /dev/full`: a fault at once (the safe state, the final frame), exit 1, the
    log named as not kept, no "log:" line, no traceback (failed first: a traceback from
    the log writer, after the final frame). A log path that cannot be opened is refused
    before the first period (exit 2)."""
    # a run that flushes (every 0.25 s of wall time) fails inside the loop, the safe state
    # at once (listener_error); one whose writes all sat in the buffer fails at the close
    for duration in ("3", "0.05"):
        result = runner.invoke(app, ["run", "--duration", duration, "--log", "/dev/full"])
        assert result.exit_code == 1, result.output
        text = " ".join(result.output.split())
        assert "could not be written" in text and "nothing was kept" in text, text
        assert "listener_error" in text or "the run ended, but the log /dev/full" in text, text
        assert "log: /dev/full" not in text and "Traceback" not in text
        assert result.exception is None or isinstance(result.exception, SystemExit)
    (tmp_path / "file").write_text("")  # a file where the folder should be
    result = runner.invoke(app, ["run", "--duration", "0.3", "--log",
                                 str(tmp_path / "file" / "x.mcap")])
    assert result.exit_code == 2 and "--log: cannot write" in result.output, result.output

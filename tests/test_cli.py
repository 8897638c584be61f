"""The qprender command line (qprender.app.cli): every shipped config runs and logs, the
embedded default, plot and export, exit codes, signals, the CAN commands, its conventions
(version, help, units, 80 columns) and its advice."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import tomllib
from typer.testing import CliRunner

import qprender as qr
from qprender.app.cli import app
from qprender.app.log import read_log
from qprender.can import Protocol
from qprender.resources import default_config

from .helpers import ROOT, RUN_CONFIGS, write_run

runner = CliRunner()


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Runs write their default logs into the current folder: keep them out of the repo."""
    monkeypatch.chdir(tmp_path)


@pytest.mark.parametrize("config", RUN_CONFIGS, ids=lambda p: f"{p.parent.parent.name}/{p.stem}")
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
    # every channel, one file each: a channel without messages keeps its header
    result = runner.invoke(app, ["export", str(log), "--csv", str(tmp_path / "all"),
                                 "--parquet", str(tmp_path / "pq"), "--all"])
    assert result.exit_code == 0, result.output
    files = {p.name: p.read_text().splitlines() for p in (tmp_path / "all").iterdir()}
    assert sorted(files) == ["control.csv", "device.csv", "safety.csv", "solver.csv"]
    assert len(files["solver.csv"]) == 301 and files["solver.csv"][0].startswith("t,solver")
    assert files["safety.csv"] == ["t,host_t,fault,action,detail"]
    solver = pq.read_table(tmp_path / "pq" / "solver.parquet")
    assert solver.schema.field("solve_time_us").metadata[b"unit"] == "µs".encode()
    assert solver.schema.metadata[b"channel"] == b"/solver"
    assert runner.invoke(app, ["export", str(log)]).exit_code == 2
    assert runner.invoke(app, ["plot", str(tmp_path / "none.mcap")]).exit_code == 2


def test_validate_and_info() -> None:
    assert runner.invoke(app, ["validate", str(RUN_CONFIGS[0])]).exit_code == 0
    result = runner.invoke(app, ["info"])
    assert result.exit_code == 0 and "daqp" in result.output and "sim" in result.output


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


def test_sigterm_sends_zero_force_before_the_bus_closes(monkeypatch: pytest.MonkeyPatch) -> None:
    """A SIGTERM in the middle of a CAN run: the device sends its final disable frame, the
    run exits 1 and says so."""
    import os
    import signal

    import can

    from qprender.app import entry as cli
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


def test_emulate_runs_the_firmware_and_reports_a_silent_host() -> None:
    config = ROOT / "devices" / "index_finger" / "configs" / "grasp-force-space-can.yaml"
    result = runner.invoke(app, ["emulate", str(config), "--duration", "0.08"])
    assert result.exit_code == 0, result.output
    # at most 80 periods in 0.08 s at 1 kHz: a period the process was too late for is
    # skipped, as a firmware timer would (never caught up in a burst)
    periods = int(re.search(r"(\d+) periods", result.output).group(1))  # type: ignore[union-attr]
    assert 0 < periods <= 80 and "never_armed" in result.output
    result = runner.invoke(app, ["emulate", str(RUN_CONFIGS[0])])
    assert result.exit_code == 2 and "emulate needs device.kind: can" in result.output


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
    assert result.exit_code == 2 and "file is a file, not a folder" in result.output, \
        result.output


def test_the_message_database_is_in_the_config_hash_and_the_log(tmp_path: Path) -> None:
    """The same config on a DBC that differs (a comment here: any byte) gets another config
    hash, and the log names the database: path, SHA-256, VERSION and the two CRC-32s the
    handshake compares (failed first: a 10× wrong scale ran with the same hash)."""
    config = write_run(tmp_path, (ROOT / "devices" / "index_finger" / "configs" /
                                  "grasp-force-space-can.yaml").read_text())
    shipped = (ROOT / "devices" / "index_finger" / "can.dbc").read_text()
    hashes, databases = [], []
    for k, text in enumerate((shipped, shipped.replace("100 Hz.", "every 10 ms."))):
        (tmp_path / "can.dbc").write_text(text)
        log = tmp_path / f"run{k}.mcap"
        result = runner.invoke(app, ["run", str(config), "--log", str(log),
                                     "--duration", "0.05"])
        assert result.exit_code == 0, result.output
        data = read_log(log)
        hashes.append(data.config["sha256"])
        databases.append(data.dbc)
    assert hashes[0] != hashes[1]
    identity = Protocol(tmp_path / "can.dbc").identity
    assert databases[1] == {"path": str((tmp_path / "can.dbc").resolve()),
                            "sha256": identity.sha256, "version": identity.version,
                            "version_crc32": f"{identity.version_hash:08x}",
                            "layout_crc32": f"{identity.layout_hash:08x}"}
    assert databases[0]["layout_crc32"] == databases[1]["layout_crc32"]  # the same layout
    assert databases[0]["sha256"] != databases[1]["sha256"]


LATE_SIGNAL = """
import os, signal
import numpy as np
import qprender.app.cli.run as run
from qprender.app.cli import app
from qprender.app.schemas.devices import SimulationSchema
from qprender.device import Measurement

def late(report):  # the signal comes while the run, its loop ended, reports
    def reporting(*args, **kwargs):
        os.kill(os.getpid(), signal.{signal})
        return report(*args, **kwargs)
    return reporting

run._summary, run._advice = late(run._summary), late(run._advice)
if {broken}:  # NaN sensors after 20 ms: the loop ends by itself in the safe state
    build = SimulationSchema.simulator
    def broken(self, cfg, seed=None, relaxed_user=False):
        sim = build(self, cfg, seed, relaxed_user)
        read = sim._read
        def bad_read():
            m = read()
            return Measurement(m.t, m.q_a * np.nan, m.q_p, m.tau_a, m.pad_forces) \\
                if sim.t > 0.02 else m
        sim._read = bad_read
        return sim
    SimulationSchema.simulator = broken
app(["run", "--duration", "0.1", "--no-log"], prog_name="qprender")
"""


@pytest.mark.parametrize("signal_name,broken,status", [("SIGHUP", True, 1),
                                                        ("SIGINT", True, 1),
                                                        ("SIGTERM", False, 0)])
def test_a_late_stop_signal_changes_no_exit_status(signal_name: str, broken: bool,
                                                    status: int) -> None:
    """A stop signal that comes after the loop has ended by itself (here: while the run
    prints its report) neither kills the process nor turns its end into an interruption.
    Failed first: the handlers had been given back, and SIGHUP's default action ended a
    run that had latched the safe state with −1 instead of 1 (seen in a double-signal
    trial); SIGINT raised KeyboardInterrupt into the report."""
    import subprocess
    import sys

    code = LATE_SIGNAL.format(signal=signal_name, broken=broken)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == status, (done.returncode, done.stdout, done.stderr)
    assert "interrupted" not in done.stdout + done.stderr and "Traceback" not in done.stderr
    if broken:
        assert "non_finite_measurement" in done.stdout + done.stderr


def test_validate_names_the_message_database_with_its_path_whole() -> None:
    """What the handshake will compare with the firmware's, and from where: the path on a
    line of its own, never broken (a long install path wrapped mid-name at 80 columns)."""
    config = ROOT / "devices" / "index_finger" / "configs" / "grasp-force-space-can.yaml"
    result = runner.invoke(app, ["validate", str(config)], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    identity = Protocol(ROOT / "devices" / "index_finger" / "can.dbc").identity
    assert f"message database {identity.describe()}" in result.output
    dbc = str((ROOT / "devices" / "index_finger" / "can.dbc").resolve())
    assert f"  from {dbc}\n" in result.output


class _WorkStarted(AssertionError):
    """The command began its work before checking where it writes."""


def _no_work(*args: object, **kwargs: object) -> None:
    raise _WorkStarted


@pytest.mark.parametrize("where", ["a file", "a folder under a file", "a finished study"])
def test_study_checks_its_output_folder_before_any_trial(
        where: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Failed first: every trial ran, then the write ended in a traceback (17 min lost on
    the full study), or a finished study's files were silently replaced."""
    import qprender.app.study as study_package

    monkeypatch.setattr(study_package, "run_study", _no_work)
    monkeypatch.setattr(study_package, "load_study", _no_work)
    (tmp_path / "afile").write_text("")
    finished = tmp_path / "done"
    finished.mkdir()
    (finished / "summary.md").write_text("the last study")
    out = {"a file": "afile", "a folder under a file": "afile/study",
           "a finished study": "done"}[where]
    config = ROOT / "devices" / "index_finger" / "configs" / "study-quick.yaml"
    result = runner.invoke(app, ["study", str(config), "--out", out])
    assert result.exit_code == 2, result.output
    assert result.output.startswith("error: --out: ") and result.output.count("\n") == 1
    assert (finished / "summary.md").read_text() == "the last study"
    with pytest.raises(_WorkStarted):  # --force lets a finished study be overwritten
        runner.invoke(app, ["study", str(config), "--out", "done", "--force"],
                      catch_exceptions=False)


def test_bench_checks_its_output_folder_before_benchmarking(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Failed first: the whole benchmark ran, then the write crashed."""
    import qprender.resources as resources

    monkeypatch.setattr(resources, "benchmark_module", _no_work)
    (tmp_path / "afile").write_text("")
    for args in (["--quick"], ["--soak", "10"], ["--bench-soak", "10"]):
        result = runner.invoke(app, ["bench", *args, "--out", "afile"])
        assert result.exit_code == 2, result.output
        assert result.output == "error: --out: afile is a file, not a folder\n"
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "soak.json").write_text("{}")
    result = runner.invoke(app, ["bench", "--soak", "10", "--out", "old"])
    assert result.exit_code == 2 and "old already holds soak.json" in result.output


def test_run_never_overwrites_a_log_unless_forced(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Failed first: ``run --log`` an existing file replaced it silently; two runs within a
    second wrote the same default name, the second over the first."""
    log = tmp_path / "run.mcap"
    log.write_bytes(b"a log worth keeping")
    result = runner.invoke(app, ["run", "--duration", "0.05", "--log", str(log)])
    assert result.exit_code == 2 and "exists (--force to overwrite it)" in result.output
    assert log.read_bytes() == b"a log worth keeping"
    result = runner.invoke(app, ["run", "--duration", "0.05", "--log", str(log), "--force"])
    assert result.exit_code == 0, result.output
    assert read_log(log).steps == 50
    result = runner.invoke(app, ["run", "--duration", "0.05", "--log", "run.mcap/x.mcap"])
    assert result.exit_code == 2 and "is a file, not a folder" in result.output
    import time

    monkeypatch.setattr(time, "strftime", lambda fmt: "20261222-060000")  # the same second
    for _ in range(2):
        assert runner.invoke(app, ["run", "--duration", "0.05"]).exit_code == 0
    names = sorted(p.name for p in (tmp_path / "qprender-logs").iterdir())
    assert names == ["grasp-force-space-20261222-060000-2.mcap",
                     "grasp-force-space-20261222-060000.mcap"]


def test_export_recover_and_plot_check_their_outputs_first(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    assert runner.invoke(app, ["run", "--duration", "0.05", "--log", str(log)]).exit_code == 0
    (tmp_path / "kept.csv").write_text("kept")
    for args in (["export", str(log), "--csv", "kept.csv"],
                 ["export", str(log), "--parquet", "kept.csv"],
                 ["recover", str(log), "--out", "kept.csv"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2 and "kept.csv exists (--force" in result.output, args
    assert (tmp_path / "kept.csv").read_text() == "kept"
    result = runner.invoke(app, ["export", str(log), "--csv", "kept.csv", "--force"])
    assert result.exit_code == 0 and (tmp_path / "kept.csv").read_text().startswith("t,")
    assert runner.invoke(app, ["plot", str(log), "--out", "figs"]).exit_code == 0
    result = runner.invoke(app, ["plot", str(log), "--out", "figs"])
    assert result.exit_code == 2 and "figs already holds angles.png" in result.output
    assert runner.invoke(app, ["plot", str(log), "--out", "figs", "--force"]).exit_code == 0
    result = runner.invoke(app, ["plot", "missing.mcap", "--out", "new"])
    assert result.exit_code == 2 and not (tmp_path / "new").exists()  # nothing made for it
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".partial")]


def test_jobs_follow_joblibs_rule_and_never_exceed_the_cores(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Failed first: --jobs -1 (joblib's "every core") was refused, --jobs 100 started 100
    workers on 2 cores (74 s against 9.9 s with one)."""
    import qprender.app.cli.study as study_cli
    import qprender.app.study as study_package

    assert study_cli.worker_count(-1, 2) == (2, "")
    assert study_cli.worker_count(-2, 8) == (7, "")
    assert study_cli.worker_count(1, 2) == (1, "")
    assert study_cli.worker_count(100, 2) == (2, "--jobs 100: this machine has 2 cores; "
                                                 "running 2 processes")
    asked: list[int] = []

    def record(spec: object, out: object, jobs: int, *args: object, **kwargs: object) -> None:
        asked.append(jobs)
        raise _WorkStarted

    monkeypatch.setattr(study_package, "run_study", record)
    monkeypatch.setattr(study_cli, "cpu_count", lambda: 2)
    config = ROOT / "devices" / "index_finger" / "configs" / "study-quick.yaml"
    for jobs, expected in (("100", 2), ("-1", 2), ("1", 1)):
        result = runner.invoke(app, ["study", str(config), "--jobs", jobs, "--out", "s"],
                               terminal_width=80)
        assert isinstance(result.exception, _WorkStarted), result.output
        assert asked[-1] == expected
        assert ("running 2 processes" in result.output) is (jobs == "100")
    for jobs, message in (("0", "--jobs: 0 runs nothing"),
                          ("-3", "--jobs: -3 leaves no worker on 2 cores")):
        result = runner.invoke(app, ["study", str(config), "--jobs", jobs])
        assert result.exit_code == 2 and result.output.startswith(f"error: {message}")
    assert not (tmp_path / "qprender-study").exists()  # refused before the folder was made


@pytest.mark.parametrize("name", ["index_finger/grasp-force-space.yaml",
                                  "index_finger/grasp-force-space",
                                  "devices/index_finger/configs/grasp-force-space.yaml"])
def test_a_shipped_config_is_taken_by_its_listed_name_from_any_folder(name: str) -> None:
    """Failed first: `qprender configs` listed names that run, validate and study refused,
    and README's `devices/...` paths worked only at a checkout's root (the tests run in
    an empty folder)."""
    assert not Path("devices").exists()
    result = runner.invoke(app, ["validate", name])
    text = " ".join(result.output.split())
    assert result.exit_code == 0 and "force_space on index-finger-surrogate" in text, text
    result = runner.invoke(app, ["run", name, "--duration", "0.02", "--no-log"])
    assert result.exit_code == 0, result.output
    listed = runner.invoke(app, ["configs"]).output
    assert "index_finger/study-quick.yaml" in listed
    result = runner.invoke(app, ["validate", "index_finger/study-quick"])
    assert result.exit_code == 0 and "study on index-finger-surrogate" in " ".join(
        result.output.split())
    result = runner.invoke(app, ["validate", "index_finger/no-such-config"])
    assert result.exit_code == 2 and "no-such-config: file not found" in result.output


def test_shell_completion_completes_commands_and_options(monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    """Failed first: the app was made with add_completion=False (no --install-completion,
    nothing completed). ``--show-completion`` is a flag: Typer detects the shell from the
    parent process (a "bash" after it is not read), so the test names the shell the way
    detection would find it; run from a process that is no shell (a job started by a
    Python launcher), detection found none and the test failed ("Shell  not supported")."""
    import typer.completion

    monkeypatch.setattr(typer.completion, "_get_shell_name", lambda: "bash")
    def complete(words: str) -> str:
        env = {"_QPRENDER_COMPLETE": "complete_bash", "COMP_WORDS": words,
               "COMP_CWORD": str(len(words.split()) - 1)}
        return CliRunner().invoke(app, [], env=env, prog_name="qprender").output

    assert complete("qprender st") == "study\n"
    assert complete("qprender study --j") == "--jobs\n"
    assert complete("qprender run --no") == "--no-realtime\n--no-log\n"
    assert "--install-completion" in runner.invoke(app, ["--help"]).output
    script = CliRunner().invoke(app, ["--show-completion"], prog_name="qprender")
    assert script.exit_code == 0 and "_qprender_completion()" in script.output, \
        (script.output, script.exception)


def test_a_study_log_that_is_not_a_terminal_gets_a_line_per_tenth() -> None:
    """Failed first: with no terminal the progress bar drew nothing, so a study's log showed
    no progress for its whole run."""
    from qprender.app.cli.study import ProgressLines

    now = [0.0]
    lines = ProgressLines(352, clock=lambda: now[0])
    said = []
    for done in range(1, 353):
        now[0] = done * 2.0  # 2 s a trial
        if line := lines.line(done):
            said.append(line)
    assert len(said) == 10
    assert said[0] == "trials 36/352 (10 %), 1 min 12 s elapsed, about 10 min 32 s left"
    assert said[-1] == "trials 352/352 (100 %), 11 min 44 s elapsed"
    assert ProgressLines(3).line(0) == ""

"""MCAP run logs: what the controller produced comes back the same."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import qprender as qr
from qprender.app.log import RunLog, read_log
from qprender.control import Controller, SafetyFilter, SafetyLimits
from qprender.scenarios import VirtualGrasp
from qprender.sim import Simulator

from .helpers import FINGER_DIR, FINGER_FILE, log_messages

DEVICE = qr.load_device(FINGER_FILE)


def test_log_round_trip(tmp_path: Path) -> None:
    sim = Simulator(DEVICE, seed=3)
    renderer = qr.Renderer(qr.OperationalSpace(0.5, np.eye(2) * 0.04),
                           [qr.ActuatorSaturation(25.0)])
    ctrl = Controller(sim, renderer, VirtualGrasp(closing_time=0.2), 1e-3,
                      SafetyFilter(SafetyLimits(max_force=25.0), 1, 1e-3))
    path = tmp_path / "run.mcap"
    with RunLog(path, {"note": "test"}, flush_interval=0.0) as log:
        for _ in range(400):
            log.step(ctrl.step())
    data = read_log(path)
    assert data.steps == 400
    np.testing.assert_array_equal(data.control["t"], [r.t for r in ctrl.records])
    np.testing.assert_array_equal(data.control["x"], [r.x for r in ctrl.records])
    np.testing.assert_array_equal(data.control["x_star"],
                                  [r.proxy.x for r in ctrl.records if r.proxy is not None])
    np.testing.assert_array_equal(data.control["gamma_r"],
                                  [r.proxy.gamma_r for r in ctrl.records if r.proxy is not None])
    np.testing.assert_array_equal(data.control["command"], [r.command.value for r in ctrl.records])
    assert list(data.control["status"]) == ["ok"] * 400
    assert data.solver["solver"][0] == "daqp"
    assert "note" in data.config["resolved_json"]


def test_a_crash_loses_at_most_the_unflushed_tail(tmp_path: Path) -> None:
    """Flushed chunks are readable even when the file was never finished."""
    sim = Simulator(DEVICE, seed=3)
    renderer = qr.Renderer(qr.ForceSpace(0.5))
    ctrl = Controller(sim, renderer, VirtualGrasp(), 1e-3)
    path = tmp_path / "crash.mcap"
    log = RunLog(path, {}, flush_interval=0.0)  # flush after every message
    for _ in range(50):
        log.step(ctrl.step())
    # no close(): as if the process died here
    assert read_log(path).steps == 50


def test_a_log_with_faults_and_a_clock_that_jumps_back_reads_back_in_step_order(
        tmp_path: Path) -> None:
    """Faults (a list of names per step), error details, device events, and measurement
    times that go backwards or are NaN: every step reads back, in the order it ran."""
    from dataclasses import replace

    from qprender.control import Fault
    from qprender.control.safety import SafetyEvent
    from qprender.device import DeviceEvent

    sim = Simulator(DEVICE, seed=3)
    renderer = qr.Renderer(qr.ForceSpace(0.5), [qr.ActuatorSaturation(25.0)])
    ctrl = Controller(sim, renderer, VirtualGrasp(closing_time=0.2), 1e-3,
                      SafetyFilter(SafetyLimits(max_force=25.0), 1, 1e-3))
    ctrl.start()
    path = tmp_path / "faulty.mcap"
    times = [0.003, 0.001, float("nan"), 0.002, 0.010]
    with RunLog(path, {"note": "faults"}, flush_interval=0.0) as log:
        for k, t in enumerate(times):
            record = replace(ctrl.step(), t=t, host_t=100.0 + k,
                             faults=frozenset({Fault.SOLVER_FALLBACK, Fault.KINEMATICS})
                             if k == 1 else frozenset(), detail="boom" if k == 1 else "")
            log.step(record)
        log.event(SafetyEvent(0.001, Fault.KINEMATICS, "holding", 101.0, "boom"))
        log.device_event(DeviceEvent(0.011, "final disable frame sent to every node"))
    data = read_log(path)
    assert data.steps == 5
    assert data.control["host_t"].tolist() == [100.0, 101.0, 102.0, 103.0, 104.0]
    assert data.control["faults"].tolist() == ["", "kinematics|solver_fallback", "", "", ""]
    assert data.control["detail"][1] == "boom"
    assert data.safety[0]["detail"] == "boom" and data.safety[0]["host_t"] == 101.0


def test_the_config_hash_covers_the_device_description(tmp_path: Path) -> None:
    """A 30 N and a 300 N device with the same run config log different hashes."""
    from typer.testing import CliRunner

    from qprender.app.cli import app
    from qprender.app.log import read_log as read

    root = FINGER_DIR
    config = (root / "configs" / "grasp-force-space.yaml").read_text()
    hashes = []
    for rating in ("30.0", "300.0"):
        folder = tmp_path / rating
        (folder / "configs").mkdir(parents=True)
        (folder / "device.yaml").write_text((root / "device.yaml").read_text().replace(
            "force_limit_N: 30.0", f"force_limit_N: {rating}"))
        (folder / "configs" / "run.yaml").write_text(config)
        log = folder / "run.mcap"
        result = CliRunner().invoke(app, ["run", str(folder / "configs" / "run.yaml"),
                                          "--duration", "0.01", "--log", str(log)])
        assert result.exit_code == 0, result.output
        hashes.append(read(log).config["sha256"])
    assert hashes[0] != hashes[1]


def test_plot_and_export_refuse_what_is_not_a_log_and_survive_truncation(
        tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from qprender.app.cli import app

    runner = CliRunner()
    log = tmp_path / "run.mcap"
    assert runner.invoke(app, ["run", "--duration", "0.05", "--log", str(log)]).exit_code == 0
    # a CSV (or any other file) is not a log: one line, exit 2, no KeyError
    csv = tmp_path / "deep" / "er" / "run.csv"  # a folder that does not exist yet
    exported = runner.invoke(app, ["export", str(log), "--csv", str(csv)])
    assert exported.exit_code == 0 and csv.is_file(), exported.output
    result = runner.invoke(app, ["plot", str(csv)])
    assert result.exit_code == 2 and "not an MCAP log" in result.output, result.output
    # a log cut before its first step: an error, not "0 rows"
    data = log.read_bytes()
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:1200])
    result = runner.invoke(app, ["export", str(head), "--csv", str(tmp_path / "h.csv")])
    assert result.exit_code == 1 and "no control steps" in result.output, result.output
    # a log cut in the middle (one chunk per step here): the steps before the cut, with a
    # warning
    chunked = tmp_path / "chunked.mcap"
    ctrl = Controller(Simulator(DEVICE, seed=3), qr.Renderer(qr.ForceSpace(0.5)),
                      VirtualGrasp(), 1e-3)
    with RunLog(chunked, {}, flush_interval=0.0) as writer:
        for _ in range(40):
            writer.step(ctrl.step())
    half = tmp_path / "half.mcap"
    half.write_bytes(chunked.read_bytes()[:len(chunked.read_bytes()) // 2])
    assert read_log(half).truncated and not read_log(chunked).truncated
    assert 0 < read_log(half).steps < 40
    result = runner.invoke(app, ["export", str(half), "--csv", str(tmp_path / "half.csv")])
    assert result.exit_code == 0 and "ends early" in result.output, result.output
    # an output folder that cannot be created: one line, exit 2 (before the log is read)
    result = runner.invoke(app, ["plot", str(log), "--out", "/proc/qprender-cannot"])
    assert result.exit_code == 2 and "cannot write into" in result.output, result.output
    assert "Traceback" not in result.output


def _grasp_log(path: Path, steps: int, **kwargs: object) -> Controller:
    ctrl = Controller(Simulator(DEVICE, seed=3), qr.Renderer(qr.ForceSpace(0.5)),
                      VirtualGrasp(), 1e-3)
    ctrl.records = []
    with RunLog(path, {"note": "times"}, flush_interval=0.0, **kwargs) as log:  # type: ignore[arg-type]
        for _ in range(steps):
            log.step(ctrl.step())
    return ctrl


def test_log_times_are_the_run_date_plus_the_device_clock(tmp_path: Path) -> None:
    """Foxglove shows the log time: the wall-clock date of the run, advancing with the
    device's clock (1 ms per step here however fast the simulation ran), strictly
    increasing; the publish time is the log time (foxglove-sdk sets both), and every message
    carries the measurement's own time in ``t``."""
    import json
    import time

    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    before = time.time_ns()
    ctrl = _grasp_log(path, 200)
    after = time.time_ns()
    with path.open("rb") as f:
        control = [m for _, c, m in make_reader(f).iter_messages() if c.topic == "/control"]
    log_times = np.array([m.log_time for m in control], dtype=np.int64)
    assert before <= log_times[0] <= after
    assert np.all(np.diff(log_times) > 0)
    np.testing.assert_allclose(np.diff(log_times), 1e6, atol=2)  # the 1 ms period [ns]
    t = np.array([r.t for r in ctrl.records])
    assert [m.publish_time for m in control] == [m.log_time for m in control]
    np.testing.assert_array_equal([json.loads(m.data)["t"] for m in control], t)


def test_the_device_description_is_stored_whole(tmp_path: Path) -> None:
    import hashlib

    path = tmp_path / "run.mcap"
    _grasp_log(path, 5, device_description=DEVICE.path)
    data = read_log(path)
    raw = DEVICE.path.read_bytes()
    assert data.description["sha256"] == hashlib.sha256(raw).hexdigest()
    assert data.description["description"] == raw.decode()
    assert data.description["path"] == str(DEVICE.path)
    assert data.version == qr.__version__


def test_a_cut_log_is_recovered_into_one_that_standard_readers_accept(tmp_path: Path) -> None:
    """A run killed mid-way: qprender's reader reads the flushed part; the mcap library's
    own reader refuses the file; `recover` writes a complete copy that it reads, with every
    message before the cut and the metadata."""
    import pytest
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from typer.testing import CliRunner

    from qprender.app.cli import app
    from qprender.app.log import recover

    whole = tmp_path / "whole.mcap"
    _grasp_log(whole, 60, device_description=DEVICE.path)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: len(whole.read_bytes()) * 2 // 3])
    partial = read_log(cut)
    assert partial.truncated and 0 < partial.steps < 60
    with cut.open("rb") as f, pytest.raises(McapError):
        list(make_reader(f).iter_messages())
    fixed = tmp_path / "fixed.mcap"
    copied = recover(cut, fixed)
    with fixed.open("rb") as f:
        reader = make_reader(f)
        messages = list(reader.iter_messages())
        names = {m.name for m in reader.iter_metadata()}
    # each step writes /control then /solver: a cut may fall between the two of its last
    assert copied == len(messages) >= 2 * partial.steps - 1
    assert {"config", "qprender", "device"} <= names
    back = read_log(fixed)
    assert not back.truncated and back.steps == partial.steps
    np.testing.assert_array_equal(back.control["x"], partial.control["x"])
    # the command: a default name beside the log, one line; a non-log refused with exit 2
    runner = CliRunner()
    result = runner.invoke(app, ["recover", str(cut)])
    assert result.exit_code == 0 and "cut.recovered.mcap" in "".join(result.output.split())
    assert (tmp_path / "cut.recovered.mcap").is_file()
    text = tmp_path / "notes.txt"
    text.write_text("not a log")
    result = runner.invoke(app, ["recover", str(text)])
    assert result.exit_code == 2 and "not an MCAP log" in result.output
    result = runner.invoke(app, ["recover", str(cut), "--out", str(cut)])
    assert result.exit_code == 2 and "other than the log" in result.output
    head = tmp_path / "head.mcap"  # cut before the first flushed message: nothing to copy
    head.write_bytes(whole.read_bytes()[:100])
    result = runner.invoke(app, ["recover", str(head), "--out", str(tmp_path / "h.mcap")])
    assert result.exit_code == 1 and "no message before the cut" in result.output
    assert not (tmp_path / "h.mcap").exists()


def test_a_log_that_cannot_be_written_says_so_and_never_raises_at_close(
        tmp_path: Path) -> None:
    """A full disk: the first failed write raises LogWriteError once (the controller turns
    it into a fault), later writes are dropped, close() never raises, lost() says why."""
    import pytest

    from qprender.errors import LogWriteError

    log = RunLog("/dev/full", {"k": 1}, flush_interval=0.0)
    controller = _grasp_log(tmp_path / "unused.mcap", 1)
    record = controller.records[-1] if controller.records else None
    assert record is not None
    with pytest.raises(LogWriteError, match="No space left"):
        for _ in range(100):
            log.step(record)
    log.step(record)  # no second raise
    log.close()
    assert "No space left" in log.lost()


def test_a_log_whose_folder_was_removed_is_not_reported_as_written(tmp_path: Path) -> None:
    """Failed first: the run said "log: PATH" for a file that no longer existed."""
    import shutil

    folder = tmp_path / "logs"
    log = RunLog(folder / "run.mcap", {"k": 1})
    shutil.rmtree(folder)  # the writes go on into an unlinked file
    log.close()
    assert "removed" in log.lost()


def test_every_message_is_valid_against_its_own_schema(tmp_path: Path) -> None:
    """Every message of every JSON channel validates against the JSON schema the log itself
    stores for that channel (jsonschema, draft 2020-12), and is strict JSON; every message
    of a well-known channel (/log, /tf, /scene) decodes with the protobuf schema the log
    stores, and says what it should (levels, frames, one entity per pose): ForceSpace
    (no proxy pose), OperationalSpace, ActuatorSpace (no proxy torque), steps that did not
    render (a NaN measurement time, a fault before the renderer), safety and device
    events. Failed first: every /control message of a ForceSpace run failed its schema
    (x_star null where the schema had only arrays); a NaN time was written as NaN."""
    from dataclasses import replace

    from qprender.control import Fault
    from qprender.control.safety import SafetyEvent
    from qprender.device import DeviceEvent

    strategies = {"force_space": qr.ForceSpace(0.5),
                  "operational_space": qr.OperationalSpace(0.5, np.eye(2) * 0.04),
                  "actuator_space": qr.ActuatorSpace(0.5)}
    for name, strategy in strategies.items():
        sim = Simulator(DEVICE, seed=3)
        ctrl = Controller(sim, qr.Renderer(strategy, [qr.ActuatorSaturation(25.0)]),
                          VirtualGrasp(closing_time=0.2), 1e-3,
                          SafetyFilter(SafetyLimits(max_force=25.0), 1, 1e-3))
        ctrl.start()
        path = tmp_path / f"{name}.mcap"
        with RunLog(path, {"strategy": name}, flush_interval=0.0,
                    chains=DEVICE.kinematics.chains()) as log:
            for k in range(300):
                record = ctrl.step()
                if k == 100:  # a step that did not render, with no device time
                    record = replace(record, t=float("nan"), proxy=None,
                                     faults=frozenset({Fault.NON_FINITE_MEASUREMENT}))
                log.step(record)
            log.event(SafetyEvent(float("nan"), Fault.LINK_LOST, "safe state",
                                  float("nan"), "no frame"))
            log.device_event(DeviceEvent(0.3, "final disable frame sent to every node"))
        seen, decoded, failures = log_messages(path)
        assert not failures, (name, failures[:3])
        assert seen["/control"] == 300 and seen["/safety"] >= 1 and seen["/device"] == 1
        assert seen["/solver"] == 299  # one per rendered step
        logs = decoded["/log"]
        assert [m.name for m in logs].count("qprender.device") == 1  # type: ignore[attr-defined]
        assert logs[-2].level == 4 and "link_lost: safe state" in logs[-2].message  # type: ignore[attr-defined]
        # the joints' frames at 50 Hz of device time (0.3 s); the drawing once (it is
        # sent again each second of device time)
        assert 14 <= seen["/tf"] <= 16 and seen["/scene"] == 1
        frames = {t.child_frame_id for t in decoded["/tf"][0].transforms}  # type: ignore[attr-defined]
        assert {"finger/base", "finger/MCP", "finger/PIP", "finger/tip",
                "target/finger/tip"} <= frames
        assert {t.child_frame_id for t in decoded["/tf"][1].transforms} == {  # type: ignore[attr-defined]
            f"{prefix}finger/{joint}" for joint in ("MCP", "PIP")
            for prefix in ("", "target/", "proxy/")[:3 if name == "operational_space" else 2]}
        entities = {e.id for e in decoded["/scene"][0].entities}  # type: ignore[attr-defined]
        poses = ("", "target/", "proxy/")[:3 if name == "operational_space" else 2]
        assert entities == {f"{p}finger/{j}" for p in poses for j in ("MCP", "PIP")}


def test_the_header_names_the_version_the_metadata_the_device_and_export_the_units(
        tmp_path: Path) -> None:
    """Failed first: the MCAP header's library was "qprender" with no version (it names
    foxglove-sdk now, qprender's version is in the metadata), the device's
    name was not in the metadata, and the exported Parquet had neither units nor
    provenance."""
    from mcap.reader import make_reader
    from typer.testing import CliRunner

    from qprender.app.cli import app

    log = tmp_path / "run.mcap"
    runner = CliRunner()
    assert runner.invoke(app, ["run", "--duration", "0.05", "--log", str(log)]).exit_code == 0
    with log.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().library.startswith("foxglove-sdk")  # the writer's
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata["qprender"]["version"] == qr.__version__
        device = next(m for m in reader.iter_metadata() if m.name == "device")
    assert device.metadata["name"] == DEVICE.name
    out = tmp_path / "run.parquet"
    assert runner.invoke(app, ["export", str(log), "--parquet", str(out)]).exit_code == 0
    import pyarrow.parquet as pq

    schema = pq.read_schema(out)
    assert schema.field("x[1]").metadata[b"unit"] == b"rad"
    assert schema.field("gamma_r[0]").metadata[b"unit"] == "N·m".encode()
    assert schema.field("tau_a_sensed[0]").metadata[b"unit"] == b"N"
    assert schema.field("t").metadata[b"description"].startswith(b"the measurement's time")
    meta = schema.metadata
    assert meta[b"qprender"] == qr.__version__.encode() and meta[b"source"] == str(log).encode()
    assert meta[b"device"] == DEVICE.name.encode() and len(meta[b"config_sha256"]) == 64
    assert pq.read_table(out).num_rows == 50

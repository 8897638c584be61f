"""One call from Python (qprender.app.run, qprender.app.run_study): what it returns, what it
refuses before the device opens, how a stop signal ends it, and that it is the command's
loop (the same numbers as ``qprender run``)."""

from __future__ import annotations

import os
import re
import signal
import threading
from pathlib import Path

import pytest
from typer.testing import CliRunner

import qprender.app
from qprender.app import entry, load_config
from qprender.app.cli import app
from qprender.errors import OutputPathError
from qprender.resources import default_config
from qprender.yamlio import ConfigFileError

from .test_study import tiny_study


def test_a_run_returns_its_summary_records_and_stats() -> None:
    before = signal.getsignal(signal.SIGINT)
    result = qprender.app.run("index_finger/tracking-force-space", duration=0.3,
                              records=True)
    assert result.records is not None and len(result.records) == 300
    assert result.summary.steps == 300 and result.stats.steps == 300
    assert result.device_time == pytest.approx(0.3, abs=1e-9)
    overall = result.summary.torque_error_overall()
    assert overall is not None and 0 < overall < 1
    assert not result.safe_state and result.interrupted is None and result.final_frame_sent
    assert result.log is None and result.log_lost == ""
    assert signal.getsignal(signal.SIGINT) is before  # the caller's handlers are back
    assert qprender.app.run(duration=0.05).records is None  # kept only when asked


def test_the_call_is_the_commands_loop(tmp_path: Path) -> None:
    """The same configuration, seed and length: the command prints the call's numbers."""
    result = qprender.app.run("index_finger/tracking-force-space", duration=0.5, seed=3)
    out = CliRunner().invoke(app, ["run", "index_finger/tracking-force-space", "--duration",
                                   "0.5", "--seed", "3", "--no-log"], env={"COLUMNS": "120"})
    assert out.exit_code == 0, out.output
    overall = result.summary.torque_error_overall()
    assert overall is not None
    assert re.search(rf"lower is better\) │ +{overall:.3f} │", out.output), out.output
    assert re.search(rf"actuators \[J\] +│ +{result.summary.energy:.4g} │", out.output)


def test_a_loaded_config_is_run_as_changed_and_its_log_written(tmp_path: Path) -> None:
    config = load_config(default_config())
    config.duration = 0.1
    log = tmp_path / "grasp.mcap"
    result = qprender.app.run(config, log=log)
    assert result.summary.steps == 100 and result.log == log and log.stat().st_size > 0
    with pytest.raises(OutputPathError, match=r"log: .*grasp\.mcap exists"):
        qprender.app.run(config, log=log)
    assert qprender.app.run(config, log=log, force=True).log == log


@pytest.mark.parametrize("kwargs,error,message", [
    ({"config": "index_finger/no-such-config"}, ConfigFileError, "no-such-config"),
    ({"duration": -1.0}, ValueError, r"duration: must be > 0 s"),
    ({"duration": float("nan")}, ValueError, r"duration: must be > 0 s"),
    ({"duration": 1e-9}, ValueError, r"duration: .* shorter than one period"),
    ({"log": "."}, OutputPathError, r"log: \. is a folder"),
    ({"config": "index_finger/grasp-force-space-can", "realtime": True}, ValueError,
     "realtime: the in-process emulator runs in lockstep"),
])
def test_a_bad_input_raises_naming_the_argument(kwargs: dict[str, object],
                                                error: type[Exception], message: str) -> None:
    with pytest.raises(error, match=message):
        qprender.app.run(**kwargs)  # type: ignore[arg-type]


def test_a_stop_signal_ends_the_run_after_a_period_and_returns() -> None:
    """Ctrl-C in a notebook: no KeyboardInterrupt out of the loop (it could leave the
    device enabled); the device is sent zero force and closed, the call returns what ran."""
    before = signal.getsignal(signal.SIGINT)
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        result = qprender.app.run(duration=600.0)
    finally:
        timer.cancel()
    assert result.interrupted is signal.SIGINT and result.final_frame_sent
    assert 0 < result.summary.steps < 600_000 and not result.safe_state
    assert signal.getsignal(signal.SIGINT) is before


def test_worker_count_names_the_argument() -> None:
    assert entry.worker_count(-1, 4) == (4, "")
    assert entry.worker_count(9, 2)[0] == 2
    with pytest.raises(ValueError, match=r"^jobs: 0 runs nothing"):
        entry.worker_count(0, 2)


def test_a_study_from_python_writes_its_report_and_resumes(tmp_path: Path) -> None:
    config = tiny_study(tmp_path)  # 8 trials, each a 0.25 s cycle
    config.write_text(config.read_text().replace("period: 1.0", "period: 0.25"))
    out = tmp_path / "report"
    progress: list[tuple[int, int]] = []
    report = qprender.app.run_study(config, out, progress=lambda d, n: progress.append((d, n)))
    assert report.out == out and report.trials == 8 and report.already_done == 0
    assert (out / "summary.md").is_file() and (out / "metrics.csv").is_file()
    assert progress[-1] == (8, 8)
    metrics = (out / "metrics.csv").read_bytes()
    with pytest.raises(OutputPathError, match=r"already holds summary\.md"):
        qprender.app.run_study(config, out)  # a complete report is kept, as by the command
    again = qprender.app.run_study(config, out, force=True)  # all kept: only the report
    assert again.already_done == 8 and (out / "metrics.csv").read_bytes() == metrics
    with pytest.raises(ValueError, match=r"^jobs: 0"):
        qprender.app.run_study(config, out, jobs=0)
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputPathError, match=r"^out: "):
        qprender.app.run_study(config, tmp_path / "file")

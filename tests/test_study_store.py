"""A stopped study keeps its finished trials and resumes: the trial store's keys (what
changes them and what does not), a stop that writes a partial report, a rerun that runs
only what is left and ends with the numbers of an uninterrupted run, and `qprender study`
stopped by a real SIGINT (to its process group, as a terminal sends it) and SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from qprender.app.cli import app
from qprender.app.study import (
    StudyStopped,
    TrialStore,
    load_study,
    run_study,
    run_tasks,
    tasks,
    trial_keys,
)
from qprender.app.study import runner as study_runner
from qprender.app.study.report import FIGURES

from .test_study import tiny_study as tracking_study

cli = CliRunner()


def tiny_study(tmp_path: Path, extra: str = "") -> Path:
    """The study tests' tiny study (8 tracking trials) with quarter-second trials."""
    path = tracking_study(tmp_path, extra)
    path.write_text(path.read_text().replace("period: 1.0", "period: 0.25"))
    return path


def count_runs(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The condition of every trial run in this process from now on (``--jobs 1``), on
    either engine (a unit of work is a trial, or a batch of them)."""
    ran: list[str] = []
    real = study_runner.run_unit

    def spy(study, todo, unit, centers, engine):  # type: ignore[no-untyped-def]
        ran.extend(todo[i].condition for i in unit)
        return real(study, todo, unit, centers, engine)

    monkeypatch.setattr(study_runner, "run_unit", spy)
    return ran


def stop_after(n: int, ran: list[str]) -> object:
    return lambda: len(ran) >= n


@pytest.mark.parametrize(("engine", "kept"), [("trial", 3), ("batch", 4)])
def test_a_stopped_study_writes_a_partial_report_and_resumes_to_the_uninterrupted_numbers(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, engine: str, kept: int) -> None:
    """Failed first: run_study had no stop and no store; a stopped study kept nothing. The
    stop is asked after each unit of work: a trial on the trial engine, on the batch engine
    a batch of a trajectory's four trials (two conditions, two subjects; all kept)."""
    study = load_study(tiny_study(tmp_path))
    whole = tmp_path / "whole"
    run_study(study, whole, engine=engine)
    ran = count_runs(monkeypatch)
    out = tmp_path / "out"
    with pytest.raises(StudyStopped) as stopped:
        run_study(study, out, stop=stop_after(3, ran), engine=engine)
    assert len(stopped.value.trials) == kept and stopped.value.total == 8
    summary = (out / "summary.md").read_text()
    assert summary.startswith(f"# Study: study-tiny.yaml (PARTIAL: {kept} of 8 trials)"), \
        summary
    assert f"running only the {8 - kept} left" in summary
    assert len((out / "metrics.csv").read_text().splitlines()) == 1 + kept
    assert not (out / "ttests.csv").exists() and not any(out.glob("*.png"))
    store = TrialStore(out)
    assert store.partial and store.count(trial_keys(study, tasks(study))) == kept
    ran.clear()
    run_study(study, out, engine=engine)  # the same study again: only those left run
    assert len(ran) == 8 - kept and not store.partial
    for name in ("metrics.csv", "ttests.csv"):
        assert (out / name).read_bytes() == (whole / name).read_bytes(), name
    assert "PARTIAL" not in (out / "summary.md").read_text()
    ran.clear()
    run_tasks(study, tasks(study), store=store)  # all stored: nothing runs
    assert ran == []
    store.clear()  # forgotten (--fresh): everything runs
    run_tasks(study, tasks(study), store=store)
    assert len(ran) == 8


def keyed(path: Path, text: str) -> dict[object, str]:
    """Each task of the study ``text`` (written to ``path``) and its key."""
    path.write_text(text)
    study = load_study(path)
    return dict(zip(tasks(study), trial_keys(study, tasks(study)), strict=True))


def test_a_changed_config_runs_again_only_the_trials_it_changes(tmp_path: Path) -> None:
    text = tiny_study(tmp_path).read_text()
    path = tmp_path / "s.yaml"
    keys = keyed(path, text)
    assert len(set(keys.values())) == len(keys)  # every trial its own key
    assert keyed(path, text) == keys  # and the same each time
    # one more condition, or more subjects: the trials there were are kept
    more = keyed(path, text.replace("operational_space_rls]", "operational_space_rls, "
                                                               "naive]"))
    assert len(more) == 12 and more.items() >= keys.items()
    wider = keyed(path, text.replace("subjects: 2", "subjects: 3"))
    assert len(wider) == 12 and wider.items() >= keys.items()
    # what every trial depends on changes every key
    for extra in ("rate_hz: 500\n", "seed: 1\n", "stiffness: 0.4\n",
                  "population:\n  stiffness: [0.03, 0.06]\n"):
        changed = keyed(path, text + extra)
        assert not set(changed.values()) & set(keys.values()), extra
    # a section these trials do not run changes none of them
    assert keyed(path, text.replace("cycle: null\n", "cycle:\n  conditions: [naive]\n"
                                    )).items() >= keys.items()


def test_a_tracking_change_leaves_the_grasp_trials_stored(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    text = tiny_study(tmp_path).read_text().replace("grasp: null\n", "grasp:\n  "
                                                     "conditions: [naive]\n")

    def by_experiment(keys: dict[object, str]) -> dict[str, set[str]]:
        out: dict[str, set[str]] = {}
        for t, k in keys.items():
            out.setdefault(t.experiment, set()).add(k)  # type: ignore[attr-defined]
        return out

    before = by_experiment(keyed(path, text))
    after = by_experiment(keyed(path, text.replace("period: 0.25", "period: 0.5")))
    assert before["grasp"] == after["grasp"] and not before["tracking"] & after["tracking"]


def test_an_unreadable_stored_trial_is_run_again(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    study = load_study(tiny_study(tmp_path))
    store = TrialStore(tmp_path / "out")
    run_tasks(study, tasks(study), store=store)
    first = sorted(store.folder.glob("*.pickle"))[0]
    first.write_bytes(first.read_bytes()[:20])  # a truncated file
    ran = count_runs(monkeypatch)
    run_tasks(study, tasks(study), store=store)
    assert len(ran) == 1


def test_the_partial_report_replaces_an_earlier_complete_one_whole(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch
                                                                   ) -> None:
    """A folder never mixes a partial report with the tables and figures of an earlier
    complete one."""
    study = load_study(tiny_study(tmp_path))
    out = tmp_path / "out"
    run_study(study, out)
    drawn = {p.name for p in out.glob("*.png")}
    assert drawn and drawn <= set(FIGURES)  # every figure the report draws is known
    ran = count_runs(monkeypatch)
    with pytest.raises(StudyStopped):
        run_study(study, out, stop=stop_after(1, ran), resume=False)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.csv", "summary.md", "trials"]


def test_the_cli_resumes_a_partial_folder_without_force_and_keeps_a_complete_one(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = tiny_study(tmp_path)
    out = tmp_path / "out"
    study = load_study(config)
    ran = count_runs(monkeypatch)
    with pytest.raises(StudyStopped):
        run_study(study, out, stop=stop_after(2, ran))
    resumed = cli.invoke(app, ["study", str(config), "--out", str(out)])
    assert resumed.exit_code == 0, resumed.output
    # the batch engine's first unit: a trajectory's four trials (2 conditions, 2 subjects)
    assert "resuming: 4 of 8 trials already done" in resumed.output
    again = cli.invoke(app, ["study", str(config), "--out", str(out)])
    assert again.exit_code == 2 and "--force" in again.output  # a complete report is kept
    forced = cli.invoke(app, ["study", str(config), "--out", str(out), "--force"])
    assert forced.exit_code == 0 and "all 8 trials already done" in forced.output


def test_a_resumed_study_estimates_the_time_left_from_the_trials_it_runs() -> None:
    from qprender.app.cli.study import ProgressLines

    now = [0.0]
    lines = ProgressLines(100, clock=lambda: now[0], already=50)
    said = []
    for done in range(51, 101):
        now[0] = (done - 50) * 1.0  # 1 s a trial run
        if line := lines.line(done):
            said.append(line)
    assert len(said) == 5  # 60 %, 70 %, 80 %, 90 %, 100 %: the resumed half said nothing
    assert said[0] == "trials 60/100 (60 %), 10 s elapsed, about 40 s left"


def start_study(config: Path, out: Path, jobs: int) -> subprocess.Popen[str]:
    """``qprender study`` in its own process group (a terminal's foreground group: its
    workers are in it too), its output a pipe (a line per trial on the tiny study). On the
    trial engine, whose unit of work is one trial: on the batch engine the tiny study is
    two batches of four trials that end together in 3 s, before a signal sent after the
    first could find anything in flight (seen: exit 0, a complete report)."""
    return subprocess.Popen(
        [sys.executable, "-m", "qprender", "study", str(config), "--out", str(out),
         "--jobs", str(jobs), "--engine", "trial"], stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True,
        env={**os.environ, "COLUMNS": "80"})


def wait_for_trials(proc: subprocess.Popen[str], timeout: float = 120.0) -> str:
    """The output up to the first progress line (the first trial done)."""
    assert proc.stdout is not None
    seen, end = "", time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        seen += line
        if line.startswith("trials "):
            return seen
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"no trial finished: {seen}")


@pytest.mark.parametrize(("jobs", "sig", "to_group"), [
    (2, signal.SIGINT, True),   # Ctrl-C at a terminal: the study and its workers
    (1, signal.SIGTERM, False),  # a scheduler's kill: the study alone
])
def test_a_signal_stops_the_study_with_a_partial_report_and_a_rerun_resumes(
        tmp_path: Path, jobs: int, sig: signal.Signals, to_group: bool) -> None:
    """Failed first: Ctrl-C exited 130 with no output folder and nothing kept."""
    config = tiny_study(tmp_path)
    out = tmp_path / "out"
    proc = start_study(config, out, jobs)
    wait_for_trials(proc)
    (os.killpg if to_group else os.kill)(proc.pid, sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, (stdout, stderr)
    assert f"stopped by {sig.name}" in stderr and "Traceback" not in stderr + stdout
    summary = (out / "summary.md").read_text()
    assert "(PARTIAL: " in summary
    done = int(summary.split("(PARTIAL: ")[1].split(" ")[0])
    assert 1 <= done < 8
    assert TrialStore(out).count(trial_keys(load_study(config), tasks(load_study(config)))) \
        == done
    rerun = subprocess.run([sys.executable, "-m", "qprender", "study", str(config), "--out",
                            str(out), "--jobs", str(jobs)], capture_output=True, text=True,
                           timeout=300, env={**os.environ, "COLUMNS": "80"})
    assert rerun.returncode == 0, rerun.stderr
    assert f"resuming: {done} of 8 trials already done" in rerun.stdout
    assert "PARTIAL" not in (out / "summary.md").read_text()

"""`qprender bench --quick`: every cell runs and agrees with the exact reference. No timing
is asserted (speed is measured, never tested)."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from qprender.app.cli import app
from qprender.solvers.registry import distinct_solvers

from .helpers import TINY_GRASP_STUDY

#: Solvers that are exact by construction: every answer must agree.
EXACT = {"closed-form", "daqp", "qpsolvers:daqp", "quadprog"}


def test_quick_bench_runs_every_cell_and_every_cell_agrees(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["bench", "--quick", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "render.json").read_text())
    cells = data["cells"]
    solvers = distinct_solvers()
    assert len(cells) == 3 * 3 * 2 * len(solvers)  # problems × strategies × constraints
    assert {c["problem"].split("(")[1] for c in cells} == {"n=2, m=1)", "n=10, m=5)",
                                                           "n=15, m=5)"}
    for c in cells:
        assert c["states"] > 0
        assert c["median_us"] > 0 and c["p99_us"] >= c["median_us"]
        floor = 1.0 if c["solver"] in EXACT else 0.95
        assert c["success_rate"] >= floor, c
        if c["constraints"] == "saturation":
            assert 0.3 <= c["saturated_fraction"] <= 0.7
        assert c["floor_median_us"] > 0 and c["ratio_to_floor"] > 0
    assert (tmp_path / "render.csv").is_file() and (tmp_path / "render.png").stat().st_size > 0
    assert data["machine"]["cores"] and data["scalar_floor_us"] > 0
    for c in cells:
        assert c["build_median_us"] > 0 and c["solve_median_us"] > 0
    steps = data["control"]["steps"]
    assert [s["setup"] for s in steps] == [
        "one finger, simulator", "one finger, CAN (virtual)", "five fingers, simulator",
        "five fingers, CAN (virtual)"]
    for s in steps:
        assert s["steps"] > 0 and s["median_us"] > 0 and 0 <= s["within_200us"] <= 1
        assert s["within_200us"] <= s["within_1ms"]
    pacing = data["control"]["pacing"]
    assert [p["loop"] for p in pacing] == ["empty loop", "controller (one finger, simulator)"]
    assert all(p["steps"] == 1000 for p in pacing)
    assert (tmp_path / "control.csv").is_file() and (tmp_path / "pacing.csv").is_file()
    assert "real-time pacing" in (tmp_path / "summary.md").read_text()


def test_a_short_soak_finds_no_unsafe_command_and_memory_stays_flat() -> None:
    """Random targets, stiffness and injected faults for 3 simulated seconds (the hour is
    `qprender bench --soak 3600`): every command within limits, every fault reacted to."""
    from qprender.resources import benchmark_module

    report = benchmark_module("soak").soak(3.0, seed=1, fault_rate=0.02)
    assert report.injected_faults > 50 and report.safe_states > 0
    assert report.ok(), report
    assert report.rss_end_mb - report.rss_start_mb <= 20.0


def test_the_study_bench_times_both_engines_per_condition(tmp_path: Path) -> None:
    """qprender bench --study: a row per condition with both engines' trial-seconds per
    wall second (measured, so only > 0 is asserted), the whole study's wall time, and the
    files; a missing config and two modes at once are refused, naming the option."""
    from qprender.resources import devices_dir

    config = tmp_path / "tiny.yaml"
    config.write_text(TINY_GRASP_STUDY.format(device=devices_dir() / "index_finger" /
                                              "device.yaml"))
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["bench", "--study", str(config), "--jobs", "1",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads((out / "study.json").read_text())
    assert report["trials"] == 4 and report["wall_s"] > 0
    assert [r["condition"] for r in report["rows"]] == ["force_space", "operational_space_rls"]
    for row in report["rows"]:
        assert row["trials"] == 2 and row["batch_rate"] > 0 and row["trial_rate"] > 0
        assert abs(row["trial_seconds"] - 0.8) < 1e-9
    assert "| grasp | force_space | 2 |" in (out / "study.md").read_text()
    missing = CliRunner().invoke(app, ["bench", "--study", str(tmp_path / "nope.yaml"),
                                       "--out", str(tmp_path / "o2")])
    assert missing.exit_code == 2 and "nope.yaml" in " ".join(missing.output.split())
    both = CliRunner().invoke(app, ["bench", "--study", str(config), "--soak", "1",
                                    "--out", str(tmp_path / "o3")])
    assert both.exit_code == 2 and "choose one" in both.output


def test_the_live_bench_times_the_three_ways_and_its_client_receives() -> None:
    """qprender bench --live: one row per way (no log, log, log + live view), each with
    the steps it ran and its times (measured, so only > 0 is asserted); the client of the
    live view, another process, received messages, and only there. Paced: it needs the
    loopback interface and half a second per way."""
    from qprender.resources import benchmark_module

    rows = benchmark_module("live").bench_live(0.5, rounds=1)
    assert [r.way for r in rows] == ["no log", "log", "log + live view"]
    for row in rows:
        assert row.steps > 0 and row.step_p99_us > 0 and row.listeners_p99_us > 0
    assert [r.received > 0 for r in rows] == [False, False, True]
    refused = CliRunner().invoke(app, ["bench", "--live", "0"])
    assert refused.exit_code == 2 and "--live" in refused.output

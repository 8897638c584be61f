"""`qprender bench --quick`: every cell runs and agrees with the exact reference. No timing
is asserted (speed is measured, never tested)."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from qprender.app.cli import app
from qprender.solvers.registry import distinct_solvers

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

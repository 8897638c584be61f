"""Shared test settings and the per-solver deviation report."""

from __future__ import annotations

import os
import signal
from collections import defaultdict

import pytest
from hypothesis import HealthCheck, settings

from qprender.solvers.registry import distinct_solvers

settings.register_profile(
    "default", deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.register_profile("thorough", deadline=None, suppress_health_check=[HealthCheck.too_slow],
                          max_examples=2000)
settings.load_profile(os.environ.get("QPRENDER_HYPOTHESIS", "default"))


@pytest.fixture(scope="session", params=distinct_solvers())
def solver(request: pytest.FixtureRequest) -> str:
    """Every installed solver by name, the closed form included: a test that takes
    ``solver`` runs once per backend (an optional one that is not installed is not listed;
    ``qpsolvers:NAME`` of a solver without a native backend is ``NAME`` itself).
    Session-scoped, so that hypothesis may draw examples under it."""
    name: str = request.param
    return name


@pytest.fixture(scope="session", params=[s for s in distinct_solvers() if s != "closed-form"])
def qp_solver(request: pytest.FixtureRequest) -> str:
    """Every installed QP solver (the closed form left out), one test each."""
    name: str = request.param
    return name

#: Tests that take seconds each (measured with ``--durations``; about 4 of the suite's 6–8
#: minutes): marked ``slow``, so ``pytest -m "not slow"`` is the quick subset. Whole files
#: mark themselves (``pytestmark``); these are single tests or parameters of a page.
SLOW_TESTS = frozenset({
    "test_docs.py::test_every_runnable_block_runs[docs/study.md]",
    "test_docs.py::test_every_runnable_block_runs[docs/cli.md]",
    "test_docs.py::test_every_runnable_block_runs[docs/index.md]",
    "test_docs.py::test_every_runnable_block_runs[docs/control-loop.md]",
    "test_study.py::test_qprender_study_produces_every_table_and_figure",
    "test_study.py::test_same_seed_different_jobs_gives_identical_numbers",
    "test_study.py::test_a_study_adds_its_own_condition_in_the_run_configs_schemas",
    "test_study.py::test_the_dask_backend_on_a_local_cluster_gives_the_joblib_numbers",
    "test_study.py::test_a_hand_study_reports_every_finger_and_the_whole_hand",
    "test_study.py::test_force_space_same_pose_error_is_zero_by_construction",
    "test_bench.py::test_quick_bench_runs_every_cell_and_every_cell_agrees",
    "test_bench.py::test_a_short_soak_finds_no_unsafe_command_and_memory_stays_flat",
    "test_stiffness.py::test_rls_converges_to_the_simulated_fingers_stiffness",
    "test_stiffness.py::test_rls_recovers_a_known_stiffness_to_5_percent",
    "test_registry.py::test_validate_and_run_a_config_that_names_all_three",
    "test_figures.py::test_the_run_plots_say_what_they_draw",
    "test_safety.py::test_fuzzed_measurements_and_targets_never_reach_the_device_unsafe",
    "test_constraints.py::TestEnergyTank::test_passive_for_any_motion_within_the_margin",
})
#: Every parameter of these tests is slow.
SLOW_PREFIXES = ("test_sim.py::test_every_scenario_runs_under_every_strategy[",)
#: Tests that keep a real-time promise (a period, a reaction within periods) on the wall
#: clock: marked ``realtime``. README's test command runs them after the others, on one
#: process, so that a second test process never takes the CPU they were promised (seen:
#: a spoof applied for 2 periods, not 1, while the other process compiled its kernels).
REALTIME_FILES = frozenset({
    "test_bench_soak.py", "test_hil_bench.py", "test_bench_starts.py",
    "test_signal_trials.py", "test_runner.py", "test_scheduling.py", "test_slcan_peer.py",
    "test_can_emulator.py",
})
REALTIME_TESTS = frozenset({
    "test_bench.py::test_quick_bench_runs_every_cell_and_every_cell_agrees",
    "test_bench.py::test_the_live_bench_times_the_three_ways_and_its_client_receives",
})


@pytest.hookimpl(tryfirst=True)  # before -k and -m deselect anything
def pytest_collection_modifyitems(config, items):  # type: ignore[no-untyped-def]
    """Mark the tests of `SLOW_TESTS` ``slow`` and those of `REALTIME_FILES` and
    `REALTIME_TESTS` ``realtime``. When the whole suite is collected
    (no paths given), a name that matches no test fails, so the list cannot go stale."""
    found = set()
    for item in items:
        key = f"{item.path.name}::{item.nodeid.split('::', 1)[1]}"
        if key in SLOW_TESTS or key.startswith(SLOW_PREFIXES):
            item.add_marker(pytest.mark.slow)
            found.add(key)
        if item.path.name in REALTIME_FILES or key in REALTIME_TESTS:
            item.add_marker(pytest.mark.realtime)
            found.add(key)
    missing = (SLOW_TESTS | REALTIME_TESTS) - found
    if missing and config.args_source is pytest.Config.ArgsSource.TESTPATHS:
        raise pytest.UsageError(f"conftest.SLOW_TESTS names tests that do not exist: "
                                f"{sorted(missing)}")


#: solver name → largest relative deviation from the reference seen in the tests
DEVIATIONS: dict[str, float] = defaultdict(float)


@pytest.fixture(autouse=True)
def no_leaked_virtual_buses():  # type: ignore[no-untyped-def]
    """Fail any test that leaves a python-can virtual bus open (as python-can's own tests
    do)."""
    from can.interfaces import virtual

    before = set(virtual.channels)
    yield
    leaked = set(virtual.channels) - before
    assert not leaked, f"virtual CAN buses left open: {sorted(leaked)}"


@pytest.fixture(autouse=True)
def stop_signals_taken():  # type: ignore[no-untyped-def]
    """Every test starts with the stop signals taken, as in a terminal's process, so that
    the children it starts and signals take them too: an ignored signal passes to a child
    through ``exec``, and qprender keeps a signal ignored by whoever started it (``nohup``).
    Left ignored here by a CLI test run in this process (a run leaves its stop signals
    ignored as it ends), or by how the tests were started (a shell's ``&``)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        if signal.getsignal(sig) is signal.SIG_IGN:
            signal.signal(sig, signal.default_int_handler if sig is signal.SIGINT
                          else signal.SIG_DFL)
    yield


@pytest.fixture(scope="session")
def study_quick(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """study-quick.yaml run once for the session, as a user runs it (``qprender study
    --jobs 2``): its report folder, with the trials it kept in ``trials/``. A test that
    needs only the report of the same study copies them and writes its own without running
    the trials again (a minute saved per test)."""
    from typer.testing import CliRunner

    from qprender.app.cli import app
    from qprender.resources import devices_dir

    out = tmp_path_factory.mktemp("study-quick") / "out"
    config = devices_dir() / "index_finger" / "configs" / "study-quick.yaml"
    result = CliRunner().invoke(app, ["study", str(config), "--jobs", "2", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def record_deviation(solver: str, value: float) -> None:
    """Keep the largest deviation seen per solver for the end-of-run report."""
    DEVIATIONS[solver] = max(DEVIATIONS[solver], float(value))


def pytest_terminal_summary(terminalreporter):  # type: ignore[no-untyped-def]
    if not DEVIATIONS:
        return
    terminalreporter.section("largest solver deviation from the closed form / exact clip")
    for name in sorted(DEVIATIONS):
        terminalreporter.write_line(
            f"{name:30s} {DEVIATIONS[name]:.3e}  (relative to ‖γ_d‖ or |τ_ref|)")

"""Push, don't pull (docs/control-loop.md): a controller hands each step record to its listeners and
keeps at most a bounded ring of them; the run summary and the runner's statistics are
accumulated in fixed memory and agree with the list-based computations they replace (kept
here as the oracle)."""

from __future__ import annotations

import gc
import math
import weakref
from collections import deque
from contextlib import ExitStack

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from qprender.app.assembly import build_controller, build_device
from qprender.app.config import load_config
from qprender.control import Controller, StepRecord
from qprender.control.controller import RECENT_RECORDS
from qprender.control.durations import BINS_PER_DECADE, LOW, Durations
from qprender.control.summary import RunSummary

from .helpers import ROOT, delivered_energy

CONFIG = ROOT / "devices" / "index_finger" / "configs" / "grasp-force-space.yaml"
#: One bin of :class:`Durations`, as a ratio.
BIN = 10.0 ** (1.0 / BINS_PER_DECADE)


def controller(stack: ExitStack) -> Controller:
    run = load_config(CONFIG)
    device, sim = build_device(run, 0, stack)
    return build_controller(run, device, sim)


def test_listeners_get_every_record_in_order_and_none_are_kept() -> None:
    with ExitStack() as stack:
        ctrl = controller(stack)
        ctrl.records = None
        seen: list[StepRecord] = []
        ctrl.add_listener(seen.append)
        ctrl.start()
        returned = [ctrl.step() for _ in range(50)]
    assert seen == returned  # the very objects, in order


def test_a_controller_without_records_retains_no_step() -> None:
    with ExitStack() as stack:
        ctrl = controller(stack)
        ctrl.records = None
        ctrl.start()
        refs = [weakref.ref(ctrl.step()) for _ in range(20)]
        for _ in range(5):
            ctrl.step()
        gc.collect()
    assert all(r() is None for r in refs)


def test_the_default_records_are_a_bounded_ring() -> None:
    with ExitStack() as stack:
        ctrl = controller(stack)
        assert isinstance(ctrl.records, deque) and ctrl.records.maxlen == RECENT_RECORDS
        ctrl.records = deque(maxlen=7)
        ctrl.start()
        last = [ctrl.step() for _ in range(30)][-7:]
    assert list(ctrl.records) == last


def test_the_run_summary_agrees_with_the_list_based_oracle() -> None:
    with ExitStack() as stack:
        ctrl = controller(stack)
        trial: list[StepRecord] = []
        ctrl.records = trial
        summary = RunSummary()
        ctrl.add_listener(summary)
        ctrl.start()
        for _ in range(1500):  # through contact with the virtual object
            ctrl.step()
    # the oracle: what `qprender run` computed from the kept records before
    rendered = [r for r in trial if r.proxy is not None]
    gamma = np.array([r.proxy.gamma_r for r in rendered if r.proxy is not None])
    gamma_d = np.array([r.proxy.gamma_d for r in rendered if r.proxy is not None])
    x = np.array([r.x for r in rendered])
    x_d = np.array([r.x_d for r in rendered])
    ratio = np.sqrt(np.mean((gamma - gamma_d) ** 2, axis=0)) / np.maximum(
        np.sqrt(np.mean(gamma_d**2, axis=0)), 1e-12)
    pose = np.degrees(np.sqrt(np.mean((x - x_d) ** 2, axis=0)))
    assert summary.steps == 1500 and summary.rendered == len(rendered)
    np.testing.assert_allclose(summary.torque_error_ratio(), ratio, rtol=1e-9)
    overall = np.sqrt(np.sum((gamma - gamma_d) ** 2)) / max(np.sqrt(np.sum(gamma_d**2)),
                                                             1e-12)
    assert overall > 0.0  # the grasp is in contact: the check is not 0 against 0
    assert math.isclose(summary.torque_error_overall() or 0.0, overall, rel_tol=1e-9)
    np.testing.assert_allclose(summary.pose_error_deg(), pose, rtol=1e-9)
    assert math.isclose(summary.energy, delivered_energy(trial), rel_tol=1e-9, abs_tol=1e-15)
    assert summary.device_time(ctrl.dt) == trial[-1].t - trial[0].t + ctrl.dt


def test_an_empty_summary_reports_nothing() -> None:
    summary = RunSummary()
    assert summary.torque_error_ratio() is None and summary.pose_error_deg() is None
    assert summary.torque_error_overall() is None
    assert summary.energy == 0.0 and summary.device_time(1e-3) == 0.0


durations = st.lists(st.floats(min_value=0.0, max_value=10.0, allow_nan=False), min_size=1,
                     max_size=400)


@given(durations, st.floats(min_value=0.0, max_value=1.0))
@settings(max_examples=200, deadline=None)
def test_a_quantile_is_within_one_bin_of_the_order_statistic(values: list[float],
                                                              q: float) -> None:
    d = Durations()
    for v in values:
        d.add(v)
    exact = sorted(values)[max(1, math.ceil(q * len(values))) - 1]
    got = d.quantile(q)
    if exact <= LOW:
        assert got == 0.0
    else:
        assert exact / BIN <= got <= exact * BIN
    assert d.count == len(values) and d.largest == max(values)
    assert math.isclose(d.mean, sum(values) / len(values), rel_tol=1e-12, abs_tol=1e-300)


@given(durations, durations)
@settings(max_examples=50, deadline=None)
def test_merged_durations_equal_durations_counted_together(a: list[float],
                                                           b: list[float]) -> None:
    left, right, both = Durations(), Durations(), Durations()
    for v in a:
        left.add(v)
        both.add(v)
    for v in b:
        right.add(v)
        both.add(v)
    left.merge(right)
    np.testing.assert_array_equal(left.counts, both.counts)
    assert left.count == both.count and left.largest == both.largest
    assert left.quantile(0.99) == both.quantile(0.99)


def test_durations_ignore_nan_and_clamp_the_extremes() -> None:
    d = Durations()
    for v in (float("nan"), 0.0, 1e-9, 5e3):
        d.add(v)
    assert d.count == 3 and d.largest == 5e3
    assert d.quantile(0.0) == 0.0 and d.quantile(1.0) == 5e3  # never above the largest
    assert Durations().quantile(0.5) == 0.0 and Durations().mean == 0.0


def test_the_snippet_of_docs_control_loop_runs() -> None:
    text = (ROOT / "docs" / "control-loop.md").read_text(encoding="utf-8")
    blocks = text.split("```python\n")[1:]
    assert blocks, "docs/control-loop.md has no python snippet"
    for block in blocks:
        namespace: dict[str, object] = {}
        exec(compile(block.split("```")[0], "docs/control-loop.md", "exec"), namespace)
        summary = namespace["summary"]
        assert isinstance(summary, RunSummary) and summary.steps == 2000


def test_the_run_summary_gives_the_overall_torque_error_first() -> None:
    from typer.testing import CliRunner

    from qprender.app.cli import app

    result = CliRunner().invoke(app, ["run", "--no-log", "--duration", "0.2"])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.replace("│", " ").split())  # cells may wrap
    first, then = "RMS torque error / RMS desired (lower is better)", "per joint (large where"
    assert first in text and then in text, text
    assert text.index(first) < text.index(then)


def test_delivered_works_are_per_actuator_force_times_stroke_increment() -> None:
    """A hand-computed sequence: work_k = Σ force_k · (q_a,k+1 − q_a,k), steps with a
    non-finite stroke left out; delivered_energy is their sum."""
    from qprender.control.controller import delivered_works
    from qprender.control.safety import SafetyMode
    from qprender.device import Command, CommandMode

    def record(force: list[float], q_a: list[float]) -> StepRecord:
        z = np.zeros(2)
        return StepRecord(t=0.0, x=z, x_d=z, proxy=None, force=np.array(force),
                          command=Command(CommandMode.FORCE, np.array(force)),
                          faults=frozenset(), mode=SafetyMode.ARMED, tau_sensed=np.array(force),
                          q_a=np.array(q_a))

    trial = [record([1.0, 2.0], [0.0, 0.0]), record([3.0, -1.0], [0.1, 0.2]),
             record([0.5, 0.5], [float("nan"), 0.3]), record([0.0, 0.0], [0.4, 0.1])]
    works = delivered_works(trial)
    # step 0→1: (1·0.1, 2·0.2); 1→2 and 2→3 touch the NaN stroke and are left out
    np.testing.assert_allclose(works, [0.1, 0.4], rtol=1e-15)
    assert math.isclose(delivered_energy(trial), 0.5, rel_tol=1e-15)
    assert delivered_works([]).shape == (0,)

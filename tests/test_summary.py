"""The run summary (qprender.control.summary): accumulated in fixed memory as the steps are
pushed to it, it agrees with the list-based computation it replaced (kept here as the
oracle), and `qprender run` prints its overall torque error first."""

from __future__ import annotations

import math
from contextlib import ExitStack

import numpy as np

from qprender.control import StepRecord
from qprender.control.summary import RunSummary

from .helpers import delivered_energy, grasp_controller


def test_the_run_summary_agrees_with_the_list_based_oracle() -> None:
    with ExitStack() as stack:
        ctrl = grasp_controller(stack)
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


def test_the_run_summary_gives_the_overall_torque_error_first() -> None:
    from typer.testing import CliRunner

    from qprender.app.cli import app

    result = CliRunner().invoke(app, ["run", "--no-log", "--duration", "0.2"])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.replace("│", " ").split())  # cells may wrap
    first, then = "RMS torque error / RMS desired (lower is better)", "per joint (large where"
    assert first in text and then in text, text
    assert text.index(first) < text.index(then)

"""The study's figures (matplotlib, Agg): analogues of the paper's Fig. 6, 7, 9, 10–12,
the reachable set and the stiffness sweep. Each draws data a
[`StudyResult`][qprender.app.study.results.StudyResult] holds, and computes nothing of its own."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...outputs import save_figure
from .results import PairedTest, ReachableSet, TaskResult, Trajectory

JOINTS = ("MCP", "PIP")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def grasp_traces(results: Sequence[TaskResult], path: Path) -> None:
    """Per condition (columns), for the traced subject: joint angles with the desired and
    proxy poses, then desired, proxy and rendered torque per joint (Fig. 6/7)."""
    plt = _pyplot()
    traced = [r for r in results if r.trace is not None]
    fig, axes = plt.subplots(3, len(traced), figsize=(3.4 * len(traced), 8), squeeze=False,
                             sharex=True)
    for col, r in enumerate(traced):
        tr = r.trace
        assert tr is not None
        ax = axes[0, col]
        for j, name in enumerate(JOINTS):
            line = ax.plot(tr.t, np.degrees(tr.x_true[:, j]), label=f"x {name}")[0]
            ax.plot(tr.t, np.degrees(tr.x_d[:, j]), "--", color=line.get_color(), lw=1,
                    label=f"x_d {name}")
            if np.isfinite(tr.x_proxy[:, j]).any():
                ax.plot(tr.t, np.degrees(tr.x_proxy[:, j]), ":", color=line.get_color(),
                        label=f"x* {name}")
        ax.set_title(r.task.condition, fontsize=9)
        ax.set_ylabel("angle [°]")
        for j, name in enumerate(JOINTS):
            ax = axes[1 + j, col]
            ax.plot(tr.t, tr.gamma_d[:, j], label="γ_d desired")
            # γ_r first and wide, γ* dashed on top: where they agree both stay visible
            ax.plot(tr.t, tr.gamma_act[:, j], lw=2.2, alpha=0.5, color="C2",
                    label="γ rendered (sensed)")
            ax.plot(tr.t, tr.gamma_star[:, j], "--", lw=1.0, color="C1", zorder=3,
                    label="γ* proxy")
            ax.set_ylabel(f"{name} torque [N·m]")
        axes[-1, col].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=6)
    axes[1, 0].legend(fontsize=6)
    fig.suptitle(f"virtual grasp, subject {traced[0].subject.index if traced else ''}",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def grasp_passivity(results: Sequence[TaskResult], conditions: Sequence[str],
                    path: Path) -> None:
    """Net energy delivered per subject (bars: mean ± std, dots: subjects); the traced
    subject's cumulative energy; and the rendered stiffness's symmetric-part eigenvalues."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    values = [[r.metrics["delivered_energy"] * 1e3 for r in results if r.task.condition == c]
              for c in conditions]
    xs = np.arange(len(conditions))
    axes[0].bar(xs, [np.mean(v) for v in values], yerr=[np.std(v, ddof=1) for v in values],
                capsize=3, color="0.8")
    for x, v in zip(xs, values, strict=True):
        axes[0].scatter(np.full(len(v), x), v, s=10, color="k", zorder=3)
    axes[0].axhline(0.0, color="k", lw=0.8)
    axes[0].set_xticks(xs, conditions, rotation=30, ha="right", fontsize=7)
    axes[0].set_ylabel("net energy [mJ]")
    axes[0].set_title("energy the device delivered to the finger", fontsize=9)
    for r in results:
        if r.trace is None:
            continue
        tr = r.trace
        axes[1].plot(tr.t, tr.energy * 1e3, label=r.task.condition)
        t = tr.t[tr.eig_steps.astype(int)]
        line = axes[2].plot(t, tr.eig_min, label=f"{r.task.condition} min")[0]
        axes[2].plot(t, tr.eig_max, ":", color=line.get_color())
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("cumulative energy [mJ]")
    axes[1].set_title("traced subject: energy delivered so far", fontsize=9)
    axes[1].legend(fontsize=6)
    axes[2].axhline(0.0, color="k", lw=0.8)
    axes[2].set_xlabel("t [s]")
    axes[2].set_ylabel("eigenvalue [N·m/rad]")
    axes[2].set_title("eigenvalues of (R + Rᵀ)/2: solid min, dotted max", fontsize=9)
    axes[2].legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def fsr_check(results: Sequence[TaskResult], path: Path) -> None:
    """Pad-sensor torques against proxy torques for the traced subject (Fig. 9)."""
    plt = _pyplot()
    traced = [r for r in results if r.trace is not None
              and r.task.condition in ("force_space", "operational_space")]
    fig, axes = plt.subplots(len(traced), 2, figsize=(10, 3 * max(len(traced), 1)),
                             squeeze=False)
    for row, r in enumerate(traced):
        tr = r.trace
        assert tr is not None
        for j, name in enumerate(JOINTS):
            ax = axes[row, j]
            ax.plot(tr.t, tr.gamma_star[:, j], label="γ* proxy")
            ax.plot(tr.t, tr.gamma_pads[:, j], lw=0.8, label="γ from pad sensors")
            err = r.metrics[f"fsr_error_j{j}"] * 100
            ax.set_title(f"{r.task.condition}, {name}: RMS error {err:.1f} %", fontsize=9)
            ax.set_ylabel("torque [N·m]")
        axes[row, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def reachable(curve: ReachableSet, trajectories: dict[str, Trajectory],
              results: Sequence[TaskResult], path: Path) -> None:
    """The reachable curve, the two desired trajectories and the traced subject's paths."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(trajectories), figsize=(6 * len(trajectories), 5),
                             squeeze=False)
    phase = np.linspace(0, 2 * np.pi, 200)
    for ax, (name, trajectory) in zip(axes[0], trajectories.items(), strict=True):
        center, amplitude = trajectory.center, trajectory.amplitude
        ok = curve.within_limit
        ax.plot(np.degrees(curve.x[ok, 0]), np.degrees(curve.x[ok, 1]), color="0.6", lw=4,
                label="holdable poses (relaxed, nominal subject)")
        des = center[:, None] + amplitude[:, None] * np.sin(phase)
        # black, not a colour of the cycle: no condition can share the target's colour
        ax.plot(np.degrees(des[0]), np.degrees(des[1]), "k--", lw=1.5, label="desired x_d")
        for r in results:
            if r.trace is not None and r.task.trajectory == name:
                ax.plot(np.degrees(r.trace.x_true[:, 0]), np.degrees(r.trace.x_true[:, 1]),
                        lw=0.8,
                        label=r.task.condition)
        ax.set_xlabel("MCP [°]")
        ax.set_ylabel("PIP [°]")
        ax.set_title(f"trajectory '{name}'", fontsize=10)
        ax.legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def tracking_traces(results: Sequence[TaskResult], trajectory: str, path: Path) -> None:
    """x and x_d over time for the traced subject, per condition (Fig. 10)."""
    plt = _pyplot()
    traced = [r for r in results if r.trace is not None and r.task.trajectory == trajectory]
    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for j, name in enumerate(JOINTS):
        ax = axes[j]
        if traced:
            tr0 = traced[0].trace
            assert tr0 is not None
            ax.plot(tr0.t, np.degrees(tr0.x_d[:, j]), "k--", lw=2, label="x_d")
        for r in traced:
            assert r.trace is not None
            ax.plot(r.trace.t, np.degrees(r.trace.x_true[:, j]), lw=0.9,
                    label=r.task.condition)
        ax.set_ylabel(f"{name} [°]")
    axes[0].legend(fontsize=7, ncol=4)
    axes[1].set_xlabel("t [s]")
    fig.suptitle(f"trajectory tracking '{trajectory}'", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def error_bars(values: dict[str, dict[str, list[float]]], tests: dict[str, list[PairedTest]],
               title: str, path: Path) -> None:
    """Bars (mean ± std over subjects) per metric and condition, with brackets over the
    pairs a paired t-test separates (* adjusted p < 0.05, ** < 0.01; see
    [`stars`][qprender.app.study.metrics.PairedTest.stars]) (Fig. 11/12)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(values), figsize=(5.5 * len(values), 4.5), squeeze=False)
    for ax, (metric, by_condition) in zip(axes[0], values.items(), strict=True):
        names = list(by_condition)
        means = [float(np.mean(v)) for v in by_condition.values()]
        stds = [float(np.std(v, ddof=1)) for v in by_condition.values()]
        xs = np.arange(len(names))
        ax.bar(xs, means, yerr=stds, capsize=3, color="0.75")
        top = max((m + s for m, s in zip(means, stds, strict=True)), default=1.0)
        step = 0.07 * (top if top > 0 else 1.0)
        level = top + step
        for t in tests.get(metric, []):
            if not t.stars:
                continue
            a, b = names.index(t.a), names.index(t.b)
            ax.plot([a, a, b, b], [level - step / 3, level, level, level - step / 3], "k",
                    lw=0.8)
            ax.text((a + b) / 2, level, t.stars, ha="center", va="bottom", fontsize=8)
            level += step
        ax.set_xticks(xs, names, rotation=30, ha="right", fontsize=7)
        ax.set_ylabel(f"{metric} (RMS(e)/RMS(ref))")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def sweep(rows: list[dict[str, Any]], path: Path) -> None:
    """Mean errors and delivered energy against the rendering stiffness k."""
    plt = _pyplot()
    metrics = ("torque_error", "pose_error", "same_pose_error", "delivered_energy")
    fig, axes = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 4))
    conditions = list(dict.fromkeys(r["condition"] for r in rows))
    ks = sorted({r["stiffness"] for r in rows})
    for ax, metric in zip(axes, metrics, strict=True):
        for c in conditions:
            mean = [np.mean([r[metric] for r in rows if r["condition"] == c
                             and r["stiffness"] == k]) for k in ks]
            ax.plot(ks, mean, "o-", label=c)
        ax.set_xscale("log")
        ax.set_xlabel("rendering stiffness k [N·m/rad]")
        ax.set_ylabel(metric + (" [J]" if metric == "delivered_energy" else ""))
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)

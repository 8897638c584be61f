"""The study's figures (matplotlib, Agg): analogues of the paper's Fig. 6, 7, 9, 10–12,
the reachable set and the stiffness sweep. Each draws data a
[`StudyResult`][qprender.app.study.results.StudyResult] holds, and computes nothing of its own."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...outputs import save_figure
from ..style import DPI, condition_label, style
from .results import Interval, PairedTest, ReachableSet, TaskResult, Trajectory

#: A condition's interval of a metric, as the study computed it: (metric, condition) →
#: its mean over subjects and confidence interval
#: ([`StudyResult.interval`][qprender.app.study.results.StudyResult.interval]).
IntervalOf = Callable[[str, str], Interval]

JOINTS = ("MCP", "PIP")
#: Each metric's name on an axis, with its unit.
METRIC_LABELS = {
    "torque_error": "torque error RMS(γ_r − γ_d)/RMS(γ_d)",
    "pose_error": "pose error RMS(x − x_d)/RMS(x_d)",
    "same_pose_error": "same-pose torque error (ratio)",
    "delivered_energy": "energy delivered [J]",
}


def metric_label(metric: str) -> str:
    """A metric's name on an axis (`METRIC_LABELS`), else its code name."""
    return METRIC_LABELS.get(metric, metric.replace("_", " "))


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    save_figure(fig, path, dpi=DPI)
    _pyplot().close(fig)


def _strip(ax: Any, x: float, values: Sequence[float], color: str = "k") -> None:
    """Per-subject points spread around ``x`` (a fixed spread: the same figure each run)."""
    v = np.asarray(values, dtype=np.float64)
    spread = np.linspace(-0.12, 0.12, v.size) if v.size > 1 else np.zeros(v.size)
    ax.scatter(x + spread, v, s=14, color=color, alpha=0.55, zorder=3, linewidths=0)


def _mean_ci(ax: Any, x: float, interval: Interval, scale: float = 1.0,
             color: str = "C3") -> None:
    """A mean and its confidence interval (times ``scale``) as a point with an error bar."""
    mean, low, high = (scale * v for v in (interval.mean, interval.low, interval.high))
    ax.errorbar([x], [mean], yerr=[[mean - low], [high - mean]], fmt="D", color=color,
                ms=6, capsize=4, zorder=4)


def grasp_traces(results: Sequence[TaskResult], path: Path) -> None:
    """Per condition (columns), for the traced subject: joint angles with the desired and
    proxy poses, then desired, proxy and rendered torque per joint (Fig. 6/7)."""
    with style():
        _grasp_traces(results, path)


def _grasp_traces(results: Sequence[TaskResult], path: Path) -> None:
    plt = _pyplot()
    traced = [r for r in results if r.trace is not None]
    fig, axes = plt.subplots(3, len(traced), figsize=(3.6 * len(traced), 8.6), squeeze=False,
                             sharex=True, layout="constrained")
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
        ax.set_title(condition_label(r.task.condition).replace(", ", "\n", 1))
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
    if traced:  # one legend per row, under the figure: none covers a trace
        for row, where, title in ((0, "outside lower left", "angles"),
                                  (1, "outside lower right", "torques")):
            handles: dict[str, Any] = {}
            for ax in axes[row]:  # every label some panel draws (x* only where there is one)
                for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
                    handles.setdefault(label, handle)
            fig.legend(list(handles.values()), list(handles), loc=where, ncol=6, title=title)
    fig.suptitle(f"virtual grasp, subject {traced[0].subject.index if traced else ''}")
    _save(fig, path)


def grasp_passivity(results: Sequence[TaskResult], conditions: Sequence[str],
                    interval: IntervalOf, path: Path) -> None:
    """Net energy delivered per subject (dots: subjects; diamond: mean with its 95 %
    confidence interval); the traced subject's cumulative energy; and the rendered
    stiffness's symmetric-part eigenvalues."""
    with style():
        _grasp_passivity(results, conditions, interval, path)


def _grasp_passivity(results: Sequence[TaskResult], conditions: Sequence[str],
                     interval: IntervalOf, path: Path) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.4), layout="constrained")
    values = [[r.metrics["delivered_energy"] * 1e3 for r in results if r.task.condition == c]
              for c in conditions]
    xs = np.arange(len(conditions))
    for x, v, c in zip(xs, values, conditions, strict=True):
        _strip(axes[0], float(x), v)
        _mean_ci(axes[0], float(x), interval("delivered_energy", c), scale=1e3)
    axes[0].axhline(0.0, color="k", lw=0.8)
    axes[0].set_xticks(xs, [condition_label(c) for c in conditions], rotation=25,
                       ha="right")
    axes[0].set_ylabel("net energy [mJ]")
    axes[0].set_title("energy the device delivered to the finger")
    for r in results:
        if r.trace is None:
            continue
        tr = r.trace
        axes[1].plot(tr.t, tr.energy * 1e3, label=condition_label(r.task.condition))
        t = tr.t[tr.eig_steps.astype(int)]
        line = axes[2].plot(t, tr.eig_min, label=condition_label(r.task.condition))[0]
        axes[2].plot(t, tr.eig_max, ":", color=line.get_color())
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("cumulative energy [mJ]")
    axes[1].set_title("traced subject: energy delivered so far")
    axes[2].axhline(0.0, color="k", lw=0.8)
    axes[2].set_xlabel("t [s]")
    axes[2].set_ylabel("eigenvalue [N·m/rad]")
    axes[2].set_title("eigenvalues of (R + Rᵀ)/2: solid min, dotted max")
    if axes[1].get_lines():  # one legend for both trace panels, under them: it hides none
        fig.legend(*axes[1].get_legend_handles_labels(), loc="outside lower right", ncol=3)
    fig.suptitle(f"virtual grasp: energy and rendered stiffness ({len(values[0]) if values else 0}"
                 " subjects; diamonds: mean with its 95 % CI)")
    _save(fig, path)


def fsr_check(results: Sequence[TaskResult], path: Path) -> None:
    """Pad-sensor torques against proxy torques for the traced subject (Fig. 9)."""
    with style():
        _fsr_check(results, path)


def _fsr_check(results: Sequence[TaskResult], path: Path) -> None:
    plt = _pyplot()
    traced = [r for r in results if r.trace is not None
              and r.task.condition in ("force_space", "operational_space")]
    fig, axes = plt.subplots(len(traced), 2, figsize=(10, 3 * max(len(traced), 1) + 0.5),
                             squeeze=False, layout="constrained")
    for row, r in enumerate(traced):
        tr = r.trace
        assert tr is not None
        for j, name in enumerate(JOINTS):
            ax = axes[row, j]
            ax.plot(tr.t, tr.gamma_star[:, j], label="γ* proxy")
            ax.plot(tr.t, tr.gamma_pads[:, j], lw=0.8, label="γ from pad sensors")
            err = r.metrics[f"fsr_error_j{j}"] * 100
            ax.set_title(f"{condition_label(r.task.condition)}, {name}: RMS error {err:.1f} %")
            ax.set_ylabel("torque [N·m]")
        axes[row, 0].legend()
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("the pad sensors' torque against the proxy torque (traced subject)")
    _save(fig, path)


def reachable(curve: ReachableSet, trajectories: dict[str, Trajectory],
              results: Sequence[TaskResult], path: Path) -> None:
    """The reachable curve, the two desired trajectories and the traced subject's paths."""
    with style():
        _reachable(curve, trajectories, results, path)


def _reachable(curve: ReachableSet, trajectories: dict[str, Trajectory],
               results: Sequence[TaskResult], path: Path) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(trajectories), figsize=(6 * len(trajectories), 5.4),
                             squeeze=False, layout="constrained")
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
                        label=condition_label(r.task.condition))
        ax.set_xlabel("MCP [°]")
        ax.set_ylabel("PIP [°]")
        ax.set_title(f"trajectory '{name}'")
        ax.legend()
    fig.suptitle("tracking: the poses a relaxed finger can hold, the targets and the "
                 "traced subject's paths")
    _save(fig, path)


def tracking_traces(results: Sequence[TaskResult], trajectory: str, path: Path) -> None:
    """x and x_d over time for the traced subject, per condition (Fig. 10)."""
    with style():
        _tracking_traces(results, trajectory, path)


def _tracking_traces(results: Sequence[TaskResult], trajectory: str, path: Path) -> None:
    plt = _pyplot()
    traced = [r for r in results if r.trace is not None and r.task.trajectory == trajectory]
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.4), sharex=True, layout="constrained")
    for j, name in enumerate(JOINTS):
        ax = axes[j]
        if traced:
            tr0 = traced[0].trace
            assert tr0 is not None
            ax.plot(tr0.t, np.degrees(tr0.x_d[:, j]), "k--", lw=2, label="x_d")
        for r in traced:
            assert r.trace is not None
            ax.plot(r.trace.t, np.degrees(r.trace.x_true[:, j]), lw=0.9,
                    label=condition_label(r.task.condition))
        ax.set_ylabel(f"{name} [°]")
    axes[0].legend(ncol=3)
    axes[1].set_xlabel("t [s]")
    fig.suptitle(f"trajectory tracking '{trajectory}' (traced subject)")
    _save(fig, path)


def error_bars(values: dict[str, dict[str, list[float]]], tests: dict[str, list[PairedTest]],
               interval: IntervalOf, title: str, path: Path) -> None:
    """Per metric and condition: each subject's value (dots) and the mean with its 95 %
    confidence interval (diamond), with brackets over the pairs a paired t-test separates
    (* adjusted p < 0.05, ** < 0.01; see
    [`stars`][qprender.app.study.metrics.PairedTest.stars]) (Fig. 11/12)."""
    with style():
        _error_bars(values, tests, interval, title, path)


def _error_bars(values: dict[str, dict[str, list[float]]], tests: dict[str, list[PairedTest]],
                interval: IntervalOf, title: str, path: Path) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(values), figsize=(5.6 * len(values), 5.0), squeeze=False,
                             layout="constrained")
    for ax, (metric, by_condition) in zip(axes[0], values.items(), strict=True):
        names = list(by_condition)
        xs = np.arange(len(names))
        for x, (c, v) in zip(xs, by_condition.items(), strict=True):
            _strip(ax, float(x), v)
            _mean_ci(ax, float(x), interval(metric, c))
        top = max((float(np.nanmax(v)) for v in by_condition.values() if len(v)),
                  default=1.0)
        step = 0.07 * (abs(top) if top else 1.0)
        level = top + step
        for t in tests.get(metric, []):
            if not t.stars:
                continue
            a, b = names.index(t.a), names.index(t.b)
            ax.plot([a, a, b, b], [level - step / 3, level, level, level - step / 3], "k",
                    lw=0.8)
            ax.text((a + b) / 2, level, t.stars, ha="center", va="bottom")
            level += step
        ax.set_xticks(xs, [condition_label(n) for n in names], rotation=25, ha="right")
        ax.set_ylabel(metric_label(metric))
    fig.suptitle(f"{title}\ndots: subjects; diamonds: mean with its 95 % CI")
    _save(fig, path)


def headline(values: dict[str, dict[str, dict[str, list[float]]]],
             tests: dict[str, dict[str, list[PairedTest]]],
             intervals: dict[str, IntervalOf], reference: str, title: str,
             path: Path) -> None:
    """The comparison a paper would print, per trajectory (rows of two): each condition's
    torque and pose error with every subject's value and the mean's 95 % CI; under it,
    each condition's per-subject difference from ``reference`` with the mean difference's
    CI (the paired test's) and its adjusted p-value.

    Args:
        values: trajectory → metric → condition → per-subject values (subject order).
        tests: trajectory → metric → the study's paired tests of that metric.
        intervals: trajectory → the conditions' intervals of its metrics.
        reference: the condition the differences are taken against.
    """
    with style():
        _headline(values, tests, intervals, reference, title, path)


def _headline(values: dict[str, dict[str, dict[str, list[float]]]],
              tests: dict[str, dict[str, list[PairedTest]]],
              intervals: dict[str, IntervalOf], reference: str, title: str,
              path: Path) -> None:
    plt = _pyplot()
    metrics = ("torque_error", "pose_error")
    rows = 2 * len(values)
    fig, axes = plt.subplots(rows, 2, figsize=(12, 3.6 * rows + 0.6), squeeze=False,
                             layout="constrained")
    for k, (trajectory, by_metric) in enumerate(values.items()):
        for col, metric in enumerate(metrics):
            by_condition = by_metric[metric]
            names = list(by_condition)
            xs = np.arange(len(names))
            ax = axes[2 * k, col]
            for x, (c, v) in zip(xs, by_condition.items(), strict=True):
                _strip(ax, float(x), v)
                _mean_ci(ax, float(x), intervals[trajectory](metric, c))
            ax.set_xticks(xs, [condition_label(n) for n in names], rotation=20, ha="right")
            ax.set_ylabel(metric_label(metric).split(" RMS")[0] + " (ratio)")
            ax.set_title(f"'{trajectory}': {metric_label(metric)}")
            ax = axes[2 * k + 1, col]
            others = [n for n in names if n != reference]
            for i, name in enumerate(others):
                d = np.asarray(by_condition[name]) - np.asarray(by_condition[reference])
                _strip(ax, float(i), d.tolist())
                test = next((t for t in tests.get(trajectory, {}).get(metric, [])
                             if {t.a, t.b} == {name, reference}), None)
                if test is None:
                    continue
                sign = 1.0 if test.a == name else -1.0  # the test's a − b, as name − ref
                mean = sign * test.mean_difference
                low, high = sorted((sign * test.ci_low, sign * test.ci_high))
                _mean_ci(ax, float(i), Interval(mean, low, high))
                text = "identical" if test.identical else (
                    f"{test.p_adjusted:.2g}{test.stars}")
                top = max(high, float(np.max(d)))
                # neighbours' labels at two heights: long p-values never run together
                ax.annotate(text, (i, top), textcoords="offset points",
                            xytext=(0, 5 + 13 * (i % 2)), ha="center", va="bottom")
            ax.axhline(0.0, color="k", lw=0.8)
            ax.margins(y=0.25)  # room for the p-values above the highest point
            ax.set_xticks(np.arange(len(others)), [condition_label(n) for n in others],
                          rotation=20, ha="right")
            ax.set_ylabel("difference (ratio)")
            ax.set_title(f"'{trajectory}': paired difference from "
                         f"{condition_label(reference)}")
    fig.suptitle(f"{title}\ndots: subjects; diamonds: mean with its 95 % CI; numbers: the "
                 "paired t-test's p, adjusted (Benjamini–Hochberg)")
    _save(fig, path)


def sweep(rows: list[dict[str, Any]], interval: Callable[[str, str, float], Interval],
          path: Path) -> None:
    """Errors and delivered energy against the rendering stiffness k: the mean over
    subjects with its 95 % confidence interval, per condition (``interval``: (metric,
    condition, k) → the study's interval)."""
    with style():
        _sweep(rows, interval, path)


def _sweep(rows: list[dict[str, Any]], interval: Callable[[str, str, float], Interval],
           path: Path) -> None:
    plt = _pyplot()
    metrics = ("torque_error", "pose_error", "same_pose_error", "delivered_energy")
    from matplotlib.ticker import FuncFormatter

    fig, axes = plt.subplots(2, 2, figsize=(11, 8.4), layout="constrained")
    conditions = list(dict.fromkeys(r["condition"] for r in rows))
    ks = sorted({r["stiffness"] for r in rows})
    subjects = len({r["subject"] for r in rows})
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    for ax, metric in zip(axes.ravel(), metrics, strict=True):
        for i, c in enumerate(conditions):
            cis = [interval(metric, c, k) for k in ks]
            mean = np.array([ci.mean for ci in cis])
            # each condition a little apart along k, so that no interval hides another
            at = np.array(ks) * (1.0 + 0.025 * (i - (len(conditions) - 1) / 2))
            ax.errorbar(at, mean, yerr=[mean - np.array([ci.low for ci in cis]),
                                        np.array([ci.high for ci in cis]) - mean],
                        fmt="o-", capsize=3, label=condition_label(c))
        ax.set_xscale("log")
        ax.xaxis.set_major_formatter(plain)
        ax.xaxis.set_minor_formatter(plain)
        ax.set_xlabel("rendering stiffness k [N·m/rad]")
        ax.set_ylabel(metric_label(metric))
    axes[0, 0].legend()
    fig.suptitle(f"stiffness sweep: mean over {subjects} subjects with its 95 % CI")
    _save(fig, path)

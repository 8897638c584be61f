"""Tables, statistics, files and the markdown summary of a study."""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import figures
from .config import Study
from .metrics import (
    CONFIDENCE,
    CORRECTION,
    IDENTICAL_RTOL,
    MIN_SUBJECTS_FOR_STARS,
    PairedTest,
    adjust,
    all_pairs,
)
from .runner import TaskResult, nominal_reachable, trajectories

#: The tracking metrics compared with paired t-tests (Fig. 11, 12 and the same-pose error).
TRACKING_METRICS = ("torque_error", "pose_error", "same_pose_error")
#: The grasp metrics reported per condition.
GRASP_METRICS = ("delivered_energy", "true_energy", "active_fraction", "eig_min", "skew_max",
                 "torque_error", "fsr_error_j0", "fsr_error_j1")
#: The closed-cycle metrics reported per condition.
CYCLE_METRICS = ("true_energy", "delivered_energy", "torque_error", "fsr_error_j0",
                 "fsr_error_j1")


def rows(results: Sequence[TaskResult]) -> list[dict[str, Any]]:
    """One flat row per trial: the task, the subject and every metric."""
    out = []
    for r in results:
        row: dict[str, Any] = {
            "experiment": r.task.experiment, "trajectory": r.task.trajectory,
            "condition": r.task.condition, "subject": r.task.subject,
            "stiffness": r.task.stiffness}
        hand = len(r.subjects) > 1
        for f, s in enumerate(r.subjects):
            tag = f"_f{f}" if hand else ""  # per finger on a hand
            row.update({
                f"subject_L1_mm{tag}": s.L1_mm, f"subject_L2_mm{tag}": s.L2_mm,
                f"subject_K_mcp{tag}": float(s.stiffness[0]),
                f"subject_K_pip{tag}": float(s.stiffness[1]),
                f"subject_K_coupling{tag}": float(s.stiffness_matrix[0, 1]),
                f"subject_D_mcp{tag}": float(s.damping[0]),
                f"subject_D_pip{tag}": float(s.damping[1])})
        row.update(r.metrics)
        out.append(row)
    return out


def by_condition(table: list[dict[str, Any]], metric: str, **where: Any) -> dict[str,
                                                                                list[float]]:
    """metric per subject (in subject order) for each condition, among rows matching
    ``where``."""
    sel = [r for r in table if all(r[k] == v for k, v in where.items())]
    out: dict[str, list[float]] = {}
    for r in sorted(sel, key=lambda r: r["subject"]):
        out.setdefault(r["condition"], []).append(float(r[metric]))
    return out


def tests_for(table: list[dict[str, Any]], metrics: Sequence[str],
              **where: Any) -> dict[str, list[PairedTest]]:
    return {m: all_pairs(dict(by_condition(table, m, **where)), m) for m in metrics}


def _write_csv(path: Path, table: list[dict[str, Any]]) -> None:
    if not table:
        return
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)


def _identification_lines(table: list[dict[str, Any]], experiment: str,
                          conditions: Sequence[str], **where: Any) -> list[str]:
    """One line per condition with a K_st estimator: in how many trials the estimate left
    its prior, how often it updated, and its largest excitation over the threshold."""
    stats = {m: by_condition(table, m, experiment=experiment, **where)
             for m in ("estimate_identified", "estimate_updates", "estimate_excitation")}
    lines = []
    for c in conditions:
        flags = stats["estimate_identified"].get(c, [])
        if not flags or math.isnan(flags[0]):  # no estimator in this condition
            continue
        identified = sum(f > 0 for f in flags)
        updates = np.mean(stats["estimate_updates"][c])
        excitation = stats["estimate_excitation"][c]
        unidentified = len(flags) - identified
        verdict = ("" if not unidentified else
                   " In all of them the rendering used the prior K_st: **not identified**."
                   if not identified else
                   f" In the other {unidentified} the rendering used the prior K_st all "
                   "along: **not identified**.")
        lines.append(f"- `{c}`: the K_st estimate left its prior in {identified} of "
                     f"{len(flags)} trials, updating in {100 * updates:.1f} % of its samples; "
                     f"largest excitation {min(excitation):.2g}–{max(excitation):.2g}× the "
                     f"threshold.{verdict}")
    return [*lines, ""] if lines else []


def _per_condition(table: list[dict[str, Any]], experiment: str, conditions: Sequence[str],
                   metrics: Sequence[str]) -> dict[str, dict[str, list[float]]]:
    """condition → metric → values per subject, for one experiment."""
    per_metric = {m: by_condition(table, m, experiment=experiment) for m in metrics}
    return {c: {m: per_metric[m].get(c, []) for m in metrics} for c in conditions}


#: The metrics reported per finger of a hand, with their column titles and scales.
FINGER_METRICS = (("torque_error", "torque error", 1.0), ("pose_error", "pose error", 1.0),
                  ("fsr_error", "FSR error [%]", 100.0), ("true_energy", "true net energy [mJ]",
                                                           1e3))


def _finger_lines(table: list[dict[str, Any]], experiment: str, conditions: Sequence[str],
                  fingers: int, **where: Any) -> list[str]:
    """On a hand: one table per metric, a row per condition, a column per finger and one for
    the whole hand (mean ± std over subjects)."""
    if fingers < 2:
        return []
    lines = ["Per finger (fingers are independent modules; one actuator each):", ""]
    for metric, title, scale in FINGER_METRICS:
        per = [by_condition(table, f"{metric}_f{f}", experiment=experiment, **where)
               for f in range(fingers)]
        whole = by_condition(table, metric, experiment=experiment, **where)
        lines += [f"| {title} | " + " | ".join(f"finger {f}" for f in range(fingers))
                  + " | hand |", "|---" * (fingers + 2) + "|"]
        lines += [f"| {c} | " + " | ".join(_fmt(p.get(c, []), scale) for p in per)
                  + f" | {_fmt(whole.get(c, []), scale)} |" for c in conditions]
        lines.append("")
    return lines


def _fmt(values: list[float], scale: float = 1.0, digits: int = 3) -> str:
    v = np.asarray(values) * scale
    return f"{np.mean(v):.{digits}g} ± {np.std(v, ddof=1):.{digits}g}" if v.size > 1 else (
        f"{np.mean(v):.{digits}g}")


def write(study: Study, results: Sequence[TaskResult], out: Path) -> dict[str, Any]:
    """Write metrics.csv (+ .parquet when pyarrow is installed), ttests.csv, sweep.csv,
    every figure and summary.md into ``out``. Returns what was computed (``rows``: one per
    trial, as in metrics.csv)."""
    out.mkdir(parents=True, exist_ok=True)
    table = rows(results)
    _write_csv(out / "metrics.csv", table)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.Table.from_pylist(table), out / "metrics.parquet")
    except ImportError:
        pass
    spec = study.spec
    fingers = max((len(r.subjects) for r in results), default=1)
    tests: list[PairedTest] = []
    error_figures: list[tuple[str, dict[str, dict[str, list[float]]], str, Path]] = []
    summary: dict[str, Any] = {"tests": {}, "rows": table}
    md = [f"# Study: {study.path.name}", "",
          f"Device `{study.device.name}`"
          + (f" ({fingers} fingers: per-joint columns are the first finger's, the "
             "per-finger tables follow each experiment)" if fingers > 1 else "")
          + f", {spec.subjects} subjects (seed {spec.seed}), "
          f"k = {spec.stiffness} N·m/rad, saturation {spec.force_limit_N} N, solver "
          f"{spec.solver}, {spec.rate_hz:g} Hz.", "",
          "Errors are RMS(e)/RMS(reference) over the trial (per joint and overall), not the "
          "paper's pointwise (τ − τ_d)/τ_d, which divides by zero where τ_d crosses 0. "
          "Values are mean ± standard deviation over subjects.", ""]
    if spec.grasp is not None:
        grasp = [r for r in results if r.task.experiment == "grasp"]
        conds = spec.grasp.conditions
        figures.grasp_traces(grasp, out / "grasp_traces.png")
        figures.grasp_passivity(grasp, conds, out / "grasp_passivity.png")
        figures.fsr_check(grasp, out / "fsr_check.png")
        md += ["## Virtual grasping", "",
               "| condition | net energy delivered [mJ] | true [mJ] | samples with an "
               "active R | min eig (R+Rᵀ)/2 | max ‖(R−Rᵀ)/2‖ | torque error | FSR error MCP "
               "[%] | FSR error PIP [%] |", "|---|---|---|---|---|---|---|---|---|"]
        grasp_stats = _per_condition(table, "grasp", conds, GRASP_METRICS)
        for c, vals in grasp_stats.items():
            md.append(f"| {c} | {_fmt(vals['delivered_energy'], 1e3)} | "
                      f"{_fmt(vals['true_energy'], 1e3)} | "
                      f"{_fmt(vals['active_fraction'], 100)} % | {_fmt(vals['eig_min'])} | "
                      f"{_fmt(vals['skew_max'])} | {_fmt(vals['torque_error'])} | "
                      f"{_fmt(vals['fsr_error_j0'], 100)} | {_fmt(vals['fsr_error_j1'], 100)} |")
        summary["grasp"] = grasp_stats
        energy_tests = tests_for(table, ["delivered_energy"], experiment="grasp")
        tests += energy_tests["delivered_energy"]
        md += ["", *_finger_lines(table, "grasp", conds, fingers),
               *_identification_lines(table, "grasp", conds),
               "Figures: `grasp_traces.png`, `grasp_passivity.png`, `fsr_check.png`.", ""]
    if spec.cycle is not None:
        md += ["## Closed grasp cycle", "",
               "Close onto a wall at each joint's limit, hold, open back to the start: a "
               "passive rendering returns at most what it received, so the true net energy "
               "(the simulator's actuator work) is ≤ 0 up to the sensors' error. 'observed' is "
               "the same sum from the stroke sensor and the set-point (what a passivity "
               "observer on the device sees).", "",
               "| condition | true net energy [mJ] | largest over subjects [mJ] | "
               "observed [mJ] | torque error | FSR error MCP [%] | FSR error PIP [%] |",
               "|---|---|---|---|---|---|---|"]
        cycle_stats = _per_condition(table, "cycle", spec.cycle.conditions, CYCLE_METRICS)
        for c, vals in cycle_stats.items():
            md.append(f"| {c} | {_fmt(vals['true_energy'], 1e3)} | "
                      f"{1e3 * max(vals['true_energy'], default=float('nan')):.3g} | "
                      f"{_fmt(vals['delivered_energy'], 1e3)} | {_fmt(vals['torque_error'])} | "
                      f"{_fmt(vals['fsr_error_j0'], 100)} | {_fmt(vals['fsr_error_j1'], 100)} |")
        summary["cycle"] = cycle_stats
        tests += tests_for(table, ["true_energy"], experiment="cycle")["true_energy"]
        md += ["", *_finger_lines(table, "cycle", spec.cycle.conditions, fingers),
               *_identification_lines(table, "cycle", spec.cycle.conditions)]
    if spec.tracking is not None:
        curve = nominal_reachable(study)
        paths = trajectories(study, curve)
        tracking = [r for r in results if r.task.experiment == "tracking"]
        figures.reachable(curve, paths, tracking, out / "reachable.png")
        md += ["## Trajectory tracking", ""]
        for name, (center, amplitude) in paths.items():
            dist = curve.distance(center[None, :] + amplitude[None, :] * np.sin(
                np.linspace(0, 2 * np.pi, 100))[:, None])
            md += [f"### '{name}': x_d = {np.degrees(center).round(2).tolist()}° + "
                   f"{np.degrees(amplitude).round(2).tolist()}° sin(2πt/T); largest PIP "
                   f"distance from the holdable curve {np.degrees(dist.max()):.2f}°", "",
                   "| condition | torque error | pose error | same-pose torque error | "
                   "torque MCP / PIP | pose MCP / PIP |", "|---|---|---|---|---|---|"]
            values = {m: by_condition(table, m, experiment="tracking", trajectory=name)
                      for m in TRACKING_METRICS}
            joint = {m: by_condition(table, m, experiment="tracking", trajectory=name)
                     for m in ("torque_error_j0", "torque_error_j1", "pose_error_j0",
                               "pose_error_j1")}
            for c in spec.tracking.conditions:
                md.append(f"| {c} | {_fmt(values['torque_error'][c])} | "
                          f"{_fmt(values['pose_error'][c])} | "
                          f"{_fmt(values['same_pose_error'][c])} | "
                          f"{_fmt(joint['torque_error_j0'][c])} / "
                          f"{_fmt(joint['torque_error_j1'][c])} | "
                          f"{_fmt(joint['pose_error_j0'][c])} / "
                          f"{_fmt(joint['pose_error_j1'][c])} |")
            tt = tests_for(table, TRACKING_METRICS, experiment="tracking", trajectory=name)
            for group in tt.values():
                tests += [dataclasses.replace(t, metric=f"{name}:{t.metric}") for t in group]
            # drawn once the tests are adjusted over the whole study (below)
            error_figures.append((name, values, f"tracking '{name}' ({spec.subjects} subjects)",
                                  out / f"tracking_{name}_errors.png"))
            figures.tracking_traces(tracking, name, out / f"tracking_{name}_traces.png")
            summary[f"tracking_{name}"] = values
            md += ["", _best_lines(values), "",
                   *_finger_lines(table, "tracking", spec.tracking.conditions, fingers,
                                  trajectory=name),
                   *_identification_lines(table, "tracking", spec.tracking.conditions,
                                          trajectory=name)]
        md += ["Figures: `reachable.png`, `tracking_*_errors.png` (bars: mean ± std; brackets: "
               "paired t-test, * adjusted p < 0.05, ** < 0.01, drawn from "
               f"{MIN_SUBJECTS_FOR_STARS} subjects up), `tracking_*_traces.png`.", ""]
    if spec.sweep is not None:
        sweep_rows = [r for r in table if r["experiment"] == "sweep"]
        _write_csv(out / "sweep.csv", sweep_rows)
        figures.sweep(sweep_rows, out / "sweep.png")
        md += [f"## Stiffness sweep ('{spec.sweep.trajectory}', {spec.sweep.cycles} cycle(s))",
               "", "| k [N·m/rad] | lowest torque error | lowest pose error | "
               "largest delivered energy |", "|---|---|---|---|"]
        for k in spec.sweep.stiffness:
            sel = [r for r in sweep_rows if r["stiffness"] == k]

            def best(metric: str, highest: bool = False, sel: list[dict[str, Any]] = sel) -> str:
                means = {c: float(np.mean([r[metric] for r in sel if r["condition"] == c]))
                         for c in dict.fromkeys(r["condition"] for r in sel)}
                pick = (max if highest else min)(means, key=lambda c: means[c])
                return f"{pick} ({means[pick]:.3g})"

            md.append(f"| {k:g} | {best('torque_error')} | {best('pose_error')} | "
                      f"{best('delivered_energy', highest=True)} |")
        md += ["", "Figure: `sweep.png`; every trial in `sweep.csv`.", ""]
    tests = adjust(tests)
    adjusted = {(t.metric, t.a, t.b): t for t in tests}
    for name, values, title, path in error_figures:
        tt = {m: [adjusted[(f"{name}:{m}", t.a, t.b)] for t in group]
              for m, group in tests_for(table, TRACKING_METRICS, experiment="tracking",
                                        trajectory=name).items()}
        figures.error_bars(values, tt, title, path)
    test_rows = [{"metric": t.metric, "a": t.a, "b": t.b, "mean_difference": t.mean_difference,
                  "ci95_low": t.ci_low, "ci95_high": t.ci_high, "effect_size_dz": t.effect_size,
                  "t": t.t, "p": t.p, "p_adjusted": t.p_adjusted, "subjects": t.subjects,
                  "identical": t.identical, "significance": t.stars} for t in tests]
    _write_csv(out / "ttests.csv", test_rows)
    summary["tests"] = test_rows
    tested = sum(not t.identical for t in tests)
    md += ["## Paired t-tests", "",
           f"Every pair of conditions, per metric: {tested} tests, their p-values adjusted "
           f"for multiple comparisons with {CORRECTION} over all of them "
           "(`scipy.stats.false_discovery_control`). d_z = mean(a − b) / sd(a − b) is the "
           f"effect size, with the {CONFIDENCE:.0%} confidence interval of the mean "
           f"difference. Stars (* adjusted p < 0.05, ** < 0.01) need at least "
           f"{MIN_SUBJECTS_FOR_STARS} subjects ({spec.subjects} here). Conditions whose values "
           f"agree to {IDENTICAL_RTOL:g} (relative) render the same and are listed as "
           "identical, not tested. `ttests.csv` holds every number.", "",
           "| metric | a | b | mean(a − b) [95 % CI] | d_z | p | adjusted p |",
           "|---|---|---|---|---|---|---|"]
    md += [f"| {t.metric} | {t.a} | {t.b} | " + (
           "identical | — | — | — |" if t.identical else
           f"{t.mean_difference:.3g} [{t.ci_low:.3g}, {t.ci_high:.3g}] | {t.effect_size:.2f} | "
           f"{t.p:.3g} | {t.p_adjusted:.3g}{t.stars} |") for t in tests]
    (out / "summary.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    return summary


def _best_lines(values: dict[str, dict[str, list[float]]]) -> str:
    parts = []
    for metric, by_c in values.items():
        means = {c: float(np.mean(v)) for c, v in by_c.items()}
        low, high = min(means, key=lambda c: means[c]), max(means, key=lambda c: means[c])
        parts.append(f"lowest {metric}: **{low}**, highest: {high}")
        del low, high
    return "; ".join(parts) + "."

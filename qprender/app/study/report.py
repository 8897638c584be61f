"""Tables, files and the markdown summary of a study: a
[`StudyResult`][qprender.app.study.results.StudyResult] written out, one function per section.
Nothing here computes a result (the runner did): this module formats and draws."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...outputs import atomic_path, write_csv, write_text
from . import figures
from .results import (
    CONFIDENCE,
    CORRECTION,
    CYCLE_METRICS,
    GRASP_METRICS,
    IDENTICAL_RTOL,
    MIN_SUBJECTS_FOR_STARS,
    TRACKING_METRICS,
    StudyResult,
    by_condition,
)
from .results import rows as rows  # the table of trials, re-exported where it was

if TYPE_CHECKING:
    from .config import Study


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


#: The figures a complete report may draw (the tracking ones per trajectory): a partial
#: report removes those of an earlier complete one, so the folder never mixes the two.
FIGURES = ("headline.png", "grasp_traces.png", "grasp_passivity.png", "fsr_check.png",
           "reachable.png", *(f"tracking_{name}_{kind}.png" for name in ("inside", "beyond")
                              for kind in ("errors", "traces")), "sweep.png")
#: The tables of a complete report besides metrics.csv and summary.md.
TABLES = ("metrics.parquet", "ttests.csv", "sweep.csv")
#: The files a study writes besides its figures (`write()`): a folder holding one of
#: them holds a study already, which an output check keeps without ``force``.
STUDY_FILES = ("summary.md", "metrics.csv", *TABLES)


def write_partial(study: Study, table: list[dict[str, Any]], total: int,
                  out: Path) -> None:
    """The report of a stopped study: metrics.csv of the trials that finished, and a
    summary.md that says it is partial and how to resume. The tables and figures of a
    complete report (they need every trial) are not written, and those of an earlier
    complete report in ``out`` are removed."""
    out.mkdir(parents=True, exist_ok=True)
    for name in (*TABLES, *FIGURES):
        (out / name).unlink(missing_ok=True)
    (out / "metrics.csv").unlink(missing_ok=True)
    write_csv(out / "metrics.csv", table)
    done = len(table)
    md = [f"# Study: {study.path.name} (PARTIAL: {done} of {total} trials)", "",
          f"This study was stopped before all its trials had run. `metrics.csv` holds the "
          f"{done} that finished; the statistics, the t-tests and the figures need them "
          "all, and are not here. The finished trials are kept in `trials/`: running the "
          f"same command again resumes, running only the {total - done} left.", "",
          "| experiment | condition | trials finished |", "|---|---|---|"]
    counts: dict[tuple[str, str], int] = {}
    for row in table:
        key = (row["experiment"], row["condition"])
        counts[key] = counts.get(key, 0) + 1
    md += [f"| {e} | {c} | {n} |" for (e, c), n in counts.items()]
    write_text(out / "summary.md", "\n".join(md) + "\n")


#: A section of the summary: its markdown lines, and what it adds to the returned summary.
Section = tuple[list[str], dict[str, Any]]
#: What a section hands a figure to: the figure's function and its arguments.
Draw = Callable[..., None]


def write(result: StudyResult, out: Path, jobs: int = 1) -> dict[str, Any]:
    """Write metrics.csv (+ .parquet when pyarrow is installed), ttests.csv, sweep.csv,
    every figure and summary.md into ``out``. The figures are drawn once the tables are
    written, on ``jobs`` processes (joblib) when there is more than one: they take most of
    a report's time. Returns the summary's numbers (``rows``: one per trial, as in
    metrics.csv; ``tests``: as in ttests.csv; per section, condition → metric → values per
    subject)."""
    out.mkdir(parents=True, exist_ok=True)
    table = result.table
    write_csv(out / "metrics.csv", table)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        pass
    else:
        with atomic_path(out / "metrics.parquet") as tmp:
            pq.write_table(pa.Table.from_pylist(table), tmp)
    summary: dict[str, Any] = {"tests": {}, "rows": table}
    md = _heading(result)
    drawings: list[tuple[Callable[..., None], tuple[Any, ...]]] = []

    def draw(figure: Callable[..., None], *args: Any) -> None:
        drawings.append((figure, args))

    for section in (_grasp, _cycle, _tracking, _sweep, _tests):
        lines, numbers = section(result, out, draw)
        md += lines
        summary.update(numbers)
    write_text(out / "summary.md", "\n".join(md) + "\n")
    _draw_all(drawings, jobs)
    return summary


def _draw_all(drawings: list[tuple[Callable[..., None], tuple[Any, ...]]], jobs: int) -> None:
    """Each figure, in this process or over ``jobs`` (joblib's processes, the trials'
    own when they are still up)."""
    if jobs == 1 or len(drawings) < 2:
        for figure, args in drawings:
            figure(*args)
        return
    from joblib import Parallel, delayed

    Parallel(n_jobs=min(jobs, len(drawings)))(delayed(figure)(*args)
                                              for figure, args in drawings)


def _heading(result: StudyResult) -> list[str]:
    study, spec, fingers = result.study, result.study.spec, result.fingers
    return [f"# Study: {study.path.name}", "",
            f"Device `{study.device.name}`"
            + (f" ({fingers} fingers: per-joint columns are the first finger's, the "
               "per-finger tables follow each experiment)" if fingers > 1 else "")
            + f", {spec.subjects} subjects (seed {spec.seed}), "
            f"k = {spec.stiffness} N·m/rad, saturation {spec.force_limit_N} N, solver "
            f"{spec.solver}, {spec.rate_hz:g} Hz.", "",
            "Errors are RMS(e)/RMS(reference) over the trial (per joint and overall), not the "
            "paper's pointwise (τ − τ_d)/τ_d, which divides by zero where τ_d crosses 0. "
            "Values are mean ± standard deviation over subjects.", ""]


def _grasp(result: StudyResult, out: Path, draw: Draw) -> Section:
    spec, table = result.study.spec, result.table
    if spec.grasp is None:
        return [], {}
    grasp = result.of("grasp")
    conds = spec.grasp.conditions
    draw(figures.grasp_traces, grasp, out / "grasp_traces.png")
    draw(figures.grasp_passivity, grasp, conds, result.lookup("grasp"),
         out / "grasp_passivity.png")
    draw(figures.fsr_check, grasp, out / "fsr_check.png")
    md = ["## Virtual grasping", "",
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
    md += ["", *_finger_lines(table, "grasp", conds, result.fingers),
           *_identification_lines(table, "grasp", conds),
           "Figures: `grasp_traces.png`, `grasp_passivity.png`, `fsr_check.png`.", ""]
    return md, {"grasp": grasp_stats}


def _cycle(result: StudyResult, out: Path, draw: Draw) -> Section:
    spec, table = result.study.spec, result.table
    if spec.cycle is None:
        return [], {}
    md = ["## Closed grasp cycle", "",
          "Close onto a wall at each joint's limit, hold, open back to the start: a "
          "passive rendering returns at most what it received, so the true net energy "
          "(the simulator's actuator work) is ≤ 0 up to the sensors' error. 'observed' is "
          "the same sum from the stroke sensor and the set-point (what a passivity "
          "observer on the device sees). 'p (net > 0)' is a one-sample t-test of the true "
          "net energy against 0, one-sided (mean > 0: the rendering gave more than it "
          "received), not adjusted.", "",
          "| condition | true net energy [mJ] | p (net > 0) | largest over subjects [mJ] | "
          "observed [mJ] | torque error | FSR error MCP [%] | FSR error PIP [%] |",
          "|---|---|---|---|---|---|---|---|"]
    cycle_stats = _per_condition(table, "cycle", spec.cycle.conditions, CYCLE_METRICS)
    above = {t.condition: t for t in result.above_zero}
    for c, vals in cycle_stats.items():
        p = above[c].p if c in above else float("nan")
        md.append(f"| {c} | {_fmt(vals['true_energy'], 1e3)} | {p:.2g} | "
                  f"{1e3 * max(vals['true_energy'], default=float('nan')):.3g} | "
                  f"{_fmt(vals['delivered_energy'], 1e3)} | {_fmt(vals['torque_error'])} | "
                  f"{_fmt(vals['fsr_error_j0'], 100)} | {_fmt(vals['fsr_error_j1'], 100)} |")
    md += ["", *_finger_lines(table, "cycle", spec.cycle.conditions, result.fingers),
           *_identification_lines(table, "cycle", spec.cycle.conditions)]
    return md, {"cycle": cycle_stats}


def _tracking(result: StudyResult, out: Path, draw: Draw) -> Section:
    spec, table = result.study.spec, result.table
    if spec.tracking is None or result.reachable is None:
        return [], {}
    tracking = result.of("tracking")
    draw(figures.reachable, result.reachable, result.trajectories, tracking,
         out / "reachable.png")
    md = ["## Trajectory tracking", ""]
    numbers: dict[str, Any] = {}
    headline_values: dict[str, dict[str, dict[str, list[float]]]] = {}
    headline_tests: dict[str, dict[str, list[Any]]] = {}
    headline_intervals: dict[str, Any] = {}
    for name, path in result.trajectories.items():
        md += [f"### '{name}': x_d = {np.degrees(path.center).round(2).tolist()}° + "
               f"{np.degrees(path.amplitude).round(2).tolist()}° sin(2πt/T); largest PIP "
               f"distance from the holdable curve {np.degrees(path.max_distance):.2f}°", "",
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
        tests = {m: result.tests_of(f"{name}:{m}") for m in TRACKING_METRICS}
        headline_values[name], headline_tests[name] = values, tests
        headline_intervals[name] = interval = result.lookup("tracking", name)
        draw(figures.error_bars, values, tests, interval,
             f"tracking '{name}' ({spec.subjects} subjects)",
             out / f"tracking_{name}_errors.png")
        draw(figures.tracking_traces, tracking, name, out / f"tracking_{name}_traces.png")
        numbers[f"tracking_{name}"] = values
        md += ["", _best_lines(values), "",
               *_finger_lines(table, "tracking", spec.tracking.conditions, result.fingers,
                              trajectory=name),
               *_identification_lines(table, "tracking", spec.tracking.conditions,
                                      trajectory=name)]
    reference = spec.tracking.conditions[0]
    draw(figures.headline, headline_values, headline_tests, headline_intervals, reference,
         f"{result.study.path.name}: tracking, {spec.subjects} subjects, "
         f"k = {spec.stiffness:g} N·m/rad, solver {spec.solver}", out / "headline.png")
    md += ["Figures: `headline.png` (each condition's torque and pose error, every subject "
           f"and the mean's 95 % CI, and the paired difference from {reference} with its "
           "adjusted p), `reachable.png`, `tracking_*_errors.png` (dots: subjects; "
           "diamonds: mean with its 95 % CI; brackets: paired t-test, * adjusted p < 0.05, "
           f"** < 0.01, drawn from {MIN_SUBJECTS_FOR_STARS} subjects up), "
           "`tracking_*_traces.png`.", ""]
    return md, numbers


def _sweep(result: StudyResult, out: Path, draw: Draw) -> Section:
    spec = result.study.spec
    if spec.sweep is None:
        return [], {}
    sweep_rows = [r for r in result.table if r["experiment"] == "sweep"]
    write_csv(out / "sweep.csv", sweep_rows)
    draw(figures.sweep, sweep_rows, result.lookup("sweep", spec.sweep.trajectory),
         out / "sweep.png")
    md = [f"## Stiffness sweep ('{spec.sweep.trajectory}', {spec.sweep.cycles} cycle(s))",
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
    return md, {}


def _tests(result: StudyResult, out: Path, draw: Draw) -> Section:
    tests, spec = result.tests, result.study.spec
    test_rows = [{"metric": t.metric, "a": t.a, "b": t.b, "mean_difference": t.mean_difference,
                  "ci95_low": t.ci_low, "ci95_high": t.ci_high, "effect_size_dz": t.effect_size,
                  "t": t.t, "p": t.p, "p_adjusted": t.p_adjusted, "subjects": t.subjects,
                  "identical": t.identical, "significance": t.stars} for t in tests]
    write_csv(out / "ttests.csv", test_rows)
    tested = sum(not t.identical for t in tests)
    md = ["## Paired t-tests", "",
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
    return md, {"tests": test_rows}


def _best_lines(values: dict[str, dict[str, list[float]]]) -> str:
    parts = []
    for metric, by_c in values.items():
        means = {c: float(np.mean(v)) for c, v in by_c.items()}
        low, high = min(means, key=lambda c: means[c]), max(means, key=lambda c: means[c])
        parts.append(f"lowest {metric}: **{low}**, highest: {high}")
        del low, high
    return "; ".join(parts) + "."

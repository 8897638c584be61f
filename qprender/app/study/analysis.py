"""The study's statistics from its table of trials: every paired t-test, adjusted over the
whole study (computed once, by the runner, before anything is reported)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from .config import Study
from .metrics import adjust, all_pairs, mean_ci
from .results import (
    INTERVAL_METRICS,
    TRACKING_METRICS,
    Interval,
    IntervalKey,
    OneSampleTest,
    PairedTest,
    by_condition,
)


def tests_for(table: list[dict[str, Any]], metrics: Sequence[str],
              **where: Any) -> dict[str, list[PairedTest]]:
    """metric → a paired test for every pair of conditions, over the rows matching
    ``where`` (not adjusted)."""
    return {m: all_pairs(dict(by_condition(table, m, **where)), m) for m in metrics}


def study_tests(study: Study, table: list[dict[str, Any]],
                trajectories: Sequence[str]) -> list[PairedTest]:
    """Every paired test of the study, in report order (the grasp's delivered energy, the
    closed cycle's true energy, then per tracking trajectory each of
    [`TRACKING_METRICS`][qprender.app.study.results.TRACKING_METRICS], named
    ``<trajectory>:<metric>``),
    their p-values adjusted for multiple comparisons over all of them."""
    spec = study.spec
    tests: list[PairedTest] = []
    if spec.grasp is not None:
        tests += tests_for(table, ["delivered_energy"], experiment="grasp")["delivered_energy"]
    if spec.cycle is not None:
        tests += tests_for(table, ["true_energy"], experiment="cycle")["true_energy"]
    if spec.tracking is not None:
        for name in trajectories:
            tt = tests_for(table, TRACKING_METRICS, experiment="tracking", trajectory=name)
            for group in tt.values():
                tests += [dataclasses.replace(t, metric=f"{name}:{t.metric}") for t in group]
    return adjust(tests)


def study_intervals(table: list[dict[str, Any]]) -> dict[IntervalKey, Interval]:
    """Each condition's mean over subjects with its confidence interval
    ([`mean_ci`][qprender.app.study.metrics.mean_ci]), of every
    [`INTERVAL_METRICS`][qprender.app.study.results.INTERVAL_METRICS] metric, per
    experiment, trajectory and stiffness."""
    groups: dict[tuple[str, str, float, str], list[dict[str, Any]]] = {}
    for row in table:
        key = (row["experiment"], row["trajectory"] or "", float(row["stiffness"]),
               row["condition"])
        groups.setdefault(key, []).append(row)
    out: dict[IntervalKey, Interval] = {}
    for (experiment, trajectory, stiffness, condition), rows in groups.items():
        for metric in INTERVAL_METRICS:
            if metric in rows[0]:
                mean, low, high = mean_ci([float(r[metric]) for r in rows])
                out[(experiment, trajectory, stiffness, metric, condition)] = Interval(
                    mean, low, high)
    return out


def above_zero(table: list[dict[str, Any]], experiment: str = "cycle",
               metric: str = "true_energy") -> list[OneSampleTest]:
    """Each condition's per-subject ``metric`` of ``experiment`` tested against 0, one-sided
    (``scipy.stats.ttest_1samp``, alternative mean > 0), in table order."""
    from scipy import stats

    values = by_condition(table, metric, experiment=experiment)
    out = []
    for condition, v in values.items():
        mean, low, high = mean_ci(v)
        nan = float("nan")
        spread = len(v) > 1 and max(v) > min(v)
        res = stats.ttest_1samp(v, 0.0, alternative="greater") if spread else None
        out.append(OneSampleTest(experiment, metric, condition, mean, low, high,
                                 nan if res is None else float(res.statistic),
                                 nan if res is None else float(res.pvalue), len(v)))
    return out

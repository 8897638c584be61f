"""The study's statistics from its table of trials: every paired t-test, adjusted over the
whole study (computed once, by the runner, before anything is reported)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from .config import Study
from .metrics import adjust, all_pairs
from .results import TRACKING_METRICS, PairedTest, by_condition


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

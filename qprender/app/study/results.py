"""What a study computed, as data: its trials, their traces and metrics, the tracking
trajectories, the reachable curve and the paired tests (`StudyResult`).

The runner ([`runner`][qprender.app.study.runner]) computes a `StudyResult`; the report
and the figures ([`report`][qprender.app.study.report], [`figures`][qprender.app.study.figures])
read one and compute nothing of their own (``tests/test_layers.py`` holds that).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ...arrays import FloatArray

if TYPE_CHECKING:
    from .config import Study
    from .subjects import Subject

#: The subject whose traces are kept for the figures.
TRACED_SUBJECT = 0


@dataclass(frozen=True)
class Task:
    """One trial: experiment (``grasp``, ``cycle``, ``tracking``, ``sweep``), trajectory
    (tracking and sweep: ``inside`` or ``beyond``), condition, subject index, rendering
    stiffness."""

    experiment: str
    trajectory: str
    condition: str
    subject: int
    stiffness: float

    @property
    def keep_trace(self) -> bool:
        return self.subject == TRACED_SUBJECT and self.experiment != "sweep"


@dataclass
class TaskResult:
    """A trial's task, its subject (one `Subject` per finger module), its metrics
    and, for the traced subject, its trace."""

    task: Task
    subjects: tuple[Subject, ...]
    metrics: dict[str, float]
    trace: Trace | None

    @property
    def subject(self) -> Subject:
        """The subject's first finger (the only one on a one-finger device)."""
        return self.subjects[0]



@dataclass
class Trace:
    """Per-step arrays of one trial (rows are control steps); ``eig_*``, ``skew`` and
    ``active`` (the rendered stiffness's symmetric part has a negative eigenvalue) are
    sampled at steps ``eig_steps``. ``x`` is the pose the controller reconstructed from its
    sensors (quantised: 0.35–1.1° in the PIP), ``x_true`` the simulated finger's own pose;
    pose errors use ``x_true``."""

    t: FloatArray
    x: FloatArray
    x_true: FloatArray
    x_d: FloatArray
    x_proxy: FloatArray
    gamma_d: FloatArray
    gamma_star: FloatArray
    gamma_cmd: FloatArray
    gamma_act: FloatArray
    gamma_best: FloatArray
    gamma_pads: FloatArray
    force: FloatArray
    q_a: FloatArray
    tank: FloatArray
    eig_steps: FloatArray
    eig_min: FloatArray
    eig_max: FloatArray
    skew: FloatArray
    active: FloatArray
    delivered_energy: float
    #: the work the actuators did on the simulated finger (ground truth, every substep) [J]
    true_energy: float
    #: per actuator: the observed (force set-point × sensed stroke) and the true work [J]
    delivered_works: FloatArray = field(default_factory=lambda: np.zeros(0))
    true_works: FloatArray = field(default_factory=lambda: np.zeros(0))
    statuses: dict[str, int] = field(default_factory=dict)
    #: the K_st estimator's report (``identification()``), for conditions with one
    estimator: dict[str, float] = field(default_factory=dict)
    #: the cumulative energy the actuators delivered, per step [J] (the observed
    #: force set-point × sensed stroke, summed: ``delivered_energy`` is its last value)
    energy: FloatArray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class ReachableSet:
    """The curve of holdable poses, sampled along the first joint.

    Attributes:
        x: poses on the curve, shape (k, 2) [rad], ordered by the first joint.
        force: the actuator force that holds each pose [N].
        within_limit: whether that force is within the actuator limit.
    """

    x: FloatArray
    force: FloatArray
    within_limit: np.ndarray

    def second_joint(self, x1: FloatArray | float) -> FloatArray:
        """The curve's second-joint angle at first-joint angles ``x1`` (interpolated) [rad]."""
        ok = self.within_limit
        return np.asarray(np.interp(x1, self.x[ok, 0], self.x[ok, 1]), dtype=np.float64)

    def distance(self, poses: FloatArray) -> FloatArray:
        """For each pose (rows), its second-joint distance from the curve [rad]."""
        p = np.atleast_2d(poses)
        return np.asarray(np.abs(p[:, 1] - self.second_joint(p[:, 0])), dtype=np.float64)


#: Significance stars are drawn only from this many subjects up: with fewer, a p-value
#: rests on too few differences to mark anything.
MIN_SUBJECTS_FOR_STARS = 5
#: Two conditions whose per-subject values agree to this (relative) render the same: they
#: are flagged as identical and not tested (a t-test on differences of 1e-15 is noise).
IDENTICAL_RTOL = 1e-9
#: The level of the confidence interval of the mean difference.
CONFIDENCE = 0.95
#: How the p-values of a study are adjusted for multiple comparisons (see `adjust()`).
CORRECTION = "Benjamini–Hochberg (false discovery rate)"


@dataclass(frozen=True)
class PairedTest:
    """A paired t-test between two conditions over subjects.

    Attributes:
        mean_difference: mean over subjects of a − b.
        t, p: the statistic and its two-sided p-value (NaN when ``identical``).
        effect_size: Cohen's d_z, mean(a − b) / sd(a − b) (NaN when identical).
        ci_low, ci_high: the `CONFIDENCE` interval of the mean difference.
        p_adjusted: p adjusted over the test's family (`adjust()`); equal to p for a
            test on its own.
        identical: the two conditions' values agree to `IDENTICAL_RTOL`: no test.
    """

    a: str
    b: str
    metric: str
    mean_difference: float
    t: float
    p: float
    subjects: int
    effect_size: float = float("nan")
    ci_low: float = float("nan")
    ci_high: float = float("nan")
    p_adjusted: float = float("nan")
    identical: bool = False

    @property
    def stars(self) -> str:
        """``**`` for an adjusted p < 0.01, ``*`` for < 0.05, else empty; always empty for
        identical conditions and below `MIN_SUBJECTS_FOR_STARS` subjects."""
        if self.identical or self.subjects < MIN_SUBJECTS_FOR_STARS:
            return ""
        p = self.p_adjusted
        return "**" if p < 0.01 else "*" if p < 0.05 else ""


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


@dataclass(frozen=True)
class Trajectory:
    """A tracking trajectory x_d = center + amplitude · sin(2πt/T) [rad], and its largest
    second-joint distance from the nominal subject's holdable curve [rad]."""

    center: FloatArray
    amplitude: FloatArray
    max_distance: float


@dataclass(frozen=True)
class Interval:
    """A mean over subjects and its `CONFIDENCE` interval (Student's t)."""

    mean: float
    low: float
    high: float


@dataclass(frozen=True)
class OneSampleTest:
    """A one-sample t-test of a condition's per-subject values against 0, one-sided: is
    the mean above 0 (the closed cycle's net energy: a passive rendering's is ≤ 0)?

    Attributes:
        mean, ci_low, ci_high: the mean and its two-sided `CONFIDENCE` interval.
        p: the one-sided p-value of mean > 0 (NaN for fewer than 2 subjects or no
            spread).
    """

    experiment: str
    metric: str
    condition: str
    mean: float
    ci_low: float
    ci_high: float
    t: float
    p: float
    subjects: int


#: What an interval is of: (experiment, trajectory, stiffness, metric, condition); the
#: trajectory is "" outside tracking and the sweep.
IntervalKey = tuple[str, str, float, str, str]
#: The metrics whose per-condition intervals a study computes (its figures draw them).
INTERVAL_METRICS = ("torque_error", "pose_error", "same_pose_error", "delivered_energy",
                    "true_energy")


@dataclass(frozen=True)
class IntervalLookup:
    """The intervals of one experiment and trajectory, looked up by (metric, condition[,
    stiffness]): what a figure is handed (small, and sent to a drawing process whole)."""

    intervals: dict[IntervalKey, Interval]
    experiment: str
    trajectory: str
    stiffness: float

    def __call__(self, metric: str, condition: str, stiffness: float | None = None
                 ) -> Interval:
        k = self.stiffness if stiffness is None else float(stiffness)
        return self.intervals[(self.experiment, self.trajectory, k, metric, condition)]


@dataclass
class StudyResult:
    """Everything a study computed.

    Attributes:
        study: the study that was run.
        trials: every trial's result, in task order.
        table: one flat row per trial (the task, the subject, every metric): metrics.csv.
        trajectories: the tracking trajectories by name (``inside``, ``beyond``); empty
            without tracking.
        reachable: the nominal subject's holdable curve (with tracking), else ``None``.
        tests: every paired t-test of the study, adjusted for multiple comparisons over
            all of them, in report order (tracking tests are named ``<trajectory>:<metric>``).
        intervals: each condition's mean over subjects with its confidence interval, of
            every `INTERVAL_METRICS` metric, per experiment, trajectory and stiffness.
        above_zero: the closed cycle's true net energy of each condition tested against
            0 (`OneSampleTest`).
    """

    study: Study
    trials: list[TaskResult]
    table: list[dict[str, Any]]
    trajectories: dict[str, Trajectory]
    reachable: ReachableSet | None
    tests: list[PairedTest]
    intervals: dict[IntervalKey, Interval] = field(default_factory=dict)
    above_zero: list[OneSampleTest] = field(default_factory=list)

    def interval(self, experiment: str, metric: str, condition: str, trajectory: str = "",
                 stiffness: float | None = None) -> Interval:
        """The interval of a condition's metric (at the study's stiffness unless given)."""
        return self.lookup(experiment, trajectory)(metric, condition, stiffness)

    def lookup(self, experiment: str, trajectory: str = "") -> IntervalLookup:
        """The intervals of one experiment and trajectory (at the study's stiffness unless
        a lookup names another)."""
        return IntervalLookup({k: v for k, v in self.intervals.items()
                               if k[0] == experiment and k[1] == trajectory},
                              experiment, trajectory, float(self.study.spec.stiffness))

    @property
    def fingers(self) -> int:
        """Finger modules of the device (1, or 5 on the hand)."""
        return max((len(r.subjects) for r in self.trials), default=1)

    def of(self, experiment: str) -> list[TaskResult]:
        """The trials of one experiment, in task order."""
        return [r for r in self.trials if r.task.experiment == experiment]

    def tests_of(self, metric: str) -> list[PairedTest]:
        """The (adjusted) tests of one metric, in report order."""
        return [t for t in self.tests if t.metric == metric]

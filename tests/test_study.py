"""The study: metrics on hand-computed traces, the t-test wrapper against scipy, the
same-pose error of ForceSpace, the reachable curve, seeding, joblib and dask giving the same
numbers, and the whole `qprender study` on a small configuration."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from typer.testing import CliRunner

import qprender as qr
from qprender.app.cli import app
from qprender.app.study import load_study, paired_t, reachable_set, rms_ratio, run_tasks, tasks
from qprender.app.study.experiment import finger_modules
from qprender.app.study.metrics import adjust, all_pairs
from qprender.app.study.runner import Task, run_task, trajectories
from qprender.app.study.subjects import Population, sample_hand, sample_subject, sample_subjects
from qprender.sim import FingerModel

from .helpers import ROOT

CONFIGS = ROOT / "devices" / "index_finger" / "configs"
DEVICE = ROOT / "devices" / "index_finger" / "device.yaml"
runner = CliRunner()


def tiny_study(tmp_path: Path, extra: str = "") -> Path:
    """Tracking only, two conditions, two subjects, one 1 s cycle: 8 short trials."""
    path = tmp_path / "study-tiny.yaml"
    path.write_text(f"""device: {DEVICE}
subjects: 2
grasp: null
cycle: null
sweep: null
tracking:
  conditions: [force_space, operational_space_rls]
  period: 1.0
  cycles: 1
{extra}""")
    return path


# --- metrics -----------------------------------------------------------------------------

def test_rms_ratio_on_a_hand_computed_trace() -> None:
    error = np.array([[1.0, 0.0], [-1.0, 0.0]])
    reference = np.array([[2.0, 1.0], [2.0, -1.0]])
    per_joint, overall = rms_ratio(error, reference)
    # per joint: RMS(e) = (1, 0), RMS(ref) = (2, 1); overall sqrt(2/4) / sqrt(10/4)
    assert per_joint == pytest.approx([0.5, 0.0], abs=1e-15)
    assert overall == pytest.approx(math.sqrt(0.5 / 2.5), rel=1e-15)


def test_a_reference_of_round_off_has_no_ratio() -> None:
    """A reference that is zero but for round-off (1e-17 N·m: a proxy torque before any
    contact) gives NaN, not a ratio of 1e14 that measures the round-off (seen: two engines'
    fsr_error of 1.5e14 and 7.9e14 for the same trial); a small real one keeps its ratio."""
    rng = np.random.default_rng(0)
    error = rng.normal(0.0, 1e-3, (200, 3))
    reference = np.column_stack((rng.normal(0.0, 0.05, 200), rng.normal(0.0, 1e-17, 200),
                                 rng.normal(0.0, 1e-4, 200)))
    per_joint, overall = rms_ratio(error, reference)
    assert np.isnan(per_joint[1]) and np.isfinite(per_joint[[0, 2]]).all()
    assert np.isfinite(overall)
    alone, whole = rms_ratio(error[:, 1:2], reference[:, 1:2])  # a finger of round-off
    assert np.isnan(alone[0]) and np.isnan(whole)


def test_rms_ratio_of_a_zero_reference_is_nan_not_inf() -> None:
    per_joint, overall = rms_ratio([[1.0, 1.0], [1.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]])
    assert math.isnan(per_joint[0]) and per_joint[1] == 1.0
    assert overall == pytest.approx(math.sqrt(2.0 / 1.0))
    _, none = rms_ratio([[1.0]], [[0.0]])
    assert math.isnan(none)
    with pytest.raises(ValueError, match="shapes differ"):
        rms_ratio([[1.0, 2.0]], [[1.0]])


def test_paired_t_matches_scipy_and_the_formula() -> None:
    a = np.array([0.82, 0.91, 0.77, 0.95, 0.88, 0.79, 0.86, 0.90])
    b = np.array([0.80, 0.85, 0.75, 0.90, 0.86, 0.80, 0.81, 0.84])
    test = paired_t(a, b, "fs", "os", "torque_error")
    ref = stats.ttest_rel(a, b)
    assert test.t == pytest.approx(float(ref.statistic), rel=1e-12)
    assert test.p == pytest.approx(float(ref.pvalue), rel=1e-12)
    d = a - b  # t = mean(d) / (sd(d)/√n)
    assert test.t == pytest.approx(d.mean() / (d.std(ddof=1) / math.sqrt(d.size)), rel=1e-12)
    assert test.mean_difference == pytest.approx(d.mean())
    assert test.subjects == 8 and test.stars == ("**" if test.p < 0.01 else "*")
    with pytest.raises(ValueError, match="equal-length"):
        paired_t([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="≥ 2 subjects"):
        paired_t([1.0], [1.0])
    pairs = all_pairs({"a": a, "b": b, "c": a * 1.1}, "m")
    assert [(t.a, t.b) for t in pairs] == [("a", "b"), ("a", "c"), ("b", "c")]


# --- subjects, reachable set ---------------------------------------------------------------

def test_subjects_are_seeded_per_index_and_within_the_ranges() -> None:
    pop = Population()
    eight = sample_subjects(pop, 8, seed=3)
    assert [s.index for s in eight] == list(range(8))
    again = sample_subject(pop, 3, 5)
    assert np.array_equal(again.stiffness, eight[5].stiffness) and again.seed == eight[5].seed
    assert sample_subjects(pop, 2, seed=3)[1].L1_mm == eight[1].L1_mm  # count-independent
    assert sample_subject(pop, 4, 5).L1_mm != eight[5].L1_mm
    for s in eight:
        assert np.all((s.stiffness >= 0.03) & (s.stiffness <= 0.05))
        assert np.all((s.damping >= 0.002) & (s.damping <= 0.01))
        assert 42.0 <= s.L1_mm <= 48.0 and 22.0 <= s.L2_mm <= 28.0


def test_the_reachable_curve_is_where_the_passive_joint_carries_no_torque() -> None:
    kin = qr.load_device(DEVICE).kinematics
    lo, hi = kin.x_range
    finger = FingerModel.default(2, lo, hi)
    K = np.array([0.03, 0.05])
    curve = reachable_set(kin, K, finger.rest, 25.0)
    assert curve.x.shape[0] > 40 and curve.within_limit.all()
    for x in curve.x[::5]:
        J = kin.jacobian(kin.inverse(x), x)
        gamma = K * (x - finger.rest)
        # J_pᵀ K_f (x − x₀) = 0 to the root finder's tolerance, relative to the torque
        assert abs(J[:, 1] @ gamma) <= 1e-7 * np.abs(J[:, 1]).sum() * max(
            np.abs(gamma).max(), 1e-9)
    # the rest pose holds with zero force and lies on the curve
    assert curve.second_joint(finger.rest[0]) == pytest.approx(finger.rest[1], abs=1e-6)
    assert curve.distance(finger.rest)[0] < 1e-6


# --- trials ------------------------------------------------------------------------------

def test_force_space_same_pose_error_is_zero_by_construction(tmp_path: Path) -> None:
    study = load_study(tiny_study(tmp_path))
    centers = trajectories(study)
    result = run_task(study, Task("tracking", "inside", "force_space", 0, 0.5), centers)
    assert result.metrics["same_pose_error"] <= 1e-12
    assert result.metrics["fallbacks"] == 0
    other = run_task(study, Task("tracking", "inside", "actuator_space", 0, 0.5), centers)
    assert other.metrics["same_pose_error"] > 1e-3  # the metric can tell strategies apart


def test_the_inside_trajectory_stays_on_the_holdable_curve(tmp_path: Path) -> None:
    from qprender.app.study.runner import nominal_reachable

    study = load_study(tiny_study(tmp_path))
    curve = nominal_reachable(study)
    center, amplitude = trajectories(study)["inside"]
    phase = np.linspace(0, 2 * np.pi, 50)[:, None]
    assert np.degrees(curve.distance(center + amplitude * np.sin(phase)).max()) < 0.5
    beyond = trajectories(study)["beyond"]
    assert np.degrees(curve.distance(beyond[0] + beyond[1] * np.sin(phase)).max()) > 10


def test_same_seed_different_jobs_gives_identical_numbers(tmp_path: Path) -> None:
    study = load_study(tiny_study(tmp_path))
    todo = tasks(study)
    assert len(todo) == 8
    one = run_tasks(study, todo, jobs=1)
    two = run_tasks(study, todo, jobs=2)
    assert [r.task for r in one] == [r.task for r in two] == todo
    for a, b in zip(one, two, strict=True):
        assert a.metrics.keys() == b.metrics.keys()
        for key in a.metrics:
            assert a.metrics[key] == b.metrics[key] or (
                math.isnan(a.metrics[key]) and math.isnan(b.metrics[key])), key


def test_the_dask_backend_on_a_local_cluster_gives_the_joblib_numbers(tmp_path: Path) -> None:
    study = load_study(tiny_study(tmp_path))
    todo = tasks(study)[:4]
    local = run_tasks(study, todo, jobs=1)
    dask = run_tasks(study, todo, jobs=2, backend="dask")
    for a, b in zip(local, dask, strict=True):
        assert a.task == b.task
        assert {k: v for k, v in a.metrics.items() if not math.isnan(v)} == {
            k: v for k, v in b.metrics.items() if not math.isnan(v)}


# --- the command -------------------------------------------------------------------------

def test_qprender_study_produces_every_table_and_figure(study_quick: Path) -> None:
    out = study_quick  # `qprender study study-quick.yaml --jobs 2` (tests/conftest.py)
    for name in ("metrics.csv", "metrics.parquet", "ttests.csv", "sweep.csv", "summary.md",
                 "grasp_traces.png", "grasp_passivity.png", "fsr_check.png", "reachable.png",
                 "tracking_inside_errors.png", "tracking_beyond_errors.png",
                 "tracking_inside_traces.png", "tracking_beyond_traces.png", "sweep.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    with (out / "metrics.csv").open() as fh:
        table = list(csv.DictReader(fh))
    study = load_study(CONFIGS / "study-quick.yaml")
    assert len(table) == len(tasks(study)) == 6 * 2 + 6 * 2 + 6 * 2 * 2 + 2 * 4 * 2
    assert {r["experiment"] for r in table} == {"grasp", "cycle", "tracking", "sweep"}
    for r in table:  # every trial ran its controller on solver answers only
        assert float(r["fallbacks"]) == 0.0
        assert math.isfinite(float(r["delivered_energy"]))
        assert math.isfinite(float(r["true_energy"]))
    summary = (out / "summary.md").read_text()
    for heading in ("## Virtual grasping", "## Closed grasp cycle", "## Trajectory tracking",
                    "## Stiffness sweep", "## Paired t-tests"):
        assert heading in summary
    with (out / "ttests.csv").open() as fh:
        t_rows = list(csv.DictReader(fh))
    # grasp and cycle energy over 6 conditions, 3 metrics × 2 trajectories over 6 conditions
    assert len(t_rows) == 15 + 15 + 2 * 3 * 15
    for r in t_rows:  # 2 subjects: adjusted p-values, effect sizes, but no stars
        assert r["significance"] == ""
        if r["identical"] == "False":
            assert float(r["p_adjusted"]) >= float(r["p"])
            assert float(r["ci95_low"]) <= float(r["mean_difference"]) <= float(r["ci95_high"])
    assert "Benjamini–Hochberg" in summary and "adjusted p" in summary
    # the estimator's identification, per condition with one, in each experiment
    assert "`operational_space_rls`: the K_st estimate left its prior in" in summary
    rls = [r for r in table if r["condition"].startswith("operational_space_rls")]
    assert rls and all(r["estimate_identified"] in ("0.0", "1.0") for r in rls)
    assert all(r["estimate_identified"] == "nan" for r in table
               if r["condition"] == "force_space")


def test_the_full_study_config_validates() -> None:
    result = runner.invoke(app, ["validate", str(CONFIGS / "study.yaml")])
    assert result.exit_code == 0, result.output
    assert "8 subjects, 352 trials" in result.output.replace("\n", " ")


@pytest.mark.parametrize(("extra", "field"), [
    ("  bogus: 1\n", "tracking.bogus"),
    ("seed: -1\n", "seed"),
    ("solver: nope\n", "solver"),
])
def test_a_bad_study_config_names_the_field(tmp_path: Path, extra: str, field: str) -> None:
    path = tiny_study(tmp_path, extra)
    result = runner.invoke(app, ["study", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert field in result.output and "Traceback" not in result.output


def test_an_unknown_condition_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "study-bad.yaml"
    path.write_text(f"device: {DEVICE}\ngrasp:\n  conditions: [force_space, nope]\n")
    result = runner.invoke(app, ["study", str(path)])
    assert result.exit_code == 2 and "grasp.conditions.1" in result.output


def test_the_study_simulates_surrogate_fingers_only() -> None:
    from qprender.kinematics import Hand

    from .constant_kinematics import ConstantJacobian

    kin = ConstantJacobian(np.array([[1.0, 0.0], [0.5, 1.0]]), m=1)
    with pytest.raises(qr.ConfigurationError, match="surrogate fingers"):
        finger_modules(kin)
    with pytest.raises(qr.ConfigurationError, match="surrogate fingers"):
        finger_modules(Hand([kin]))
    device = qr.load_device("hand")
    assert len(finger_modules(device.kinematics)) == 5


@pytest.mark.parametrize(("population", "message"), [
    ("{coupling: [0.5, 1.0]}", "population.coupling"),
    ("{coupling: [0.5, 0.2]}", "population.coupling"),
    ("{pip_ratio: [3.0, 2.0]}", "population.pip_ratio"),
    ("{pip_ratio: [0.0, 2.0]}", "population.pip_ratio.0"),
])
def test_a_bad_population_names_its_field(tmp_path: Path, population: str,
                                          message: str) -> None:
    path = tiny_study(tmp_path, f"population: {population}\n")
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2 and message in result.output, result.output


def test_a_default_population_draws_the_subjects_it_always_drew() -> None:
    """pip_ratio and coupling are drawn after every earlier draw: a population without them
    gives, bit for bit, the subjects of the draw order stated here."""
    for index in range(4):
        rng = np.random.default_rng([3, index])
        stiffness = rng.uniform(0.03, 0.05, 2)
        damping = rng.uniform(0.002, 0.01, 2)
        L1, L2 = rng.uniform(42.0, 48.0), rng.uniform(22.0, 28.0)
        seed = int(rng.integers(2**31))
        s = sample_subject(Population(), 3, index)
        assert np.array_equal(s.stiffness, stiffness) and np.array_equal(s.damping, damping)
        assert (s.L1_mm, s.L2_mm, s.seed, s.coupling) == (L1, L2, seed, 0.0)
        assert np.array_equal(s.stiffness_matrix, np.diag(stiffness))


def test_a_hypertonic_subject_has_a_stiffer_pip_and_a_coupled_positive_definite_k() -> None:
    pop = Population(stiffness=(0.08, 0.3), pip_ratio=(2.0, 4.0), coupling=(0.3, 0.6))
    default = sample_subject(Population(stiffness=(0.08, 0.3)), 0, 0)
    for index in range(16):
        s = sample_subject(pop, 0, index)
        K = s.stiffness_matrix
        assert 2.0 <= s.stiffness[1] / s.stiffness[0] <= 4.0
        assert 0.3 <= s.coupling <= 0.6
        assert K[0, 1] == K[1, 0] == pytest.approx(s.coupling * math.sqrt(K[0, 0] * K[1, 1]),
                                                   rel=1e-15)
        assert np.linalg.eigvalsh(K)[0] > 0
    # the MCP, the damping and the phalanges are the population's without the new terms
    s = sample_subject(pop, 0, 0)
    assert s.stiffness[0] == default.stiffness[0] and s.L1_mm == default.L1_mm
    nominal = pop.nominal()
    assert nominal.stiffness[1] == pytest.approx(3.0 * nominal.stiffness[0])
    assert nominal.coupling == pytest.approx(0.45)
    with pytest.raises(ValueError, match="coupling"):
        Population(coupling=(-1.0, 0.0))


def test_the_hand_draws_each_finger_and_its_finger_0_is_the_one_finger_subject() -> None:
    pop = Population()
    hand = sample_hand(pop, 3, 5, fingers=5)
    assert len(hand) == 5
    one = sample_subject(pop, 3, 5)
    assert np.array_equal(hand[0].stiffness, one.stiffness) and hand[0].seed == one.seed
    assert len({h.L1_mm for h in hand}) == 5  # drawn independently
    assert np.array_equal(sample_hand(pop, 3, 5, fingers=2)[1].stiffness, hand[1].stiffness)


def test_a_hand_study_reports_every_finger_and_the_whole_hand(tmp_path: Path) -> None:
    hand = ROOT / "devices" / "hand" / "device.yaml"
    path = tmp_path / "study-hand.yaml"
    path.write_text(f"""device: {hand}
subjects: 2
grasp:
  conditions: [force_space, naive]
  closing_time: 0.6
  duration: 0.8
cycle: null
sweep: null
tracking: null
""")
    out = tmp_path / "out"
    result = runner.invoke(app, ["study", str(path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    with (out / "metrics.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 4
    for r in table:
        # the hand's energy is its fingers' sum, observed and true
        for metric in ("true_energy", "delivered_energy"):
            fingers = [float(r[f"{metric}_f{f}"]) for f in range(5)]
            assert float(r[metric]) == pytest.approx(sum(fingers), rel=1e-12, abs=1e-15)
        for f in range(5):
            assert math.isfinite(float(r[f"torque_error_f{f}"]))
            assert 42.0 <= float(r[f"subject_L1_mm_f{f}"]) <= 48.0
        assert float(r["fallbacks"]) == 0.0
    summary = (out / "summary.md").read_text()
    assert "5 fingers" in summary
    assert "| torque error | finger 0 | finger 1 | finger 2 | finger 3 | finger 4 | hand |" in (
        summary)


def test_the_dask_backend_without_dask_says_what_to_install(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import now fails
    result = runner.invoke(app, ["study", str(tiny_study(tmp_path)), "--backend", "dask",
                                 "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "pip install 'qprender[dask]'" in result.output.replace("\n", "")
    bad = runner.invoke(app, ["study", str(tiny_study(tmp_path)), "--backend", "ray"])
    # a choice: typer names the value and the choices
    assert bad.exit_code == 2 and all(w in bad.output for w in ("'ray'", "joblib", "dask"))


def test_paired_t_reports_effect_size_and_confidence_interval() -> None:
    a = np.array([0.82, 0.91, 0.77, 0.95, 0.88, 0.79, 0.86, 0.90])
    b = np.array([0.80, 0.85, 0.75, 0.90, 0.86, 0.80, 0.81, 0.84])
    test = paired_t(a, b)
    d = a - b
    sd, n = d.std(ddof=1), d.size
    assert test.effect_size == pytest.approx(d.mean() / sd, rel=1e-12)
    half = stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n)  # the textbook interval
    assert test.ci_low == pytest.approx(d.mean() - half, rel=1e-10)
    assert test.ci_high == pytest.approx(d.mean() + half, rel=1e-10)
    assert test.p_adjusted == test.p and not test.identical


def test_numerically_identical_conditions_are_flagged_not_tested() -> None:
    a = np.array([0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
    test = paired_t(a, a + 1e-15 * np.array([1, -1, 2, 0, 1, -3]))
    assert test.identical and math.isnan(test.p) and test.stars == ""
    assert adjust([test]) == [test]  # not part of any family
    assert not paired_t(a, a * (1 + 1e-6)).identical


def test_adjust_is_benjamini_hochberg_over_the_family() -> None:
    rng = np.random.default_rng(3)
    base = rng.normal(size=8)
    tests = [paired_t(base + shift + rng.normal(scale=0.1, size=8), base, metric=f"m{i}")
             for i, shift in enumerate([0.0, 0.02, 0.05, 0.1, 0.3])]
    tests.insert(2, paired_t(base, base.copy(), metric="same"))
    out = adjust(tests)
    family = [t for t in tests if not t.identical]
    p = np.array([t.p for t in family])
    order = np.argsort(p)  # BH by hand: p_(i)·m/i, made monotone from the top
    ranked = p[order] * len(p) / np.arange(1, len(p) + 1)
    expected = np.empty_like(p)
    expected[order] = np.minimum(np.minimum.accumulate(ranked[::-1])[::-1], 1.0)
    got = np.array([t.p_adjusted for t in out if not t.identical])
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert out[2].identical and math.isnan(out[2].p_adjusted)
    assert all(t.p_adjusted >= t.p for t in out if not t.identical)


def test_no_stars_below_the_minimum_number_of_subjects() -> None:
    from qprender.app.study.metrics import MIN_SUBJECTS_FOR_STARS

    few = MIN_SUBJECTS_FOR_STARS - 1
    a = np.linspace(1.0, 2.0, few)
    test = paired_t(a + 1.0 + 1e-3 * np.arange(few), a)
    assert test.p < 1e-6 and test.stars == ""
    enough = paired_t(np.r_[a, 2.5] + 1.0 + 1e-3 * np.arange(few + 1), np.r_[a, 2.5])
    assert enough.stars == "**"


def test_a_study_adds_its_own_condition_in_the_run_configs_schemas(tmp_path: Path) -> None:
    """A condition written as run-configuration sections: one that repeats a built-in renders
    exactly as it does (listed identical, not tested); one with an extra constraint runs."""
    path = tiny_study(tmp_path, """conditions:
  my_force_space:
    strategy: {name: force_space}
  force_space_rate_limited:
    strategy: {name: force_space}
    constraints:
      - {name: actuator_rate_limit, max_step: 0.05}
""").read_text().replace("conditions: [force_space, operational_space_rls]",
                         "conditions: [force_space, my_force_space, force_space_rate_limited]")
    (tmp_path / "study-own.yaml").write_text(path)
    study = load_study(tmp_path / "study-own.yaml")
    assert {"my_force_space", "force_space_rate_limited", "naive"} <= set(study.conditions)
    results = run_tasks(study, tasks(study))
    by = {(r.task.condition, r.task.subject, r.task.trajectory): r.metrics for r in results}
    for subject in (0, 1):
        for trajectory in ("inside", "beyond"):
            own = by[("my_force_space", subject, trajectory)]
            builtin = by[("force_space", subject, trajectory)]
            assert own["torque_error"] == builtin["torque_error"]
            assert own["true_energy"] == builtin["true_energy"]
            limited = by[("force_space_rate_limited", subject, trajectory)]
            assert math.isfinite(limited["torque_error"]) and limited["fallbacks"] == 0.0


@pytest.mark.parametrize(("section", "field"), [
    ("  force_space:\n    strategy: {name: naive}\n", "conditions.force_space"),
    ("  mine:\n    strategy: {name: force_space, stiffness: 2.0}\n",
     "conditions.mine.strategy.stiffness"),
    ("  mine:\n    strategy: {name: nope}\n", "conditions.mine.strategy.name"),
    ("  mine:\n    strategy: {name: force_space}\n    constraints:\n"
     "      - {name: actuator_rate_limit, max_step: 0.05, bogus: 1}\n",
     "conditions.mine.constraints.0.bogus"),
])
def test_a_bad_study_condition_names_its_field_and_line(tmp_path: Path, section: str,
                                                        field: str) -> None:
    path = tiny_study(tmp_path, "conditions:\n" + section)
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2, result.output
    out = result.output.replace("\n", " ")
    assert field in out and "study-tiny.yaml:" in out and "Traceback" not in out, out


def test_the_subjects_true_stiffness_is_refused_in_a_run_configuration(
        tmp_path: Path) -> None:
    text = (CONFIGS / "grasp-operational-space.yaml").read_text()
    start = text.index("  user_stiffness:")
    end = text.index("\n", text.index("matrix:", start))
    bad = tmp_path / "bad.yaml"
    bad.write_text((text[:start] + "  user_stiffness: {kind: subject}" + text[end:]).replace(
        "../device.yaml", str(DEVICE)))
    result = runner.invoke(app, ["validate", str(bad)])
    assert result.exit_code == 2 and "strategy.user_stiffness.kind" in result.output
    assert "only a study has" in result.output.replace("\n", " ")


def test_a_workspace_average_actuator_stiffness_in_a_run_configuration() -> None:
    """``actuator_stiffness: workspace_average`` builds ActuatorSpace with the constant K_q
    averaged over the device's workspace (the study's actuator_space_avg)."""
    from qprender.app.schemas.base import BuildContext
    from qprender.app.schemas.strategies import ActuatorSpaceSchema, workspace_average

    device = qr.load_device(DEVICE)
    ctx = BuildContext(CONFIGS, device, "strategy")
    spec = ActuatorSpaceSchema(name="actuator_space", stiffness=0.5,
                               actuator_stiffness="workspace_average")
    strategy = spec.build(ctx)
    state = qr.RenderState.from_jacobian(np.radians([20.0, 25.0]), device.kinematics.jacobian(
        device.kinematics.inverse(np.radians([20.0, 25.0]))), 1)
    K_q = workspace_average(device.kinematics, 0.5)
    np.testing.assert_array_equal(strategy.actuator_stiffness(state), [K_q])
    # by hand: the mean of k·‖J_a‖² over the 9 × 9 grid of the pose range
    kin, (lo, hi), values, q = device.kinematics, device.kinematics.x_range, [], None
    for x1 in np.linspace(lo[0], hi[0], 9):
        for x2 in np.linspace(lo[1], hi[1], 9):
            q = kin.inverse([x1, x2], q)
            values.append(0.5 * np.sum(kin.jacobian(q, [x1, x2])[:, 0] ** 2))
    assert K_q == pytest.approx(np.mean(values), rel=1e-12)
    with pytest.raises(qr.ConfigurationError, match="one scalar stiffness"):
        ActuatorSpaceSchema(name="actuator_space", stiffness=[0.5, 0.4],
                            actuator_stiffness="workspace_average").build(ctx)


def test_a_study_names_a_shipped_device_or_a_file_and_says_which_it_is_not(
        tmp_path: Path) -> None:
    path = tmp_path / "study-named.yaml"
    path.write_text("device: hand\ntracking: null\nsweep: null\ncycle: null\n")
    study = load_study(path)
    assert study.device.name == "hand-surrogate" and study.device_path.is_file()
    path.write_text("device: thumb\n")
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    out = result.output.replace("\n", " ")
    assert "study-named.yaml:1: device: 'thumb': no such file here, and not a shipped device" in out
    assert "hand, index_finger" in out


def test_tracking_names_its_trajectories_once_each(tmp_path: Path) -> None:
    """tracking.trajectories: 'inside' alone runs only its trials (and reports only it);
    a name twice or an unknown one is refused naming the field, once."""
    from qprender.yamlio import ConfigFileError

    head = f"device: {ROOT / 'devices' / 'index_finger' / 'device.yaml'}\nsubjects: 2\n" \
           "grasp: null\ncycle: null\nsweep: null\ntracking:\n  trajectories: "
    path = tmp_path / "s.yaml"
    path.write_text(head + "[inside]\n")
    study = load_study(path)
    assert {t.trajectory for t in tasks(study)} == {"inside"}
    for bad, says in (("[inside, inside]", "each trajectory once"),
                      ("[sideways]", "'inside' or 'beyond'")):
        path.write_text(head + bad + "\n")
        with pytest.raises(ConfigFileError) as err:
            load_study(path)
        message = str(err.value)
        assert "tracking.trajectories" in message and says in message
        assert message.count("(got") <= 1


def test_the_mean_confidence_interval_is_scipys_one_sample_interval() -> None:
    """mean_ci against scipy's one-sample t-test's interval (another route to the same
    interval, 1e-12); one subject gives the mean itself, none NaN; study_intervals groups
    the table by experiment, trajectory, stiffness and condition."""
    from qprender.app.study.analysis import study_intervals
    from qprender.app.study.metrics import mean_ci

    rng = np.random.default_rng(4)
    for n in (2, 3, 8, 40):
        v = rng.normal(0.3, 0.05, n)
        mean, low, high = mean_ci(v)
        ci = stats.ttest_1samp(v, 0.0).confidence_interval(0.95)
        assert (mean, low, high) == pytest.approx((v.mean(), ci.low, ci.high), rel=1e-12)
    assert mean_ci([0.7]) == (0.7, 0.7, 0.7)
    assert all(math.isnan(x) for x in mean_ci([]))
    rows = [{"experiment": "grasp", "trajectory": None, "stiffness": 0.5, "condition": c,
             "torque_error": e, "delivered_energy": 1e-3 * e}
            for c, errors in (("a", (0.1, 0.3)), ("b", (0.5, 0.7, 0.9))) for e in errors]
    intervals = study_intervals(rows)
    assert intervals[("grasp", "", 0.5, "torque_error", "a")].mean == pytest.approx(0.2)
    assert intervals[("grasp", "", 0.5, "delivered_energy", "b")].mean == pytest.approx(7e-4)
    assert ("grasp", "", 0.5, "pose_error", "a") not in intervals  # not in the rows


def test_the_force_lag_is_a_study_setting_that_reaches_the_simulator(tmp_path: Path) -> None:
    """force_lag_s (default: the simulator's own, 2 ms) is every trial's actuator lag, on
    both engines; a lag of 0 gives a different trial (the force is the set-point)."""
    from qprender.resources import devices_dir

    from .helpers import TINY_GRASP_STUDY

    text = TINY_GRASP_STUDY.format(device=devices_dir() / "index_finger" / "device.yaml")
    (tmp_path / "lag.yaml").write_text(text + "force_lag_s: 0.0\n")
    (tmp_path / "default.yaml").write_text(text)
    default, lagless = load_study(tmp_path / "default.yaml"), load_study(tmp_path / "lag.yaml")
    assert default.settings.force_lag == 2e-3 and lagless.settings.force_lag == 0.0
    energies = []
    for study in (default, lagless):
        both = [run_tasks(study, tasks(study)[:1], engine=engine)[0].metrics["true_energy"]
                for engine in ("trial", "batch")]
        assert both[0] == pytest.approx(both[1], rel=1e-9)  # the engines agree
        energies.append(both[0])
    assert energies[0] != pytest.approx(energies[1], rel=1e-6)
    bad = tmp_path / "bad.yaml"
    bad.write_text(text + "force_lag_s: -1.0\n")
    with pytest.raises(Exception, match="force_lag_s"):
        load_study(bad)


def test_the_closed_cycle_energy_is_tested_against_zero_one_sided() -> None:
    """above_zero: each condition's true net energy against 0 with scipy's one-sample
    t-test (alternative: mean > 0); no spread, no test (NaN)."""
    from qprender.app.study.analysis import above_zero

    rows = [{"experiment": "cycle", "condition": c, "subject": s, "true_energy": e}
            for c, values in (("active", (1e-4, 2e-4, 1.5e-4)), ("passive", (-1e-4, 0.0, 2e-5)),
                              ("flat", (0.0, 0.0, 0.0)))
            for s, e in enumerate(values)]
    tests = {t.condition: t for t in above_zero(rows)}
    expected = stats.ttest_1samp([1e-4, 2e-4, 1.5e-4], 0.0, alternative="greater")
    assert tests["active"].p == pytest.approx(expected.pvalue, rel=1e-12)
    assert tests["active"].p < 0.05 < tests["passive"].p
    assert math.isnan(tests["flat"].p) and tests["flat"].subjects == 3

"""The batch engine (qprender.batch, qprender.app.study.batched) against the per-trial
objects it batches: the simulator, the renderer, the controller and the trial engine.

Tolerances: the simulator's batch is bit-for-bit each simulator (the same kernels, each
trial its own rows, caches and noise stream); a trial is bit-for-bit the same in any batch;
the batched QP answers agree with the per-state renderer to 1e-9 relative (two
factorisations of the same small systems); every metric of the two engines to 1e-9
relative or 1e-12 absolute, as the study promises (issue 24)."""

from __future__ import annotations

import csv
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qprender import ActuatorSaturation, EnergyTank, Renderer, RenderState
from qprender.app.study import runner
from qprender.app.study.batched import BatchTrial, simulate_batch
from qprender.app.study.config import load_study
from qprender.app.study.experiment import finger_modules, simulate, trace_metrics
from qprender.app.study.subjects import sample_hand
from qprender.batch.render import BatchRenderer
from qprender.batch.sim import SimBatch
from qprender.device import Command, CommandMode
from qprender.device_description import load_device
from qprender.kinematics import SurrogateFinger
from qprender.resources import devices_dir
from qprender.sim import FingerModel, Simulator, UserSpring
from qprender.strategies import ActuatorSpace, ForceSpace, Naive, OperationalSpace

from .helpers import TINY_GRASP_STUDY

FINGER = devices_dir() / "index_finger"
QUICK = FINGER / "configs" / "study-quick.yaml"
#: what "equal" means between the engines (issue 24)
RTOL, ATOL = 1e-9, 1e-12


def _close(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= max(RTOL * abs(b), ATOL)


def _sims(count: int) -> list[Simulator]:
    desc = load_device(FINGER / "device.yaml")
    lo, hi = desc.kinematics.x_range
    sims = []
    for b in range(count):
        geometry = replace(desc.kinematics.geometry, L1=(42 + 2 * b) * 1e-3)  # type: ignore[attr-defined]
        device = replace(desc, kinematics=SurrogateFinger(geometry))
        finger = FingerModel(np.array([0.03, 0.05]) + 0.004 * b, np.array([0.004, 0.006]),
                             FingerModel.default(2, lo, hi).rest, lo, hi)
        user = UserSpring(0.2 + 0.05 * b, lambda t: np.radians([10.0, 10.0]) + 0.3 * t)
        sims.append(Simulator(device, "force_source", finger, user=user, seed=100 + b))
    return sims


def test_a_batch_of_simulators_steps_as_each_alone() -> None:
    """Three simulators of different fingers, users and seeds, batched, read and step as
    each does alone, bit for bit, over a noise block boundary (1024 periods)."""
    alone, together = _sims(3), _sims(3)
    batch = SimBatch(together, together[0].user.referent)  # type: ignore[union-attr]
    # the referent is shared: every trial's user springs to the same pose
    rng = np.random.default_rng(7)
    for _ in range(1100):
        force = rng.uniform(-30.0, 30.0, size=(3, 1))
        read = batch.read()
        for b, sim in enumerate(alone):
            meas = sim.read()
            row = np.concatenate((meas.q_a, meas.q_p, meas.tau_a, meas.pad_forces))
            assert np.array_equal(read[b], row)
            sim.write(Command(CommandMode.FORCE, force[b]))
        batch.write(force)
        truth = batch.truth_x()
        for b, sim in enumerate(alone):
            assert np.array_equal(truth[b], sim.truth().x)
    assert np.array_equal(batch.actuator_works(), np.stack([s.actuator_works for s in alone]))
    assert not batch.failed.any()


def _states(draw: Any, count: int) -> tuple[np.ndarray, np.ndarray]:
    finger = SurrogateFinger()
    inputs = finger.workspace_samples(64, seed=draw(st.integers(0, 1000)))
    picks = draw(st.lists(st.integers(0, len(inputs) - 1), min_size=count, max_size=count))
    x = np.stack([finger.forward(q) for q in inputs[picks]])
    J = np.stack([finger.jacobian(q, p) for q, p in zip(inputs[picks], x, strict=True)])
    return x, J


STRATEGIES = {
    "force_space": lambda k: ForceSpace(k),
    "operational_space": lambda k: OperationalSpace(k, [[0.05, 0.01], [0.01, 0.04]]),
    "actuator_space": lambda k: ActuatorSpace(k),
    "actuator_space_avg": lambda k: ActuatorSpace(k, actuator_stiffness=800.0),
    "naive": lambda k: Naive(k),
}


@pytest.mark.parametrize("name", sorted(STRATEGIES))
@pytest.mark.parametrize("tank", [False, True], ids=["saturation", "saturation+tank"])
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_the_batched_renderer_answers_as_the_renderer(name: str, tank: bool,
                                                     data: st.DataObject) -> None:
    """Each state of a batch gets the renderer's command, rendered and proxy torques (the
    per-state Renderer on the closed-form backend: the exact answer), saturated or not,
    with the tank's level booked the same way over two steps."""
    B = 4
    x, J = _states(data.draw, B)
    k = data.draw(st.floats(0.1, 2.0))
    limit = data.draw(st.floats(0.5, 30.0))
    offsets = np.array(data.draw(st.lists(st.floats(-0.6, 0.6), min_size=2 * B,
                                          max_size=2 * B))).reshape(B, 2)

    def constraints() -> list[Any]:
        out: list[Any] = [ActuatorSaturation(limit)]
        if tank:
            out.append(EnergyTank(0.01, 0.002, margin=0.0005))
        return out

    strategies = [STRATEGIES[name](k) for _ in range(B)]
    cons = [constraints() for _ in range(B)]
    singles = [Renderer(s, c, solver="closed-form") for s, c in zip(strategies, cons, strict=True)]
    batch = BatchRenderer(strategies, cons, 2, 1, 1e-3)
    K_st = (np.stack([s.user_stiffness(2) for s in strategies])
            if name == "operational_space" else None)
    qdot = np.array(data.draw(st.lists(st.floats(-0.05, 0.05), min_size=B, max_size=B)))
    for step in range(2):
        x_d = x + offsets * (1 + step)
        qd = np.zeros((B, 1)) if step == 0 else qdot[:, None]
        got = batch.step(x, J, x_d, qd, K_st)
        assert not got.flagged.any()
        applied = np.empty((B, 1))
        for b, r in enumerate(singles):
            want = r.step(RenderState.from_jacobian(x[b], J[b], 1, qd[b], 1e-3), x_d[b])
            scale = max(1.0, float(np.abs(want.tau_a).max()))
            assert np.allclose(got.tau[b], want.tau_a, rtol=RTOL, atol=RTOL * scale)
            g_scale = max(1e-3, float(np.abs(want.gamma_r).max()))
            assert np.allclose(got.gamma_r[b], want.gamma_r, rtol=RTOL, atol=RTOL * g_scale)
            star = want.gamma_r if want.gamma_star is None else want.gamma_star
            assert np.allclose(got.gamma_star[b], star, rtol=RTOL, atol=RTOL * g_scale)
            if tank:
                assert want.energy is not None
                assert _close(float(got.energy[b]), want.energy)
            applied[b] = 0.5 * want.tau_a  # what a slew-limited filter let through
            r.applied(applied[b])
        batch.applied(applied)


def _group(study: Any, experiment: str, conditions: tuple[str, ...],
           trajectory: str = "") -> tuple[list[BatchTrial], tuple[Any, ...]]:
    """The trials of one scenario of ``study`` for ``conditions`` (every subject), as a
    batch, and the scenario's arguments."""
    centers = runner.trajectories(study)
    group = [t for t in runner.tasks(study) if t.experiment == experiment
             and t.condition in conditions and t.trajectory == trajectory]
    modules = finger_modules(study.device.kinematics)
    trials = [BatchTrial(sample_hand(study.spec.population.build(), study.spec.seed,
                                     t.subject, len(modules), modules[0].n), t.condition,
                         study.conditions.get(t.condition)) for t in group]
    factory, duration, active = runner._scenario(study, group[0], centers)
    settings_ = replace(study.settings, stiffness=group[0].stiffness)
    return trials, (factory, duration, settings_, active)


def _assert_metrics_equal(batched: Any, trial: Any, fingers: int) -> None:
    got, want = trace_metrics(batched, fingers), trace_metrics(trial, fingers)
    assert got.keys() == want.keys()
    unequal = {k: (got[k], want[k]) for k in want if not _close(got[k], want[k])}
    assert not unequal


def _oracle(study: Any, trial: BatchTrial, args: tuple[Any, ...]) -> Any:
    factory, duration, settings_, active = args
    return simulate(study.device, trial.subjects, trial.condition, factory, duration,
                    settings_, active, trial.section)


@pytest.mark.parametrize(("experiment", "conditions", "trajectory"), [
    ("cycle", ("operational_space_rls_tank", "actuator_space", "naive"), ""),
])
def test_the_batch_engine_equals_the_trial_engine(experiment: str, conditions: tuple[str, ...],
                                                  trajectory: str) -> None:
    """Every metric and the force trace of each trial of one batch (three conditions, two
    subjects: six trials, mixed strategies, a tank and an RLS estimate beside none) equal
    the trial engine's, on the closed cycle. (Every other scenario and condition of
    study-quick is compared through metrics.csv below.)"""
    study = load_study(QUICK)
    trials, args = _group(study, experiment, conditions, trajectory)
    assert len(trials) == 2 * len(conditions)
    traces = simulate_batch(study.device, trials, *args)
    assert all(t is not None for t in traces)
    for trial, trace in zip(trials, traces, strict=True):
        oracle = _oracle(study, trial, args)
        _assert_metrics_equal(trace, oracle, 1)
        assert trace is not None and trace.x_true.shape == oracle.x_true.shape
        assert np.allclose(trace.force, oracle.force, rtol=RTOL, atol=ATOL)


def test_the_batch_engine_equals_the_trial_engine_on_the_hand(tmp_path: Path) -> None:
    """The hand: five fingers a trial, rendered together (one QP of ten joints; the RLS
    estimate of the whole hand couples them), every per-finger metric equal."""
    path = tmp_path / "hand-study.yaml"
    path.write_text(TINY_GRASP_STUDY.format(device=devices_dir() / "hand" / "device.yaml"),
                    encoding="utf-8")
    study = load_study(path)
    trials, args = _group(study, "grasp", ("force_space", "operational_space_rls"))
    traces = simulate_batch(study.device, trials, *args)
    for trial, trace in zip(trials, traces, strict=True):
        assert trace is not None
        _assert_metrics_equal(trace, _oracle(study, trial, args), 5)


def test_a_trial_does_not_depend_on_its_batch() -> None:
    """A subject's trial alone and in a batch of six (three subjects, two conditions):
    the same trace, bit for bit."""
    study = load_study(QUICK).with_subjects(3)
    trials, args = _group(study, "grasp", ("operational_space_rls", "force_space"))
    together = simulate_batch(study.device, trials, *args)
    index = next(i for i, t in enumerate(trials) if t.condition == "operational_space_rls")
    alone = simulate_batch(study.device, [trials[index]], *args)
    a, b = together[index], alone[0]
    assert a is not None and b is not None
    for field in ("x", "x_true", "force", "gamma_act", "gamma_pads", "gamma_best", "eig_min"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert a.estimator == b.estimator


def test_a_trial_off_the_armed_path_runs_on_the_trial_engine(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A trial whose sensors read NaN mid-run in the batch is flagged (None), the others
    are not and keep their numbers; run_batch then runs the flagged one again on the trial
    engine (its metrics are the trial engine's own)."""
    study = load_study(QUICK)
    trials, args = _group(study, "grasp", ("force_space",))
    real = SimBatch.read
    calls = {"n": 0}

    def read(self: SimBatch) -> np.ndarray:
        out = real(self)
        calls["n"] += 1
        if calls["n"] == 300:
            out[0, 1] = np.nan
        return out

    monkeypatch.setattr(SimBatch, "read", read)
    traces = simulate_batch(study.device, trials, *args)
    assert traces[0] is None and traces[1] is not None
    _assert_metrics_equal(traces[1], _oracle(study, trials[1], args), 1)
    calls["n"] = 0
    group = [t for t in runner.tasks(study) if t.experiment == "grasp"
             and t.condition == "force_space"]
    results = runner.run_batch(study, group, runner.trajectories(study))
    assert [r.task for r in results] == group
    alone = runner.run_task(study, group[0], runner.trajectories(study))
    np.testing.assert_equal(results[0].metrics, alone.metrics)  # NaN where both are NaN
    assert results[0].metrics["fallbacks"] == 0.0 and calls["n"] >= 300


def test_a_batch_it_cannot_run_runs_on_the_trial_engine(monkeypatch: pytest.MonkeyPatch
                                                       ) -> None:
    """A strategy the batch does not render (a plugin's): its trials run on the trial
    engine, one by one, with the same metrics."""
    from qprender.app.study import batched

    study = load_study(QUICK)
    group = [t for t in runner.tasks(study) if t.experiment == "grasp"
             and t.condition == "naive"]
    real = batched.BatchRenderer

    def refuse(*args: Any, **kwargs: Any) -> Any:
        real(*args, **kwargs)
        raise batched.ConfigurationError("strategy", "a batch renders ForceSpace, …; got "
                                         "PluginStrategy")

    monkeypatch.setattr(batched, "BatchRenderer", refuse)
    results = runner.run_batch(study, group, runner.trajectories(study))
    for task, result in zip(group, results, strict=True):
        alone = runner.run_task(study, task, runner.trajectories(study))
        np.testing.assert_equal(result.metrics, alone.metrics)


def test_the_engines_write_the_same_metrics_csv(study_quick: Path, tmp_path: Path) -> None:
    """study-quick.yaml on the trial engine: every column of metrics.csv equals the batch
    engine's (the session's run), to 1e-9 relative or 1e-12 absolute."""
    from typer.testing import CliRunner

    from qprender.app.cli import app

    out = tmp_path / "trial"
    result = CliRunner().invoke(app, ["study", str(QUICK), "--jobs", "2", "--engine", "trial",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "trial engine" in " ".join(result.output.split())

    def table(folder: Path) -> list[dict[str, str]]:
        with (folder / "metrics.csv").open(encoding="utf-8") as f:
            return list(csv.DictReader(f))

    batch, trial = table(study_quick), table(out)
    assert len(batch) == len(trial) == 64
    assert batch[0].keys() == trial[0].keys()
    unequal = []
    for a, b in zip(batch, trial, strict=True):
        for key, value in b.items():
            try:
                x, y = float(a[key]), float(value)
            except ValueError:
                if a[key] != value:
                    unequal.append((key, a[key], value))
                continue
            if not _close(x, y):
                unequal.append((key, x, y))
    assert not unequal


def test_a_study_on_an_approximate_solver_runs_on_the_trial_engine(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The batch's answers are the exact ones: a study configured with an ADMM solver
    (osqp, accurate to its tolerances) is not batched, and the command says so."""
    from typer.testing import CliRunner

    from qprender.app.cli import app

    path = tmp_path / "osqp-study.yaml"
    path.write_text(TINY_GRASP_STUDY.format(device=FINGER / "device.yaml").replace(
        "seed: 0", "seed: 0\nsolver: osqp"), encoding="utf-8")
    study = load_study(path)
    alone: list[str] = []
    real = runner.run_task

    def spy(study_: Any, task: Any, centers: Any) -> Any:
        alone.append(task.condition)
        return real(study_, task, centers)

    monkeypatch.setattr(runner, "run_task", spy)
    results = runner.run_tasks(study, runner.tasks(study), engine="batch")
    assert len(alone) == len(results) == 4
    out = CliRunner().invoke(app, ["study", str(path), "--out", str(tmp_path / "out")])
    assert out.exit_code == 0, out.output
    assert "solver osqp cannot batch" in " ".join(out.output.split())

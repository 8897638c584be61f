"""The study's batch engine: the trials of one scenario (any subjects and conditions) run
together, one call per piece of the period for the whole batch
([`qprender.batch`][qprender.batch]).

Each trial is made exactly as the trial engine makes it
([`trial_parts()`][qprender.app.study.experiment.trial_parts]: the subject's device and
finger, the condition, the simulator with the subject's seed); the batch takes over their
state and steps them together, and each trial's trace is assembled from its rows by the
function the trial engine uses. A trial the batch does not render (`batchable()`), or
one that leaves the controller's armed path (a fault, a renderer fallback, a degenerate
state, a kinematic fault of the physics), is reported as ``None``: the caller runs it on
the trial engine, which has every reaction.
tests/test_batch.py holds every metric of the two engines equal.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...arrays import FloatArray
from ...batch.control import BatchKinematics, BatchSafety, BatchTargets
from ...batch.render import (
    EXACT_SOLVERS,
    BatchRenderer,
    check_constraints,
    check_strategy,
    rendered_stiffness,
    stiffness_analysis,
    transposed_solve,
)
from ...batch.sim import SimBatch, check_simulator
from ...constraints import ActuatorSaturation
from ...control import SafetyLimits
from ...control.controller import OnlineEstimator
from ...device_description import DeviceDescription
from ...errors import ConfigurationError
from ...scenarios import Scenario
from ...sim.finger import UserSpring
from ...stiffness import RecursiveLeastSquares, RlsRows, identification
from ...strategies import ForceSpace, OperationalSpace
from .experiment import TRACE_ROWS, TrialParts, trace_from_rows, trial_parts
from .results import Trace
from .settings import Settings
from .subjects import Subject


def _referent(parts: Sequence[TrialParts]) -> Callable[[float], FloatArray] | None:
    """The batch's shared referent (the first trial's user's), ``None`` for relaxed users;
    every trial's must give the same poses."""
    users = [p.sim.user for p in parts]
    referents = [u.referent if isinstance(u, UserSpring) else None for u in users]
    if all(r is None for r in referents):
        return None
    first = referents[0]
    if first is None or any(r is None for r in referents):
        raise ConfigurationError("scenario", "every trial of a batch has a user with a "
                                 "referent, or none has")
    for t in (0.0, 0.5 * parts[0].steps * parts[0].sim.dt, parts[0].steps * parts[0].sim.dt):
        if any(not np.array_equal(first(t), r(t)) for r in referents if r is not None):
            raise ConfigurationError("scenario", "the trials of a batch share one referent")
    return first


@dataclass(frozen=True)
class BatchTrial:
    """One trial of a batch: its subject's fingers, its condition's name and section
    (``None``: a built-in condition)."""

    subjects: Sequence[Subject]
    condition: str
    section: dict[str, Any] | None = None


def simulate_batch(base: DeviceDescription, trials: Sequence[BatchTrial],
                   scenario_factory: Callable[[], Scenario], duration: float,
                   settings: Settings, active_stiffness: float = 0.0) -> list[Trace | None]:
    """Run ``trials`` (any mix of subjects and conditions) in closed loop in one batch,
    on one scenario, duration and settings; the arguments are `simulate()`'s. Returns
    each trial's trace, or ``None`` for a trial the batch does not run (a plugin's
    strategy or constraint: `batchable()`; every trial when the study's solver is not
    one of [`EXACT_SOLVERS`][qprender.batch.render.EXACT_SOLVERS]) or one that left the
    armed path: run those with `simulate()`.

    Raises:
        ConfigurationError: a condition or scenario the batch cannot run (naming what):
            run its trials with `simulate()`.
    """
    made = [trial_parts(base, t.subjects, t.condition, scenario_factory, duration, settings,
                        active_stiffness, t.section) for t in trials]
    batched = [i for i, p in enumerate(made) if batchable(p)] \
        if settings.solver in EXACT_SOLVERS else []
    out: list[Trace | None] = [None] * len(made)
    if batched:
        for i, trace in zip(batched, _run([made[i] for i in batched], settings), strict=True):
            out[i] = trace
    return out


def batchable(parts: TrialParts) -> bool:
    """Whether the batch runs this trial (whose solver is one of
    [`EXACT_SOLVERS`][qprender.batch.render.EXACT_SOLVERS]): its strategy and constraints
    are ones it renders ([`check_strategy()`][qprender.batch.render.check_strategy],
    [`check_constraints()`][qprender.batch.render.check_constraints]) and its simulator
    one it steps ([`check_simulator()`][qprender.batch.sim.check_simulator])."""
    try:
        check_strategy(parts.strategy)
        check_constraints(parts.constraints)
        check_simulator(parts.sim)
    except ConfigurationError:
        return False
    return True


def _run(parts: Sequence[TrialParts], settings: Settings) -> list[Trace | None]:
    """The batch of ``parts``' trials (each batchable), run to its end."""
    first = parts[0]
    n, m, dt, steps = first.sim.kinematics.n, first.sim.kinematics.m, settings.dt, first.steps
    B = len(parts)
    sim = SimBatch([p.sim for p in parts], _referent(parts))
    kin = BatchKinematics([p.device.kinematics for p in parts])
    renderer = BatchRenderer([p.strategy for p in parts], [p.constraints for p in parts], n,
                             m, dt)
    best = BatchRenderer([ForceSpace(settings.stiffness) for _ in parts],
                         [[ActuatorSaturation(settings.force_limit)] for _ in parts], n, m, dt)
    strategy = renderer.strategy
    targets = BatchTargets([p.scenario for p in parts])
    safety = BatchSafety(SafetyLimits(settings.force_limit), B, m, dt)
    estimators = [(b, e) for b, e in enumerate(
        p.strategy.estimator if isinstance(p.strategy, OperationalSpace) else None
        for p in parts) if isinstance(e, OnlineEstimator)]
    # the RLS estimates as rows of one state, updated in one call; any other estimator
    # is fed trial by trial
    rls = [(b, e) for b, e in estimators if isinstance(e, RecursiveLeastSquares)]
    others = [(b, e) for b, e in estimators if not isinstance(e, RecursiveLeastSquares)]
    rls_rows = RlsRows.stack([e for _, e in rls]) if rls else None
    rls_index = np.array([b for b, _ in rls], dtype=np.int64)
    every = settings.passivity_every
    widths = {"t": (), "tank": (), "force": (m,), "q_a": (m,)}  # the others: n joints
    rows = {k: np.empty((steps, B, *widths.get(k, (n,)))) for k in TRACE_ROWS}
    truth = np.empty((steps, B, n))
    gamma_best = np.empty((steps, B, n))
    samples = range(0, steps, every)
    eig = [np.empty((len(samples), B)) for _ in range(4)]
    flagged = np.zeros(B, dtype=bool)
    delivered = np.zeros((B, m))
    zeros = np.zeros((B, m))
    x_prev: FloatArray | None = None
    q_a_prev: FloatArray | None = None
    force_prev: FloatArray | None = None
    for step in range(steps):
        truth[step] = sim.truth_x()
        t = sim.t
        meas = sim.read()
        q, q_a, tau_s, pads = meas[:, :n], meas[:, :m], meas[:, n:n + m], meas[:, n + m:]
        x, failed = kin.pose(q, x_prev)
        flagged |= failed
        J, failed = kin.jacobian(q, x)
        flagged |= failed
        qdot_a = zeros if q_a_prev is None else (q_a - q_a_prev) / dt
        x_d = targets(t, x)
        gamma_act = transposed_solve(J, tau_s)
        if rls_rows is not None:
            rls_rows.x[...] = x[rls_index]
            rls_rows.gamma[...] = gamma_act[rls_index]
            rls_rows.update()
            for i, (_, estimate) in enumerate(rls):
                estimate.taken(int(rls_rows.status[i]))
        for b, other in others:
            other.update(x[b], gamma_act[b])
        K_st = strategy.user_stiffness()
        proxy = renderer.step(x, J, x_d, qdot_a, K_st)
        flagged |= proxy.flagged
        gamma_best[step] = best.step(x, J, x_d, zeros).gamma_r
        if step % every == 0:
            analysis = stiffness_analysis(rendered_stiffness(strategy, x, J, K_st))
            for values, out in zip(analysis, eig, strict=True):
                out[step // every] = values
        force, unsafe = safety.filter(proxy.tau)
        flagged |= unsafe
        renderer.applied(force)
        sim.write(force)
        if force_prev is not None and q_a_prev is not None:
            delivered += force_prev * (q_a - q_a_prev)  # as delivered_works sums them
        rows["t"][step] = t
        rows["x"][step] = x
        rows["x_d"][step] = x_d
        rows["x_proxy"][step] = proxy.x_proxy
        rows["gamma_d"][step] = proxy.gamma_d
        rows["gamma_star"][step] = proxy.gamma_star
        rows["gamma_cmd"][step] = proxy.gamma_r
        rows["gamma_act"][step] = gamma_act
        rows["gamma_pads"][step] = kin.pad_torques(pads, q, x)
        rows["force"][step] = force
        rows["q_a"][step] = q_a
        rows["tank"][step] = proxy.energy
        x_prev, q_a_prev, force_prev = x, q_a, force
    # a non-finite reading shows in every row it touched; a physics failure in the sim
    flagged |= ~np.isfinite(rows["q_a"]).all(axis=(0, 2)) | sim.failed | (
        sim.kinematic_faults > 0)
    flagged |= ~np.isfinite(rows["gamma_pads"]).all(axis=(0, 2))
    works = sim.actuator_works()
    traces: list[Trace | None] = []
    by_trial = dict(estimators)
    steps_at = np.array(list(samples), dtype=np.float64)
    for b in range(B):
        if flagged[b]:
            traces.append(None)
            continue
        arrays = {k: np.ascontiguousarray(v[:, b]) for k, v in rows.items()}
        eig_b = (steps_at, eig[0][:, b].copy(), eig[1][:, b].copy(), eig[2][:, b].copy(),
                 eig[3][:, b].astype(np.float64))
        traces.append(trace_from_rows(arrays, truth[:, b].copy(), gamma_best[:, b].copy(),
                                      eig_b, delivered[b].copy(), {"ok": steps},
                                      works[b].copy(),
                                      identification(by_trial.get(b)) or {}))
    return traces

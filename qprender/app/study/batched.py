"""The study's batch engine: the trials of one condition and scenario (one per subject) run
together, one call per piece of the period for the whole batch
([`qprender.batch`][qprender.batch]).

Each trial is made exactly as the trial engine makes it
([`trial_parts()`][qprender.app.study.experiment.trial_parts]: the subject's device and
finger, the condition, the simulator with the subject's seed); the batch takes over their
state and steps them together, and each trial's trace is assembled from its rows by the
function the trial engine uses. A trial that leaves the controller's armed path (a
fault, a renderer fallback, a degenerate state, a kinematic fault of the physics) is
reported as ``None``: the caller runs it on the trial engine, which has every reaction.
tests/test_batch.py holds every metric of the two engines equal.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ...arrays import FloatArray
from ...batch.control import BatchKinematics, BatchSafety, BatchTargets
from ...batch.render import (
    BatchRenderer,
    BatchStrategy,
    rendered_stiffness,
    stiffness_analysis,
    transposed_solve,
)
from ...batch.sim import SimBatch
from ...constraints import ActuatorSaturation
from ...control import SafetyLimits
from ...control.controller import OnlineEstimator
from ...device_description import DeviceDescription
from ...errors import ConfigurationError
from ...scenarios import Scenario
from ...sim.finger import UserSpring
from ...stiffness import identification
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


def simulate_batch(base: DeviceDescription, subjects: Sequence[Sequence[Subject]],
                   condition: str, scenario_factory: Callable[[], Scenario], duration: float,
                   settings: Settings, active_stiffness: float = 0.0,
                   section: dict[str, Any] | None = None) -> list[Trace | None]:
    """Run one trial per entry of ``subjects`` (each a subject's fingers) in closed loop,
    all in one batch; the arguments are `simulate()`'s. Returns each trial's trace, or
    ``None`` for a trial that left the armed path (run it with `simulate()`).

    Raises:
        ConfigurationError: a condition or scenario the batch cannot run (naming what):
            run its trials with `simulate()`.
    """
    parts = [trial_parts(base, s, condition, scenario_factory, duration, settings,
                         active_stiffness, section) for s in subjects]
    first = parts[0]
    n, m, dt, steps = first.sim.kinematics.n, first.sim.kinematics.m, settings.dt, first.steps
    B = len(parts)
    sim = SimBatch([p.sim for p in parts], _referent(parts))
    kin = BatchKinematics([p.device.kinematics for p in parts])
    renderer = BatchRenderer([p.strategy for p in parts], [p.constraints for p in parts], n,
                             m, dt)
    best = BatchRenderer([ForceSpace(settings.stiffness) for _ in parts],
                         [[ActuatorSaturation(settings.force_limit)] for _ in parts], n, m, dt)
    strategy: BatchStrategy = renderer.strategy
    targets = BatchTargets([p.scenario for p in parts])
    safety = BatchSafety(SafetyLimits(settings.force_limit), B, m, dt)
    estimators = [e if isinstance(e, OnlineEstimator) else None
                  for e in (p.strategy.estimator if isinstance(p.strategy, OperationalSpace)
                            else None for p in parts)]
    online = any(e is not None for e in estimators)
    every = settings.passivity_every
    rows = {k: np.empty((steps, B) + ((n,) if k not in ("t", "tank", "force", "q_a")
                                      else (m,) if k in ("force", "q_a") else ()))
            for k in TRACE_ROWS}
    truth = np.empty((steps, B, n))
    gamma_best = np.empty((steps, B, n))
    samples = range(0, steps, every)
    eig = [np.empty((len(samples), B)) for _ in range(4)]
    flagged = np.zeros(B, dtype=bool)
    delivered = np.zeros((B, m))
    x_prev: FloatArray | None = None
    q_a_prev: FloatArray | None = None
    force_prev: FloatArray | None = None
    for step in range(steps):
        truth[step] = sim.truth_x()
        t = sim.t
        meas = sim.read()
        q, q_a, tau_s, pads = meas[:, :n], meas[:, :m], meas[:, n:n + m], meas[:, n + m:]
        flagged |= ~np.isfinite(meas).all(axis=1)
        x, failed = kin.pose(np.where(np.isfinite(q), q, 0.0), x_prev)
        flagged |= failed
        J, failed = kin.jacobian(q, x)
        flagged |= failed | ~np.isfinite(J).all(axis=(1, 2))
        J = np.where(flagged[:, None, None], np.eye(n), J)
        qdot_a = np.zeros((B, m)) if q_a_prev is None else (q_a - q_a_prev) / dt
        x_d = targets(t, x)
        gamma_act = transposed_solve(J, tau_s)
        if online:
            for b, e in enumerate(estimators):
                if e is not None:
                    e.update(x[b], gamma_act[b])
        K_st = None
        if strategy.has_pose_variable:
            try:
                K_st = strategy.user_stiffness()
            except Exception:  # an estimate the strategy refuses: those trials are flagged
                K_st = np.full((B, n, n), np.nan)
        proxy = renderer.step(x, J, x_d, qdot_a, K_st)
        flagged |= proxy.flagged
        gamma_best[step] = best.step(x, J, x_d, qdot_a).gamma_r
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
        for key, value in (("t", t), ("x", x), ("x_d", x_d), ("x_proxy", proxy.x_proxy),
                           ("gamma_d", proxy.gamma_d), ("gamma_star", proxy.gamma_star),
                           ("gamma_cmd", proxy.gamma_r), ("gamma_act", gamma_act),
                           ("gamma_pads", kin.pad_torques(pads, q, x)), ("force", force),
                           ("q_a", q_a), ("tank", proxy.energy)):
            rows[key][step] = value
        x_prev, q_a_prev, force_prev = x, q_a.copy(), force
    flagged |= sim.failed | (sim.kinematic_faults > 0)
    works = sim.actuator_works()
    traces: list[Trace | None] = []
    for b in range(B):
        if flagged[b]:
            traces.append(None)
            continue
        arrays = {k: np.ascontiguousarray(v[:, b]) for k, v in rows.items()}
        steps_at = np.array(list(samples), dtype=np.float64)
        eig_b = (steps_at, eig[0][:, b].copy(), eig[1][:, b].copy(), eig[2][:, b].copy(),
                 eig[3][:, b].astype(np.float64))
        traces.append(trace_from_rows(arrays, truth[:, b].copy(), gamma_best[:, b].copy(),
                                      eig_b, delivered[b].copy(), {"ok": steps},
                                      works[b].copy(),
                                      identification(estimators[b]) or {}))
    return traces

"""The controller's side of a batch period: the pose and Jacobian from the sensed joints,
the scenario's targets, and the safety filter's armed path, for B trials at once.

Each piece is the per-trial one over a batch: `BatchKinematics` calls the compiled closure
([`qprender.kernels.finger`][qprender.kernels.finger]) on every trial's fingers with each
trial's own warm start, as [`SurrogateFinger.forward`][qprender.kinematics.SurrogateFinger]
and [`Hand.forward`][qprender.kinematics.Hand] do; `BatchTargets` computes the built-in
scenarios' targets with the functions their ``target`` calls (any other scenario is asked
trial by trial);
`BatchSafety` is [`SafetyFilter`][qprender.control.SafetyFilter]'s armed path (the engage
ramp, the clip and the slew limit), by the filter's own code. Whatever would take a trial
off that path (a non-finite reading, a failed closure, a non-finite command) flags the
trial instead: the caller runs a flagged trial through the per-trial loop, which has every
reaction.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..arrays import FloatArray
from ..control.safety import SafetyFilter, SafetyLimits
from ..kernels.finger import L1_M, closure_rows
from ..kinematics import Kinematics
from ..scenarios import GraspAndRelease, Scenario, TrajectoryTracking, VirtualGrasp
from ..scenarios.grasp_and_release import walled
from ..scenarios.trajectory_tracking import sinusoid
from ..scenarios.virtual_grasp import latched, touches
from .sim import BatchLayout, stack_layouts

_MM = 1e-3  # m per mm


class BatchKinematics:
    """The controller's kinematics of B trials (each trial's own model, its warm start
    taken over): x from the sensed q, J at (q, x), the pad torques.

    Args:
        models: each trial's kinematics (surrogate fingers or a hand of them), as the
            trial's controller holds it (its warm-start cache is copied).
    """

    def __init__(self, models: Sequence[Kinematics]) -> None:
        layouts = [k.finger_rows() for k in models]
        if any(lay is None for lay in layouts):
            raise ValueError("a batch's kinematics are surrogate fingers")
        n, m = models[0].n, models[0].m
        self.trials, self.n, self.m = len(models), n, m
        self.layout: BatchLayout = stack_layouts([lay for lay in layouts if lay is not None],
                                                 n, m)
        first = layouts[0]
        assert first is not None
        # each row's four J entries in its trial's flat n×n J
        self._J_flat = first.J_flat
        self._first = True
        self._q_mm = np.empty_like(self.layout.rows.q)
        self._values = np.empty((self.layout.rows.P.shape[0], 8))

    def pose(self, q: FloatArray, x_guess: FloatArray | None) -> tuple[FloatArray,
                                                                      NDArray[np.bool_]]:
        """x (B, n) from the sensed inputs q (B, n), Newton from ``x_guess`` (B, n), or
        from each trial's last solution when ``None``; and which trials failed."""
        rows, lay = self.layout.rows, self.layout
        np.take(q.reshape(-1), lay.q_rows, out=rows.q)
        if x_guess is not None:
            np.take(x_guess.reshape(-1), lay.x_rows, out=rows.x)
        rows.forward(x_guess is None)
        x = np.empty(self.trials * self.n)
        x[lay.x_rows] = rows.x_out
        return x.reshape(self.trials, self.n), self._failed()

    def jacobian(self, q: FloatArray, x: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """J (B, n, n) at (q, x), and which trials failed."""
        rows, lay = self.layout.rows, self.layout
        np.take(q.reshape(-1), lay.q_rows, out=rows.q)
        np.take(x.reshape(-1), lay.x_rows, out=rows.x)
        rows.jacobian()
        J = np.zeros((self.trials, self.n * self.n))
        J[:, self._J_flat] = rows.J.reshape(self.trials, -1)
        return J.reshape(self.trials, self.n, self.n), self._failed()

    def pad_torques(self, forces: FloatArray, q: FloatArray, x: FloatArray) -> FloatArray:
        """The joint torques (B, n) [N·m] of the pad forces (B, 2·fingers) at (q, x): per
        finger γ₁ = F₁c₁ + F₂(c₂ + L₁ cos x₂), γ₂ = F₂c₂, as each finger's
        ``pad_torques``."""
        rows, lay = self.layout.rows, self.layout
        q_mm = self._q_mm
        np.take(q.reshape(-1), lay.q_rows, out=q_mm)
        q_mm[:, 0] /= _MM
        np.take(x.reshape(-1), lay.x_rows, out=rows.x)
        closure_rows(rows.P, q_mm, rows.x, rows.H, self._values, rows.status)
        c1, c2 = self._values[:, 2] * _MM, self._values[:, 3] * _MM
        F = forces.reshape(-1, 2)
        x2 = rows.x[:, 1]
        out = np.empty(self.trials * self.n)
        out[lay.x_rows[:, 0]] = F[:, 0] * c1 + F[:, 1] * (c2 + rows.P[:, L1_M] * np.cos(x2))
        out[lay.x_rows[:, 1]] = F[:, 1] * c2
        return out.reshape(self.trials, self.n)

    def _failed(self) -> NDArray[np.bool_]:
        failed: NDArray[np.bool_] = (self.layout.rows.status != 0).reshape(
            self.trials, -1).any(axis=1)
        return failed


class BatchTargets:
    """x_d of B trials' scenarios (the same class for every trial): the built-in ones
    computed together, as their ``target`` does; any other asked trial by trial."""

    def __init__(self, scenarios: Sequence[Scenario]) -> None:
        self.scenarios = list(scenarios)
        kind = type(scenarios[0])
        self.kind = kind if all(type(s) is kind for s in scenarios) else None
        if self.kind in (VirtualGrasp, GraspAndRelease):
            self.limits = np.stack([s.limits for s in scenarios])  # type: ignore[attr-defined]
            self.contact = np.zeros(len(scenarios), dtype=bool)
        elif self.kind is TrajectoryTracking:
            tracks = [s for s in scenarios if isinstance(s, TrajectoryTracking)]
            self.center = np.stack([s.center for s in tracks])
            self.amplitude = np.stack([s.amplitude for s in tracks])
            self.phase = np.stack([s.phase for s in tracks])
            self.period = np.array([s.period for s in tracks])[:, None]

    def __call__(self, t: float, x: FloatArray) -> FloatArray:
        """The targets (B, n) at time t [s] and poses x (B, n)."""
        if self.kind is VirtualGrasp:
            self.contact |= touches(x, self.limits)
            return latched(x, self.limits, self.contact)
        if self.kind is GraspAndRelease:
            self.contact |= touches(x, self.limits)
            return walled(x, self.limits)
        if self.kind is TrajectoryTracking:
            return sinusoid(self.center, self.amplitude, self.period, self.phase, t)
        return np.stack([np.asarray(s.target(t, x[b]), dtype=np.float64)
                         for b, s in enumerate(self.scenarios)])


class BatchSafety:
    """[`SafetyFilter`][qprender.control.SafetyFilter]'s armed path over B trials, by the
    filter's own [`armed_rows()`][qprender.control.SafetyFilter.armed_rows] (one ramp for
    the batch, each trial's last set-point its row). A non-finite set-point (the filter's
    ``non_finite_command`` hold) flags its trial instead."""

    def __init__(self, limits: SafetyLimits, trials: int, m: int, dt: float) -> None:
        self._filter = SafetyFilter(limits, m, dt)
        self._last = np.zeros((trials, m))

    def filter(self, desired: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """The set-points to send (B, m) [N], and the trials flagged."""
        out = np.empty_like(self._last)
        flags = np.zeros(out.shape[0], dtype=np.int64)
        self._filter.armed_rows(desired, self._last, out, flags)
        return out, flags != 0

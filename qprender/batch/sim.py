"""B simulated devices stepped together: the simulator's compiled period and sensors over a
batch of trials.

A `SimBatch` is made from B [`Simulator`][qprender.sim.Simulator] objects that
have not been read yet (each made as a single trial would make it: its device, its finger,
its seed), and takes over their state: their rows of surrogate fingers, their warm-start
caches, their noise seeds. Each period is then one call of
[`force_source_period_rows()`][qprender.kernels.finger.force_source_period_rows] and one
of [`read_rows()`][qprender.kernels.sensors.read_rows] for the whole batch, the same
kernels a single simulator calls (a trial's numbers do not depend on the batch it runs in:
tests/test_batch.py). A trial whose physics fails (a singular Jacobian, a kinematic fault)
is flagged in `failed` and its numbers are no longer meaningful; the other trials go on.

What a batch steps: force-source devices of surrogate fingers, a stiffness that couples
the joints of one finger at most, users who are springs to one referent pose shared by the
batch (or relaxed).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..arrays import FloatArray
from ..errors import ConfigurationError
from ..kinematics.surrogate_finger import FingerLayout, FingerRows
from ..sim import Simulator
from ..sim.noise import SensorNoise
from ..sim.simulator import stiffness_rows


@dataclass(frozen=True)
class BatchLayout:
    """Where each trial's fingers sit in the batch's flat vectors: the rows of every
    finger of every trial, each row's (actuated, passive) entries in the flat q and its
    joints in the flat x (both (rows, 2)), and each trial's first (row, joint, actuator)
    (``trials[b]``; ``trials[B]`` the totals)."""

    rows: FingerRows
    q_rows: NDArray[np.int64]
    x_rows: NDArray[np.int64]
    trials: NDArray[np.int64]


def stack_layouts(layouts: Sequence[FingerLayout], n: int, m: int) -> BatchLayout:
    """The batch's rows from each trial's own: parameters and warm-start caches copied, the
    indices offset by the trial's place in the flat vectors (n joints and m actuators a
    trial)."""
    P = np.vstack([lay.rows.P for lay in layouts])
    rows = FingerRows(P)
    rows.cache[...] = np.vstack([lay.rows.cache for lay in layouts])
    q_rows = np.vstack([lay.q_rows + b * n for b, lay in enumerate(layouts)]).astype(np.int64)
    x_rows = np.vstack([lay.x_rows + b * n for b, lay in enumerate(layouts)]).astype(np.int64)
    k = layouts[0].rows.P.shape[0]
    trials = np.array([[b * k, b * n, b * m] for b in range(len(layouts) + 1)], dtype=np.int64)
    for a in (q_rows, x_rows, trials):
        a.flags.writeable = False
    return BatchLayout(rows, q_rows, x_rows, trials)


def _same(sims: Sequence[Simulator], name: str, value: Callable[[Simulator], object]) -> None:
    first = value(sims[0])
    for s in sims[1:]:
        other = value(s)
        same = (np.array_equal(np.asarray(first), np.asarray(other))
                if isinstance(first, np.ndarray) else first == other)
        if not same:
            raise ConfigurationError(name, "must be the same for every trial of a batch")


class SimBatch:
    """B simulated devices stepped by one call per period (see the module docstring).

    Args:
        sims: the trials' simulators, none read or written yet; same device kind, period,
            substeps, force lag and sensors.
        referent: x_r(t) [rad] of every trial's user, one trial's n joints (the batch's
            users are springs to one referent, each with its own stiffness); ``None``
            when every user is relaxed.

    Raises:
        ConfigurationError: a simulator the batch cannot step (naming why).
    """

    def __init__(self, sims: Sequence[Simulator],
                 referent: Callable[[float], FloatArray] | None) -> None:
        if not sims:
            raise ConfigurationError("sims", "a batch needs at least one trial")
        first = sims[0]
        kin = first.kinematics
        n, m = kin.n, kin.m
        for name, value in (("actuator", lambda s: s.actuator), ("dt", lambda s: s.dt),
                            ("substeps", lambda s: s.substeps),
                            ("force_lag", lambda s: s.force_lag),
                            ("force_limit", lambda s: s.force_limit),
                            ("n", lambda s: s.kinematics.n), ("m", lambda s: s.kinematics.m),
                            ("sensors", lambda s: s._sensor_table),
                            ("stop_stiffness", lambda s: float(s.finger.stop_stiffness))):
            _same(sims, name, value)
        for s in sims:
            check_simulator(s)
        layouts = [s._fingers for s in sims]
        users = [s._spring() for s in sims]
        B = len(sims)
        self.trials, self.n, self.m = B, n, m
        self.dt, self.substeps = first.dt, first.substeps
        self.force_limit = first.force_limit
        self.layout = stack_layouts([lay for lay in layouts if lay is not None], n, m)
        self._physics_rows = self.layout.rows

        def flat(get: Callable[[Simulator], FloatArray]) -> FloatArray:
            return np.concatenate([np.asarray(get(s), dtype=np.float64) for s in sims])

        self.q, self.x = flat(lambda s: s._q), flat(lambda s: s._x)
        self.tau, self.gamma_dev = flat(lambda s: s._tau), flat(lambda s: s._gamma_dev)
        self.gamma_u, self.ldot = flat(lambda s: s._gamma_user), flat(lambda s: s._ldot)
        self.works = np.zeros(B * m)
        self.command = np.zeros(B * m)
        blocks = [stiffness_rows(s.finger.stiffness, lay.x_rows)
                  for s, lay in zip(sims, layouts, strict=True) if lay is not None]
        self._K = np.concatenate([np.asarray(k, dtype=np.float64) for k in blocks])
        self._rest, self._D = flat(lambda s: s.finger.rest), flat(lambda s: s.finger.damping)
        self._lower, self._upper = flat(lambda s: s.finger.lower), flat(lambda s: s.finger.upper)
        self._stop_k = float(first.finger.stop_stiffness)
        springs = [u for u in users if u is not None]
        self._relaxed = all(u.referent is None for u in springs) or referent is None
        self._user_k = np.concatenate([u.stiffness_row(n) for u in springs])
        self._referent = referent
        h = self.dt / self.substeps
        self._h = h
        self._alpha = 1.0 - math.exp(-h / first.force_lag) if first.force_lag > 0 else 1.0
        k = self.layout.rows.P.shape[0]
        self._referents = np.zeros((self.substeps, B * n))
        self._J_rows = np.empty((k, 2, 2))
        self._lu, self._swap = np.empty((k, 4)), np.empty(k, dtype=np.int64)
        from ..kernels.finger import PERIOD_SCRATCH, force_source_period_rows
        from ..kernels.sensors import read_rows

        self._period_rows, self._read_rows = force_source_period_rows, read_rows
        self._scratch = np.empty((PERIOD_SCRATCH, max(B * n, 2)))
        self._result = np.zeros((B, 3), dtype=np.int64)
        self._times = np.empty(self.substeps)
        # sensors: the first trial's table and layout, every trial's biases and seed
        self._sensor_table = first._sensor_table
        self._sensor_of, self._noise_at = first._sensor_of, first._noise_at
        self._offsets = np.vstack([s._offsets for s in sims])
        self._noise = SensorNoise([s.seed for s in sims], first._noise.width)
        self.pads = kin.pads
        self._saturated = np.zeros(B, dtype=np.int64)
        self._pad_rows = self.layout.rows.P.shape[0]
        self.t = first.t
        #: trials whose physics failed (their numbers are no longer meaningful)
        self.failed = np.zeros(B, dtype=bool)
        #: kinematic faults per trial (the trial kept its last valid state)
        self.kinematic_faults = np.zeros(B, dtype=np.int64)

    def truth_x(self) -> FloatArray:
        """The simulated finger poses (B, n) [rad] (a copy)."""
        out: FloatArray = self.x.reshape(self.trials, self.n).copy()
        return out

    def actuator_works(self) -> FloatArray:
        """The work each actuator did on its finger so far (B, m) [J] (a copy)."""
        out: FloatArray = self.works.reshape(self.trials, self.m).copy()
        return out

    def read(self) -> FloatArray:
        """Every trial's sensor readings now (B, n + m + pads): q (actuated, then passive),
        the actuator forces, the pad forces; whether a trial's sensors clipped is in
        `saturated`. A fresh array."""
        rows, lay = self._physics_rows, self.layout
        np.take(self.q, lay.q_rows, out=rows.q)
        np.take(self.x, lay.x_rows, out=rows.x)
        np.take(self.gamma_dev, lay.x_rows, out=rows.gamma)
        rows.pad_forces()
        self.failed |= (rows.status != 0).reshape(self.trials, -1).any(axis=1)
        B = self.trials
        out = np.empty((B, self._offsets.shape[1]))
        self._read_rows(self._sensor_table, self._sensor_of, self._noise_at,
                        self.q.reshape(B, self.n), self.tau.reshape(B, self.m),
                        rows.F.reshape(B, -1), self._offsets, self._noise.next(), out,
                        self._saturated)
        return out

    @property
    def saturated(self) -> NDArray[np.int64]:
        """Whether a trial's sensors clipped at the last `read()` (B,)."""
        return self._saturated

    def write(self, force: FloatArray) -> None:
        """Apply each trial's force set-point (B, m) [N] for one period (non-finite values
        as 0, clipped at the force limit, as `Simulator.write` does)."""
        value = np.where(np.isfinite(force), force, 0.0).reshape(-1)
        np.clip(value, -self.force_limit, self.force_limit, out=self.command)
        times, t, h = self._times, self.t, self._h
        for i in range(self.substeps):
            times[i] = t
            t += h
        if not self._relaxed:
            assert self._referent is not None
            by_trial = self._referents.reshape(self.substeps, self.trials, self.n)
            for i in range(self.substeps):
                by_trial[i] = self._referent(float(times[i]))  # every trial's the same
        lay = self.layout
        rows = lay.rows
        self._period_rows(rows.P, rows.cache, lay.q_rows, lay.x_rows, lay.trials, self.q,
                          self.x, self.tau, self.command, self._alpha, self._h, self._K,
                          self._rest, self._lower, self._upper, self._stop_k, self._D,
                          self._relaxed, self._user_k, self._referents, self.works,
                          self.gamma_dev, self.gamma_u, self.ldot, self._J_rows, rows.H,
                          rows.status, self._result, self._lu, self._swap, self._scratch)
        result = self._result
        self.kinematic_faults += result[:, 2]
        self.failed |= (result[:, 1] != 0) | (result[:, 0] != self.substeps)
        self.t = float(times[self.substeps - 1]) + h


def check_simulator(sim: Simulator) -> None:
    """Raise `ConfigurationError` unless a batch steps ``sim``: a force-source device of
    surrogate fingers, a stiffness that couples the joints of one finger at most, a user
    who is a spring (or relaxed)."""
    if sim.actuator != "force_source":
        raise ConfigurationError("actuator", "a batch steps force-source devices")
    if sim._fingers is None:
        raise ConfigurationError("device", "a batch steps devices of surrogate fingers")
    if sim._spring() is None:
        raise ConfigurationError("user", "a batch steps users who are springs (or relaxed)")
    if stiffness_rows(sim.finger.stiffness, sim._fingers.x_rows) is False:
        raise ConfigurationError("finger.stiffness", "a batch steps fingers whose stiffness "
                                 "couples the joints of one finger at most")

"""A hand: several finger models side by side (block-diagonal J)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..errors import ConfigurationError
from .base import FingerChain, Kinematics
from .surrogate_finger import FingerLayout, FingerRows, SurrogateFinger


class Hand(Kinematics):
    """Fingers composed into one device.

    Finger poses are concatenated, x = (x_finger0, x_finger1, ...). Input joints are ordered
    actuated first, as everywhere in qprender: q = (q_a of every finger, then q_p of every
    finger), so J = [J_a J_p] is block-diagonal within each half.

    Args:
        fingers: the finger models (e.g. five `SurrogateFinger`).
    """

    def __init__(self, fingers: Sequence[Kinematics]) -> None:
        if not fingers:
            raise ConfigurationError("fingers", "a hand needs at least one finger")
        self.fingers = list(fingers)
        self._n = sum(f.n for f in self.fingers)
        self._m = sum(f.m for f in self.fingers)
        x_off = np.cumsum([0] + [f.n for f in self.fingers])
        a_off = np.cumsum([0] + [f.m for f in self.fingers])
        p_off = np.cumsum([0] + [f.n - f.m for f in self.fingers])
        self._x_idx = [np.arange(x_off[i], x_off[i + 1]) for i in range(len(self.fingers))]
        # columns of finger i in the hand's q (actuated block, then passive block)
        self._q_idx = [np.concatenate((np.arange(a_off[i], a_off[i + 1]),
                                       self._m + np.arange(p_off[i], p_off[i + 1])))
                       for i in range(len(self.fingers))]
        # each finger's block of J, as an index built once (np.ix_ costs as much as a
        # finger's own Jacobian)
        self._blocks = [np.ix_(xi, qi) for xi, qi in zip(self._x_idx, self._q_idx,
                                                            strict=True)]
        # a hand of surrogate fingers is one call of the compiled closure over its fingers
        # (one row each, the hand's own warm starts); any other finger model, one call each
        self._rows: FingerRows | None = None
        if all(isinstance(f, SurrogateFinger) for f in self.fingers):
            self._rows = FingerRows(np.vstack([f.rows.P for f in self.fingers]))  # type: ignore[attr-defined]
            self._q_rows = np.vstack(self._q_idx)  # (fingers, 2): each finger's q in the hand's
            self._x_rows = np.vstack(self._x_idx)
            # where each finger's J block goes in the hand's J, flat
            self._J_flat = np.concatenate([(xi[:, None] * self._n + qi[None, :]).ravel()
                                           for xi, qi in zip(self._x_idx, self._q_idx,
                                                             strict=True)])

    @property
    def n(self) -> int:
        return self._n

    #: The spacing of the fingers' bases across the hand, for drawing [m].
    FINGER_SPACING = 0.02

    def chains(self) -> tuple[FingerChain, ...]:
        """Each finger's chains, side by side (`FINGER_SPACING` apart), named
        ``finger0``, ``finger1``, … (labelled ``finger 1``, ``finger 2``, …) with their
        joints' indices in the hand's x."""
        out: list[FingerChain] = []
        for i, (finger, idx) in enumerate(zip(self.fingers, self._x_idx, strict=True)):
            for chain in finger.chains():
                out.append(FingerChain(f"finger{i}", tuple(int(idx[j]) for j in chain.joints),
                                       chain.names, chain.lengths,
                                       i * self.FINGER_SPACING + chain.offset,
                                       label=f"finger {i + 1}"))
        return tuple(out)

    @property
    def m(self) -> int:
        return self._m

    @property
    def x_range(self) -> tuple[FloatArray, FloatArray]:
        lo, hi = np.empty(self._n), np.empty(self._n)
        for f, xi in zip(self.fingers, self._x_idx, strict=True):
            lo[xi], hi[xi] = f.x_range
        return lo, hi

    @property
    def q_range(self) -> tuple[FloatArray, FloatArray]:
        lo, hi = np.empty(self._n), np.empty(self._n)
        for f, qi in zip(self.fingers, self._q_idx, strict=True):
            lo[qi], hi[qi] = f.q_range
        return lo, hi

    def _split(self, v: ArrayLike, name: str) -> FloatArray:
        arr = np.asarray(v, dtype=np.float64).reshape(-1)
        if arr.shape != (self._n,):
            raise ConfigurationError(name, f"must have {self._n} entries, got {arr.shape[0]}", v)
        return arr

    def finger_rows(self) -> FingerLayout | None:
        """The hand's surrogate fingers as rows, when every finger is one."""
        if self._rows is None:
            return None
        return FingerLayout(self._rows, self._q_rows, self._x_rows, self._J_flat)

    def _rows_in(self, qv: FloatArray) -> FingerRows | None:
        """The rows with q written in, or ``None`` (not a hand of surrogate fingers, or a
        non-finite q: the fingers' own calls name it)."""
        rows = self._rows
        if rows is None or not np.isfinite(qv).all():
            return None
        np.take(qv, self._q_rows, out=rows.q)
        return rows

    def _raise(self, rows: FingerRows, qv: FloatArray) -> None:
        """The first failed finger's error, as that finger raises it."""
        for i in np.flatnonzero(rows.status):
            f = self.fingers[i]
            f._raise(qv[self._q_idx[i]], int(rows.status[i]), rows.x_out[i])  # type: ignore[attr-defined]

    def forward(self, q: ArrayLike, x_guess: ArrayLike | None = None) -> FloatArray:
        qv = self._split(q, "q")
        xg = None if x_guess is None else self._split(x_guess, "x_guess")
        rows = self._rows_in(qv)
        if rows is not None:
            if xg is not None:
                np.take(xg, self._x_rows, out=rows.x)
            rows.forward(xg is None)
            if rows.status.any():
                self._raise(rows, qv)
            out: FloatArray = np.empty(self._n)
            out[self._x_rows] = rows.x_out
            return out
        x = np.empty(self._n)
        for f, xi, qi in zip(self.fingers, self._x_idx, self._q_idx, strict=True):
            x[xi] = f.forward(qv[qi], None if xg is None else xg[xi])
        return x

    def jacobian(self, q: ArrayLike, x: ArrayLike | None = None) -> FloatArray:
        qv = self._split(q, "q")
        xv = None if x is None else self._split(x, "x")
        rows = self._rows_in(qv)
        if rows is not None:
            if xv is None:
                xv = self.forward(qv)
                np.take(qv, self._q_rows, out=rows.q)
            np.take(xv, self._x_rows, out=rows.x)
            rows.jacobian()
            if rows.status.any():
                self._raise(rows, qv)
            out = np.zeros((self._n, self._n))
            out.ravel()[self._J_flat] = rows.J.ravel()
            return out
        J = np.zeros((self._n, self._n))
        for f, xi, qi, block in zip(self.fingers, self._x_idx, self._q_idx, self._blocks,
                                    strict=True):
            J[block] = f.jacobian(qv[qi], None if xv is None else xv[xi])
        return J

    def inverse(self, x: ArrayLike, q_guess: ArrayLike | None = None) -> FloatArray:
        xv = self._split(x, "x")
        qg = None if q_guess is None else self._split(q_guess, "q_guess")
        q = np.empty(self._n)
        for f, xi, qi in zip(self.fingers, self._x_idx, self._q_idx, strict=True):
            q[qi] = f.inverse(xv[xi], None if qg is None else qg[qi])
        return q

    @property
    def pads(self) -> int:  # type: ignore[override]
        return sum(f.pads for f in self.fingers)

    def pad_forces(self, gamma: ArrayLike, q: ArrayLike, x: ArrayLike) -> FloatArray:
        g, qv, xv = (self._split(v, name) for v, name in ((gamma, "gamma"), (q, "q"), (x, "x")))
        rows = self._rows_in(qv)
        if rows is not None:
            np.take(xv, self._x_rows, out=rows.x)
            np.take(g, self._x_rows, out=rows.gamma)
            rows.pad_forces()
            if rows.status.any():
                self._raise(rows, qv)
            forces: FloatArray = rows.F.ravel().copy()
            return forces
        return np.concatenate([f.pad_forces(g[xi], qv[qi], xv[xi])
                               for f, xi, qi in zip(self.fingers, self._x_idx, self._q_idx,
                                                    strict=True)])

    def pad_torques(self, forces: ArrayLike, q: ArrayLike, x: ArrayLike) -> FloatArray:
        """Joint torques [N·m] from the pad forces of every finger (the inverse of
        `pad_forces()`; each finger needs a ``pad_torques`` of its own)."""
        F = np.asarray(forces, dtype=np.float64).reshape(-1)
        if F.shape != (self.pads,):
            raise ConfigurationError("forces", f"must have {self.pads} entries, got "
                                     f"{F.shape[0]}", forces)
        qv, xv = self._split(q, "q"), self._split(x, "x")
        out = np.empty(self._n)
        start = 0
        for f, xi, qi in zip(self.fingers, self._x_idx, self._q_idx, strict=True):
            out[xi] = f.pad_torques(F[start:start + f.pads], qv[qi], xv[xi])  # type: ignore[attr-defined]
            start += f.pads
        return out

    def workspace_samples(self, count: int = 256, seed: int = 0) -> FloatArray:
        """Each finger's own samples (independent seeds), combined."""
        out = np.empty((count, self._n))
        for i, (f, qi) in enumerate(zip(self.fingers, self._q_idx, strict=True)):
            out[:, qi] = f.workspace_samples(count, seed + 7919 * i)
        return out

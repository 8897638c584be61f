"""Least squares on the hot path (LAPACK's ``gelsd`` called directly), and `clip()`.

``numpy.linalg.lstsq`` calls the same routine (an SVD-based solve with a relative
singular-value cut-off) but spends more time in its Python wrapper than LAPACK spends on
these 2×1 to 20×20 systems. `lstsq()` keeps its meaning (same routine, same cut-off,
same rank) and sizes the work arrays once per shape. A single column (one finger's passive
joint) needs no SVD: its one singular value is ‖a‖, and x = (a/‖a‖)·b / ‖a‖, a compiled
loop
([`qprender.kernels.compiled.lstsq_one_column()`][qprender.kernels.compiled.lstsq_one_column]).
``tests/test_linalg.py``
checks both against ``numpy.linalg.lstsq``, one-column, rank-deficient and non-finite
inputs included.
"""

from __future__ import annotations

import importlib
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import lapack

from . import kernels
from .arrays import FloatArray


@lru_cache(maxsize=64)
def _workspace(rows: int, cols: int, nrhs: int) -> tuple[int, int]:
    work, iwork, info = lapack.dgelsd_lwork(rows, cols, nrhs)
    if info != 0:  # pragma: no cover - LAPACK refuses only impossible sizes
        raise ValueError(f"dgelsd workspace query failed for a {rows}×{cols} system")
    return max(int(work), 1), max(int(iwork), 1)


def _numpy_clip_ufunc() -> np.ufunc:
    """numpy's clip ufunc, which numpy.clip calls through its Python wrappers."""
    try:
        umath = importlib.import_module("numpy._core.umath")  # numpy >= 2
    except ImportError:  # pragma: no cover - numpy 1.x
        umath = importlib.import_module("numpy.core.umath")
    ufunc: np.ufunc = umath.clip
    return ufunc


_clip_ufunc = _numpy_clip_ufunc()


def clip(a: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> FloatArray:
    """``numpy.clip(a, lower, upper)`` without its Python wrappers (1–2 µs a call here):
    numpy's own clip ufunc, so NaN propagates, ``upper`` wins where the bounds cross and a
    −0.0 inside [0, 0] stays −0.0, as in numpy.clip (min(max()) made it +0.0: a hypothesis
    case found it). ``tests/test_linalg.py`` checks it against ``numpy.clip`` bit for bit."""
    out: FloatArray = _clip_ufunc(a, lower, upper)
    return out


def lstsq(a: FloatArray, b: FloatArray, rcond: float | None = None) -> tuple[FloatArray, int]:
    """The minimum-norm least-squares solution of ``a x ≈ b`` and the rank of ``a``.

    Args:
        a: shape (rows, cols).
        b: shape (rows,) or (rows, k).
        rcond: singular values below ``rcond`` × the largest count as zero; ``None`` uses
            machine epsilon × max(rows, cols), as numpy does.

    Returns:
        ``x`` of shape (cols,) or (cols, k), and the effective rank. NaN in ``x`` (and rank
        0) when LAPACK does not converge or the input is not finite, never an exception:
        callers on the hot path turn NaN into a status.
    """
    rows, cols = a.shape
    vector = b.ndim == 1
    if cols == 1 and vector and rows > 0:  # no SVD: the one singular value is ‖a‖
        return kernels.lstsq_one_column(a[:, 0], b)
    rhs = b.reshape(rows, 1) if vector else b
    nrhs = rhs.shape[1]
    if rcond is None:
        rcond = float(np.finfo(np.float64).eps) * max(rows, cols)
    if rows < cols:  # gelsd writes the solution into b: give it room for cols rows
        rhs = np.vstack((rhs, np.zeros((cols - rows, nrhs))))

    def shaped(x: FloatArray, rank: int) -> tuple[FloatArray, int]:
        return (x[:, 0].copy() if vector else x.copy()), rank

    if rows == 0 or cols == 0:
        return shaped(np.zeros((cols, nrhs)), 0)
    if not (np.isfinite(a).all() and np.isfinite(rhs).all()):
        return shaped(np.full((cols, nrhs), np.nan), 0)
    lwork, liwork = _workspace(rows, cols, nrhs)
    sol, _, rank, info = lapack.dgelsd(a, rhs, lwork, liwork, cond=rcond)
    if info != 0:
        return shaped(np.full((cols, nrhs), np.nan), 0)
    return shaped(sol[:cols], int(rank))

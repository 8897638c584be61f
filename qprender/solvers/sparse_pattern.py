"""Dense matrices as CSC with a fixed full pattern, so that kept workspaces can be updated.

scipy drops explicit zeros when it converts a dense matrix; a workspace set up that way
cannot take the next step's values when an entry moves away from zero. These helpers keep
every entry (or every upper-triangular entry of a Hessian) in the pattern.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..arrays import FloatArray


class DensePattern:
    """Full CSC pattern of an r×c matrix (column-major values)."""

    def __init__(self, rows: int, cols: int) -> None:
        self.shape = (rows, cols)
        self.indptr = np.arange(0, rows * cols + 1, rows if rows else 1, dtype=np.int64)
        if rows == 0:
            self.indptr = np.zeros(cols + 1, dtype=np.int64)
        self.indices = np.tile(np.arange(rows, dtype=np.int64), cols)

    def values(self, M: FloatArray) -> FloatArray:
        return np.ascontiguousarray(M.T).reshape(-1)

    def matrix(self, M: FloatArray) -> sp.csc_matrix:
        return sp.csc_matrix((self.values(M), self.indices, self.indptr), shape=self.shape)


class UpperPattern:
    """Upper-triangular CSC pattern of a d×d symmetric matrix (column-major values)."""

    def __init__(self, d: int) -> None:
        cols = np.concatenate([np.full(j + 1, j) for j in range(d)]) if d else np.zeros(0)
        rows = np.concatenate([np.arange(j + 1) for j in range(d)]) if d else np.zeros(0)
        self.rows, self.cols = rows.astype(np.int64), cols.astype(np.int64)
        self.indptr = np.concatenate(([0], np.cumsum(np.arange(1, d + 1)))).astype(np.int64)
        self.shape = (d, d)

    def values(self, P: FloatArray) -> FloatArray:
        return np.ascontiguousarray(P[self.rows, self.cols])

    def matrix(self, P: FloatArray) -> sp.csc_matrix:
        return sp.csc_matrix((self.values(P), self.rows, self.indptr), shape=self.shape)

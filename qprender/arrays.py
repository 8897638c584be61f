"""The array types every layer shares: the ground module, importing nothing of qprender's."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: A float64 array of any shape (vectors, matrices, batches).
FloatArray = NDArray[np.float64]

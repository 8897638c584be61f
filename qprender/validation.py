"""Parameter checks shared by strategies and constraints (errors name the field)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .arrays import FloatArray
from .errors import ConfigurationError


def positive_parameter(value: ArrayLike, field: str) -> FloatArray:
    """A scalar or vector parameter that must be finite and > 0, as a 1-D array."""
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    except (TypeError, ValueError):
        raise ConfigurationError(field, f"must be a number or a list of numbers, got {value!r}",
                                 value) from None
    if arr.ndim != 1 or arr.size == 0:
        raise ConfigurationError(field, f"must be a scalar or a vector, got shape {arr.shape}",
                                 value)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ConfigurationError(field, f"must be finite and > 0 (got {value!r})", value)
    return arr


def broadcast(param: FloatArray, size: int, field: str) -> FloatArray:
    """Expand a 1-entry parameter to ``size`` entries; check a vector's length. The result
    is always a new array (never the parameter itself)."""
    if param.size == 1:
        return np.full(size, float(param[0]))
    if param.size != size:
        raise ConfigurationError(field, f"has {param.size} entries but the device needs {size}",
                                 param)
    out: FloatArray = param.copy()
    return out


class Broadcasts:
    """A parameter broadcast (`broadcast()`) to each size it is asked for, made once per
    size and read-only: a constant of every control step.

    Args:
        param: the parameter, one entry or ``size`` entries.
        field: its name, for the error when a size does not fit.
    """

    def __init__(self, param: FloatArray, field: str) -> None:
        self._param, self._field = param, field
        self._by_size: dict[int, FloatArray] = {}

    def __call__(self, size: int) -> FloatArray:
        out = self._by_size.get(size)
        if out is None:
            out = broadcast(self._param, size, self._field)
            out.setflags(write=False)
            self._by_size[size] = out
        return out

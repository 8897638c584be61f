"""The simulator's sensors, compiled: one call reads every sensor of every trial of a batch.

A reading is ``clip(resolution · rint((value + offset + (0 + σ · noise)) / resolution),
lower, upper)`` ([`SensorModel`][qprender.sim.sensors.SensorModel]), flagged as saturated when the
clip changed it. The values of one trial are its input joints q (actuated strokes first,
then the potentiometers), its actuator forces and its pad forces, in this order, which is
also the order of a [`Measurement`][qprender.device.Measurement]'s vectors and of a period's
noise row (`SensorNoise`). ``tests/test_sim.py`` keeps the numpy
form as the oracle (bit for bit).

Compiled eagerly with ``cache=True`` on import; a [`Simulator`][qprender.sim.Simulator] imports
this module when it is made, never inside a period.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numba
import numpy as np
from numba import types
from numpy.typing import NDArray

from ..arrays import FloatArray

#: Columns of a sensor row: quantisation step, noise standard deviation, range.
RESOLUTION, NOISE_STD, LOWER, UPPER = range(4)
#: Rows of the sensor table, in the order of a trial's values.
STROKE, POT, FORCE, FSR = range(4)
#: The sensors' names, in that order.
NAMES = ("stroke", "pot", "force", "fsr")
#: A value without noise has this noise index.
NO_NOISE = -1

_M = types.Array(types.float64, 2, "A", readonly=True)
_WM = types.Array(types.float64, 2, "A")
_I = types.Array(types.int64, 1, "A", readonly=True)
_WI = types.Array(types.int64, 1, "A")


@numba.njit((_M, _I, _I, _M, _M, _M, _M, _M, _WM, _WI), cache=True, nogil=True)
def _read_rows(sensors: Any, sensor_of: Any, noise_at: Any, q: Any, tau: Any, pads: Any,
               offsets: Any, noise: Any, out: Any, saturated: Any) -> None:
    n, m = q.shape[1], tau.shape[1]
    for b in range(q.shape[0]):
        flag = 0
        for i in range(out.shape[1]):
            if i < n:
                value = q[b, i]
            elif i < n + m:
                value = tau[b, i - n]
            else:
                value = pads[b, i - n - m]
            s = sensor_of[i]
            k = noise_at[i]
            step = sensors[s, RESOLUTION]
            noisy = value + offsets[b, i] + (0.0 + sensors[s, NOISE_STD] * noise[b, k]
                                             if k != NO_NOISE else 0.0)
            quantised = step * np.rint(noisy / step)
            # numpy's clip (qprender.linalg.clip): a value equal to a bound is kept (a
            # -0.0 stays -0.0), the upper bound wins, a NaN stays NaN and reads as clipped
            clipped = quantised
            if clipped < sensors[s, LOWER]:
                clipped = sensors[s, LOWER]
            if clipped > sensors[s, UPPER]:
                clipped = sensors[s, UPPER]
            if clipped != quantised:
                flag = 1
            out[b, i] = clipped
        saturated[b] = flag


def read_rows(sensors: FloatArray, sensor_of: Any, noise_at: Any, q: FloatArray,
              tau: FloatArray, pads: FloatArray, offsets: FloatArray, noise: FloatArray,
              out: FloatArray, saturated: Any) -> None:
    """Every reading of B trials into ``out`` (B, N) and whether any of a trial's readings
    was clipped into ``saturated`` (B,).

    Args:
        sensors: the sensor table (4, 4): a row per sensor (`STROKE`, `POT`,
            `FORCE`, `FSR`), its columns `RESOLUTION`,
            `NOISE_STD`, `LOWER`, `UPPER`.
        sensor_of: each value's sensor row (N,), int64.
        noise_at: each value's column in the noise row (N,), `NO_NOISE` for none.
        q: input joints (B, n); tau: actuator forces (B, m); pads: pad forces (B, P);
            N = n + m + P.
        offsets: each value's sensor bias (B, N).
        noise: this period's standard normals (B, W).
    """
    _read_rows(sensors, sensor_of, noise_at, q, tau, pads, offsets, noise, out, saturated)


def sizes(m: int, n: int, pads: int) -> dict[str, int]:
    """How many values each sensor (`NAMES`, in order) reads in a trial of n input
    joints, m actuators and ``pads`` pads."""
    return dict(zip(NAMES, (m, n - m, m, pads), strict=True))


def layout(m: int, n: int, pads: int, noisy: Sequence[bool]
           ) -> tuple[NDArray[np.int64], NDArray[np.int64], int]:
    """(sensor_of, noise_at, width) for a trial of n input joints, m actuators and ``pads``
    pads whose four sensors (stroke, pot, force, fsr) are ``noisy`` or not: the noise
    columns follow the values' order, a noiseless sensor taking none."""
    if len(noisy) != 4:
        raise ValueError(f"one flag per sensor (stroke, pot, force, fsr), got {len(noisy)}")
    counts = tuple(sizes(m, n, pads).values())
    sensor_of = np.concatenate([np.full(size, s, dtype=np.int64)
                                for s, size in enumerate(counts)])
    noise_at = np.full(sensor_of.shape[0], NO_NOISE, dtype=np.int64)
    where, width = 0, 0
    for size, has_noise in zip(counts, noisy, strict=True):
        if has_noise:
            noise_at[where:where + size] = np.arange(width, width + size)
            width += size
        where += size
    return sensor_of, noise_at, width

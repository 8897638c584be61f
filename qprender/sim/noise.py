"""Sensor noise with one random stream per trial, drawn in blocks.

Each trial (row of a batch) has its own generator, seeded by the trial's own seed: its
numbers do not depend on which batch it ran in, how the batch was chunked, or how many
workers ran it. A period's noise is one row of ``width`` standard normals; the rows are
drawn `BLOCK` periods at a time, which gives exactly the numbers, in the same order,
of drawing each period's values one call at a time (numpy's generators fill an array
element by element from one stream), at one generator call per block instead of one per
sensor per period.

The simulator is a batch of one ([`Simulator`][qprender.sim.simulator.Simulator] holds a
`SensorNoise` of one trial); the sensors scale their columns of the row by their noise
level ([`qprender.kernels.sensors.read_rows()`][qprender.kernels.sensors.read_rows]).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..arrays import FloatArray

#: Periods of noise drawn per generator call.
BLOCK = 1024


class SensorNoise:
    """Standard normal noise for a batch of trials, one generator each.

    Args:
        seeds: one seed per trial (anything `numpy.random.default_rng()` takes).
        width: noise values per trial per period (0: no noise, no draws).
        block: periods drawn per generator call.

    Attributes:
        width: noise values per trial per period.
    """

    def __init__(self, seeds: Sequence[int | Sequence[int]], width: int,
                 block: int = BLOCK) -> None:
        if width < 0 or block < 1:
            raise ValueError(f"width ≥ 0 and block ≥ 1 (got {width}, {block})")
        self.width, self.block = int(width), int(block)
        self._rngs = [np.random.default_rng(s) for s in seeds]
        self._blocks = np.empty((len(self._rngs), self.block, self.width))
        self._next = self.block  # the first period draws the first block

    @property
    def trials(self) -> int:
        """The batch size B."""
        return len(self._rngs)

    def next(self) -> FloatArray:
        """This period's noise, (B, width): a view, valid until the next call."""
        if self._next == self.block:
            if self.width:
                for b, rng in enumerate(self._rngs):
                    rng.standard_normal(out=self._blocks[b])
            self._next = 0
        row = self._blocks[:, self._next]
        self._next += 1
        return row

"""The constraint interface: each constraint contributes inequality rows to the QP."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

from ..arrays import FloatArray
from ..problem import AffineMap, InequalityRows
from ..state import RenderState


@dataclass(frozen=True)
class RowContext:
    """What a constraint may read when it writes its rows.

    Attributes:
        state: the device state of this step.
        actuator_map: τ_a = M z + c of the strategy.
        pose_map: x* = M z + c for strategies with a pose variable, else ``None``.
        tau_prev: the actuator command the renderer emitted on the previous step (zeros on
            the first step) [N or N·m].
    """

    state: RenderState
    actuator_map: AffineMap
    pose_map: AffineMap | None
    tau_prev: FloatArray


class Constraint(ABC):
    """A set of inequality rows lower ≤ G z ≤ upper added to every step's QP."""

    #: Name used in configs and logs.
    name: ClassVar[str]
    #: True when the rows are on the proxy pose (only strategies with a pose variable).
    requires_pose_variable: ClassVar[bool] = False

    @abstractmethod
    def rows(self, ctx: RowContext) -> InequalityRows:
        """The rows at this step, written on the strategy's decision variable z."""

    def observe(self, state: RenderState, tau_prev: FloatArray) -> None:  # noqa: B027
        """Bookkeeping before the rows of a step are built (default: nothing)."""

    def reset(self) -> None:  # noqa: B027
        """Forget any state kept between steps (default: nothing)."""

    def actuator_limit(self, m: int) -> FloatArray | None:
        """A hard per-actuator |τ_a| bound this constraint guarantees, if any."""
        return None

    def toward_zero(self, tau_prev: FloatArray) -> FloatArray | None:
        """When no answer can be trusted, the command nearest zero this constraint allows
        from ``tau_prev`` (``None``: zero itself, the default)."""
        return None

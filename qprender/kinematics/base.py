"""The kinematics interface: finger pose x from device input joints q, and J = ∂x/∂q.

Conventions (SI at the API): x are finger joint angles [rad]; q = (q_a, q_p) are the device's
input joints, actuated first (a linear stroke [m] or an angle [rad]), then passive [rad].
``jacobian(q)`` is n×n with the actuated columns first, so ``J[:, :m]`` is J_a and
``J[:, m:]`` is J_p of [`qprender.RenderState`][qprender.RenderState].
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..state import RenderState

if TYPE_CHECKING:
    from .surrogate_finger import FingerLayout


@dataclass(frozen=True)
class FingerChain:
    """A finger drawn as a planar serial chain (for a viewer's 3D scene, not for control):
    its joints in order from the palm, each turning the links after it about the chain's
    axis by its angle in x, each followed by a link.

    Attributes:
        name: the finger's name (a frame's prefix: ``"finger"``, ``"finger2"``).
        joints: each joint's index in x, from the palm out.
        names: each joint's human name (``"MCP"``, ``"PIP"``).
        lengths: the link after each joint [m] (the last ends at the fingertip).
        offset: the chain's base across the hand [m] (fingers side by side).
        label: the finger as a reader names it (``"index"``, ``"finger 3"``), for figures.
    """

    name: str
    joints: tuple[int, ...]
    names: tuple[str, ...]
    lengths: tuple[float, ...]
    offset: float = 0.0
    label: str = ""


class Kinematics(ABC):
    """A device's kinematic model. A model that stores its workspace bounds in
    ``_x_lo``/``_x_hi`` (finger) and ``_q_lo``/``_q_hi`` (inputs) gets `x_range` and
    `q_range` from here; a composite (the hand) overrides them."""

    _x_lo: FloatArray
    _x_hi: FloatArray
    _q_lo: FloatArray
    _q_hi: FloatArray

    @property
    @abstractmethod
    def n(self) -> int:
        """Number of finger joints."""

    @property
    @abstractmethod
    def m(self) -> int:
        """Number of actuated input joints."""

    def finger_rows(self) -> FingerLayout | None:
        """The model as rows of the compiled surrogate-finger closure, when it is made of
        surrogate fingers (the simulator then steps them in one compiled call), else
        ``None``."""
        return None

    @property
    def x_range(self) -> tuple[FloatArray, FloatArray]:
        """(lower, upper) finger joint angles of the device workspace [rad]."""
        return self._x_lo.copy(), self._x_hi.copy()

    @property
    def q_range(self) -> tuple[FloatArray, FloatArray]:
        """(lower, upper) input joints over the workspace [m or rad]."""
        return self._q_lo.copy(), self._q_hi.copy()

    @abstractmethod
    def forward(self, q: ArrayLike, x_guess: ArrayLike | None = None) -> FloatArray:
        """Finger pose x [rad] for input joints q (a closure solve, warm-started).

        Raises:
            KinematicsError: no converged solution, or one outside the workspace.
        """

    @abstractmethod
    def jacobian(self, q: ArrayLike, x: ArrayLike | None = None) -> FloatArray:
        """J = ∂x/∂q at q (n×n, actuated columns first) [rad/m or rad/rad]. ``x`` is the pose
        at q when the caller already has it (saves a closure solve)."""

    @abstractmethod
    def inverse(self, x: ArrayLike, q_guess: ArrayLike | None = None) -> FloatArray:
        """Input joints q for finger pose x (a closure solve, warm-started).

        Raises:
            KinematicsError: no converged solution, or x outside the workspace.
        """

    def chains(self) -> tuple[FingerChain, ...]:
        """The device's fingers as planar chains, for drawing; ``()`` (the default) when the
        model has none to give (a viewer then shows no finger)."""
        return ()

    #: Number of pressure pads (FSRs) the device has; `pad_forces()` returns that many.
    pads: int = 0

    def pad_forces(self, gamma: ArrayLike, q: ArrayLike, x: ArrayLike) -> FloatArray:
        """Normal forces at the pads [N] that transmit the finger torque ``gamma`` [N·m]
        (empty when the device has no pads)."""
        return np.zeros(self.pads)

    def workspace_samples(self, count: int = 256, seed: int = 0) -> FloatArray:
        """Input-joint vectors spread over the workspace, shape (count, n): finger poses drawn
        uniformly in `x_range` (seeded), mapped through `inverse()`."""
        rng = np.random.default_rng(seed)
        lo, hi = self.x_range
        xs = rng.uniform(lo, hi, size=(count, self.n))
        # sweep nearby poses in order so that each inverse warm-starts from the last
        order = np.lexsort(xs.T[::-1])
        out = np.empty((count, self.n))
        guess = None
        for i in order:
            guess = self.inverse(xs[i], guess)
            out[i] = guess
        return out

    def render_state(self, q: ArrayLike, **kwargs: object) -> RenderState:
        """The `RenderState` at input joints q (extra keyword arguments pass through)."""
        x = self.forward(q)
        J = self.jacobian(q, x)
        return RenderState(x, J[:, : self.m], J[:, self.m:], **kwargs)  # type: ignore[arg-type]

"""The pieces a rendering QP is built from, and the assembled problem.

Every strategy's QP has the same shape in its decision variable z (size d):

$$
\\min_z \\tfrac12 z^T P z + q^T z \\quad \\text{s.t.}\\quad A z = b,\\quad
l \\le G z \\le u,
$$

and the actuator command is the affine map τ_a = M z + c. Constraints on τ_a are written once
against (M, c); see [`qprender.constraints`][qprender.constraints].
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from . import kernels
from .arrays import FloatArray

if TYPE_CHECKING:
    import qpsolvers


@functools.lru_cache(maxsize=64)
def identity(n: int) -> FloatArray:
    """The n×n identity, made once per n and read-only: a constant block of a strategy's
    terms (the renderer copies terms into its own buffers)."""
    eye = np.eye(n)
    eye.setflags(write=False)
    return eye


@functools.lru_cache(maxsize=64)
def zeros(k: int) -> FloatArray:
    """A zero vector of length k, made once per k and read-only (see `identity()`)."""
    out = np.zeros(k)
    out.setflags(write=False)
    return out


class Objective(NamedTuple):
    """½ zᵀ P z + qᵀ z, with P symmetric positive definite (d×d)."""

    P: FloatArray
    q: FloatArray


class Equality(NamedTuple):
    """A z = b: the underactuation rows (p×d), p = n − m. ``A`` has 0 rows when none apply."""

    A: FloatArray
    b: FloatArray


def normalized_rows(eq: Equality) -> tuple[Equality, bool]:
    """Scale each row of A z = b to unit norm (same feasible set, better conditioned and
    independent of the scale of J_p or K_st). Returns the rows and whether one vanished
    (its norm at most 1e-300 + 1e-14 of the largest; it is kept as it is).

    A compiled loop
    ([`qprender.kernels.compiled.normalize_rows()`][qprender.kernels.compiled.normalize_rows]),
    which the renderer's
    plan also writes its buffers with; ``tests/test_problem.py`` keeps the numpy form as
    the oracle.
    """
    if eq.A.shape[0] == 0:
        return eq, False
    A, b = np.empty(eq.A.shape), np.empty(eq.b.shape)
    return Equality(A, b), kernels.normalize_rows(eq.A, eq.b, A, b)


class AffineMap(NamedTuple):
    """y = M z + c. Used for the actuator map τ_a(z) and the proxy-pose map x*(z)."""

    M: FloatArray
    c: FloatArray

    def __call__(self, z: FloatArray) -> FloatArray:
        return self.M @ z + self.c


class InequalityRows(NamedTuple):
    """lower ≤ G z ≤ upper (r×d); bounds may be ±inf."""

    G: FloatArray
    lower: FloatArray
    upper: FloatArray

    @staticmethod
    @functools.lru_cache(maxsize=16)
    def empty(d: int) -> InequalityRows:
        """No rows on d variables (made once per d; its arrays are empty)."""
        return InequalityRows(np.zeros((0, d)), np.zeros(0), np.zeros(0))

    @staticmethod
    def on_map(amap: AffineMap, lower: FloatArray, upper: FloatArray) -> InequalityRows:
        """Rows lower ≤ M z + c ≤ upper, rewritten on z."""
        return InequalityRows(amap.M, lower - amap.c, upper - amap.c)

    @staticmethod
    def stack(rows: list[InequalityRows], d: int) -> InequalityRows:
        if not rows:
            return InequalityRows.empty(d)
        if len(rows) == 1:
            return rows[0]
        return InequalityRows(
            np.vstack([r.G for r in rows]),
            np.concatenate([r.lower for r in rows]),
            np.concatenate([r.upper for r in rows]),
        )


@dataclass(frozen=True)
class QP:
    """A convex QP in the form every backend takes (see the module docstring).

    ``packed`` is set only by `packed_qp()`: one flat array holding exactly the entries
    of P, q, A, b and G, whose slices they are (see [`RenderPlan`][qprender.plan.RenderPlan]);
    `is_finite()` then reduces it once. It is not an ``__init__`` field, so a QP made
    from another (``dataclasses.replace``) never carries a stale one.
    """

    P: FloatArray
    q: FloatArray
    A: FloatArray
    b: FloatArray
    G: FloatArray
    lower: FloatArray
    upper: FloatArray
    packed: FloatArray | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def d(self) -> int:
        """Number of decision variables."""
        return int(self.q.shape[0])

    @property
    def has_inequalities(self) -> bool:
        """True when the QP has at least one inequality row."""
        return bool(self.G.shape[0] > 0)

    def one_sided(self) -> tuple[FloatArray, FloatArray, tuple[bool, ...]]:
        """The inequality rows as G' z ≤ h', keeping only finite bounds: [G_u; −G_l],
        [u; −l]; and the finite-bound pattern (the upper mask, then the lower mask), which
        changes the problem's structure when it changes."""
        up = np.isfinite(self.upper)
        lo = np.isfinite(self.lower)
        G = np.vstack((self.G[up], -self.G[lo]))
        h = np.concatenate((self.upper[up], -self.lower[lo]))
        return G, h, tuple(up.tolist()) + tuple(lo.tolist())

    def to_qpsolvers(self, copy: bool = True) -> qpsolvers.Problem:
        """This QP as a ``qpsolvers.Problem`` (min ½zᵀPz + qᵀz s.t. G z ≤ h, A z = b; no
        rows of a kind: ``None``) for ``qpsolvers.solve_problem`` with any solver qpsolvers
        has (``pip install qprender[solvers]``). A QP with no rows at all gets the vacuous
        row 0·z ≤ 1: qpsolvers answers an unconstrained QP with SciPy's LSQR at its default
        tolerance instead of the solver it is asked for. ``copy=False`` shares P, q, A and
        b (the generic backend's way, a step's buffers).

        Raises:
            ImportError: qpsolvers is not installed.
        """
        import qpsolvers

        G, h, _ = self.one_sided()
        has_eq = self.A.shape[0] > 0
        if not has_eq and G.shape[0] == 0:
            G, h = np.zeros((1, self.d)), np.ones(1)

        def own(a: FloatArray) -> FloatArray:
            return a.copy() if copy else a

        return qpsolvers.Problem(
            own(self.P), own(self.q),
            G if G.shape[0] else None, h if G.shape[0] else None,
            own(self.A) if has_eq else None, own(self.b) if has_eq else None)

    def is_finite(self) -> bool:
        """True when every entry of P, q, A, b, G is finite and no bound is NaN."""
        # a sum is finite only if every term is (barring overflow, which the exact check
        # below then settles): one reduction per array instead of an isfinite pass, or one
        # in all when the data are packed (np.add.reduce is what ndarray.sum calls,
        # without its Python wrapper; its float64 result is a float for math)
        add = np.add.reduce
        if self.packed is not None:
            total = add(self.packed, None)
        else:
            total = add(self.P, None) + add(self.q, None) + add(self.A, None) \
                + add(self.b, None) + add(self.G, None)
        if not math.isfinite(total) and not (
            np.isfinite(self.P).all() and np.isfinite(self.q).all()
            and np.isfinite(self.A).all() and np.isfinite(self.b).all()
            and np.isfinite(self.G).all()
        ):
            return False
        # bounds may be infinite but never NaN: lower is −inf or finite and upper +inf or
        # finite, so Σlower − Σupper is NaN only for a NaN (or an odd +inf lower bound,
        # which the exact check then clears)
        if not math.isnan(add(self.lower, None) - add(self.upper, None)):
            return True
        return not (np.isnan(self.lower).any() or np.isnan(self.upper).any())


def packed_qp(data: FloatArray, P: FloatArray, q: FloatArray, A: FloatArray, b: FloatArray,
              G: FloatArray, lower: FloatArray, upper: FloatArray) -> QP:
    """A QP whose P, q, A, b and G are slices of the one flat array ``data``, which holds
    exactly their entries (its finiteness check then reduces ``data`` once)."""
    qp = QP(P, q, A, b, G, lower, upper)
    object.__setattr__(qp, "packed", data)  # frozen, and not an __init__ field
    return qp


@dataclass(frozen=True)
class ClosedForm:
    """The equality-only solution of a strategy's QP.

    Attributes:
        z: the solution.
        rank_deficient: the underactuation rows (or J) were rank-deficient and a
            pseudo-inverse (minimum-norm) solution was used.
    """

    z: FloatArray
    rank_deficient: bool = False


@dataclass(frozen=True)
class StrategyTerms:
    """What a strategy contributes at one state: objective, underactuation rows, maps, and
    the desired torque γ_d = K_i (x_d − x) it was built for."""

    objective: Objective
    equality: Equality
    actuator_map: AffineMap
    pose_map: AffineMap | None
    closed_form: Callable[[], ClosedForm]
    gamma_d: FloatArray


@dataclass(frozen=True)
class RenderProblem:
    """The assembled problem of one rendering step: inspect it, or hand it to a solver.

    Attributes:
        qp: the QP on z.
        actuator_map: τ_a = M z + c.
        pose_map: x* = M z + c for strategies with a pose variable, else ``None``.
        gamma_d: desired torque K_i (x_d − x) [N·m].
        closed_form: computes the strategy's equality-only closed form (lazily).
        actuator_limit: per-actuator |τ_a| limit from
            [`ActuatorSaturation`][qprender.ActuatorSaturation],
            or ``None``.
        rank_deficient: an underactuation row vanished (e.g. K_st = 0 or a zero J_p column).
    """

    qp: QP
    actuator_map: AffineMap
    pose_map: AffineMap | None
    gamma_d: FloatArray
    closed_form: Callable[[], ClosedForm]
    actuator_limit: FloatArray | None = None
    rank_deficient: bool = False

    @property
    def m(self) -> int:
        """Number of actuators."""
        return int(self.actuator_map.c.shape[0])

    def to_qpsolvers(self) -> qpsolvers.Problem:
        """The QP on z as a ``qpsolvers.Problem`` (`QP.to_qpsolvers()`), as mink's
        ``build_ik`` hands over its problem: solve it with ``qpsolvers.solve_problem`` and
        any solver, then map its z to the command with `actuator_map`.

        Example:
            >>> import numpy as np, qpsolvers, qprender as qr  # doctest: +SKIP
            >>> problem = qr.Renderer(qr.ForceSpace(0.5)).build(state, x_d)
            >>> z = qpsolvers.solve_problem(problem.to_qpsolvers(), solver="daqp").x
            >>> tau_a = problem.actuator_map(z)
        """
        return self.qp.to_qpsolvers()

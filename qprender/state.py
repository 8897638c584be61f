"""What a renderer reads (`RenderState`) and what it returns (`Proxy`).

Notation (SI units): ``x`` finger joint angles [rad], ``J = [J_a J_p] = ∂x/∂q`` the device
Jacobian at the current pose, actuated columns first. An actuated input joint may be a
linear stroke (then its column is in rad/m and its force in N) or a rotation (rad/rad, N·m).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from . import kernels
from .arrays import FloatArray
from .errors import InvalidStateError
from .linalg import lstsq

#: J is treated as singular (and the state as degenerate) below this reciprocal condition number.
RCOND_DEGENERATE = 1e-10


def as_vector(value: ArrayLike, name: str, size: int | None = None) -> FloatArray:
    """Return ``value`` as a finite 1-D float64 array, or raise `InvalidStateError`."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidStateError(name, f"must be an array of numbers ({exc})") from None
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise InvalidStateError(name, f"must be a vector, got shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise InvalidStateError(name, f"must have length {size}, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise InvalidStateError(name, f"must be finite; non-finite entries at {bad}")
    return arr


def _as_matrix(value: ArrayLike, name: str, rows: int) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidStateError(name, f"must be an array of numbers ({exc})") from None
    if arr.ndim == 1 and arr.shape[0] == rows:
        arr = arr.reshape(rows, 1)
    if arr.ndim != 2 or arr.shape[0] != rows:
        raise InvalidStateError(name, f"must have shape ({rows}, k), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = [tuple(int(i) for i in ij) for ij in np.argwhere(~np.isfinite(arr))]
        raise InvalidStateError(name, f"must be finite; non-finite entries at {bad}")
    return arr


@dataclass(frozen=True, eq=False)
class RenderState:
    """The device state one rendering step needs.

    Args:
        x: finger joint angles, shape (n,), [rad].
        J_a: actuated columns of J = ∂x/∂q, shape (n, m), 1 ≤ m ≤ n.
        J_p: passive columns of J, shape (n, n − m); ``None`` or shape (n, 0) when m = n.
        qdot_a: measured actuator velocity, shape (m,) [m/s or rad/s]; needed by
            [`EnergyTank`][qprender.EnergyTank].
        dt: control period [s], > 0; needed by [`EnergyTank`][qprender.EnergyTank].

    Raises:
        InvalidStateError: naming the argument whose shape is wrong or that holds NaN/inf.
    """

    x: FloatArray
    J_a: FloatArray
    J_p: FloatArray
    qdot_a: FloatArray | None = None
    dt: float | None = None

    def __init__(
        self,
        x: ArrayLike,
        J_a: ArrayLike,
        J_p: ArrayLike | None = None,
        qdot_a: ArrayLike | None = None,
        dt: float | None = None,
    ) -> None:
        xv = as_vector(x, "x")
        n = xv.shape[0]
        Ja = _as_matrix(J_a, "J_a", n)
        m = Ja.shape[1]
        if not 1 <= m <= n:
            raise InvalidStateError("J_a", f"needs 1 ≤ m ≤ n actuated columns, got m={m}, n={n}")
        Jp = np.zeros((n, 0)) if J_p is None else _as_matrix(J_p, "J_p", n)
        if J_p is not None and np.asarray(J_p).size == 0:
            Jp = np.zeros((n, 0))
        if Jp.shape[1] != n - m:
            raise InvalidStateError(
                "J_p", f"must have n − m = {n - m} columns (n={n}, m={m}), got {Jp.shape[1]}"
            )
        qd = None if qdot_a is None else as_vector(qdot_a, "qdot_a", m)
        if dt is not None:
            dtf = float(dt)
            if not np.isfinite(dtf) or dtf <= 0.0:
                raise InvalidStateError("dt", f"must be a finite period > 0 s, got {dt!r}")
            dt = dtf
        object.__setattr__(self, "x", xv)
        object.__setattr__(self, "J_a", Ja)
        object.__setattr__(self, "J_p", Jp)
        object.__setattr__(self, "qdot_a", qd)
        object.__setattr__(self, "dt", dt)

    @classmethod
    def from_jacobian(cls, x: FloatArray, J: FloatArray, m: int,
                      qdot_a: FloatArray | None = None, dt: float | None = None) -> RenderState:
        """The state from arrays a kinematics model produced: the control loop's constructor.

        A model returns float64 arrays of shape (n,) and (n, n), actuated columns first:
        when they are, the one check made is that the values are finite (a model can return
        NaN, e.g. a closure that did not converge); anything else goes through the full
        validation of the constructor. ``J`` is kept as given (not copied, not re-stacked):
        do not modify it afterwards.

        Raises:
            InvalidStateError: x, J or qdot_a holds NaN/inf or has the wrong shape (naming
                which).
        """
        if not (isinstance(x, np.ndarray) and isinstance(J, np.ndarray)
                and x.dtype == np.float64 and J.dtype == np.float64 and x.ndim == 1
                and J.shape == (x.shape[0], x.shape[0]) and 1 <= m <= x.shape[0]
                and (qdot_a is None or (isinstance(qdot_a, np.ndarray)
                                        and qdot_a.dtype == np.float64
                                        and qdot_a.shape == (m,)))):
            J = np.asarray(J)
            return cls(x, J[:, :m], J[:, m:], qdot_a, dt)
        if not (np.isfinite(x).all() and np.isfinite(J).all()):
            as_vector(x, "x")  # raise, naming the entries
            _as_matrix(J, "J", x.shape[0])
        if qdot_a is not None and not np.isfinite(qdot_a).all():
            as_vector(qdot_a, "qdot_a", m)
        state = cls.__new__(cls)
        set_ = object.__setattr__
        set_(state, "x", x)
        set_(state, "J_a", J[:, :m])
        set_(state, "J_p", J[:, m:])
        set_(state, "qdot_a", qdot_a)
        set_(state, "dt", dt)
        set_(state, "J", J)  # the cached full Jacobian: no hstack of the two views
        return state

    @cached_property
    def n(self) -> int:
        """Number of finger joints."""
        return int(self.x.shape[0])

    @cached_property
    def m(self) -> int:
        """Number of actuators."""
        return int(self.J_a.shape[1])

    @cached_property
    def J(self) -> FloatArray:
        """The full n×n Jacobian [J_a J_p]."""
        return np.hstack((self.J_a, self.J_p))

    @cached_property
    def _lu(self) -> tuple[FloatArray, NDArray[np.int32], bool]:
        """LAPACK's LU factors of J (``getrf``), computed once per state, and whether J is
        exactly singular (a zero pivot)."""
        lu, piv, info = lapack.dgetrf(self.J)
        return lu, piv, info > 0

    @cached_property
    def rcond(self) -> float:
        """Reciprocal condition number of J in the 1-norm, 1/(‖J‖₁‖J⁻¹‖₁), as LAPACK's
        ``gecon`` estimates it from the LU factors (0 when J is singular). It is within a
        factor n of the 2-norm σ_min/σ_max."""
        lu, _, singular = self._lu
        anorm = float(np.abs(self.J).sum(axis=0).max(initial=0.0))
        if singular or anorm == 0.0:
            return 0.0
        rc, _ = lapack.dgecon(lu, anorm, norm="1")
        return float(rc)

    @property
    def degenerate(self) -> bool:
        """True when J is numerically singular (rcond < `RCOND_DEGENERATE`)."""
        return self.rcond < RCOND_DEGENERATE

    def rendered_torque(self, tau_a: FloatArray) -> FloatArray:
        """The finger torque γ_r = J⁻ᵀ [τ_a; 0] an actuator command produces [N·m].

        Solved with the LU factors of J kept by the state (a compiled ``getrs``:
        [`lu_solve_transposed()`][qprender.kernels.compiled.lu_solve_transposed]). When J is
        singular the
        minimum-norm solution is returned (the passive joints then do not pin γ down
        uniquely).
        """
        if self.degenerate:
            rhs = np.zeros(self.n)
            rhs[: self.m] = tau_a
            return lstsq(self.J.T, rhs)[0]
        lu, piv, _ = self._lu
        return kernels.lu_solve_transposed(lu, piv, np.asarray(tau_a, dtype=np.float64))


class Status(str, enum.Enum):
    """Where the command in a `Proxy` came from. Every value is safe to send.

    - ``OK``: the solver's answer passed the output guard.
    - ``DEGENERATE``: J or the underactuation constraint is rank-deficient; the answer is the
      pseudo-inverse (minimum-norm) solution, and it passed the guard.
    - ``FALLBACK``: the solver failed or its answer was rejected by the guard; the command is
      the closed form projected onto the constraints (see ``Proxy.message``).
    - ``ZERO_FORCE``: not even the projected closed form was acceptable; τ_a = 0, or as
      near zero as an [`ActuatorRateLimit`][qprender.ActuatorRateLimit] allows from the last
      command.
    - ``INVALID_INPUT``: the target or the user stiffness held NaN/inf; τ_a as for
      ``ZERO_FORCE``.
    """

    OK = "ok"
    DEGENERATE = "degenerate"
    FALLBACK = "fallback"
    ZERO_FORCE = "zero_force"
    INVALID_INPUT = "invalid_input"

    @property
    def is_solver_answer(self) -> bool:
        """True when the command is the solver's own (guarded) answer."""
        return self in (Status.OK, Status.DEGENERATE)


@dataclass(frozen=True)
class Residuals:
    """How well a result satisfies its QP, as multiples of the guard's tolerances
    ([`qprender.guard`][qprender.guard]): a value ≤ 1 passes. NaN when no QP answer was checked
    (zero
    force).

    Attributes:
        equality: worst underactuation row residual |A z − b| over its tolerance.
        inequality: worst inequality-row violation over its tolerance (0 when all hold).
        optimality: distance to the closed form or to the refined active-set optimum over
            its tolerance (``None`` when not verified).
    """

    equality: float
    inequality: float
    optimality: float | None = None


@dataclass(frozen=True)
class Proxy:
    """The result of one rendering step.

    Attributes:
        z: the strategy's decision variable (γ* for ForceSpace, x* for OperationalSpace, Δq
            for ActuatorSpace, τ_a for Naive); all zeros when there is no proxy (statuses
            ``ZERO_FORCE`` and ``INVALID_INPUT``).
        tau_a: actuator command, shape (m,) [N for a linear actuator, N·m for a rotary one].
        gamma_r: the finger torque that command renders, γ_r = J⁻ᵀ[τ_a; 0], shape (n,) [N·m].
        gamma_d: the desired torque K_i (x_d − x), shape (n,) [N·m].
        x: proxy pose x* [rad] (OperationalSpace, when a proxy exists), else ``None``.
        status: see `Status`.
        solver: name of the solver that was asked.
        iterations: solver iterations where the backend reports them.
        build_time: time to assemble the QP [s].
        solve_time: time spent in the solver backend [s]; for a fallback or zero force,
            everything after the build (solver, guard and fallback). The guard and the
            output conversion of an accepted answer are in neither.
        residuals: what the output guard measured on the returned z.
        message: why a fallback happened, empty otherwise.
        energy: energy-tank level after this step's bookkeeping [J], when a tank is used.
        gamma_star: the strategy's proxy torque [N·m]: γ* for ForceSpace, K_i(x* − x) for
            OperationalSpace; ``None`` for strategies without one (ActuatorSpace, Naive).
    """

    z: FloatArray
    tau_a: FloatArray
    gamma_r: FloatArray
    gamma_d: FloatArray
    status: Status
    solver: str
    x: FloatArray | None = None
    iterations: int | None = None
    build_time: float = 0.0
    solve_time: float = 0.0
    residuals: Residuals = field(default_factory=lambda: Residuals(0.0, 0.0, None))
    message: str = ""
    energy: float | None = None
    gamma_star: FloatArray | None = None

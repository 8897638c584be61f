"""The default device: a **surrogate** of the paper's underactuated index-finger module.

The paper's link lengths are not published anywhere we could reach, so this is a surrogate
with the same topology and sensors, designed and checked numerically for qprender
(docs/simulator.md, "Kinematics of the surrogate finger"). It is not "the Sarac
parameters".

Geometry (mm and degrees inside the model and in the drawing, `DRAWING`; SI at the
API, `FingerGeometry` included). Origin at the MCP joint, x distal
along the metacarpal, y dorsal, flexion positive, e(φ) = (cos φ, sin φ).

- Finger: proximal phalanx L1 along u1 = (cos q1, −sin q1), dorsal normal
  n1 = (sin q1, cos q1); PIP at P = L1·u1; middle phalanx along u2 = (cos(q1+q2),
  −sin(q1+q2)), n2 = (sin(q1+q2), cos(q1+q2)).
- A crank pivoted on the dorsum at A, length ``crank``, tip B = A + crank·e(θ). A rigid
  rocker on the passive joint q_B at B carries two hinges R_i = B + ρ_i·e(θ + q_B + β_i),
  each riding on a slider fixed to phalanx i at height h_i above the bone axis: the slider
  travel along the phalanx is c1 = u1·R1, c2 = u2·(R2 − P).
- A linear actuator joins the base pivot G to the lever point C = A + lever·e(θ + α); its
  stroke is l_x = |C − G| − stroke_offset (the actuated input), so θ(l_x) follows from the
  slider-crank in closed form.

Closure (implicit forward kinematics), with q = (l_x, q_B) and x = (q1, q2):

    Φ(q, x) = [n1·R1 − h1,  n2·(R2 − P) − h2] = 0,
    Φ_x = [[c1, 0], [c2 + L1 cos q2, c2]],      J = ∂x/∂q = −Φ_x⁻¹ Φ_q.

Φ_x is triangular with determinant c1·c2: the chain degenerates when the distal slider runs
out (c2 → 0, beyond q1 ≈ 60° at large q2), so the workspace is clamped to
q1 ∈ [0, 45°], q2 ∈ [0, 60°], where c2 ≥ 4.9 mm. By virtual work, Φ_xᵀ also maps the normal
pad forces F_i at the sliders to joint torques:
γ2 = F2·c2, γ1 = F1·c1 + F2·(c2 + L1 cos q2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..arrays import FloatArray
from ..errors import KinematicsError
from .base import FingerChain, Kinematics

_MM = 1e-3  # m per mm


def _e(a: float) -> FloatArray:
    return np.array([np.cos(a), np.sin(a)])


#: The surrogate's linkage as drawn [mm, degrees] (docs/simulator.md): written once here,
#: the defaults of a device description's ``geometry`` section and, in SI, of
#: `FingerGeometry.default()`. Angle entries carry ``_deg`` in their name.
DRAWING: dict[str, float | tuple[float, float]] = {
    "L1": 45.0, "L2": 25.0, "A": (0.0, 10.0), "crank": 70.0, "rho": (42.77, 22.59),
    "beta_deg": (-172.86, -116.79), "h": (12.0, 6.0), "G": (-60.0, 20.0), "lever": 20.0,
    "lever_angle_deg": 90.0, "stroke_offset": 55.61, "theta_ref_deg": 15.0,
    "x_lower_deg": (0.0, 0.0), "x_upper_deg": (45.0, 60.0), "margin_deg": 5.0,
}


def _si(value: float | tuple[float, ...] | list[float], factor: float | None
        ) -> float | tuple[float, ...]:
    """mm → m (``factor``) or degrees → radians (``None``), element-wise."""
    def one(v: float) -> float:
        return math.radians(v) if factor is None else float(v) * factor
    return tuple(one(v) for v in value) if isinstance(value, tuple | list) else one(value)


#: Input ranges already swept, by (geometry, tol, max_iter) (`SurrogateFinger`), and how
#: many are kept.
_INPUT_RANGES: dict[tuple[Any, float, int], tuple[FloatArray, FloatArray]] = {}
_INPUT_RANGES_KEPT = 4096


@dataclass(frozen=True)
class FingerGeometry:
    """Parameters of the surrogate finger module, in SI [m, rad]: link lengths ``L1``,
    ``L2``; crank pivot ``A`` and actuator base ``G`` (points); ``crank``; rocker hinge
    radii ``rho`` and angles ``beta``; slider heights ``h``; actuator ``lever`` at
    ``lever_angle`` from the crank; ``stroke_offset``; the crank angle at zero stroke
    ``theta_ref``; the workspace ``x_lower``–``x_upper`` and its ``margin``. A device
    description writes them as drawn, in mm and degrees (`from_drawing()`)."""

    L1: float
    L2: float
    A: tuple[float, float]
    crank: float
    rho: tuple[float, float]
    beta: tuple[float, float]
    h: tuple[float, float]
    G: tuple[float, float]
    lever: float
    lever_angle: float
    stroke_offset: float
    theta_ref: float
    x_lower: tuple[float, float]
    x_upper: tuple[float, float]
    margin: float

    def __post_init__(self) -> None:
        for name in ("L1", "L2", "crank", "lever"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0 (got {getattr(self, name)!r})")
        if not all(lo < hi for lo, hi in zip(self.x_lower, self.x_upper, strict=True)):
            raise ValueError("x_upper: must exceed x_lower for every joint")

    @classmethod
    def from_drawing(cls, values: dict[str, Any]) -> FingerGeometry:
        """The geometry from values as drawn (`DRAWING`'s names and units: lengths
        in mm, angles in degrees under ``name_deg``); a missing entry takes the default."""
        drawn = {**DRAWING, **values}
        return cls(**{name.removesuffix("_deg"): _si(value, None if name.endswith("_deg")
                                                     else _MM)
                      for name, value in drawn.items()})  # type: ignore[arg-type]

    @classmethod
    def default(cls) -> FingerGeometry:
        """The surrogate's geometry (`DRAWING` in SI)."""
        return cls.from_drawing({})


_KERNELS: Any = None


def _kernels() -> Any:
    """[`qprender.kernels.finger`][qprender.kernels.finger], imported on first use (so that
    ``import qprender``
    loads no numba), also in a process that unpickled a finger."""
    global _KERNELS
    if _KERNELS is None:
        from ..kernels import finger

        _KERNELS = finger
    return _KERNELS


class FingerRows:
    """Surrogate fingers as rows of the compiled closure
    ([`qprender.kernels.finger`][qprender.kernels.finger]):
    their parameters, their warm-start caches and every buffer the kernels read and write,
    one row per finger. A `SurrogateFinger` is one row; a
    [`Hand`][qprender.kinematics.Hand] of them is one call over all of its fingers.

    The inputs go into `q` (l_x [m], q_B) and `x`, the kernels write
    `x_out`, `J`, `F` and `status` (one per row).
    """

    def __init__(self, parameters: FloatArray) -> None:
        k = _kernels()
        self.P = np.array(parameters, dtype=np.float64, ndmin=2)
        self.P.flags.writeable = False
        rows = self.P.shape[0]
        self.cache = k.empty_cache(rows)
        self.H = np.empty((rows, k.NHINGE))
        self.q, self.x, self.gamma = (np.empty((rows, 2)) for _ in range(3))
        self.x_out, self.F = np.empty((rows, 2)), np.empty((rows, 2))
        self.J, self.values = np.empty((rows, 2, 2)), np.empty((rows, 8))
        self.status = np.zeros(rows, dtype=np.int64)

    def forward(self, use_last: bool) -> None:
        """x_out from q, starting from x (or, with ``use_last``, each row's last pose)."""
        _kernels().forward_rows(self.P, self.q, self.x, use_last, self.cache, self.H,
                                self.x_out, self.status)

    def jacobian(self) -> None:
        """J at (q, x)."""
        _kernels().jacobian_rows(self.P, self.q, self.x, self.cache, self.H, self.J,
                                 self.status)

    def pad_forces(self) -> None:
        """F from gamma at (q, x)."""
        _kernels().pad_forces_rows(self.P, self.q, self.x, self.gamma, self.H, self.F,
                                   self.status)

    def closure(self) -> None:
        """values (Φ, c1, c2, Φ_q) at (q, x), q in mm here."""
        _kernels().closure_rows(self.P, self.q, self.x, self.H, self.values, self.status)

    def closed_form(self) -> None:
        """x_out: the closure's closed form at q, in mm here."""
        _kernels().closed_form_rows(self.P, self.q, self.H, self.x_out, self.status)


@dataclass(frozen=True)
class FingerLayout:
    """Where a device's surrogate fingers sit in its vectors: their `FingerRows`,
    each row's (actuated, passive) indices in q and its two joints' indices in x (both
    (fingers, 2)), and each row's J entries in the device's J, flat (fingers·4)."""

    rows: FingerRows
    q_rows: NDArray[np.intp]
    x_rows: NDArray[np.intp]
    J_flat: NDArray[np.intp]


class SurrogateFinger(Kinematics):
    """One finger, n = 2 joints (MCP, PIP), m = 1 actuator (stroke l_x [m]) and the passive
    rocker joint q_B [rad]. See the module docstring for the model.

    The closure is compiled ([`qprender.kernels.finger`][qprender.kernels.finger]: forward
    kinematics, the
    Jacobian, the pad forces), one row per finger; this class holds the finger's row, its
    warm-start cache and preallocated buffers, and raises the errors the kernel reports.

    Args:
        geometry: the linkage parameters (default: docs/simulator.md).
        tol: closure residual at which Newton stops [mm].
        max_iter: Newton iterations before a solve fails.
    """

    def __init__(self, geometry: FingerGeometry | None = None, tol: float = 1e-12,
                 max_iter: int = 30) -> None:
        kernel = _kernels()  # compiled (or loaded from numba's cache) here, not in a period
        self.geometry = g = geometry or FingerGeometry.default()
        self.tol, self.max_iter = tol, max_iter
        # the closure is solved in mm (its tolerance, the slider travels): lengths in mm
        self._L1, self._L1_m = g.L1 / _MM, g.L1
        A, G = np.array(g.A) / _MM, np.array(g.G) / _MM
        lever = g.lever / _MM
        d = A - G
        R = float(np.hypot(*d))
        psi = float(np.arctan2(d[1], d[0]))
        alpha = float(g.lever_angle)
        self._x_lo = np.array(g.x_lower)
        self._x_hi = np.array(g.x_upper)
        self._margin = float(g.margin)
        #: the workspace with its margin, as plain floats ((lo0, lo1), (hi0, hi1)) [rad]
        self._bounds = (tuple((self._x_lo - self._margin).tolist()),
                        tuple((self._x_hi + self._margin).tolist()))
        offset, d2 = g.stroke_offset / _MM, float(d @ d)
        # the slider-crank branch through the reference crank angle
        s0 = ((0.0 + offset) ** 2 - d2 - lever**2) / (2.0 * lever * R)
        ref = float(g.theta_ref)
        cands = [psi - alpha + sgn * np.arccos(s0) for sgn in (1.0, -1.0)]
        wrapped = [abs((c - ref + np.pi) % (2 * np.pi) - np.pi) for c in cands]
        branch = 1.0 if wrapped[0] <= wrapped[1] else -1.0
        #: this finger as one row of the compiled closure
        self.rows = FingerRows(kernel.parameters(
            self._L1, g.crank / _MM, lever, offset, A, np.array(g.rho) / _MM,
            np.array(g.beta), np.array(g.h) / _MM, alpha, d2, R, psi, branch, self._bounds,
            tol, max_iter, self._L1_m))
        self._q_guess = np.zeros(2)  # the inverse's warm start [mm, rad]
        self._q_lo, self._q_hi = self._cached_input_range()

    # --- interface ---------------------------------------------------------------------
    @property
    def n(self) -> int:
        return 2

    def finger_rows(self) -> FingerLayout:
        """This finger as one row (q = (l_x, q_B), x = (q1, q2))."""
        one = np.array([[0, 1]])
        return FingerLayout(self.rows, one, one, np.arange(4))

    @property
    def m(self) -> int:
        return 1

    def chains(self) -> tuple[FingerChain, ...]:
        """The proximal (L1) and middle (L2) phalanges from the MCP and PIP joints."""
        g = self.geometry
        return (FingerChain("finger", (0, 1), ("MCP", "PIP"), (g.L1, g.L2), label="index"),)

    def forward(self, q: ArrayLike, x_guess: ArrayLike | None = None) -> FloatArray:
        """Newton on x from the warm start (``x_guess``, else the last solution); when it
        does not converge on the physical branch (both sliders c_i > 0, inside the
        workspace), the closed-form solution of the closure (each row is
        a·sin + b·cos = h) is used instead.

        When the warm start is the last solution, Newton starts from its first-order
        prediction x + ∂x/∂q·Δq instead (a step of a trajectory: one iteration fewer or
        two), and from the last solution itself if that fails."""
        self._q_row(q)
        rows = self.rows
        if x_guess is not None:
            rows.x[0] = np.asarray(x_guess, dtype=np.float64).reshape(-1)
        rows.forward(x_guess is None)
        self._raise(q)
        out: FloatArray = rows.x_out[0].copy()
        return out

    def jacobian(self, q: ArrayLike, x: ArrayLike | None = None) -> FloatArray:
        xv = self.forward(q) if x is None else np.asarray(x, dtype=np.float64)
        self._q_row(q)
        self.rows.x[0] = xv.reshape(-1)
        self.rows.jacobian()
        self._raise(q)
        out: FloatArray = self.rows.J[0].copy()
        return out

    def inverse(self, x: ArrayLike, q_guess: ArrayLike | None = None) -> FloatArray:
        xv = np.asarray(x, dtype=np.float64).reshape(-1)
        if xv.shape != (2,) or not np.all(np.isfinite(xv)):
            raise KinematicsError(f"inverse needs a finite pose of 2 joints, got {x!r}", x=x)
        self._check_workspace(xv, pose=x)
        start = self._q_guess if q_guess is None else self._to_mm(q_guess)
        q_mm = self._newton_q(xv, start.copy())
        if q_mm is None or not self._physical(q_mm, xv):
            q_mm = self._continuation_q(xv)
        if q_mm is None:
            raise KinematicsError(f"inverse kinematics did not converge at x={xv}", x=x)
        self._q_guess = q_mm.copy()
        return np.array([q_mm[0] * _MM, q_mm[1]])

    def _continuation_q(self, x: FloatArray, steps: int = 16) -> FloatArray | None:
        """Walk from the reference pose (q = 0) to x in small warm-started steps."""
        q_mm: FloatArray | None = np.zeros(2)
        x_ref = self._closed_form_x(np.zeros(2))
        if x_ref is None:
            return None
        for t in np.linspace(0.0, 1.0, steps + 1)[1:]:
            assert q_mm is not None
            q_mm = self._newton_q(x_ref + t * (x - x_ref), q_mm)
            if q_mm is None:
                return None
        return q_mm if q_mm is not None and self._physical(q_mm, x) else None

    def _newton_q(self, x: FloatArray, q_mm: FloatArray) -> FloatArray | None:
        for _ in range(self.max_iter):
            values = self._evaluate(q_mm, x)
            if values is None:
                return None
            f1, f2, _, _, a, b, c, d = values
            phi = np.array([f1, f2])
            if np.max(np.abs(phi)) <= self.tol:
                return q_mm
            try:
                q_mm = q_mm - np.linalg.solve(np.array([[a, b], [c, d]]), phi)
            except np.linalg.LinAlgError:
                return None
            if not np.all(np.isfinite(q_mm)):
                return None
        return None

    def _closed_form_x(self, q_mm: FloatArray) -> FloatArray | None:
        """The closure's closed form at q [mm, rad] (the forward solve's fallback)."""
        self.rows.q[0] = q_mm
        self.rows.closed_form()
        return self.rows.x_out[0].copy() if self.rows.status[0] == _kernels().OK else None

    # --- model quantities --------------------------------------------------------------
    def slider_travel(self, q: ArrayLike, x: ArrayLike) -> FloatArray:
        """(c1, c2): the slider positions along the phalanges [m]."""
        values = self._evaluate(self._to_mm(q), np.asarray(x, dtype=np.float64))
        if values is None:
            self._raise(q)
        assert values is not None
        travel: FloatArray = np.array(values[2:4]) * _MM
        return travel

    def pad_torques(self, forces: ArrayLike, q: ArrayLike, x: ArrayLike) -> FloatArray:
        """Joint torques [N·m] from the normal pad forces F = (F1, F2) [N] at the sliders:
        γ2 = F2·c2, γ1 = F1·c1 + F2·(c2 + L1 cos q2) (= Φ_xᵀ F by virtual work)."""
        F = np.asarray(forces, dtype=np.float64)
        xv = np.asarray(x, dtype=np.float64)
        c1, c2 = self.slider_travel(q, xv)
        L1 = self._L1_m
        return np.array([F[0] * c1 + F[1] * (c2 + L1 * np.cos(xv[1])), F[1] * c2])

    pads = 2

    def pad_forces(self, gamma: ArrayLike, q: ArrayLike, x: ArrayLike) -> FloatArray:
        """The normal slider forces (F1, F2) [N] that transmit ``gamma`` [N·m]: the inverse
        of `pad_torques()`."""
        self._q_row(q)
        rows = self.rows
        rows.x[0] = np.asarray(x, dtype=np.float64).reshape(-1)
        rows.gamma[0] = np.asarray(gamma, dtype=np.float64).reshape(-1)
        rows.pad_forces()
        self._raise(q)
        out: FloatArray = rows.F[0].copy()
        return out

    def hinge_points(self, q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(B, R1, R2) in the model frame [mm], for drawing."""
        if self._evaluate(self._to_mm(q), np.zeros(2)) is None:
            self._raise(q)
        H = self.rows.H[0]
        return H[12:14].copy(), H[0:2].copy(), H[2:4].copy()

    # --- internals (mm, rad) -------------------------------------------------------------
    @staticmethod
    def _checked_q(q: ArrayLike) -> FloatArray:
        """q as a finite (l_x [m], q_B [rad]) pair, or a `KinematicsError`."""
        qv: FloatArray = np.asarray(q, dtype=np.float64).reshape(-1)
        if qv.shape != (2,) or not (math.isfinite(qv[0]) and math.isfinite(qv[1])):
            raise KinematicsError(f"q must be a finite (l_x [m], q_B [rad]) pair, got {q!r}", q=q)
        return qv

    def _q_row(self, q: ArrayLike) -> None:
        """Check q and write it into the input row (SI: the kernels convert to mm)."""
        self.rows.q[0] = self._checked_q(q)

    @classmethod
    def _to_mm(cls, q: ArrayLike) -> FloatArray:
        qv = cls._checked_q(q)
        return np.array([qv[0] / _MM, qv[1]])

    def _raise(self, q: ArrayLike, status: int | None = None,
               x: FloatArray | None = None) -> None:
        """The error of a kernel's status for this finger (its own row's by default; a hand
        passes the finger's row of its call), if any."""
        k = _kernels()
        status = int(self.rows.status[0]) if status is None else status
        x = self.rows.x_out[0] if x is None else x
        if status == k.OK:
            return
        if status == k.BEYOND_STROKE:
            raise KinematicsError(f"stroke l_x={np.asarray(q, dtype=float).ravel()[0]:.4g} m "
                                  "is beyond the slider-crank")
        if status == k.SINGULAR:
            raise KinematicsError(f"the closure is singular at q={q!r} (a slider at 0)", q=q)
        if status == k.OUTSIDE:
            self._check_workspace(x, q=q)
        raise KinematicsError(f"forward kinematics has no solution at q={q!r}", q=q)

    def _evaluate(self, q_mm: FloatArray, x: FloatArray) -> tuple[float, ...] | None:
        """Φ1, Φ2, c1, c2 [mm] and Φ_q row-major at (q, x), or ``None`` beyond the
        slider-crank (the kernel's closure, one row)."""
        rows = self.rows
        rows.q[0], rows.x[0] = q_mm, x
        rows.closure()
        if rows.status[0] != _kernels().OK:
            return None
        return tuple(float(v) for v in rows.values[0])

    def _physical(self, q_mm: FloatArray, x: FloatArray) -> bool:
        values = self._evaluate(q_mm, x)
        return values is not None and values[2] > 0 and values[3] > 0 and self._inside(x)

    def _inside(self, x: FloatArray) -> bool:
        (lo0, lo1), (hi0, hi1) = self._bounds
        return bool(lo0 <= x[0] <= hi0 and lo1 <= x[1] <= hi1)

    def _check_workspace(self, x: FloatArray, q: object = None, pose: object = None) -> None:
        (lo0, lo1), (hi0, hi1) = self._bounds  # plain floats: two joints, every call
        x0, x1 = float(x[0]), float(x[1])
        if not (lo0 <= x0 <= hi0 and lo1 <= x1 <= hi1):
            deg = np.degrees(x)
            raise KinematicsError(
                f"pose {np.array2string(deg, precision=2)}° is outside the workspace "
                f"{np.degrees(self._x_lo).tolist()}–{np.degrees(self._x_hi).tolist()}° "
                f"(± {np.degrees(self._margin):g}°)", q=q, x=pose)

    def _cached_input_range(self) -> tuple[FloatArray, FloatArray]:
        """`_input_range()`, computed once per geometry, tolerance and iteration limit in
        a process (a study makes the same subject's finger for every one of its trials;
        the sweep leaves no state behind, so a copy of its result is the same finger)."""
        key = (self.geometry, self.tol, self.max_iter)
        try:
            cached = _INPUT_RANGES.get(key)
        except TypeError:  # a geometry with unhashable fields: computed each time
            return self._input_range()
        if cached is None:
            cached = self._input_range()
            if len(_INPUT_RANGES) < _INPUT_RANGES_KEPT:
                _INPUT_RANGES[key] = cached
        return cached[0].copy(), cached[1].copy()

    def _input_range(self) -> tuple[FloatArray, FloatArray]:
        """Input-joint range over the workspace box (a warm-started sweep)."""
        qs = []
        row = np.zeros(2)
        for q1 in np.linspace(self._x_lo[0], self._x_hi[0], 13):
            row = self.inverse([q1, self._x_lo[1]], row)
            guess = row
            for q2 in np.linspace(self._x_lo[1], self._x_hi[1], 13):
                guess = self.inverse([q1, q2], guess)
                qs.append(guess)
        self.rows.cache[:] = 0.0  # a fresh warm start, as a new model has
        self._q_guess = np.zeros(2)
        arr = np.array(qs)
        return arr.min(axis=0), arr.max(axis=0)

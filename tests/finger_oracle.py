"""The surrogate finger as it was written in Python before its closure was compiled
(qprender.kernels.finger): the oracle the compiled form is held against, bit for bit
(tests/test_kinematics.py). Not part of the package."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from qprender.arrays import FloatArray
from qprender.errors import KinematicsError
from qprender.kinematics.base import Kinematics
from qprender.kinematics.surrogate_finger import FingerGeometry

_MM = 1e-3  # m per mm


def _e(a: float) -> FloatArray:
    return np.array([np.cos(a), np.sin(a)])


def _slope(c1: float, c2: float, coupling: float, a: float, b: float, c: float,
           d: float) -> tuple[float, float, float, float] | None:
    """∂x/∂q row-major (per mm of l_x, per rad of q_B) from Φ_x J = −Φ_q, with Φ_x =
    [[c1, 0], [coupling, c2]] lower triangular (forward substitution); ``None`` when a
    slider is at 0 (the closure is singular)."""
    if c1 == 0.0 or c2 == 0.0:
        return None
    j00, j01 = -a / c1, -b / c1
    return j00, j01, (-c - coupling * j00) / c2, (-d - coupling * j01) / c2


@dataclass
class _Cache:
    x: FloatArray = field(default_factory=lambda: np.zeros(2))
    q_mm: FloatArray = field(default_factory=lambda: np.zeros(2))
    #: The last forward solution as plain floats: its input (l_x [mm], q_B), its pose and
    #: ∂x/∂q there (row-major, per mm and per rad), for the first-order warm start.
    solved: tuple[float, ...] | None = None


#: The hinges R1, R2 of the two sliders at one input q [mm], with their derivatives along
#: the stroke l_x [per mm] and the passive angle q_B [per rad], in this order. A plain tuple,
#: always unpacked into these names: as a NamedTuple its construction cost 30 µs of a
#: five-finger controller step (1040 → 1070 µs median, three alternating runs).
HINGE_FIELDS = ("R1x", "R1y", "R2x", "R2y", "dR1x_dl", "dR1y_dl", "dR2x_dl", "dR2y_dl",
                "dR1x_dqb", "dR1y_dqb", "dR2x_dqb", "dR2y_dqb")
Hinges = tuple[float, float, float, float, float, float, float, float, float, float, float,
               float]


class OracleFinger(Kinematics):
    """One finger, n = 2 joints (MCP, PIP), m = 1 actuator (stroke l_x [m]) and the passive
    rocker joint q_B [rad]. See the module docstring for the model.

    Args:
        geometry: the linkage parameters (default: docs/simulator.md).
        tol: closure residual at which Newton stops [mm].
        max_iter: Newton iterations before a solve fails.
    """

    def __init__(self, geometry: FingerGeometry | None = None, tol: float = 1e-12,
                 max_iter: int = 30) -> None:
        self.geometry = g = geometry or FingerGeometry.default()
        self.tol, self.max_iter = tol, max_iter
        # the closure is solved in mm (its tolerance, the slider travels): lengths in mm
        self._L1, self._L1_m = g.L1 / _MM, g.L1
        self._crank, self._lever = g.crank / _MM, g.lever / _MM
        self._stroke_offset = g.stroke_offset / _MM
        self._A, self._G = np.array(g.A) / _MM, np.array(g.G) / _MM
        self._rho = np.array(g.rho) / _MM
        self._beta = np.array(g.beta)
        self._h = np.array(g.h) / _MM
        self._alpha = float(g.lever_angle)
        d = self._A - self._G
        self._d2 = float(d @ d)
        self._R = float(np.hypot(*d))
        self._psi = float(np.arctan2(d[1], d[0]))
        # the slider-crank branch through the reference crank angle
        s0 = self._cos_arg(0.0)
        ref = float(g.theta_ref)
        cands = [self._psi - self._alpha + sgn * np.arccos(s0) for sgn in (1.0, -1.0)]
        wrapped = [abs((c - ref + np.pi) % (2 * np.pi) - np.pi) for c in cands]
        self._branch = 1.0 if wrapped[0] <= wrapped[1] else -1.0
        self._x_lo = np.array(g.x_lower)
        self._x_hi = np.array(g.x_upper)
        self._margin = float(g.margin)
        #: the workspace with its margin, as plain floats ((lo0, lo1), (hi0, hi1)) [rad]
        self._bounds = (tuple((self._x_lo - self._margin).tolist()),
                        tuple((self._x_hi + self._margin).tolist()))
        self._cache = _Cache()
        self._hinge_key: tuple[float, float] | None = None
        self._hinge_value: Hinges | None = None
        self._q_lo, self._q_hi = self._input_range()

    # --- interface ---------------------------------------------------------------------
    @property
    def n(self) -> int:
        return 2

    @property
    def m(self) -> int:
        return 1

    def forward(self, q: ArrayLike, x_guess: ArrayLike | None = None) -> FloatArray:
        """Newton on x from the warm start (``x_guess``, else the last solution); when it
        does not converge on the physical branch (both sliders c_i > 0, inside the
        workspace), the closed-form solution of the closure (each row is
        a·sin + b·cos = h) is used instead.

        When the warm start is the last solution, Newton starts from its first-order
        prediction x + ∂x/∂q·Δq instead (a step of a trajectory: one iteration fewer or
        two), and from the last solution itself if that fails."""
        q_mm = self._to_mm(q)
        cache = self._cache
        start = cache.x if x_guess is None else np.asarray(x_guess, dtype=np.float64)
        x = self._physical_newton(q_mm, self._predicted(q_mm, start))
        if x is None and cache.solved is not None:
            x = self._physical_newton(q_mm, start)
        if x is None:
            cache.solved = None
            x = self._closed_form_x(q_mm)
        if x is None:
            raise KinematicsError(f"forward kinematics has no solution at q={q!r}", q=q)
        self._check_workspace(x, q=q)
        cache.x = x.copy()
        return x

    def _predicted(self, q_mm: FloatArray, start: FloatArray) -> FloatArray:
        """x + ∂x/∂q·(q − q_last) when ``start`` is the last solution (at q_last), else
        ``start``."""
        solved = self._cache.solved
        if solved is None:
            return start
        l0, b0, x0, x1, j00, j01, j10, j11 = solved
        if float(start[0]) != x0 or float(start[1]) != x1:
            return start
        dl, db = float(q_mm[0]) - l0, float(q_mm[1]) - b0
        return np.array([x0 + j00 * dl + j01 * db, x1 + j10 * dl + j11 * db])

    def _physical_newton(self, q_mm: FloatArray, start: FloatArray) -> FloatArray | None:
        """Newton from ``start``; its solution when it is on the physical branch (both
        sliders c_i > 0, inside the workspace), which is then kept for the next
        prediction, else ``None``."""
        solved = self._newton_x(q_mm, start)
        if solved is None:
            return None
        x, c1, c2, slope = solved
        if not (c1 > 0 and c2 > 0 and self._inside(x)):
            return None
        self._cache.solved = None if slope is None else (
            float(q_mm[0]), float(q_mm[1]), float(x[0]), float(x[1]), *slope)
        return x

    def _newton_x(self, q_mm: FloatArray, x: FloatArray
                  ) -> tuple[FloatArray, float, float, tuple[float, ...] | None] | None:
        """Newton on x; the solution, its slider travels (c1, c2) [mm] and ∂x/∂q there
        (row-major, per mm of l_x and per rad of q_B), or ``None``."""
        L1 = self._L1
        x1, x2 = float(x[0]), float(x[1])
        for _ in range(self.max_iter):
            f1, f2, c1, c2, a, b, c, d = self._evaluate(q_mm, (x1, x2), derivatives=True)
            coupling = c2 + L1 * math.cos(x2)
            if max(abs(f1), abs(f2)) <= self.tol:
                return np.array([x1, x2]), c1, c2, _slope(c1, c2, coupling, a, b, c, d)
            if abs(c1) < 1e-9 or abs(c2) < 1e-9:
                return None
            d1 = f1 / c1
            d2 = (f2 - coupling * d1) / c2
            x1, x2 = x1 - d1, x2 - d2
            if not (math.isfinite(x1) and math.isfinite(x2)):
                return None
        return None

    def _inside(self, x: FloatArray) -> bool:
        (lo0, lo1), (hi0, hi1) = self._bounds
        return bool(lo0 <= x[0] <= hi0 and lo1 <= x[1] <= hi1)

    def _physical(self, q_mm: FloatArray, x: FloatArray) -> bool:
        c1, c2 = self._sliders(q_mm, x)
        return c1 > 0 and c2 > 0 and self._inside(x)

    def _closed_form_x(self, q_mm: FloatArray) -> FloatArray | None:
        """Solve n·v = h for the phalanx angle with the slider on the phalanx (u·v > 0)."""
        R1x, R1y, R2x, R2y, *_ = self._hinges(q_mm)
        R = [np.array([R1x, R1y]), np.array([R2x, R2y])]

        def angle(v: FloatArray, h: float) -> float | None:
            r = float(np.hypot(v[0], v[1]))
            if r <= abs(h):
                return None
            return float(np.arcsin(h / r) - np.arctan2(v[1], v[0]))

        q1 = angle(R[0], float(self._h[0]))
        if q1 is None:
            return None
        P = self._L1 * np.array([np.cos(q1), -np.sin(q1)])
        phi = angle(R[1] - P, float(self._h[1]))
        if phi is None:
            return None
        def wrap(a: float) -> float:
            return (a + math.pi) % (2 * math.pi) - math.pi

        return np.array([wrap(q1), wrap(phi - q1)])

    def jacobian(self, q: ArrayLike, x: ArrayLike | None = None) -> FloatArray:
        q_mm = self._to_mm(q)
        xv = self.forward(q) if x is None else np.asarray(x, dtype=np.float64)
        solved = self._cache.solved
        if solved is not None and solved[:4] == (float(q_mm[0]), float(q_mm[1]),
                                                 float(xv[0]), float(xv[1])):
            slope: tuple[float, ...] | None = solved[4:]  # the forward solve's, at this point
        else:
            _, _, c1, c2, a, b, c, d = self._evaluate(q_mm, xv, derivatives=True)
            coupling = c2 + self._L1 * math.cos(float(xv[1]))
            slope = _slope(c1, c2, coupling, a, b, c, d)
        if slope is None:
            raise KinematicsError(f"the closure is singular at q={q!r} (a slider at 0)", q=q)
        j00, j01, j10, j11 = slope
        return np.array([[j00 / _MM, j01], [j10 / _MM, j11]])

    def inverse(self, x: ArrayLike, q_guess: ArrayLike | None = None) -> FloatArray:
        xv = np.asarray(x, dtype=np.float64).reshape(-1)
        if xv.shape != (2,) or not np.all(np.isfinite(xv)):
            raise KinematicsError(f"inverse needs a finite pose of 2 joints, got {x!r}", x=x)
        self._check_workspace(xv, pose=x)
        start = self._cache.q_mm if q_guess is None else self._to_mm(q_guess)
        q_mm = self._newton_q(xv, start.copy())
        if q_mm is None or not self._physical(q_mm, xv):
            q_mm = self._continuation_q(xv)
        if q_mm is None:
            raise KinematicsError(f"inverse kinematics did not converge at x={xv}", x=x)
        self._cache.q_mm = q_mm.copy()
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
            try:
                phi = self._closure(q_mm, x)
                if np.max(np.abs(phi)) <= self.tol:
                    return q_mm
                Phi_q, _ = self._closure_jacobians(q_mm, x)
                q_mm = q_mm - np.linalg.solve(Phi_q, phi)
            except (KinematicsError, np.linalg.LinAlgError):
                return None
            if not np.all(np.isfinite(q_mm)):
                return None
        return None

    # --- model quantities --------------------------------------------------------------
    def slider_travel(self, q: ArrayLike, x: ArrayLike) -> FloatArray:
        """(c1, c2): the slider positions along the phalanges [m]."""
        c1, c2 = self._sliders(self._to_mm(q), np.asarray(x, dtype=np.float64))
        travel: FloatArray = np.array([c1, c2]) * _MM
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
        g = np.asarray(gamma, dtype=np.float64)
        xv = np.asarray(x, dtype=np.float64)
        c1, c2 = self.slider_travel(q, xv)
        F2 = g[1] / c2
        F1 = (g[0] - F2 * (c2 + self._L1_m * math.cos(float(xv[1])))) / c1
        return np.array([F1, F2])

    def hinge_points(self, q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(B, R1, R2) in the model frame [mm], for drawing."""
        q_mm = self._to_mm(q)
        th, _ = self._theta(float(q_mm[0]))
        B = self._A + self._crank * _e(th)
        R1x, R1y, R2x, R2y, *_ = self._hinges(q_mm)
        return B, np.array([R1x, R1y]), np.array([R2x, R2y])

    # --- internals (mm, rad) -------------------------------------------------------------
    @staticmethod
    def _to_mm(q: ArrayLike) -> FloatArray:
        qv = np.asarray(q, dtype=np.float64).reshape(-1)
        if qv.shape != (2,) or not (math.isfinite(qv[0]) and math.isfinite(qv[1])):
            raise KinematicsError(f"q must be a finite (l_x [m], q_B [rad]) pair, got {q!r}", q=q)
        return np.array([qv[0] / _MM, qv[1]])

    def _cos_arg(self, l_mm: float) -> float:
        L = l_mm + self._stroke_offset
        return (L * L - self._d2 - self._lever**2) / (2.0 * self._lever * self._R)

    def _theta(self, l_mm: float) -> tuple[float, float]:
        """θ and dθ/dl_x [rad/mm]."""
        c = self._cos_arg(l_mm)
        if not -1.0 < c < 1.0:
            raise KinematicsError(f"stroke l_x={l_mm * _MM:.4g} m is beyond the slider-crank")
        theta = self._psi - self._alpha + self._branch * math.acos(c)
        L = l_mm + self._stroke_offset
        dtheta = -self._branch / math.sqrt(1.0 - c * c) * L / (self._lever * self._R)
        return theta, dtheta

    def _hinges(self, q_mm: FloatArray) -> Hinges:
        """R1, R2 and their derivatives (`HINGE_FIELDS`).

        They depend on q only, so the last q's are kept: every Newton iteration of a forward
        solve, and the Jacobian at the solution, reuse them."""
        key = (float(q_mm[0]), float(q_mm[1]))
        if key == self._hinge_key and self._hinge_value is not None:
            return self._hinge_value
        value = self._compute_hinges(q_mm)
        self._hinge_key, self._hinge_value = key, value
        return value

    def _compute_hinges(self, q_mm: FloatArray) -> Hinges:
        th, dth = self._theta(float(q_mm[0]))
        crank = self._crank
        Bx = self._A[0] + crank * math.cos(th)
        By = self._A[1] + crank * math.sin(th)
        dBx, dBy = -crank * math.sin(th), crank * math.cos(th)
        out = []
        for i in range(2):
            a = th + float(q_mm[1]) + float(self._beta[i])
            r = float(self._rho[i])
            ca, sa = math.cos(a), math.sin(a)
            out.append((Bx + r * ca, By + r * sa, (dBx - r * sa) * dth, (dBy + r * ca) * dth,
                        -r * sa, r * ca))
        (R1x, R1y, d1x, d1y, q1x, q1y), (R2x, R2y, d2x, d2y, q2x, q2y) = out
        return R1x, R1y, R2x, R2y, d1x, d1y, d2x, d2y, q1x, q1y, q2x, q2y

    def _evaluate(self, q_mm: FloatArray, x: FloatArray | tuple[float, float],
                  derivatives: bool = False) -> tuple[float, ...]:
        """Φ1, Φ2, c1, c2 [mm] and, with ``derivatives``, Φ_q row-major (4 values)."""
        (R1x, R1y, R2x, R2y, dR1x_dl, dR1y_dl, dR2x_dl, dR2y_dl, dR1x_dqb, dR1y_dqb, dR2x_dqb,
         dR2y_dqb) = self._hinges(q_mm)
        q1, phi = float(x[0]), float(x[0]) + float(x[1])
        c1q, s1q, cph, sph = math.cos(q1), math.sin(q1), math.cos(phi), math.sin(phi)
        L1 = self._L1
        vx, vy = R2x - L1 * c1q, R2y + L1 * s1q  # R2 − P
        f1 = s1q * R1x + c1q * R1y - float(self._h[0])
        f2 = sph * vx + cph * vy - float(self._h[1])
        c1 = c1q * R1x - s1q * R1y
        c2 = cph * vx - sph * vy
        if not derivatives:
            return f1, f2, c1, c2
        a = s1q * dR1x_dl + c1q * dR1y_dl
        b = s1q * dR1x_dqb + c1q * dR1y_dqb
        c = sph * dR2x_dl + cph * dR2y_dl
        d = sph * dR2x_dqb + cph * dR2y_dqb
        return f1, f2, c1, c2, a, b, c, d

    def _closure(self, q_mm: FloatArray, x: FloatArray) -> FloatArray:
        f1, f2, _, _ = self._evaluate(q_mm, x)
        return np.array([f1, f2])

    def _sliders(self, q_mm: FloatArray, x: FloatArray) -> tuple[float, float]:
        _, _, c1, c2 = self._evaluate(q_mm, x)
        return c1, c2

    def _closure_jacobians(self, q_mm: FloatArray, x: FloatArray) -> tuple[FloatArray,
                                                                           FloatArray]:
        """Φ_q (per mm of l_x, per rad of q_B) and Φ_x (per rad), in mm."""
        _, _, c1, c2, a, b, c, d = self._evaluate(q_mm, x, derivatives=True)
        Phi_q = np.array([[a, b], [c, d]])
        Phi_x = np.array([[c1, 0.0], [c2 + self._L1 * math.cos(float(x[1])), c2]])
        return Phi_q, Phi_x

    def _check_workspace(self, x: FloatArray, q: object = None, pose: object = None) -> None:
        (lo0, lo1), (hi0, hi1) = self._bounds  # plain floats: two joints, every call
        x0, x1 = float(x[0]), float(x[1])
        if not (lo0 <= x0 <= hi0 and lo1 <= x1 <= hi1):
            deg = np.degrees(x)
            raise KinematicsError(
                f"pose {np.array2string(deg, precision=2)}° is outside the workspace "
                f"{np.degrees(self._x_lo).tolist()}–{np.degrees(self._x_hi).tolist()}° "
                f"(± {np.degrees(self._margin):g}°)", q=q, x=pose)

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
        self._cache = _Cache()
        arr = np.array(qs)
        return arr.min(axis=0), arr.max(axis=0)

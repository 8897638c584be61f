"""The pure-kinematic simulator: the default device, deterministic for a seed.

Each `Simulator.write()` applies one command and advances the simulation by one control
period ``dt``, in ``substeps`` explicit steps. `Simulator.read()` returns what the
sensors give at the current time (noise from a seeded generator). The equations are in
``docs/simulator.md``:

- finger (see [`finger`][qprender.sim.finger]): D_f ẋ = γ_u − K_f (x − x₀) + γ_stop +
γ_dev;
- passive joints carry no torque, so the device applies γ_dev = J⁻ᵀ [τ_a; 0];
- ``force_source`` actuator: τ_a follows the force set-point through a first-order lag and
  saturates at the force limit; the finger moves (ẋ = D_f⁻¹(...)) and q̇ = J⁻¹ ẋ;
- ``geared`` actuator: non-backdrivable, the stroke speed follows the PWM duty,
  l̇ = duty · v_max. The passive velocity and the reaction force come from the n×n system
  J_pᵀ(D_f ẋ − f) = 0, τ_a = J_aᵀ(D_f ẋ − f) with ẋ = J_a l̇ + J_p q̇_p; when moving would
  need more than the force limit, the motor stalls (the gearbox holds any static load).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import lapack

from ..arrays import FloatArray
from ..device import Command, CommandMode, Device, DeviceStatus, Measurement
from ..device_description import DeviceDescription, load_device
from ..errors import ConfigurationError, KinematicsError
from ..linalg import clip
from .finger import RELAXED, FingerModel, UserSpring, UserTorque, relaxed
from .noise import SensorNoise
from .sensors import SensorModel

ActuatorKind = Literal["force_source", "geared"]

#: What each sensor reads, one value per entry.
_READS = {"stroke": "actuator", "pot": "passive joint", "force": "actuator", "fsr": "pad"}


@dataclass(frozen=True)
class SimTruth:
    """The simulated ground truth at the current time (what no sensor sees exactly).

    Attributes:
        t: time [s]. x: finger pose [rad]. q: input joints (actuated first) [m, rad].
        tau_a: actuator force [N]. gamma_dev: torque the device applies [N·m].
        gamma_user: the user's torque [N·m]. stroke_speed: l̇ [m/s].
        J: the Jacobian γ_dev was computed with (at the start of the last substep).
    """

    t: float
    x: FloatArray
    q: FloatArray
    tau_a: FloatArray
    gamma_dev: FloatArray
    gamma_user: FloatArray
    stroke_speed: FloatArray
    J: FloatArray


def stiffness_rows(K: FloatArray, x_rows: Any) -> FloatArray | bool:
    """The finger stiffness as each finger row's 2×2 block (rows, 2, 2): the diagonal of a
    stiffness per joint, or the blocks of a matrix whose entries outside them are all zero
    (a subject's coupled joints); ``False`` for a matrix that couples two fingers."""
    rows = np.asarray(x_rows)
    out = np.zeros((rows.shape[0], 2, 2))
    if K.ndim == 1:
        for r, (i0, i1) in enumerate(rows):
            out[r, 0, 0], out[r, 1, 1] = K[i0], K[i1]
        out.setflags(write=False)
        return out
    inside = np.zeros(K.shape, dtype=bool)
    for r, idx in enumerate(rows):
        out[r] = K[np.ix_(idx, idx)]
        inside[np.ix_(idx, idx)] = True
    if np.any(K[~inside] != 0.0):
        return False
    out.setflags(write=False)
    return out


class Simulator(Device):
    """A simulated exoskeleton on a simulated finger.

    Args:
        device: a device description, or the path of its ``device.yaml``.
        actuator: ``"force_source"`` (takes force set-points) or ``"geared"`` (takes PWM
            duty; the host runs the force loop). Default: ``force_source``.
        finger: the finger's passive model (default: docs/simulator.md values, rest pose at 30 % of
            the workspace).
        user: γ_u(t, x), the user's own torque (default: relaxed, 0).
        dt: control period [s].
        substeps: integration steps per control period.
        seed: seeds the sensor noise; the same seed gives the same trace.
        x_init: initial finger pose [rad] (default: the rest pose).
        force_lag: time constant of the force-source actuator [s].
        sensor_offsets: biases added to the sensors, by name (``stroke``, ``force``,
            ``pot``, ``fsr``), per actuator or pad: what calibration must remove.
    """

    kind = "sim"

    def __init__(
        self,
        device: DeviceDescription | str | Path,
        actuator: ActuatorKind = "force_source",
        finger: FingerModel | None = None,
        user: UserTorque = relaxed,
        dt: float = 1e-3,
        substeps: int = 4,
        seed: int = 0,
        x_init: ArrayLike | None = None,
        force_lag: float = 2e-3,
        sensor_offsets: dict[str, ArrayLike] | None = None,
    ) -> None:
        desc = device if isinstance(device, DeviceDescription) else load_device(device)
        if actuator not in ("force_source", "geared"):
            raise ConfigurationError("actuator", "must be 'force_source' or 'geared'", actuator)
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigurationError("dt", f"must be a finite period > 0 s (got {dt!r})", dt)
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ConfigurationError("substeps", f"must be an integer ≥ 1 (got {substeps!r})",
                                     substeps)
        super().__init__(desc.kinematics, CommandMode.FORCE if actuator == "force_source"
                         else CommandMode.PWM, desc.actuator.force_limit_N)
        # the physics' own copy of the model: its warm starts (and caches) follow the true
        # state, never the controller's estimate, and the controller's never follow it
        kin = self._physics = copy.deepcopy(desc.kinematics)
        self.description = desc
        self.actuator = actuator
        lo, hi = kin.x_range
        self._stiffness_rows: FloatArray | bool | None = None
        self.finger = finger or FingerModel.default(kin.n, lo, hi)
        if self.finger.rest.shape != (kin.n,):
            raise ConfigurationError("finger", f"needs {kin.n} joints", self.finger)
        self.user = user
        self.dt, self.substeps, self.force_lag = float(dt), substeps, float(force_lag)
        self.seed = seed
        unknown = set(sensor_offsets or {}) - {"stroke", "force", "pot", "fsr"}
        if unknown:
            raise ConfigurationError("sensor_offsets", f"unknown sensors {sorted(unknown)}")
        self.sensor_offsets = {k: np.asarray(v, dtype=np.float64)
                               for k, v in (sensor_offsets or {}).items()}
        s = desc.sensors
        self._sensors = {
            "stroke": SensorModel.linear(s.stroke_m), "force": SensorModel.linear(s.force_N),
            "pot": SensorModel.potentiometer(s.potentiometer), "fsr": SensorModel.linear(s.fsr_N),
        }
        # every reading of a period in one compiled call (qprender.kernels.sensors): the
        # sensor table, each value's sensor and noise column, the biases per value
        from ..kernels import sensors as sensor_kernels

        self._read_rows = sensor_kernels.read_rows
        names = sensor_kernels.NAMES  # the order of a trial's values
        self._sensor_table = np.array([[self._sensors[k].resolution, self._sensors[k].noise_std,
                                        self._sensors[k].lower, self._sensors[k].upper]
                                       for k in names])
        self._sensor_of, self._noise_at, width = sensor_kernels.layout(
            kin.m, kin.n, kin.pads, tuple(self._sensors[k].noisy for k in names))
        sizes = sensor_kernels.sizes(kin.m, kin.n, kin.pads)
        offsets = []
        for name in names:
            try:
                offsets.append(np.broadcast_to(self.sensor_offsets.get(name, 0.0),
                                               (sizes[name],)))
            except ValueError:
                given = self.sensor_offsets[name]
                raise ConfigurationError(
                    f"sensor_offsets.{name}", f"needs one value or {sizes[name]} (one per "
                    f"{_READS[name]}), got {given.size}", given.tolist()) from None
        self._offsets = np.concatenate(offsets).reshape(1, -1)
        self._saturated = np.zeros(1, dtype=np.int64)
        self._noise = SensorNoise([seed], width)
        a = desc.actuator
        self.max_speed = a.max_speed_m_s
        self._stroke_range = (a.stroke_m.min, a.stroke_m.max)
        x0 = self.finger.rest if x_init is None else np.asarray(x_init, dtype=np.float64)
        self._q = kin.inverse(x0)
        self._x = kin.forward(self._q)
        self._t = 0.0
        m = kin.m
        self._tau: FloatArray = np.zeros(m)  # force-source force, or the last reaction force
        self._command = np.zeros(m)
        self._enabled = True
        self._gamma_dev = np.zeros(kin.n)
        self._gamma_user = np.zeros(kin.n)
        self._ldot: FloatArray = np.zeros(m)
        self._J = kin.jacobian(self._q, self._x)
        self._J_in_rows = False
        #: a force-source device of surrogate fingers under a spring-like user steps a
        #: whole period in one compiled call (`_compiled_period()`)
        self._fingers = kin.finger_rows() if actuator == "force_source" else None
        if self._fingers is not None:
            from ..kernels.finger import PERIOD_SCRATCH, force_source_period_rows

            self._period_rows = force_source_period_rows
            k = self._fingers.rows.P.shape[0]
            self._J_rows = np.empty((k, 2, 2))
            self._referents = np.empty((substeps, kin.n))
            self._result = np.zeros((1, 3), dtype=np.int64)
            self._trials = np.array([[0, 0, 0], [k, kin.n, m]], dtype=np.int64)
            self._trials.flags.writeable = False
            # the call's working memory, and the substeps' times
            self._lu, self._swap = np.empty((k, 4)), np.empty(k, dtype=np.int64)
            self._scratch = np.empty((PERIOD_SCRATCH, max(kin.n, 2)))
            self._times = np.empty(substeps)
            # the state the call updates in place: q, x, τ, γ_dev, γ_u, l̇ (its own arrays,
            # which the other path's results are copied into when it took a period)
            self._buffers = tuple(np.empty(size) for size in (kin.n, kin.n, m, kin.n,
                                                              kin.n, m))
        self.kinematic_faults = 0
        #: the work each actuator did on the finger so far, force × stroke increment of
        #: every substep [J]: the ground truth that energy measured from sensors estimates
        self.actuator_works: FloatArray = np.zeros(m)

    @property
    def finger(self) -> FingerModel:
        """The finger's passive model (it may be replaced between periods: a soak changes
        the stiffness)."""
        return self._finger

    @finger.setter
    def finger(self, model: FingerModel) -> None:
        self._finger = model
        #: its stiffness as each finger row's 2×2 block, made at the next period (False:
        #: a stiffness that couples fingers, which the compiled period does not step)
        self._stiffness_rows = None

    # --- the device interface ----------------------------------------------------------
    def _read(self) -> Measurement:
        kin, m, n = self._physics, self._physics.m, self._physics.n
        status = DeviceStatus.OK if self._enabled else DeviceStatus.DISABLED
        pads = kin.pad_forces(self._gamma_dev, self._q, self._x)
        out = np.empty((1, self._offsets.shape[1]))  # the measurement's vectors are its views
        self._read_rows(self._sensor_table, self._sensor_of, self._noise_at,
                        self._q.reshape(1, n), self._tau.reshape(1, m), pads.reshape(1, -1),
                        self._offsets, self._noise.next(), out, self._saturated)
        if self._saturated[0]:
            status |= DeviceStatus.SENSOR_SATURATED
        row = out[0]
        return Measurement(self._t, row[:m], row[m:n], row[n:n + m], row[n + m:], status)

    def _write(self, command: Command) -> None:
        self._enabled = command.enable
        value = np.where(np.isfinite(command.value), command.value, 0.0)
        if self.actuator == "force_source":
            self._command = clip(value, -self.force_limit, self.force_limit)
        else:
            self._command = clip(value, -1.0, 1.0)
        if not self._enabled:
            self._command = np.zeros_like(self._command)
        h = self.dt / self.substeps
        if self._compiled_period(h):
            return
        for _ in range(self.substeps):
            self._substep(h)

    def now(self) -> float:
        """Simulated time [s]: a simulated sample is never older than its step."""
        return self._t

    def _close(self) -> None:
        self._command = np.zeros(self.kinematics.m)
        self._enabled = False
        self.final_frame_sent = True

    # --- ground truth and scenario hooks -------------------------------------------------
    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self._t

    def truth(self) -> SimTruth:
        """The simulated state, for tests, logs and studies."""
        if self._J_in_rows and self._fingers is not None:
            J = np.zeros((self._physics.n, self._physics.n))
            J.ravel()[self._fingers.J_flat] = self._J_rows.ravel()
            self._J, self._J_in_rows = J, False
        return SimTruth(self._t, self._x.copy(), self._q.copy(), self._tau.copy(),
                        self._gamma_dev.copy(), self._gamma_user.copy(), self._ldot.copy(),
                        self._J.copy())

    @property
    def actuator_work(self) -> float:
        """The work all actuators did on the finger so far [J] (`actuator_works`)."""
        return float(self.actuator_works.sum())

    def stored_energy(self) -> float:
        """Elastic energy stored in the finger [J]."""
        return self.finger.stored_energy(self._x)

    # --- physics -----------------------------------------------------------------------
    def _spring(self) -> UserSpring | None:
        """The user as a spring to a referent, when it is one (``relaxed`` is one)."""
        if isinstance(self.user, UserSpring):
            return self.user
        return RELAXED if self.user is relaxed else None

    def _compiled_period(self, h: float) -> bool:
        """The period's substeps in one compiled call
        ([`force_source_period_rows()`][qprender.kernels.finger.force_source_period_rows]),
        when the device is force-source surrogate fingers, the user a `UserSpring` and the
        finger's stiffness couples the joints of one finger at most (`stiffness_rows()`);
        False (nothing done) otherwise. The same numbers as `_substep()` taken
        ``substeps`` times (tests/test_sim.py: bit for bit with a stiffness per joint, to
        1e-12 with coupled joints, whose K (x − x₀) numpy sums in its own order)."""
        layout, spring, finger = self._fingers, self._spring(), self.finger
        if layout is None or spring is None:
            return False
        if self._stiffness_rows is None:  # made at the first period
            self._stiffness_rows = stiffness_rows(finger.stiffness, layout.x_rows)
        if self._stiffness_rows is False:
            return False
        n, rows = self._physics.n, layout.rows
        times, t = self._times, self._t
        for i in range(self.substeps):  # the substeps' times, accumulated as they are
            times[i] = t
            t += h
        relaxed_user = spring.referent is None
        if not relaxed_user:
            assert spring.referent is not None
            for i in range(self.substeps):
                self._referents[i] = spring.referent(float(times[i]))
        user_k = spring.stiffness_row(n)
        alpha = 1.0 - math.exp(-h / self.force_lag) if self.force_lag > 0 else 1.0
        result = self._result
        # q, x, τ, the torques and l̇ are updated in place, in the simulator's own arrays (a
        # failed period leaves them as its last complete substep did; readers copy them)
        q, x, tau, gamma_dev, gamma_u, ldot = self._buffers
        if self._q is not q:
            for own, value in zip(self._buffers, (self._q, self._x, self._tau,
                                                  self._gamma_dev, self._gamma_user,
                                                  self._ldot), strict=True):
                own[...] = value
            self._q, self._x, self._tau = q, x, tau
            self._gamma_dev, self._gamma_user, self._ldot = gamma_dev, gamma_u, ldot
        self._period_rows(rows.P, rows.cache, layout.q_rows, layout.x_rows, self._trials,
                          q, x, tau,
                          self._command, alpha, h, self._stiffness_rows, finger.rest,
                          finger.lower, finger.upper, float(finger.stop_stiffness),
                          finger.damping, relaxed_user, user_k, self._referents,
                          self.actuator_works, gamma_dev, gamma_u, ldot, self._J_rows,
                          rows.H, rows.status, result, self._lu, self._swap, self._scratch)
        done = int(result[0, 0])
        self.kinematic_faults += int(result[0, 2])
        if done:
            self._J_in_rows = True  # J is the rows' (assembled when the truth is asked for)
            self._t = float(times[done - 1]) + h
        if result[0, 1] == 1:
            raise np.linalg.LinAlgError("the Jacobian is singular")
        if result[0, 1] == 2:
            self._physics.jacobian(self._q, self._x)  # raises the Jacobian's own error
        return True

    def _substep(self, h: float) -> None:
        kin, m = self._physics, self._physics.m
        J = kin.jacobian(self._q, self._x)
        J_a, J_p = J[:, :m], J[:, m:]
        # one LU of J for both solves (Jᵀγ = [τ; 0] and J q̇ = ẋ), as RenderState does
        lu, piv, info = lapack.dgetrf(J)
        if info > 0:
            raise np.linalg.LinAlgError("the Jacobian is singular")
        D = self.finger.damping
        gamma_u = np.asarray(self.user(self._t, self._x), dtype=np.float64)
        f = gamma_u + self.finger.passive_torque(self._x)
        if self.actuator == "force_source":
            alpha = 1.0 - math.exp(-h / self.force_lag) if self.force_lag > 0 else 1.0
            self._tau = np.asarray(self._tau + alpha * (self._command - self._tau),
                                   dtype=np.float64)
            rhs = np.zeros(kin.n)
            rhs[:m] = self._tau
            gamma_dev = lapack.dgetrs(lu, piv, rhs, trans=1)[0]
            xdot = (f + gamma_dev) / D
            qdot = lapack.dgetrs(lu, piv, xdot)[0]
            self._ldot = qdot[:m]
        else:
            ldot = self._command * self.max_speed
            lo, hi = self._stroke_range
            ldot = np.where((self._q[:m] >= hi) & (ldot > 0), 0.0, ldot)
            ldot = np.where((self._q[:m] <= lo) & (ldot < 0), 0.0, ldot)
            qdot_p, xdot, tau = self._geared_response(J_a, J_p, D, f, ldot)
            # a stall needs |τ| > max(limit, |τ at rest|) ≥ limit: only then is τ₀ needed
            if np.any(np.abs(tau) > self.force_limit + 1e-12):
                tau0 = self._geared_response(J_a, J_p, D, f, np.zeros(m))[2]
                hold = np.maximum(self.force_limit, np.abs(tau0))
                if np.any(np.abs(tau) > hold + 1e-12):  # stall at the force limit
                    span = tau - tau0
                    with np.errstate(divide="ignore", invalid="ignore"):
                        scale = np.where(np.abs(tau) > hold,
                                         (np.sign(tau) * hold - tau0) / span, 1.0)
                    ldot = ldot * clip(np.nan_to_num(scale), 0.0, 1.0)
                    qdot_p, xdot, tau = self._geared_response(J_a, J_p, D, f, ldot)
            self._tau = tau
            self._ldot = ldot
            qdot = np.concatenate((ldot, qdot_p))
            rhs = np.zeros(kin.n)
            rhs[:m] = tau
            gamma_dev = lapack.dgetrs(lu, piv, rhs, trans=1)[0]
        self.actuator_works += self._tau * qdot[:m] * h
        q_new = self._q + h * qdot
        try:
            x_new = kin.forward(q_new, self._x)
        except KinematicsError:
            self.kinematic_faults += 1  # keep the last valid state; the stops push back
            x_new, q_new = self._x, self._q
        self._q, self._x = q_new, x_new
        self._gamma_dev, self._gamma_user, self._J = gamma_dev, gamma_u, J
        self._t += h

    @staticmethod
    def _geared_response(J_a: FloatArray, J_p: FloatArray, D: FloatArray, f: FloatArray,
                         ldot: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(q̇_p, ẋ, τ_a) for a prescribed stroke speed: the passive rows of
        Jᵀ(D ẋ − f) = [τ_a; 0] give q̇_p, the actuated rows give τ_a."""
        DJp = D[:, None] * J_p
        A = J_p.T @ DJp
        b = J_p.T @ (f - D * (J_a @ ldot))
        qdot_p = np.linalg.solve(A, b) if A.size else np.zeros(0)
        xdot = J_a @ ldot + J_p @ qdot_p
        tau = J_a.T @ (D * xdot - f)
        return qdot_p, xdot, tau

"""One simulated trial: a subject, a rendering condition and a scenario, run in closed loop
on the simulated device; its trace and its metrics.

A *condition* is a strategy with its constraints (every condition is saturated at the
device's force limit). The rendered torques of a trial are:

- ``gamma_cmd``: what the renderer commanded, γ_r = J⁻ᵀ[τ_a; 0] (before the safety filter);
- ``gamma_act``: what the device actually applied, from the sensed actuator force;
- ``gamma_best``: the best renderable torque at the same pose — the saturated ForceSpace
  solution for this step's γ_d — so that strategies on different trajectories can be
  compared where they are (zero difference for ForceSpace by construction).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import block_diag

from ...arrays import FloatArray
from ...constraints import ActuatorSaturation
from ...constraints.base import Constraint
from ...control import Controller, SafetyFilter, SafetyLimits, StepRecord
from ...control.controller import delivered_works
from ...device_description import DeviceDescription
from ...errors import ConfigurationError
from ...kinematics import Hand, Kinematics, SurrogateFinger
from ...passivity import PassivityVerdict, analyse, rendered_stiffness
from ...render import Renderer
from ...scenarios import Scenario
from ...sim import FingerModel, Simulator
from ...state import Proxy, RenderState
from ...stiffness import identification
from ...strategies import ForceSpace, Strategy
from .conditions import builtin_conditions, make_condition
from .metrics import rms_ratio
from .results import Trace
from .settings import Settings
from .subjects import Subject


def finger_modules(kin: Kinematics) -> list[SurrogateFinger]:
    """The surrogate finger modules of a study device: the finger itself, or each finger of a
    hand of surrogate fingers."""
    fingers = kin.fingers if isinstance(kin, Hand) else [kin]
    if not all(isinstance(f, SurrogateFinger) for f in fingers):
        raise ConfigurationError("study.device", "the study simulates surrogate fingers "
                                 "(model: surrogate_finger, or a hand of them), got "
                                 f"{type(kin).__name__}")
    return [f for f in fingers if isinstance(f, SurrogateFinger)]


def subject_device(base: DeviceDescription,
                   subjects: Sequence[Subject]) -> DeviceDescription:
    """The device worn by this subject: the same exoskeleton on the subject's phalanges (one
    subject per finger module)."""
    modules = finger_modules(base.kinematics)
    if len(subjects) != len(modules):
        raise ConfigurationError("study.device", f"{len(modules)} finger modules for "
                                 f"{len(subjects)} fingers of a subject")
    fitted = [SurrogateFinger(dataclasses.replace(f.geometry, L1=s.L1_mm * 1e-3,
                                                     L2=s.L2_mm * 1e-3))
              for f, s in zip(modules, subjects, strict=True)]
    kin: Kinematics = Hand(fitted) if isinstance(base.kinematics, Hand) else fitted[0]
    return dataclasses.replace(base, kinematics=kin)


def subject_finger(kin: Kinematics, subjects: Sequence[Subject]) -> FingerModel:
    """The simulated finger(s) of a subject on the device ``kin``: a stiffness per joint
    (block-diagonal when a subject's joints are coupled), per-joint damping, the default
    rest pose."""
    lo, hi = kin.x_range
    rest = FingerModel.default(kin.n, lo, hi).rest
    # uncoupled fingers: a stiffness per joint (the simulator's compiled period steps it)
    stiffness = (np.concatenate([s.stiffness for s in subjects])
                 if not any(s.coupling for s in subjects)
                 else block_diag(*(s.stiffness_matrix for s in subjects)))
    return FingerModel(stiffness, np.concatenate([s.damping for s in subjects]), rest, lo, hi)


class ObservedRenderer(Renderer):
    """A renderer that also records, at each step, the best renderable torque at that pose
    and, every few steps, the rendered stiffness's symmetric-part eigenvalues."""

    def __init__(self, strategy: Strategy, constraints: Sequence[Constraint],
                 settings: Settings) -> None:
        super().__init__(strategy, constraints, solver=settings.solver)
        self._best = Renderer(ForceSpace(settings.stiffness),
                              [ActuatorSaturation(settings.force_limit)], solver=settings.solver)
        self._every = settings.passivity_every
        self.best: list[FloatArray] = []
        self.eigenvalues: list[tuple[int, FloatArray, float, bool]] = []

    def step(self, state: RenderState, x_d: ArrayLike) -> Proxy:
        proxy = super().step(state, x_d)
        self.best.append(self._best.step(state, x_d).gamma_r)
        i = len(self.best) - 1
        if i % self._every == 0:
            a = analyse(rendered_stiffness(self.strategy, state))
            self.eigenvalues.append((i, a.symmetric_eigenvalues, a.skew_norm,
                                     a.verdict is PassivityVerdict.ACTIVE))
        return proxy


@dataclass
class TrialParts:
    """Everything one trial runs with, made as the trial engine makes it: the subject's
    device and finger, the scenario, the condition's strategy and constraints, the observed
    renderer, the simulator and the controller, and the steps to run."""

    device: DeviceDescription
    finger: FingerModel
    scenario: Scenario
    strategy: Strategy
    constraints: list[Constraint]
    renderer: ObservedRenderer
    sim: Simulator
    controller: Controller
    records: list[StepRecord]
    steps: int


def trial_parts(base: DeviceDescription, subjects: Sequence[Subject], condition: str,
                scenario_factory: Callable[[], Scenario], duration: float, settings: Settings,
                active_stiffness: float = 0.0,
                section: dict[str, Any] | None = None) -> TrialParts:
    """One trial's parts (see `simulate()` for the arguments), nothing run yet."""
    device = subject_device(base, subjects)
    kin = device.kinematics
    finger = subject_finger(kin, subjects)
    scenario = scenario_factory()
    K = finger.stiffness
    user_stiffness = (K if K.ndim == 2 else np.diag(K)) + active_stiffness * np.eye(kin.n)
    if section is None:
        known = builtin_conditions(settings)
        if condition not in known:
            raise ConfigurationError("condition", f"unknown condition {condition!r}; "
                                     f"built-in: {', '.join(known)}", condition)
        section = known[condition]
    strategy, constraints = make_condition(condition, section, device, settings,
                                           user_stiffness)
    renderer = ObservedRenderer(strategy, constraints, settings)
    sim = Simulator(device, "force_source", finger, user=scenario.user(), dt=settings.dt,
                    seed=subjects[0].seed, force_lag=settings.force_lag)
    records: list[StepRecord] = []  # a trial is short and its metrics need every step
    controller = Controller(sim, renderer, scenario, settings.dt,
                            SafetyFilter(SafetyLimits(settings.force_limit), kin.m, settings.dt),
                            records=records)
    return TrialParts(device, finger, scenario, strategy, constraints, renderer, sim,
                      controller, records, round(duration / settings.dt))


def simulate(base: DeviceDescription, subjects: Sequence[Subject], condition: str,
             scenario_factory: Callable[[], Scenario], duration: float, settings: Settings,
             active_stiffness: float = 0.0, section: dict[str, Any] | None = None) -> Trace:
    """Run one trial in closed loop on the simulated device, worn by ``subjects`` (one per
    finger module; the simulator's noise is seeded by the first). ``condition`` names a
    built-in condition, or ``section`` gives it ([`conditions`][qprender.app.study.conditions]).
    ``active_stiffness`` is the user's own stiffness in this scenario [N·m/rad]: the true
    K_st is the passive K_f plus it on every joint."""
    parts = trial_parts(base, subjects, condition, scenario_factory, duration, settings,
                        active_stiffness, section)
    sim, controller = parts.sim, parts.controller
    truth = []
    with sim:
        for _ in range(parts.steps):
            truth.append(sim.truth().x.copy())  # the pose this step's measurement reads
            controller.step()
    return _trace(parts.records, parts.renderer, parts.device.kinematics, truth,
                  sim.actuator_works.copy(), identification(controller.estimator) or {})


def _trace(trial: list[StepRecord], renderer: ObservedRenderer, kin: Any,
           truth: list[FloatArray], true_works: FloatArray,
           estimator: dict[str, float]) -> Trace:
    rendered = [i for i, r in enumerate(trial) if r.proxy is not None]
    records = [trial[i] for i in rendered]
    n = kin.n
    nan = np.full(n, np.nan)
    rows: dict[str, list[Any]] = {k: [] for k in TRACE_ROWS}
    statuses: dict[str, int] = {}
    for r in records:
        p = r.proxy
        assert p is not None and r.measurement is not None and r.state is not None
        meas = r.measurement
        rows["t"].append(r.t)
        rows["x"].append(r.x)
        rows["x_d"].append(r.x_d)
        rows["x_proxy"].append(nan if p.x is None else p.x)
        rows["gamma_d"].append(p.gamma_d)
        rows["gamma_star"].append(p.gamma_r if p.gamma_star is None else p.gamma_star)
        rows["gamma_cmd"].append(p.gamma_r)
        rows["gamma_act"].append(r.state.rendered_torque(meas.tau_a))
        rows["gamma_pads"].append(kin.pad_torques(meas.pad_forces, meas.q, r.x))
        rows["force"].append(r.force)
        rows["q_a"].append(r.q_a)
        rows["tank"].append(np.nan if p.energy is None else p.energy)
        statuses[p.status.value] = statuses.get(p.status.value, 0) + 1
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in rows.items()}
    eig = renderer.eigenvalues
    return trace_from_rows(
        arrays, np.asarray([truth[i] for i in rendered], dtype=np.float64),
        np.asarray(renderer.best, dtype=np.float64)[:len(records)],
        (np.array([e[0] for e in eig], dtype=np.float64), np.array([e[1][0] for e in eig]),
         np.array([e[1][-1] for e in eig]), np.array([e[2] for e in eig]),
         np.array([float(e[3]) for e in eig])),
        delivered_works(trial), statuses, true_works, estimator)


#: The per-step rows of a trace that a trial's steps give (`trace_from_rows()`).
TRACE_ROWS = ("t", "x", "x_d", "x_proxy", "gamma_d", "gamma_star", "gamma_cmd", "gamma_act",
              "gamma_pads", "force", "q_a", "tank")


def trace_from_rows(arrays: dict[str, FloatArray], x_true: FloatArray, gamma_best: FloatArray,
                    eig: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
                    delivered: FloatArray, statuses: dict[str, int], true_works: FloatArray,
                    estimator: dict[str, float]) -> Trace:
    """A trial's trace from its rendered steps' rows (`TRACE_ROWS`, one row per step),
    the true poses, the best renderable torques, the rendered stiffness's samples (steps,
    smallest and largest symmetric eigenvalue, skew norm, active), the delivered and true
    work per actuator, the renderer's statuses and the estimator's report: what both
    engines hand the metrics."""
    work = np.einsum("ij,ij->i", arrays["force"][:-1], np.diff(arrays["q_a"], axis=0))
    energy = np.concatenate(([0.0], np.cumsum(np.nan_to_num(work))))
    steps, eig_min, eig_max, skew, active = eig
    return Trace(
        **arrays, x_true=x_true, gamma_best=gamma_best, eig_steps=steps, eig_min=eig_min,
        eig_max=eig_max, skew=skew, active=active,
        delivered_energy=float(delivered.sum()), statuses=statuses,
        true_energy=float(true_works.sum()), estimator=estimator, delivered_works=delivered,
        true_works=true_works, energy=energy)


def trace_metrics(trace: Trace, fingers: int = 1) -> dict[str, float]:
    """Every scalar metric of a trial (per joint j0, j1, … and overall). On a hand of
    ``fingers`` fingers, the errors and energies are also given per finger (``_f0``, …:
    over that finger's joints and actuators)."""
    out: dict[str, float] = {}
    n = trace.gamma_d.shape[1]
    per_finger = n // fingers if fingers > 1 else 0

    def put(name: str, error: FloatArray, reference: FloatArray) -> None:
        per_joint, overall = rms_ratio(error, reference)
        out[name] = overall
        for j, v in enumerate(per_joint):
            out[f"{name}_j{j}"] = float(v)
        for f in range(fingers if per_finger else 0):
            joints = slice(f * per_finger, (f + 1) * per_finger)
            out[f"{name}_f{f}"] = rms_ratio(error[:, joints], reference[:, joints])[1]

    put("torque_error", trace.gamma_act - trace.gamma_d, trace.gamma_d)
    put("pose_error", trace.x_true - trace.x_d, trace.x_d)
    put("same_pose_error", trace.gamma_cmd - trace.gamma_best, trace.gamma_best)
    put("fsr_error", trace.gamma_pads - trace.gamma_star, trace.gamma_star)
    out["delivered_energy"] = trace.delivered_energy
    out["true_energy"] = trace.true_energy
    if per_finger:
        m = len(trace.true_works) // fingers
        for f in range(fingers):
            actuators = slice(f * m, (f + 1) * m)
            out[f"delivered_energy_f{f}"] = float(trace.delivered_works[actuators].sum())
            out[f"true_energy_f{f}"] = float(trace.true_works[actuators].sum())
    out["eig_min"] = float(np.min(trace.eig_min)) if trace.eig_min.size else float("nan")
    out["active_fraction"] = float(np.mean(trace.active)) if trace.active.size else float(
        "nan")
    out["skew_max"] = float(np.max(trace.skew)) if trace.skew.size else float("nan")
    out["fallbacks"] = float(sum(v for k, v in trace.statuses.items()
                                 if k not in ("ok", "degenerate")))
    ident = trace.estimator  # NaN for conditions without an estimator
    nan = float("nan")
    out["estimate_identified"] = ident["identified"] if ident else nan
    out["estimate_updates"] = ident["accepted"] / max(ident["samples"], 1.0) if ident else nan
    out["estimate_excitation"] = ident["excitation"] if ident else nan
    return out

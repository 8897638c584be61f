"""Random, well-conditioned rendering states for property tests (seeded numpy draws)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from hypothesis import strategies as st

import qprender as qr
from qprender.app.config import build_strategy
from qprender.app.schemas import STRATEGIES as STRATEGY_REGISTRY

FloatArray = np.ndarray


@dataclass(frozen=True)
class Case:
    state: qr.RenderState
    x_d: FloatArray
    k: float
    K_st: FloatArray
    seed: int

    @property
    def n(self) -> int:
        return self.state.n

    @property
    def m(self) -> int:
        return self.state.m


def random_jacobian(rng: np.random.Generator, n: int, m: int) -> FloatArray:
    """J = U diag(s) Vᵀ with s in [1, 10], then actuated columns scaled to rad/m-like
    magnitudes (10–100) and passive columns to 0.5–15: condition number ≤ ~3e3."""
    U = sla.qr(rng.standard_normal((n, n)))[0]
    V = sla.qr(rng.standard_normal((n, n)))[0]
    J = U @ np.diag(rng.uniform(1.0, 10.0, n)) @ V.T
    scale = np.concatenate((rng.uniform(10.0, 100.0, m), rng.uniform(0.5, 15.0, n - m)))
    return J * scale / np.sqrt(n)


def user_stiffness(rng: np.random.Generator, n: int, symmetric: bool) -> FloatArray:
    """A positive definite K_st (N·m/rad magnitudes 0.02–1); generic ones are not symmetric."""
    B = rng.standard_normal((n, n))
    K = B @ B.T / n + np.eye(n)
    if not symmetric:
        K = K + 0.3 * rng.standard_normal((n, n))
        K = K + np.eye(n) * max(0.0, -np.min(np.linalg.eigvalsh(0.5 * (K + K.T)))) + 0.1 * np.eye(n)
    return K * rng.uniform(0.02, 1.0)


def make_case(seed: int, n: int, m: int, symmetric_kst: bool = False) -> Case:
    rng = np.random.default_rng(seed)
    J = random_jacobian(rng, n, m)
    x = rng.uniform(-1.0, 1.0, n)
    x_d = x + rng.uniform(-0.5, 0.5, n)
    state = qr.RenderState(x, J[:, :m], J[:, m:], qdot_a=rng.uniform(-0.05, 0.05, m), dt=1e-3)
    return Case(state, x_d, float(rng.uniform(0.05, 5.0)),
                user_stiffness(rng, n, symmetric_kst), seed)


@st.composite
def cases(draw: st.DrawFn, max_n: int = 15, underactuated: bool = False) -> Case:
    """A state with n ≤ max_n joints and 1 ≤ m ≤ n actuators (m < n if underactuated)."""
    n = draw(st.integers(2, max_n))
    m = draw(st.integers(1, n - 1 if underactuated else n))
    seed = draw(st.integers(0, 2**32 - 1))
    return make_case(seed, n, m)


def hand_case(seed: int, fingers: int, joints_per_finger: int = 2) -> Case:
    """A block-diagonal hand of one-actuator fingers (actuated columns first)."""
    rng = np.random.default_rng(seed)
    n = fingers * joints_per_finger
    J_a = np.zeros((n, fingers))
    J_p = np.zeros((n, n - fingers))
    for f in range(fingers):
        Jf = random_jacobian(rng, joints_per_finger, 1)
        rows = slice(f * joints_per_finger, (f + 1) * joints_per_finger)
        J_a[rows, f] = Jf[:, 0]
        J_p[rows, f * (joints_per_finger - 1):(f + 1) * (joints_per_finger - 1)] = Jf[:, 1:]
    x = rng.uniform(-1.0, 1.0, n)
    x_d = x + rng.uniform(-0.5, 0.5, n)
    K_blocks = [user_stiffness(rng, joints_per_finger, False) for _ in range(fingers)]
    state = qr.RenderState(x, J_a, J_p, qdot_a=rng.uniform(-0.05, 0.05, fingers), dt=1e-3)
    return Case(state, x_d, float(rng.uniform(0.05, 5.0)), sla.block_diag(*K_blocks), seed)


def strategy_for(name: str, case: Case) -> qr.Strategy:
    """The registered strategy ``name`` with the case's k (and its K_st as a fixed matrix,
    for a strategy that takes one), built by its schema as a configuration would."""
    return build_strategy({"name": name, "stiffness": case.k}, case.n, case.m,
                          user_stiffness=case.K_st)


#: every built-in strategy (a new one is in every test that takes this list)
STRATEGIES = tuple(STRATEGY_REGISTRY.names())


def closed_form_torque(strategy: qr.Strategy, case: Case) -> tuple[FloatArray, FloatArray]:
    """(τ_a, γ_r) of the strategy's closed form, computed without any solver."""
    terms = strategy.terms(case.state, np.asarray(case.x_d))
    tau = terms.actuator_map(terms.closed_form().z)
    return tau, case.state.rendered_torque(tau)

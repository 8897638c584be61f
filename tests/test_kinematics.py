"""The surrogate finger, the hand and the constant model: Jacobians against central finite
differences, round trips, the reference pose and the ranges of docs/simulator.md."""

from __future__ import annotations

import math

import numpy as np
import pytest

import qprender as qr
from qprender.errors import KinematicsError
from qprender.kinematics import Hand, Kinematics, SurrogateFinger

from .constant_kinematics import ConstantJacobian
from .finger_oracle import OracleFinger

FINGER = SurrogateFinger()
#: the Python form the compiled closure replaced: the solver's own steps are counted on it
ORACLE = OracleFinger()
SAMPLES = FINGER.workspace_samples(240, seed=1)
#: central-difference steps: 1 µm of stroke, 1 µrad of rocker angle
STEPS = np.array([1e-6, 1e-6])


def finite_difference_jacobian(kin: Kinematics, q: np.ndarray, steps: np.ndarray) -> np.ndarray:
    x = kin.forward(q)
    J = np.empty((kin.n, kin.n))
    for j in range(kin.n):
        dq = np.zeros(kin.n)
        dq[j] = steps[j]
        J[:, j] = (kin.forward(q + dq, x) - kin.forward(q - dq, x)) / (2 * steps[j])
    return J


def test_jacobian_matches_central_differences_over_the_workspace() -> None:
    """Relative error per column ≤ 1e-6 on 240 workspace samples."""
    worst = 0.0
    for q in SAMPLES:
        J = FINGER.jacobian(q)
        J_fd = finite_difference_jacobian(FINGER, q, STEPS)
        err = np.linalg.norm(J - J_fd, axis=0) / np.linalg.norm(J, axis=0)
        worst = max(worst, float(err.max()))
    assert worst <= 1e-6, worst


def test_inverse_of_forward_is_identity() -> None:
    for q in SAMPLES:
        x = FINGER.forward(q)
        np.testing.assert_allclose(FINGER.inverse(x, q + np.array([2e-4, 0.01])), q, rtol=0,
                                   atol=1e-9)
        np.testing.assert_allclose(FINGER.forward(FINGER.inverse(x)), x, rtol=0, atol=1e-9)


def test_reference_pose() -> None:
    """x = 0, q = 0 at θ = 15°, c1 = 28 mm, c2 = 18 mm (to the rounding of the parameters)."""
    assert np.degrees(ORACLE._theta(0.0)[0])  # θ(l_x = 0) == pytest.approx(15.0, abs=1e-3)
    x = FINGER.forward([0.0, 0.0])
    assert np.all(np.abs(np.degrees(x)) < 0.05)
    c = FINGER.slider_travel([0.0, 0.0], [0.0, 0.0]) * 1e3
    np.testing.assert_allclose(c, [28.0, 18.0], atol=0.01)


def grid() -> list[tuple[np.ndarray, np.ndarray]]:
    """(x, q) on a 13×13 grid of the workspace box, corners included."""
    lo, hi = FINGER.x_range
    out, guess = [], None
    for q1 in np.linspace(lo[0], hi[0], 13):
        for q2 in np.linspace(lo[1], hi[1], 13):
            guess = FINGER.inverse([q1, q2], guess)
            out.append((np.array([q1, q2]), guess))
    return out


def test_listed_ranges_are_reproduced() -> None:
    """docs/simulator.md over q1 ∈ [0, 45°], q2 ∈ [0, 60°], to the last digit listed."""
    rows = []
    for x, q in grid():
        J = FINGER.jacobian(q, x)
        c = FINGER.slider_travel(q, x) * 1e3
        rows.append([q[0] * 1e3, np.degrees(q[1]), *c, J[0, 0] / 1e3, J[1, 0] / 1e3,
                     J[0, 1], J[1, 1]])
    r = np.array(rows)
    listed = {  # column: (min, max, tolerance)
        0: (0.0, 16.1, 0.05), 1: (-9.8, 0.0, 0.05), 2: (19.7, 28.0, 0.05), 3: (4.9, 18.0, 0.05),
        4: (0.050, 0.089, 0.001), 5: (-0.075, 0.034, 0.001), 6: (1.41, 2.14, 0.01),
        7: (-15.7, -4.7, 0.1),
    }
    for col, (lo, hi, tol) in listed.items():
        assert r[:, col].min() == pytest.approx(lo, abs=tol), col
        assert r[:, col].max() == pytest.approx(hi, abs=tol), col


def test_conditioning_bound_over_the_workspace() -> None:
    """The bound stated in docs/simulator.md: cond₂(J) ≤ 20 (SI units) and c2 ≥ 4.9 mm."""
    for x, q in grid():
        assert np.linalg.cond(FINGER.jacobian(q, x)) <= 20.0
        assert FINGER.slider_travel(q, x)[1] >= 4.9e-3 - 1e-5


def test_jacobian_varies_across_the_workspace() -> None:
    Js = np.array([FINGER.jacobian(q) for q in SAMPLES[:50]])
    spread = Js.std(axis=0) / np.abs(Js).mean(axis=0)
    assert np.all(spread > 0.05)


def newton_iterations(kin: OracleFinger, q: np.ndarray, x_guess: np.ndarray) -> int:
    """Newton iterations the forward solve needs from ``x_guess`` (its own steps, counted)."""
    q_mm = kin._to_mm(q)
    x = np.asarray(x_guess, dtype=np.float64).copy()
    for i in range(kin.max_iter):
        if np.max(np.abs(kin._closure(q_mm, x))) <= kin.tol:
            return i
        f1, f2, c1, c2 = kin._evaluate(q_mm, x)  # one Newton step, as the solver takes it
        d1 = f1 / c1
        d2 = (f2 - (c2 + kin._L1 * math.cos(float(x[1]))) * d1) / c2
        x = x - np.array([d1, d2])
    return kin.max_iter


def test_newton_converges_in_four_iterations_from_two_degrees() -> None:
    for q in SAMPLES[:100]:
        x = FINGER.forward(q)
        for offset in ([2.0, 2.0], [-2.0, 2.0], [2.0, -2.0], [-2.0, -2.0]):
            assert newton_iterations(ORACLE, q, x + np.radians(offset)) <= 4


def test_forward_recovers_from_a_bad_warm_start() -> None:
    q = SAMPLES[3]
    x = FINGER.forward(q)
    np.testing.assert_allclose(FINGER.forward(q, x + np.array([1.5, -2.0])), x, atol=1e-12)


def _trajectory(q0: np.ndarray, steps: int = 2000) -> list[np.ndarray]:
    """Input joints along a smooth 1 kHz-like motion: ±1 mm of stroke, ±1° of rocker."""
    t = np.linspace(0.0, 6.0, steps)
    return [q0 + np.array([1e-3 * np.sin(a), 0.017 * np.sin(2 * a)]) for a in t]


def _evaluations(kin: OracleFinger) -> dict[str, int]:
    calls = {"n": 0}
    inner = kin._evaluate

    def counted(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        return inner(*args, **kwargs)

    kin._evaluate = counted  # type: ignore[method-assign]
    return calls


def test_the_predicted_warm_start_gives_the_cold_solution_in_fewer_evaluations() -> None:
    """Along a trajectory, each forward solve starts from x + ∂x/∂q·Δq: the same pose as a
    solve from a guess 2° away (to 1e-11 rad, the closure tolerance in angle), in about two
    closure evaluations (a Newton step and its check) where a start from the last solution
    takes three (counted on the Python form, which the compiled one equals bit for bit)."""
    kin, cold, plain = OracleFinger(), OracleFinger(), OracleFinger()
    plain._predicted = lambda q_mm, start: start  # type: ignore[method-assign]
    q0 = kin.inverse(np.radians([25.0, 35.0]))
    path = _trajectory(q0)
    x = x_plain = kin.forward(path[0])
    plain.forward(path[0])
    calls, plain_calls = _evaluations(kin), _evaluations(plain)
    for q in path[1:]:
        x = kin.forward(q, x)
        x_plain = plain.forward(q, x_plain)
        x_cold = cold.forward(q, x + np.radians([2.0, -2.0]))
        np.testing.assert_allclose(x, x_cold, rtol=0.0, atol=1e-11)
    solves = len(path) - 1
    assert calls["n"] <= 2.05 * solves, calls["n"] / solves
    assert calls["n"] <= 0.75 * plain_calls["n"], (calls["n"], plain_calls["n"])


def test_the_jacobian_kept_by_forward_equals_the_one_computed_afresh() -> None:
    kin = SurrogateFinger()
    for q in SAMPLES[:50]:
        x = kin.forward(q)
        kept = kin.jacobian(q, x)
        kin.rows.cache[0, 0] = 0.0  # no solution kept: the evaluation at (q, x)
        np.testing.assert_array_equal(kept, kin.jacobian(q, x))


def test_a_jump_in_the_input_still_converges_on_the_physical_branch() -> None:
    """A prediction from far away (a reset, a dropped sample) falls back to the last
    solution as the start, then to the closed form: the pose is the cold solve's."""
    kin, cold = SurrogateFinger(), SurrogateFinger()
    x = kin.forward(SAMPLES[0])
    for q in SAMPLES[1:60]:  # independent samples: every step a jump
        x = kin.forward(q, x)
        np.testing.assert_allclose(x, cold.forward(q), rtol=0.0, atol=1e-10)


def test_pad_forces_to_joint_torques() -> None:
    """γ2 = F2·c2, γ1 = F1·c1 + F2·(c2 + L1 cos q2), the transpose of Φ_x (virtual work)."""
    L1 = FINGER.geometry.L1
    for x, q in grid()[::7]:
        F = np.array([1.3, -0.7])
        c1, c2 = FINGER.slider_travel(q, x)
        gamma = FINGER.pad_torques(F, q, x)
        np.testing.assert_allclose(gamma, [F[0] * c1 + F[1] * (c2 + L1 * np.cos(x[1])),
                                           F[1] * c2], rtol=1e-12)
        _, Phi_x = ORACLE._closure_jacobians(np.array([q[0] * 1e3, q[1]]), x)
        np.testing.assert_allclose(gamma, Phi_x.T @ F * 1e-3, rtol=1e-12)


@pytest.mark.parametrize("x_deg", [[-10.0, 20.0], [30.0, 75.0], [70.0, 10.0]])
def test_inverse_outside_the_workspace_fails_clearly(x_deg: list[float]) -> None:
    with pytest.raises(KinematicsError, match="outside the workspace") as err:
        FINGER.inverse(np.radians(x_deg))
    assert err.value.x is not None


def test_forward_beyond_the_stroke_fails_clearly() -> None:
    with pytest.raises(KinematicsError):
        FINGER.forward([0.2, 0.0])
    with pytest.raises(KinematicsError, match="finite"):
        FINGER.forward([np.nan, 0.0])


def test_render_state_from_kinematics() -> None:
    state = FINGER.render_state(SAMPLES[0], qdot_a=[0.0], dt=1e-3)
    assert (state.n, state.m) == (2, 1)
    np.testing.assert_allclose(state.J, FINGER.jacobian(SAMPLES[0]))
    proxy = qr.render(state, state.x + 0.1, qr.ForceSpace(0.5))
    assert proxy.status is qr.Status.OK


class TestHand:
    hand = Hand([SurrogateFinger() for _ in range(5)])

    def test_sizes_and_layout(self) -> None:
        assert (self.hand.n, self.hand.m) == (10, 5)
        q = self.hand.workspace_samples(3, seed=2)[0]
        J = self.hand.jacobian(q)
        J_a, J_p = J[:, :5], J[:, 5:]
        for f, (xi, qi) in enumerate(zip(self.hand._x_idx, self.hand._q_idx, strict=True)):
            np.testing.assert_allclose(J[np.ix_(xi, qi)], self.hand.fingers[f].jacobian(q[qi]))
            assert np.count_nonzero(J_a[:, f]) == 2 and np.count_nonzero(J_p[:, f]) == 2
            others = np.setdiff1d(np.arange(10), xi)
            assert np.all(J_a[others, f] == 0.0)

    def test_round_trip_and_finite_differences(self) -> None:
        for q in self.hand.workspace_samples(20, seed=3):
            x = self.hand.forward(q)
            np.testing.assert_allclose(self.hand.inverse(x), q, atol=1e-9)
            J = self.hand.jacobian(q, x)
            J_fd = finite_difference_jacobian(self.hand, q, np.full(10, 1e-6))
            err = np.linalg.norm(J - J_fd, axis=0) / np.linalg.norm(J, axis=0)
            assert err.max() <= 1e-6

    def test_hand_renders_per_finger(self) -> None:
        q = self.hand.workspace_samples(2, seed=4)[0]
        state = self.hand.render_state(q)
        proxy = qr.render(state, state.x + 0.05, qr.ForceSpace(0.5), solver="closed-form")
        assert proxy.status is qr.Status.OK
        assert np.abs(state.J_p.T @ proxy.gamma_r).max() < 1e-12

    def test_bad_lengths_name_the_argument(self) -> None:
        with pytest.raises(qr.ConfigurationError, match="q: must have 10 entries"):
            self.hand.forward(np.zeros(3))


def test_constant_jacobian_model() -> None:
    J = np.array([[2.0, 0.5], [-1.0, 3.0]])
    kin = ConstantJacobian(J, m=1, x0=[0.1, 0.2])
    q = np.array([0.3, -0.2])
    np.testing.assert_allclose(kin.forward(q), [0.1, 0.2] + J @ q)
    np.testing.assert_allclose(kin.inverse(kin.forward(q)), q)
    np.testing.assert_allclose(kin.jacobian(q), J)
    with pytest.raises(qr.ConfigurationError):
        ConstantJacobian(np.zeros((2, 2)), m=1)


def test_a_hands_pad_torques_invert_its_pad_forces() -> None:
    hand = Hand([SurrogateFinger() for _ in range(3)])
    x = hand.forward(hand.inverse(np.tile(np.radians([25.0, 30.0]), 3)))
    q = hand.inverse(x)
    gamma = np.array([0.05, 0.02, -0.03, 0.01, 0.0, 0.04])
    forces = hand.pad_forces(gamma, q, x)
    assert forces.shape == (hand.pads,)
    np.testing.assert_allclose(hand.pad_torques(forces, q, x), gamma, rtol=1e-12, atol=1e-15)
    with pytest.raises(qr.ConfigurationError, match="forces"):
        hand.pad_torques(forces[:-1], q, x)


def assert_same(compiled: SurrogateFinger, oracle: OracleFinger, call: str, *args: object
                ) -> object:
    """The compiled finger and the Python form give the same bits, or the same error; the
    value (each is called once: their warm starts move alike)."""
    try:
        want = getattr(oracle, call)(*args)
    except KinematicsError as err:
        with pytest.raises(KinematicsError) as got:
            getattr(compiled, call)(*args)
        assert str(got.value) == str(err), call
        return None
    got = getattr(compiled, call)(*args)
    for a, b in zip(got if isinstance(got, tuple) else (got,),
                    want if isinstance(want, tuple) else (want,), strict=True):
        np.testing.assert_array_equal(a, b, err_msg=call)
    return want


def test_the_compiled_closure_is_the_python_form_bit_for_bit() -> None:
    """Along a trajectory (the first-order warm start), over independent samples (every
    step a jump: the fallbacks), from bad and from no warm starts, at the workspace's edge
    and beyond the stroke: forward, Jacobian (kept and afresh), pad forces, slider travel,
    inverse and the drawing's points, bit for bit, and the same errors."""
    compiled, oracle = SurrogateFinger(), OracleFinger()
    q0 = oracle.inverse(np.radians([25.0, 35.0]))
    np.testing.assert_array_equal(compiled.inverse(np.radians([25.0, 35.0])), q0)
    x = None
    for q in _trajectory(q0, 400):
        x = assert_same(compiled, oracle, "forward", q, x)
        assert_same(compiled, oracle, "jacobian", q, x)
        assert_same(compiled, oracle, "pad_forces", np.array([0.1, -0.05]), q, x)
    for k, q in enumerate(SAMPLES[:120]):
        guess = None if k % 3 == 0 else oracle.forward(q) + np.radians([1.5 * (k % 5), -2.0])
        assert_same(compiled, oracle, "forward", q, guess)
        assert_same(compiled, oracle, "jacobian", q)
        x = assert_same(compiled, oracle, "forward", q, None)
        assert_same(compiled, oracle, "slider_travel", q, x)
        assert_same(compiled, oracle, "inverse", x)
        assert_same(compiled, oracle, "inverse", x, q + np.array([2e-4, 0.01]))
        assert_same(compiled, oracle, "hinge_points", q)
    for q in ([0.2, 0.0], [0.0165, -0.2], [0.0, 0.6], [-0.01, 0.0]):
        assert_same(compiled, oracle, "forward", np.array(q), None)
    for x_deg in ([-10.0, 20.0], [30.0, 75.0], [49.9, 64.9], [0.0, 0.0]):
        assert_same(compiled, oracle, "inverse", np.radians(x_deg))


def test_compiled_fingers_copy_and_pickle_with_their_warm_start() -> None:
    """A study's worker gets its finger by pickle, the simulator its physics by deepcopy."""
    import copy
    import pickle

    kin = SurrogateFinger()
    x = kin.forward(SAMPLES[5])
    copies = [copy.deepcopy(kin), pickle.loads(pickle.dumps(kin))]
    for other in copies:
        np.testing.assert_array_equal(other.rows.cache, kin.rows.cache)
    after = kin.forward(SAMPLES[6], x)
    for other in copies:
        np.testing.assert_array_equal(other.forward(SAMPLES[6], x), after)


def test_a_hand_of_surrogate_fingers_is_one_call_that_equals_each_finger() -> None:
    """Forward along a trajectory (the hand's own warm starts), the Jacobian and the pad
    forces of a hand of five fingers, in one call over its fingers' rows, equal each finger
    solved on its own, bit for bit; a finger beyond its stroke fails as it does alone; a
    hand with a finger of another model takes one call per finger."""
    fingers = [SurrogateFinger() for _ in range(5)]
    hand, alone = Hand(fingers), [SurrogateFinger() for _ in range(5)]
    assert hand._rows is not None
    q0 = hand.inverse(np.tile(np.radians([25.0, 35.0]), 5))
    x_alone: list[np.ndarray | None] = [None] * 5
    gamma = np.tile([0.1, -0.05], 5)
    for dq in _trajectory(np.zeros(2), 60):  # each finger a stroke of its own
        q = q0 + np.concatenate([dq[0] * (1 + 0.1 * np.arange(5)), np.full(5, dq[1])])
        x = hand.forward(q)
        J, F = hand.jacobian(q, x), hand.pad_forces(gamma, q, x)
        for i, f in enumerate(alone):
            qi = q[hand._q_idx[i]]
            x_alone[i] = f.forward(qi)
            np.testing.assert_array_equal(x[hand._x_idx[i]], x_alone[i])
            np.testing.assert_array_equal(J[hand._blocks[i]], f.jacobian(qi, x_alone[i]))
            np.testing.assert_array_equal(F[2 * i:2 * i + 2],
                                          f.pad_forces(gamma[2 * i:2 * i + 2], qi, x_alone[i]))
        np.testing.assert_array_equal(J[~np.isin(np.arange(100), hand._J_flat).reshape(10, 10)],
                                      0.0)
    far = q0.copy()
    far[3] = 0.2  # finger 3's stroke, beyond its slider-crank
    with pytest.raises(KinematicsError, match=r"l_x=0\.2 m is beyond"):
        hand.forward(far)
    with pytest.raises(KinematicsError, match="finite"):
        hand.forward(np.where(np.arange(10) == 2, np.nan, q0))
    mixed = Hand([SurrogateFinger(), ConstantJacobian(np.eye(2), 1)])
    assert mixed._rows is None and mixed.forward(np.zeros(4)).shape == (4,)


def test_a_fingers_input_range_is_swept_once_per_geometry() -> None:
    """The input range of a geometry is swept once in a process (a study makes the same
    subject's finger for every trial): a second finger gets the first one's numbers, equal
    to a fresh sweep, and its own copy."""
    from dataclasses import replace

    from qprender.kinematics import surrogate_finger as sf

    geometry = replace(sf.FingerGeometry.default(), L1=0.0437)
    first = sf.SurrogateFinger(geometry)
    assert (geometry, first.tol, first.max_iter) in sf._INPUT_RANGES
    second = sf.SurrogateFinger(geometry)
    fresh = second._input_range()
    for a, b in zip(second.q_range, fresh, strict=True):
        assert np.array_equal(a, b)
    second._q_lo[0] = -1.0  # its own copy
    assert first._q_lo[0] != -1.0

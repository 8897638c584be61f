"""The solver layer: names, errors, kept workspaces, and a guard that trusts no solver."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender.problem import RenderProblem
from qprender.solvers import make_backend
from qprender.solvers.base import Backend, SolverResult
from qprender.solvers.generic import TIGHT_SETTINGS
from qprender.solvers.osqp_native import OSQPBackend

from .generators import Case, make_case

J_A = np.array([[60.0], [-10.0]])
J_P = np.array([[1.8], [-10.0]])


def test_available_solvers_lists_closed_form_natives_and_generic_paths() -> None:
    names = qr.available_solvers()
    assert names[0] == "closed-form"
    for native in ("daqp", "osqp", "clarabel"):
        assert native in names
        assert f"qpsolvers:{native}" in names
    assert len(names) == len(set(names))
    for name in names:
        assert isinstance(make_backend(name), Backend)


@pytest.mark.parametrize("name", ["gurobi-9000", "qpsolvers:nope", "", "OSQP"])
def test_unknown_solver_lists_what_is_available(name: str) -> None:
    with pytest.raises(qr.SolverNotFound) as err:
        qr.Renderer(qr.ForceSpace(1.0), solver=name)
    text = str(err.value)
    assert repr(name) in text
    for available in qr.available_solvers():
        assert available in text
    assert "pip install qprender[solvers]" in text
    assert err.value.available == tuple(qr.available_solvers())


def test_generic_path_is_really_generic() -> None:
    from qprender.solvers.generic import GenericBackend

    backend = make_backend("qpsolvers:osqp")
    assert isinstance(backend, GenericBackend) and backend.solver == "osqp"
    assert isinstance(make_backend("osqp"), OSQPBackend)


def test_osqp_keeps_its_workspace_and_warm_starts() -> None:
    """Two nearby states: the second solve reuses the workspace (no new setup) and needs
    fewer iterations than a cold solve of the same state."""
    state1 = qr.RenderState([0.10, 0.20], J_A, J_P)
    state2 = qr.RenderState([0.1001, 0.2001], J_A * 1.0001, J_P)
    x_d = [0.4, 0.5]
    constraints = [qr.ActuatorSaturation(20.0)]
    warm = qr.Renderer(qr.ForceSpace(1.0), constraints, solver="osqp")
    warm.step(state1, x_d)
    workspace = warm._backend._solver  # type: ignore[attr-defined]
    second = warm.step(state2, x_d)
    assert warm._backend._solver is workspace  # type: ignore[attr-defined]
    cold = qr.Renderer(qr.ForceSpace(1.0), constraints, solver="osqp").step(state2, x_d)
    assert second.status is cold.status is qr.Status.OK
    assert second.iterations is not None and cold.iterations is not None
    assert second.iterations < cold.iterations
    np.testing.assert_allclose(second.tau_a, cold.tau_a, rtol=1e-7)


@pytest.mark.parametrize("name", ["daqp", "osqp", "clarabel"])
def test_native_backends_rebuild_when_the_structure_changes(name: str) -> None:
    renderer = qr.Renderer(qr.ForceSpace(1.0), solver=name, verify=True)
    one = make_case(1, 2, 1)
    three = make_case(2, 5, 2)
    for case in (one, three, one):
        assert renderer.step(case.state, case.x_d).status is qr.Status.OK


class LyingBackend(Backend):
    """Reports success with an answer that is feasible but wrong (as proxsuite with warm
    start was seen to do), or with garbage."""

    name = "liar"

    def __init__(self, mode: str) -> None:
        self.mode = mode

    def solve(self, problem: RenderProblem) -> SolverResult:
        z = problem.closed_form().z
        if self.mode == "suboptimal":  # feasible for ForceSpace: stay in null(J_pᵀ)
            z = 0.5 * z
        elif self.mode == "infeasible":
            z = z + 1.0
        elif self.mode == "nan":
            z = np.full_like(z, np.nan)
        elif self.mode == "huge":
            z = np.full_like(z, 3.3e19)
        elif self.mode == "raises":
            raise RuntimeError("solver crashed")
        return SolverResult(z, True, 1, "liar says solved")

    def solve_qp(self, qp: qr.QP) -> SolverResult:  # pragma: no cover - not used here
        raise NotImplementedError


@pytest.mark.parametrize(
    ("mode", "verify", "expected"),
    [
        ("suboptimal", True, qr.Status.FALLBACK),
        ("suboptimal", False, qr.Status.FALLBACK),  # feasible, but its command is checked
        ("infeasible", False, qr.Status.FALLBACK),
        ("nan", False, qr.Status.FALLBACK),
        ("huge", False, qr.Status.FALLBACK),
        ("raises", False, qr.Status.FALLBACK),
    ],
)
def test_guard_never_trusts_a_solver(mode: str, verify: bool, expected: qr.Status) -> None:
    state = qr.RenderState([0.1, 0.2], J_A, J_P)
    limit = [qr.ActuatorSaturation(50.0)]  # inactive here: the liar's half answer is feasible
    renderer = qr.Renderer(qr.ForceSpace(1.0), limit, verify=verify)
    renderer._backend = LyingBackend(mode)  # type: ignore[assignment]
    proxy = renderer.step(state, [0.4, 0.5])
    assert proxy.status is expected, proxy.message
    truth = qr.render(state, [0.4, 0.5], qr.ForceSpace(1.0), limit, solver="closed-form")
    if expected is qr.Status.FALLBACK:
        assert proxy.message
        np.testing.assert_allclose(proxy.tau_a, truth.tau_a, rtol=1e-9)
    assert np.all(np.abs(proxy.tau_a) <= 50.0)


def test_solver_settings_override_ours() -> None:
    """OSQP at its default tolerance is off while saying solved; the guard catches it (here
    already its feasibility check) and the fallback is exact."""
    case = make_case(5, 2, 1)
    renderer = qr.Renderer(qr.ForceSpace(case.k), [qr.ActuatorSaturation(1e3)], solver="osqp",
                           verify=True, eps_abs=1e-3, eps_rel=1e-3, polishing=False)
    assert renderer._backend.settings["eps_abs"] == 1e-3  # type: ignore[attr-defined]
    proxy = renderer.step(case.state, case.x_d)
    assert proxy.status is qr.Status.FALLBACK and "osqp solved" in proxy.message
    exact = qr.render(case.state, case.x_d, qr.ForceSpace(case.k), solver="closed-form")
    np.testing.assert_allclose(proxy.tau_a, exact.tau_a, rtol=1e-9)


#: A badly scaled QP found by fuzzing: proxqp took 20 s on it without an iteration limit.
HANG_P = [[6.19446590499703e+20, 2.455517021336875e+21],
          [2.455517021336875e+21, 2.833279214314577e+22]]
HANG_Q = [-43941848.495229736, 97187411.93773535]
HANG_G = [[-1880110227.972521, -4229849899.8983803],
          [0.04861061569816705, 0.021328074047249568],
          [31.1437256680701, -30.044390830626483],
          [2.5893174442760174e-10, -1.6641271744314747e-10]]
HANG_H = [19311.342391243183, 181786.16554049277, -92578.3077069566, 120941.6806457922]


def test_the_fuzzed_qp_that_hung_proxqp_ends_within_its_bound() -> None:
    pytest.importorskip("proxsuite", reason="proxqp is in the optional extra [solvers]")
    from qprender.solvers.generic import BOUNDS

    qp = qr.QP(np.array(HANG_P), np.array(HANG_Q), np.zeros((0, 2)), np.zeros(0),
               np.array(HANG_G), np.full(4, -np.inf), np.array(HANG_H))
    result = make_backend("proxqp").solve_qp(qp)
    assert result.iterations is not None
    assert result.iterations <= BOUNDS["proxqp"]["max_iter"]


def test_every_loop_solver_is_bounded_and_quadprog_is_refused() -> None:
    from qprender.solvers import loop_solvers

    loop = loop_solvers()
    assert "quadprog" not in loop and "closed-form" in loop and "daqp" in loop
    for name in loop:
        if name == "closed-form":
            continue
        settings = make_backend(name).settings  # type: ignore[attr-defined]
        assert any(k in settings for k in ("max_iter", "iter_limit")), name


def test_a_backend_raising_our_own_error_is_a_fallback_not_an_exception() -> None:
    class Broken(Backend):
        name = "broken"

        def solve_qp(self, qp: qr.QP) -> SolverResult:
            raise qr.errors.QPRenderError("workspace corrupted")

    state = qr.RenderState([0.1, 0.2], J_A, J_P)
    renderer = qr.Renderer(qr.ForceSpace(1.0), [qr.ActuatorSaturation(50.0)])
    renderer._backend = Broken()
    proxy = renderer.step(state, [0.4, 0.5])
    assert proxy.status is qr.Status.FALLBACK and "workspace corrupted" in proxy.message


def test_native_osqp_solves_the_case_adaptive_rho_stalled_on() -> None:
    """With its dense sparsity patterns, OSQP's adaptive rho stalled on this 14-joint
    ForceSpace case (20,000 iterations, fallback); with adaptive rho off it is solved, as
    the true sparsity pattern solves it, in 75 iterations (docs/solvers.md)."""
    from .generators import strategy_for

    case = make_case(24116, 14, 1)
    strategy = strategy_for("force_space", case)
    proxy = qr.render(case.state, case.x_d, strategy, solver="osqp", verify=True)
    assert proxy.status is qr.Status.OK, proxy.message
    exact = qr.render(case.state, case.x_d, strategy, solver="closed-form")
    scale = float(np.max(np.abs(exact.gamma_d)))
    assert float(np.max(np.abs(proxy.gamma_r - exact.gamma_r))) <= 1e-6 * scale
    assert proxy.iterations is not None and proxy.iterations < 1000


def _strategies(case: Case) -> dict[str, qr.Strategy]:
    k, kst = case.k, case.K_st
    return {"force_space": qr.ForceSpace(k), "operational_space": qr.OperationalSpace(k, kst),
            "actuator_space": qr.ActuatorSpace(k), "naive": qr.Naive(k)}


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 6), data=st.data())
@pytest.mark.parametrize("strategy", ["force_space", "operational_space", "actuator_space",
                                      "naive"])
@pytest.mark.parametrize("saturated", [False, True])
def test_a_problem_handed_to_qpsolvers_solves_to_the_renderers_answer(
        strategy: str, saturated: bool, seed: int, n: int, data: st.DataObject) -> None:
    """RenderProblem.to_qpsolvers (mink's build_ik habit): qpsolvers.solve_problem gives
    the renderer's own answer (DAQP's, through the guard) to 1e-6 of its size, on every
    strategy with and without a binding saturation; the problem's arrays are copies.
    Failed first: there was no way to hand the problem over."""
    import qpsolvers

    m = data.draw(st.integers(1, n - 1))
    case = make_case(seed, n, m)
    constraints = [qr.ActuatorSaturation(data.draw(st.floats(0.05, 2.0)))] if saturated else []
    renderer = qr.Renderer(_strategies(case)[strategy], constraints, solver="daqp")
    problem = renderer.build(case.state, case.x_d)
    proxy = renderer.step(case.state, case.x_d)
    assume(proxy.status is qr.Status.OK)
    generic = problem.to_qpsolvers()
    assert isinstance(generic, qpsolvers.Problem)
    assert not np.shares_memory(generic.P, problem.qp.P)
    # the active-set solvers qpsolvers has here, which end on the exact optimum; an
    # interior-point one may stop short of "found" on an ill-conditioned P (clarabel on
    # an ActuatorSpace JᵀJ): its own verdict, which a renderer's guard handles
    exact = sorted({"daqp", "quadprog"} & set(qpsolvers.available_solvers))
    assert exact
    solver = data.draw(st.sampled_from(exact))
    solution = qpsolvers.solve_problem(generic, solver=solver,
                                       **TIGHT_SETTINGS.get(solver, {}))
    assert solution.found, solver
    tau = problem.actuator_map(solution.x)
    size = max(1.0, float(np.abs(proxy.tau_a).max()))
    np.testing.assert_allclose(tau, proxy.tau_a, atol=1e-6 * size, err_msg=solver)


def test_every_qpsolvers_solver_is_listed_by_both_its_names() -> None:
    """Failed first: `qpsolvers:quadprog` (and piqp, proxqp) worked but was not listed."""
    import qpsolvers

    from qprender.solvers.registry import distinct_solvers

    names = qr.available_solvers()
    for solver in qpsolvers.available_solvers:
        assert solver in names and f"qpsolvers:{solver}" in names
        assert isinstance(make_backend(f"qpsolvers:{solver}"), Backend)
    assert "qpsolvers:quadprog" not in distinct_solvers()  # the same backend as quadprog
    assert "qpsolvers:daqp" in distinct_solvers()  # the generic path of a native one

"""qprender.plan: the buffers a Renderer writes each step's QP into hold exactly what the
pure ``Renderer.build`` returns, for every strategy, with and without constraints; a
plan is kept while the problem's shape is, and ``build`` never hands out its buffers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender.constraints.base import RowContext
from qprender.problem import QP, InequalityRows, normalized_rows
from qprender.strategies.base import target_vector

from .generators import STRATEGIES, make_case, strategy_for

FIELDS = ("P", "q", "A", "b", "G", "lower", "upper")


def _constraints(name: str, case_n: int, rows: str) -> list[qr.Constraint]:
    """None; rows that depend on the state only; or also rows that depend on what the
    renderer remembers (the last command, the tank level), which a step advances."""
    if rows == "none":
        return []
    chosen: list[qr.Constraint] = [qr.ActuatorSaturation(0.05)]
    if name == "operational_space":
        chosen.append(qr.ProxyJointLimits([-2.0] * case_n, [2.0] * case_n))
    if rows == "stateful":
        chosen += [qr.ActuatorRateLimit(0.01), qr.EnergyTank(capacity=1e-3, margin=1e-5)]
    return chosen


def _oracle(renderer: qr.Renderer, state: qr.RenderState, x_d: np.ndarray) -> QP:
    """The QP in its clear form, as Renderer.build assembled it before plans: the
    strategy's terms, the constraints' rows stacked, the underactuation rows scaled."""
    terms = renderer.strategy.terms(state, target_vector(x_d, state.n))
    prev = renderer.tau_prev if renderer.tau_prev is not None else np.zeros(state.m)
    ctx = RowContext(state, terms.actuator_map, terms.pose_map, prev)
    rows = InequalityRows.stack([c.rows(ctx) for c in renderer.constraints],
                                terms.objective.q.shape[0])
    eq, _ = normalized_rows(terms.equality)
    return QP(terms.objective.P, terms.objective.q, eq.A, eq.b, rows.G, rows.lower,
              rows.upper)


def _assert_same_qp(kept: QP, built: QP) -> None:
    for field in FIELDS:
        a, b = getattr(kept, field), getattr(built, field)
        assert a.shape == b.shape, field
        np.testing.assert_array_equal(a, b, err_msg=field)
        assert not np.shares_memory(a, b), field


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 6), name=st.sampled_from(STRATEGIES),
       rows=st.sampled_from(["none", "stateless", "stateful"]),
       solver=st.sampled_from(["daqp", "osqp"]))
def test_the_plan_holds_what_build_returns(seed: int, n: int, name: str, rows: str,
                                           solver: str) -> None:
    m = 1 + seed % (n - 1)
    renderer: qr.Renderer | None = None
    for step in range(3):  # the kept plan after a first step, then again after a second
        case = make_case(seed + step, n, m)
        if renderer is None:
            renderer = qr.Renderer(strategy_for(name, case), _constraints(name, n, rows),
                                   solver=solver)
        before = renderer.build(case.state, case.x_d)
        renderer.step(case.state, case.x_d)
        plan = renderer.plan
        assert plan is not None
        assert plan.key == (n, m, before.qp.d, before.qp.A.shape[0], before.qp.G.shape[0])
        if rows != "stateful":  # what the step solved is what build showed before it
            _assert_same_qp(plan.qp, before.qp)
        oracle = _oracle(renderer, case.state, case.x_d)
        # the kept buffers loaded again now hold what build returns now
        built = renderer.build(case.state, case.x_d)
        reloaded, kept = renderer._assemble(case.state, case.x_d, plan)
        assert kept is plan and reloaded.qp is plan.qp
        _assert_same_qp(plan.qp, built.qp)
        _assert_same_qp(built.qp, oracle)
        np.testing.assert_array_equal(plan.actuator_limit, built.actuator_limit)
        assert reloaded.rank_deficient == built.rank_deficient


def test_a_plan_is_kept_while_the_shape_is_and_replaced_when_it_changes() -> None:
    small, large = make_case(1, 3, 1), make_case(2, 5, 2)
    renderer = qr.Renderer(qr.ForceSpace(small.k), [qr.ActuatorSaturation(0.05)])
    assert renderer.plan is None
    renderer.step(small.state, small.x_d)
    first = renderer.plan
    renderer.step(small.state, small.x_d + 0.1)
    assert renderer.plan is first  # the same buffers, new values
    renderer.step(large.state, large.x_d)
    assert renderer.plan is not first and renderer.plan is not None
    assert renderer.plan.key == (5, 2, 5, 3, 2)
    assert renderer.plan.qp.P.flags.c_contiguous and renderer.plan.qp.P.flags.writeable


def test_a_step_after_a_non_finite_target_still_fills_the_plan_afresh() -> None:
    case = make_case(3, 4, 2)
    renderer = qr.Renderer(qr.ForceSpace(case.k), solver="daqp")
    good = renderer.step(case.state, case.x_d)
    bad = renderer.step(case.state, np.full(4, np.nan))
    assert bad.status is qr.Status.INVALID_INPUT
    again = renderer.step(case.state, case.x_d)
    np.testing.assert_array_equal(again.tau_a, good.tau_a)


@pytest.mark.parametrize("field", ["P", "q", "A", "G"])
def test_non_finite_data_in_the_plan_is_an_invalid_input(field: str) -> None:
    """A NaN written into the kept buffers is caught by the packed finiteness check."""
    case = make_case(4, 3, 1)
    renderer = qr.Renderer(qr.ForceSpace(case.k), [qr.ActuatorSaturation(0.05)])
    renderer.step(case.state, case.x_d)
    assert renderer.plan is not None
    qp = renderer.plan.qp
    getattr(qp, field).reshape(-1)[0] = np.nan
    with np.errstate(all="ignore"):
        assert not qp.is_finite()

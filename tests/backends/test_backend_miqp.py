"""MIQP: native on SCIP/Gurobi, and the milp+qp strategy (MILP counterpart, then fixed-assignment QP)."""

import numpy as np
import pytest
from backend_pairs import pair_params

from m3pdsl.backends import MILP_QP_MESSAGE, SolverError, Status, get_backend, solve
from m3pdsl.backends.reference import miqp_counterpart_exact, miqp_counterpart_off
from m3pdsl.model import ProblemClass

REFS = [miqp_counterpart_exact, miqp_counterpart_off]


def milp_qp_pairs() -> list:
    return [
        p
        for p in pair_params(ProblemClass.MILP)
        if get_backend(p.values[0][0]).capabilities(p.values[0][1]).miqp_via_milp_qp
    ]


@pytest.mark.parametrize("build", REFS, ids=["exact", "off"])
@pytest.mark.parametrize("pair", pair_params(ProblemClass.MIQP, native_only=True))
def test_native_miqp_finds_the_optimum(pair, build):
    ref = build()
    res = solve(ref.model, *pair, miqp="native")
    assert res.strategy == "native"
    assert res.status is Status.OPTIMAL, res.message
    assert res.objective == pytest.approx(ref.objective, abs=1e-5)
    np.testing.assert_array_equal(res.value(ref.blocks["b"]), ref.expected_values["b"])
    np.testing.assert_array_equal(res.value(ref.blocks["k"]), ref.expected_values["k"])


@pytest.mark.parametrize("pair", milp_qp_pairs())
def test_milp_qp_matches_when_the_counterpart_assignment_is_optimal(pair):
    ref = miqp_counterpart_exact()
    res = solve(ref.model, *pair, miqp="milp+qp")
    assert res.strategy == "milp+qp"
    assert res.message.startswith(MILP_QP_MESSAGE)
    assert res.objective == pytest.approx(ref.objective, abs=1e-6)
    for name, expected in ref.expected_values.items():
        np.testing.assert_allclose(res.value(ref.blocks[name]), expected, atol=1e-6)
    assert res.status is Status.FEASIBLE, "the relaxation bound does not prove this optimum"
    assert res.bound is not None and res.bound < res.objective and res.gap > 0


@pytest.mark.parametrize("qp_stage", ["auto", "same"])
@pytest.mark.parametrize("pair", milp_qp_pairs())
def test_milp_qp_reports_its_assignments_exact_qp_optimum(pair, qp_stage):
    """The L1 counterpart picks b0 = 0 here; the result is that assignment's QP optimum (4.41),
    worse than the MIQP optimum (2.91), and said to be only FEASIBLE."""
    ref = miqp_counterpart_off()
    qp_solver = "auto" if qp_stage == "auto" else pair[1]
    res = solve(ref.model, *pair, miqp="milp+qp", qp_solver=qp_solver)
    stage = "direct/clarabel" if qp_stage == "auto" else f"{pair[0]}/{pair[1]}"
    assert f"QP stages by {stage}" in res.message
    assert res.status is Status.FEASIBLE
    assert res.objective == pytest.approx(ref.milp_qp_objective, abs=1e-6)
    assert res.objective > ref.objective
    np.testing.assert_array_equal(res.value(ref.blocks["b"]), [0.0, 0.0])
    np.testing.assert_allclose(res.value(ref.blocks["x"]), [1.0, -0.5], atol=1e-6)
    assert res.bound <= ref.objective + 1e-6
    assert res.gap == pytest.approx(abs(res.objective - res.bound) / res.objective)


@pytest.mark.parametrize("backend", ["cvxpy", "pyomo"])
def test_auto_strategy_picks_native_where_possible(backend):
    ref = miqp_counterpart_off()
    assert solve(ref.model, backend, "highs").strategy == "milp+qp"
    assert solve(ref.model, backend, "scip").strategy == "native"


@pytest.mark.parametrize("backend", ["cvxpy", "pyomo"])
def test_native_miqp_on_highs_is_refused_with_alternatives(backend):
    with pytest.raises(
        SolverError, match=r"does not solve MIQP natively; use miqp='milp\+qp'.*scip"
    ):
        solve(miqp_counterpart_off().model, backend, "highs", miqp="native")


def test_miqp_on_a_solver_without_qp_is_refused():
    with pytest.raises(SolverError, match="neither solve MIQP natively nor serve the milp\\+qp"):
        solve(miqp_counterpart_off().model, "cvxpy", "scipy")


def test_qp_stage_solver_can_be_chosen_and_is_checked():
    ref = miqp_counterpart_off()
    res = solve(ref.model, "cvxpy", "highs", qp_solver="pyomo/highs")
    assert "QP stages by pyomo/highs" in res.message
    assert res.objective == pytest.approx(ref.milp_qp_objective, abs=1e-6)
    with pytest.raises(SolverError, match="qp_solver 'scipy' cannot solve QP"):
        solve(ref.model, "cvxpy", "highs", qp_solver="scipy")
    with pytest.raises(SolverError, match="unknown solver 'nope'"):
        solve(ref.model, "cvxpy", "highs", qp_solver="cvxpy/nope")
    with pytest.raises(SolverError, match="unknown backend 'jump'"):
        solve(ref.model, "cvxpy", "highs", qp_solver="jump/highs")

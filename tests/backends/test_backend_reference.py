"""Every reference problem on every (backend, solver) pair that takes its problem class."""

import numpy as np
import pytest
from backend_pairs import pair_params

from m3pdsl.backends import MILP_QP_MESSAGE, Status, solve
from m3pdsl.backends.reference import REFERENCES

LOW_ACCURACY = {"osqp", "scs"}


def cases() -> list:
    out = []
    for name, build in REFERENCES.items():
        for p in pair_params(build().problem_class):
            out.append(pytest.param(name, p.values[0], id=f"{name}-{p.id}", marks=p.marks))
    return out


@pytest.mark.parametrize(("name", "pair"), cases())
def test_reference_problem(name, pair):
    backend, solver = pair
    ref = REFERENCES[name]()
    res = solve(ref.model, backend, solver)
    tol = 1e-3 if solver in LOW_ACCURACY else 1e-5
    assert res.backend == backend and res.solver == solver
    if res.strategy == "milp+qp":
        assert res.message.startswith(MILP_QP_MESSAGE)
        assert res.status in (Status.FEASIBLE, Status.OPTIMAL), res.message
        assert res.objective == pytest.approx(ref.milp_qp_objective, abs=1e-6)
        return
    assert res.status is ref.status, res.message
    if not ref.status.has_solution:
        assert res.x is None and res.objective is None
        with pytest.raises(ValueError, match=ref.status.name):
            res.value(ref.model.var_blocks[0])
        return
    assert res.objective == pytest.approx(ref.objective, rel=tol, abs=tol)
    assert ref.model.violation(res.x).worst <= 10 * tol
    for block_name, expected in ref.expected_values.items():
        np.testing.assert_allclose(res.value(ref.blocks[block_name]), expected, atol=1e3 * tol)
    if ref.model.has_integers:
        assert res.bound is not None and res.gap is not None and res.gap <= 1e-4, res.message
    else:
        assert res.bound == res.objective and res.gap == 0.0
    assert res.solve_time_s >= 0 and res.wall_time_s >= res.solve_time_s * 0.5


def test_solution_reads_back_by_block_and_quantity_name():
    ref = REFERENCES["knapsack"]()
    res = solve(ref.model, "cvxpy", "highs")
    take = res.value("items.take")
    assert take.shape == (12,) and set(np.unique(take)) <= {0.0, 1.0}
    np.testing.assert_array_equal(take, res.value(ref.blocks["take"]))
    np.testing.assert_array_equal(take, res.value("take"))
    assert float(take @ np.array([23, 31, 29, 44, 53, 38, 63, 85, 89, 82, 41, 17])) == ref.objective
    assert "OPTIMAL" in res.summary()

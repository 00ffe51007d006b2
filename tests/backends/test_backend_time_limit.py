"""Time limits reach the solver and are honoured; a limit with an incumbent is FEASIBLE."""

import time

import numpy as np
import pytest
from backend_pairs import pair_params

from m3pdsl.backends import MILP_QP_MESSAGE, Status, solve
from m3pdsl.backends.reference import random_multiknapsack
from m3pdsl.model import ProblemClass

LIMIT = 0.5
SLACK = 2.5
"""Seconds allowed above the limit for building the model and unwinding the solver."""


@pytest.mark.parametrize("pair", pair_params(ProblemClass.MILP))
def test_time_limit_is_honoured(pair):
    backend, solver = pair
    model = random_multiknapsack()
    start = time.perf_counter()
    res = solve(model, backend, solver, time_limit=LIMIT)
    elapsed = time.perf_counter() - start
    allowed = {Status.TIME_LIMIT, Status.FEASIBLE}
    if solver != "highs":
        allowed.add(Status.OPTIMAL)
    assert res.status in allowed, res.message
    assert elapsed < LIMIT + SLACK
    assert res.solve_time_s < LIMIT + SLACK
    if res.status is Status.FEASIBLE:
        assert "time limit" in res.message
        assert model.violation(res.x).worst <= 1e-6
        assert res.objective == pytest.approx(model.objective_value(res.x))
        if res.gap is not None:
            assert res.bound >= res.objective - 1e-6
    if res.status is Status.TIME_LIMIT:
        assert res.x is None and res.objective is None


@pytest.mark.parametrize("backend", ["cvxpy", "pyomo"])
def test_milp_qp_strategy_keeps_to_the_time_limit(backend):
    model = random_multiknapsack()
    x = model.block("x")
    model.add_sum_squares("spread", [(x, np.ones((1, x.size)))], 30.0, weight=-0.1)
    model.add_objective_constant("shift", 0.0)
    assert model.problem_class() is ProblemClass.MIQP
    start = time.perf_counter()
    res = solve(model, backend, "highs", time_limit=LIMIT)
    elapsed = time.perf_counter() - start
    assert res.strategy == "milp+qp" and res.message.startswith(MILP_QP_MESSAGE)
    assert res.status in (Status.FEASIBLE, Status.TIME_LIMIT), res.message
    assert elapsed < 1.1 * LIMIT + SLACK
    if res.status is Status.FEASIBLE:
        assert "limit" in res.message
        assert model.violation(res.x).worst <= 1e-6

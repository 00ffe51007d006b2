"""The direct backend (the arrays straight to highspy and Clarabel): MIP starts, the counterpart's
point, and the hint-first searches of `backends.solve`. The reference problems run on it with
every other pair (`test_backend_reference.py`)."""

from __future__ import annotations

import numpy as np

from m3pdsl.backends import Status
from m3pdsl.backends.reference import knapsack, miqp_counterpart_off, random_multiknapsack
from m3pdsl.backends.solve import solve


def test_a_mip_start_gives_a_solution_at_once():
    """Stopped long before its search could find much, HiGHS returns at least the start."""
    model = random_multiknapsack(n=120, m=40, seed=3)
    start = np.zeros(model.num_vars)  # taking nothing is feasible
    x = model.block("x")
    start[x.index[:3]] = 1.0  # a few items: still within every capacity
    assert model.violation(start).worst <= 1e-9
    res = solve(model, "direct", "highs", time_limit=0.02, start=start)
    assert res.x is not None
    assert res.objective >= model.objective_value(start) - 1e-9  # maximized: never worse


def test_a_start_that_is_not_a_point_of_the_model_is_ignored():
    ref = knapsack()
    bad = np.ones(ref.model.num_vars)  # everything taken: over the capacity
    res = solve(ref.model, "direct", "highs", start=bad)
    assert res.status is Status.OPTIMAL
    assert abs(res.objective - ref.objective) <= 1e-6


def test_the_counterparts_point_satisfies_the_counterpart():
    model = miqp_counterpart_off().model
    res = solve(model, "direct", "highs", miqp="milp+qp")
    lin = model.linearized()
    point = model.linearized_point(res.x)
    assert point.shape == (lin.num_vars,)
    assert lin.violation(point).worst <= 1e-7
    # the counterpart's objective there is the L1 form of the squares
    l1 = (
        sum(
            t.weight * np.abs(t.matrix(model.num_vars) @ res.x - t.b).sum()
            for t in model.sum_squares_terms()
        )
        + model.linear_objective()[0] @ res.x
        + model.linear_objective()[1]
    )
    assert abs(lin.objective_value(point) - l1) <= 1e-7


def test_hint_first_searches():
    """`search="hint"` completes the hint and says so; `"hint+full"` lets the full search
    replace it only with a better objective; a hint that cannot complete falls through to the
    full search."""
    ref = miqp_counterpart_off()  # optimum 2.91 with b0 = 1; b0 = 0 gives 4.41
    b = ref.blocks["b"]
    worse = (b.index, np.array([0.0, 0.0]))
    res = solve(ref.model, "direct", "highs", hints=[worse], search="hint")
    assert res.status is Status.FEASIBLE
    assert "hint 1 of 1 (from the compiler's routes) completed" in res.message
    hinted = res.objective
    both = solve(ref.model, "direct", "highs", hints=[worse], search="hint+full", miqp="milp+qp")
    assert both.objective <= hinted + 1e-9
    impossible = (b.index, np.array([5.0, 5.0]))  # outside the binaries' bounds: no completion
    try:
        out = solve(ref.model, "direct", "highs", hints=[impossible], search="hint")
    except Exception as exc:  # a hint outside the bounds is refused by the model
        assert "bounds" in str(exc)
    else:
        assert out.x is not None

"""Small reference problems with known outcomes, run against every installed solver.

Used by the test suite (CVXPY's habit: one shared set of problems for every solver) and meant
for a ``m3p solvers --check``.  Each builder returns a fresh :class:`Reference`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from m3pdsl.backends.result import Status
from m3pdsl.model import FlatModel, ProblemClass, VarBlock


@dataclass
class Reference:
    """A model with its expected status and optimum (None where there is none)."""

    name: str
    model: FlatModel
    status: Status
    objective: float | None
    blocks: dict[str, VarBlock] = field(default_factory=dict)
    expected_values: dict[str, np.ndarray] = field(default_factory=dict)
    milp_qp_objective: float | None = None
    """The exact objective the milp+qp strategy must report (its assignment's QP optimum)."""

    @property
    def problem_class(self) -> ProblemClass:
        return self.model.problem_class()


KNAPSACK_VALUES = np.array([23, 31, 29, 44, 53, 38, 63, 85, 89, 82, 41, 17], dtype=float)
KNAPSACK_WEIGHTS = np.array([92, 57, 49, 68, 60, 43, 67, 84, 87, 72, 38, 20], dtype=float)
KNAPSACK_CAPACITY = 300.0


def knapsack_optimum() -> float:
    """Brute force over all 2^12 selections (independent of any solver)."""
    n = KNAPSACK_VALUES.size
    sel = (np.arange(2**n)[:, None] >> np.arange(n)) & 1
    ok = sel @ KNAPSACK_WEIGHTS <= KNAPSACK_CAPACITY
    return float((sel @ KNAPSACK_VALUES)[ok].max())


def knapsack() -> Reference:
    """0-1 knapsack, maximized."""
    m = FlatModel("knapsack", "maximize")
    x = m.add_vars("take", KNAPSACK_VALUES.size, "binary", quantity="items.take")
    m.add_constraint("capacity", [(x, KNAPSACK_WEIGHTS[None, :])], "<=", KNAPSACK_CAPACITY)
    m.add_linear_objective("value", [(x, KNAPSACK_VALUES)])
    m.log_call("knapsack")
    return Reference("knapsack", m, Status.OPTIMAL, knapsack_optimum(), {"take": x})


def small_lp() -> Reference:
    """max 3x + 2y, x + y <= 4, x + 3y <= 6, 0 <= x <= 3, y >= 0: optimum 11 at (3, 1)."""
    m = FlatModel("small_lp", "maximize")
    x = m.add_vars("x", 2, lb=0.0, ub=[3.0, np.inf])
    m.add_constraint("rows", [(x, np.array([[1.0, 1.0], [1.0, 3.0]]))], "<=", [4.0, 6.0])
    m.add_linear_objective("profit", [(x, [3.0, 2.0])])
    return Reference("small_lp", m, Status.OPTIMAL, 11.0, {"x": x}, {"x": np.array([3.0, 1.0])})


def infeasible_milp() -> Reference:
    """2k == 1 with k integer: feasible as an LP, infeasible in integers."""
    m = FlatModel("infeasible_milp")
    k = m.add_vars("k", 1, "integer", lb=0, ub=5)
    y = m.add_vars("y", 1, lb=0, ub=1)
    m.add_constraint("odd", [(k, 2.0)], "==", 1.0)
    m.add_linear_objective("cost", [(k, 1.0), (y, 1.0)])
    return Reference("infeasible_milp", m, Status.INFEASIBLE, None)


def unbounded_lp() -> Reference:
    """max x + y with x - y <= 1, x, y >= 0."""
    m = FlatModel("unbounded_lp", "maximize")
    x = m.add_vars("x", 2, lb=0.0)
    m.add_constraint("diff", [(x, np.array([[1.0, -1.0]]))], "<=", 1.0)
    m.add_linear_objective("sum", [(x, 1.0)])
    return Reference("unbounded_lp", m, Status.UNBOUNDED, None)


def unbounded_milp() -> Reference:
    """The unbounded LP with an integer column (HiGHS answers 'infeasible or unbounded')."""
    m = FlatModel("unbounded_milp", "maximize")
    x = m.add_vars("x", 1, lb=0.0)
    k = m.add_vars("k", 1, "integer", lb=0.0)
    m.add_constraint("diff", [(x, 1.0), (k, -1.0)], "<=", 1.0)
    m.add_linear_objective("sum", [(x, 1.0), (k, 1.0)])
    return Reference("unbounded_milp", m, Status.UNBOUNDED, None)


def projection_qp() -> Reference:
    """min ||x - a||^2 with sum(x) == 1: x = a - (sum(a) - 1)/4, optimum 0.25."""
    a = np.array([0.5, 1.0, -0.2, 0.7])
    m = FlatModel("projection_qp")
    x = m.add_vars("x", 4)
    m.add_constraint("simplex", [(x, np.ones((1, 4)))], "==", 1.0)
    m.add_sum_squares("dist", [(x, 1.0)], a)
    return Reference("projection_qp", m, Status.OPTIMAL, 0.25, {"x": x}, {"x": a - 0.25})


def concave_max_qp() -> Reference:
    """max -(x0-1)^2 - (x1-2)^2 with x0 + x1 <= 2: optimum -0.5 at (0.5, 1.5)."""
    m = FlatModel("concave_max_qp", "maximize")
    x = m.add_vars("x", 2, lb=-10, ub=10)
    m.add_constraint("half", [(x, np.ones((1, 2)))], "<=", 2.0)
    m.add_sum_squares("dist", [(x, 1.0)], [1.0, 2.0], weight=-1.0)
    return Reference(
        "concave_max_qp", m, Status.OPTIMAL, -0.5, {"x": x}, {"x": np.array([0.5, 1.5])}
    )


def _switch_miqp(name: str, b0_cost: float) -> tuple[FlatModel, dict[str, VarBlock]]:
    """(x0-3)^2 + (x1+1)^2 + (k-2.4)^2 + b0_cost*b0 + 3*b1; b0 lifts x0 <= 1, b1 frees x1 >= -0.5."""
    m = FlatModel(name)
    x = m.add_vars("x", 2, lb=-10, ub=10)
    b = m.add_vars("b", 2, "binary")
    k = m.add_vars("k", 1, "integer", lb=0, ub=10)
    m.add_constraint("lift", [(x[[0]], 1.0), (b[[0]], -5.0)], "<=", 1.0)
    m.add_constraint("free", [(x[[1]], -1.0), (b[[1]], -5.0)], "<=", 0.5)
    m.add_constraint("total", [(x, np.ones((1, 2))), (k, 1.0 * np.ones((1, 1)))], "<=", 10.0)
    F = sp.csr_matrix(np.eye(3))
    m.add_sum_squares("track", [(np.concatenate([x.index, k.index]), F)], [3.0, -1.0, 2.4])
    m.add_linear_objective("switch", [(b, [b0_cost, 3.0])])
    return m, {"x": x, "b": b, "k": k}


def miqp_counterpart_exact() -> Reference:
    """A MIQP whose L1 counterpart picks the optimal assignment b=(1,0), k=2: optimum 1.41."""
    m, blocks = _switch_miqp("miqp_counterpart_exact", 1.0)
    return Reference(
        "miqp_counterpart_exact",
        m,
        Status.OPTIMAL,
        1.41,
        blocks,
        {"x": np.array([3.0, -0.5]), "b": np.array([1.0, 0.0]), "k": np.array([2.0])},
        milp_qp_objective=1.41,
    )


def miqp_counterpart_off() -> Reference:
    """A MIQP (optimum 2.91, b0=1) whose L1 counterpart picks b0=0; that assignment's QP is 4.41."""
    m, blocks = _switch_miqp("miqp_counterpart_off", 2.5)
    return Reference(
        "miqp_counterpart_off",
        m,
        Status.OPTIMAL,
        2.91,
        blocks,
        {"b": np.array([1.0, 0.0]), "k": np.array([2.0])},
        milp_qp_objective=4.41,
    )


def random_multiknapsack(n: int = 100, m: int = 30, seed: int = 7) -> FlatModel:
    """A multi-dimensional 0-1 knapsack that keeps a MIP solver busy for seconds (time limits)."""
    rng = np.random.default_rng(seed)
    W = rng.integers(5, 60, size=(m, n)).astype(float)
    values = (W.sum(axis=0) / m + rng.integers(0, 20, size=n)).astype(float)
    model = FlatModel(f"multiknapsack_{n}x{m}", "maximize")
    x = model.add_vars("x", n, "binary")
    model.add_constraint("capacity", [(x, W)], "<=", 0.5 * W.sum(axis=1))
    model.add_linear_objective("value", [(x, values)])
    return model


REFERENCES: dict[str, Callable[[], Reference]] = {
    "knapsack": knapsack,
    "small_lp": small_lp,
    "infeasible_milp": infeasible_milp,
    "unbounded_lp": unbounded_lp,
    "unbounded_milp": unbounded_milp,
    "projection_qp": projection_qp,
    "concave_max_qp": concave_max_qp,
    "miqp_counterpart_exact": miqp_counterpart_exact,
    "miqp_counterpart_off": miqp_counterpart_off,
}

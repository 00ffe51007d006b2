"""Gurobi on a tiny model, and the size-limited pip license reported as such."""

import numpy as np
import pytest

from m3pdsl.backends import Availability, LicenseLimitError, Status, get_backend, solve
from m3pdsl.backends.reference import knapsack, miqp_counterpart_off
from m3pdsl.model import FlatModel

BACKENDS = ["cvxpy", "pyomo"]


def gurobi_or_skip(backend: str, limited: bool = False) -> None:
    rep = get_backend(backend).availability("gurobi")
    if not rep:
        pytest.skip(f"gurobi through {backend}: {rep.availability.name}: {rep.reason}")
    if limited and rep.availability is not Availability.LICENSE_LIMITED:
        pytest.skip(f"Gurobi has a {rep.availability.name} license here; no size limit to test")


@pytest.mark.parametrize("backend", BACKENDS)
def test_gurobi_solves_a_tiny_milp_and_miqp(backend):
    gurobi_or_skip(backend)
    ref = knapsack()
    res = solve(ref.model, backend, "gurobi", time_limit=10, gap=1e-6, threads=1)
    assert res.status is Status.OPTIMAL and res.objective == pytest.approx(ref.objective)
    assert res.gap is not None and res.gap <= 1e-6
    miqp = miqp_counterpart_off()
    res = solve(miqp.model, backend, "gurobi")
    assert res.strategy == "native" and res.objective == pytest.approx(miqp.objective, abs=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_restricted_license_refuses_a_large_model_clearly(backend):
    gurobi_or_skip(backend, limited=True)
    m = FlatModel("too_big")
    x = m.add_vars("x", 2500, lb=0.0)
    m.add_linear_objective("sum", [(x, 1.0)])
    with pytest.raises(
        LicenseLimitError,
        match=r"restricted license allows 2000 variables/constraints.*this model has 2500 variables",
    ):
        solve(m, backend, "gurobi")


def sum_squares_model(n: int) -> FlatModel:
    m = FlatModel(f"squares_{n}")
    x = m.add_vars("x", n, lb=-1, ub=1)
    b = m.add_vars("b", 5, "binary")
    m.add_sum_squares("fit", [(x, 1.0)], np.linspace(-2, 2, n))
    m.add_constraint("budget", [(x, np.ones((1, n))), (b, np.ones((1, 5)))], "<=", 3.0)
    return m


def test_license_limit_is_found_in_the_model_cvxpy_builds():
    """CVXPY adds one variable per squared residual, so a 155-column MIQP (under the 200-variable
    quadratic limit) reaches Gurobi with 305 columns; Pyomo passes the Hessian and fits."""
    gurobi_or_skip("cvxpy", limited=True)
    m = sum_squares_model(150)
    with pytest.raises(LicenseLimitError, match="as CVXPY built it"):
        solve(m, "cvxpy", "gurobi")
    res = solve(m, "pyomo", "gurobi")
    assert res.status is Status.OPTIMAL
    ref = solve(m, "pyomo", "scip")
    assert res.objective == pytest.approx(ref.objective, rel=1e-5)

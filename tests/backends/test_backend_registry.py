"""Backends by name, capabilities as data, availability with reasons, refusals that name alternatives."""

import pytest

from m3pdsl.backends import (
    Availability,
    AvailabilityReport,
    SolverError,
    Status,
    get_backend,
    installed_pairs,
    solve,
    solver_table,
)
from m3pdsl.backends.capabilities import import_report
from m3pdsl.backends.reference import knapsack, projection_qp, small_lp
from m3pdsl.model import FlatModel, ProblemClass


def test_unknown_backend_names_the_known_ones():
    with pytest.raises(SolverError, match="unknown backend 'jump'; known backends: cvxpy, pyomo"):
        get_backend("jump")


def test_unknown_solver_names_known_and_installed():
    with pytest.raises(
        SolverError, match=r"unknown solver 'cplexx'.*known: .*highs.*installed: .*highs"
    ):
        solve(knapsack().model, "pyomo", "cplexx")


def test_availability_is_a_truthy_enum_with_reasons():
    assert Availability.FULL and Availability.LICENSE_LIMITED
    assert not Availability.NOT_FOUND and not Availability.BAD_LICENSE
    missing = import_report("m3pdsl_no_such_solver_module")
    assert not missing and missing.availability is Availability.NOT_FOUND
    assert "No module named 'm3pdsl_no_such_solver_module'" in missing.reason
    assert bool(AvailabilityReport(Availability.FULL)) is True


def test_solver_table_lists_every_pair_with_capabilities_and_reasons():
    rows = solver_table()
    pairs = {(r.backend, r.solver) for r in rows}
    assert {("cvxpy", "highs"), ("cvxpy", "scip"), ("cvxpy", "gurobi")} <= pairs
    assert {("pyomo", "highs"), ("pyomo", "scip"), ("pyomo", "gurobi")} <= pairs
    for r in rows:
        assert isinstance(r.availability, Availability)
        if not r.installed:
            assert r.reason, f"{r.backend}/{r.solver} is missing without a reason"
        d = r.as_dict()
        assert d["availability"] == r.availability.name and "time_limit" in d
    highs = next(r for r in rows if (r.backend, r.solver) == ("cvxpy", "highs"))
    assert highs.milp and highs.qp and not highs.miqp and highs.miqp_strategy == "milp+qp"
    assert ("cvxpy", "highs") in installed_pairs(ProblemClass.MIQP)
    assert ("cvxpy", "clarabel") not in installed_pairs(ProblemClass.MILP)


def test_pyomo_reaches_scip_without_an_executable():
    caps = get_backend("pyomo").capabilities("scip")
    assert caps.layer_name == "scip_direct" and caps.miqp
    assert get_backend("pyomo").availability("scip")


def test_milp_on_a_continuous_solver_is_refused_with_alternatives():
    with pytest.raises(SolverError, match=r"'clarabel' \(cvxpy\) cannot solve MILP.*highs"):
        solve(knapsack().model, "cvxpy", "clarabel")


def test_continuous_problems_go_to_continuous_solvers():
    res = solve(small_lp().model, "cvxpy", "clarabel")
    assert res.status is Status.OPTIMAL and res.objective == pytest.approx(11.0, abs=1e-6)
    with pytest.raises(SolverError, match=r"'scipy' \(cvxpy\) cannot solve QP"):
        solve(projection_qp().model, "cvxpy", "scipy")


def test_options_are_checked():
    m = knapsack().model
    with pytest.raises(ValueError, match="time_limit must be positive"):
        solve(m, time_limit=0)
    with pytest.raises(ValueError, match="gap must be"):
        solve(m, gap=-1)
    with pytest.raises(ValueError, match="unknown MIQP strategy"):
        solve(m, miqp="fast")
    with pytest.raises(SolverError, match=r"'scip' \(cvxpy\) has no thread setting.*highs"):
        solve(m, "cvxpy", "scip", threads=4)
    assert solve(m, "cvxpy", "highs", threads=1, gap=0.0).status is Status.OPTIMAL
    with pytest.raises(SolverError, match="no variables"):
        solve(FlatModel("empty"))


def test_an_empty_row_that_excludes_zero_is_infeasible_before_any_solver():
    m = FlatModel("trivial")
    m.add_vars("x", 2)
    m.add_rows("impossible", [[0.0, 0.0]], ">=", 1.0)
    res = solve(m)
    assert res.status is Status.INFEASIBLE and "'impossible'[0]" in res.message


@pytest.mark.skipif(bool(import_report("gurobipy")), reason="gurobipy is installed here")
def test_missing_gurobi_is_refused_with_the_import_error():
    with pytest.raises(
        SolverError, match=r"'gurobi' is not installed .*No module named 'gurobipy'.*installed: "
    ):
        solve(knapsack().model, "cvxpy", "gurobi")


def test_a_solver_without_a_license_is_refused_with_the_reason():
    rows = [r for r in solver_table() if r.availability is Availability.BAD_LICENSE]
    if not rows:
        pytest.skip("no installed solver lacks its license here")
    r = rows[0]
    with pytest.raises(SolverError, match=f"'{r.solver}' cannot be used .*licen"):
        solve(small_lp().model, r.backend, r.solver)

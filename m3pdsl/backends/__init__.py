"""Solving a flat model: CVXPY and Pyomo backends, one status vocabulary, one entry point."""

from m3pdsl.backends.base import Backend, Outcome, RawSolve, SolveOptions
from m3pdsl.backends.capabilities import (
    GUROBI_RESTRICTED,
    Availability,
    AvailabilityReport,
    RestrictedLicenseLimits,
    SolverCapabilities,
)
from m3pdsl.backends.cvxpy_backend import CvxpyBackend
from m3pdsl.backends.pyomo_backend import PyomoBackend
from m3pdsl.backends.registry import (
    BACKENDS,
    SolverRow,
    backend_names,
    get_backend,
    installed_pairs,
    solver_table,
)
from m3pdsl.backends.result import LicenseLimitError, SolverError, SolveResult, Status
from m3pdsl.backends.solve import MILP_QP_MESSAGE, MIQP_STRATEGIES, rows_infeasible, solve

__all__ = [
    "BACKENDS",
    "GUROBI_RESTRICTED",
    "MILP_QP_MESSAGE",
    "MIQP_STRATEGIES",
    "Availability",
    "AvailabilityReport",
    "Backend",
    "CvxpyBackend",
    "LicenseLimitError",
    "Outcome",
    "PyomoBackend",
    "RawSolve",
    "RestrictedLicenseLimits",
    "SolveOptions",
    "SolveResult",
    "SolverCapabilities",
    "SolverError",
    "SolverRow",
    "Status",
    "backend_names",
    "get_backend",
    "installed_pairs",
    "rows_infeasible",
    "solve",
    "solver_table",
]

"""Pyomo backend: the flat model becomes one ``ConcreteModel`` solved by ``pyomo.contrib.solver``.

Variables are one indexed ``Var``; each constraint block is one indexed ``Constraint`` whose
rows are ``LinearExpression`` objects cut straight from the CSR slices; the objective is the
expanded quadratic form ``0.5 x'Px + q'x + r`` (no auxiliary variables, so Gurobi's size-limited
license sees the model at its true size).  SCIP is reached through PySCIPOpt (``scip_direct``),
so no ``scip`` executable is needed.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import scipy.sparse as sp

from m3pdsl.backends.base import (
    SCIP_SAFE_PARAMS,
    Backend,
    Outcome,
    RawSolve,
    SolveOptions,
    prepare_highs_threads,
    raised,
)
from m3pdsl.backends.capabilities import (
    GUROBI_RESTRICTED,
    Availability,
    AvailabilityReport,
    SolverCapabilities,
    is_gurobi_size_error,
)
from m3pdsl.backends.result import LicenseLimitError, SolverError
from m3pdsl.model import FlatModel, Sense, VarKind
from m3pdsl.model.flat import ModelError

_KNOWN = (
    SolverCapabilities(
        "pyomo",
        "highs",
        "highs",
        "highspy",
        milp=True,
        qp=True,
        time_limit=True,
        gap=True,
        threads=True,
        note="pyomo.contrib.solver Highs (highspy); a MIQP goes through milp+qp",
    ),
    SolverCapabilities(
        "pyomo",
        "scip",
        "scip_direct",
        "pyscipopt",
        milp=True,
        qp=True,
        miqp=True,
        time_limit=True,
        gap=True,
        note="pyomo.contrib.solver scip_direct (PySCIPOpt); the executable-based 'scip' "
        "plugin is not used",
    ),
    SolverCapabilities(
        "pyomo",
        "gurobi",
        "gurobi_persistent",
        "gurobipy",
        milp=True,
        qp=True,
        miqp=True,
        time_limit=True,
        gap=True,
        threads=True,
        note="pyomo.contrib.solver gurobi_persistent (gurobipy)",
    ),
)

_PYOMO_AVAILABILITY = {
    "FullLicense": Availability.FULL,
    "LimitedLicense": Availability.LICENSE_LIMITED,
    "NotFound": Availability.NOT_FOUND,
    "BadVersion": Availability.BAD_VERSION,
    "BadLicense": Availability.BAD_LICENSE,
    "NeedsCompiledExtension": Availability.NOT_FOUND,
}


def _termination_map() -> dict[Any, Outcome]:
    from pyomo.contrib.solver.common.results import TerminationCondition as TC

    return {
        TC.convergenceCriteriaSatisfied: Outcome.OPTIMAL,
        TC.maxTimeLimit: Outcome.TIME_LIMIT,
        TC.iterationLimit: Outcome.OTHER_LIMIT,
        TC.objectiveLimit: Outcome.OTHER_LIMIT,
        TC.minStepLength: Outcome.OTHER_LIMIT,
        TC.interrupted: Outcome.OTHER_LIMIT,
        TC.unbounded: Outcome.UNBOUNDED,
        TC.provenInfeasible: Outcome.INFEASIBLE,
        TC.locallyInfeasible: Outcome.INFEASIBLE,
        TC.infeasibleOrUnbounded: Outcome.INFEASIBLE_OR_UNBOUNDED,
        TC.error: Outcome.ERROR,
        TC.licensingProblems: Outcome.ERROR,
        TC.emptyModel: Outcome.OPTIMAL,
        TC.unknown: Outcome.ERROR,
    }


@contextlib.contextmanager
def _quiet_pyomo() -> Iterator[None]:
    """Pyomo logs warnings (license bookkeeping, non-optimal loads) that results already carry."""
    log = logging.getLogger("pyomo")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def _none_if_inf(a: np.ndarray) -> list[float | None]:
    return [None if not np.isfinite(v) else float(v) for v in a]


class PyomoBackend(Backend):
    """Solves a flat model through Pyomo's ``pyomo.contrib.solver`` interfaces."""

    name = "pyomo"
    layer_module = "pyomo.environ"

    def known_solvers(self) -> tuple[SolverCapabilities, ...]:
        return _KNOWN

    def _layer_report(self, caps: SolverCapabilities) -> AvailabilityReport:
        from pyomo.contrib.solver.common.factory import SolverFactory

        with _quiet_pyomo():
            try:
                avail = SolverFactory(caps.layer_name).available()
            except Exception as exc:
                return AvailabilityReport(
                    Availability.NOT_FOUND, f"pyomo cannot create {caps.layer_name!r}: {exc}"
                )
        ours = _PYOMO_AVAILABILITY.get(avail.name, Availability.NOT_FOUND)
        reason = (
            ""
            if ours is Availability.FULL
            else f"pyomo reports {avail.name} for {caps.layer_name!r}"
        )
        return AvailabilityReport(ours, reason)

    @staticmethod
    def build(model: FlatModel) -> tuple[Any, list[Any]]:
        """The ``(ConcreteModel, [x_0, ..., x_{n-1}])`` for ``model``."""
        import pyomo.environ as pyo
        from pyomo.core.expr.numeric_expr import LinearExpression

        arrays = model.to_arrays()
        n = arrays.num_cols
        domains = np.full(n, 0, dtype=np.int8)
        for b in model.var_blocks:
            if b.kind is VarKind.INTEGER:
                domains[b.columns] = 1
            elif b.kind is VarKind.BINARY:
                domains[b.columns] = 2
        dom_of = (pyo.Reals, pyo.Integers, pyo.Binary)
        lbs, ubs = _none_if_inf(arrays.col_lb), _none_if_inf(arrays.col_ub)
        dl = domains.tolist()

        m = pyo.ConcreteModel(name=model.name)
        m.x = pyo.Var(
            range(n),
            domain=lambda _m, i: dom_of[dl[i]],
            bounds=lambda _m, i: (lbs[i], ubs[i]),
        )
        xs = [m.x[i] for i in range(n)]

        for k, blk in enumerate(model.constraint_blocks):
            if blk.num_rows == 0:
                continue
            A = blk.matrix(n)
            data, ind, ptr = A.data.tolist(), A.indices.tolist(), A.indptr.tolist()
            lo, hi = _none_if_inf(blk.lb), _none_if_inf(blk.ub)
            eq = blk.sense == "=="

            def rule(_m: Any, i: int, data=data, ind=ind, ptr=ptr, lo=lo, hi=hi, eq=eq) -> Any:
                s, e = ptr[i], ptr[i + 1]
                if s == e or (lo[i] is None and hi[i] is None):
                    return pyo.Constraint.Skip
                body = LinearExpression(
                    linear_coefs=data[s:e], linear_vars=[xs[j] for j in ind[s:e]]
                )
                return body == lo[i] if eq else (lo[i], body, hi[i])

            m.add_component(
                f"rows_{k}", pyo.Constraint(range(blk.num_rows), rule=rule, doc=blk.name)
            )

        P, q, r = arrays.quadratic_form()
        nz = np.flatnonzero(q)
        expr: Any = LinearExpression(
            constant=float(r), linear_coefs=q[nz].tolist(), linear_vars=[xs[j] for j in nz]
        )
        if P.nnz:
            U = sp.triu(P, format="coo")
            coefs = np.where(U.row == U.col, 0.5 * U.data, U.data).tolist()
            expr = expr + pyo.quicksum(
                c * xs[i] * xs[j]
                for c, i, j in zip(coefs, U.row.tolist(), U.col.tolist(), strict=True)
            )
        m.objective = pyo.Objective(
            expr=expr, sense=pyo.minimize if model.sense is Sense.MINIMIZE else pyo.maximize
        )
        return m, xs

    def solve_model(self, model: FlatModel, solver: str, options: SolveOptions) -> RawSolve:
        started = time.perf_counter()
        try:
            return self._solve(model, solver, options)
        except (SolverError, ModelError):
            raise  # a request to refuse (license size, a non-convex objective), not an outcome
        except Exception as exc:  # Pyomo or a solver that raises: an outcome, never a traceback
            return raised("Pyomo", exc, started)

    def _solve(self, model: FlatModel, solver: str, options: SolveOptions) -> RawSolve:
        from pyomo.contrib.solver.common.factory import SolverFactory
        from pyomo.contrib.solver.common.results import SolutionStatus

        caps = self.capabilities(solver)
        t_start = time.perf_counter()
        pm, xs = self.build(model)
        opt = SolverFactory(caps.layer_name)
        config: dict[str, Any] = {
            "tee": bool(options.verbose),
            "load_solutions": False,
            "raise_exception_on_nonoptimal_result": False,
        }
        if options.time_limit is not None:
            config["time_limit"] = float(options.time_limit)
        if options.gap is not None and model.has_integers:
            config["rel_gap"] = float(options.gap)
        if options.threads is not None:
            config["threads"] = int(options.threads)
        if solver == "highs":
            prepare_highs_threads(options.threads)
        if solver == "scip":
            config["solver_options"] = dict(SCIP_SAFE_PARAMS)
            if not options.verbose:
                # scip_direct captures SCIP's output through a pipe that a Python thread
                # drains, but PySCIPOpt's optimize() keeps the GIL: once SCIP's log fills the
                # pipe, both wait forever (seen on a 6-segment UAV mission). A silent SCIP
                # writes nothing.
                config["solver_options"]["display/verblevel"] = 0
        t_solve = time.perf_counter()
        try:
            with _quiet_pyomo():
                res = opt.solve(pm, **config)
        except Exception as exc:
            if solver == "gurobi" and is_gurobi_size_error(exc):
                raise LicenseLimitError(
                    GUROBI_RESTRICTED.message(model.num_vars, model.num_rows, " as Pyomo built it")
                ) from exc
            return RawSolve(
                Outcome.ERROR,
                None,
                None,
                "",
                time.perf_counter() - t_solve,
                time.perf_counter() - t_start,
                f"{caps.layer_name} raised {type(exc).__name__}: {exc}",
            )
        solve_time = time.perf_counter() - t_solve
        wall = res.timing_info.wall_time
        if wall is not None:
            solve_time = float(wall)
        tc = res.termination_condition
        outcome = _termination_map().get(tc, Outcome.ERROR)
        x = None
        detail = ""
        if res.solution_status in (SolutionStatus.feasible, SolutionStatus.optimal):
            x = self._primal(model, res, xs)
            if not np.all(np.isfinite(x)):
                x, detail = None, "no usable point: the solver's point is not finite"
                if outcome is Outcome.OPTIMAL:
                    outcome = Outcome.ERROR
        bound = None
        if x is not None and model.has_integers and res.objective_bound is not None:
            b = float(res.objective_bound)
            bound = b if np.isfinite(b) else None
        status_text = f"{tc.name}/{res.solution_status.name}"
        return RawSolve(
            outcome, x, bound, status_text, solve_time, time.perf_counter() - t_start, detail
        )

    @staticmethod
    def _primal(model: FlatModel, res: Any, xs: list[Any]) -> np.ndarray:
        """The full column vector; columns the solver never saw take a value inside their bounds."""
        values = res.solution_loader.get_vars()
        lb, ub = model.column_bounds()
        fill = np.clip(0.0, lb, ub)
        integral = model.integrality()
        fill[integral] = np.clip(np.ceil(fill[integral]), lb[integral], ub[integral])
        out = fill.copy()
        for i, v in enumerate(xs):
            val = values.get(v)
            if val is not None:
                out[i] = float(val)
        return out

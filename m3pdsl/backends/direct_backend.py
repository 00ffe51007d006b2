"""A flat model handed to the solver's own Python API as arrays, with no modelling layer between.

CVXPY and Pyomo rebuild a model's expressions before a solver sees it. For the trajectory models
the compiler writes, that rebuild is most of a solve's time: measured on a UAV mission's
fixed-assignment QP (2,000 columns), CVXPY's canonicalization took 0.42 s of a 0.73 s milp+qp
solve (three builds: the MILP, the QP, the relaxation), the solvers 0.15 s. A flat model is
already the matrices a solver takes (`FlatModel.to_arrays`), so this backend passes them on:

* ``highs`` through highspy: LP, MILP and continuous QP (the Hessian ``2 sum_k w_k a_k a_k^T``
  of the sum-of-squares terms); a MIQP goes through the milp+qp strategy. It takes a MIP start
  (`SolveOptions.start`): a feasible point the branch and bound begins from.
* ``clarabel`` (the interior-point solver CVXPY itself ships): LP and QP, the QP stages of
  milp+qp.

Statuses map to the same `Outcome` vocabulary as the other backends; everything else (strategies,
refusals, the status a user sees) is `backends.solve`'s, as for every backend.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from m3pdsl.backends.base import HIGHS_STATUS, Backend, Outcome, RawSolve, SolveOptions, raised
from m3pdsl.backends.capabilities import Availability, AvailabilityReport, SolverCapabilities
from m3pdsl.model import FlatModel
from m3pdsl.model.flat import ModelArrays, Sense

_KNOWN = (
    SolverCapabilities(
        "direct",
        "highs",
        "highspy.Highs",
        "highspy",
        milp=True,
        qp=True,
        time_limit=True,
        gap=True,
        threads=True,
        note="arrays straight to highspy; MILP with a MIP start; MIQP through milp+qp",
    ),
    SolverCapabilities(
        "direct",
        "clarabel",
        "clarabel.DefaultSolver",
        "clarabel",
        qp=True,
        time_limit=True,
        threads=True,
        note="arrays straight to Clarabel (interior point): LP and QP",
    ),
)


_CLARABEL_STATUS = {
    "Solved": Outcome.OPTIMAL,
    "AlmostSolved": Outcome.OTHER_LIMIT,
    "PrimalInfeasible": Outcome.INFEASIBLE,
    "AlmostPrimalInfeasible": Outcome.INFEASIBLE,
    "DualInfeasible": Outcome.UNBOUNDED,
    "AlmostDualInfeasible": Outcome.UNBOUNDED,
    "MaxIterations": Outcome.OTHER_LIMIT,
    "MaxTime": Outcome.TIME_LIMIT,
    "NumericalError": Outcome.ERROR,
    "InsufficientProgress": Outcome.OTHER_LIMIT,
}


def _quadratic(arr: ModelArrays) -> tuple[sp.csc_matrix | None, np.ndarray, float]:
    """The objective as ``0.5 x'Px + q'x + k`` (minimized; a maximized model's is negated)."""
    sign = 1.0 if arr.sense is Sense.MINIMIZE else -1.0
    q = sign * np.asarray(arr.c, float)
    k = sign * float(arr.c0)
    if arr.sq_A.shape[0] == 0:
        return None, q, k
    W = sp.diags(arr.sq_w)
    A = sp.csr_matrix(arr.sq_A)
    P = (2.0 * sign) * (A.T @ W @ A)
    q = q - (2.0 * sign) * (A.T @ (arr.sq_w * arr.sq_b))
    k += sign * float(np.sum(arr.sq_w * arr.sq_b**2))
    return sp.csc_matrix(P), q, k


def _implied_rows_dropped(arr: ModelArrays) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """The rows that the column bounds alone do not already imply (an interior-point solver,
    unlike HiGHS, has no presolve to drop them): a route's fixed assignment leaves every big-M
    row of the regions not taken slack over the whole box, most of a trajectory QP's rows."""
    A = sp.csr_matrix(arr.A)
    A.eliminate_zeros()
    lb, ub = arr.col_lb, arr.col_ub
    pos, neg = A.maximum(0), A.minimum(0)
    with np.errstate(invalid="ignore"):
        top = pos @ ub + neg @ lb
        bottom = pos @ lb + neg @ ub
    # implied up to a relative 1e-9: the big-M of a row is its largest violation over the box
    tol = 1e-9 * (1.0 + np.abs(arr.row_ub))
    up_ok = ~np.isfinite(arr.row_ub) | (top <= arr.row_ub + tol)
    tol = 1e-9 * (1.0 + np.abs(arr.row_lb))
    down_ok = ~np.isfinite(arr.row_lb) | (bottom >= arr.row_lb - tol)
    keep = ~(up_ok & down_ok)
    return A[keep], arr.row_lb[keep], arr.row_ub[keep]


def _finite_point(values, n: int) -> np.ndarray | None:
    """A solver's point as n floats, or None when it is not (no usable point)."""
    x = np.asarray(values, float).reshape(-1)
    return x if x.size == n and np.all(np.isfinite(x)) else None


class DirectBackend(Backend):
    """Solves a flat model through the solvers' own Python APIs (see the module docstring)."""

    name = "direct"
    layer_module = "scipy"

    def known_solvers(self) -> tuple[SolverCapabilities, ...]:
        return _KNOWN

    def _layer_report(self, caps: SolverCapabilities) -> AvailabilityReport:
        return AvailabilityReport(Availability.FULL, "")

    def solve_model(self, model: FlatModel, solver: str, options: SolveOptions) -> RawSolve:
        started = time.perf_counter()
        arr = model.to_arrays()
        try:
            if solver == "highs":
                return self._highs(model, arr, options, started)
            return self._clarabel(model, arr, options, started)
        except Exception as exc:  # a solver API that raises: an outcome, never a traceback
            return raised(solver, exc, started)

    @staticmethod
    def _highs(model: FlatModel, arr: ModelArrays, o: SolveOptions, started: float) -> RawSolve:
        import highspy

        from m3pdsl.backends.base import prepare_highs_threads

        prepare_highs_threads(o.threads)
        h = highspy.Highs()
        h.setOptionValue("output_flag", bool(o.verbose))
        if o.time_limit is not None:
            h.setOptionValue("time_limit", float(o.time_limit))
        if o.gap is not None:
            h.setOptionValue("mip_rel_gap", float(o.gap))
        if o.threads is not None:
            h.setOptionValue("threads", int(o.threads))
        inf = h.getInfinity()
        P, q, k = _quadratic(arr)
        n = arr.num_cols
        lp = highspy.HighsLp()
        lp.num_col_ = n
        lp.num_row_ = arr.A.shape[0]
        lp.col_cost_ = q
        lp.offset_ = k
        lp.col_lower_ = np.where(np.isfinite(arr.col_lb), arr.col_lb, -inf)
        lp.col_upper_ = np.where(np.isfinite(arr.col_ub), arr.col_ub, inf)
        lp.row_lower_ = np.where(np.isfinite(arr.row_lb), arr.row_lb, -inf)
        lp.row_upper_ = np.where(np.isfinite(arr.row_ub), arr.row_ub, inf)
        A = sp.csc_matrix(arr.A)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = A.indptr
        lp.a_matrix_.index_ = A.indices
        lp.a_matrix_.value_ = A.data
        lp.a_matrix_.num_col_ = n
        lp.a_matrix_.num_row_ = arr.A.shape[0]
        is_mip = bool(arr.integrality.any())
        if is_mip:
            lp.integrality_ = [
                highspy.HighsVarType.kInteger if i else highspy.HighsVarType.kContinuous
                for i in arr.integrality
            ]
        h.passModel(lp)
        if P is not None:
            low = sp.csc_matrix(sp.tril(P))
            hess = highspy.HighsHessian()
            hess.dim_ = n
            hess.format_ = highspy.HessianFormat.kTriangular
            hess.start_ = low.indptr
            hess.index_ = low.indices
            hess.value_ = low.data
            h.passHessian(hess)
        if is_mip and o.start is not None:
            start = highspy.HighsSolution()
            start.col_value = np.asarray(o.start, float)[:n]
            start.value_valid = True
            h.setSolution(start)
        t0 = time.perf_counter()
        h.run()
        solve_time = time.perf_counter() - t0
        status = h.modelStatusToString(h.getModelStatus())
        key = str(h.getModelStatus()).rsplit(".", 1)[-1]
        outcome = HIGHS_STATUS.get(key, Outcome.ERROR)
        info = h.getInfo()
        x = None
        detail = f"HiGHS {status}"
        if int(info.primal_solution_status) == 2:  # kSolutionStatusFeasible
            x = _finite_point(h.getSolution().col_value, n)
            if x is None:
                detail += "; no usable point: the solver's point is not finite"
                if outcome is Outcome.OPTIMAL:
                    outcome = Outcome.ERROR
        bound = None
        if is_mip and x is not None:
            raw_bound = float(info.mip_dual_bound)
            if np.isfinite(raw_bound) and abs(raw_bound) < inf:
                sign = 1.0 if arr.sense is Sense.MINIMIZE else -1.0
                bound = sign * raw_bound
        return RawSolve(outcome, x, bound, key, solve_time, time.perf_counter() - started, detail)

    @staticmethod
    def _clarabel(model: FlatModel, arr: ModelArrays, o: SolveOptions, started: float) -> RawSolve:
        import clarabel

        n = arr.num_cols
        P, q, _ = _quadratic(arr)
        A, lo, hi = _implied_rows_dropped(arr)
        # fixed columns are substituted out: the solver sees the free ones only
        fixed = np.isfinite(arr.col_lb) & (arr.col_lb == arr.col_ub)
        free = ~fixed
        xf = arr.col_lb[fixed]
        A = sp.csc_matrix(A)
        shift = A[:, fixed] @ xf if fixed.any() else np.zeros(A.shape[0])
        A = sp.csr_matrix(A[:, free])
        lo, hi = lo - shift, hi - shift
        if P is None:
            P = sp.csc_matrix((int(free.sum()), int(free.sum())))
        else:
            P = sp.csc_matrix(P)
            if fixed.any():
                q = q + P[:, fixed] @ xf
            P = sp.csc_matrix(sp.triu(P[free][:, free]))
        q = q[free]
        m = int(free.sum())
        eq = np.isfinite(lo) & np.isfinite(hi) & (lo == hi)
        up = ~eq & np.isfinite(hi)
        dn = ~eq & np.isfinite(lo)
        eye = sp.identity(m, format="csr")
        clb, cub = arr.col_lb[free], arr.col_ub[free]
        cup, cdn = np.isfinite(cub), np.isfinite(clb)
        # A x + s = b: s = 0 (equalities), s >= 0 (the rest)
        blocks = [A[eq], A[up], -A[dn], eye[cup], -eye[cdn]]
        rhs = [hi[eq], hi[up], -lo[dn], cub[cup], -clb[cdn]]
        M = sp.csc_matrix(sp.vstack(blocks))
        b = np.concatenate(rhs)
        n_zero = int(eq.sum())
        cones = []
        if n_zero:
            cones.append(clarabel.ZeroConeT(n_zero))
        if b.size - n_zero:
            cones.append(clarabel.NonnegativeConeT(int(b.size - n_zero)))
        settings = clarabel.DefaultSettings()
        settings.verbose = bool(o.verbose)
        if o.time_limit is not None:
            settings.time_limit = float(o.time_limit)
        if o.threads is not None:
            settings.max_threads = int(o.threads)
        t0 = time.perf_counter()
        sol = clarabel.DefaultSolver(P, q, M, b, cones, settings).solve()
        solve_time = time.perf_counter() - t0
        key = str(sol.status).rsplit(".", 1)[-1]
        outcome = _CLARABEL_STATUS.get(key, Outcome.ERROR)
        x = None
        detail = f"Clarabel {key}"
        if outcome is Outcome.OPTIMAL and len(sol.x) == m:
            x = np.empty(n)
            x[free] = np.asarray(sol.x, float)
            x[fixed] = xf
            x = _finite_point(x, n)
            if x is None:
                outcome, detail = Outcome.ERROR, detail + "; no usable point: it is not finite"
        return RawSolve(outcome, x, None, key, solve_time, time.perf_counter() - started, detail)

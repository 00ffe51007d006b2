"""CVXPY backend: the flat model becomes one ``cp.Problem`` over one ``cp.Variable(n)``.

One ``A @ x (<=|==|>=) b`` per constraint block, ``cp.sum_squares`` per quadratic term, integer
columns and column bounds as variable attributes.  The problem is compiled with
``get_problem_data`` and solved with ``solve_via_data`` so the solver's own status, incumbent
and bound can be read before CVXPY folds them into its coarser statuses.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from m3pdsl.backends.base import (
    HIGHS_STATUS,
    SCIP_SAFE_PARAMS,
    Backend,
    Outcome,
    RawSolve,
    SolveOptions,
    first_line,
    prepare_highs_threads,
    raised,
)
from m3pdsl.backends.capabilities import (
    GUROBI_RESTRICTED,
    Availability,
    AvailabilityReport,
    SolverCapabilities,
)
from m3pdsl.backends.result import LicenseLimitError
from m3pdsl.model import FlatModel, Sense
from m3pdsl.model.flat import ModelError

Inspect = Callable[[Any, bool], tuple[str, Outcome | None, float | None, float | None]]
"""(raw results, is_mip) -> (solver's status text, outcome or None, raw objective, raw bound)."""


def _caps(solver: str, layer: str, module: str, **kw: Any) -> SolverCapabilities:
    return SolverCapabilities("cvxpy", solver, layer, module, **kw)


_SCIP_STATUS = {
    "optimal": Outcome.OPTIMAL,
    "gaplimit": Outcome.OPTIMAL,
    "timelimit": Outcome.TIME_LIMIT,
    "infeasible": Outcome.INFEASIBLE,
    "unbounded": Outcome.UNBOUNDED,
    "inforunbd": Outcome.INFEASIBLE_OR_UNBOUNDED,
    "nodelimit": Outcome.OTHER_LIMIT,
    "totalnodelimit": Outcome.OTHER_LIMIT,
    "stallnodelimit": Outcome.OTHER_LIMIT,
    "sollimit": Outcome.OTHER_LIMIT,
    "bestsollimit": Outcome.OTHER_LIMIT,
    "memlimit": Outcome.OTHER_LIMIT,
    "restartlimit": Outcome.OTHER_LIMIT,
    "userinterrupt": Outcome.OTHER_LIMIT,
}

GUROBI_STATUS_NAMES = {
    1: "LOADED",
    2: "OPTIMAL",
    3: "INFEASIBLE",
    4: "INF_OR_UNBD",
    5: "UNBOUNDED",
    6: "CUTOFF",
    7: "ITERATION_LIMIT",
    8: "NODE_LIMIT",
    9: "TIME_LIMIT",
    10: "SOLUTION_LIMIT",
    11: "INTERRUPTED",
    12: "NUMERIC",
    13: "SUBOPTIMAL",
    14: "INPROGRESS",
    15: "USER_OBJ_LIMIT",
    16: "WORK_LIMIT",
    17: "MEM_LIMIT",
}

GUROBI_STATUS = {
    2: Outcome.OPTIMAL,
    3: Outcome.INFEASIBLE,
    4: Outcome.INFEASIBLE_OR_UNBOUNDED,
    5: Outcome.UNBOUNDED,
    9: Outcome.TIME_LIMIT,
    **dict.fromkeys((6, 7, 8, 10, 11, 13, 15, 16, 17), Outcome.OTHER_LIMIT),
}

_CVXPY_STATUS = {
    "optimal": Outcome.OPTIMAL,
    "optimal_inaccurate": Outcome.OTHER_LIMIT,
    "infeasible": Outcome.INFEASIBLE,
    "infeasible_inaccurate": Outcome.INFEASIBLE,
    "unbounded": Outcome.UNBOUNDED,
    "unbounded_inaccurate": Outcome.UNBOUNDED,
    "infeasible_or_unbounded": Outcome.INFEASIBLE_OR_UNBOUNDED,
    "user_limit": Outcome.OTHER_LIMIT,
    "solver_error": Outcome.ERROR,
}


def _finite(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


def _finite_point(value: Any) -> np.ndarray | None:
    """The solver's point as a float vector, or None when it is not finite (no usable point)."""
    try:
        x = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    return x if np.all(np.isfinite(x)) else None


def _inspect_highs(
    raw: Any, is_mip: bool
) -> tuple[str, Outcome | None, float | None, float | None]:
    status = str(raw.get("model_status", "?"))
    info = raw.get("info")
    obj = _finite(getattr(info, "objective_function_value", None))
    bound = _finite(getattr(info, "mip_dual_bound", None)) if is_mip else None
    return status, HIGHS_STATUS.get(status, Outcome.ERROR), obj, bound


def _inspect_scip(raw: Any, is_mip: bool) -> tuple[str, Outcome | None, float | None, float | None]:
    status = str(raw.get("scip_status", "?"))
    model = raw.get("model")
    obj = bound = None
    if model is not None:
        try:
            obj = _finite(model.getPrimalbound())
            bound = _finite(model.getDualbound())
        except Exception:
            obj = bound = None
    return status, _SCIP_STATUS.get(status, Outcome.ERROR), obj, bound if is_mip else None


def _inspect_gurobi(
    raw: Any, is_mip: bool
) -> tuple[str, Outcome | None, float | None, float | None]:
    model = raw.get("model")
    if model is None:
        return "?", None, None, None
    code = int(model.Status)
    obj = bound = None
    try:
        if model.SolCount:
            obj = _finite(model.ObjVal)
        if is_mip:
            bound = _finite(model.ObjBound)
    except Exception:
        pass
    return (
        GUROBI_STATUS_NAMES.get(code, str(code)),
        GUROBI_STATUS.get(code, Outcome.ERROR),
        obj,
        bound,
    )


def _inspect_scipy(
    raw: Any, is_mip: bool
) -> tuple[str, Outcome | None, float | None, float | None]:
    code = raw.get("status")
    if code is None:
        return "", None, None, None
    message = str(raw.get("message", ""))
    if code == 0:
        outcome = Outcome.OPTIMAL
    elif code == 1:
        outcome = Outcome.TIME_LIMIT if "time limit" in message.lower() else Outcome.OTHER_LIMIT
    elif code == 2:
        outcome = Outcome.INFEASIBLE
    elif code == 3:
        outcome = Outcome.UNBOUNDED
    elif (
        "unbounded or infeasible" in message.lower() or "infeasible or unbounded" in message.lower()
    ):
        outcome = Outcome.INFEASIBLE_OR_UNBOUNDED
    else:
        outcome = Outcome.ERROR
    obj = _finite(raw.get("fun"))
    bound = _finite(raw.get("mip_dual_bound")) if is_mip else None
    return f"{code} ({message})", outcome, obj, bound


def _inspect_none(raw: Any, is_mip: bool) -> tuple[str, Outcome | None, float | None, float | None]:
    return "", None, None, None


def _opts_highs(o: SolveOptions, is_mip: bool) -> dict[str, Any]:
    d: dict[str, Any] = {}
    if o.time_limit is not None:
        d["time_limit"] = float(o.time_limit)
    if o.gap is not None and is_mip:
        d["mip_rel_gap"] = float(o.gap)
    if o.threads is not None:
        d["threads"] = int(o.threads)
    return d


def _opts_scip(o: SolveOptions, is_mip: bool) -> dict[str, Any]:
    p: dict[str, Any] = dict(SCIP_SAFE_PARAMS)
    if o.time_limit is not None:
        p["limits/time"] = float(o.time_limit)
    if o.gap is not None and is_mip:
        p["limits/gap"] = float(o.gap)
    return {"scip_params": p}


def _opts_gurobi(o: SolveOptions, is_mip: bool) -> dict[str, Any]:
    d: dict[str, Any] = {"reoptimize": True}
    if o.time_limit is not None:
        d["TimeLimit"] = float(o.time_limit)
    if o.gap is not None and is_mip:
        d["MIPGap"] = float(o.gap)
    if o.threads is not None:
        d["Threads"] = int(o.threads)
    return d


def _opts_scipy(o: SolveOptions, is_mip: bool) -> dict[str, Any]:
    p: dict[str, Any] = {}
    if o.time_limit is not None:
        p["time_limit"] = float(o.time_limit)
    if o.gap is not None and is_mip:
        p["mip_rel_gap"] = float(o.gap)
    return {"scipy_options": p} if p else {}


def _opts_key(key: str) -> Callable[[SolveOptions, bool], dict[str, Any]]:
    def opts(o: SolveOptions, is_mip: bool) -> dict[str, Any]:
        return {} if o.time_limit is None else {key: float(o.time_limit)}

    return opts


def _opts_none(o: SolveOptions, is_mip: bool) -> dict[str, Any]:
    return {}


def _opts_mosek(o: SolveOptions, is_mip: bool) -> dict[str, Any]:
    p: dict[str, Any] = {}
    if o.time_limit is not None:
        p["MSK_DPAR_OPTIMIZER_MAX_TIME"] = float(o.time_limit)
    if o.gap is not None and is_mip:
        p["MSK_DPAR_MIO_TOL_REL_GAP"] = float(o.gap)
    if o.threads is not None:
        p["MSK_IPAR_NUM_THREADS"] = int(o.threads)
    return {"mosek_params": p} if p else {}


@dataclass(frozen=True)
class _Adapter:
    caps: SolverCapabilities
    options: Callable[[SolveOptions, bool], dict[str, Any]]
    inspect: Inspect
    probe_by_solve: bool = False
    """Installed is not enough (a license may be missing): check with a one-variable solve."""


_KNOWN: tuple[_Adapter, ...] = (
    _Adapter(
        _caps(
            "highs",
            "HIGHS",
            "highspy",
            milp=True,
            qp=True,
            time_limit=True,
            gap=True,
            threads=True,
            note="MILP and continuous QP; a MIQP goes through the milp+qp strategy",
        ),
        _opts_highs,
        _inspect_highs,
    ),
    _Adapter(
        _caps(
            "scip",
            "SCIP",
            "pyscipopt",
            milp=True,
            qp=True,
            miqp=True,
            time_limit=True,
            gap=True,
            note="sum of squares becomes a second-order cone (MISOCP)",
        ),
        _opts_scip,
        _inspect_scip,
    ),
    _Adapter(
        _caps(
            "gurobi",
            "GUROBI",
            "gurobipy",
            milp=True,
            qp=True,
            miqp=True,
            time_limit=True,
            gap=True,
            threads=True,
        ),
        _opts_gurobi,
        _inspect_gurobi,
    ),
    _Adapter(
        _caps(
            "scipy",
            "SCIPY",
            "scipy",
            milp=True,
            time_limit=True,
            gap=True,
            note="scipy.optimize linprog/milp (HiGHS inside); no quadratic objective",
        ),
        _opts_scipy,
        _inspect_scipy,
    ),
    _Adapter(
        _caps(
            "mosek",
            "MOSEK",
            "mosek",
            milp=True,
            qp=True,
            miqp=True,
            time_limit=True,
            gap=True,
            threads=True,
            note="needs a MOSEK license",
        ),
        _opts_mosek,
        _inspect_none,
        probe_by_solve=True,
    ),
    _Adapter(
        _caps("clarabel", "CLARABEL", "clarabel", qp=True, time_limit=True),
        _opts_key("time_limit"),
        _inspect_none,
    ),
    _Adapter(
        _caps(
            "osqp",
            "OSQP",
            "osqp",
            qp=True,
            time_limit=True,
            note="first-order method: low accuracy",
        ),
        _opts_key("time_limit"),
        _inspect_none,
    ),
    _Adapter(
        _caps(
            "scs", "SCS", "scs", qp=True, time_limit=True, note="first-order method: low accuracy"
        ),
        _opts_key("time_limit_secs"),
        _inspect_none,
    ),
)


def _generic_adapter(layer_name: str) -> _Adapter:
    """Capabilities of a solver CVXPY reports installed that this module has no entry for."""
    from cvxpy.constraints import SOC
    from cvxpy.reductions.solvers.defines import SOLVER_MAP_CONIC, SOLVER_MAP_QP

    conic = SOLVER_MAP_CONIC.get(layer_name)
    qps = SOLVER_MAP_QP.get(layer_name)
    soc = conic is not None and SOC in getattr(conic, "SUPPORTED_CONSTRAINTS", [])
    mi_soc = conic is not None and SOC in getattr(conic, "MI_SUPPORTED_CONSTRAINTS", [])
    milp = any(getattr(s, "MIP_CAPABLE", False) for s in (conic, qps) if s is not None)
    miqp = bool(qps is not None and qps.MIP_CAPABLE) or bool(
        conic is not None and conic.MIP_CAPABLE and mi_soc
    )
    caps = _caps(
        layer_name.lower(),
        layer_name,
        "cvxpy",
        milp=milp,
        qp=qps is not None or soc,
        miqp=miqp,
        note="generic CVXPY solver: no known time-limit or gap option",
    )
    return _Adapter(caps, _opts_none, _inspect_none, probe_by_solve=True)


class CvxpyBackend(Backend):
    """Solves a flat model through CVXPY."""

    name = "cvxpy"
    layer_module = "cvxpy"

    def __init__(self) -> None:
        self._adapters: dict[str, _Adapter] | None = None

    def _all(self) -> dict[str, _Adapter]:
        if self._adapters is None:
            adapters = {a.caps.solver: a for a in _KNOWN}
            known_layer = {a.caps.layer_name for a in _KNOWN}
            try:
                import cvxpy as cp

                extra = [s for s in cp.installed_solvers() if s not in known_layer]
            except ImportError:
                extra = []
            for layer in extra:
                try:
                    a = _generic_adapter(layer)
                except Exception:
                    continue
                adapters.setdefault(a.caps.solver, a)
            self._adapters = adapters
        return self._adapters

    def known_solvers(self) -> tuple[SolverCapabilities, ...]:
        return tuple(a.caps for a in self._all().values())

    def _layer_report(self, caps: SolverCapabilities) -> AvailabilityReport:
        import cvxpy as cp

        installed = cp.installed_solvers()
        if caps.layer_name not in installed:
            return AvailabilityReport(
                Availability.NOT_FOUND,
                f"CVXPY {cp.__version__} does not list {caps.layer_name} among its installed "
                f"solvers ({', '.join(installed)})",
            )
        if self._all()[caps.solver].probe_by_solve:
            y = cp.Variable()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    cp.Problem(cp.Minimize(y), [y >= 1]).solve(solver=caps.layer_name)
            except Exception as exc:
                text = f"{caps.layer_name} is installed but a one-variable test solve failed: {exc}".strip()
                bad = "licen" in str(exc).lower()
                return AvailabilityReport(
                    Availability.BAD_LICENSE if bad else Availability.NOT_FOUND, text
                )
        return AvailabilityReport(Availability.FULL, "")

    @staticmethod
    def build(model: FlatModel) -> tuple[Any, Any]:
        """The ``(cp.Problem, cp.Variable)`` for ``model``, built block by block."""
        import cvxpy as cp

        model.check_convex()
        n = model.num_vars
        lb, ub = model.column_bounds()
        integer = np.flatnonzero(model.integrality())
        attrs: dict[str, Any] = {}
        if integer.size:
            attrs["integer"] = [integer.tolist()]
        if np.isfinite(lb).any() or np.isfinite(ub).any():
            attrs["bounds"] = [lb, ub]
        x = cp.Variable(n, name="x", **attrs)
        constraints = []
        for blk in model.constraint_blocks:
            if blk.num_rows == 0:
                continue
            A = blk.matrix(n)
            if blk.sense == "==":
                constraints.append(A @ x == blk.ub)
                continue
            rhs = blk.ub if blk.sense == "<=" else blk.lb
            keep = np.isfinite(rhs)
            if not keep.any():
                continue
            if not keep.all():
                A, rhs = A[keep], rhs[keep]
            constraints.append(A @ x <= rhs if blk.sense == "<=" else A @ x >= rhs)
        c, c0 = model.linear_objective()
        expr = c @ x + c0
        for t in model.sum_squares_terms():
            if t.weight != 0 and t.num_rows:
                expr = expr + t.weight * cp.sum_squares(t.matrix(n) @ x - t.b)
        objective = cp.Minimize(expr) if model.sense is Sense.MINIMIZE else cp.Maximize(expr)
        return cp.Problem(objective, constraints), x

    def solve_model(self, model: FlatModel, solver: str, options: SolveOptions) -> RawSolve:
        started = time.perf_counter()
        try:
            return self._solve(model, solver, options)
        except (LicenseLimitError, ModelError):
            raise  # a request to refuse (license size, a non-convex objective), not an outcome
        except Exception as exc:  # CVXPY or a solver that raises: an outcome, never a traceback
            return raised("CVXPY", exc, started)

    def _solve(self, model: FlatModel, solver: str, options: SolveOptions) -> RawSolve:
        from cvxpy.error import SolverError as CvxpySolverError

        adapter = self._all()[solver]
        layer = adapter.caps.layer_name
        is_mip = model.has_integers
        t_start = time.perf_counter()
        problem, x = self.build(model)
        opts = adapter.options(options, is_mip)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                data, chain, inverse = problem.get_problem_data(
                    layer, ignore_dpp=True, solver_opts=opts
                )
            except (CvxpySolverError, ValueError, ArithmeticError) as exc:
                # CVXPY refuses data it cannot canonicalize (NaN, coefficients that overflow)
                return RawSolve(
                    Outcome.ERROR,
                    None,
                    None,
                    "",
                    0.0,
                    time.perf_counter() - t_start,
                    f"CVXPY could not compile the problem for {layer}: {exc}",
                )
            if solver == "highs":
                prepare_highs_threads(options.threads)
            t_solve = time.perf_counter()
            try:
                raw = chain.solve_via_data(problem, data, False, options.verbose, dict(opts))
            except Exception as exc:
                solve_time = time.perf_counter() - t_solve
                return RawSolve(
                    Outcome.ERROR,
                    None,
                    None,
                    "",
                    solve_time,
                    time.perf_counter() - t_start,
                    f"{layer} raised {type(exc).__name__}: {exc}",
                )
            solve_time = time.perf_counter() - t_solve
            if solver == "gurobi":
                self._check_gurobi_license(raw)
            unpack_error = ""
            try:
                problem.unpack_results(raw, chain, inverse)
            except Exception as exc:
                # a solver that returns no usable point: CVXPY's SolverError, or its ValueError
                # "Cannot unpack invalid solution" (HiGHS on a big-M of 1e300); an outcome, not
                # a traceback
                unpack_error = f"{type(exc).__name__}: {first_line(exc)}"
        raw_dict = raw if isinstance(raw, dict) else {}
        status_text, outcome, raw_obj, raw_bound = adapter.inspect(raw_dict, is_mip)
        cvx_status = str(problem.status) if problem.status is not None else "solver_error"
        if outcome is None:
            outcome = _CVXPY_STATUS.get(cvx_status, Outcome.ERROR)
            if (
                outcome in (Outcome.OTHER_LIMIT, Outcome.ERROR)
                and options.time_limit is not None
                and solve_time >= 0.95 * options.time_limit
            ):
                outcome = Outcome.TIME_LIMIT
        xv = None
        if x.value is not None:
            xv = _finite_point(x.value)
            if xv is None:
                unpack_error = "the solver's point is not finite"
        if unpack_error and outcome is Outcome.OPTIMAL:
            outcome = Outcome.ERROR  # "optimal", but with no point to read
        bound = None
        if xv is not None and raw_obj is not None and raw_bound is not None:
            f = model.objective_value(xv)
            sign = 1.0 if model.sense is Sense.MINIMIZE else -1.0
            bound = f + sign * (raw_bound - raw_obj)
        detail = f"CVXPY status {cvx_status}"
        if unpack_error:
            detail += f" (no usable point: {unpack_error})"
        return RawSolve(
            outcome, xv, bound, status_text, solve_time, time.perf_counter() - t_start, detail
        )

    @staticmethod
    def _check_gurobi_license(raw: Any) -> None:
        model = raw.get("model") if isinstance(raw, dict) else None
        if model is None or int(model.Status) != 1:
            return
        from m3pdsl.backends.capabilities import gurobi_report

        if gurobi_report().availability is not Availability.LICENSE_LIMITED:
            return
        nvars, nrows = int(model.NumVars), int(model.NumConstrs) + int(model.NumQConstrs)
        quadratic = bool(model.NumQNZs) or bool(model.NumQConstrs)
        if GUROBI_RESTRICTED.exceeded(nvars, nrows, quadratic):
            raise LicenseLimitError(
                GUROBI_RESTRICTED.message(nvars, nrows, " as CVXPY built it for Gurobi")
            )

"""`solve_problem`: the program's problem, solved the way `m3p solve` solves a mission.

Where the problem is affine but for the handbook's objective terms (its constraints are the
handbook's blocks, and rows and variables of the program's own: a meeting point with its own
region binaries, a distance bound), it is the flat model of :mod:`m3pdsl.handbook.flat`, its
blocks in the compiler's order, and :func:`m3pdsl.backends.solve` solves it: the function, the
CVXPY build, the ``milp+qp`` strategy and the statuses of `m3p solve`, so a program translated
from a mission gets the mission's answer (`m3pdsl.translate.roundtrip`).

Otherwise (an objective or a constraint of the program's own that is not affine) the problem
is solved as CVXPY has it, with the same strategies and statuses
(:mod:`m3pdsl.backends.solve`): a linear objective, or a solver that takes MIQP (SCIP, Gurobi),
is solved natively; a quadratic objective with integers on a MILP-only solver (HiGHS, the
default) goes through ``milp+qp``:

1. the MILP counterpart, every ``w ||A x - b||^2`` of the handbook's objective written as
   ``w ||A x - b||_1`` (an objective of the program's own that is quadratic gives the
   feasibility problem instead);
2. the integer variables fixed at that assignment (substituted by constants, so the rest is a
   convex QP), solved by Clarabel: the reported point and cost;
3. the continuous relaxation (the integers' bounds kept), whose optimum bounds the MIQP's
   (status OPTIMAL only when that bound is within 1e-6 of the cost, relative but at least 1,
   as the backends test it).

A point a solver hands back that violates the constraints by more than ``VIOLATION_TOL`` is no
solution (CVXPY + HiGHS can return one at a limit).

`solve_problem` keeps the handbook's objective terms of the robots whose variables its
constraints use (a term's variables are its expression's and its rows': a footstep length is a
sum of slacks only its rows tie to the footsteps).
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import cvxpy as cp
import numpy as np
from cvxpy.expressions.leaf import Leaf

from m3pdsl.backends import get_backend
from m3pdsl.backends.result import SolverError, SolveResult, Status, relative_gap
from m3pdsl.backends.solve import (
    FIRST_STAGE_SHARE,
    MILP_QP_MESSAGE,
    OPTIMALITY_TOLERANCE,
    first_hand_infeasible,
    resolve_time_limit,
    time_left,
)
from m3pdsl.backends.solve import solve as backend_solve
from m3pdsl.handbook.flat import Flat, NotFlat, flat_problem, write_back
from m3pdsl.handbook.session import PHASES, ROLES, HandbookError, api, current

VIOLATION_TOL = 1e-4
"""Largest constraint violation of a returned point (big-M rows with M = 10 and HiGHS's
integrality tolerance 1e-6 reach 1e-5)."""


def _flatten(constraints: Any) -> list[cp.Constraint]:
    out: list[cp.Constraint] = []
    stack = [constraints]
    while stack:
        c = stack.pop()
        if c is None or c is True:
            continue
        if isinstance(c, cp.Constraint):
            out.append(c)
        elif isinstance(c, list | tuple):
            stack.extend(reversed(c))
        else:
            raise HandbookError(
                f"constraints must be cvxpy constraints (or lists of them), got {type(c).__name__}"
            )
    return out


def _substitute(expr: Any, repl: dict[int, Any]) -> Any:
    """`expr` with the variables in `repl` (by id) replaced."""
    if isinstance(expr, cp.Variable):
        return repl.get(expr.id, expr)
    if isinstance(expr, Leaf):
        return expr
    args = [_substitute(a, repl) for a in expr.args]
    if all(a is b for a, b in zip(args, expr.args, strict=True)):
        return expr
    return expr.copy(args)


def _integral(v: cp.Variable) -> bool:
    return bool(v.attributes.get("boolean")) or bool(v.attributes.get("integer"))


def _options(layer: str, time_limit: float | None) -> dict[str, Any]:
    if time_limit is None:
        return {}
    t = max(float(time_limit), 0.01)
    return {
        "HIGHS": {"time_limit": t},
        "SCIP": {"scip_params": {"limits/time": t}},
        "GUROBI": {"TimeLimit": t},
        "CLARABEL": {"time_limit": t},
        "SCIPY": {"scipy_options": {"time_limit": t}},
    }.get(layer, {})


def _violation(problem: cp.Problem) -> float:
    worst = 0.0
    for c in problem.constraints:
        try:
            v = c.violation()
        except (ValueError, TypeError):
            return np.inf
        if v is None:
            return np.inf
        worst = max(worst, float(np.max(v, initial=0.0)))
    return worst


def _run(problem: cp.Problem, layer: str, time_limit: float | None, verbose: bool) -> str:
    """Solve; the CVXPY status, or "no_solution" when the point returned is none."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            problem.solve(solver=layer, verbose=verbose, **_options(layer, time_limit))
    except cp.error.SolverError:
        return "solver_error"
    status = str(problem.status)
    if status in ("infeasible", "infeasible_inaccurate", "unbounded", "unbounded_inaccurate"):
        return status
    if any(v.value is None for v in problem.variables()) or _violation(problem) > VIOLATION_TOL:
        return "no_solution"
    return status


def _status(cvx: str, timed: bool) -> Status:
    if cvx == "optimal":
        return Status.OPTIMAL
    if cvx in ("optimal_inaccurate", "user_limit"):
        return Status.FEASIBLE
    if cvx.startswith("infeasible"):
        return Status.INFEASIBLE
    if cvx.startswith("unbounded"):
        return Status.UNBOUNDED
    return Status.TIME_LIMIT if timed and cvx == "no_solution" else Status.ERROR


def _qp_layer() -> str:
    return "CLARABEL" if "CLARABEL" in cp.installed_solvers() else "HIGHS"


def _milp_qp(
    problem: cp.Problem, l1: Any, layer: str, time_limit: float | None, verbose: bool
) -> dict[str, Any]:
    t0 = time.perf_counter()
    share = None if time_limit is None else FIRST_STAGE_SHARE * time_limit
    first = cp.Problem(cp.Minimize(l1 if l1 is not None else 0), problem.constraints)
    cvx = _run(first, layer, share, verbose)
    note = ""
    if (
        time_limit is not None
        and cvx not in ("optimal", "optimal_inaccurate", "user_limit")
        and not cvx.startswith(("infeasible", "unbounded"))
    ):
        rest = time_limit - (time.perf_counter() - t0)
        cvx = _run(cp.Problem(cp.Minimize(0), problem.constraints), layer, rest, verbose)
        note = "; stage 1 found no assignment in its share, the rest went to a feasibility search"
    st = _status(cvx, time_limit is not None)
    if not st.has_solution:
        return {"status": st, "message": f"stage 1 (MILP): {cvx}", "bound": None}
    ints = [v for v in problem.variables() if _integral(v)]
    assignment = {v.id: np.rint(np.asarray(v.value, float)) for v in ints}
    stage1_values = {v.id: np.asarray(v.value, float) for v in problem.variables()}
    fix = {v.id: cp.Constant(assignment[v.id]) for v in ints}
    sense = cp.Maximize if isinstance(problem.objective, cp.Maximize) else cp.Minimize
    second = cp.Problem(
        sense(_substitute(problem.objective.args[0], fix)),
        [_substitute(c, fix) for c in problem.constraints],
    )
    qp = _qp_layer()
    rest = None if time_limit is None else max(time_limit - (time.perf_counter() - t0), 1.0)
    cvx2 = _run(second, qp, rest, verbose)
    message = MILP_QP_MESSAGE + note
    if _status(cvx2, False).has_solution:
        for v in ints:
            v.value = assignment[v.id]
    else:
        for v in problem.variables():
            v.value = stage1_values[v.id]
        message += f"; stage 2 (QP, {qp}) ended {cvx2}, the MILP point is reported"
        return {"status": Status.FEASIBLE, "message": message, "bound": None}
    bound = None
    if time_limit is None or time.perf_counter() - t0 < time_limit:
        keep = {v.id: v.value for v in problem.variables()}
        relax = {v.id: cp.Variable(v.shape, bounds=_relaxed_bounds(v)) for v in ints}
        third = cp.Problem(
            sense(_substitute(problem.objective.args[0], relax)),
            [_substitute(c, relax) for c in problem.constraints],
        )
        if _run(third, qp, rest, verbose) == "optimal":
            bound = float(third.value)
        for v in problem.variables():
            v.value = keep[v.id]
    cost = float(problem.objective.value)
    gap = relative_gap(cost, bound)
    # the backends' test (m3pdsl.backends.solve): the bound within the tolerance of the cost,
    # relative to the cost but at least 1 (a cost near 0 is not held to a relative 1e-6)
    closed = gap is not None and abs(cost - bound) <= OPTIMALITY_TOLERANCE * max(1.0, abs(cost))
    status = Status.OPTIMAL if closed else Status.FEASIBLE
    return {"status": status, "message": message, "bound": bound}


def _relaxed_bounds(v: cp.Variable) -> list[Any] | None:
    """The bounds of an integer variable's continuous stand-in: its own bounds (a binary's
    within [0, 1]), as :meth:`FlatModel.relaxed` keeps them."""
    bounds = v.attributes.get("bounds")
    if not v.attributes.get("boolean"):
        return bounds
    if bounds is None:
        return [0.0, 1.0]
    lb, ub = (np.asarray(b, float) if b is not None else None for b in bounds)
    return [
        np.zeros(v.shape) if lb is None else np.maximum(lb, 0.0),
        np.ones(v.shape) if ub is None else np.minimum(ub, 1.0),
    ]


def _objective(
    s, objective: Any, used: set[int]
) -> tuple[Any, Any, list[cp.Constraint], list[str] | None]:
    """The objective to solve, its L1 counterpart (or None), the rows of its terms' auxiliary
    variables and the names of the session's objective terms it is made of (None for an
    objective of the program's own), keeping only the handbook terms over variables the
    constraints use."""
    if objective is None:
        return cp.Minimize(0), None, [], []
    spec = s.objectives.get(id(objective))
    if spec is not None and spec.objective is objective:
        expr, l1, extra, names = cp.Constant(0.0), cp.Constant(0.0), [], []
        for (_agent, e, e1, rows), term_names in zip(spec.terms, spec.names, strict=True):
            # a term's variables: its expression's and its rows' (a footstep length term is a
            # sum of slacks that only its rows tie to the footsteps)
            ids = {v.id for v in e.variables()} | {v.id for c in rows for v in c.variables()}
            if not ids or not used.isdisjoint(ids):
                expr, l1, extra = expr + e, l1 + e1, extra + rows
                names += term_names
        return cp.Minimize(expr), l1, extra, names
    if isinstance(objective, cp.Minimize | cp.Maximize):
        return objective, None, [], None
    if isinstance(objective, cp.Expression | int | float):
        return cp.Minimize(objective), None, [], None
    raise HandbookError(
        f"objective must come from add_objective or be a cvxpy objective, got {type(objective).__name__}"
    )


def _values(v: Any) -> Any:
    if isinstance(v, cp.Expression):
        val = v.value
        if val is None:
            return None
        a = np.array(val, dtype=float)
        return np.rint(a) + 0.0 if isinstance(v, cp.Variable) and _integral(v) else a
    if isinstance(v, list | tuple):
        return [_values(x) for x in v]
    if isinstance(v, dict):
        return {k: _values(x) for k, x in v.items()}
    return v


def _hand_cannot_close(s, flat: Flat, solver: str, time_limit: float | None) -> bool:
    """The check `m3p solve` makes before the joint MIP (`m3pdsl.pipeline.hands_alone`): where a
    hand shares the model with other agents, its grasp's rows alone (contact selection, wrench,
    force closure, held contact) are solved first; when they have no solution the whole model
    has none."""
    # a gripper's chain and hand are two session agents of one group
    agents = {a.data.get("group") or a.name for a in s.agents.values()}
    hands = [a for a in s.agents.values() if a.kind == "fingers" and a.data.get("group")]
    if len(agents) < 2 or not hands:
        return False
    roles = {ROLES["selection"], ROLES["wrench"], ROLES["held"]}
    blocks = []
    for a in hands:
        place = {(PHASES["agent"], a.data["group"][1], r) for r in roles}
        blocks.append({n for n, p in s.row_place.items() if p in place})
    return first_hand_infeasible(flat.model, blocks, "cvxpy", solver, time_limit) is not None


def _solve_flat(
    s, flat: Flat, caps, solver, time_limit, verbose, var_dict, t0
) -> tuple[str, float | None, dict[str, Any]]:
    """Solve the flat model by :func:`m3pdsl.backends.solve`, as `m3p solve` does."""
    if time_limit is not None:
        time_limit = max(float(time_limit), 0.01)
    started = time.perf_counter()
    if _hand_cannot_close(s, flat, solver, time_limit):
        res = SolveResult(
            status=Status.INFEASIBLE,
            objective=None,
            bound=None,
            gap=None,
            x=None,
            solve_time_s=time.perf_counter() - started,
            solver=caps.solver,
            backend="cvxpy",
            message="a hand's contact selection and force closure have no solution on their own",
            strategy="hands alone",
            wall_time_s=time.perf_counter() - started,
            model=flat.model,
        )
    else:
        res = backend_solve(
            flat.model,
            backend="cvxpy",
            solver=solver,
            time_limit=time_left(time_limit, started, 0.1),
            verbose=verbose,
        )
    has = res.status.has_solution and res.x is not None
    write_back(s, flat, res.x if has else None)
    cost = float(res.objective) if has and res.objective is not None else None
    status = res.status if has or not res.status.has_solution else Status.ERROR
    s.solves.append(
        {
            "status": status.value,
            "cost": cost,
            "bound": res.bound,
            "strategy": res.strategy,
            "solver": caps.solver,
            "message": res.message,
            "time_s": time.perf_counter() - t0,
            "num_variables": flat.model.num_vars,
            "num_constraints": flat.model.num_rows,
            "model": "flat",
        }
    )
    s.open_agents.clear()
    solution = {k: _values(v) for k, v in (var_dict or {}).items()}
    return status.value, cost, solution


@api
def solve_problem(
    constraints: Any,
    objective: Any = None,
    var_dict: dict[str, Any] | None = None,
    *,
    solver: str = "highs",
    time_limit: float | str | None = None,
    verbose: bool = False,
) -> tuple[str, float | None, dict[str, Any]]:
    """Solve the constraints with the objective and write the values into the variables.

    Returns ``(status, cost, solution)``: the status in the backends' vocabulary (``"optimal"``,
    ``"feasible"``, ``"infeasible"``, ``"unbounded"``, ``"time_limit"``, ``"error"``), the
    objective's value (None without a solution) and ``{key: value}`` for every entry of
    `var_dict` (None without a solution). `solver` is any solver of the CVXPY backend
    (``m3p solvers`` lists them); a quadratic objective on a MILP-only solver goes through the
    ``milp+qp`` strategy. `time_limit` is in seconds, 60 when not given
    (``backends.solve.DEFAULT_TIME_LIMIT``); ``"none"`` lifts it.
    """
    time_limit = resolve_time_limit(time_limit)
    s = current()
    cons = _flatten(constraints)
    used = {v.id for c in cons for v in c.variables()}
    obj, l1, extra, term_names = _objective(s, objective, used)
    problem = cp.Problem(obj, cons + extra)
    be = get_backend("cvxpy")
    caps, _ = be.require(solver)
    mixed = problem.is_mixed_integer()
    quadratic = not problem.objective.args[0].is_affine()
    t0 = time.perf_counter()
    if not problem.variables():
        raise HandbookError("solve_problem: the constraints and objective have no variables")
    try:
        flat = flat_problem(s, cons + extra, obj if term_names is None else None, term_names)
    except NotFlat:
        flat = None
    if flat is not None:
        return _solve_flat(s, flat, caps, solver, time_limit, verbose, var_dict, t0)
    if mixed and not caps.milp:
        raise SolverError(f"solver {solver!r} cannot solve problems with integer variables")
    if quadratic and mixed and not caps.miqp:
        if not caps.qp and "CLARABEL" not in cp.installed_solvers():
            raise SolverError(
                f"solver {solver!r} solves no MIQP, and milp+qp needs a QP solver for its "
                "second stage (Clarabel, which ships with CVXPY, is missing)"
            )
        info = _milp_qp(problem, l1, caps.layer_name, time_limit, verbose)
        strategy = "milp+qp"
    else:
        if quadratic and not caps.qp:
            raise SolverError(f"solver {solver!r} cannot solve a quadratic objective")
        cvx = _run(problem, caps.layer_name, time_limit, verbose)
        st = _status(cvx, time_limit is not None)
        info = {"status": st, "message": f"CVXPY status {cvx}", "bound": None}
        strategy = "native"
    status: Status = info["status"]
    cost = None
    if status.has_solution:
        for v in problem.variables():
            if _integral(v) and v.value is not None:
                v.value = np.rint(np.asarray(v.value, float))
        cost = float(problem.objective.value)
    else:
        for v in problem.variables():
            v.value = None
    s.solves.append(
        {
            "status": status.value,
            "cost": cost,
            "bound": info["bound"],
            "strategy": strategy,
            "solver": caps.solver,
            "message": info["message"],
            "time_s": time.perf_counter() - t0,
            "num_variables": sum(v.size for v in problem.variables()),
            "num_constraints": len(problem.constraints),
            "model": "cvxpy",
        }
    )
    s.open_agents.clear()
    solution = {k: _values(v) for k, v in (var_dict or {}).items()}
    return status.value, cost, solution

"""The one entry point, :func:`solve`: refusals, strategies and statuses, the same for every backend.

MIQP strategies (``miqp=``):

* ``"native"``: the solver takes the MIQP itself (SCIP, Gurobi).
* ``"milp+qp"``: for MILP-only solvers (HiGHS solves MILP and continuous QP, not MIQP).
  1. Solve :meth:`FlatModel.linearized` (each ``w*||Ax-b||^2`` becomes ``w*||Ax-b||_1``) as a MILP.
  2. Fix the binary/integer columns to that assignment and solve the remaining convex QP: the
     exact optimum *for that assignment*; this is the reported ``x`` and ``objective``.
  3. Solve the continuous relaxation of the MIQP: its optimum is a valid bound, hence ``gap``.
  The status is FEASIBLE (the assignment may be suboptimal for the MIQP), OPTIMAL only when the
  relaxation bound closes the gap to ``1e-6``.
  With a time limit, stage 1 gets ``FIRST_STAGE_SHARE`` of it. If it ends without any
  assignment (the L1 objective's relaxation bound is often 0, and on hard missions, circles
  among them, the search then finds no incumbent at all), the rest of the time goes to the
  feasibility problem (no objective), which finds an assignment far sooner; stage 2 then
  optimizes the trajectory for it, and the message says so. Where the caller passes ``hints``
  (partial assignments such as the compiler's routes through the safe regions), the
  feasibility problem with each hint's columns fixed is tried first, each with at most
  ``HINT_SHARE`` of the time left, before the whole feasibility problem.
  The two QP stages go to ``qp_solver``: ``"auto"`` takes Clarabel (an interior-point solver
  that ships with CVXPY) where it is installed, handed the arrays directly (the ``direct``
  backend: no CVXPY canonicalization, which took most of a trajectory QP's time), else the
  MILP solver itself; measured on a 4,000-column trajectory QP, Clarabel took 0.09 s where
  HiGHS's active-set QP took 15 s.
  ``qp_solver="highs"`` (or ``"pyomo/highs"``) keeps every stage on one solver.
* ``"auto"``: native when the solver can, else ``milp+qp``.

A native solve that stops at a limit without a solution tries the ``hints`` the same way, on
the model itself; a solution found so is reported FEASIBLE without a bound.

Searches (``search=``), given ``hints``:

* ``"full"``: the search above; the hints only where it finds nothing.
* ``"hint"``: the hints in turn, each completed (its columns fixed, the rest solved with the
  strategy above) until one gives a solution; the next hint then gets one try to improve on it,
  started from it (a MIP start) for as long as the first took (``IMPROVE_RATIO``, at least
  ``IMPROVE_FLOOR_S``). The better of the two is the answer, FEASIBLE (optimal for its
  assignment, not proved for the model). A route fixes every region binary of a UAV, so its
  completion is a convex QP solved in a fraction of a second; its corridor, the next hint, is a
  small MIP. The full search runs only where no hint completes.
* ``"hint+full"``: the hints' plan first, as for ``"hint"``; then the full search,
  started from it (a MIP start where the backend takes one), for as long as the completion
  took (``IMPROVE_RATIO``, at least ``IMPROVE_FLOOR_S``) up to ``improve_time`` seconds, or
  all that is left where ``improve_time`` is None. Its answer replaces the completion only
  where its objective is as good or better.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Collection, Sequence

import numpy as np

from m3pdsl.backends.base import Backend, Outcome, RawSolve, SolveOptions
from m3pdsl.backends.capabilities import (
    GUROBI_RESTRICTED,
    Availability,
    AvailabilityReport,
    SolverCapabilities,
)
from m3pdsl.backends.registry import backend_names, get_backend
from m3pdsl.backends.result import LicenseLimitError, SolverError, SolveResult, Status, relative_gap
from m3pdsl.model import FlatModel, ProblemClass

MIQP_STRATEGIES = ("auto", "native", "milp+qp")
SEARCHES = ("full", "hint", "hint+full")
MILP_QP_MESSAGE = "MIQP solved as MILP counterpart + fixed-assignment QP"
OPTIMALITY_TOLERANCE = 1e-6
FIRST_STAGE_SHARE = 0.5


def solve(
    model: FlatModel,
    backend: str = "cvxpy",
    solver: str = "highs",
    time_limit: float | None = None,
    gap: float | None = None,
    threads: int | None = None,
    verbose: bool = False,
    miqp: str = "auto",
    qp_solver: str = "auto",
    hints: Sequence[tuple[np.ndarray, np.ndarray]] = (),
    search: str = "full",
    improve_time: float | None = None,
    start: np.ndarray | None = None,
) -> SolveResult:
    """Solve a flat model with ``solver`` through ``backend``.

    ``miqp`` picks the MIQP strategy and ``qp_solver`` the solver of its QP stages
    (``"auto"``, ``"<solver>"`` of the same backend, or ``"<backend>/<solver>"``); both are
    described in this module's docstring. ``hints`` are partial assignments (columns, values),
    such as the compiler's routes (`Lowered.hints`), tried in turn when the search stops at a
    limit without a solution (see the module docstring); ``search`` says whether they are tried
    first (``"hint"``, ``"hint+full"`` with ``improve_time`` for the full search after).
    ``start`` is a MIP start, a point of ``model`` (for milp+qp, its MILP stage starts from the
    counterpart's point, `FlatModel.linearized_point`); backends that cannot take one
    (CVXPY's, Pyomo's) ignore it, the ``direct`` backend's HiGHS takes it.

    Raises :class:`SolverError` for a request that cannot be served (unknown or missing solver,
    a problem class or option the solver lacks, a model over Gurobi's size-limited license as
    :class:`LicenseLimitError`); every solver outcome, good or bad, comes back as a
    :class:`SolveResult`.
    """
    if time_limit is not None and not time_limit > 0:
        raise ValueError(f"time_limit must be positive seconds, got {time_limit!r}")
    if gap is not None and not gap >= 0:
        raise ValueError(f"gap must be a nonnegative relative gap, got {gap!r}")
    if threads is not None and threads < 1:
        raise ValueError(f"threads must be at least 1, got {threads!r}")
    if miqp not in MIQP_STRATEGIES:
        raise ValueError(f"unknown MIQP strategy {miqp!r}; use one of {', '.join(MIQP_STRATEGIES)}")
    if search not in SEARCHES:
        raise ValueError(f"unknown search {search!r}; use one of {', '.join(SEARCHES)}")
    if search != "full" and hints and model.has_integers:
        return _solve_hint_first(
            model,
            hints,
            search,
            improve_time,
            dict(
                backend=backend,
                solver=solver,
                time_limit=time_limit,
                gap=gap,
                threads=threads,
                verbose=verbose,
                miqp=miqp,
                qp_solver=qp_solver,
            ),
        )
    if model.num_vars == 0:
        raise SolverError(f"model {model.name!r} has no variables; nothing to solve")
    model.check_convex()

    be = get_backend(backend)
    caps, report = be.require(solver)
    if model.has_integers and _integers_all_fixed(model):
        # every integer column pinned (a route's assignment with nothing else left to choose):
        # the continuous problem, one solve (a QP on the QP stages' solver) instead of a MILP,
        # its QP and a relaxation
        cont = model.relaxed()
        qb, qc = be, caps
        if cont.problem_class() is ProblemClass.QP:
            qb, qc = _qp_stage_solver(be, caps, qp_solver, time_limit is not None)
        res = solve(
            cont,
            backend=qb.name,
            solver=qc.solver,
            time_limit=time_limit,
            gap=gap,
            threads=threads if qc.threads else None,
            verbose=verbose,
        )
        res.model = model
        res.message = "every integer column fixed: solved as a continuous problem; " + res.message
        return res
    pclass = model.problem_class()
    strategy = _strategy(be, caps, pclass, miqp)
    _check_options(be, caps, pclass, time_limit, gap, threads)
    options = SolveOptions(time_limit, gap, threads, verbose)
    if start is not None and model.has_integers:
        start = np.asarray(start, float)
        if start.shape != (model.num_vars,) or model.violation(start).worst > INCUMBENT_TOL:
            start = None  # not a point of the model: no start
    else:
        start = None

    trivial = _empty_infeasible_row(model)
    if trivial is not None:
        return SolveResult(
            status=Status.INFEASIBLE,
            objective=None,
            bound=None,
            gap=None,
            x=None,
            solve_time_s=0.0,
            solver=solver,
            backend=backend,
            message=f"row {trivial} has no variables and its bounds exclude 0",
            strategy=strategy,
            model=model,
        )
    if strategy == "native":
        _check_license(model, caps, report)
        started = time.perf_counter()
        raw = _run(be, model, caps, dataclasses.replace(options, start=start))
        if raw.x is None and raw.outcome in (Outcome.TIME_LIMIT, Outcome.OTHER_LIMIT) and hints:
            found, spent, note = _search_hints(be, caps, model, hints, options, started)
            stopped = _finish(model, raw, caps, options).message
            raw = dataclasses.replace(
                found or raw, solve_time_s=raw.solve_time_s + spent, bound=None
            )
            res = _finish(model, raw, caps, options)
            if found is not None:
                res.status = Status.FEASIBLE
                res.gap = None
            res.message = f"{stopped}; {note}" + (
                f" ({caps.solver} status {found.solver_status})" if found is not None else ""
            )
            return res
        return _finish(model, raw, caps, options)
    qp_be, qp_caps = _qp_stage_solver(be, caps, qp_solver, time_limit is not None)
    lin = model.linearized()
    _check_license(lin, caps, report)
    lin_start = None if start is None else model.linearized_point(start)
    return _solve_milp_qp(be, caps, model, lin, options, qp_be, qp_caps, hints, lin_start)


HINT_SHARE = 0.5  # of the time left, the most one hint's search may take
IMPROVE_RATIO = 1.0  # under "hint+full" with improve_time: the full search's time per hint time
IMPROVE_FLOOR_S = 0.1  # ... and never less than this


def _solve_hint_first(
    model: FlatModel,
    hints: Sequence[tuple[np.ndarray, np.ndarray]],
    search: str,
    improve_time: float | None,
    kw: dict,
) -> SolveResult:
    """The ``"hint"`` and ``"hint+full"`` searches (see the module docstring)."""
    started = time.perf_counter()
    limit = kw["time_limit"]
    found, notes = None, []
    sign = -1.0 if model.sense == "maximize" else 1.0
    for k, (cols, vals) in enumerate(hints):
        left = time_left(limit, started, 0.0)
        if left is not None and left <= 0.05 * limit:
            break
        share = None if left is None else HINT_SHARE * left
        if found is not None:
            # a plan in hand: this hint may improve on it, from it, for as long as it took
            took = time.perf_counter() - started
            budget = max(IMPROVE_FLOOR_S, IMPROVE_RATIO * took)
            share = budget if share is None else min(share, budget)
        sub = model.with_columns_fixed(cols, vals)
        start = None
        if found is not None and sub.violation(found.x).worst <= INCUMBENT_TOL:
            start = found.x
        part = solve(sub, **{**kw, "time_limit": share}, start=start)
        label = f"hint {k + 1} of {len(hints)} (from the compiler's routes)"
        if part.x is None or model.violation(part.x).worst > INCUMBENT_TOL:
            notes.append(f"{label} did not complete ({part.status.value})")
            if found is not None:
                break  # the try to improve on the plan in hand found nothing
            continue
        better = found is None or sign * (part.objective - found.objective) < -(
            OPTIMALITY_TOLERANCE * max(1.0, abs(found.objective))
        )
        if found is None:
            notes.append(
                f"{label} completed in {time.perf_counter() - started:.3g} s "
                f"({part.status.value} for that assignment)"
            )
        else:
            notes.append(f"{label} {'improved on it' if better else 'did not improve on it'}")
        improving = found is not None
        if better:
            found = part
        if improving:
            break  # a plan and one try to improve on it: the rest is the full search's
    spent = time.perf_counter() - started

    def as_feasible(res: SolveResult, extra: str) -> SolveResult:
        res.model = model
        res.status = Status.FEASIBLE
        res.bound, res.gap = None, None
        res.objective = model.objective_value(res.x)
        res.wall_time_s = time.perf_counter() - started
        res.solve_time_s = spent if res is found else res.solve_time_s
        res.message = "; ".join(p for p in (*notes, extra, res.message) if p)
        return res

    if found is not None and search == "hint":
        return as_feasible(found, "the assignment's trajectory, not proved for the model")
    left = time_left(limit, started, 0.05)
    full_limit = left
    if found is not None and improve_time is not None:
        # as long as the hint took, within [IMPROVE_FLOOR_S, improve_time]: a search worth
        # having where the first plan came quickly, never one that dwarfs it
        budget = min(improve_time, max(IMPROVE_FLOOR_S, IMPROVE_RATIO * spent))
        full_limit = budget if left is None else min(left, budget)
    if found is not None and full_limit is not None and full_limit < 0.05:
        return as_feasible(found, "no time left to improve it")
    full = solve(
        model,
        **{**kw, "time_limit": full_limit},
        hints=hints,
        search="full",
        start=None if found is None else found.x,
    )
    full.wall_time_s = time.perf_counter() - started
    if found is None:
        full.message = "; ".join((*notes, full.message))
        return full
    sign = -1.0 if model.sense == "maximize" else 1.0
    took = "" if full_limit is None else f"{full_limit:.3g} s, "
    if (
        full.x is not None
        and full.objective is not None
        and sign * (full.objective - found.objective)
        <= OPTIMALITY_TOLERANCE * max(1.0, abs(found.objective))
    ):
        full.message = "; ".join(
            (
                *notes,
                f"the full search ({took}{full.status.value}) gave the plan, as good or better",
                full.message,
            )
        )
        return full
    why = f"the full search ({took}{full.status.value}) did not improve on it"
    res = as_feasible(found, why)
    if full.bound is not None:
        res.bound = full.bound
        res.gap = relative_gap(res.objective, res.bound)
        if res.gap is not None and res.gap <= OPTIMALITY_TOLERANCE:
            res.status = Status.OPTIMAL
    return res


def _search_hints(
    be: Backend,
    caps: SolverCapabilities,
    model: FlatModel,
    hints: Sequence[tuple[np.ndarray, np.ndarray]],
    options: SolveOptions,
    started: float,
) -> tuple[RawSolve | None, float, str]:
    """Search `model` with each hint's columns fixed, in turn, until one gives a solution of
    `model`: (that run or None, solve time spent, which hint gave it, for the message)."""
    spent = 0.0
    for k, (cols, vals) in enumerate(hints):
        left = time_left(options.time_limit, started, 0.05)
        share = PROBE_TIME_S if left is None else max(HINT_SHARE * left, 0.05 * options.time_limit)
        run = _run(
            be,
            model.with_columns_fixed(cols, vals),
            caps,
            dataclasses.replace(options, time_limit=share),
        )
        spent += run.solve_time_s
        if run.x is not None and model.violation(run.x[: model.num_vars]).worst <= INCUMBENT_TOL:
            return run, spent, f"hint {k + 1} of {len(hints)} (from the compiler's routes) gave one"
    return None, spent, f"none of the {len(hints)} hints gave one"


def _qp_stage_solver(
    be: Backend, caps: SolverCapabilities, qp_solver: str, timed: bool
) -> tuple[Backend, SolverCapabilities]:
    """The (backend, solver) for the QP stages of milp+qp."""
    if qp_solver == "auto":
        for name, solver in (("direct", "clarabel"), (be.name, "clarabel"), ("cvxpy", "clarabel")):
            other = get_backend(name)
            if solver in [c.solver for c in other.known_solvers()] and other.availability(solver):
                c = other.capabilities(solver)
                if c.qp and (c.time_limit or not timed):
                    return other, c
        return be, caps
    name, _, solver = qp_solver.rpartition("/")
    other = get_backend(name or be.name)
    c, _ = other.require(solver)
    if not c.qp:
        raise SolverError(
            f"qp_solver {qp_solver!r} cannot solve QP problems; {_who_can(other, ProblemClass.QP)}"
        )
    if timed and not c.time_limit:
        raise SolverError(f"qp_solver {qp_solver!r} has no time-limit option")
    return other, c


def _strategy(be: Backend, caps: SolverCapabilities, pclass: ProblemClass, miqp: str) -> str:
    if pclass is not ProblemClass.MIQP:
        if not caps.supports(pclass):
            raise SolverError(
                f"solver {caps.solver!r} ({be.name}) cannot solve {pclass.value} problems; "
                f"{_who_can(be, pclass)}"
            )
        return "native"
    if miqp == "native" or (miqp == "auto" and caps.miqp):
        if not caps.miqp:
            raise SolverError(
                f"solver {caps.solver!r} ({be.name}) does not solve MIQP natively; use "
                f"miqp='milp+qp' or {_who_can(be, ProblemClass.MIQP)}"
            )
        return "native"
    if not caps.miqp_via_milp_qp:
        raise SolverError(
            f"solver {caps.solver!r} ({be.name}) can neither solve MIQP natively nor serve the "
            f"milp+qp strategy (it needs MILP and QP); {_who_can(be, ProblemClass.MIQP)}"
        )
    return "milp+qp"


def _who_can(be: Backend, pclass: ProblemClass, attr: str | None = None) -> str:
    def ok(c: SolverCapabilities) -> bool:
        return getattr(c, attr) if attr else c.supports(pclass)

    here = [c.solver for c in be.known_solvers() if ok(c) and be.availability(c.solver)]
    text = f"installed {be.name} solvers that can: {', '.join(here) or 'none'}"
    others = []
    for name in backend_names():
        if name == be.name:
            continue
        other = get_backend(name)
        others += [
            f"{name}/{c.solver}"
            for c in other.known_solvers()
            if ok(c) and other.availability(c.solver)
        ]
    if others:
        text += f" (other backends: {', '.join(others)})"
    return text


def _check_options(
    be: Backend,
    caps: SolverCapabilities,
    pclass: ProblemClass,
    time_limit: float | None,
    gap: float | None,
    threads: int | None,
) -> None:
    if time_limit is not None and not caps.time_limit:
        raise SolverError(
            f"solver {caps.solver!r} ({be.name}) has no time-limit option, so time_limit="
            f"{time_limit} cannot be honoured; {_who_can(be, pclass, 'time_limit')}"
        )
    if gap is not None and pclass.has_integers and not caps.gap:
        raise SolverError(
            f"solver {caps.solver!r} ({be.name}) has no relative-gap option; "
            f"{_who_can(be, pclass, 'gap')}"
        )
    if threads is not None and threads > 1 and not caps.threads:
        raise SolverError(
            f"solver {caps.solver!r} ({be.name}) has no thread setting; "
            f"{_who_can(be, pclass, 'threads')}"
        )


def _check_license(model: FlatModel, caps: SolverCapabilities, report: AvailabilityReport) -> None:
    if caps.module != "gurobipy" or report.availability is not Availability.LICENSE_LIMITED:
        return
    s = model.stats()
    if GUROBI_RESTRICTED.exceeded(s.num_vars, s.num_rows, model.has_quadratic):
        raise LicenseLimitError(GUROBI_RESTRICTED.message(s.num_vars, s.num_rows))


def _integers_all_fixed(model: FlatModel) -> bool:
    """Whether every binary and integer column has one integer value within its bounds."""
    ints = model.integrality()
    lb, ub = model.column_bounds()
    lo, hi = np.ceil(lb[ints] - 1e-9), np.floor(ub[ints] + 1e-9)
    return bool(np.all(lo == hi))


def _empty_infeasible_row(model: FlatModel) -> str | None:
    for blk in model.constraint_blocks:
        empty = np.diff(blk.A.indptr) == 0
        bad = empty & ((blk.lb > 0) | (blk.ub < 0))
        if bad.any():
            return f"{blk.name!r}[{int(np.flatnonzero(bad)[0])}]"
    return None


def _finish(
    model: FlatModel,
    raw: RawSolve,
    caps: SolverCapabilities,
    options: SolveOptions,
) -> SolveResult:
    """Turn one solver run into a result: status from the outcome and whether a point exists."""
    x = raw.x
    o = raw.outcome
    if o is Outcome.OPTIMAL:
        status = Status.OPTIMAL if x is not None else Status.ERROR
        why = "" if x is not None else "the solver reported optimal but returned no solution"
    elif o in (Outcome.TIME_LIMIT, Outcome.OTHER_LIMIT):
        if x is not None:
            status = Status.FEASIBLE
            why = (
                f"time limit of {options.time_limit:.4g} s reached with a solution"
                if o is Outcome.TIME_LIMIT
                else "a solver limit was reached with a solution"
            )
        elif o is Outcome.TIME_LIMIT:
            status, why = (
                Status.TIME_LIMIT,
                f"time limit of {options.time_limit:.4g} s reached, no solution",
            )
        else:
            status, why = Status.ERROR, "a solver limit was reached without a solution"
    elif o is Outcome.INFEASIBLE:
        status, why, x = Status.INFEASIBLE, "infeasible", None
    elif o is Outcome.UNBOUNDED:
        status, why, x = Status.UNBOUNDED, "unbounded", None
    elif o is Outcome.INFEASIBLE_OR_UNBOUNDED:
        status, why, x = Status.ERROR, "infeasible or unbounded, and the check could not tell", None
    else:
        status, why, x = Status.ERROR, "the solver failed", None
    objective = model.objective_value(x) if x is not None else None
    if model.has_integers:
        bound = raw.bound if x is not None else None
    else:
        bound = objective if status is Status.OPTIMAL else None
    overran = ""
    if options.time_limit is not None and raw.solve_time_s > 1.2 * options.time_limit + 1.0:
        overran = (
            f"the solver overran its time limit ({raw.solve_time_s:.1f} s for "
            f"{options.time_limit} s)"
        )
    parts = [
        p
        for p in (
            why,
            overran,
            f"{caps.solver} status {raw.solver_status}" if raw.solver_status else "",
            raw.detail,
        )
        if p
    ]
    return SolveResult(
        status=status,
        objective=objective,
        bound=bound,
        gap=relative_gap(objective, bound),
        x=x,
        solve_time_s=raw.solve_time_s,
        solver=caps.solver,
        backend=caps.backend,
        message="; ".join(parts),
        wall_time_s=raw.wall_time_s,
        model=model,
    )


INCUMBENT_TOL = 1e-5


def _run(
    be: Backend, model: FlatModel, caps: SolverCapabilities, options: SolveOptions
) -> RawSolve:
    """One solver run; an 'infeasible or unbounded' answer is settled by a feasibility solve."""
    raw = be.solve_model(model, caps.solver, options)
    if (
        raw.x is not None
        and raw.outcome in (Outcome.TIME_LIMIT, Outcome.OTHER_LIMIT)
        and model.violation(raw.x[: model.num_vars]).worst > INCUMBENT_TOL
    ):
        # a limit hit before any incumbent: some layers still hand back a point (CVXPY + HiGHS
        # gave all zeros); it is not a solution
        raw = dataclasses.replace(
            raw,
            x=None,
            detail=(raw.detail + "; " if raw.detail else "")
            + "the point returned at the limit violates the model: no solution",
        )
    if raw.outcome is not Outcome.INFEASIBLE_OR_UNBOUNDED:
        return raw
    feas = be.solve_model(model.without_objective(), caps.solver, options)
    total = dataclasses.replace(
        raw,
        solve_time_s=raw.solve_time_s + feas.solve_time_s,
        wall_time_s=raw.wall_time_s + feas.wall_time_s,
    )
    if feas.outcome is Outcome.INFEASIBLE:
        return dataclasses.replace(
            total,
            outcome=Outcome.INFEASIBLE,
            x=None,
            detail="infeasible or unbounded; the feasibility problem is infeasible",
        )
    if feas.x is not None and feas.outcome in (
        Outcome.OPTIMAL,
        Outcome.TIME_LIMIT,
        Outcome.OTHER_LIMIT,
    ):
        return dataclasses.replace(
            total,
            outcome=Outcome.UNBOUNDED,
            x=None,
            detail="infeasible or unbounded; the feasibility problem has a solution",
        )
    return total


PROBE_TIME_S = 10.0  # a check of part of the rows, where no time limit is given
HAND_PROBE_SHARE = 0.25  # the share of a solve's time limit its hands-alone checks may take


def rows_infeasible(
    model: FlatModel,
    keep,
    backend: str = "cvxpy",
    solver: str = "highs",
    time_limit: float | None = None,
) -> bool:
    """Whether the constraint blocks ``keep`` accepts (a predicate on block names) have no
    solution on their own: the feasibility problem :meth:`FlatModel.restricted`. When they have
    none, ``model`` has none either (a subset of its rows, the same bounds and integrality), so
    True proves ``model`` infeasible; False says nothing (feasible, or the time ran out)."""
    res = solve(model.restricted(keep), backend=backend, solver=solver, time_limit=time_limit)
    return res.status is Status.INFEASIBLE


def first_hand_infeasible(
    model: FlatModel,
    hands: Sequence[Collection[str]],
    backend: str = "cvxpy",
    solver: str = "highs",
    time_limit: float | None = None,
) -> int | None:
    """The hands-alone check of a model where hands share the MIP with other agents: each
    hand's grasp blocks (`hands`, one collection of block names each) go to `rows_infeasible`,
    together within `HAND_PROBE_SHARE` of `time_limit` (`PROBE_TIME_S` each without one).
    Returns the index of the first hand whose grasp has no solution (which proves `model`
    infeasible), or None."""
    if not hands:
        return None
    share = HAND_PROBE_SHARE / len(hands)
    limit = PROBE_TIME_S if time_limit is None else share * time_limit
    for i, names in enumerate(hands):
        if names and rows_infeasible(model, set(names).__contains__, backend, solver, limit):
            return i
    return None


DEFAULT_TIME_LIMIT = 60.0
"""Seconds a mission's solve (`pipeline.solve_mission`, `m3p solve`) or a program's
`solve_problem` may take when nobody says; `"none"` (or infinity) lifts it."""


def resolve_time_limit(value: float | str | None) -> float | None:
    """Seconds to run under: `value`, or `DEFAULT_TIME_LIMIT` for None; None (no limit) for
    `"none"` or infinity."""
    if value is None:
        return DEFAULT_TIME_LIMIT
    if isinstance(value, str):
        if value.strip().lower() == "none":
            return None
        raise ValueError(f"time_limit must be seconds or 'none', got {value!r}")
    if math.isinf(value):
        return None
    return float(value)


def time_left(time_limit: float | None, started: float, floor: float) -> float | None:
    """What is left of `time_limit` since `started` (`time.perf_counter()`), never less than
    `floor` times the limit; None without a limit."""
    if time_limit is None:
        return None
    return max(time_limit - (time.perf_counter() - started), floor * time_limit)


def _remaining(options: SolveOptions, started: float, floor: float) -> SolveOptions:
    if options.time_limit is None:
        return options
    return dataclasses.replace(options, time_limit=time_left(options.time_limit, started, floor))


def _solve_milp_qp(
    be: Backend,
    caps: SolverCapabilities,
    model: FlatModel,
    lin: FlatModel,
    options: SolveOptions,
    qp_be: Backend,
    qp_caps: SolverCapabilities,
    hints: Sequence[tuple[np.ndarray, np.ndarray]] = (),
    lin_start: np.ndarray | None = None,
) -> SolveResult:
    """The milp+qp strategy (see the module docstring); ``lin`` is ``model.linearized()``,
    ``lin_start`` a MIP start of it."""
    started = time.perf_counter()
    qp_options = options if qp_caps.threads else dataclasses.replace(options, threads=None)
    first = dataclasses.replace(options, start=lin_start)
    if options.time_limit is not None:
        first = dataclasses.replace(first, time_limit=FIRST_STAGE_SHARE * options.time_limit)
    milp = _run(be, lin, caps, first)
    solve_time = milp.solve_time_s
    fallback = None
    if milp.x is None and milp.outcome in (Outcome.TIME_LIMIT, Outcome.OTHER_LIMIT):
        waited = time.perf_counter() - started
        found, spent, note = (None, 0.0, "")
        if hints:
            found, spent, note = _search_hints(
                be, caps, lin.without_objective(), hints, options, started
            )
            solve_time += spent
        if found is not None:
            milp = dataclasses.replace(found, outcome=Outcome.TIME_LIMIT)
            fallback = f"the MILP counterpart found no assignment in {waited:.3g} s; {note}"
        else:
            search = _run(be, lin.without_objective(), caps, _remaining(options, started, 0.1))
            solve_time += search.solve_time_s
            if search.x is not None and search.outcome is Outcome.OPTIMAL:
                milp = dataclasses.replace(search, outcome=Outcome.TIME_LIMIT)
                fallback = (
                    f"the MILP counterpart found no assignment in {waited:.3g} s; a feasibility "
                    "search found one"
                )

    def done(res: SolveResult, extra: str = "") -> SolveResult:
        res.strategy = "milp+qp"
        res.solve_time_s = solve_time
        res.wall_time_s = time.perf_counter() - started
        res.model = model
        res.message = f"{MILP_QP_MESSAGE}: " + "; ".join(p for p in (extra, res.message) if p)
        return res

    if milp.outcome is Outcome.UNBOUNDED:
        res = _finish(lin, milp, caps, options)
        res.status = Status.ERROR
        return done(
            res,
            "the MILP counterpart (L1 objective) is unbounded, which does not settle the "
            "MIQP; use a native MIQP solver (scip, gurobi)",
        )
    if milp.x is None or milp.outcome not in (
        Outcome.OPTIMAL,
        Outcome.TIME_LIMIT,
        Outcome.OTHER_LIMIT,
    ):
        return done(_finish(lin, milp, caps, options), "MILP stage")
    x_milp = milp.x[: model.num_vars]

    fixed = model.with_integers_fixed(x_milp)
    qp = _run(qp_be, fixed, qp_caps, _remaining(qp_options, started, 0.1))
    solve_time += qp.solve_time_s
    notes = [
        f"MILP {caps.solver} status {milp.solver_status}",
        f"QP stages by {qp_be.name}/{qp_caps.solver}",
    ]
    if qp.outcome is Outcome.OPTIMAL and qp.x is not None:
        x = qp.x
        notes.append("fixed-assignment QP optimal")
    else:
        x = x_milp
        notes.append(
            f"fixed-assignment QP not solved ({qp.outcome.value}, {qp.solver_status}); "
            "reporting the MILP point"
        )
    objective = model.objective_value(x)

    bound = None
    if options.time_limit is None or time.perf_counter() - started < options.time_limit:
        relax = _run(qp_be, model.relaxed(), qp_caps, _remaining(qp_options, started, 0.0))
        solve_time += relax.solve_time_s
        if relax.outcome is Outcome.OPTIMAL and relax.x is not None:
            bound = model.objective_value(relax.x)
            notes.append("bound from the continuous relaxation")
    gap = relative_gap(objective, bound)
    status = Status.FEASIBLE
    if gap is not None and abs(objective - bound) <= OPTIMALITY_TOLERANCE * max(
        1.0, abs(objective)
    ):
        status = Status.OPTIMAL
        notes.append("the relaxation bound proves the assignment optimal")
    if fallback is not None:
        notes.append(fallback)
    elif milp.outcome is not Outcome.OPTIMAL:
        notes.append("the MILP stage stopped at a limit")
    res = SolveResult(
        status=status,
        objective=objective,
        bound=bound,
        gap=gap,
        x=x,
        solve_time_s=solve_time,
        solver=caps.solver,
        backend=caps.backend,
        message="",
        strategy="milp+qp",
        wall_time_s=0.0,
        model=model,
    )
    return done(res, "; ".join(notes))

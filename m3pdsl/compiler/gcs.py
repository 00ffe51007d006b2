"""A UAV's region route by a shortest path in a graph of convex sets (Drake's
`GraphOfConvexSets`, Marcucci et al.) over the product graph of `compiler.route`.

`route.shortest_route` measures a route by a polyline through fixed portal points: a heuristic
that can miss a route whose curve would be shorter through other points of the same overlaps.
Here every state of the product graph (region, progress of every instruction) is a vertex whose
convex set is the control points of one Bezier segment of degree `order` inside the state's
region; an edge (a move the instructions allow) joins the last control point of one segment to
the first of the next (C0) and, from degree 2, their end differences (C1: the segments share a
velocity, all of unit duration). The cost of a vertex is its control polygon's length (the sum
of the L2 norms of its control-point differences, an upper bound on the segment's arc length),
plus a small constant per visit (`VISIT_SHARE`) and an optional small quadratic on the second
differences (`smooth`). The start and the goal are Point vertices.

Under a length cost C1 constrains nothing that matters: a curve may stop at each joint (its
end control points equal), so every order gives the shortest polyline through the route's
regions and, on the benchmark's missions (`benchmarks/gcs_route.py`), the same routes, where
degree 1 solves five to seven times faster than degree 3 with C1.

The convex relaxation is solved once (Clarabel, never MOSEK, which is installed but unlicensed),
then up to `rounded_paths` paths are drawn from its edge flows (`SamplePaths`) and each is
solved as a convex restriction, with any routes the caller gives (`candidates`); the cheapest
gives the route, one region per state on the path.
Like `route.shortest_route` it is a heuristic for the MIP, never a proof; every route it returns
is a path of the product graph, so it meets the instructions as the MIP's rows count them.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from m3pdsl.compiler import route

MAX_GCS_STATES = 3000  # beyond this many product states the caller keeps the Dijkstra route
# ... or this many moves: the relaxation's size goes with the edges, and Clarabel's factorization
# worse (a 3D graph of 1474 edges: 45 s at degree 1; at degree 3 with C1, 30 s an iteration)
MAX_GCS_EDGES = 1000
# the cost of a visit, as a share of the start-goal distance (`visit_cost` None): length alone
# costs nothing for an extra visit where regions overlap (a segment may be short), and each visit
# is one more segment of the MIP
VISIT_SHARE = 0.01
_CONTAIN_TOL = 1e-7


def _quiet_drake() -> None:
    """Drake logs an INFO line per GCS solve; a route search is one step of a solve, not news."""
    import logging

    import pydrake.geometry.optimization  # noqa: F401  (its import sets the drake logger's level)

    logging.getLogger("drake").setLevel(logging.WARNING)


@dataclass
class GcsRoute:
    """A route GCS chose, with the curve it found along it."""

    route: list[int]  # the region of each visit
    length: float  # the curve's length by its control polygons (sum over its segments)
    time_s: float  # wall time of the whole call: product graph, building, relaxation, rounding
    relaxation_cost: float  # the convex relaxation's optimum (a lower bound on any path's cost)
    rounded_cost: float  # the cost of the chosen rounded path's convex restriction
    control_points: np.ndarray  # (len(route), order + 1, dim): one Bezier segment per visit
    states: int = 0  # size of the product graph GCS searched
    edges: int = 0
    from_candidate: bool = False  # the route is one of the caller's `candidates`, not a rounding

    @property
    def gap(self) -> float:
        """How far the rounded path's cost lies above the relaxation's (0: proved optimal)."""
        if not np.isfinite(self.relaxation_cost) or self.relaxation_cost <= 0:
            return float("nan")
        return self.rounded_cost / self.relaxation_cost - 1.0


def _difference(order: int, dim: int, k: int) -> np.ndarray:
    """The matrix taking a vertex's stacked control points to x[k+1] - x[k]."""
    D = np.zeros((dim, (order + 1) * dim))
    D[:, k * dim : (k + 1) * dim] = -np.eye(dim)
    D[:, (k + 1) * dim : (k + 2) * dim] = np.eye(dim)
    return D


def gcs_route(
    regions: Sequence,
    touch: np.ndarray,
    starts: Sequence[int],
    goals: Sequence[int],
    instructions: Sequence[Sequence[route.Style]],
    start=None,
    goal=None,
    time_limit: float | None = None,
    order: int = 3,
    *,
    continuity: int = 1,
    smooth: float = 0.0,
    visit_cost: float | None = None,
    rounded_paths: int = 5,
    candidates: Sequence[Sequence[int]] = (),
    preprocessing: bool = False,
    tolerance: float | None = 1e-6,
    max_states: int = MAX_GCS_STATES,
    max_edges: int = MAX_GCS_EDGES,
) -> GcsRoute | None:
    """The region route of the shortest curve GCS finds from `start` to `goal` through the
    product graph of `route.product_graph(touch, starts, goals, instructions)`, one Bezier
    segment of degree `order` per visit. None when the start or the goal is free (None), when
    the product graph is empty or has more than `max_states` states or `max_edges` moves, or
    when the solver finds no path (`time_limit`, seconds, bounds the relaxation's solve, which
    Clarabel checks between its iterations, and stops the rounding).

    `continuity` 1 joins the segments C1 (from degree 2), 0 only C0: C1 is what a smooth curve
    needs, and makes the relaxation about four times slower to solve (Clarabel's factorization);
    `order=1` is the shortest polyline through the route's regions in turn (`route_length`)
    and the fastest. `smooth` weighs a quadratic on the control points' second differences;
    `visit_cost` is charged for each visit (None: `VISIT_SHARE` of the start-goal distance), so
    that overlapping regions are not all visited for free. `rounded_paths` paths are drawn from
    the relaxation's flows; `candidates` (region routes, such as `route.shortest_route`'s) are
    solved as restrictions too where they are paths of the graph, so the result is never worse
    than the best of them; `preprocessing` is Drake's (one small program per edge: slower than
    it saves here, since `product_graph` already keeps only the states on some path);
    `tolerance` Clarabel's gap and feasibility tolerances."""
    t0 = time.perf_counter()
    if start is None or goal is None:
        return None
    from pydrake.geometry.optimization import (
        GraphOfConvexSets,
        GraphOfConvexSetsOptions,
        HPolyhedron,
        Point,
    )

    _quiet_drake()
    from pydrake.solvers import (
        Binding,
        ClarabelSolver,
        Constraint,
        Cost,
        L2NormCost,
        LinearCost,
        LinearEqualityConstraint,
        QuadraticCost,
        SolverOptions,
    )

    start, goal = np.asarray(start, float), np.asarray(goal, float)
    dim, K = start.size, order + 1
    # the Point vertices only join states whose region holds them
    starts = [r for r in dict.fromkeys(starts) if regions[r].contains(start, _CONTAIN_TOL)]
    goals = [r for r in dict.fromkeys(goals) if regions[r].contains(goal, _CONTAIN_TOL)]
    if not starts or not goals:
        return None
    graph = route.product_graph(touch, starts, goals, instructions, max_states)
    if graph is None:
        return None
    states, edges, sources, targets = graph
    if not sources or not targets or len(states) > max_states or len(edges) > max_edges:
        return None

    gcs = GraphOfConvexSets()
    source = gcs.AddVertex(Point(start), "source")
    target = gcs.AddVertex(Point(goal), "target")
    sets: dict[int, HPolyhedron] = {}
    for r, _ in states:
        if r not in sets:
            A, b = np.asarray(regions[r].A, float), np.asarray(regions[r].b, float)
            sets[r] = HPolyhedron(np.kron(np.eye(K), A), np.tile(b, K))
    length_costs = [L2NormCost(_difference(order, dim, k), np.zeros(dim)) for k in range(order)]
    smooth_cost = None
    if smooth > 0 and order >= 2:
        S = np.vstack(
            [_difference(order, dim, k + 1) - _difference(order, dim, k) for k in range(order - 1)]
        )
        smooth_cost = QuadraticCost(2 * smooth * S.T @ S, np.zeros(K * dim), 0.0, True)
    if visit_cost is None:
        visit_cost = VISIT_SHARE * float(np.linalg.norm(goal - start))
    visit = LinearCost(np.zeros(K * dim), float(visit_cost)) if visit_cost > 0 else None
    vertices = []
    for i, (r, _) in enumerate(states):
        v = gcs.AddVertex(sets[r], f"s{i}")
        for c in length_costs:
            v.AddCost(Binding[Cost](c, v.x()))
        if visit is not None:
            v.AddCost(Binding[Cost](visit, v.x()))
        if smooth_cost is not None:
            v.AddCost(Binding[Cost](smooth_cost, v.x()))
        vertices.append(v)

    # edge rows on [xu; xv]: C0 (last point of u = first of v) and C1 (equal end differences)
    n = K * dim
    eye = np.eye(dim)

    def block(k: int) -> np.ndarray:  # selects control point k of a vertex
        M = np.zeros((dim, n))
        M[:, k * dim : (k + 1) * dim] = eye
        return M

    rows = [np.hstack([block(order), -block(0)])]
    if order >= 2 and continuity >= 1:
        rows.append(np.hstack([block(order) - block(order - 1), -(block(1) - block(0))]))
    joint = LinearEqualityConstraint(np.vstack(rows), np.zeros(dim * len(rows)))
    enter = LinearEqualityConstraint(np.hstack([eye, -block(0)]), np.zeros(dim))
    leave = LinearEqualityConstraint(np.hstack([block(order), -eye]), np.zeros(dim))

    edge_of: dict[tuple[int, int], object] = {}  # (state, state) -> Edge; -1 source, -2 target

    def add_edge(a: int, b: int, con) -> None:
        u = source if a == -1 else vertices[a]
        v = target if b == -2 else vertices[b]
        e = gcs.AddEdge(u, v)
        e.AddConstraint(Binding[Constraint](con, np.concatenate([e.xu(), e.xv()])))
        edge_of[a, b] = e

    for i in sources:
        add_edge(-1, i, enter)
    for a, b in edges:
        add_edge(a, b, joint)
    for i in targets:
        add_edge(i, -2, leave)

    # Clarabel throughout: MOSEK is present but unlicensed, and must not be picked
    clarabel = ClarabelSolver()
    options = GraphOfConvexSetsOptions()
    options.convex_relaxation = True
    options.preprocessing = preprocessing
    options.max_rounded_paths = 0  # the relaxation alone: the rounding follows below
    options.solver = clarabel
    options.restriction_solver = clarabel
    options.preprocessing_solver = clarabel
    solver_options = SolverOptions()
    if time_limit is not None:
        left = time_limit - (time.perf_counter() - t0)
        if left <= 0:
            return None
        solver_options.SetOption(ClarabelSolver.id(), "time_limit", float(left))
    if tolerance is not None:
        for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
            solver_options.SetOption(ClarabelSolver.id(), name, float(tolerance))
    options.solver_options = solver_options
    try:
        relaxed = gcs.SolveShortestPath(source, target, options)
    except RuntimeError:
        return None
    if not relaxed.is_success():
        return None
    relaxation_cost = float(relaxed.get_optimal_cost())

    options.max_rounded_paths = max(1, rounded_paths)
    options.solver_options = SolverOptions()
    try:
        paths = gcs.SamplePaths(source, target, relaxed, options)
    except RuntimeError:
        paths = []
    if not paths:
        try:
            paths = [gcs.GetSolutionPath(source, target, relaxed, 0.5)]
        except RuntimeError:
            paths = []
    # the caller's routes first (the time limit spares them), where they are paths of the graph
    tried = [_as_edges(c, states, edges, sources, targets, edge_of) for c in candidates]
    tried = [p for p in tried if p is not None]
    n_candidates = len(tried)
    best, best_path, from_candidate = None, None, False
    for k, path in enumerate(tried + list(paths)):
        late = time_limit is not None and time.perf_counter() - t0 > time_limit
        if best is not None and late and k >= n_candidates:
            break
        try:
            res = gcs.SolveConvexRestriction(path, options)
        except RuntimeError:
            continue
        if res.is_success() and (best is None or res.get_optimal_cost() < best.get_optimal_cost()):
            best, best_path, from_candidate = res, path, k < n_candidates
    if best is None:
        return None

    index = {v.id(): i for i, v in enumerate(vertices)}
    visited = [index[e.v().id()] for e in best_path if e.v().id() in index]
    regions_on = [int(states[i][0]) for i in visited]
    points = np.array([best.GetSolution(vertices[i].x()).reshape(K, dim) for i in visited])
    length = float(np.linalg.norm(np.diff(points, axis=1), axis=2).sum())
    return GcsRoute(
        route=regions_on,
        length=length,
        time_s=time.perf_counter() - t0,
        relaxation_cost=relaxation_cost,
        rounded_cost=float(best.get_optimal_cost()),
        control_points=points,
        states=len(states),
        edges=len(edges),
        from_candidate=from_candidate,
    )


def _as_edges(path, states, edges, sources, targets, edge_of):
    """The GCS edges of a region route, walked through the product graph from its source state
    (a move's progress follows from its regions); None where the route is no path of it."""
    path = [int(r) for r in path]
    if not path:
        return None
    succ: dict[int, dict[int, int]] = {}
    for a, b in edges:
        succ.setdefault(a, {})[states[b][0]] = b
    here = [i for i in sources if states[i][0] == path[0]]
    if not here:
        return None
    i = here[0]
    out = [edge_of[-1, i]]
    for r in path[1:]:
        j = succ.get(i, {}).get(r)
        if j is None:
            return None
        out.append(edge_of[i, j])
        i = j
    if i not in set(targets):
        return None
    out.append(edge_of[i, -2])
    return out


def route_length(regions: Sequence, path: Sequence[int], start, goal) -> float:
    """The length of the shortest polyline from `start` to `goal` that runs through the regions
    of `path` in turn (a corner in the overlap of each pair of consecutive regions; a convex
    program): the length of a route whatever points it crosses at, where `RouteGeometry.legs`
    measures it through fixed portals. inf where the solver finds none."""
    from pydrake.solvers import ClarabelSolver, MathematicalProgram

    start, goal = np.asarray(start, float), np.asarray(goal, float)
    prog = MathematicalProgram()
    corners = []  # the variable corners, one per move
    for a, b in itertools.pairwise(path):
        p = prog.NewContinuousVariables(start.size, "p")
        for r in (regions[a], regions[b]):
            prog.AddLinearConstraint(
                np.asarray(r.A, float), np.full(len(r.b), -np.inf), np.asarray(r.b, float), p
            )
        corners.append(p)
    if not corners:
        return float(np.linalg.norm(goal - start))
    eye = np.eye(start.size)
    prog.AddL2NormCostUsingConicConstraint(eye, -start, corners[0])
    for u, v in itertools.pairwise(corners):
        prog.AddL2NormCostUsingConicConstraint(
            np.hstack([eye, -eye]), np.zeros(start.size), np.concatenate([u, v])
        )
    prog.AddL2NormCostUsingConicConstraint(eye, -goal, corners[-1])
    res = ClarabelSolver().Solve(prog)
    if not res.is_success():
        return float("inf")
    return float(res.get_optimal_cost())

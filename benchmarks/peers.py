"""Our default solve beside its peers on the same UAV missions: the paper's own formulation (SCIP,
Gurobi), Drake's GCS on our regions, OMPL's RRT* and BIT*.

    python benchmarks/peers.py [--set random|styled|mazes|all] [--count 10] [--seed 0]
                               [--time-limit 60] [--planner-time 1]
                               [--methods ours,paper-scip,paper-gurobi,gcs,rrt*,bit*]
                               [--json out.json] [--no-warmup]

Missions come from `m3pdsl.bench.uav.mission_set` (`--count` of each set; see
`benchmarks/uav.py`). One interleaved loop, missions outside and methods inside, so that drift of
the machine hits every method alike; each method is warmed once on a tiny mission first (imports,
solver start). A method that fails or raises is recorded with its reason and the loop goes on; a
method that does not apply to a mission is recorded as skipped with the reason.

Methods:

* `ours`: `m3pdsl.pipeline.solve_mission` at its defaults (strategy auto, the direct HiGHS
  backend, the compiler's regions, segments and refinement, and its default objective: the
  mission's stated squared jerk is dropped unless `--ours-objective stated`), `--time-limit` per
  mission. `ours-gcs`: the same with `strategy gcs` (routes by Drake's GCS). Time: the whole call (proofs, regions,
  lowering, solve, verification).
* `paper-scip`, `paper-gurobi`: the mission as a program in the paper's format
  (`m3pdsl.translate.mission_to_program`: the listings' calls, our region and segment counts)
  with the listings' formulation: one constant big-M for every membership row (the listings'
  `big_M = 10.0`, or the largest violation of a row of the program's own regions over the
  workspace, rounded up, where 10 would cut off points: 13 in a maze of 10 cells, 20 in one of
  15; set in the program once its regions exist) instead of our tight M per row, and the
  squared-jerk objective solved natively as an MIQP (`solver="scip"` / `"gurobi"`; no
  milp+qp), `--time-limit` per solve. Run in this process by `m3pdsl.handbook.runner.run_program`; time: the program
  (regions, building, solve); its plan is mapped back and verified against the mission as the
  sandbox does (`m3pdsl.sandbox.result_plan`). Gurobi's size-limited pip licence refuses models
  over 2,000 variables or rows: such missions are skipped with the licence's message.
  The paper's API cannot say `a then b`: the programs drop the order (the verifier still asks).
* `gcs`: Drake's `GcsTrajectoryOptimization` on the regions our lowering produced
  (`m3pdsl.compiler.lower.lower(mission).regions` as `HPolyhedron`s, edges where they intersect),
  cubic Bezier segments (order 3), C1 path continuity, velocity bounds of 1 per axis, time and
  path-length costs, the start and goal as order-0 point subgraphs, `SolvePath` with the convex
  relaxation and rounding (5 rounded paths; Drake picks the solver, Clarabel here). One UAV and
  no spatial instructions only (the others are skipped: GCS has no notion of a side or a turn
  here). Time: our region computation (the lowering's `region_time_s`) + building the graph +
  the solve. The curve is checked by our verifier (start, goal, workspace, collisions, sampled at
  200 points per segment; its C2 check is left out: GCS segments have their own durations).
* `rrt*`, `bit*`: OMPL through `m3pdsl.bench.ompl.planning_setup`, as `benchmarks/planners.py`
  poses it (exact edge clipping against the obstacles, path length objective, default
  parameters), one leg per pair of consecutive waypoints: start and goal where the UAV has no
  instructions and fixed endpoints, else the waypoints `planners.task_points` takes from our
  verified plan (the gates of the styles, our solved meeting point; skipped when ours did not
  verify). Each leg runs until its first exact path and at least `--planner-time` s (at most
  `--time-limit` s for the mission's legs together). Time: the sum of the legs' times to their
  first paths; length and curvature: the paths after the budget (interpolated), checked by our
  verifier as `planners.verify_polyline` does (styles and their order included).

Metrics: the length of each UAV's polyline (Bezier curves sampled at 200 points per segment,
OMPL's interpolated states) and the paper's discrete curvature sum_t ||s_{t+1} - 2 s_t + s_{t-1}||
on the path resampled at arc-length spacing 0.03 (`planners.smoothness`, the paper's densified
baselines), both summed over a mission's UAVs. Summary per method: missions run (not skipped),
verified, median time over the verified ones, the median over missions where both verified of
the time ratio to ours and of the length ratio to gcs and to rrt*, and the median curvature.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import platform
import statistics
import sys
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import planners  # noqa: E402
from uav import WARMUP_TEXT, Progress  # noqa: E402
from uav_missions import SETS, GeneratedMission, mission_set  # noqa: E402

from m3pdsl.backends import LicenseLimitError  # noqa: E402
from m3pdsl.compiler import compile_text  # noqa: E402
from m3pdsl.compiler.lower import lower  # noqa: E402
from m3pdsl.compiler.printer import mission_to_text  # noqa: E402
from m3pdsl.ir import models as ir  # noqa: E402
from m3pdsl.pipeline import solve_mission  # noqa: E402
from m3pdsl.verify import bezier_points, verify_mission, verify_uav  # noqa: E402

METHODS = ("ours", "ours-gcs", "paper-scip", "paper-gurobi", "gcs", "rrt*", "bit*")
PAPER_BIG_M = 10.0  # the listings' `big_M = 10.0`
SAMPLES = planners.SAMPLES  # per Bezier segment, the verifier's density
SPACING = 0.03  # arc-length step of the curvature measure
GCS_ORDER = 3
GCS_CHECKS = ("start", "goal", "workspace", "collision")
TIGHT_M_LINE = "big_M = None  # a tight big-M for every region row"


# --------------------------------------------------------------------------------------------
# measures


def curve_measures(paths: dict[str, np.ndarray]) -> tuple[float, float]:
    """Length and curvature of Bezier curves ((N, 4, d) control points each), summed."""
    length = curvature = 0.0
    for c in paths.values():
        pts = bezier_points(np.asarray(c, float), SAMPLES)
        length += planners.polyline_length(pts)
        curvature += planners.smoothness(pts, SPACING)
    return length, curvature


def _record(status: str, **kw) -> dict:
    out = {
        "status": status,
        "verified": False,
        "time_s": None,
        "length": None,
        "curvature": None,
        "message": "",
    }
    out.update(kw)
    return out


def _skip(why: str) -> dict:
    return _record("skipped", message=why)


def _error(err: Exception, t0: float) -> dict:
    return _record(
        "error",
        time_s=time.perf_counter() - t0,
        message=f"{type(err).__name__}: {err}"[:500],
        traceback=traceback.format_exc(limit=8),
    )


class Context:
    """What the methods of one mission share: the mission, our solution (for the planners'
    waypoints) and the lowering's regions (computed once, on first use)."""

    def __init__(self, gm: GeneratedMission, time_limit: float, planner_time: float):
        self.gm, self.mission = gm, gm.mission
        self.time_limit, self.planner_time = time_limit, planner_time
        self.ours = None  # MissionSolution
        self._lowered = None
        self.ours_objective = "default"

    @property
    def lowered(self):
        if self._lowered is None:
            self._lowered = lower(self.mission)
        return self._lowered


# --------------------------------------------------------------------------------------------
# ours


def ours_mission(ctx: Context) -> ir.Mission:
    """The mission as `ours` solves it: its stated objective, or (`--ours-objective default`,
    the default) none, so that the compiler's default objective applies (smoothness plus
    `UAV_LENGTH_WEIGHT` times length; the paper's programs keep the stated squared jerk)."""
    if ctx.ours_objective == "default":
        return ctx.mission.model_copy(update={"objective": None})
    return ctx.mission


def run_ours(ctx: Context, strategy: str | None = None) -> dict:
    t0 = time.perf_counter()
    try:
        sol = solve_mission(ours_mission(ctx), time_limit=ctx.time_limit, strategy=strategy)
    except Exception as err:  # a benchmark records every failure and goes on
        return _error(err, t0)
    elapsed = time.perf_counter() - t0
    if strategy is not None:  # another strategy of ours: not the planners' waypoints
        return _ours_record(sol, elapsed)
    ctx.ours = sol
    return _ours_record(sol, elapsed)


def _ours_record(sol, elapsed: float) -> dict:
    paths = sol.plan.paths if sol.plan is not None else sol.paths
    rec = _record(
        sol.status.value,
        verified=sol.verified,
        time_s=elapsed,
        message=sol.message[:300],
        strategy=None if sol.result is None else sol.result.strategy,
    )
    if paths:
        rec["length"], rec["curvature"] = curve_measures(paths)
    if sol.verdict is not None and not sol.verified:
        rec["verdict"] = sol.verdict.summary()
    return rec


# --------------------------------------------------------------------------------------------
# the paper's formulation: a paper-format program with one constant big-M, MIQP natively


PAPER_M_CODE = """\
# The listings' constant big-M for every membership row: 10, or the largest violation of a
# region row over the workspace (rounded up) where 10 would cut off points
import math as _math
from m3pdsl.handbook.geometry import as_regions as _as_regions
from m3pdsl.primitives.common import stack_regions as _stack_regions, tight_big_m as _tight_big_m
_A, _b, _ = _stack_regions(_as_regions(iris_regions))
big_M = max({m!r}, float(_math.ceil(_tight_big_m(_A, _b, bounding_lb, bounding_ub).max())))

"""


def paper_program(ctx: Context, solver: str) -> str:
    """The mission's paper-format program, solved by `solver` within the time limit, with one
    constant big-M (:data:`PAPER_M_CODE`, set once the program's own regions exist)."""
    from m3pdsl.translate import mission_to_program

    settings = (ctx.mission.solve or ir.SolveSettings()).model_copy(
        update={"solver": solver, "time_limit": ctx.time_limit, "backend": None}
    )
    program = mission_to_program(ctx.mission.model_copy(update={"solve": settings}))
    lines = program.splitlines(keepends=True)
    init = [i for i, line in enumerate(lines) if " = initialize_trajectory_problem(" in line]
    if program.count(TIGHT_M_LINE) != 1 or not init or lines[init[0]][0].isspace():
        raise RuntimeError("the translated program does not set big_M where expected")
    lines.insert(init[0], PAPER_M_CODE.format(m=PAPER_BIG_M))
    return "".join(lines).replace(TIGHT_M_LINE, f"big_M = {PAPER_BIG_M:g}")


def _plain(v):
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.astype(float).tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def run_paper(ctx: Context, solver: str) -> dict:
    from m3pdsl.handbook.runner import run_program
    from m3pdsl.sandbox import result_plan

    t0 = time.perf_counter()
    try:
        program = paper_program(ctx, solver)
    except Exception as err:
        return _error(err, t0)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = run_program(program, f"<{ctx.gm.id} paper>")
    except LicenseLimitError as err:
        return _skip(f"licence: {err}"[:300])
    except Exception as err:  # a benchmark records every failure and goes on
        return _error(err, t0)
    elapsed = time.perf_counter() - t0
    ns = run.namespace
    last = run.session.last_solve or {}
    rec = _record(
        str(ns.get("status")),
        time_s=elapsed,
        message=str(last.get("message", ""))[:300],
        big_m=ns.get("big_M"),
        solve_s=last.get("time_s"),
        variables=last.get("num_variables"),
        rows=last.get("num_constraints"),
        strategy=last.get("strategy"),
    )
    result = {
        "solves": [
            {
                "source": "solve_problem",
                "status": ns.get("status"),
                "cost": ns.get("cost"),
                "solution": _plain(ns.get("solution")) if ns.get("cost") is not None else None,
            }
        ]
    }
    plan, mapped = result_plan(result, ctx.mission)
    if plan is None:
        return rec
    if mapped["unmapped"]:
        rec["message"] += "; not mapped: " + "; ".join(mapped["unmapped"].values())
    verdict = verify_mission(ctx.mission, plan)
    rec["verified"] = verdict.ok and not mapped["unmapped"]
    if not verdict.ok:
        rec["verdict"] = verdict.summary()
    if plan.paths:
        rec["length"], rec["curvature"] = curve_measures(plan.paths)
    return rec


# --------------------------------------------------------------------------------------------
# GCS on our regions


def gcs_applies(mission: ir.Mission) -> str | None:
    """Why GCS is not run on this mission (None: it is)."""
    uavs = [a for a in mission.agents if isinstance(a, ir.UavAgent)]
    if len(mission.agents) != 1 or len(uavs) != 1:
        return f"{len(mission.agents)} agents: GCS is run on one UAV"
    a = uavs[0]
    if a.instructions:
        return "spatial instructions: GCS here has no sides or turns"
    if not isinstance(a.start, list) or not isinstance(a.goal, list):
        return "a start or goal that is not a fixed point"
    if mission.couplings or mission.distances:
        return "couplings or distance bounds"
    return None


def run_gcs(ctx: Context) -> dict:
    why = gcs_applies(ctx.mission)
    if why:
        return _skip(why)
    t0 = time.perf_counter()
    try:
        from pydrake.geometry.optimization import GraphOfConvexSetsOptions, HPolyhedron, Point
        from pydrake.planning import GcsTrajectoryOptimization

        logging.getLogger("drake").setLevel(logging.WARNING)  # pydrake syncs its C++ log level

        low = ctx.lowered
        region_s = float(low.region_time_s)
        agent = ctx.mission.agents[0]
        d = ctx.mission.workspace.dim
        t0 = time.perf_counter()
        gcs = GcsTrajectoryOptimization(d)
        main = gcs.AddRegions([HPolyhedron(r.A, r.b) for r in low.regions], order=GCS_ORDER)
        source = gcs.AddRegions([Point(np.asarray(agent.start, float))], order=0)
        target = gcs.AddRegions([Point(np.asarray(agent.goal, float))], order=0)
        gcs.AddEdges(source, main)
        gcs.AddEdges(main, target)
        gcs.AddTimeCost()
        gcs.AddPathLengthCost()
        gcs.AddVelocityBounds(-np.ones(d), np.ones(d))
        gcs.AddPathContinuityConstraints(1)
        options = GraphOfConvexSetsOptions()
        options.convex_relaxation = True
        options.max_rounded_paths = 5
        t1 = time.perf_counter()
        traj, result = gcs.SolvePath(source, target, options)
        t2 = time.perf_counter()
    except Exception as err:
        return _error(err, t0)
    rec = _record(
        "solved" if result.is_success() else str(result.get_solution_result()),
        time_s=region_s + (t2 - t0),
        regions_s=region_s,
        build_s=t1 - t0,
        solve_s=t2 - t1,
        regions=len(low.regions),
        solver=result.get_solver_id().name(),
    )
    if not result.is_success():
        rec["message"] = "GCS found no path"
        return rec
    control = [
        np.asarray(traj.segment(i).control_points(), float).T
        for i in range(traj.get_number_of_segments())
    ]
    control = np.array([c for c in control if c.shape[0] == GCS_ORDER + 1])
    rec["segments"] = len(control)
    verdict = verify_uav(ctx.mission, {agent.name: control}, samples_per_segment=SAMPLES)
    mine = [c for c in verdict.checks if c.name in GCS_CHECKS]
    bad = [f"{c.name}: {c.detail}" for c in mine if not c.ok]
    rec["verified"] = not bad
    rec["message"] = "; ".join(bad)[:300]
    rec["length"], rec["curvature"] = curve_measures({agent.name: control})
    return rec


# --------------------------------------------------------------------------------------------
# OMPL


class GridScene(planners.Scene):
    """`planners.Scene`'s exact tests, each against only the obstacles whose bounding boxes
    share a cell of a uniform grid with the point or with the edge's bounding box (a maze of
    100 walls: 55 us an edge against 350 us)."""

    def __init__(self, mission: ir.Mission, cells: int = 16):
        super().__init__(mission)
        self.cells = cells
        self.step = [(h - lo) / cells for lo, h in zip(self.lower, self.upper, strict=True)]
        self.grid: dict[tuple[int, ...], list[int]] = {}
        for i, o in enumerate(mission.obstacles):
            lo, hi = planners._shape(o).bounds()
            for c in self._cells(lo, hi):
                self.grid.setdefault(c, []).append(i)

    def _cell(self, k: int, x: float) -> int:
        return min(max(int((x - self.lower[k]) // self.step[k]), 0), self.cells - 1)

    def _cells(self, lo, hi):
        ranges = [range(self._cell(k, lo[k]), self._cell(k, hi[k]) + 1) for k in range(self.dim)]
        return itertools.product(*ranges)

    def _near(self, lo, hi) -> set[int]:
        out: set[int] = set()
        for c in self._cells(lo, hi):
            out.update(self.grid.get(c, ()))
        return out

    def point_ok(self, x) -> bool:
        d = self.dim
        for k in range(d):
            if x[k] < self.lower[k] - planners.TOL or x[k] > self.upper[k] + planners.TOL:
                return False
        p = [x[k] for k in range(d)]
        for i in self._near(p, p):
            if all(sum(a[k] * p[k] for k in range(d)) < b for a, b in self.shapes[i]):
                return False
        return True

    def segment_ok(self, s1, s2) -> bool:
        d = self.dim
        p, q = [s1[k] for k in range(d)], [s2[k] for k in range(d)]
        lo = [min(u, v) for u, v in zip(p, q, strict=True)]
        hi = [max(u, v) for u, v in zip(p, q, strict=True)]
        step = [q[k] - p[k] for k in range(d)]
        return not any(planners.edge_hits(self.shapes[i], p, step, d) for i in self._near(lo, hi))


def plan_first(
    planner: str, scene: GridScene, a, b, budget: float, limit: float
) -> tuple[float | None, float, np.ndarray | None]:
    """One leg from a to b: run until the first exact path and at least `budget` s (at most
    `limit` s); (time to the first path or None, time spent, the path's interpolated states)."""
    ob, og, _ = planners.load_ompl()
    ss, validator = planning_setup(scene, a, b, planner)
    pl = ss.getPlanner()
    first: list[float] = []
    t0 = time.perf_counter()

    def stop() -> bool:
        el = time.perf_counter() - t0
        if not first and math.isfinite(pl.bestCost().value()):
            first.append(el)
        return el > limit or (bool(first) and el > budget)

    t0 = time.perf_counter()
    ss.solve(ob.PlannerTerminationCondition(stop))
    spent = time.perf_counter() - t0
    if not ss.haveExactSolutionPath():
        return None, spent, None
    path = og.PathGeometric(ss.getSolutionPath())
    path.interpolate()
    pts = planners._states(path, scene.dim)
    del validator
    return (first[0] if first else spent), spent, pts


def planning_setup(scene: GridScene, a, b, planner: str):
    from m3pdsl.bench.ompl import planning_setup as setup

    return setup(scene.lower, scene.upper, a, b, scene.point_ok, planner, scene.segment_ok)


def _waypoints(ctx: Context, agent: ir.UavAgent) -> list[np.ndarray] | str:
    """The points a planner connects for `agent`, or why there are none."""
    if not agent.instructions and isinstance(agent.start, list) and isinstance(agent.goal, list):
        return [np.asarray(agent.start, float), np.asarray(agent.goal, float)]
    sol = ctx.ours
    if sol is None or not sol.verified or sol.plan is None:
        return "its styles or meeting point need our verified plan's waypoints; ours has none"
    curve = sol.plan.paths[agent.name]
    return [w.point for w in planners.task_points(ctx.mission, agent, curve, sol.plan.points)]


def run_ompl(ctx: Context, planner: str) -> dict:
    t0 = time.perf_counter()
    try:
        uavs = [a for a in ctx.mission.agents if isinstance(a, ir.UavAgent)]
        if len(uavs) != len(ctx.mission.agents):
            return _skip("agents other than UAVs")
        legs = {}
        for a in uavs:
            w = _waypoints(ctx, a)
            if isinstance(w, str):
                return _skip(f"{a.name}: {w}")
            legs[a.name] = w
        scene = GridScene(ctx.mission)
        points = ctx.ours.plan.points if ctx.ours is not None and ctx.ours.plan else {}
        first_total, spent_total, length, curvature = 0.0, 0.0, 0.0, 0.0
        bad: list[str] = []
        t0 = time.perf_counter()
        for name, seq in legs.items():
            parts = []
            for p, q in itertools.pairwise(seq):
                left = max(ctx.planner_time, ctx.time_limit - (time.perf_counter() - t0))
                first, spent, pts = plan_first(planner, scene, p, q, ctx.planner_time, left)
                spent_total += spent
                if first is None:
                    return _record(
                        "no_path",
                        time_s=spent_total,
                        message=f"{name}: no exact path on a leg in {spent:.1f} s",
                    )
                first_total += first
                parts.append(pts)
            pts = np.vstack([parts[0]] + [x[1:] for x in parts[1:]])
            _, why = planners.verify_polyline(ctx.mission, name, pts, points)
            bad += [f"{name} {x}" for x in why]
            length += planners.polyline_length(pts)
            curvature += planners.smoothness(pts, SPACING)
    except Exception as err:  # a benchmark records every failure and goes on
        return _error(err, t0)
    return _record(
        "found",
        verified=not bad,
        time_s=first_total,
        spent_s=spent_total,
        length=length,
        curvature=curvature,
        legs=sum(len(s) - 1 for s in legs.values()),
        message="; ".join(bad)[:300],
    )


RUNNERS = {
    "ours": run_ours,
    "ours-gcs": lambda ctx: run_ours(ctx, "gcs"),
    "paper-scip": lambda ctx: run_paper(ctx, "scip"),
    "paper-gurobi": lambda ctx: run_paper(ctx, "gurobi"),
    "gcs": run_gcs,
    "rrt*": lambda ctx: run_ompl(ctx, "RRT*"),
    "bit*": lambda ctx: run_ompl(ctx, "BIT*"),
}


def run_mission(gm: GeneratedMission, methods: list[str], opts, bar=None) -> dict[str, dict]:
    """Every method on one mission, ours first (the planners take its waypoints); never
    raises."""
    ctx = Context(gm, opts.time_limit, opts.planner_time)
    ctx.ours_objective = getattr(opts, "ours_objective", "default")
    out: dict[str, dict] = {}
    order = ["ours", *[m for m in methods if m != "ours"]]
    for m in order:
        if m == "ours" and "ours" not in methods:
            if {"rrt*", "bit*"} & set(methods) and any(
                isinstance(_waypoints(ctx, a), str)
                for a in gm.mission.agents
                if isinstance(a, ir.UavAgent)
            ):
                run_ours(ctx)  # the planners' waypoints need our plan: solved, not shown
            continue
        try:
            out[m] = RUNNERS[m](ctx)
        except Exception as err:  # a benchmark records every failure and goes on
            out[m] = _error(err, time.perf_counter())
        if bar is not None:
            r = out[m]
            t = "-" if r["time_s"] is None else f"{r['time_s']:.1f}s"
            bar.step(f"{gm.id} {m} {r['status']} {t}")
    return out


# --------------------------------------------------------------------------------------------
# summary and tables


def _median(xs) -> float | None:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return statistics.median(xs) if xs else None


def _ratio(runs: dict[str, dict[str, dict]], m: str, ref: str, key: str) -> float | None:
    vals = []
    for by in runs.values():
        a, b = by.get(m), by.get(ref)
        if a and b and a["verified"] and b["verified"] and a[key] and b[key]:
            vals.append(a[key] / b[key])
    return _median(vals)


def summarize(runs: dict[str, dict[str, dict]], methods: list[str]) -> dict:
    out = {}
    for m in methods:
        recs = [by[m] for by in runs.values() if m in by]
        ran = [r for r in recs if r["status"] != "skipped"]
        good = [r for r in ran if r["verified"]]
        out[m] = {
            "missions": len(recs),
            "ran": len(ran),
            "verified": len(good),
            "errors": sum(r["status"] == "error" for r in ran),
            "median_time_s": _median([r["time_s"] for r in good]),
            "time_ratio_vs_ours": _ratio(runs, m, "ours", "time_s"),
            "length_ratio_vs_gcs": _ratio(runs, m, "gcs", "length"),
            "length_ratio_vs_rrt*": _ratio(runs, m, "rrt*", "length"),
            "median_curvature": _median([r["curvature"] for r in good]),
            "curvature_ratio_vs_ours": _ratio(runs, m, "ours", "curvature"),
        }
    return out


def _f(x, digits=2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _table(head: list[str], rows: list[list[str]], left: int) -> None:
    """Columns padded to their widths, the first `left` flush left, the rest flush right."""
    w = [max(len(h), *(len(r[k]) for r in rows)) if rows else len(h) for k, h in enumerate(head)]

    def line(cells: list[str]) -> str:
        return "  ".join(c.ljust(w[k]) if k < left else c.rjust(w[k]) for k, c in enumerate(cells))

    print(line(head))
    print("  ".join("-" * x for x in w))
    for r in rows:
        print(line(r))


def print_missions(missions: list[GeneratedMission], runs: dict[str, dict[str, dict]]) -> None:
    head = ["mission", "set", "method", "uav/obs/sty", "status", "ver", "time s", "length", "curv"]
    rows = []
    for gm in missions:
        for m, r in runs[gm.id].items():
            rows.append(
                [
                    gm.id,
                    gm.set,
                    m,
                    f"{gm.n_uavs}/{gm.n_obstacles}/{gm.n_styles}",
                    r["status"],
                    "-" if r["status"] == "skipped" else ("yes" if r["verified"] else "NO"),
                    _f(r["time_s"]),
                    _f(r["length"]),
                    _f(r["curvature"], 3),
                ]
            )
    _table(head, rows, 3)


def print_summary(summary: dict) -> None:
    head = [
        "method",
        "ran",
        "verified",
        "med time s",
        "time/ours",
        "len/gcs",
        "len/rrt*",
        "med curv",
        "curv/ours",
    ]
    rows = [
        [
            m,
            f"{s['ran']}/{s['missions']}",
            str(s["verified"]),
            _f(s["median_time_s"]),
            _f(s["time_ratio_vs_ours"]),
            _f(s["length_ratio_vs_gcs"], 3),
            _f(s["length_ratio_vs_rrt*"], 3),
            _f(s["median_curvature"], 3),
            _f(s["curvature_ratio_vs_ours"], 3),
        ]
        for m, s in summary.items()
    ]
    _table(head, rows, 1)


def print_notes(missions: list[GeneratedMission], runs: dict[str, dict[str, dict]]) -> None:
    """Why each run that was not skipped did not verify, and why runs were skipped."""
    for gm in missions:
        for m, r in runs[gm.id].items():
            if r["verified"]:
                continue
            what = "skipped" if r["status"] == "skipped" else f"{r['status']}, not verified"
            msg = r["message"] or (r.get("verdict") or "").replace("\n", "; ")
            print(f"  {gm.id} {m}: {what}: {msg[:200]}")


# --------------------------------------------------------------------------------------------


class Options:
    def __init__(self, time_limit: float, planner_time: float, ours_objective: str = "default"):
        self.time_limit, self.planner_time = time_limit, planner_time
        self.ours_objective = ours_objective


def warm_up(methods: list[str], opts: Options) -> dict[str, float]:
    mission = compile_text(WARMUP_TEXT)
    gm = GeneratedMission("warmup", 2, mission, mission_to_text(mission), 1, 1, 0, False, 1)
    out = {}
    ctx = Context(gm, min(opts.time_limit, 30.0), min(opts.planner_time, 0.2))
    for m in ["ours", *[m for m in methods if m != "ours"]]:
        t = time.perf_counter()
        try:
            RUNNERS[m](ctx)
        except Exception as err:
            print(f"warning: warm-up of {m} failed: {err}", file=sys.stderr)
        out[m] = time.perf_counter() - t
    return out


def parse_methods(text: str, ap: argparse.ArgumentParser) -> list[str]:
    out = [m.strip().lower() for m in text.split(",") if m.strip()]
    bad = [m for m in out if m not in METHODS]
    if bad or not out:
        ap.error(
            f"--methods: unknown {', '.join(bad) or '(none)'}; use some of {','.join(METHODS)}"
        )
    return list(dict.fromkeys(out))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", dest="mission_set", choices=(*SETS, "all"), default="random")
    ap.add_argument("--count", type=int, default=10, help="missions of each set (default 10)")
    ap.add_argument("--seed", type=int, default=0, help="generator and OMPL seed (default 0)")
    ap.add_argument(
        "--time-limit", type=float, default=60.0, help="per mission and method, s (default 60)"
    )
    ap.add_argument(
        "--planner-time",
        type=float,
        default=1.0,
        help="OMPL: least s per leg, after its first path (default 1)",
    )
    ap.add_argument("--methods", default=",".join(METHODS), help=f"(default {','.join(METHODS)})")
    ap.add_argument("--json", type=Path, help="write the runs and the summary here")
    ap.add_argument("--no-warmup", action="store_true", help="skip the untimed warm-up runs")
    ap.add_argument(
        "--ours-objective",
        choices=("default", "stated"),
        default="default",
        help="ours: the compiler's default objective (jerk + a small length term; default) or "
        "the mission's stated squared jerk, as the paper's programs solve it",
    )
    args = ap.parse_args(argv)
    if args.count < 1:
        ap.error("--count must be at least 1")
    if args.time_limit <= 0 or args.planner_time <= 0:
        ap.error("--time-limit and --planner-time must be positive")
    methods = parse_methods(args.methods, ap)
    opts = Options(args.time_limit, args.planner_time, args.ours_objective)
    if any(m in methods for m in ("rrt*", "bit*")):
        try:
            planners.seed_ompl(args.seed)
        except ImportError as err:
            print(f"warning: {err}", file=sys.stderr)

    missions = mission_set(args.mission_set, args.count, args.seed)
    print(f"{len(missions)} missions (set {args.mission_set}, seed {args.seed}); methods {methods}")
    warmup = {} if args.no_warmup else warm_up(methods, opts)

    runs: dict[str, dict[str, dict]] = {}
    bar = Progress(len(missions) * len(methods))
    t_run = time.perf_counter()
    for gm in missions:
        runs[gm.id] = run_mission(gm, methods, opts, bar)
    bar.close()
    wall = time.perf_counter() - t_run
    print()
    print_missions(missions, runs)
    print()
    summary = summarize(runs, methods)
    print(
        "summary: medians over verified runs; ratios are medians over the missions where both "
        "methods verified"
    )
    print_summary(summary)
    print()
    print("not verified or skipped:")
    print_notes(missions, runs)
    print(
        f"benchmark wall time {wall:.0f} s (time limit {args.time_limit:g} s, planner time "
        f"{args.planner_time:g} s per leg)"
    )
    if args.json:
        doc = {
            "config": {
                "set": args.mission_set,
                "count": args.count,
                "seed": args.seed,
                "methods": methods,
                "time_limit_s": args.time_limit,
                "planner_time_s": args.planner_time,
                "python": platform.python_version(),
                "machine": platform.machine(),
                "warmup_s": warmup,
                "wall_s": wall,
            },
            "summary": summary,
            "missions": [{**gm.meta(), "text": gm.text, "runs": runs[gm.id]} for gm in missions],
        }
        args.json.write_text(json.dumps(doc, indent=2, default=float) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

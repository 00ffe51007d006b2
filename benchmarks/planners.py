"""OMPL's RRT* and BIT* against the MIP on seeded UAV missions: path length and smoothness ratios.

    python benchmarks/planners.py [--count 30] [--3d N] [--seed S] [--planner-time 1]
                                  [--motion discrete|exact] [--resolution 0.005]
                                  [--time-limit 60] [--json out.json]

The paper's sampling-based baselines (appendix "Baselines Setup Detail"): a waypoint sequence that
carries the styles and the meeting point, one OMPL solve per consecutive pair of waypoints in a
bounded Euclidean space, the legs concatenated. Here the waypoints come from the MIP's own solution
rather than from an LLM, so that both sides plan the same task:

* start and goal: the mission's; a free meeting point (`goal meet`) is the MIP's solved point.
* `pass SIDE of O`: the gate is the box between O's bounds and the workspace wall on SIDE.
  2D: on each of the MIP curve's first `times` visits of the gate that cross the SIDE ray (from
  O's centre out through that face: what the verifier counts), two waypoints, the MIP sample where
  the visit enters the gate and the one where it leaves it; the gate is convex and the two lie on
  either side of the ray, so a planner through both crosses it (one point on the ray is not
  enough: a planner may touch the ray and turn back). 3D: per visit (the verifier's 3D test) one
  waypoint, the MIP sample deepest inside the gate.
* `circle O`: the MIP curve's points at every quarter turn (pi/2, pi, 3 pi/2, ...) of the angle it
  sweeps around O's turning centre, as many as the MIP's sweep completes.
* the style waypoints of one UAV are visited in the order the MIP curve reaches them, which keeps
  `a then b`; no mission is skipped for its styles. A waypoint within 1e-4 of the previous one is
  dropped (a gate visit that starts at the start, one that ends at the goal).

Every planner path is then checked by the repo's own verifier (`verify_uav`, the polyline as
degenerate Bezier segments, one sample each, so the collision test is the exact clip of every
polyline edge against the mission's obstacles): start, goal, workspace, collisions, the styles
and their order. The C1/C2 checks are left out (a polyline has corners).

State validity: inside the workspace and not deeper than the verifier's tolerance (1e-5) inside any
obstacle, the mission's own shapes (no inflation). Motion validity, `--motion exact` (the
default): a motion validator that clips the edge against every obstacle, the verifier's test, so
OMPL accepts exactly the edges the verifier accepts (points on an obstacle's boundary are free on
both sides, as the MIP's are). `--motion discrete`: OMPL's own discrete checker at `--resolution`
times the space's maximum extent (0.005: 0.042 in the planar 6 x 6 workspace); optimal paths hug
obstacle corners, so an edge that cuts a corner by up to half a step between two checked states
passes OMPL, fails the exact re-check and counts as a failure (on the first missions most paths
did, at depths 0.001 to 0.01).

Each leg gets `--planner-time` seconds (the optimizing planners use all of it), the path-length
objective and OMPL's default parameters. OMPL's RNG is seeded once (`--seed`) before any planner
exists; the runs are reproducible in the sequence of samples, not in the number of iterations a
time budget allows.

Metrics per UAV: the length of the polyline (the MIP curve sampled with 200 points per Bezier
segment, the verifier's density; the planner path after `interpolate()`), and the paper's discrete
curvature sum_t ||s_{t+1} - 2 s_t + s_{t-1}|| on both paths resampled at the same arc-length
spacing (`--spacing`, 0.03 like the paper's densified baselines), so the two sums are comparable
(each is about the spacing times the total turning). Ratios are planner / MIP (lower is better for
the planner), over the UAVs where the MIP verified and the planner path passed the verifier.
The raw optimizing planner's path is the one compared; `+simplify` rows are the same paths after
OMPL's `simplifyMax` (vertex reduction, shortcuts, B-spline smoothing; verified again).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import platform
import statistics
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from uav_missions import GeneratedMission, generate_missions  # noqa: E402

from m3pdsl.bench.ompl import load_ompl, planning_setup  # noqa: E402
from m3pdsl.geometry import shapes  # noqa: E402
from m3pdsl.geometry.regions import turning_centre  # noqa: E402
from m3pdsl.ir import models as ir  # noqa: E402
from m3pdsl.pipeline import solve_mission  # noqa: E402
from m3pdsl.verify import bezier_points, verify_uav  # noqa: E402
from m3pdsl.verify.uav import _AXIS as _AXIS_2D  # noqa: E402
from m3pdsl.verify.uav import _AXIS_3D, _ray_crossings  # noqa: E402

PLANNERS = ("RRT*", "BIT*")
VARIANTS = ("raw", "simplified")
TOL = 1e-5  # the verifier's tolerance: how deep a point may lie in an obstacle
SAMPLES = 200  # samples per Bezier segment of the MIP curve (the verifier's default)
PATH_CHECKS = ("start", "goal", "workspace", "collision", "pass", "circle", "order")
PAPER = {"RRT*": (0.95, 1.48), "BIT*": (0.93, 1.46)}  # length / smoothness ratio, planner / MIP


_SEEDED: list[int] = []


def seed_ompl(seed: int) -> None:
    """Seed OMPL's RNG once per process, before any planner or sampler exists (OMPL ignores a
    later seed with an error message)."""
    _, _, ou = load_ompl()
    ou.setLogLevel(ou.LOG_NONE)
    if not _SEEDED:
        ou.RNG.setSeed(int(seed) + 1)  # OMPL refuses seed 0
        _SEEDED.append(seed)


# --------------------------------------------------------------------------------------------
# metrics


def polyline_length(pts: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def resample(pts: np.ndarray, spacing: float) -> np.ndarray:
    """Points at arc length 0, spacing, 2 spacing, ... along the polyline (the tail shorter than
    one spacing is dropped, so every step is exactly `spacing`)."""
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 0])
    s, p = s[keep], pts[keep]
    at = np.arange(0.0, s[-1] + 1e-12, spacing)
    return np.column_stack([np.interp(at, s, p[:, k]) for k in range(p.shape[1])])


def discrete_curvature(pts: np.ndarray) -> float:
    """The paper's smoothness: sum over t of ||s_{t+1} - 2 s_t + s_{t-1}||."""
    if len(pts) < 3:
        return 0.0
    return float(np.linalg.norm(pts[2:] - 2 * pts[1:-1] + pts[:-2], axis=1).sum())


def smoothness(pts: np.ndarray, spacing: float) -> float:
    return discrete_curvature(resample(pts, spacing))


# --------------------------------------------------------------------------------------------
# the task both sides plan: start, style waypoints, goal


@dataclass
class Waypoint:
    u: float  # where the MIP curve reaches it (curve parameter)
    point: np.ndarray
    why: str


def _shape(o: ir.Obstacle) -> shapes.ConvexShape:
    if isinstance(o.shape, ir.Box):
        return shapes.box(o.shape.lower, o.shape.upper)
    return shapes.polygon(o.shape.vertices)


def style_waypoints(mission: ir.Mission, agent: ir.UavAgent, curve: np.ndarray) -> list[Waypoint]:
    """The points on the MIP curve that carry `agent`'s styles (see the module docstring), in
    the order the curve reaches them."""
    ws = mission.workspace
    obstacles = {o.name: _shape(o) for o in mission.obstacles}
    pts = bezier_points(curve, SAMPLES)
    out: list[Waypoint] = []
    for ins in agent.instructions:
        for st in ins.sequence:
            shape = obstacles[st.obstacle]
            label = (
                f"{st.kind} {st.side.value} of {st.obstacle}"
                if st.kind == "pass"
                else f"circle {st.obstacle}"
            )
            if st.kind == "pass":
                out += _gate_waypoints(pts, shape, st, ws, label)
            else:
                out += _quarter_waypoints(pts, shape, st, label)
    out.sort(key=lambda w: w.u)
    return out


def _gate(shape, side: ir.Side, ws: ir.Workspace) -> tuple[np.ndarray, np.ndarray]:
    """The box between the obstacle's bounds and the workspace wall on `side`."""
    axis, sign = (_AXIS_2D if ws.dim == 2 else _AXIS_3D)[side]
    lo, hi = shape.bounds()
    glo, ghi = lo.copy(), hi.copy()
    if sign < 0:
        glo[axis], ghi[axis] = ws.lower[axis], lo[axis]
    else:
        glo[axis], ghi[axis] = hi[axis], ws.upper[axis]
    return glo, ghi


def _gate_waypoints(pts, shape, st: ir.Style, ws: ir.Workspace, label: str) -> list[Waypoint]:
    """2D: where the MIP curve enters and leaves the gate on each visit that crosses the side's
    ray (the gate is convex, so a path through both points crosses the ray beyond the face);
    3D: the deepest MIP sample of each visit of the gate (a visit is what the verifier asks)."""
    glo, ghi = _gate(shape, st.side, ws)
    depth = np.minimum(pts - glo, ghi - pts).min(axis=1)
    inside = depth >= -TOL
    edges = np.flatnonzero(np.diff(np.concatenate([[0], inside.astype(int), [0]])))
    visits = list(zip(edges[::2], edges[1::2] - 1, strict=True))  # first and last sample inside
    out = []
    if ws.dim == 2:
        hits = _ray_crossings(pts, shape, st.side, ws, SAMPLES, TOL)[0]
        crossed = [(a, b) for a, b in visits if any(a <= u * SAMPLES <= b + 1 for u in hits)]
        for a, b in crossed[: st.times]:
            out.append(Waypoint(a / SAMPLES, pts[a].copy(), f"{label} (enter)"))
            out.append(Waypoint(b / SAMPLES, pts[b].copy(), f"{label} (leave)"))
        return out
    for a, b in visits[: st.times]:
        k = a + int(np.argmax(depth[a : b + 1]))
        out.append(Waypoint(k / SAMPLES, pts[k].copy(), label))
    return out


def _quarter_waypoints(pts, shape, st: ir.Style, label: str) -> list[Waypoint]:
    q = pts[:, :2] - turning_centre(shape)
    step = (np.diff(np.arctan2(q[:, 1], q[:, 0])) + np.pi) % (2 * np.pi) - np.pi
    cum = np.concatenate([[0.0], np.cumsum(step)])
    sgn = {"ccw": 1.0, "cw": -1.0}.get(st.direction or "", 1.0 if cum[-1] >= 0 else -1.0)
    swept = sgn * cum
    out = []
    for k in range(1, int(swept.max() // (np.pi / 2)) + 1):
        i = int(np.argmax(swept >= k * np.pi / 2))
        out.append(Waypoint(i / SAMPLES, pts[i].copy(), f"{label} ({k}/4 turn)"))
    return out


def _endpoint(spec, points: dict[str, np.ndarray], mission: ir.Mission, fallback: np.ndarray):
    if isinstance(spec, list):
        return np.asarray(spec, float), "given"
    if isinstance(spec, ir.Ref) and spec.quantity is None:
        sp = next((p for p in mission.points if p.name == spec.name), None)
        if sp is not None and sp.position is not None:
            return np.asarray(sp.position, float), f"point {sp.name}"
        if spec.name in points:
            return np.asarray(points[spec.name], float), f"the MIP's free point {spec.name}"
    return fallback, "the MIP curve's end point"


def task_points(mission: ir.Mission, agent: ir.UavAgent, curve: np.ndarray, points: dict):
    """start, the style waypoints, goal: what every planner connects, leg by leg."""
    start, _ = _endpoint(agent.start, points, mission, curve[0, 0])
    goal, goal_from = _endpoint(agent.goal, points, mission, curve[-1, 3])
    seq = [Waypoint(0.0, start, "start")]
    seq += style_waypoints(mission, agent, curve)
    seq.append(Waypoint(float(curve.shape[0]), goal, f"goal ({goal_from})"))
    lo, hi = np.asarray(mission.workspace.lower), np.asarray(mission.workspace.upper)
    out: list[Waypoint] = []
    for w in seq:
        w.point = np.clip(np.asarray(w.point, float), lo, hi)
        if out and np.linalg.norm(w.point - out[-1].point) < 1e-4:
            if w is seq[-1] and len(out) > 1:
                out[-1] = w  # a style waypoint at the goal: the goal it is
            continue
        out.append(w)
    return out


# --------------------------------------------------------------------------------------------
# collision geometry for OMPL: the mission's shapes, the verifier's tolerance


class Scene:
    """The mission's obstacles as half-spaces, tested in plain Python (OMPL calls back per state
    and per edge, where numpy's per-call overhead would dominate)."""

    def __init__(self, mission: ir.Mission):
        self.lower = [float(x) for x in mission.workspace.lower]
        self.upper = [float(x) for x in mission.workspace.upper]
        self.dim = len(self.lower)
        self.shapes = []
        for o in mission.obstacles:
            sh = _shape(o)
            rows = [(list(map(float, a)), float(b) - TOL) for a, b in zip(sh.A, sh.b, strict=True)]
            self.shapes.append(rows)

    def point_ok(self, x) -> bool:
        for k in range(self.dim):
            if x[k] < self.lower[k] - TOL or x[k] > self.upper[k] + TOL:
                return False
        for rows in self.shapes:
            if all(sum(a[k] * x[k] for k in range(self.dim)) < b for a, b in rows):
                return False
        return True

    def segment_ok(self, p, q) -> bool:
        """The verifier's clip: the edge p-q misses every obstacle shrunk by TOL."""
        d = [q[k] - p[k] for k in range(self.dim)]
        return not any(edge_hits(rows, p, d, self.dim) for rows in self.shapes)


def edge_hits(rows, p, step, d: int) -> bool:
    """Whether the edge from `p` along `step` (t in [0, 1]) meets `{x : a x <= b}` for the
    rows `(a, b)`: the verifier's clip, one edge at a time in plain floats (OMPL calls it per
    motion, where numpy's overhead dominates); `d` coordinates of `p` (an OMPL state has no
    length)."""
    t_in, t_out = 0.0, 1.0
    for a, b in rows:
        num = b - sum(a[k] * p[k] for k in range(d))
        den = sum(a[k] * step[k] for k in range(d))
        if den == 0.0:
            if num < 0.0:
                return False
        elif den > 0.0:
            t_out = min(t_out, num / den)
        else:
            t_in = max(t_in, num / den)
        if t_in > t_out:
            return False
    return True


# --------------------------------------------------------------------------------------------
# planning


@dataclass
class Leg:
    exact: bool
    time_s: float
    raw: np.ndarray | None
    simplified: np.ndarray | None


def _states(path, dim: int) -> np.ndarray:
    return np.array([[s[k] for k in range(dim)] for s in path.getStates()], float)


def plan_leg(
    planner: str,
    scene: Scene,
    a: np.ndarray,
    b: np.ndarray,
    budget: float,
    motion: str,
    resolution: float,
) -> Leg:
    """One OMPL solve from a to b; the raw path (interpolated) and its simplified copy."""
    _, og, _ = load_ompl()
    d = scene.dim
    exact = scene.segment_ok if motion == "exact" else None
    ss, validator = planning_setup(scene.lower, scene.upper, a, b, scene.point_ok, planner, exact)
    ss.getSpaceInformation().setStateValidityCheckingResolution(resolution)
    t0 = time.perf_counter()
    ss.solve(budget)
    elapsed = time.perf_counter() - t0
    if not ss.haveSolutionPath():
        return Leg(False, elapsed, None, None)
    exact = bool(ss.haveExactSolutionPath())
    raw = og.PathGeometric(ss.getSolutionPath())
    raw.interpolate()
    raw_pts = _states(raw, d)
    ss.simplifySolution()
    simple = _states(ss.getSolutionPath(), d)
    del validator
    return Leg(exact, elapsed, raw_pts, simple)


def polyline_curve(pts: np.ndarray) -> np.ndarray:
    """The polyline as degenerate cubic Bezier segments (control points on each edge), so the
    repo's verifier can read it."""
    p0, p1 = pts[:-1], pts[1:]
    return np.stack([p0, p0 + (p1 - p0) / 3, p0 + 2 * (p1 - p0) / 3, p1], axis=1)


def verify_polyline(mission, name: str, pts: np.ndarray, points: dict) -> tuple[bool, list[str]]:
    """The verifier's checks of one UAV's path: (all hold, the failures)."""
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-12])
    pts = pts[keep]
    if len(pts) < 2:
        return False, ["path: fewer than two distinct points"]
    verdict = verify_uav(
        mission, {name: polyline_curve(pts)}, points, tol=TOL, samples_per_segment=1
    )
    mine = [c for c in verdict.checks if c.agent == name and c.name in PATH_CHECKS]
    bad = [f"{c.name}: {c.detail}" for c in mine if not c.ok]
    return not bad, bad


# --------------------------------------------------------------------------------------------
# one mission


@dataclass
class Options:
    planner_time: float = 1.0
    motion: str = "exact"
    resolution: float = 0.005
    spacing: float = 0.03
    time_limit: float = 60.0
    planners: tuple[str, ...] = PLANNERS


def run_mission(gm: GeneratedMission, opts: Options) -> dict:
    """The MIP, then every planner for every UAV; never raises."""
    row: dict = {**gm.meta(), "mip": {"status": "exception", "verified": False}, "uavs": []}
    try:
        t0 = time.perf_counter()
        sol = solve_mission(gm.mission, time_limit=opts.time_limit)
        row["mip"] = {
            "status": sol.status.value,
            "verified": sol.verified,
            "time_s": time.perf_counter() - t0,
            "solve_s": sol.times.get("solve"),
            "message": sol.message,
        }
        if not sol.verified or sol.plan is None:
            if sol.verdict is not None:
                row["mip"]["verdict"] = sol.verdict.summary()
            return row
        scene = Scene(gm.mission)
        for agent in gm.mission.agents:
            if not isinstance(agent, ir.UavAgent):
                continue
            row["uavs"].append(_run_uav(gm.mission, agent, sol, scene, opts))
    except Exception as err:  # a benchmark records every failure and goes on
        row["error"] = f"{type(err).__name__}: {err}"
        row["traceback"] = traceback.format_exc(limit=8)
    return row


def _run_uav(mission, agent: ir.UavAgent, sol, scene: Scene, opts: Options) -> dict:
    curve = sol.plan.paths[agent.name]
    mip_pts = bezier_points(curve, SAMPLES)
    seq = task_points(mission, agent, curve, sol.plan.points)
    out = {
        "name": agent.name,
        "legs": len(seq) - 1,
        "waypoints": [{"why": w.why, "u": w.u, "point": w.point.tolist()} for w in seq],
        "mip": {
            "length": polyline_length(mip_pts),
            "smoothness": smoothness(mip_pts, opts.spacing),
        },
        "planners": {},
    }
    for planner in opts.planners:
        legs = []
        for a, b in itertools.pairwise(seq):
            legs.append(
                plan_leg(
                    planner,
                    scene,
                    a.point,
                    b.point,
                    opts.planner_time,
                    opts.motion,
                    opts.resolution,
                )
            )
        rec: dict = {
            "time_s": sum(leg.time_s for leg in legs),
            "found": all(leg.exact for leg in legs),
            "legs_found": sum(leg.exact for leg in legs),
        }
        for variant in VARIANTS:
            rec[variant] = _measure(mission, agent.name, legs, variant, sol, out["mip"], opts)
        out["planners"][planner] = rec
    return out


def _measure(mission, name, legs: list[Leg], variant: str, sol, mip: dict, opts) -> dict:
    parts = [getattr(leg, variant) for leg in legs]
    if any(p is None for p in parts) or not all(leg.exact for leg in legs):
        return {"ok": False, "failures": ["no exact solution on some leg"]}
    pts = np.vstack([parts[0]] + [p[1:] for p in parts[1:]])
    ok, bad = verify_polyline(mission, name, pts, sol.plan.points)
    length, smooth = polyline_length(pts), smoothness(pts, opts.spacing)
    return {
        "ok": ok,
        "failures": bad,
        "collision_free": not any(f.startswith(("collision", "workspace")) for f in bad),
        "styles_ok": not any(f.startswith(("pass", "circle", "order")) for f in bad),
        "length": length,
        "smoothness": smooth,
        "length_ratio": length / mip["length"] if mip["length"] > 0 else math.nan,
        "smoothness_ratio": smooth / mip["smoothness"] if mip["smoothness"] > 0 else math.nan,
        "states": len(pts),
    }


# --------------------------------------------------------------------------------------------
# summary


def _stats(xs: list[float]) -> dict | None:
    xs = [x for x in xs if math.isfinite(x)]
    if not xs:
        return None
    return {"n": len(xs), "median": statistics.median(xs), "mean": statistics.fmean(xs)}


def summarize(rows: list[dict], planners=PLANNERS) -> dict:
    mip_ok = [r for r in rows if r["mip"]["verified"] and "error" not in r]
    uavs = [(r, u) for r in mip_ok for u in r["uavs"]]
    out: dict = {
        "missions": len(rows),
        "mip_verified": len(mip_ok),
        "errors": sum("error" in r for r in rows),
        "mip_mean_time_s": _stats([r["mip"]["time_s"] for r in mip_ok]),
        "uavs": len(uavs),
        "planners": {},
    }
    groups = {
        "all": lambda r: True,
        "single": lambda r: r["uavs"] and len(r["uavs"]) == 1,
        "multi": lambda r: len(r["uavs"]) > 1,
    }
    for p in planners:
        per: dict = {}
        recs = [(r, u["planners"][p]) for r, u in uavs if p in u["planners"]]
        per["mean_time_per_uav_s"] = _stats([rec["time_s"] for _, rec in recs])
        per["found"] = sum(rec["found"] for _, rec in recs)
        for variant in VARIANTS:
            v: dict = {}
            for g, keep in groups.items():
                sel = [rec[variant] for r, rec in recs if keep(r)]
                good = [m for m in sel if m["ok"]]
                v[g] = {
                    "uavs": len(sel),
                    "collision_free": sum(bool(m.get("collision_free")) for m in sel),
                    "styles_ok": sum(bool(m.get("styles_ok")) for m in sel),
                    "ok": len(good),
                    "length_ratio": _stats([m["length_ratio"] for m in good]),
                    "smoothness_ratio": _stats([m["smoothness_ratio"] for m in good]),
                }
            per[variant] = v
        out["planners"][p] = per
    return out


def _fmt_stats(s: dict | None) -> str:
    return "   -   /   -  " if s is None else f"{s['median']:6.3f} / {s['mean']:6.3f}"


def print_summary(summary: dict, opts: Options) -> None:
    mt = summary["mip_mean_time_s"]
    mt_text = "-" if mt is None else f"{mt['mean']:.2f}"
    print(
        f"MIP: {summary['mip_verified']}/{summary['missions']} missions verified "
        f"({summary['errors']} errors), {summary['uavs']} UAVs, mean time per mission "
        f"{mt_text} s (all UAVs in one solve)"
    )
    print(
        f"planners: {opts.planner_time:g} s per leg, motion {opts.motion}"
        + (f" (resolution {opts.resolution:g} of the extent)" if opts.motion == "discrete" else "")
        + f", smoothness at spacing {opts.spacing:g}; ratios planner / MIP over verified UAVs"
    )
    head = (
        f"{'planner':<16} {'group':<7} {'UAVs':>4} {'found':>5} {'clear':>5} {'style':>5} "
        f"{'ok':>4}  {'length ratio med/mean':>21}  {'smooth ratio med/mean':>21}  {'t/UAV s':>7}"
    )
    print(head)
    print("-" * len(head))
    for p, per in summary["planners"].items():
        t = per["mean_time_per_uav_s"]
        t_text = "" if t is None else f"{t['mean']:.2f}"
        for variant in VARIANTS:
            label = p if variant == "raw" else f"{p} +simplify"
            for g, v in per[variant].items():
                if not v["uavs"]:
                    continue
                found = per["found"] if g == "all" else ""
                print(
                    f"{label:<16} {g:<7} {v['uavs']:>4} {found!s:>5} {v['collision_free']:>5} "
                    f"{v['styles_ok']:>5} {v['ok']:>4}  {_fmt_stats(v['length_ratio']):>21}  "
                    f"{_fmt_stats(v['smoothness_ratio']):>21}  "
                    f"{t_text if g == 'all' else '':>7}"
                )
    print(
        "paper (planner / MIP, length / smoothness): "
        + ", ".join(f"{p} {a:.2f} / {b:.2f}" for p, (a, b) in PAPER.items())
    )
    print(
        "found: exact solution on every leg; clear: the verifier finds no collision and stays in "
        "the workspace; style: the verifier's style checks hold; ok: every check holds (the ratios "
        "are over these)"
    )


def progress_line(i: int, n: int, row: dict, elapsed: float) -> str:
    mip = row["mip"]
    if "error" in row:
        return f"[{i}/{n}] {elapsed:6.0f} s  {row['id']}: error {row['error']}"
    if not mip["verified"]:
        return f"[{i}/{n}] {elapsed:6.0f} s  {row['id']}: MIP {mip['status']}, not verified"
    parts = []
    for p in PLANNERS:
        recs = [u["planners"][p]["raw"] for u in row["uavs"] if p in u["planners"]]
        if not recs:
            continue
        ok = [m for m in recs if m["ok"]]
        lr = statistics.fmean(m["length_ratio"] for m in ok) if ok else math.nan
        sr = statistics.fmean(m["smoothness_ratio"] for m in ok) if ok else math.nan
        parts.append(f"{p} {len(ok)}/{len(recs)} ok len {lr:.2f} smooth {sr:.2f}")
    return (
        f"[{i}/{n}] {elapsed:6.0f} s  {row['id']} ({len(row['uavs'])} UAV, {row['styles']} "
        f"styles): MIP {mip['time_s']:.1f} s; " + "; ".join(parts)
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=30, help="planar missions (default 30)")
    ap.add_argument("--3d", dest="count_3d", type=int, default=0, help="3D missions added")
    ap.add_argument("--seed", type=int, default=0, help="generator and OMPL seed (default 0)")
    ap.add_argument("--planner-time", type=float, default=1.0, help="s per leg (default 1)")
    ap.add_argument(
        "--motion",
        choices=("exact", "discrete"),
        default="exact",
        help="edge checking: exact clipping (default) or OMPL's discrete resolution",
    )
    ap.add_argument(
        "--resolution", type=float, default=0.005, help="OMPL's state checking resolution"
    )
    ap.add_argument("--spacing", type=float, default=0.03, help="arc-length resampling step")
    ap.add_argument("--time-limit", type=float, default=60.0, help="MIP time limit, s")
    ap.add_argument("--json", type=Path, help="write the runs and the summary here")
    args = ap.parse_args(argv)
    if args.count < 0 or args.count_3d < 0 or args.count + args.count_3d < 1:
        ap.error("--count and --3d must be non-negative and give at least one mission")
    for k in ("planner_time", "resolution", "spacing", "time_limit"):
        if getattr(args, k) <= 0:
            ap.error(f"--{k.replace('_', '-')} must be positive")
    try:
        seed_ompl(args.seed)
    except ImportError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    opts = Options(args.planner_time, args.motion, args.resolution, args.spacing, args.time_limit)

    missions = generate_missions(args.count, args.seed, args.count_3d)
    print(f"{len(missions)} missions (seed {args.seed})", file=sys.stderr)
    rows = []
    t0 = time.perf_counter()
    for i, gm in enumerate(missions, 1):
        row = run_mission(gm, opts)
        rows.append(row)
        print(progress_line(i, len(missions), row, time.perf_counter() - t0), file=sys.stderr)
    wall = time.perf_counter() - t0
    summary = summarize(rows)
    print()
    print_summary(summary, opts)
    print(f"benchmark wall time {wall:.0f} s")
    if args.json:
        doc = {
            "config": {
                "count": args.count,
                "count_3d": args.count_3d,
                "seed": args.seed,
                "planner_time_s": opts.planner_time,
                "motion": opts.motion,
                "resolution": opts.resolution,
                "spacing": opts.spacing,
                "mip_time_limit_s": opts.time_limit,
                "python": platform.python_version(),
                "machine": platform.machine(),
                "wall_s": wall,
                "paper": PAPER,
            },
            "summary": summary,
            "missions": rows,
        }
        args.json.write_text(json.dumps(doc, indent=2, default=float) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

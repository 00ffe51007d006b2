"""Witnessed missions: feasible missions whose plans are built without our MIP.

Each mission of the 13 bench families comes with a *witness*, a plan that no formulation of ours
wrote, and is kept only when `verify_mission` accepts that plan. A solve that then says
`infeasible` is a false infeasible (a bug report), one that says `no plan` is the discretization's
fault. The witnesses:

* UAVs: waypoints that carry the styles (two points across the side ray in the strip beyond
  `pass SIDE of X`, eight points a loop on a ring around X for `circle X`, as many loops as the
  sweep needs), legs between them straight where the straight line keeps `UAV_CLEARANCE` off
  every obstacle and object, else planned by OMPL (RRT* or BIT*, a drawn seed, an iteration
  budget, so the same seed gives the same path) and shortcut; the polyline resampled and taken
  as the control polygon of a uniform cubic B-spline (start and goal tripled, so it ends on
  them), converted to C2 cubic Bezier segments, the spacing halved until the curve verifies;
* arms: exact link lengths, sampled joint angles, the last two joints closed analytically on the
  target (the target rounded first, so the mission text is short); obstacles drawn near the
  chain but clear of it (`ik`), a chain to a grasp contact stays outside the object;
* bipeds: a walk along an OMPL (or straight) path of the feet's midpoint, each step the largest
  one that keeps inside the reachable octagon and the lateral rule of `m3pdsl.verify.biped`, the
  last one on the goal; no more steps than the MIP has;
* grasps: contacts drawn on the faces until the verifier's force-closure LP and robustness
  radius accept them; a held contact is one a chain reaches.

Compositions couple these: a UAV's goal is an arm's base, a biped's last step an arm's base, an
arm's tip a grasp contact, several UAVs or bipeds meet at one free point (its witness value is in
`plan.points`). Environments come from the bench's own generators (`m3pdsl.bench.modalities`
for footstep, finger-selection and grasp; its `_World` and helpers elsewhere); styles, circles,
`then` chains of 2 and 3, 3 to 4 UAVs and arms near obstacles are drawn here. Every mission is
printed with the project's printer and compiled by the front end, and the compiled mission is the
one verified.

Mission `index` of a family and `seed` depends on `(family, seed, index)` alone.
"""

from __future__ import annotations

import itertools
import math
import statistics
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from m3pdsl.bench import compositions, modalities
from m3pdsl.bench.generate import FAMILIES
from m3pdsl.bench.modalities import Redraw, _boxes
from m3pdsl.bench.ompl import load_ompl, planning_setup
from m3pdsl.bench.uav import _r
from m3pdsl.compiler import compile_text
from m3pdsl.compiler.printer import mission_to_text
from m3pdsl.diagnostics import MissionError
from m3pdsl.geometry import shapes
from m3pdsl.geometry.regions import turning_centre
from m3pdsl.ir import models as ir
from m3pdsl.primitives import ik
from m3pdsl.primitives.footstep import (
    DEFAULT_STEP_LENGTH,
    default_min_separation,
    default_stance_width,
    reach_polytope,
)
from m3pdsl.verify.arm import segment_depth
from m3pdsl.verify.grasp import verify_contacts
from m3pdsl.verify.mission import ArmPlan, GraspPlan, Plan, WalkPlan, verify_mission
from m3pdsl.verify.uav import verify_uav

MAX_ATTEMPTS = 40
UAV_CLEARANCE = 0.07  # legs keep this off every obstacle (mitred offsets: at least this far)
PLANNERS = ("RRT*", "BIT*")
OMPL_ITERATIONS = 2500
ARM_TRIES = 2500
CONTACT_TRIES = 400
MIN_RADIUS = 0.01  # robustness radius of a witness grasp (the MIP asks for 1e-3)
TWO_PI = 2.0 * math.pi
_FAMILY_KEY = {f: k for k, f in enumerate(FAMILIES)}
# UAV style recipes, cycled by index so every family with UAVs gets all of them
RECIPES = ("pass", "circle", "then2", "then3", "circle_then", "two", "none")


@dataclass
class Witnessed:
    """One feasible mission and a plan for it that `verify_mission` accepts."""

    family: str
    index: int
    seed: int
    mission: ir.Mission
    text: str
    plan: Plan
    how: dict[str, str]
    attempts: int
    rejected: list[str] = field(default_factory=list)

    @property
    def id(self) -> str:
        return f"{compositions.slug(self.family)}_{self.index:03d}"

    def plan_json(self) -> dict:
        p = self.plan
        return {
            "paths": {k: v.tolist() for k, v in p.paths.items()},
            "points": {k: np.asarray(v).tolist() for k, v in p.points.items()},
            "arms": {k: a.pivots.tolist() for k, a in p.arms.items()},
            "footsteps": {k: w.steps.tolist() for k, w in p.walks.items()},
            "contacts": {k: g.contacts.tolist() for k, g in p.grasps.items()},
        }


class WitnessError(RuntimeError):
    """No draw of a mission and its witness verified within `MAX_ATTEMPTS`."""


# --------------------------------------------------------------------------------------------
# geometry


def _shape_of(o: ir.Obstacle | ir.GraspObject) -> shapes.ConvexShape:
    s = o.shape
    return shapes.box(s.lower, s.upper) if isinstance(s, ir.Box) else shapes.polygon(s.vertices)


def _principal(x: float) -> float:
    return (x + math.pi) % TWO_PI - math.pi


def _angle(p, c) -> float:
    return math.atan2(float(p[1] - c[1]), float(p[0] - c[0]))


class _Scene:
    """The solids grown by `clearance` (each face pushed out: a superset of the clearance
    neighbourhood) and the workspace shrunk by it, tested in plain Python (OMPL calls back per
    state and per edge)."""

    def __init__(self, lo, hi, solids: Iterable[shapes.ConvexShape], clearance: float):
        self.c = float(clearance)
        self.lo = [float(x) + self.c for x in lo]
        self.hi = [float(x) - self.c for x in hi]
        self.rows = []
        for s in solids:
            norms = np.linalg.norm(s.A, axis=1)
            self.rows.append(
                [
                    (float(a[0]), float(a[1]), float(b) + self.c * float(n))
                    for a, b, n in zip(s.A, s.b, norms, strict=True)
                ]
            )

    def point_ok(self, x) -> bool:
        x0, x1 = float(x[0]), float(x[1])
        if not (self.lo[0] <= x0 <= self.hi[0] and self.lo[1] <= x1 <= self.hi[1]):
            return False
        return not any(all(a0 * x0 + a1 * x1 < b for a0, a1, b in rows) for rows in self.rows)

    def segment_ok(self, p, q) -> bool:
        if not (self.point_ok(p) and self.point_ok(q)):
            return False
        p0, p1 = float(p[0]), float(p[1])
        d0, d1 = float(q[0]) - p0, float(q[1]) - p1
        for rows in self.rows:
            t_in, t_out, hit = 0.0, 1.0, True
            for a0, a1, b in rows:
                num = b - (a0 * p0 + a1 * p1)
                den = a0 * d0 + a1 * d1
                if den == 0.0:
                    if num <= 0.0:
                        hit = False
                        break
                elif den > 0.0:
                    t_out = min(t_out, num / den)
                else:
                    t_in = max(t_in, num / den)
                if t_in >= t_out:
                    hit = False
                    break
            if hit:
                return False
        return True

    def polyline_ok(self, pts: np.ndarray) -> bool:
        return all(self.segment_ok(pts[i], pts[i + 1]) for i in range(len(pts) - 1))


def _chain_gap(P: np.ndarray, solids: Iterable[shapes.ConvexShape]) -> float:
    """A lower bound on how far the chain keeps from the solids (the verifier's depth, negated)."""
    gap = np.inf
    for s in solids:
        for i in range(len(P) - 1):
            gap = min(gap, -segment_depth(P[i], P[i + 1], s)[0])
    return float(gap)


# --------------------------------------------------------------------------------------------
# OMPL legs


def _plan_leg(scene: _Scene, a, b, planner: str, seed: int) -> np.ndarray | None:
    """An OMPL path from a to b (exact edges against the grown solids), or None. OMPL's RNG is
    reseeded for this leg and the planner stops after `OMPL_ITERATIONS` iterations, so the path
    depends on `seed` alone."""
    ob, _, ou = load_ompl()
    ou.RNG.setSeed(int(seed))
    ss, validator = planning_setup(
        scene.lo,
        scene.hi,
        a,
        b,
        lambda s: scene.point_ok((s[0], s[1])),
        planner,
        lambda s1, s2: scene.segment_ok((s1[0], s1[1]), (s2[0], s2[1])),
    )
    count = [0]

    def done() -> bool:
        count[0] += 1
        return count[0] > OMPL_ITERATIONS

    ss.solve(ob.PlannerTerminationCondition(done))
    if not ss.haveExactSolutionPath():
        return None
    path = ss.getSolutionPath()
    pts = np.array([[s[0], s[1]] for s in path.getStates()], float)
    del validator
    pts[0], pts[-1] = a, b
    return pts


def _shortcut(pts: np.ndarray, scene: _Scene) -> np.ndarray:
    """Greedy shortcuts: from each kept vertex, the farthest later vertex it sees."""
    out = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        j = len(pts) - 1
        while j > i + 1 and not scene.segment_ok(pts[i], pts[j]):
            j -= 1
        out.append(pts[j])
        i = j
    return np.array(out)


def _path(rng, scene: _Scene, a, b, used: list[str]) -> np.ndarray:
    """a to b: straight where it is clear, else an OMPL leg, shortcut."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if scene.segment_ok(a, b):
        return np.array([a, b])
    planner = PLANNERS[int(rng.integers(len(PLANNERS)))]
    seed = int(rng.integers(1, 2**31 - 1))
    pts = _plan_leg(scene, a, b, planner, seed)
    if pts is None:
        raise Redraw(f"{planner} found no path from {_fmt(a)} to {_fmt(b)}")
    used.append(planner)
    return _shortcut(pts, scene)


def _fmt(p) -> str:
    return "(" + ", ".join(f"{float(x):.3g}" for x in np.ravel(p)) + ")"


# --------------------------------------------------------------------------------------------
# UAV curves


def _resample(pts: np.ndarray, spacing: float) -> np.ndarray:
    """Every vertex of the polyline, and points between at most `spacing` apart."""
    out = [pts[0]]
    for p, q in itertools.pairwise(pts):
        n = max(1, math.ceil(float(np.linalg.norm(q - p)) / spacing))
        for k in range(1, n + 1):
            out.append(p + (q - p) * (k / n))
    return np.array(out)


def bspline_bezier(points: np.ndarray) -> np.ndarray:
    """The uniform cubic B-spline whose control polygon is `points` with both ends tripled, as
    `(len(points) + 1, 4, d)` cubic Bezier control points: C2 at every joint, starting exactly at
    `points[0]` and ending exactly at `points[-1]`."""
    p = np.asarray(points, float)
    d = np.vstack([p[:1], p[:1], p, p[-1:], p[-1:]])
    P0, P1, P2, P3 = d[:-3], d[1:-2], d[2:-1], d[3:]
    B = np.stack(
        [
            (P0 + 4 * P1 + P2) / 6,
            (2 * P1 + P2) / 3,
            (P1 + 2 * P2) / 3,
            (P1 + 4 * P2 + P3) / 6,
        ],
        axis=1,
    )
    B[1:, 0] = B[:-1, 3]
    B[0, 0], B[-1, 3] = p[0], p[-1]
    return B


_AXIS = {"left": (0, -1.0), "right": (0, 1.0), "below": (1, -1.0), "above": (1, 1.0)}


def _pass_points(rng, scene: _Scene, shape, side: str, prev) -> list[np.ndarray] | None:
    """Two points in the strip beyond `side` of the shape, on either side of its ray (from the
    vertices' mean out through that side), the first on the side `prev` comes from."""
    axis, sign = _AXIS[side]
    other = 1 - axis
    lo, hi = shape.bounds()
    c = shape.vertices.mean(axis=0)
    face = hi[axis] if sign > 0 else lo[axis]
    room = (scene.hi[axis] - face) if sign > 0 else (face - scene.lo[axis])
    if room < 0.13:
        return None
    for _ in range(25):
        gap = rng.uniform(0.12, max(0.125, min(0.7, room - 0.01)))
        delta = rng.uniform(0.08, 0.3)
        a, b = np.zeros(2), np.zeros(2)
        a[axis] = b[axis] = face + sign * gap
        a[other], b[other] = c[other] - delta, c[other] + delta
        if prev[other] > c[other]:
            a, b = b, a
        if scene.segment_ok(a, b):
            return [a, b]
    return None


def _sweep(points, c) -> float:
    return sum(_principal(_angle(q, c) - _angle(p, c)) for p, q in itertools.pairwise(points))


def _circle_points(
    rng, scene: _Scene, shape, st: ir.Style, before, goal
) -> list[np.ndarray] | None:
    """Points on a ring around the shape, eight a loop, in the style's direction, as many as the
    sweep around its turning centre needs (counting the waypoints `before` and the way to `goal`)."""
    c = turning_centre(shape)
    lo, hi = shape.bounds()
    need = TWO_PI * st.times - math.pi / 2
    if st.direction is None:
        sgn = 1.0 if rng.random() < 0.5 else -1.0
    else:
        sgn = 1.0 if st.direction == "ccw" else -1.0
    prev = before[-1]
    for _ in range(8):
        m = rng.uniform(0.12, 0.4)
        x0, y0, x1, y1 = lo[0] - m, lo[1] - m, hi[0] + m, hi[1] + m
        xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        ring = [(x0, y0), (xm, y0), (x1, y0), (x1, ym), (x1, y1), (xm, y1), (x0, y1), (x0, ym)]
        ring = [np.array(p) for p in ring]
        if not all(scene.segment_ok(ring[k], ring[(k + 1) % 8]) for k in range(8)):
            continue
        k = int(np.argmin([np.linalg.norm(p - prev) for p in ring]))
        pts = [ring[k]]
        cum = _sweep([*before, ring[k]], c)
        step = 1 if sgn > 0 else -1
        while len(pts) < 8 * (st.times + 2):
            k = (k + step) % 8
            cum += _principal(_angle(ring[k], c) - _angle(pts[-1], c))
            pts.append(ring[k])
            out = _principal(_angle(goal, c) - _angle(ring[k], c))
            if sgn * cum >= need + 0.3 and sgn * (cum + out) >= need + 0.4:
                return pts
    return None


def _flat_styles(agent: ir.UavAgent, start, goal, shapes_by_name) -> list[ir.Style]:
    """The agent's styles in the order its waypoints visit them: each instruction's sequence in
    order, the instructions by where their first obstacle lies along start -> goal."""
    d = np.asarray(goal, float) - np.asarray(start, float)
    dd = float(d @ d) or 1.0

    def along(ins: ir.Instruction) -> float:
        c = shapes_by_name[ins.sequence[0].obstacle].vertices.mean(axis=0)
        return float((c - start) @ d) / dd

    return [s for ins in sorted(agent.instructions, key=along) for s in ins.sequence]


def _uav_witness(
    rng,
    mission: ir.Mission,
    agent: ir.UavAgent,
    start,
    goal,
    points: dict[str, np.ndarray],
) -> tuple[np.ndarray, str]:
    """A C2 Bezier path for one UAV of `mission` from start to goal through its styles."""
    obstacles = {o.name: _shape_of(o) for o in mission.obstacles}
    solids = list(obstacles.values()) + [_shape_of(o) for o in mission.objects]
    ws = mission.workspace
    scene = _Scene(ws.lower, ws.upper, solids, UAV_CLEARANCE)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    if not (scene.point_ok(start) and scene.point_ok(goal)):
        raise Redraw(f"`{agent.name}`: start or goal within {UAV_CLEARANCE} of a solid")
    way = [start]
    for st in _flat_styles(agent, start, goal, obstacles):
        shape = obstacles[st.obstacle]
        if st.kind == "pass":
            got = _pass_points(rng, scene, shape, st.side.value, way[-1])
        else:
            got = _circle_points(rng, scene, shape, st, way, goal)
        if got is None:
            raise Redraw(f"`{agent.name}`: no room for a witness of {st.kind} {st.obstacle}")
        way += got
    way.append(goal)
    used: list[str] = []
    legs = [_path(rng, scene, a, b, used) for a, b in itertools.pairwise(way)]
    poly = np.vstack([legs[0]] + [leg[1:] for leg in legs[1:]])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(poly, axis=0), axis=1) > 1e-9])
    poly = poly[keep]
    solo = mission.model_copy(
        update={
            "agents": [agent],
            "couplings": [],
            "distances": [],
            "points": [
                p.model_copy(update={"position": [float(x) for x in points[p.name]]})
                if p.position is None and p.name in points
                else p
                for p in mission.points
            ],
        }
    )
    length = float(np.linalg.norm(np.diff(poly, axis=0), axis=1).sum())
    spacing = max(0.3, length / 14)
    why = "no spacing tried"
    for _ in range(5):
        curve = bspline_bezier(_resample(poly, spacing))
        verdict = verify_uav(solo, {agent.name: curve})
        if verdict.ok:
            legs_planned = f"{len(used)} of {len(legs)} legs by OMPL ({', '.join(used)}), shortcut"
            if not used:
                legs_planned = f"{len(legs)} straight leg{'s' if len(legs) > 1 else ''}"
            how = (
                f"{len(way) - 2} style waypoints, {legs_planned}; C2 cubic B-spline "
                f"of {curve.shape[0]} Bezier segments (control spacing {spacing:.3g}, legs "
                f"{UAV_CLEARANCE} off the solids)"
            )
            return curve, how
        why = verdict.failures()[0].detail
        spacing /= 2
    raise Redraw(f"`{agent.name}`: the smoothed path fails: {why[:160]}")


# --------------------------------------------------------------------------------------------
# UAV styles


def _room_for_ring(shape, solids, lo, hi, margin: float = 0.45) -> bool:
    blo, bhi = shape.bounds()
    if np.any(blo - margin < np.asarray(lo)) or np.any(bhi + margin > np.asarray(hi)):
        return False
    probe = shapes.box(blo - margin, bhi + margin)
    return not any(s is not shape and shapes.overlap_depth(probe, s) > -1e-9 for s in solids)


def _draw_styles(
    rng,
    names: list[str],
    solids_by_name: dict[str, shapes.ConvexShape],
    solids: list[shapes.ConvexShape],
    start,
    goal,
    recipe: str,
    lo,
    hi,
    strict: bool = False,
) -> list[ir.Instruction]:
    """Instructions for a UAV flying start -> goal, after `recipe` (see `RECIPES`), on obstacles
    roughly between the two; fewer where the route offers fewer (Redraw instead when `strict`)."""
    if recipe == "none":
        return []
    a, b = np.asarray(start, float), np.asarray(goal, float)
    d = b - a
    dd = float(d @ d)
    natural = ("above", "below") if abs(d[0]) >= abs(d[1]) else ("left", "right")
    crossing = ("left", "right") if natural[0] == "above" else ("above", "below")
    cands = []
    for n in names:
        c = solids_by_name[n].vertices.mean(axis=0)
        t = float((c - a) @ d) / dd
        off = abs(float(d[0] * (c - a)[1] - d[1] * (c - a)[0])) / math.sqrt(dd)
        if 0.08 < t < 0.92 and off < 1.6:
            cands.append((t, n))
    order = rng.permutation(len(cands))
    cands = [cands[i] for i in order]
    ringable = [(t, n) for t, n in cands if _room_for_ring(solids_by_name[n], solids, lo, hi)]
    need = {"pass": 1, "circle": 1, "two": 2, "then2": 2, "then3": 3, "circle_then": 2}[recipe]
    short = len(cands) < need or (recipe in ("circle", "circle_then") and not ringable)
    if short and strict:
        raise Redraw(f"the route offers too few obstacles for the recipe {recipe}")
    if not cands:
        return []

    def pass_style(n: str) -> ir.Style:
        sides = natural if rng.random() < 0.85 else crossing
        return ir.Style(kind="pass", obstacle=n, side=ir.Side(sides[int(rng.integers(2))]))

    def circle_style(n: str, times: int = 1) -> ir.Style:
        turn = [None, "cw", "ccw"][int(rng.integers(3))]
        return ir.Style(kind="circle", obstacle=n, times=times, direction=turn)

    def one(ins: list[ir.Style]) -> list[ir.Instruction]:
        return [ir.Instruction(sequence=ins)]

    if recipe == "pass":
        return one([pass_style(cands[0][1])])
    if recipe == "circle":
        if not ringable:
            return one([pass_style(cands[0][1])])
        return one([circle_style(ringable[0][1], 2 if rng.random() < 0.2 else 1)])
    if recipe == "two":
        return [ir.Instruction(sequence=[pass_style(n)]) for _, n in cands[:2]]
    if recipe in ("then2", "then3"):
        picked = sorted(cands[:need])
        if len(picked) == 1:
            return one([pass_style(picked[0][1])])
        if len(picked) == 3 and rng.random() < 0.6:  # a slalom: the sides alternate
            first = int(rng.integers(2))
            return one(
                [
                    ir.Style(kind="pass", obstacle=n, side=ir.Side(natural[(first + i) % 2]))
                    for i, (_, n) in enumerate(picked)
                ]
            )
        return one([pass_style(n) for _, n in picked])
    # circle_then: circle one obstacle, pass another, in the order the route meets them
    if not ringable:
        return one([pass_style(n) for _, n in sorted(cands[:2])])
    ring_t, ring_n = ringable[0]
    others = [(t, n) for t, n in cands if n != ring_n]
    if not others:
        return one([circle_style(ring_n)])
    t2, n2 = others[0]
    seq = [circle_style(ring_n), pass_style(n2)]
    return one(seq if ring_t <= t2 else seq[::-1])


def _corridor_boxes(rng, a, b, k: int, lo: float, hi: float, size) -> list:
    """`k` boxes near the segment a-b, spread along it, `0.3` apart and from a and b."""
    d = np.asarray(b, float) - np.asarray(a, float)
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for j in range(k):
        for _ in range(60):
            t = (j + 1) / (k + 1) + rng.uniform(-0.08, 0.08)
            s = rng.uniform(*size, 2)
            c = a + t * d + rng.uniform(-0.5, 0.5) * n
            lo_b = np.array([_r(x) for x in c - s / 2])
            hi_b = np.array([_r(x) for x in c + s / 2])
            if np.any(lo_b < lo + 0.45) or np.any(hi_b > hi - 0.45):
                continue
            if any(np.max(np.maximum(o_lo - hi_b, lo_b - o_hi)) < 0.3 for o_lo, o_hi in out):
                continue
            probe = shapes.box(lo_b, hi_b)
            if min(shapes.distance_to_point(probe, p) for p in (a, b)) < 0.35:
                continue
            out.append((lo_b, hi_b))
            break
    return out


# --------------------------------------------------------------------------------------------
# arms


def _two_link(p, target, l1: float, l2: float) -> list[np.ndarray]:
    """The elbow points of a two-link chain from p to target (0, 1 or 2)."""
    d = np.asarray(target, float) - np.asarray(p, float)
    r = float(np.linalg.norm(d))
    if r > l1 + l2 - 1e-9 or r < abs(l1 - l2) + 1e-9 or r < 1e-9:
        return []
    x = (l1 * l1 - l2 * l2 + r * r) / (2 * r)
    h = math.sqrt(max(l1 * l1 - x * x, 0.0))
    u = d / r
    n = np.array([-u[1], u[0]])
    return [p + x * u + h * n, p + x * u - h * n]


def _close(prefix: np.ndarray, target, links) -> list[np.ndarray]:
    """Chains whose first pivots are `prefix` (len(links) - 1 of them) and whose last two links
    end exactly on `target`."""
    out = []
    for elbow in _two_link(prefix[-1], target, links[-2], links[-1]):
        P = np.vstack([prefix, elbow, np.asarray(target, float)])
        out.append(P)
    return out


def _prefix(rng, base, links, heading: float, spread: float = 1.2) -> np.ndarray:
    k = len(links) - 2
    if k <= 0:
        return np.asarray(base, float)[None, :]
    th = heading + np.cumsum(rng.uniform(-spread, spread, k))
    steps = np.column_stack([np.cos(th), np.sin(th)]) * np.asarray(links[:k])[:, None]
    return np.vstack([base, base + np.cumsum(steps, axis=0)])


def _random_chain(rng, base, links) -> np.ndarray:
    th = rng.uniform(0, TWO_PI) + np.cumsum(rng.uniform(-1.2, 1.2, len(links)))
    steps = np.column_stack([np.cos(th), np.sin(th)]) * np.asarray(links)[:, None]
    return np.vstack([base, base + np.cumsum(steps, axis=0)])


def _chain_valid(P, solids, lo, hi, margin: float) -> bool:
    if P.min(axis=0)[0] < lo[0] + 0.01 or P.min(axis=0)[1] < lo[1] + 0.01:
        return False
    if P.max(axis=0)[0] > hi[0] - 0.01 or P.max(axis=0)[1] > hi[1] - 0.01:
        return False
    return all(
        segment_depth(P[i], P[i + 1], s)[0] < -margin for s in solids for i in range(len(P) - 1)
    )


def _holding_valid(P, obj: shapes.ConvexShape, margin: float = 0.02) -> bool:
    """The links keep `margin` off the object but the last, which ends on its boundary and comes
    from outside (its far pivot `0.15` of its length beyond the held face)."""
    for i in range(len(P) - 2):
        if segment_depth(P[i], P[i + 1], obj)[0] > -margin:
            return False
    if segment_depth(P[-2], P[-1], obj)[0] > 1e-9:
        return False
    u = P[-2] - P[-1]
    n = obj.A / np.linalg.norm(obj.A, axis=1)[:, None]
    face = int(np.argmin(np.abs(n @ P[-1] - obj.b / np.linalg.norm(obj.A, axis=1))))
    return float(n[face] @ u) >= 0.15 * float(np.linalg.norm(u))


def _reach(rng, base, target, links, valid: Callable[[np.ndarray], bool], guess=None):
    """A chain of exact `links` from base ending exactly on target that `valid` accepts; the
    first tries keep a guess's directions, the rest sample the joint angles."""
    base, target = np.asarray(base, float), np.asarray(target, float)
    if len(links) < 2:
        return None
    if guess is not None:
        d = np.diff(np.asarray(guess, float), axis=0)
        th = np.arctan2(d[:, 1], d[:, 0])
        k = len(links) - 2
        steps = np.column_stack([np.cos(th[:k]), np.sin(th[:k])]) * np.asarray(links[:k])[:, None]
        prefix = np.vstack([base, base + np.cumsum(steps, axis=0)]) if k else base[None, :]
        sols = _close(prefix, target, links)
        sols.sort(key=lambda P: float(np.linalg.norm(P[-2] - guess[-2])))
        for P in sols:
            if valid(P):
                return P
    toward = _angle(target, base)
    for _ in range(ARM_TRIES):
        prefix = _prefix(rng, base, links, toward + rng.uniform(-2.0, 2.0))
        for P in _close(prefix, target, links):
            if valid(P):
                return P
    return None


def _rounded_chain(rng, base, links, valid, lo_frac=0.35, hi_frac=0.92) -> np.ndarray | None:
    """A valid exact chain from base whose tip is at 2-decimal coordinates."""
    reach = sum(links)
    for _ in range(ARM_TRIES):
        Q = _random_chain(rng, base, links)
        if not lo_frac * reach <= np.linalg.norm(Q[-1] - base) <= hi_frac * reach:
            continue
        if not valid(Q):
            continue
        target = np.array([_r(x) for x in Q[-1]])
        P = _reach(rng, base, target, links, valid, guess=Q)
        if P is not None:
            return P
    return None


def _arm_plan(P: np.ndarray, agent, holds: str | None = None) -> ArmPlan:
    return ArmPlan(np.asarray(P, float), agent.facets or ik.DEFAULT_FACETS, holds)


# --------------------------------------------------------------------------------------------
# walks


def _walk(
    rng, left, right, goal, step_length: float, steps_max: int, solids, lo, hi
) -> tuple[WalkPlan, str]:
    """A walk from the starting feet whose last step lands on goal (see the module docstring)."""
    left, right, goal = (np.asarray(x, float) for x in (left, right, goal))
    L = float(step_length)
    w, dmin = default_stance_width(L), default_min_separation(L)
    e = (left - right) / np.linalg.norm(left - right)
    A, b = reach_polytope(L, e)
    b_in = 0.96 * b
    lat_min = (dmin - w) + 0.02 * L

    def allowed(q, sigma) -> bool:
        return bool(np.all(A @ q <= b_in) and sigma * float(e @ q) >= lat_min)

    foot_scene = _Scene(lo, hi, solids, 0.01)
    v = right + 0.5 * w * e  # the walk's midpoint as step 1 (the right foot) sees it
    clear = w / 2 + 0.02
    scene = _Scene(lo, hi, solids, clear)
    for _ in range(4):
        if scene.point_ok(v) and scene.point_ok(goal):
            break
        clear *= 0.8
        scene = _Scene(lo, hi, solids, clear)
    else:
        raise Redraw("the walk's start or goal has no room for a foot either side")
    used: list[str] = []
    path = _path(rng, scene, v, goal, used)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s_at = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s_at[-1])

    def at(s: float) -> np.ndarray:
        s = min(max(s, 0.0), total)
        return np.array([np.interp(s, s_at, path[:, k]) for k in range(2)])

    steps = [left, right]
    s = 0.0
    while True:
        i = len(steps)
        sigma = 1.0 if i % 2 == 0 else -1.0
        if i >= steps_max + 1:
            raise Redraw(f"the walk needs more than the {steps_max} steps the MIP has")
        if allowed(goal - sigma * 0.5 * w * e - v, sigma):
            steps.append(goal.copy())
            break
        moved = False
        for ds in np.linspace(0.95 * L, 0.04 * L, 24):
            s2 = min(s + ds, total)
            v2 = at(s2)
            foot = v2 + sigma * 0.5 * w * e
            if s2 > s and allowed(v2 - v, sigma) and foot_scene.point_ok(foot):
                steps.append(foot)
                v, s, moved = v2, s2, True
                break
        if not moved:
            raise Redraw(f"the walk is stuck at step {i} ({_fmt(v)})")
    P = np.array(steps)
    how = (
        f"{len(P)} steps walked along "
        + (f"an OMPL {used[0]} path" if used else "the straight line")
        + f" of the feet's midpoint (room {clear:.3g} either side), the last on the goal; the MIP "
        f"has {steps_max}"
    )
    return WalkPlan(P, L, e, dmin, w), how


def _steps_max(a: ir.BipedAgent, left, right, goal) -> int:
    if a.steps is not None:
        return a.steps
    step = a.step_length or DEFAULT_STEP_LENGTH
    mid = 0.5 * (np.asarray(left, float) + np.asarray(right, float))
    far = float(np.linalg.norm(np.asarray(goal, float) - mid))
    return 2 + 2 * math.ceil(far / step) + 2


# --------------------------------------------------------------------------------------------
# grasps


def _face_edges(shape: shapes.ConvexShape):
    v = np.asarray(shape.vertices, float)
    return v, np.roll(v, -1, axis=0)


def _closure_contacts(rng, shape, friction: float, count: int) -> tuple[np.ndarray, float, int]:
    """`count` contacts on the faces that the verifier's force-closure checks accept with a
    robustness radius of at least `MIN_RADIUS`; (contacts, radius, draws)."""
    start, end = _face_edges(shape)
    lengths = np.linalg.norm(end - start, axis=1)
    half = math.atan(friction)
    for k in range(1, CONTACT_TRIES + 1):
        faces = rng.choice(len(start), size=count, p=lengths / lengths.sum())
        t = rng.uniform(0.08, 0.92, count)
        pts = start[faces] + t[:, None] * (end[faces] - start[faces])
        if count == 2:  # the line between two contacts lies in both friction cones
            e = end[faces] - start[faces]
            n = np.column_stack([e[:, 1], -e[:, 0]]) / np.linalg.norm(e, axis=1)[:, None]
            u = (pts[1] - pts[0]) / max(np.linalg.norm(pts[1] - pts[0]), 1e-12)
            if math.acos(np.clip(-(u @ n[0]), -1, 1)) > half - 0.05:
                continue
            if math.acos(np.clip(u @ n[1], -1, 1)) > half - 0.05:
                continue
        checks = verify_contacts("hand", pts, shape, friction)
        if all(c.ok for c in checks):
            radius = next(c.value for c in checks if c.name == "force closure")
            if radius >= MIN_RADIUS:
                return pts, float(radius), k
    raise Redraw(f"no {count} contacts in force closure in {CONTACT_TRIES} draws")


def _held_grasp(rng, base, links, shape, friction, count, solids, lo, hi, margin: float):
    """Contacts in force closure and a chain from base whose tip holds one of them: (chain,
    contacts with the held one first, how)."""
    for _ in range(6):
        pts, radius, draws = _closure_contacts(rng, shape, friction, count)

        def valid(P) -> bool:
            return _chain_valid(P, solids, lo, hi, margin) and _holding_valid(P, shape)

        for j in rng.permutation(count):
            P = _reach(rng, base, pts[j], links, valid)
            if P is None:
                continue
            order = [int(j)] + [i for i in range(count) if i != j]
            contacts = pts[order]
            contacts[0] = P[-1]
            how = (
                f"{count} contacts sampled on the faces ({draws} draws), robustness radius "
                f"{radius:.3g}; contact 0 reached by exact links with sampled joint angles"
            )
            return P, contacts, how
    raise Redraw("no reachable contact among the force-closure grasps drawn")


# --------------------------------------------------------------------------------------------
# the families


def _uav_objective(*names: str, extra=()) -> ir.Objective:
    terms = [ir.Term(measure=ir.Measure.SMOOTHNESS, agents=[n]) for n in names]
    return ir.Objective(sense="minimize", terms=[*extra, *terms])


def _box_obstacles(boxes) -> list[ir.Obstacle]:
    return [
        ir.Obstacle(
            name=f"box{k + 1}", shape=ir.Box(lower=[_r(x) for x in a], upper=[_r(x) for x in b])
        )
        for k, (a, b) in enumerate(boxes)
    ]


def _vec(p) -> list[float]:
    return [float(x) for x in p]


def _free_point(rng, lo, hi, solids, taken=(), apart=0.5, clearance=0.3, far_from=None, far=0.0):
    for _ in range(800):
        p = np.array([_r(x) for x in rng.uniform(lo + 0.3, hi - 0.3, 2)])
        if any(shapes.distance_to_point(s, p) < clearance or s.contains(p) for s in solids):
            continue
        if any(np.linalg.norm(p - q) < apart for q in taken):
            continue
        if far_from is not None and np.linalg.norm(p - far_from) < far:
            continue
        return p
    raise Redraw("no free point")


class _Draw:
    """What a family's draw returns: the mission, its witness plan and how each part was built."""

    def __init__(self):
        self.plan = Plan()
        self.how: dict[str, str] = {}

    def uav(self, rng, mission: ir.Mission, name: str):
        a = mission.agent(name)
        start, goal = self._point(mission, a.start), self._point(mission, a.goal)
        curve, how = _uav_witness(rng, mission, a, start, goal, self.plan.points)
        self.plan.paths[name] = curve
        self.how[name] = how

    def _point(self, mission: ir.Mission, spec):
        if isinstance(spec, ir.Ref):
            for p in mission.points:
                if p.name == spec.name and p.position is not None:
                    return np.asarray(p.position, float)
            return np.asarray(self.plan.points[spec.name], float)
        return np.asarray(spec, float)


def _recipe(rng, index: int) -> str:
    if rng.random() < 0.75:
        return RECIPES[index % len(RECIPES)]
    return RECIPES[int(rng.integers(len(RECIPES)))]


def _uav_family(rng, index: int) -> tuple[ir.Mission, _Draw]:
    half = 3.0 if rng.random() < 0.6 else 4.0
    lo, hi = -half, half
    recipe = _recipe(rng, index)
    n_uavs = 2 if rng.random() < 0.2 else 1
    ends = []
    for _ in range(n_uavs):
        for _ in range(200):
            s = rng.uniform(lo + 0.3, hi - 0.3, 2)
            g = rng.uniform(lo + 0.3, hi - 0.3, 2)
            if np.linalg.norm(g - s) >= 1.25 * half:
                break
        ends.append((np.array([_r(x) for x in s]), np.array([_r(x) for x in g])))
    size = (0.3, 1.0 if half == 3.0 else 1.3)
    k = {"then3": 3, "then2": 2, "circle_then": 2, "two": 2}.get(recipe, 1)
    boxes = _corridor_boxes(rng, *ends[0], k, lo, hi, size) if recipe != "none" else []
    keep = [shapes.box(p - 0.02, p + 0.02) for se in ends for p in se]
    keep += [shapes.box(a, b) for a, b in boxes]
    want = max(0, int(rng.integers(2, 7)) - len(boxes))
    boxes += _boxes(rng, lo, hi, want, size, 0.45, 0.3, keep)
    if len(boxes) < 2:
        raise Redraw("room for fewer than 2 boxes")
    obstacles = _box_obstacles(boxes)
    by_name = {o.name: _shape_of(o) for o in obstacles}
    solids = list(by_name.values())
    agents = []
    for i, (s, g) in enumerate(ends):
        ins = _draw_styles(
            rng, list(by_name), by_name, solids, s, g, recipe, [lo] * 2, [hi] * 2, strict=i == 0
        )
        agents.append(
            ir.UavAgent(name=f"uav{i + 1}", start=_vec(s), goal=_vec(g), instructions=ins)
        )
    mission = ir.Mission(
        workspace=ir.Workspace(lower=[lo, lo], upper=[hi, hi]),
        obstacles=obstacles,
        agents=agents,
        objective=_uav_objective(*(a.name for a in agents)),
    )
    draw = _Draw()
    for a in agents:
        draw.uav(rng, mission, a.name)
    draw.how["recipe"] = recipe
    return mission, draw


def _ik_family(rng, index: int) -> tuple[ir.Mission, _Draw]:
    """An arm whose exact chain passes close to obstacles placed beside it."""
    half = 2.0 if rng.random() < 0.5 else 3.0
    lo, hi = np.array([-half] * 2), np.array([half] * 2)
    links = [_r(x) for x in rng.uniform(0.4, 1.0, int(rng.integers(2, 6)))]
    reach = sum(links)
    if reach > 2 * half:
        links = [_r(x * 2 * half / reach * 0.8) for x in links]
    base = np.array([_r(x) for x in rng.uniform(lo + 0.3, hi - 0.3)])
    P = _rounded_chain(rng, base, links, lambda Q: _chain_valid(Q, [], lo, hi, 0.0))
    if P is None:
        raise Redraw("no chain inside the workspace")
    near = float(rng.choice([0.01, 0.03, 0.06, 0.1, 0.2]))
    boxes: list[tuple[np.ndarray, np.ndarray]] = []
    n_near = int(rng.integers(1, 3))
    for _ in range(300):
        if len(boxes) >= n_near:
            break
        k = int(rng.integers(len(links)))
        x = P[k] + rng.uniform(0.15, 0.85) * (P[k + 1] - P[k])
        u = (P[k + 1] - P[k]) / links[k]
        n = np.array([-u[1], u[0]]) * (1 if rng.random() < 0.5 else -1)
        size = rng.uniform(0.2, 0.8, 2)
        gap = near * rng.uniform(1.0, 1.6)
        centre = x + n * (gap + 0.5 * float(np.abs(n) @ size) + 0.02)
        a = np.array([_r(v) for v in centre - size / 2])
        b = np.array([_r(v) for v in centre + size / 2])
        if np.any(a < lo + 0.05) or np.any(b > hi - 0.05):
            continue
        s = shapes.box(a, b)
        got = _chain_gap(P, [s])
        if not near * 0.5 <= got <= 0.3:
            continue
        if any(np.max(np.maximum(o_lo - b, a - o_hi)) < 0.05 for o_lo, o_hi in boxes):
            continue
        boxes.append((a, b))
    if not boxes:
        raise Redraw("no box beside the chain")
    for _ in range(int(rng.integers(0, 3))):
        more = _boxes(rng, lo[0], hi[0], 1, (0.3, 0.8), 0.1, 0.1)
        if not more:
            continue
        a, b = more[0]
        s = shapes.box(a, b)
        if _chain_gap(P, [s]) < 0.05 or any(
            np.max(np.maximum(o_lo - b, a - o_hi)) < 0.05 for o_lo, o_hi in boxes
        ):
            continue
        boxes.append((a, b))
    obstacles = _box_obstacles(boxes)
    solids = [_shape_of(o) for o in obstacles]
    if _chain_gap(P, solids) <= 1e-3:
        raise Redraw("the rounded boxes touch the chain")
    instructions = []
    if rng.random() < 0.35:
        from m3pdsl.verify.arm import _side_check

        met = [
            (o.name, side)
            for o, s in zip(obstacles, solids, strict=True)
            for side in ("left", "right", "above", "below")
            if _side_check("arm", P, s, side, 0.0).ok
        ]
        if met:
            name, side = met[int(rng.integers(len(met)))]
            instructions.append(
                ir.Instruction(sequence=[ir.Style(kind="pass", obstacle=name, side=ir.Side(side))])
            )
    agent = ir.ArmAgent(
        name="arm", links=links, base=_vec(P[0]), target=_vec(P[-1]), instructions=instructions
    )
    mission = ir.Mission(
        workspace=ir.Workspace(lower=_vec(lo), upper=_vec(hi)),
        obstacles=obstacles,
        agents=[agent],
        objective=ir.Objective(sense="satisfy"),
    )
    draw = _Draw()
    draw.plan.arms["arm"] = _arm_plan(P, agent)
    draw.how["arm"] = (
        f"exact {len(links)}-link chain from sampled joint angles (last two closed on the "
        f"target); {len(boxes)} boxes, the nearest {_chain_gap(P, solids):.3g} from it"
    )
    return mission, draw


def _walk_into(draw: _Draw, rng, mission: ir.Mission, a: ir.BipedAgent, goal, solids):
    ws = mission.workspace
    left, right = np.asarray(a.left, float), np.asarray(a.right, float)
    n = _steps_max(a, left, right, goal)
    walk, how = _walk(
        rng, left, right, goal, a.step_length or DEFAULT_STEP_LENGTH, n, solids, ws.lower, ws.upper
    )
    draw.plan.walks[a.name] = walk
    draw.how[a.name] = how


def _all_solids(mission: ir.Mission) -> list[shapes.ConvexShape]:
    return [_shape_of(o) for o in mission.obstacles] + [_shape_of(o) for o in mission.objects]


def _footstep_family(rng, seed: int, index: int, attempt: int) -> tuple[ir.Mission, _Draw]:
    g = modalities.generate("biped", seed, index, redraw=attempt)
    mission = g.mission
    a = mission.agents[0]
    draw = _Draw()
    _walk_into(draw, rng, mission, a, a.goal, _all_solids(mission))
    return mission, draw


def _fingers_family(rng, seed: int, index: int, attempt: int) -> tuple[ir.Mission, _Draw]:
    g = modalities.generate("fingers", seed, index, redraw=attempt)
    mission = g.mission
    a = mission.agents[0]
    shape = _shape_of(mission.objects[0])
    pts, radius, draws = _closure_contacts(rng, shape, a.friction, a.count)
    draw = _Draw()
    draw.plan.grasps[a.name] = GraspPlan(pts)
    draw.how[a.name] = (
        f"{a.count} contacts sampled on the faces ({draws} draws), robustness radius {radius:.3g}"
    )
    return mission, draw


def _grasp_family(rng, seed: int, index: int, attempt: int) -> tuple[ir.Mission, _Draw]:
    g = modalities.generate("gripper", seed, index, redraw=attempt)
    mission = g.mission
    a = mission.agents[0]
    shape = _shape_of(mission.objects[0])
    ws = mission.workspace
    solids = [_shape_of(o) for o in mission.obstacles]
    P, contacts, how = _held_grasp(
        rng, a.base, a.links, shape, a.friction, a.count or 2, solids, ws.lower, ws.upper, 0.03
    )
    draw = _Draw()
    draw.plan.arms[a.name] = _arm_plan(P, a, holds=a.object)
    draw.plan.grasps[a.name] = GraspPlan(contacts)
    draw.how[a.name] = how
    return mission, draw


def _world(rng, half, size, obstacles=(1, 4), objects=()):
    return compositions._World(
        rng, half, size, objects=objects, knobs=compositions.Knobs(obstacles=obstacles)
    )


def _arm_near(rng) -> float:
    return float(rng.choice([0.02, 0.05, 0.1]))


def _styles_for(rng, w, start, goal, index: int) -> list[ir.Instruction]:
    names = [f"box{k + 1}" for k in range(len(w.boxes))]
    by_name = dict(zip(names, w.obstacles, strict=True))
    recipe = _recipe(rng, index) if rng.random() < 0.7 else "none"
    lo, hi = [w.lo] * 2, [w.hi] * 2
    return _draw_styles(rng, names, by_name, w.solids, start, goal, recipe, lo, hi)


def _arm_in_world(rng, w, where: str):
    """Links, a margin off the boxes, a free base point and an exact chain from it, clear of the
    world's solids by the margin and with its tip off them: (links, margin, base, pivots)."""
    links = compositions._links(rng)
    margin = _arm_near(rng)
    base = w.point()
    P = _rounded_chain(
        rng, base, links, lambda Q: _chain_valid(Q, w.solids, [w.lo] * 2, [w.hi] * 2, margin)
    )
    if P is None or not w.clear(P[-1], 0.05):
        raise Redraw(f"no clear chain from {where}")
    return links, margin, base, P


def _footstep_ik(rng, index: int):
    w = _world(rng, 4.0, (0.5, 1.4))
    links, margin, stance, P = _arm_in_world(rng, w, "the stance")
    target = P[-1]
    left, right, step, steps = compositions._feet(w, stance, [target])
    walker = ir.BipedAgent(
        name="walker",
        left=_vec(left),
        right=_vec(right),
        goal=ir.Ref(name="stance"),
        steps=steps,
        step_length=step,
    )
    arm = ir.ArmAgent(name="arm", links=links, base=ir.Ref(name="stance"), target=_vec(target))
    mission = w.mission(
        [walker, arm],
        compositions._minimize(compositions._term(ir.Measure.STEPS, "walker")),
        ["stance"],
    )
    draw = _Draw()
    draw.plan.points["stance"] = stance
    _walk_into(draw, rng, mission, walker, stance, w.solids)
    draw.plan.arms["arm"] = _arm_plan(P, arm)
    draw.how["arm"] = f"exact chain from the stance, sampled joint angles, {margin:g} off the boxes"
    return mission, draw


def _uav_ik(rng, index: int):
    w = _world(rng, 3.0, (0.4, 1.1))
    links, margin, handoff, P = _arm_in_world(rng, w, "the handoff")
    start = w.point([P[-1]], near=handoff, dist=(1.5, 6.0))
    drone = ir.UavAgent(
        name="drone",
        start=_vec(start),
        goal=ir.Ref(name="handoff"),
        instructions=_styles_for(rng, w, start, handoff, index),
    )
    arm = ir.ArmAgent(name="arm", links=links, base=ir.Ref(name="handoff"), target=_vec(P[-1]))
    mission = w.mission([drone, arm], _uav_objective("drone"), ["handoff"])
    draw = _Draw()
    draw.plan.points["handoff"] = handoff
    draw.uav(rng, mission, "drone")
    draw.plan.arms["arm"] = _arm_plan(P, arm)
    draw.how["arm"] = (
        f"exact chain from the handoff, sampled joint angles, {margin:g} off the boxes"
    )
    return mission, draw


def _footstep_uav(rng, index: int):
    w = _world(rng, 4.0, (0.5, 1.4))
    meet = w.point()
    left, right, step, steps = compositions._feet(w, meet)
    walker = ir.BipedAgent(
        name="walker",
        left=_vec(left),
        right=_vec(right),
        goal=ir.Ref(name="meet"),
        steps=steps,
        step_length=step,
    )
    n_uavs = int(rng.integers(1, 3))
    taken = [left, right]
    agents: list = [walker]
    for i in range(n_uavs):
        s = w.point(taken, near=meet, dist=(1.5, 7.0))
        taken.append(s)
        name = "drone" if n_uavs == 1 else f"drone{i + 1}"
        agents.append(
            ir.UavAgent(
                name=name,
                start=_vec(s),
                goal=ir.Ref(name="meet"),
                instructions=_styles_for(rng, w, s, meet, index + i),
            )
        )
    objective = _uav_objective(
        *(a.name for a in agents[1:]), extra=[compositions._term(ir.Measure.STEPS, "walker")]
    )
    mission = w.mission(agents, objective, ["meet"])
    draw = _Draw()
    draw.plan.points["meet"] = meet
    _walk_into(draw, rng, mission, walker, meet, w.solids)
    for a in agents[1:]:
        draw.uav(rng, mission, a.name)
    return mission, draw


def _multi_uav(rng, index: int):
    w = _world(rng, 3.0, (0.4, 1.1), obstacles=(2, 5))
    meet = w.point()
    n = int(rng.choice([2, 3, 3, 4, 4]))
    taken: list[np.ndarray] = []
    agents = []
    for i in range(n):
        s = w.point(taken, near=meet, dist=(1.5, 6.0))
        taken.append(s)
        styles = _styles_for(rng, w, s, meet, index + i) if rng.random() < 0.6 else []
        agents.append(
            ir.UavAgent(
                name=f"uav{i + 1}", start=_vec(s), goal=ir.Ref(name="meet"), instructions=styles
            )
        )
    distances = []
    if rng.random() < 0.3:
        ang = rng.uniform(0, TWO_PI)
        centre = np.array(
            [_r(x) for x in meet + rng.uniform(0, 0.5) * np.array([math.cos(ang), math.sin(ang)])]
        )
        bound = _r(np.linalg.norm(centre - meet) + rng.uniform(0.3, 1.0))
        distances.append(
            ir.DistanceBound(a=ir.Ref(name="meet"), b=_vec(centre), sense="<=", bound=bound)
        )
    mission = w.mission(
        agents, _uav_objective(*(a.name for a in agents)), ["meet"], distances=distances
    )
    draw = _Draw()
    draw.plan.points["meet"] = meet
    for a in agents:
        draw.uav(rng, mission, a.name)
    return mission, draw


def _multi_footstep(rng, index: int):
    w = _world(rng, 4.0, (0.5, 1.4))
    meet = w.point()
    n = int(rng.integers(2, 4))
    agents = compositions.walkers_to(w, meet, n)
    objective = compositions._minimize(
        *(compositions._term(ir.Measure.STEPS, a.name) for a in agents)
    )
    mission = w.mission(agents, objective, ["meet"])
    draw = _Draw()
    draw.plan.points["meet"] = meet
    for a in agents:
        _walk_into(draw, rng, mission, a, meet, w.solids)
    return mission, draw


def _multi_ik(rng, index: int):
    w = _world(rng, 3.0, (0.4, 1.1))
    target = w.point()
    n = int(rng.integers(2, 4))
    agents, chains, taken = [], [], []
    margin = _arm_near(rng)
    lo, hi = [w.lo] * 2, [w.hi] * 2
    for i in range(n):
        links = compositions._links(rng)

        def valid(Q) -> bool:
            return _chain_valid(Q, w.solids, lo, hi, margin)

        for _ in range(30):
            R = _rounded_chain(rng, target, links[::-1], valid)  # from the target outward
            if R is None:
                continue
            base = R[-1]
            if not w.clear(base, 0.05) or any(np.linalg.norm(base - q) < 0.5 for q in taken):
                continue
            P = _reach(rng, base, target, links, valid, guess=R[::-1])
            if P is not None:
                break
        else:
            raise Redraw("no room for the bases")
        taken.append(base)
        chains.append(P)
        agents.append(
            ir.ArmAgent(
                name=f"arm{i + 1}", links=links, base=_vec(base), target=ir.Ref(name="target")
            )
        )
    mission = w.mission(agents, ir.Objective(sense="satisfy"), ["target"])
    draw = _Draw()
    draw.plan.points["target"] = target
    for a, P in zip(agents, chains, strict=True):
        draw.plan.arms[a.name] = _arm_plan(P, a)
        draw.how[a.name] = f"exact chain to the shared target, sampled joint angles, {margin:g} off"
    return mission, draw


def _hand(rng, shape, obj: str, links, base_ref, gripper: bool):
    friction = _r(rng.uniform(0.5, 1.0))
    count = compositions._hand_count(rng, shape, friction)
    if gripper:
        agent = ir.GripperAgent(
            name="grip", object=obj, links=links, base=base_ref, friction=friction, count=count
        )
        return [agent], [], "grip"
    arm = ir.ArmAgent(name="arm", links=links, base=base_ref)
    hand = ir.FingersAgent(name="hand", object=obj, count=count, friction=friction)
    coupling = ir.Coupling(
        lhs=ir.Ref(name="arm", quantity="target"), rhs=ir.Ref(name="hand", quantity="contact")
    )
    return [arm, hand], [coupling], "hand"


def _grasp_into(draw: _Draw, rng, mission: ir.Mission, base, w, margin: float):
    """The witness of the mission's holder: a gripper, or an arm whose tip holds the fingers'."""
    obj = mission.objects[0]
    shape = _shape_of(obj)
    holder = next(a for a in mission.agents if isinstance(a, ir.GripperAgent | ir.FingersAgent))
    chain_agent = (
        holder
        if isinstance(holder, ir.GripperAgent)
        else next(a for a in mission.agents if isinstance(a, ir.ArmAgent))
    )
    ws = mission.workspace
    P, contacts, how = _held_grasp(
        rng,
        base,
        chain_agent.links,
        shape,
        holder.friction,
        holder.count or 2,
        w.obstacles,
        ws.lower,
        ws.upper,
        margin,
    )
    draw.plan.arms[chain_agent.name] = _arm_plan(P, chain_agent, holds=obj.name)
    draw.plan.grasps[holder.name] = GraspPlan(contacts)
    draw.how[holder.name] = how
    if chain_agent is not holder:
        draw.how[chain_agent.name] = (
            f"exact chain whose tip holds `{holder.name}`'s contact 0, sampled joint angles, "
            f"{margin:g} off the boxes, outside `{obj.name}`"
        )


def _footstep_ik_grasp(rng, index: int):
    verts, shape = compositions._grasp_object(rng)
    w = _world(rng, 4.0, (0.5, 1.4), objects=[verts])
    links = compositions._links(rng)
    stance = compositions._grasp_base(w, shape, links)
    left, right, step, steps = compositions._feet(w, stance)
    walker = ir.BipedAgent(
        name="walker",
        left=_vec(left),
        right=_vec(right),
        goal=ir.Ref(name="stance"),
        steps=steps,
        step_length=step,
    )
    rest, couplings, holder = _hand(rng, shape, "cup", links, ir.Ref(name="stance"), False)
    objective = compositions._minimize(
        compositions._term(ir.Measure.STEPS, "walker"),
        compositions._term(ir.Measure.ROBUSTNESS, holder, -1.0),
    )
    obj = ir.GraspObject(name="cup", shape=ir.Polygon(vertices=verts))
    mission = w.mission([walker, *rest], objective, ["stance"], couplings, objects=[obj])
    draw = _Draw()
    draw.plan.points["stance"] = stance
    _walk_into(draw, rng, mission, walker, stance, w.solids)
    _grasp_into(draw, rng, mission, stance, w, _arm_near(rng))
    return mission, draw


def _uav_ik_grasp(rng, index: int):
    verts, shape = compositions._grasp_object(rng)
    w = _world(rng, 3.0, (0.4, 1.1), objects=[verts])
    links = compositions._links(rng)
    dock = compositions._grasp_base(w, shape, links)
    start = w.point(near=dock, dist=(1.5, 6.0))
    drone = ir.UavAgent(
        name="drone",
        start=_vec(start),
        goal=ir.Ref(name="dock"),
        instructions=_styles_for(rng, w, start, dock, index),
    )
    gripper = rng.random() < 0.5
    rest, couplings, holder = _hand(rng, shape, "part", links, ir.Ref(name="dock"), gripper)
    objective = compositions._minimize(
        compositions._term(ir.Measure.SMOOTHNESS, "drone"),
        compositions._term(ir.Measure.ROBUSTNESS, holder, -1.0),
    )
    obj = ir.GraspObject(name="part", shape=ir.Polygon(vertices=verts))
    mission = w.mission([drone, *rest], objective, ["dock"], couplings, objects=[obj])
    draw = _Draw()
    draw.plan.points["dock"] = dock
    draw.uav(rng, mission, "drone")
    _grasp_into(draw, rng, mission, dock, w, _arm_near(rng))
    return mission, draw


_OWN = {
    "uav": _uav_family,
    "ik": _ik_family,
    "footstep+ik": _footstep_ik,
    "uav+ik": _uav_ik,
    "footstep+uav": _footstep_uav,
    "multi-uav": _multi_uav,
    "multi-footstep": _multi_footstep,
    "multi-ik": _multi_ik,
    "footstep+ik+grasp": _footstep_ik_grasp,
    "uav+ik+grasp": _uav_ik_grasp,
}
_BENCH = {
    "footstep": _footstep_family,
    "finger-selection": _fingers_family,
    "grasp": _grasp_family,
}


def _rebuild(draw: _Draw, checked: ir.Mission) -> Plan:
    """The witness plan with the UAV paths and free points as drawn (the compiled mission has the
    same agents and names)."""
    names = {a.name for a in checked.agents}
    missing = (set(draw.plan.paths) | set(draw.plan.arms) | set(draw.plan.walks)) - names
    if missing:
        raise Redraw(f"the compiled mission lost agents {sorted(missing)}")
    return draw.plan


def witness(family: str, seed: int, index: int) -> Witnessed:
    """Mission `index` of `family` and `seed` with its verified witness; WitnessError when
    `MAX_ATTEMPTS` draws gave none."""
    if family not in _FAMILY_KEY:
        raise ValueError(f"unknown family {family!r}; use one of {', '.join(FAMILIES)}")
    rejected: list[str] = []
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([seed, _FAMILY_KEY[family], index, attempt, 25])
        try:
            if family in _BENCH:
                mission, draw = _BENCH[family](rng, seed, index, attempt)
            else:
                mission, draw = _OWN[family](rng, index)
        except Redraw as why:
            rejected.append(str(why)[:200])
            continue
        except RuntimeError as err:  # a bench generator's own draws all failed
            rejected.append(f"bench draw: {str(err)[:160]}")
            continue
        text = f"# family: {family}\n# witness: {_how_line(draw.how)}\n" + mission_to_text(mission)
        try:
            checked = compile_text(text, f"<{family} {index}>")
        except MissionError as err:
            first = next((d for d in err.diagnostics if d.is_error), None)
            rejected.append(f"check: {first.code}: {first.message}" if first else str(err))
            continue
        plan = _rebuild(draw, checked)
        verdict = verify_mission(checked, plan)
        if not verdict.ok:
            bad = verdict.failures()[0]
            rejected.append(f"verify: {bad.name} [{bad.agent}]: {bad.detail[:160]}")
            continue
        return Witnessed(family, index, seed, checked, text, plan, draw.how, attempt + 1, rejected)
    raise WitnessError(
        f"no witnessed {family} mission for seed {seed}, index {index} in {MAX_ATTEMPTS} draws: "
        + " | ".join(rejected[-3:])
    )


def _how_line(how: dict[str, str]) -> str:
    parts = [f"{k}: {v}" for k, v in how.items() if k != "recipe"]
    if "recipe" in how:
        parts.insert(0, f"recipe {how['recipe']}")
    return "; ".join(parts).replace("\n", " ")


def witnessed_missions(
    n_per_family: int, seed: int, families: Iterable[str] | None = None
) -> Iterator[Witnessed]:
    """`n_per_family` witnessed missions of each family, index by index (family order within an
    index); deterministic in `seed`."""
    fams = list(families) if families is not None else list(FAMILIES)
    bad = [f for f in fams if f not in _FAMILY_KEY]
    if bad:
        raise ValueError(f"unknown families {bad}; use {', '.join(FAMILIES)}")
    for i in range(n_per_family):
        for f in fams:
            yield witness(f, seed, i)


# --------------------------------------------------------------------------------------------
# solving and classifying


OUTCOMES = ("solved", "no_plan", "infeasible", "time_limit", "verify_failed", "error")


def classify(sol) -> str:
    """What a pipeline solve of a witnessed mission says: one of `OUTCOMES`."""
    from m3pdsl.backends import Status

    if sol.status.has_solution:
        return "solved" if sol.verified else "verify_failed"
    if sol.status is getattr(Status, "NO_PLAN", None):
        return "no_plan"
    if sol.status is Status.INFEASIBLE:
        return "infeasible"
    if sol.status is Status.TIME_LIMIT:
        return "time_limit"
    return "error"


def solve_witnessed(family: str, seed: int, index: int, time_limit: float, threads=None) -> dict:
    """Witness mission `index` of `family`, solve it through the pipeline with the defaults and
    `time_limit`, classify the answer: a JSON-ready row (a pool worker's task)."""
    from m3pdsl.pipeline import solve_mission

    t0 = time.perf_counter()
    try:
        w = witness(family, seed, index)
    except WitnessError as err:
        return {"family": family, "index": index, "outcome": "no_witness", "message": str(err)}
    gen_s = time.perf_counter() - t0
    row = {
        "family": family,
        "index": index,
        "id": w.id,
        "text": w.text,
        "how": w.how,
        "attempts": w.attempts,
        "witness": w.plan_json(),
        "witness_s": round(gen_s, 3),
    }
    t1 = time.perf_counter()
    try:
        sol = solve_mission(w.mission, time_limit=time_limit, threads=threads)
    except Exception as err:  # a crash of the stack is an outcome of this mission, not the run's
        row.update(
            outcome="error",
            status="exception",
            message=f"{type(err).__name__}: {str(err)[:500]}",
            solve_s=round(time.perf_counter() - t1, 3),
        )
        return row
    row.update(
        outcome=classify(sol),
        status=sol.status.value,
        message=sol.message[:1000],
        solve_s=round(time.perf_counter() - t1, 3),
        times=sol.times,
    )
    if sol.verdict is not None and not sol.verdict.ok:
        row["failures"] = [f"{c.name} [{c.agent}]: {c.detail}" for c in sol.verdict.failures()]
    return row


def summarize(rows: list[dict], families: Iterable[str] = FAMILIES) -> list[dict]:
    """Per family (and in all): missions, each outcome's count, median and p95 solve time."""
    out = []
    groups = [(f, [r for r in rows if r["family"] == f]) for f in families]
    groups.append(("all", [r for r in rows if "outcome" in r]))
    for f, rs in groups:
        rs = [r for r in rs if r["outcome"] != "no_witness"]
        if not rs and f != "all":
            continue
        times = sorted(r["solve_s"] for r in rs if "solve_s" in r)
        row = {"family": f, "missions": len(rs)}
        for o in OUTCOMES:
            row[o] = sum(r["outcome"] == o for r in rs)
        row["median_s"] = statistics.median(times) if times else None
        row["p95_s"] = (
            times[min(len(times) - 1, math.ceil(0.95 * len(times)) - 1)] if times else None
        )
        out.append(row)
    return out


__all__ = [
    "FAMILIES",
    "OUTCOMES",
    "RECIPES",
    "WitnessError",
    "Witnessed",
    "bspline_bezier",
    "classify",
    "solve_witnessed",
    "summarize",
    "witness",
    "witnessed_missions",
]

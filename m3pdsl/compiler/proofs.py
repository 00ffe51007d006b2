"""Proofs that a mission has no plan, in the mission's own terms.

`infeasible` is a claim about the mission, not about the MIP that a discretization made of it:
a MIP with too few segments, regions, facets or candidate contacts can be infeasible while the
mission has a plan. Each proof here holds for every discretization, because it argues from the
mission's geometry and the plan checks of `verify/` alone:

* a UAV whose start and goal lie in different connected pieces of the free space (the workspace
  less the obstacles and objects, as closed sets: a path may touch an obstacle, not cross it);
* a biped with a fixed `steps` whose goal is farther from both feet than its steps can carry it
  (every step lands in the reach octagon of `step_length` around its nominal placement, which
  is `stance_width` sideways from the other foot);
* a hand with two contacts where no two points of the object's faces see each other inside both
  friction cones (Nguyen's two-finger condition), or frictionless contacts fewer than four (in the
  plane, frictionless force closure needs four);
* an arm or gripper told to lie on a side of an obstacle whose strip lies beyond the reach of its
  links from the base (and from the target: every point of a chain is within the links before it
  of the base and within the links after it of the target).

:func:`prove_infeasible` returns the first proof found, or None: None proves nothing.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.optimize import linprog

from m3pdsl.compiler.lower import _couplings, _value_of, obstacle_shape
from m3pdsl.geometry import shapes
from m3pdsl.ir import models as ir
from m3pdsl.primitives.footstep import (
    DEFAULT_STEP_LENGTH,
    default_stance_width,
    reach_polytope,
)


def prove_infeasible(mission: ir.Mission) -> str | None:
    """A reason, valid at every discretization, why `mission` has no plan; None if none is found."""
    classes, fixed = _couplings(mission)

    def value(node: str) -> np.ndarray | None:
        return _value_of(classes, fixed, node)

    proofs = (
        _walk_too_short,
        _grasp_cannot_close,
        _chain_side_out_of_reach,
        _uav_cut_off,
        _chain_cut_off,
        _circle_against_the_edge,
    )
    for proof in proofs:
        reason = proof(mission, value)
        if reason is not None:
            return reason
    return None


def _fmt(p) -> str:
    return "(" + ", ".join(f"{float(x):.4g}" for x in p) + ")"


# UAVs: free-space connectivity -------------------------------------------------------------------
def _uav_cut_off(mission: ir.Mission, value) -> str | None:
    uavs = [a for a in mission.agents if isinstance(a, ir.UavAgent)]
    if not uavs:
        return None
    blocked = [obstacle_shape(o) for o in [*mission.obstacles, *mission.objects]]
    if not blocked:
        return None
    ws = mission.workspace
    pieces = _free_pieces(ws, mission) if len(ws.lower) == 2 else None
    for a in uavs:
        start, goal = value(f"{a.name}.start"), value(f"{a.name}.goal")
        if start is None or goal is None:
            continue
        if len(ws.lower) == 2:
            where = [_piece_of(pieces, p) for p in (start, goal)]
        else:
            where = _box_cells_3d(ws, blocked, [start, goal])
            if where is None:
                continue
        for q, w, p in zip(("start", "goal"), where, (start, goal), strict=True):
            if w is None:
                return (
                    f"the {q} of `{a.name}` {_fmt(p)} lies inside the obstacles (between "
                    "obstacles that touch, or in one): no path can leave it"
                )
        if where[0] != where[1]:
            return (
                f"the start {_fmt(start)} and the goal {_fmt(goal)} of `{a.name}` lie in different "
                "pieces of the free space: the obstacles wall one of them in, so every path "
                "between them crosses an obstacle; move the goal or an obstacle"
            )
    return None


def _polygons(items) -> dict:
    """Each obstacle or object of a planar mission as a shapely polygon, by name."""
    from shapely import box as sbox
    from shapely.geometry import Polygon

    out = {}
    for o in items:
        s = o.shape
        if isinstance(s, ir.Box):
            out[o.name] = sbox(s.lower[0], s.lower[1], s.upper[0], s.upper[1])
        else:
            out[o.name] = Polygon(s.vertices)
    return out


def _free_pieces(ws: ir.Workspace, mission: ir.Mission, objects: bool = True) -> list:
    """The connected pieces of the planar free space (shapely polygons): the workspace less the
    obstacles (and the objects, with `objects`)."""
    from shapely import box as sbox
    from shapely import unary_union

    items = [*mission.obstacles, *(mission.objects if objects else [])]
    free = sbox(ws.lower[0], ws.lower[1], ws.upper[0], ws.upper[1]).difference(
        unary_union(list(_polygons(items).values()))
    )
    return list(getattr(free, "geoms", [free]))


def _chain_cut_off(mission: ir.Mission, value) -> str | None:
    """An arm whose base and target lie in different pieces of the free space: its chain is a
    curve from one to the other, so some link crosses an obstacle."""
    if len(mission.workspace.lower) != 2 or not mission.obstacles:
        return None
    pieces = None
    for a in mission.agents:
        if not isinstance(a, ir.ArmAgent):
            continue
        base, target = value(f"{a.name}.base"), value(f"{a.name}.target")
        if base is None or target is None:
            continue
        pieces = pieces or _free_pieces(mission.workspace, mission, objects=False)
        where = [_piece_of(pieces, p) for p in (base, target)]
        if None not in where and where[0] != where[1]:
            return (
                f"the arm `{a.name}` cannot reach its target {_fmt(target)}: the target and the "
                f"base {_fmt(base)} lie in different pieces of the free space, walled off from "
                "each other, so every chain between them crosses an obstacle; move the target "
                "or an obstacle"
            )
    return None


def _circle_against_the_edge(mission: ir.Mission, value) -> str | None:
    """A circle around an obstacle that touches the workspace's edge, alone or through obstacles
    that touch it: a closed path around it would have to pass between them and the edge."""
    if len(mission.workspace.lower) != 2:
        return None
    from shapely import box as sbox
    from shapely import unary_union

    circled = {
        s.obstacle
        for a in mission.agents
        for ins in getattr(a, "instructions", [])
        for s in ins.sequence
        if s.kind == "circle"
    }
    if not circled:
        return None
    polys = _polygons([*mission.obstacles, *mission.objects])
    union = unary_union(list(polys.values()))
    clusters = list(getattr(union, "geoms", [union]))
    ws = mission.workspace
    edge = sbox(ws.lower[0], ws.lower[1], ws.upper[0], ws.upper[1]).exterior
    for name in sorted(circled):
        cluster = next((c for c in clusters if c.intersects(polys[name])), None)
        if cluster is not None and cluster.intersects(edge):
            alone = cluster.equals(polys[name])
            how = "it touches" if alone else "it and the obstacles it touches reach"
            return (
                f"there is no room to circle `{name}`: {how} the workspace's edge, so no closed "
                "path in the free space goes around it; drop the circle or move the obstacle"
            )
    return None


def _piece_of(pieces: list, p) -> int | None:
    from shapely.geometry import Point

    pt = Point(float(p[0]), float(p[1]))
    for k, piece in enumerate(pieces):
        if piece.intersects(pt):
            return k
    return None


def _box_cells_3d(ws: ir.Workspace, blocked: list[shapes.ConvexShape], pts) -> list | None:
    """The component of each point in the free space of a box world, by coordinate compression:
    the box faces cut the workspace into cells that are each inside a box or outside all, and
    free cells sharing a face are joined. None where an obstacle is not an axis-aligned box."""
    boxes = []
    for s in blocked:
        lo, hi = s.bounds()
        if len(s.b) != 2 * s.dim:
            return None
        boxes.append((lo, hi))
    lower, upper = np.asarray(ws.lower, float), np.asarray(ws.upper, float)
    cuts = []
    for d in range(3):
        c = {lower[d], upper[d]}
        for lo, hi in boxes:
            c.update(float(np.clip(v, lower[d], upper[d])) for v in (lo[d], hi[d]))
        cuts.append(np.array(sorted(c)))
    shape = tuple(len(c) - 1 for c in cuts)
    if math.prod(shape) > 2_000_000:
        return None
    mids = np.meshgrid(*[(c[:-1] + c[1:]) / 2 for c in cuts], indexing="ij")
    free = np.ones(shape, bool)
    for lo, hi in boxes:
        inside = np.ones(shape, bool)
        for d in range(3):
            inside &= (mids[d] > lo[d]) & (mids[d] < hi[d])
        free &= ~inside
    from scipy.ndimage import label

    labels, _ = label(free)  # face adjacency in 3D
    out = []
    for p in pts:
        # a point may sit on cell boundaries: any free cell whose closure holds it
        ranges = []
        for d in range(3):
            i = np.searchsorted(cuts[d], p[d], side="right") - 1
            lo_i = max(0, min(i, shape[d] - 1))
            near = {lo_i}
            if np.isclose(cuts[d][min(i, len(cuts[d]) - 1)], p[d]) and i - 1 >= 0:
                near.add(i - 1)
            ranges.append(sorted(k for k in near if 0 <= k < shape[d]))
        found = {int(labels[c]) for c in itertools.product(*ranges) if labels[c] > 0}
        out.append(min(found) if len(found) == 1 else (None if not found else -1))
    if any(w == -1 for w in out):
        return None  # a point on the border of two pieces: no claim
    return out


# bipeds: distance against steps ------------------------------------------------------------------
def _walk_too_short(mission: ir.Mission, value) -> str | None:
    """Each step lands within the reach octagon around its nominal placement (the other foot
    plus the stance width sideways), so along any direction u it advances at most
    `h(u) + w |e . u|`, h the octagon's support function; a fixed `steps` allows `steps - 2`
    of them after the two starting feet, from whichever foot moves last of the two."""
    for a in mission.agents:
        if not isinstance(a, ir.BipedAgent) or a.steps is None:
            continue
        left, right, goal = (value(f"{a.name}.{q}") for q in ("left", "right", "goal"))
        if left is None or right is None or goal is None or np.allclose(left, right):
            continue
        step = a.step_length or DEFAULT_STEP_LENGTH
        width = default_stance_width(step)
        e = (left - right) / np.linalg.norm(left - right)
        A, b = reach_polytope(step, e)
        short = []
        for foot in (left, right):
            gap = goal - foot
            dist = float(np.linalg.norm(gap))
            if dist <= 1e-9:
                break
            u = gap / dist
            best = linprog(-u, A_ub=A, b_ub=b, bounds=[(None, None)] * 2, method="highs")
            per = float(-best.fun) + width * abs(float(e @ u))
            reach = (a.steps - 2) * max(per, 0.0)
            if dist <= reach * (1 + 1e-9) + 1e-9:
                break
            short.append((dist, per, reach))
        else:
            dist, per, reach = min(short)
            need = 2 + math.ceil(dist / per)
            return (
                f"the biped `{a.name}` cannot reach its goal {_fmt(goal)} in `steps {a.steps}`: "
                f"the goal is {dist:.4g} from its nearer foot, and {a.steps - 2} steps advance "
                f"at most {per:.4g} each that way (the reach of step_length {step:g} around "
                f"each nominal placement), {reach:.4g} in all; give `steps {need}` or more"
            )
    return None


# hands: two-finger force closure -----------------------------------------------------------------
def _grasp_cannot_close(mission: ir.Mission, value) -> str | None:
    objects = {o.name: obstacle_shape(o) for o in mission.objects}
    for a in mission.agents:
        if not isinstance(a, ir.FingersAgent | ir.GripperAgent):
            continue
        count = a.count if isinstance(a, ir.FingersAgent) else (a.count or 2)
        shape = objects[a.object]
        if a.friction == 0 and count <= 3:
            return (
                f"`{a.name}` has {count} frictionless contacts on `{a.object}`: in the plane, "
                "force closure without friction needs at least 4 contacts; give `count 4` or a "
                "positive `friction`"
            )
        if count == 2 and not _two_contacts_can_close(shape, a.friction):
            half = math.degrees(math.atan(a.friction))
            return (
                f"no two points on the faces of `{a.object}` hold it in force closure with "
                f"friction {a.friction:g} (friction cones of {half:.3g} degrees): the line "
                "between two contacts must lie inside both cones, and it cannot on this shape; "
                "give `count 3` or more, or a higher `friction`"
            )
    return None


def _two_contacts_can_close(shape: shapes.ConvexShape, friction: float) -> bool:
    """Nguyen's condition, over every pair of faces: points p, q on faces i, j with d = q - p
    inside the friction cone of p's inward normal and -d inside that of q's. Decided by one LP per
    pair (maximize d's inward component at p over the closed cones); closed cones over-admit, so
    False is a proof."""
    v = np.asarray(shape.vertices, float)
    if shapes.signed_area(v) < 0:
        v = v[::-1]
    e = np.roll(v, -1, axis=0) - v
    lengths = np.linalg.norm(e, axis=1)
    t = e / lengths[:, None]
    n = np.column_stack([t[:, 1], -t[:, 0]])  # outward for a counter-clockwise polygon
    mu = float(friction)
    for i, j in itertools.permutations(range(len(v)), 2):
        # d = (v_j - v_i) + u e_j - s e_i over x = (s, u) in [0, 1]^2
        base = v[j] - v[i]
        D = np.column_stack([-e[i], e[j]])  # d = base + D x
        rows, rhs = [], []
        for normal, tangent, sign in ((n[i], t[i], -1.0), (n[j], t[j], 1.0)):
            # inward push at p is -n_i (so -d . n_i >= |d . t_i| / mu); at q, -d against -n_j
            push = sign * normal  # the component that must be positive: push . d >= 0
            for tsign in (1.0, -1.0):
                # tsign * (d . tangent) <= mu * (push . d)
                g = tsign * tangent - mu * push
                rows.append(g @ D)
                rhs.append(-(g @ base))
        c = n[i] @ D  # maximize -n_i . d  <=>  minimize n_i . d
        res = linprog(
            c, A_ub=np.array(rows), b_ub=np.array(rhs), bounds=[(0, 1), (0, 1)], method="highs"
        )
        if res.status == 0 and -(n[i] @ (base + D @ res.x)) > 1e-9:
            return True
    return False


# arms and grippers: side strips against reach ----------------------------------------------------
def _chain_side_out_of_reach(mission: ir.Mission, value) -> str | None:
    obstacles = {o.name: obstacle_shape(o) for o in mission.obstacles}
    for a in mission.agents:
        if not isinstance(a, ir.ArmAgent | ir.GripperAgent) or not a.instructions:
            continue
        base = value(f"{a.name}.base")
        if base is None:
            continue
        target = value(f"{a.name}.target") if isinstance(a, ir.ArmAgent) else None
        reach = float(sum(a.links))
        for ins in a.instructions:
            for s in ins.sequence:
                if s.kind != "pass" or s.obstacle not in obstacles:
                    continue
                side = s.side.value
                if side not in shapes.SIDES_2D:
                    continue
                lo, hi = shapes.side_strip(obstacles[s.obstacle], side)
                lo = np.maximum(lo, mission.workspace.lower)
                hi = np.minimum(hi, mission.workspace.upper)
                far = _box_distance(base, lo, hi)
                if target is not None:
                    far += _box_distance(target, lo, hi)
                if far > reach + 1e-9:
                    of = " of" if side in ("left", "right") else ""
                    ends = "its base and target" if target is not None else "its base"
                    return (
                        f"the {a.modality} `{a.name}` cannot `pass {side}{of} {s.obstacle}`: no "
                        f"point of a chain of total length {reach:.4g} reaches the strip "
                        f"{side} of `{s.obstacle}` from {ends} ({far:.4g} needed); move the base"
                        " or the target, or drop the instruction"
                    )
    return None


def _box_distance(p, lo, hi) -> float:
    p = np.asarray(p, float)
    return float(np.linalg.norm(p - np.clip(p, lo, hi)))

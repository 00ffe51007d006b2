"""Seeded random single-modality missions (arm, biped, fingers, gripper): `benchmarks/modalities.py`'s
and LLMM3P Bench's.

Mission `index` of a modality and `seed` depends on `(modality, seed, index)` alone. Like
`m3pdsl.bench.uav`, each is built as pydantic IR, printed with `mission_to_text` and parsed back with
`compile_text`; a draw the checker (or the generator's own geometry tests) rejects is drawn again,
the reason kept in `rejected`. Missions are made feasible by construction where that is cheap to
arrange, never by solving them:

* arm: workspace [-3, 3]^2, 1 to 4 boxes (sides 0.3 to 1.0), 2 to 5 links of 0.4 to 1.0; the base
  is a free point and the target the tip of a random exact-length configuration that keeps
  `ARM_MARGIN` clear of every box and the wall, between 0.35 and 0.9 of the reach from the base
  (about half the time one whose straight base-target line is blocked by a box). For about
  `ARM_STYLE_SHARE` of them the configuration is drawn with one of its sub-segments (between the
  compiler's collision points) inside the side box of a box near the base-target line, and the
  mission gets that `pass SIDE of NAME` (when such a configuration turns up). The configuration
  is kept in `info["witness"]`. Facets and samples are left to the compiler; `satisfy`.
* biped: workspace [-5, 15]^2, 1 to 4 boxes (sides 0.8 to 2.5; about 60% with one near the middle
  of the route), feet 0.4 to 0.6 apart, a goal 4 to 12 from their midpoint; mostly facing the goal
  (within 45 degrees), a quarter of them any way (the lateral direction is right to left foot, so
  sideways walks are slow). Half give `steps` (2 + 2 ceil(d / step) + 2, the compiler's own rule)
  and half leave it out; half give a `step_length` of 1.0 to 1.5. `minimize steps + 0.1 length`.
* fingers: workspace [-2, 2]^2, no obstacles, a convex polygon of 3 to 6 vertices at sorted random
  angles on a rotated ellipse (semi-axes 0.5 to 1.5), count 2 to 4, friction 0.4 to 1.0, the
  compiler's default resolution; a two-finger draw is kept only if two of the compiler's
  candidate contacts are force closure (their line inside both friction cones).
  `maximize robustness`.
* gripper: workspace [-3, 3]^2, a smaller polygon (semi-axes 0.25 to 0.5), 1 to 3 boxes kept 0.3
  off it, 2 to 4 links of 0.4 to 0.9, a free base 0.3 to 0.75 of the reach from the object with a
  clear straight line to its nearest candidate contact, friction 0.5 to 1.0, count 2 or 3 (two
  under the same closure test). `maximize robustness`.

:func:`generate` takes `obstacles` (an inclusive range for the number of boxes: the arm's,
biped's or gripper's; a draw with fewer is drawn again) and `infeasible=True` for a mission that
is infeasible by design and still passes the checker: a biped with too few `steps` for the
distance (each transition moves a foot at most `step_length` beyond its nominal stance offset,
so `(steps - 2) * 4/3 * step_length + width / 2 < distance` rules a walk out), fingers or a
gripper with two contacts on a triangle that no two contacts hold in force closure even with a
much higher friction (`NO_CLOSURE_SLACK`). Arms are left out: a target beyond reach is the
checker's to catch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from m3pdsl.bench.uav import _box_distance, _r
from m3pdsl.compiler import compile_text
from m3pdsl.compiler.lower import DEFAULT_SAMPLES, DEFAULT_SIDE_WIDTH, default_resolution
from m3pdsl.compiler.printer import mission_to_text
from m3pdsl.diagnostics import MissionError
from m3pdsl.geometry import shapes
from m3pdsl.geometry.objects import sample_boundary
from m3pdsl.geometry.regions import side_boxes
from m3pdsl.ir import models as ir
from m3pdsl.primitives.footstep import DEFAULT_STEP_LENGTH, STANCE_RATIO
from m3pdsl.verify.arm import segment_depth

MODALITIES = ("arm", "biped", "fingers", "gripper")
MAX_ATTEMPTS = 50
CLEARANCE = 0.3  # points (base, target, feet, goal) from every box
ARM_MARGIN = 0.1
SIDE_MARGIN = 0.03  # inside a side box (0.2 wide): about the projection clearance of a link
ARM_STYLE_SHARE = 0.6
NEAR = 1.0  # how far from the base-target line a styled obstacle's centre may lie
BLOCKED_SHARE = 0.5
CONFIG_TRIES = 3000
CLOSURE_MARGIN = 0.05  # radians inside the friction cone for the two-finger test
NO_CLOSURE_FRICTION = (0.1, 0.3)  # an infeasible grasp's friction
NO_CLOSURE_SLACK = 0.3  # ... and no two-finger closure even with this much more friction


@dataclass
class GeneratedMission:
    id: str
    modality: str
    mission: ir.Mission
    text: str
    attempts: int
    info: dict = field(default_factory=dict)
    rejected: list[str] = field(default_factory=list)

    def meta(self) -> dict:
        return {
            "id": self.id,
            "modality": self.modality,
            "attempts": self.attempts,
            "rejected": self.rejected,
            **self.info,
        }


class Redraw(Exception):
    """The draw cannot be completed; the reason is recorded and the mission drawn again."""


def _boxes(rng, lo, hi, want, size, wall, gap, keep_off=()) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to `want` axis-aligned boxes with sides in `size`, `wall` inside the workspace, `gap`
    apart along some axis, and at least CLEARANCE from each shape in `keep_off` (a shape keeps a
    box off when no vertex of either lies within CLEARANCE of the other and they do not overlap)."""
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(400):
        if len(out) == want:
            break
        s = rng.uniform(*size, size=2)
        a = np.array([_r(rng.uniform(lo + wall, hi - wall - si)) for si in s])
        b = np.array([_r(x + si) for x, si in zip(a, s, strict=True)])
        if any(np.max(np.maximum(o_lo - b, a - o_hi)) < gap - 1e-9 for o_lo, o_hi in out):
            continue
        if any(_shape_distance(shapes.box(a, b), k) < CLEARANCE for k in keep_off):
            continue
        out.append((a, b))
    return out


def _shape_distance(p: shapes.ConvexShape, q: shapes.ConvexShape) -> float:
    """Distance between two convex polygons (0 when they overlap): attained at a vertex."""
    if shapes.overlap_depth(p, q) > -1e-9:
        return 0.0
    return min(
        min(shapes.distance_to_point(q, v) for v in p.vertices),
        min(shapes.distance_to_point(p, v) for v in q.vertices),
    )


def _free_point(rng, lo, hi, boxes, margin=0.2, clearance=CLEARANCE) -> np.ndarray:
    for _ in range(500):
        p = np.array([_r(rng.uniform(lo + margin, hi - margin)) for _ in range(2)])
        if all(_box_distance(p, a, b) >= clearance for a, b in boxes):
            return p
    raise Redraw("draw: no free point")


def _chain_clear(P: np.ndarray, obstacles, lo: float, hi: float, margin: float) -> bool:
    if P.min() < lo + margin or P.max() > hi - margin:
        return False
    return all(
        segment_depth(P[i], P[i + 1], o)[0] < -margin for o in obstacles for i in range(len(P) - 1)
    )


def _collision_points(P: np.ndarray, samples: int = DEFAULT_SAMPLES) -> np.ndarray:
    """The pivots and `samples` evenly spaced points inside each link, in chain order (the
    compiler's collision points: consecutive ones bound the sub-segments it keeps in regions)."""
    t = np.arange(samples + 1)[:, None] / (samples + 1)
    inner = [P[i] + t * (P[i + 1] - P[i]) for i in range(len(P) - 1)]
    return np.vstack([*inner, P[-1:]])


def _styles_met(P, base, tip, boxes, sides) -> list[tuple[int, str]]:
    """(obstacle, side) pairs for an obstacle near the base-target line such that one of the
    chain's sub-segments lies in a side box (shrunk by SIDE_MARGIN): `pass SIDE of` it holds for
    this configuration as the compiler formulates it, not only as the verifier checks it."""
    line = tip - base
    pts = _collision_points(P)
    out = []
    for k, side, regions in sides:
        c = 0.5 * (boxes[k][0] + boxes[k][1])
        along = float((c - base) @ line) / float(line @ line)
        off = abs(float(line[0] * (c - base)[1] - line[1] * (c - base)[0])) / float(
            np.linalg.norm(line)
        )
        if not (0.1 < along < 0.9 and off < NEAR):
            continue
        for r in regions:
            inside = np.all(pts @ r.A.T <= r.b - SIDE_MARGIN * np.linalg.norm(r.A, axis=1), axis=1)
            if np.any(inside[:-1] & inside[1:]):
                out.append((k, side))
                break
    return out


def _mission(ws, boxes, agent, objective, objects=()) -> ir.Mission:
    return ir.Mission(
        workspace=ir.Workspace(lower=[ws[0], ws[0]], upper=[ws[1], ws[1]]),
        obstacles=[
            ir.Obstacle(
                name=f"box{k + 1}",
                shape=ir.Box(lower=[_r(x) for x in a], upper=[_r(x) for x in b]),
            )
            for k, (a, b) in enumerate(boxes)
        ],
        objects=list(objects),
        agents=[agent],
        objective=objective,
    )


def _links(rng, n_range, length_range) -> list[float]:
    return [_r(x) for x in rng.uniform(*length_range, int(rng.integers(*n_range)))]


# arm ---------------------------------------------------------------------------------------------
ARM_WS = (-3.0, 3.0)


def _enough(boxes, count) -> None:
    if len(boxes) < count[0]:
        raise Redraw(f"draw: room for {len(boxes)} boxes, fewer than {count[0]}")


def _draw_arm(rng: np.random.Generator, count=(1, 4), infeasible=False) -> tuple[ir.Mission, dict]:
    if infeasible:
        raise ValueError(
            "an arm is not drawn infeasible: the checker catches a target out of reach"
        )
    lo, hi = ARM_WS
    boxes = _boxes(rng, lo, hi, int(rng.integers(count[0], count[1] + 1)), (0.3, 1.0), 0.3, 0.25)
    _enough(boxes, count)
    obstacles = [shapes.box(a, b) for a, b in boxes]
    links = _links(rng, (2, 6), (0.4, 1.0))
    reach = sum(links)
    base = _free_point(rng, lo, hi, boxes)
    sides = []  # (obstacle, side, its side boxes) wherever the compiler finds room
    for k, o in enumerate(obstacles):
        for side in ("left", "right", "above", "below"):
            got = side_boxes(
                o, side, f"box{k + 1}", [lo] * 2, [hi] * 2, DEFAULT_SIDE_WIDTH, obstacles
            )
            if not isinstance(got, str):
                sides.append((k, side, (got.main, *got.ends)))
    want_blocked = rng.random() < BLOCKED_SHARE
    want_style = rng.random() < ARM_STYLE_SHARE
    P, blocked, styles = None, False, []
    for k in range(CONFIG_TRIES):
        heading = np.cumsum(rng.uniform(-1.2, 1.2, len(links))) + rng.uniform(0, 2 * np.pi)
        d = np.column_stack([np.cos(heading), np.sin(heading)]) * np.asarray(links)[:, None]
        Q = np.vstack([base, base + np.cumsum(d, axis=0)])
        tip = np.array([_r(x) for x in Q[-1]])
        if not 0.35 * reach <= np.linalg.norm(tip - base) <= 0.9 * reach:
            continue
        if any(_box_distance(tip, a, b) < CLEARANCE for a, b in boxes):
            continue
        if not _chain_clear(Q, obstacles, lo, hi, ARM_MARGIN):
            continue
        hit = any(segment_depth(base, tip, o)[0] > 0 for o in obstacles)
        if want_blocked and not hit and k < CONFIG_TRIES // 3:
            continue
        got = _styles_met(Q, base, tip, boxes, sides) if want_style else []
        if want_style and not got and k < 2 * CONFIG_TRIES // 3:
            continue
        P, blocked, styles = Q, hit, got
        break
    if P is None:
        raise Redraw("draw: no clear configuration for the arm")
    target = np.array([_r(x) for x in P[-1]])

    instructions = []
    if styles:
        k, side = styles[int(rng.integers(len(styles)))]
        instructions.append(
            ir.Instruction(
                sequence=[ir.Style(kind="pass", obstacle=f"box{k + 1}", side=ir.Side(side))]
            )
        )
    agent = ir.ArmAgent(
        name="arm",
        links=links,
        base=base.tolist(),
        target=target.tolist(),
        instructions=instructions,
    )
    info = {
        "obstacles": len(boxes),
        "links": len(links),
        "reach": _r(reach),
        "distance": _r(np.linalg.norm(target - base)),
        "blocked": blocked,
        "witness": [[round(float(x), 4) for x in p] for p in P],  # an exact clear configuration
        "style": (
            None
            if not instructions
            else f"{instructions[0].sequence[0].side.value} of {instructions[0].sequence[0].obstacle}"
        ),
    }
    return _mission(ARM_WS, boxes, agent, ir.Objective(sense="satisfy")), info


# biped -------------------------------------------------------------------------------------------
BIPED_WS = (-5.0, 15.0)


def _draw_biped(
    rng: np.random.Generator, count=(1, 4), infeasible=False
) -> tuple[ir.Mission, dict]:
    lo, hi = BIPED_WS
    for _ in range(200):
        mid = rng.uniform(lo + 1.0, hi - 1.0, 2)
        dist = rng.uniform(4.0, 12.0)
        ang = rng.uniform(0, 2 * np.pi)
        goal = np.array([_r(x) for x in mid + dist * np.array([np.cos(ang), np.sin(ang)])])
        if goal.min() >= lo + 0.5 and goal.max() <= hi - 0.5:
            break
    else:
        raise Redraw("draw: no goal in the workspace")
    sideways = rng.random() < 0.25
    face = rng.uniform(0, 2 * np.pi) if sideways else ang + rng.uniform(-np.pi / 4, np.pi / 4)
    forward = np.array([np.cos(face), np.sin(face)])
    e_lat = np.array([-forward[1], forward[0]])  # right foot to left foot
    width = rng.uniform(0.4, 0.6)
    left = np.array([_r(x) for x in mid + 0.5 * width * e_lat])
    right = np.array([_r(x) for x in mid - 0.5 * width * e_lat])
    points = [left, right, goal]

    want = int(rng.integers(count[0], count[1] + 1))
    boxes: list[tuple[np.ndarray, np.ndarray]] = []
    if rng.random() < 0.6:
        # one box near the middle of the route, clear of the feet and the goal
        for _ in range(100):
            c = mid + rng.uniform(0.3, 0.7) * (goal - mid) + rng.uniform(-1.0, 1.0, 2)
            s = rng.uniform(0.8, 2.5, 2)
            a = np.array([_r(x) for x in c - s / 2])
            b = np.array([_r(x) for x in c + s / 2])
            if a.min() < lo + 0.5 or b.max() > hi - 0.5:
                continue
            if all(_box_distance(p, a, b) >= 2 * CLEARANCE for p in points):
                boxes.append((a, b))
                break
    keep_off = [shapes.box(p - CLEARANCE, p + CLEARANCE) for p in points]
    keep_off += [shapes.box(a - 0.2, b + 0.2) for a, b in boxes]
    boxes += _boxes(rng, lo, hi, want - len(boxes), (0.8, 2.5), 0.5, 0.5, keep_off)
    if not boxes:
        raise Redraw("draw: no room for a box")
    _enough(boxes, count)

    step = None if rng.random() < 0.5 else _r(round(rng.uniform(1.0, 1.5), 1))
    far = float(np.linalg.norm(goal - 0.5 * (left + right)))
    steps = None
    if infeasible:
        steps = too_few_steps(far, step or DEFAULT_STEP_LENGTH, float(np.linalg.norm(left - right)))
    elif rng.random() < 0.5:
        steps = 2 + 2 * math.ceil(far / (step or DEFAULT_STEP_LENGTH)) + 2
    agent = ir.BipedAgent(
        name="walker",
        left=left.tolist(),
        right=right.tolist(),
        goal=goal.tolist(),
        steps=steps,
        step_length=step,
    )
    objective = ir.Objective(
        sense="minimize",
        terms=[
            ir.Term(measure=ir.Measure.STEPS, agents=["walker"]),
            ir.Term(weight=0.1, measure=ir.Measure.LENGTH, agents=["walker"]),
        ],
    )
    heading = (np.degrees(face - ang) + 180) % 360 - 180
    info = {
        "obstacles": len(boxes),
        "distance": _r(far),
        "heading_deg": _r(heading),
        "steps": steps,
        "step_length": step,
        "infeasible": "too few steps" if infeasible else None,
    }
    return _mission(BIPED_WS, boxes, agent, objective), info


def too_few_steps(distance: float, step_length: float, width: float) -> int:
    """A `steps` (at least 3, the language's minimum) that cannot cover `distance` from the feet's
    midpoint: every transition moves a foot at most `step_length` beyond its nominal placement
    (the other foot plus `STANCE_RATIO * step_length` sideways)."""
    per = (1.0 + STANCE_RATIO) * step_length
    steps = max(3, 2 + math.floor(0.7 * (distance - 0.5 * width) / per))
    if (steps - 2) * per + 0.5 * width >= distance:
        raise Redraw("draw: the goal is too close for too few steps")
    return steps


# fingers and gripper -----------------------------------------------------------------------------
FINGERS_WS = (-2.0, 2.0)
GRIPPER_WS = (-3.0, 3.0)


def _polygon(rng, n_range, axes, centre_range) -> list[list[float]]:
    """A convex polygon, counter-clockwise: sorted angles on a rotated ellipse."""
    n = int(rng.integers(*n_range))
    for _ in range(200):
        t = np.sort(rng.uniform(0, 2 * np.pi, n))
        gaps = np.diff(np.r_[t, t[0] + 2 * np.pi])
        if gaps.min() < 0.35 or gaps.max() > np.pi - 0.2:
            continue
        a, b = rng.uniform(*axes, 2)
        phi = rng.uniform(0, np.pi)
        R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
        c = rng.uniform(*centre_range, 2)
        v = c + (np.column_stack([a * np.cos(t), b * np.sin(t)]) @ R.T)
        verts = [[_r(x), _r(y)] for x, y in v]
        if shapes.polygon_problem(verts) is None and shapes.signed_area(verts) > 0.2 * a * b:
            return verts
    raise Redraw("draw: no convex polygon")


def two_finger_closure(shape: shapes.ConvexShape, friction: float) -> bool:
    """Whether two of the compiler's default candidate contacts on `shape` are force closure:
    the line between them lies inside both friction cones, by CLOSURE_MARGIN."""
    c = sample_boundary(shape, default_resolution(shape))
    half = math.atan(friction) - CLOSURE_MARGIN
    d = c.points[None, :, :] - c.points[:, None, :]  # d[i, j] = p_j - p_i
    n = np.linalg.norm(d, axis=2)
    np.fill_diagonal(n, 1.0)
    u = d / n[:, :, None]
    # contact i pushes along u[i, j] (into the object: against its outward normal), j along -u
    cos_i = -np.einsum("ijk,ik->ij", u, c.normals)
    cos_j = np.einsum("ijk,jk->ij", u, c.normals)
    ok = (cos_i >= math.cos(half)) & (cos_j >= math.cos(half))
    np.fill_diagonal(ok, False)
    return bool(ok.any())


def _grasp_count(rng, shape, friction, counts) -> int:
    count = int(rng.integers(*counts))
    if count == 2 and not two_finger_closure(shape, friction):
        raise Redraw("draw: no two-finger force closure on this polygon")
    return count


def no_closure_grasp(rng, shape) -> tuple[float, int]:
    """(friction, count 2) for which no two candidate contacts on `shape` are force closure,
    not even with `NO_CLOSURE_SLACK` more friction."""
    friction = _r(rng.uniform(*NO_CLOSURE_FRICTION))
    if two_finger_closure(shape, friction + NO_CLOSURE_SLACK):
        raise Redraw("draw: two contacts could hold this polygon")
    return friction, 2


def _draw_fingers(
    rng: np.random.Generator, count=None, infeasible=False
) -> tuple[ir.Mission, dict]:
    if count is not None and count[0] > 0:
        raise ValueError("fingers missions have no obstacles")
    verts = _polygon(rng, (3, 4) if infeasible else (3, 7), (0.5, 1.5), (-0.3, 0.3))
    shape = shapes.polygon(verts)
    if infeasible:
        friction, count = no_closure_grasp(rng, shape)
    else:
        friction = _r(rng.uniform(0.4, 1.0))
        count = _grasp_count(rng, shape, friction, (2, 5))
    obj = ir.GraspObject(name="block", shape=ir.Polygon(vertices=verts))
    agent = ir.FingersAgent(name="hand", object="block", count=count, friction=friction)
    objective = ir.Objective(
        sense="maximize", terms=[ir.Term(measure=ir.Measure.ROBUSTNESS, agents=["hand"])]
    )
    info = {
        "obstacles": 0,
        "vertices": len(verts),
        "count": count,
        "friction": friction,
        "candidates": len(sample_boundary(shape, default_resolution(shape))),
        "infeasible": "no two-contact closure" if infeasible else None,
    }
    return _mission(FINGERS_WS, [], agent, objective, [obj]), info


def _draw_gripper(
    rng: np.random.Generator, count=(1, 3), infeasible=False
) -> tuple[ir.Mission, dict]:
    lo, hi = GRIPPER_WS
    verts = _polygon(rng, (3, 4) if infeasible else (3, 6), (0.25, 0.5), (lo + 0.8, hi - 0.8))
    shape = shapes.polygon(verts)
    n_boxes = int(rng.integers(count[0], count[1] + 1))
    boxes = _boxes(rng, lo, hi, n_boxes, (0.3, 0.9), 0.3, 0.25, [shape])
    _enough(boxes, count)
    obstacles = [shapes.box(a, b) for a, b in boxes]
    links = _links(rng, (2, 5), (0.4, 0.9))
    reach = sum(links)
    inner = max(0.0, 2 * max(links) - reach)
    cands = sample_boundary(shape, default_resolution(shape)).points
    for _ in range(300):
        base = _free_point(rng, lo, hi, boxes)
        d = shapes.distance_to_point(shape, base)
        if not (max(0.3 * reach, inner + 0.1, CLEARANCE) <= d <= 0.75 * reach):
            continue
        near = cands[np.argmin(np.linalg.norm(cands - base, axis=1))]
        if all(segment_depth(base, near, o)[0] < -ARM_MARGIN for o in obstacles):
            break
    else:
        raise Redraw("draw: no base with a clear line to the object")
    if infeasible:
        friction, n_contacts = no_closure_grasp(rng, shape)
    else:
        friction = _r(rng.uniform(0.5, 1.0))
        n_contacts = _grasp_count(rng, shape, friction, (2, 4))
    obj = ir.GraspObject(name="part", shape=ir.Polygon(vertices=verts))
    agent = ir.GripperAgent(
        name="grip",
        object="part",
        links=links,
        base=base.tolist(),
        friction=friction,
        count=n_contacts,
    )
    objective = ir.Objective(
        sense="maximize", terms=[ir.Term(measure=ir.Measure.ROBUSTNESS, agents=["grip"])]
    )
    info = {
        "obstacles": len(boxes),
        "vertices": len(verts),
        "links": len(links),
        "reach": _r(reach),
        "distance": _r(d),
        "count": n_contacts,
        "friction": friction,
        "infeasible": "no two-contact closure" if infeasible else None,
    }
    return _mission(GRIPPER_WS, boxes, agent, objective, [obj]), info


_DRAW = {
    "arm": _draw_arm,
    "biped": _draw_biped,
    "fingers": _draw_fingers,
    "gripper": _draw_gripper,
}


_DEFAULT_COUNT = {"arm": (1, 4), "biped": (1, 4), "fingers": None, "gripper": (1, 3)}


def generate(
    modality: str,
    seed: int,
    index: int,
    *,
    obstacles: tuple[int, int] | None = None,
    infeasible: bool = False,
    redraw: int = 0,
) -> GeneratedMission:
    """Mission `index` of `modality` and `seed`: drawn until the checker accepts its text.

    `obstacles` overrides the modality's range of box counts; `redraw` picks another random
    stream for the same `(seed, index)` (0: the benchmarks' own)."""
    if modality not in _DRAW:
        raise ValueError(f"unknown modality {modality!r}; use one of {', '.join(MODALITIES)}")
    count = _DEFAULT_COUNT[modality] if obstacles is None else obstacles
    rejected: list[str] = []
    m_key = MODALITIES.index(modality)
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([seed, index, m_key, attempt, *([redraw] if redraw else [])])
        try:
            mission, info = _DRAW[modality](rng, count, infeasible)
        except Redraw as why:
            rejected.append(str(why))
            continue
        text = mission_to_text(mission)
        try:
            compile_text(text, f"<{modality} {index}>")
        except MissionError as err:
            first = next((d for d in err.diagnostics if d.is_error), None)
            rejected.append(f"{first.code}: {first.message}" if first else str(err))
            continue
        return GeneratedMission(
            id=f"{modality}{index:03d}",
            modality=modality,
            mission=mission,
            text=text,
            attempts=attempt + 1,
            info=info,
            rejected=rejected,
        )
    raise RuntimeError(
        f"no acceptable {modality} mission for seed {seed}, index {index} in {MAX_ATTEMPTS} "
        "draws: " + "; ".join(rejected[-3:])
    )


def generate_missions(modality: str, count: int, seed: int = 0) -> list[GeneratedMission]:
    return [generate(modality, seed, i) for i in range(count)]


__all__ = [
    "MODALITIES",
    "GeneratedMission",
    "Redraw",
    "generate",
    "generate_missions",
    "no_closure_grasp",
    "too_few_steps",
    "two_finger_closure",
]

"""Seeded random UAV missions (the benchmarks' and LLMM3P Bench's), built as IR and kept only if the
checker agrees.

Mission `i` of seed `s` depends on `(s, i)` alone (and on the knobs below), so `--count 10` gives
the first ten missions of `--count 30`. Each is built as pydantic IR, printed with `mission_to_text` and parsed back with
`compile_text`; a draw the checker rejects is drawn again (the rejection is kept in `rejected`).

The shapes follow the brief of the benchmark:

* workspace [-3, 3] x [-3, 3] (x [0, 3] for the optional 3D ones);
* 2 to 8 axis-aligned boxes with sides 0.3 to 1.0, at least `WALL_GAP` from the wall and
  `OBSTACLE_GAP` from each other (both leave room for the compiler's 0.2 wide side boxes);
* 1 to 3 UAVs; starts and goals at least `CLEARANCE` from every obstacle and `DISTINCT` apart;
  with several UAVs about half the missions send every UAV to a shared free point `meet`;
* 0 to 3 spatial styles (`pass left/right/above/below of NAME`; `front/back` too in 3D), each on
  an obstacle that lies roughly between the UAV's start and goal across the side's ray, sometimes
  two of them joined by `then` in the order the straight line meets them; about `CIRCLE_SHARE`
  of them `circle NAME` (once, in a drawn direction or either way) on an obstacle with room for
  the ring around it;
* `segments` left to the compiler.

The knobs of :func:`generate_mission` (`obstacles`, `uavs`, `styles`: inclusive ranges) default to
the ranges above, which draw exactly the missions `benchmarks/uav.py` always drew. `boxed=True`
makes a mission infeasible by design (planar only): four abutting boxes wall in the goal of
`uav1` (no gap, so no path exists for any formulation), the other boxes and points kept outside
the ring; the mission still passes the checker, which tests points, not connectivity.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from m3pdsl.compiler import compile_text
from m3pdsl.compiler.printer import mission_to_text
from m3pdsl.diagnostics import MissionError
from m3pdsl.geometry import shapes
from m3pdsl.geometry.regions import ring_boxes, side_boxes
from m3pdsl.ir import models as ir

HALF = 3.0
Z_TOP = 3.0
SIZE = (0.3, 1.0)
WALL_GAP = 0.45
OBSTACLE_GAP = 0.25
CLEARANCE = 0.3
DISTINCT = 0.5
MIN_ROUTE = 1.5
SIDE_WIDTH = 0.2  # the compiler's default side box width (m3pdsl.compiler.lower)
NEAR = 1.0  # how far beside an obstacle the straight start-goal line may cross its ray
THEN_SHARE = 0.35
MEET_SHARE = 0.5
CIRCLE_SHARE = 0.2
MAX_ATTEMPTS = 50


@dataclass
class GeneratedMission:
    id: str
    dim: int
    mission: ir.Mission
    text: str
    n_uavs: int
    n_obstacles: int
    n_styles: int
    shared_goal: bool
    attempts: int
    rejected: list[str] = field(default_factory=list)

    @property
    def multi(self) -> bool:
        return self.n_uavs > 1

    def meta(self) -> dict:
        return {
            "id": self.id,
            "dim": self.dim,
            "uavs": self.n_uavs,
            "obstacles": self.n_obstacles,
            "styles": self.n_styles,
            "shared_goal": self.shared_goal,
            "attempts": self.attempts,
            "rejected": self.rejected,
        }


def _r(x: float) -> float:
    return round(float(x), 2)


def _boxes(
    rng: np.random.Generator, dim: int, count=(2, 8), fixed=()
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Boxes drawn until their number (with the `fixed` ones, which new boxes keep off too) is
    drawn from `count`; fewer when there is no room."""
    out: list[tuple[np.ndarray, np.ndarray]] = list(fixed)
    want = int(rng.integers(max(count[0], len(out)), max(count[1], len(out)) + 1))
    for _ in range(400):
        if len(out) == want:
            break
        size = rng.uniform(*SIZE, size=2)
        lo = np.array([_r(rng.uniform(-HALF + WALL_GAP, HALF - WALL_GAP - s)) for s in size])
        hi = np.array([_r(a + s) for a, s in zip(lo, size, strict=True)])
        if np.any(hi > HALF - WALL_GAP + 1e-9) or np.any(lo < -HALF + WALL_GAP - 1e-9):
            continue
        # separated by at least OBSTACLE_GAP along some axis from every box placed so far
        if any(
            np.max(np.maximum(o_lo - hi, lo - o_hi)) < OBSTACLE_GAP - 1e-9 for o_lo, o_hi in out
        ):
            continue
        out.append((lo, hi))
    if dim == 3:
        # columns standing on the floor; some low enough to fly over (room for a side box above)
        out = [
            (np.r_[lo, 0.0], np.r_[hi, _r(rng.uniform(0.8, Z_TOP - WALL_GAP))]) for lo, hi in out
        ]
    return out


def _box_distance(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(lo - p, p - hi))))


def _free_point(
    rng, boxes, taken: list[np.ndarray], dim: int, far_from=None, keep_out=()
) -> np.ndarray | None:
    for _ in range(500):
        p = np.array([_r(rng.uniform(-HALF + 0.1, HALF - 0.1)) for _ in range(2)])
        if dim == 3:
            p = np.r_[p, _r(rng.uniform(0.3, Z_TOP - 0.3))]
        if any(_box_distance(p, lo, hi) < CLEARANCE for lo, hi in boxes):
            continue
        if any(_box_distance(p, lo, hi) < CLEARANCE for lo, hi in keep_out):
            continue
        if any(np.linalg.norm(p - q) < DISTINCT for q in taken):
            continue
        if far_from is not None and np.linalg.norm((p - far_from)[:2]) < MIN_ROUTE:
            continue
        return p
    return None


def _crossing(a: np.ndarray, b: np.ndarray, axis: int, lo, hi) -> float | None:
    """Where the straight line a-b crosses the obstacle centre's line along `axis` (the ray's
    line), as a coordinate on `axis`; None unless a and b lie clearly on either side of it."""
    other = 1 - axis
    c = 0.5 * (lo[other] + hi[other])
    margin = 0.1
    if not (min(a[other], b[other]) < c - margin and max(a[other], b[other]) > c + margin):
        return None
    t = (c - a[other]) / (b[other] - a[other])
    return float(a[axis] + t * (b[axis] - a[axis]))


_SIDES_2D = {"left": (0, -1), "right": (0, 1), "below": (1, -1), "above": (1, 1)}
_SIDES_3D_PLANAR = {"left": (0, -1), "right": (0, 1), "front": (1, -1), "back": (1, 1)}


def _candidates(rng, a, b, boxes, names, dim, ws_lo, ws_hi, shapes_list):
    """Plausible (obstacle index, side, position along a-b) for a route from a to b."""
    out = []
    d = b[:2] - a[:2]
    length2 = float(d @ d)
    for k, (lo, hi) in enumerate(boxes):
        centre = 0.5 * (lo + hi)
        along = float((centre[:2] - a[:2]) @ d) / length2
        if not 0.05 < along < 0.95:
            continue
        sides = _SIDES_2D if dim == 2 else _SIDES_3D_PLANAR
        options = []
        for axis in (0, 1):
            x = _crossing(a, b, axis, lo, hi)
            if x is None or not (lo[axis] - NEAR <= x <= hi[axis] + NEAR):
                continue
            names_on_axis = [s for s, (ax, _) in sides.items() if ax == axis]
            # the side the straight line already leans to, more often than the other one
            near = names_on_axis[0] if x < centre[axis] else names_on_axis[1]
            far = names_on_axis[1] if near == names_on_axis[0] else names_on_axis[0]
            options.append(near if rng.random() < 0.7 else far)
        if dim == 3 and hi[2] + SIDE_WIDTH <= Z_TOP - 1e-9:
            # over a column whose footprint the straight line (nearly) crosses
            seg = shapes.box(lo[:2] - 0.3, hi[:2] + 0.3)
            ts = np.linspace(0.0, 1.0, 41)
            if any(seg.contains(a[:2] + t * d) for t in ts):
                options.append("above")
        if not options:
            continue
        side = options[int(rng.integers(len(options)))]
        got = side_boxes(shapes_list[k], side, names[k], ws_lo, ws_hi, SIDE_WIDTH, shapes_list)
        if isinstance(got, str):
            continue
        out.append((k, side, along))
    return out


RING_CAVITY = (0.35, 0.45)  # half the side of the walled-in square around a boxed goal
RING_WALL = (0.3, 0.45)


def _ring(rng: np.random.Generator) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
    """Four boxes that abut exactly (shared edges) around a square cavity; its centre."""
    h, t = rng.uniform(*RING_CAVITY), rng.uniform(*RING_WALL)
    room = HALF - WALL_GAP - h - t
    c = np.array([_r(x) for x in rng.uniform(-room, room, 2)])
    xs = [_r(c[0] - h - t), _r(c[0] - h), _r(c[0] + h), _r(c[0] + h + t)]
    ys = [_r(c[1] - h - t), _r(c[1] - h), _r(c[1] + h), _r(c[1] + h + t)]
    walls = [
        ((xs[0], ys[0]), (xs[1], ys[3])),
        ((xs[2], ys[0]), (xs[3], ys[3])),
        ((xs[1], ys[0]), (xs[2], ys[1])),
        ((xs[1], ys[2]), (xs[2], ys[3])),
    ]
    return [(np.array(lo), np.array(hi)) for lo, hi in walls], c


def _draw(
    rng: np.random.Generator,
    dim: int,
    obstacles=(2, 8),
    uavs=(1, 3),
    styles=(0, 3),
    boxed: bool = False,
) -> tuple[ir.Mission, dict] | None:
    ring, cavity = _ring(rng) if boxed else ([], None)
    boxes = _boxes(rng, dim, obstacles, ring)
    if len(boxes) < 2:
        return None
    keep_out = []
    if boxed:
        order = rng.permutation(len(boxes))
        boxes = [boxes[k] for k in order]
        keep_out = [(ring[0][0], ring[1][1])]  # the ring's outer box: no points inside
    names = [f"box{k + 1}" for k in range(len(boxes))]
    ws_lo = np.array([-HALF, -HALF] + ([0.0] if dim == 3 else []))
    ws_hi = np.array([HALF, HALF] + ([Z_TOP] if dim == 3 else []))
    shapes_list = [shapes.box(lo, hi) for lo, hi in boxes]

    n_uavs = int(rng.integers(uavs[0], uavs[1] + 1))
    shared = n_uavs > 1 and rng.random() < MEET_SHARE and not boxed
    taken: list[np.ndarray] = []
    starts, goals = [], []
    for _ in range(n_uavs):
        s = _free_point(rng, boxes, taken, dim, keep_out=keep_out)
        if s is None:
            return None
        taken.append(s)
        starts.append(s)
    for s in starts:
        if shared:
            goals.append(None)
            continue
        g = _free_point(rng, boxes, taken, dim, far_from=s, keep_out=keep_out)
        if g is None:
            return None
        taken.append(g)
        goals.append(g)
    if boxed:
        goals[0] = cavity
    # where a UAV heading for the free meeting point is likely to go: the starts' centroid
    guess = np.mean(starts, axis=0)

    want = int(rng.integers(styles[0], styles[1] + 1))
    instructions: list[list[ir.Instruction]] = [[] for _ in range(n_uavs)]
    used: set[tuple[int, int]] = set()
    n_styles = 0
    order = list(rng.permutation(n_uavs))
    for _round in range(3):
        for i in order:
            if n_styles >= want:
                break
            a, b = starts[i], goals[i] if goals[i] is not None else guess
            if np.linalg.norm((b - a)[:2]) < 1e-6:
                continue
            cands = [
                c
                for c in _candidates(rng, a, b, boxes, names, dim, ws_lo, ws_hi, shapes_list)
                if (i, c[0]) not in used
            ]
            if not cands:
                continue
            rng.shuffle(cands)
            pick = [cands[0]]
            if want - n_styles >= 2 and len(cands) >= 2 and rng.random() < THEN_SHARE:
                pick = sorted(cands[:2], key=lambda c: c[2])
            seq = []
            for k, side, _ in pick:
                ring = ring_boxes(shapes_list[k], names[k], ws_lo, ws_hi, SIDE_WIDTH, shapes_list)
                if rng.random() < CIRCLE_SHARE and not isinstance(ring, str):
                    turn = [None, "cw", "ccw"][int(rng.integers(3))]
                    seq.append(ir.Style(kind="circle", obstacle=names[k], direction=turn))
                else:
                    seq.append(ir.Style(kind="pass", obstacle=names[k], side=ir.Side(side)))
            instructions[i].append(ir.Instruction(sequence=seq))
            used.update((i, k) for k, _, _ in pick)
            n_styles += len(pick)

    def vec(p) -> list[float]:
        return [_r(x) for x in p]

    agents = [
        ir.UavAgent(
            name=f"uav{i + 1}",
            start=vec(starts[i]),
            goal=ir.Ref(name="meet") if shared else vec(goals[i]),
            instructions=instructions[i],
        )
        for i in range(n_uavs)
    ]
    mission = ir.Mission(
        workspace=ir.Workspace(lower=ws_lo.tolist(), upper=ws_hi.tolist()),
        obstacles=[
            ir.Obstacle(name=n, shape=ir.Box(lower=vec(lo), upper=vec(hi)))
            for n, (lo, hi) in zip(names, boxes, strict=True)
        ],
        agents=agents,
        points=[ir.SharedPoint(name="meet")] if shared else [],
        objective=ir.Objective(
            sense="minimize",
            terms=[ir.Term(measure=ir.Measure.SMOOTHNESS, agents=[a.name]) for a in agents],
        ),
    )
    meta = {
        "n_uavs": n_uavs,
        "n_obstacles": len(boxes),
        "n_styles": n_styles,
        "shared_goal": shared,
        "boxed_goal": boxed,
    }
    return mission, meta


def generate_mission(
    seed: int,
    index: int,
    dim: int = 2,
    *,
    obstacles: tuple[int, int] = (2, 8),
    uavs: tuple[int, int] = (1, 3),
    styles: tuple[int, int] = (0, 3),
    boxed: bool = False,
    redraw: int = 0,
) -> GeneratedMission:
    """Mission `index` of `seed`: drawn until the checker accepts its printed text.

    `redraw` picks another random stream for the same `(seed, index)` (0: the benchmarks' own)."""
    if boxed and dim != 2:
        raise ValueError("a boxed-in goal is drawn in 2D only")
    rejected: list[str] = []
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([seed, index, dim, attempt, *([redraw] if redraw else [])])
        got = _draw(rng, dim, obstacles, uavs, styles, boxed)
        if got is None:
            rejected.append("draw: no room for the obstacles or points")
            continue
        mission, meta = got
        text = mission_to_text(mission)
        try:
            compile_text(text, f"<uav {index}>")
        except MissionError as err:
            first = next((d for d in err.diagnostics if d.is_error), None)
            rejected.append(f"{first.code}: {first.message}" if first else str(err))
            continue
        suffix = "-3d" if dim == 3 else ""
        return GeneratedMission(
            id=f"m{index:03d}{suffix}",
            dim=dim,
            mission=mission,
            text=text,
            n_uavs=meta["n_uavs"],
            n_obstacles=meta["n_obstacles"],
            n_styles=meta["n_styles"],
            shared_goal=meta["shared_goal"],
            attempts=attempt + 1,
            rejected=rejected,
        )
    raise RuntimeError(
        f"no acceptable mission for seed {seed}, index {index} in {MAX_ATTEMPTS} draws: "
        + "; ".join(rejected[-3:])
    )


def generate_missions(count: int, seed: int = 0, count_3d: int = 0) -> list[GeneratedMission]:
    """`count` planar missions, then `count_3d` 3D ones (indices following the planar ones)."""
    out = [generate_mission(seed, i, 2) for i in range(count)]
    out += [generate_mission(seed, count + j, 3) for j in range(count_3d)]
    return out


__all__ = ["GeneratedMission", "generate_mission", "generate_missions"]

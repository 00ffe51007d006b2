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

Two fixed sets beside the random draws (`benchmarks/uav.py --set`):

* :func:`maze_mission`: a perfect maze of `cells x cells` unit cells (randomized depth-first
  search over the cells, seeded), its inner walls thin boxes on the grid lines, collinear pieces
  merged into one box; the workspace's own bounds are the outer wall. One UAV from the corner
  cell to the opposite one, no instructions.
* :func:`styled_missions`: one mission per kind of instruction the random draws rarely combine:
  a double circle, a chain of three `then`, a three-pole slalom, four and six UAVs meeting at a
  free point.
"""

from __future__ import annotations

import itertools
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
    set: str = "random"  # which mission set it belongs to (`mission_set`)

    @property
    def multi(self) -> bool:
        return self.n_uavs > 1

    def meta(self) -> dict:
        return {
            "id": self.id,
            "set": self.set,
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


MAZE_CELL = 1.0
MAZE_WALL = 0.1  # wall thickness: corridors are MAZE_CELL - MAZE_WALL wide


def _maze_passages(cells: int, rng: np.random.Generator) -> set[frozenset]:
    """The open cell-to-cell passages of a perfect maze (a spanning tree of the grid) found by
    a randomized depth-first search from cell (0, 0)."""
    seen = {(0, 0)}
    stack = [(0, 0)]
    open_: set[frozenset] = set()
    while stack:
        i, j = stack[-1]
        nxt = [
            (i + di, j + dj)
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if 0 <= i + di < cells and 0 <= j + dj < cells and (i + di, j + dj) not in seen
        ]
        if not nxt:
            stack.pop()
            continue
        c = nxt[int(rng.integers(len(nxt)))]
        open_.add(frozenset({(i, j), c}))
        seen.add(c)
        stack.append(c)
    return open_


def _runs(flags: list[bool]) -> list[tuple[int, int]]:
    """[start, end) of each run of True."""
    out, start = [], None
    for k, f in enumerate([*flags, False]):
        if f and start is None:
            start = k
        elif not f and start is not None:
            out.append((start, k))
            start = None
    return out


def maze_walls(
    cells: int, seed: int, cell: float = MAZE_CELL, wall: float = MAZE_WALL
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The inner walls of the maze of `cells x cells` cells of side `cell` in [0, cells * cell]^2
    as boxes of thickness `wall` on the grid lines, one per run of collinear wall pieces.

    The square where walls meet at a grid point belongs to one of them: to a horizontal wall
    passing through, else to a vertical one passing through, else to a horizontal wall ending
    there, else to a vertical one; its owner reaches over it, the others stop at its face (a
    vertical wall crossed by a horizontal one is cut in two there). So no two boxes overlap and
    no gap opens where walls meet. Boxes are clipped to the workspace: a wall that meets the
    outer bound touches it."""
    if cells < 2:
        raise ValueError("a maze needs at least 2 x 2 cells")
    rng = np.random.default_rng([seed, cells, 0x4D415A45])
    open_ = _maze_passages(cells, rng)
    size, h = cells * cell, wall / 2

    def hwall(i: int, y: int) -> bool:  # the piece x in [i, i + 1] on the line y
        return 0 <= i < cells and 0 < y < cells and frozenset({(i, y - 1), (i, y)}) not in open_

    def vwall(x: int, j: int) -> bool:  # the piece y in [j, j + 1] on the line x
        return 0 < x < cells and 0 <= j < cells and frozenset({(x - 1, j), (x, j)}) not in open_

    def owner(x: int, y: int) -> str | None:
        left, right, down, up = hwall(x - 1, y), hwall(x, y), vwall(x, y - 1), vwall(x, y)
        if left and right:
            return "h"
        if down and up:
            return "v"
        if left or right:
            return "h"
        return "v" if down or up else None

    def clip(lo, hi):
        lo = np.clip(np.array(lo, float), 0.0, size)
        hi = np.clip(np.array(hi, float), 0.0, size)
        return np.array([_r(x) for x in lo]), np.array([_r(x) for x in hi])

    out = []
    for y in range(1, cells):
        for a, b in _runs([hwall(i, y) for i in range(cells)]):
            x0 = a * cell + (-h if owner(a, y) == "h" else h)
            x1 = b * cell + (h if owner(b, y) == "h" else -h)
            out.append(clip((x0, y * cell - h), (x1, y * cell + h)))
    for x in range(1, cells):
        pieces = [vwall(x, j) for j in range(cells)]
        runs = []
        for a, b in _runs(pieces):
            cuts = [j for j in range(a + 1, b) if owner(x, j) == "h"]
            runs += list(itertools.pairwise([a, *cuts, b]))
        for a, b in runs:
            y0 = a * cell + (-h if owner(x, a) == "v" else h)
            y1 = b * cell + (h if owner(x, b) == "v" else -h)
            out.append(clip((x * cell - h, y0), (x * cell + h, y1)))
    return out


def maze_mission(cells: int, seed: int) -> GeneratedMission:
    """A `cells x cells` maze (see :func:`maze_walls`): one UAV from the centre of cell (0, 0)
    to the centre of the opposite corner cell, no instructions, smoothness minimized."""
    walls = maze_walls(cells, seed)
    size = cells * MAZE_CELL
    names = [f"w{k + 1}" for k in range(len(walls))]
    c = MAZE_CELL / 2
    mission = ir.Mission(
        workspace=ir.Workspace(lower=[0.0, 0.0], upper=[size, size]),
        obstacles=[
            ir.Obstacle(name=n, shape=ir.Box(lower=lo.tolist(), upper=hi.tolist()))
            for n, (lo, hi) in zip(names, walls, strict=True)
        ],
        agents=[ir.UavAgent(name="uav1", start=[c, c], goal=[_r(size - c), _r(size - c)])],
        objective=ir.Objective(
            sense="minimize", terms=[ir.Term(measure=ir.Measure.SMOOTHNESS, agents=["uav1"])]
        ),
    )
    return _checked(f"maze{cells:02d}-s{seed}", mission, 2, 1, len(walls), 0, False)


def _jit(rng: np.random.Generator, x: float, amount: float = 0.1) -> float:
    return _r(x + rng.uniform(-amount, amount))


def _square(rng, cx: float, cy: float, half: float) -> ir.Obstacle:
    """A box of half-side `half` (jittered) around (cx, cy) (jittered), unnamed yet."""
    cx, cy, hx, hy = _jit(rng, cx), _jit(rng, cy), _jit(rng, half, 0.05), _jit(rng, half, 0.05)
    return ir.Box(lower=[_r(cx - hx), _r(cy - hy)], upper=[_r(cx + hx), _r(cy + hy)])


def _pass(obstacle: str, side: str) -> ir.Style:
    return ir.Style(kind="pass", obstacle=obstacle, side=ir.Side(side))


def _styled_draw(kind: str, rng: np.random.Generator) -> tuple[ir.Mission, int]:
    """One mission of the styled set; its number of styles."""
    ws = ir.Workspace(lower=[-HALF, -HALF], upper=[HALF, HALF])
    points: list[ir.SharedPoint] = []
    if kind == "circle2":
        obstacles = {"o": _square(rng, 0.0, 0.0, 0.35), "b": _square(rng, -1.9, 1.6, 0.3)}
        agents = [
            ir.UavAgent(
                name="uav1",
                start=[_jit(rng, -2.4), _jit(rng, -2.0)],
                goal=[_jit(rng, 2.4), _jit(rng, 2.0)],
                instructions=[
                    ir.Instruction(sequence=[ir.Style(kind="circle", obstacle="o", times=2)])
                ],
            )
        ]
        n_styles = 1
    elif kind == "then3":
        # up past a's left, over b, down past c's right: a U-shaped route
        obstacles = {
            "a": _square(rng, -1.6, 0.0, 0.3),
            "b": _square(rng, 0.0, 0.0, 0.3),
            "c": _square(rng, 1.6, 0.0, 0.3),
        }
        seq = [_pass("a", "left"), _pass("b", "above"), _pass("c", "right")]
        agents = [
            ir.UavAgent(
                name="uav1",
                start=[_jit(rng, -2.3), _jit(rng, -2.3)],
                goal=[_jit(rng, 2.3), _jit(rng, -2.3)],
                instructions=[ir.Instruction(sequence=seq)],
            )
        ]
        n_styles = 3
    elif kind == "slalom3":
        # three poles on the line from start to goal, passed above, below, above
        obstacles = {f"p{k + 1}": _square(rng, x, 0.0, 0.15) for k, x in enumerate((-1.2, 0, 1.2))}
        sides = ["above", "below", "above"]
        agents = [
            ir.UavAgent(
                name="uav1",
                start=[_jit(rng, -2.6), _jit(rng, 0.0, 0.05)],
                goal=[_jit(rng, 2.6), _jit(rng, 0.0, 0.05)],
                instructions=[
                    ir.Instruction(sequence=[_pass(f"p{k + 1}", s)]) for k, s in enumerate(sides)
                ],
            )
        ]
        n_styles = 3
    elif kind in ("meet4", "meet6"):
        n = 4 if kind == "meet4" else 6
        obstacles = {
            "b1": _square(rng, -1.0, 1.0, 0.35),
            "b2": _square(rng, 1.0, 1.0, 0.35),
            "b3": _square(rng, -1.0, -1.0, 0.35),
            "b4": _square(rng, 1.0, -1.0, 0.35),
        }
        # starts on a circle of radius 2.5 (within the workspace), evenly spread and turned
        turn = rng.uniform(0, 2 * np.pi / n)
        angles = turn + 2 * np.pi * np.arange(n) / n
        starts = [[_r(2.5 * np.cos(t)), _r(2.5 * np.sin(t))] for t in angles]
        starts = [[_r(np.clip(x, -2.7, 2.7)), _r(np.clip(y, -2.7, 2.7))] for x, y in starts]
        agents = [
            ir.UavAgent(name=f"uav{k + 1}", start=s, goal=ir.Ref(name="meet"))
            for k, s in enumerate(starts)
        ]
        points = [ir.SharedPoint(name="meet")]
        n_styles = 0
    else:
        raise ValueError(kind)
    mission = ir.Mission(
        workspace=ws,
        obstacles=[ir.Obstacle(name=k, shape=v) for k, v in obstacles.items()],
        agents=agents,
        points=points,
        objective=ir.Objective(
            sense="minimize",
            terms=[ir.Term(measure=ir.Measure.SMOOTHNESS, agents=[a.name]) for a in agents],
        ),
    )
    return mission, n_styles


STYLED = ("circle2", "then3", "slalom3", "meet4", "meet6")


def styled_missions(seed: int) -> list[GeneratedMission]:
    """The styled set of `seed`: `circle o times 2`; `pass left of a then pass above b then pass
    right of c` (a U-shaped route); a slalom above, below and above three poles on the
    start-goal line; four and six UAVs from a circle of starts to a free point `meet` among four
    boxes. Positions and sizes jittered by the seed; a draw the checker rejects is drawn again."""
    out = []
    for k, kind in enumerate(STYLED):
        rejected: list[str] = []
        for attempt in range(MAX_ATTEMPTS):
            rng = np.random.default_rng([seed, k, attempt, 0x5354])
            mission, n_styles = _styled_draw(kind, rng)
            try:
                gm = _checked(
                    f"{kind}-s{seed}",
                    mission,
                    2,
                    len(mission.agents),
                    len(mission.obstacles),
                    n_styles,
                    bool(mission.points),
                )
            except MissionError as err:
                first = next((d for d in err.diagnostics if d.is_error), None)
                rejected.append(f"{first.code}: {first.message}" if first else str(err))
                continue
            gm.attempts, gm.rejected = attempt + 1, rejected
            out.append(gm)
            break
        else:
            raise RuntimeError(f"styled mission {kind} of seed {seed}: " + "; ".join(rejected[-3:]))
    return out


def _checked(
    id_: str, mission: ir.Mission, dim: int, n_uavs: int, n_obst: int, n_styles: int, shared: bool
) -> GeneratedMission:
    """A fixed mission, printed and parsed back (a MissionError if the checker rejects it)."""
    text = mission_to_text(mission)
    compile_text(text, f"<{id_}>")
    return GeneratedMission(
        id=id_,
        dim=dim,
        mission=mission,
        text=text,
        n_uavs=n_uavs,
        n_obstacles=n_obst,
        n_styles=n_styles,
        shared_goal=shared,
        attempts=1,
    )


SETS = ("random", "styled", "mazes")
MAZE_SIZES = (5, 10, 15)


def mission_set(name: str, count: int, seed: int = 0, count_3d: int = 0) -> list[GeneratedMission]:
    """`count` missions of one set, or of each set for `"all"`: `random` the seeded draws of
    :func:`generate_missions` (and `count_3d` 3D ones), `styled` the missions of
    :func:`styled_missions` in turn (the five of `seed`, then of `seed + 1`, ...), `mazes` the
    mazes of :data:`MAZE_SIZES` cells in turn (of `seed`, then of `seed + 1`, ...)."""
    if name == "all":
        return [m for s in SETS for m in mission_set(s, count, seed, count_3d)]
    if name == "random":
        out = generate_missions(count, seed, count_3d)
    elif name == "styled":
        out, k = [], 0
        while len(out) < count:
            out += styled_missions(seed + k)[: count - len(out)]
            k += 1
    elif name == "mazes":
        n = len(MAZE_SIZES)
        out = [maze_mission(MAZE_SIZES[i % n], seed + i // n) for i in range(count)]
    else:
        raise ValueError(f"unknown mission set {name!r}: use one of {', '.join(SETS)} or all")
    for m in out:
        m.set = name
    return out


__all__ = [
    "MAZE_SIZES",
    "SETS",
    "GeneratedMission",
    "generate_mission",
    "generate_missions",
    "maze_mission",
    "maze_walls",
    "mission_set",
    "styled_missions",
]

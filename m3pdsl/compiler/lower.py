"""Lowering: a checked mission (IR) to one flat MIP, choosing the discretization the writer left open.

Every modality lowers here into the same model: UAVs (Bezier segments), arms (planar chains),
bipeds (footsteps), fingers (contact selection and force closure) and grippers (a chain whose tip
holds a contact). Couplings join the agents' point quantities: the equal ones share a value
(fixed, or chosen by the solver), so the interfaces are chosen together with the motions.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from m3pdsl.compiler import catalog, route
from m3pdsl.geometry import shapes
from m3pdsl.geometry.objects import Contacts, sample_boundary
from m3pdsl.geometry.regions import (
    MAX_COVER_CELLS,
    Ray,
    Region,
    adjacency,
    box_cover,
    cover_cells,
    ray_sides,
    ring_boxes,
    safe_regions,
    side_boxes,
    side_ray,
    split_at_ray,
    split_quadrants,
    turning_centre,
)
from m3pdsl.ir import models as ir
from m3pdsl.model import FlatModel, VarBlock
from m3pdsl.primitives import footstep, grasp, ik, uav
from m3pdsl.primitives.common import (
    add_assignment,
    add_equal,
    add_fixed,
    add_membership,
    add_triplets,
)

DEFAULT_SIDE_WIDTH = 0.2
# a UAV crossing a pass ray leaves its line at least this fast (a share of the workspace's size,
# per control-point step): a curve that only touches the line is no crossing (`uav.add_ray_crossings`)
RAY_MARGIN = 1e-3
DEFAULT_SAMPLES = 4  # collision points inside each arm link
RESOLUTION_SHARE = 1 / 16  # default contact spacing: about 13 candidates on a pentagon
# A grasp must be force closure: the robustness over the tested wrench directions is at least
# this (an upper bound on the true inscribed radius, and above 0.8 of it: closure is certain).
MIN_ROBUSTNESS = 1e-3


class LoweringError(Exception):
    """The mission is valid but asks for something the lowering cannot build."""


@dataclass(frozen=True)
class Grasp:
    """A fingers or gripper agent's contact selection, the contact a tip may hold (`held`), its
    robustness variable and its object."""

    selection: grasp.ContactSelection
    held: grasp.HeldContact
    rho: VarBlock
    object: str
    shape: shapes.ConvexShape
    blocks: tuple[str, ...] = ()  # the constraint blocks of the grasp alone (not a tip's tie)

    @property
    def candidates(self) -> Contacts:
        return self.selection.candidates


@dataclass(frozen=True)
class Walk:
    """A biped's footsteps and the walking frame its constraints use."""

    steps: footstep.Footsteps
    start_mid: np.ndarray
    forward: np.ndarray


@dataclass
class Lowered:
    model: FlatModel
    regions: list[Region]
    trajectories: dict[str, uav.Trajectory] = field(default_factory=dict)
    chains: dict[str, ik.Chain] = field(default_factory=dict)
    walks: dict[str, Walk] = field(default_factory=dict)
    grasps: dict[str, Grasp] = field(default_factory=dict)
    points: dict[str, VarBlock] = field(default_factory=dict)
    # chains whose tip holds a contact: the object they grasp (their regions ignore it)
    holding: dict[str, str] = field(default_factory=dict)
    chain_regions: list[Region] | None = None
    # a witness chain per arm with a fixed base and target (`ik.find_witness`): one region per
    # link of it joins the arm's regions, and its room (`ik.facets_for_room`) the default facets
    witnesses: dict[str, ik.Witness] = field(default_factory=dict)
    infeasible: str | None = None  # a reason known before solving (no room for a side box, ...)
    # the regions a UAV visits along the shortest route that meets its instructions
    # (`compiler.route`): where the solver may look for a first solution (`hints`), and the
    # fewest segments it can do with (`route_advice`)
    routes: dict[str, np.ndarray] = field(default_factory=dict)
    # the length of each visit of a route (`route.RouteGeometry.legs`): how a route's segments
    # are shared out among its regions (`route.spread`)
    route_legs: dict[str, np.ndarray] = field(default_factory=dict)
    region_time_s: float = 0.0
    # where `regions` came from: "iris" (`safe_regions`, as many as the `regions` knob asks), or
    # "cover" (`box_cover`: an exact cover of a box world, its size set by the geometry)
    region_source: str = "iris"

    def route_advice(self) -> str | None:
        """What to change when a UAV's segment count is below its route's length."""
        for name, path in self.routes.items():
            n = self.trajectories[name].segments
            if n < len(path):
                return (
                    f"`{name}` has {n} segments, but the shortest route the compiler finds "
                    f"through the safe regions for its instructions visits {len(path)} regions, "
                    f"one segment each: give `segments {len(path)}` or more, or leave the count "
                    "to the compiler"
                )
        return None

    def hints(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Partial assignments, as (columns, values), that lead the solver to a first solution
        (`backends.solve`, its `search`), for every routed UAV at once, in turn:

        1. the route's spread: every region binary fixed along the route, the spare segments
           to the longest visits (`route.spread`, by the length of each visit): a convex QP, a
           plan in a fraction of a second where the spread has room at every joint.
        2. a narrow corridor: each segment may take the regions of the route's visits within
           `CORRIDOR_REACH` of the visit the spread gives it (its other region binaries fixed
           to 0), started from the spread's plan: a small MIP that moves the boundaries between
           visits, where a fixed spread pins a C2 joint in a small corner piece or leaves a
           segment no room. Measured on the UAV bench missions, its plan had 1/3 to 1/20 of
           the spread's jerk where the route passes small side-box pieces.
        3. a wide corridor: each segment may take any visit it could reach with the spare
           segments (a larger MIP)."""
        narrow, exact, wide = [], ([], []), []
        for name, path in self.routes.items():
            H = self.trajectories[name].H
            n, _ = H.shape
            L = len(path)
            if n < L:
                continue  # the writer's count is too short for this route
            visit = route.spread(np.arange(L), n, self.route_legs.get(name))
            v = np.zeros(H.shape)
            v[np.arange(n), np.asarray(path)[visit]] = 1.0
            exact[0].append(H.index.reshape(-1))
            exact[1].append(v.reshape(-1))
            near = np.zeros(H.shape, bool)
            far = np.zeros(H.shape, bool)
            spare = n - L
            for i in range(n):
                lo, hi = max(0, visit[i] - CORRIDOR_REACH), visit[i] + CORRIDOR_REACH + 1
                near[i, path[lo:hi]] = True
                far[i, path[max(0, i - spare) : min(i, L - 1) + 1]] = True
            narrow.append(H.index[~near])
            wide.append(H.index[~far])
        if not narrow:
            return []
        off_near, off_far = np.concatenate(narrow), np.concatenate(wide)
        return [
            (np.concatenate(exact[0]), np.concatenate(exact[1])),
            (off_near, np.zeros(off_near.size)),
            (off_far, np.zeros(off_far.size)),
        ]


def obstacle_shape(o: ir.Obstacle | ir.GraspObject) -> shapes.ConvexShape:
    s = o.shape
    return shapes.box(s.lower, s.upper) if isinstance(s, ir.Box) else shapes.polygon(s.vertices)


CORRIDOR_REACH = 2  # visits either side of a segment's own that the narrow corridor allows
ROUTE_SLACK = 1.5  # a UAV's default segments: at least this many per region its route visits


def default_segments(agent: ir.UavAgent) -> int:
    """Enough segments for the route: a base, plus room for each side box and ring turn
    (`catalog.default_segment_count`, which the checker's model estimate reads too)."""
    return catalog.default_segment_count(
        [(s.kind, s.times) for ins in agent.instructions for s in ins.sequence]
    )


def region_count(mission: ir.Mission) -> int:
    """The safe regions lowering asks for when the mission gives no `discretize { regions }`:
    two per obstacle or object, and four more (`catalog.default_region_count`)."""
    return catalog.default_region_count(len(mission.obstacles), len(mission.objects))


def region_source(mission: ir.Mission) -> str:
    """Where `lower` takes the safe regions from: "cover" (`box_cover`, exact) for a box world
    the writer gave no `discretize { regions }` whose grid fits (`MAX_COVER_CELLS`), else
    "iris" (`safe_regions`, the paper's)."""
    disc = mission.discretization or ir.Discretization()
    blocked = [obstacle_shape(o) for o in [*mission.objects, *mission.obstacles]]
    if disc.regions is not None or not all(map(shapes.is_axis_box, blocked)):
        return "iris"
    ws = mission.workspace
    return "cover" if cover_cells(ws.lower, ws.upper, blocked) <= MAX_COVER_CELLS else "iris"


def with_paper_regions(mission: ir.Mission) -> ir.Mission:
    """The mission with the region count pinned (`region_count`) where it would get the box
    cover: lowered, it has IRIS regions as the paper's API makes them, and so the same MIP as
    its Python program (`translate.mission_to_program` states the count; the handbook's
    `generate_iris_regions` is IRIS)."""
    if region_source(mission) != "cover":
        return mission
    disc = mission.discretization or ir.Discretization()
    pinned = disc.model_copy(update={"regions": region_count(mission)})
    return mission.model_copy(update={"discretization": pinned})


def segment_counts(mission: ir.Mission) -> dict[str, int]:
    """The segments `lower` gives each UAV: the writer's count, else `default_segments` or
    `ROUTE_SLACK` times the length of its route where that is more (which needs the regions,
    so the mission is lowered)."""
    uavs = [a for a in mission.agents if isinstance(a, ir.UavAgent)]
    if all(a.segments for a in uavs):
        return {a.name: a.segments or default_segments(a) for a in uavs}
    try:
        low = lower(mission)
    except LoweringError:
        low = None
    if low is None or low.infeasible is not None:
        return {a.name: a.segments or default_segments(a) for a in uavs}
    return {name: tr.segments for name, tr in low.trajectories.items()}


def default_resolution(shape: shapes.ConvexShape) -> float:
    v = np.asarray(shape.vertices, float)
    perimeter = float(np.linalg.norm(v - np.roll(v, -1, axis=0), axis=1).sum())
    return perimeter * RESOLUTION_SHARE


class _Classes:
    """Union-find over point quantities (`agent.q`) and shared points."""

    def __init__(self):
        self.parent: dict[str, str] = {}

    def find(self, x: str) -> str:
        self.parent.setdefault(x, x)
        while self.parent[x] != x:
            self.parent[x] = self.parent[self.parent[x]]
            x = self.parent[x]
        return x

    def union(self, a: str, b: str) -> None:
        self.parent[self.find(a)] = self.find(b)

    def groups(self) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {}
        for x in list(self.parent):
            out.setdefault(self.find(x), []).append(x)
        return out


def _node(ref: ir.Ref) -> str:
    return ref.name if ref.quantity is None else f"{ref.name}.{ref.quantity}"


# Each modality's point quantities, as (quantity, IR field holding its value or None).
_QUANTITY_FIELDS = {
    "uav": (("start", "start"), ("goal", "goal")),
    "arm": (("base", "base"), ("target", "target")),
    "biped": (("left", "left"), ("right", "right"), ("goal", "goal")),
    "fingers": (("contact", None),),
    "gripper": (("base", "base"), ("contact", None)),
}


def _couplings(mission: ir.Mission) -> tuple[_Classes, dict[str, list[float]]]:
    """Classes of equal points and the fixed value of each member known to have one."""
    classes = _Classes()
    fixed: dict[str, list[float]] = {}
    for p in mission.points:
        classes.find(p.name)
        if p.position is not None:
            fixed[p.name] = p.position
    for a in mission.agents:
        for q, fld in _QUANTITY_FIELDS[a.modality]:
            here = f"{a.name}.{q}"
            classes.find(here)
            v = getattr(a, fld) if fld else None
            if isinstance(v, ir.Ref):
                classes.union(here, _node(v))
            elif v is not None:
                fixed[here] = v
    for c in mission.couplings:
        lhs = _node(c.lhs)
        classes.find(lhs)
        if isinstance(c.rhs, ir.Ref):
            classes.union(lhs, _node(c.rhs))
        else:
            fixed[lhs] = c.rhs
    return classes, fixed


def _value_of(classes: _Classes, fixed: dict, node: str) -> np.ndarray | None:
    """The fixed value of `node`'s class, if any member has one."""
    root = classes.find(node)
    for m in classes.groups().get(root, [node]):
        if m in fixed:
            return np.asarray(fixed[m], float)
    return None


def _arm_witnesses(
    mission: ir.Mission,
    holding: dict[str, str],
    classes: _Classes,
    fixed: dict,
    blocked: list[shapes.ConvexShape],
    lower_b: np.ndarray,
    upper_b: np.ndarray,
    disc: ir.Discretization,
) -> dict[str, ik.Witness]:
    """`ik.find_witness` for every arm whose base and target are fixed and whose tip holds no
    contact (a held contact is chosen by the solver): without its regions the IRIS cover may
    miss a thin passage the arm needs (issue 25's shelf), and without its room the default
    facets may leave the projection clearance none."""
    out: dict[str, ik.Witness] = {}
    if len(lower_b) != 2:
        return out
    for a in mission.agents:
        if not isinstance(a, ir.ArmAgent) or a.name in holding:
            continue
        base = _value_of(classes, fixed, f"{a.name}.base")
        target = _value_of(classes, fixed, f"{a.name}.target")
        if base is None or target is None:
            continue
        w = ik.find_witness(
            a.links, base, target, blocked, lower_b, upper_b, rng_seed=disc.seed or 0
        )
        if w is not None:
            out[a.name] = w
    return out


def lower(
    mission: ir.Mission,
    witnesses: bool = False,
    routes: str = "length",
    deadline: float | None = None,
) -> Lowered:
    """The flat MIP of a checked mission. `witnesses` adds, for every arm with a fixed base and
    target, the regions of a witness chain found by sampling joint angles (`_arm_witnesses`):
    a refinement of the region cover that the paper's formulation (and so the handbook's
    programs) does not have, which the pipeline asks for when the first MIP has no plan.
    `routes` picks how each UAV's route is searched: "length" (`route.shortest_route`'s Dijkstra
    search by portal-to-portal length) or "gcs" (Drake's graph of convex sets over the same
    product graph, `compiler.gcs.gcs_route`, with the Dijkstra route as a candidate, so never
    longer; the Dijkstra route where GCS declines: a free end, a graph over its size).
    `deadline` (a `time.perf_counter()` value: the solve's time limit) stops the growing of safe
    regions, the longest step, with `geometry.regions.OutOfTime` once it has passed."""
    if routes not in ("length", "gcs"):
        raise ValueError(f"unknown route search {routes!r}: use 'length' or 'gcs'")
    ws = mission.workspace
    lower_b, upper_b = np.asarray(ws.lower, float), np.asarray(ws.upper, float)
    disc = mission.discretization or ir.Discretization()
    width = disc.side_width or DEFAULT_SIDE_WIDTH
    obstacles = {o.name: obstacle_shape(o) for o in mission.obstacles}
    objects = {o.name: obstacle_shape(o) for o in mission.objects}
    obs_list = list(obstacles.values())
    model = FlatModel(name="mission")
    classes, fixed = _couplings(mission)

    # chains whose tip holds a contact: a gripper its own, an arm one its target is coupled to
    holding: dict[str, str] = {}
    for a in mission.agents:
        if isinstance(a, ir.GripperAgent):
            holding[a.name] = a.name
    for a in mission.agents:
        if isinstance(a, ir.ArmAgent):
            root = classes.find(f"{a.name}.target")
            for b in mission.agents:
                if isinstance(b, ir.FingersAgent) and classes.find(f"{b.name}.contact") == root:
                    holding[a.name] = b.name

    # regions: IRIS from the mission's fixed points first, then free cells; objects are
    # obstacles for everything but a chain that holds one (it avoids the object face by face)
    t0 = time.perf_counter()
    seeds = [list(map(float, v)) for v in fixed.values()]
    blocked = obs_list + list(objects.values())
    n_regions = disc.regions or region_count(mission)
    regions: list[Region] = []
    # a box world the writer gave no region count gets the exact cover of its free space (fast
    # at any size); a count given by hand keeps IRIS, as the paper does
    source = region_source(mission)
    # a hand alone picks contacts on its object: nothing moves through free space
    if mission.points or any(not isinstance(a, ir.FingersAgent) for a in mission.agents):
        if source == "cover":
            regions = box_cover(lower_b, upper_b, blocked, deadline=deadline)
        else:
            regions = safe_regions(
                lower_b,
                upper_b,
                blocked,
                seeds,
                max_regions=n_regions,
                rng_seed=disc.seed or 0,
                deadline=deadline,
            )
        model.log_call("generate_iris_regions")
    chain_regions = None
    if holding:
        held = {mission.agent(g).object for g in holding.values()}
        chain_seeds = seeds + [turning_centre(objects[o]).tolist() for o in sorted(held)]
        chain_regions = safe_regions(
            lower_b,
            upper_b,
            obs_list,
            chain_seeds,
            max_regions=(
                catalog.default_region_count(len(obs_list), 0)
                if disc.regions is None
                else disc.regions
            ),
            rng_seed=disc.seed or 0,
            deadline=deadline,
        )
    # a chain with exact lengths from each free arm's base to its target, clear of what blocks it
    witnesses = (
        _arm_witnesses(mission, holding, classes, fixed, blocked, lower_b, upper_b, disc)
        if witnesses
        else {}
    )
    style_regions: dict[tuple, tuple[int, ...]] = {}
    reason = None
    for a in mission.agents:
        # an arm's side instruction is a point of its chain in the strip beyond that side
        # (`ik.add_chain_side`), no side box: where a box finds no room, only a UAV is refused
        chained = isinstance(a, ir.ArmAgent | ir.GripperAgent)
        for ins in getattr(a, "instructions", []):
            for s in ins.sequence:
                key = (s.kind, s.obstacle, s.side.value if s.side else None)
                shape = obstacles[s.obstacle]
                if chained and s.kind == "pass":
                    slo, shi = ik.side_strip_box(shape, s.side.value, lower_b, upper_b)
                    if np.any(slo > shi):
                        reason = reason or (
                            f"no part of the workspace lies {s.side.value} of `{s.obstacle}` "
                            f"for the {a.modality} `{a.name}` to pass it"
                        )
                if key in style_regions:
                    continue
                if s.kind == "pass":
                    got = side_boxes(
                        shape, s.side.value, s.obstacle, lower_b, upper_b, width, obs_list
                    )
                    boxes = [] if isinstance(got, str) else [got.main, *got.ends]
                else:
                    got = ring_boxes(shape, s.obstacle, lower_b, upper_b, width, obs_list)
                    boxes = [] if isinstance(got, str) else list(got)
                if isinstance(got, str):
                    if not chained:
                        reason = reason or got
                    continue
                style_regions[key] = tuple(range(len(regions), len(regions) + len(boxes)))
                regions.extend(boxes)
                if chain_regions is not None and s.kind == "pass":
                    chain_regions.extend(boxes)
    if style_regions:
        model.log_call("augment_iris_regions")
    # cut the regions where the verifier's rays run, so that crossing one is a transition
    # between regions: the axes of every circled obstacle, and in 2D the ray of every side a UAV
    # passes (`primitives.uav`: the style rows count those transitions)
    origin = np.arange(len(regions))
    quadrants: dict[str, np.ndarray] = {}
    ray_of: dict[tuple, Ray] = {}
    flown = {
        _style_key(s)
        for a in mission.agents
        if isinstance(a, ir.UavAgent)
        for ins in a.instructions
        for s in ins.sequence
    }
    for key in style_regions:
        if key[0] == "circle" and key[1] not in quadrants:
            cut = split_quadrants(regions, turning_centre(obstacles[key[1]]))
            quadrants = {k: q[cut.parent] for k, q in quadrants.items()}
            quadrants[key[1]] = cut.quadrant
        elif key[0] == "pass" and key in flown and len(lower_b) == 2:
            ray_of[key] = side_ray(obstacles[key[1]], key[2])
            cut = split_at_ray(regions, ray_of[key])
            quadrants = {k: q[cut.parent] for k, q in quadrants.items()}
        else:
            continue
        regions = cut.regions
        origin = origin[cut.parent]
    rays = {key: ray_sides(regions, ray) for key, ray in ray_of.items()}
    pieces = {
        key: tuple(np.flatnonzero(origin == i) for i in idx) for key, idx in style_regions.items()
    }
    # which regions touch: the graph the UAV routes search (`compiler.route`)
    touch = None
    if any(isinstance(a, ir.UavAgent) for a in mission.agents):
        touch = adjacency(regions)
    region_time = time.perf_counter() - t0
    result = Lowered(
        model,
        regions,
        holding=holding,
        chain_regions=chain_regions,
        witnesses=witnesses,
        region_time_s=region_time,
        region_source=source,
    )
    if reason is not None:
        result.infeasible = reason
        return result

    # agents
    columns: dict[str, np.ndarray] = {}
    meets = _meeting_guesses(mission, regions, classes, fixed)
    for a in mission.agents:
        if isinstance(a, ir.UavAgent):
            path, legs = _uav_route(
                a, regions, touch, pieces, quadrants, rays, classes, fixed, meets, routes
            )
            # spare segments beyond one a visit: room for the corridor to move a boundary
            need = 0 if path is None else math.ceil(ROUTE_SLACK * len(path))
            n = a.segments or max(default_segments(a), need)
            tr = uav.add_trajectory(
                model, a.name, n, regions, lower_b, upper_b, disc.big_m, disc.membership or "bigm"
            )
            result.trajectories[a.name] = tr
            if path is not None:
                result.routes[a.name] = np.asarray(path, np.int64)
                result.route_legs[a.name] = legs
            columns[f"{a.name}.start"], columns[f"{a.name}.goal"] = tr.start, tr.goal
        elif isinstance(a, ir.ArmAgent | ir.GripperAgent):
            holds = a.name in holding
            arm_regions = chain_regions if holds and chain_regions is not None else regions
            facets = a.facets or ik.DEFAULT_FACETS
            if a.name in witnesses:
                w = witnesses[a.name]
                arm_regions = arm_regions + ik.witness_regions(
                    w, lower_b, upper_b, f"witness:{a.name}"
                )
                facets = a.facets or ik.facets_for_room(w.room)
            chain = ik.add_chain(
                model,
                a.name,
                a.links,
                arm_regions,
                lower_b,
                upper_b,
                facets=facets,
                samples=DEFAULT_SAMPLES if a.samples is None else a.samples,
                big_m=disc.big_m,
                projection_clearance=True,
            )
            result.chains[a.name] = chain
            columns[f"{a.name}.base"] = chain.base
            if isinstance(a, ir.ArmAgent):
                columns[f"{a.name}.target"] = chain.tip
        elif isinstance(a, ir.BipedAgent):
            result.walks[a.name] = _lower_biped(model, a, classes, fixed, regions, disc, ws)
            fs = result.walks[a.name].steps
            columns.update(
                {f"{a.name}.left": fs.left, f"{a.name}.right": fs.right, f"{a.name}.goal": fs.goal}
            )
        if isinstance(a, ir.FingersAgent | ir.GripperAgent):
            shape = objects[a.object]
            cands = sample_boundary(shape, a.resolution or default_resolution(shape))
            count = a.count if isinstance(a, ir.FingersAgent) else (a.count or 2)
            if count > len(cands):
                raise LoweringError(
                    f"`{a.name}` needs {count} distinct contacts but object `{a.object}` has "
                    f"only {len(cands)} candidates at this resolution: give a finer `resolution`"
                )
            before = len(model.constraint_blocks)
            sel = grasp.add_contact_selection(model, a.name, cands, count, a.modality)
            rho = grasp.add_wrench(model, f"{a.name}.wrench", sel, shape, a.friction)
            add_triplets(
                model,
                f"{a.name}.closure",
                [0],
                rho.index.reshape(-1),
                [1.0],
                1,
                ">=",
                MIN_ROBUSTNESS,
            )
            held = grasp.add_held_contact(model, f"{a.name}.held", sel, lower_b, upper_b)
            own = tuple(b.name for b in model.constraint_blocks[before:])
            result.grasps[a.name] = Grasp(sel, held, rho, a.object, shape, own)
            columns[f"{a.name}.contact"] = held.Y.index
            if isinstance(a, ir.GripperAgent):
                add_equal(model, f"{a.name}.tip", result.chains[a.name].tip, held.Y.index)

    # a chain that holds a contact keeps its links off the object and reaches it from outside
    for name, owner in holding.items():
        chain, held = result.chains[name], result.grasps[owner]
        segs = chain.subsegments()
        grasp.add_object_avoidance(model, f"{name}.avoid", segs[:-1], held.shape, lower_b, upper_b)
        grasp.add_tip_on_held_face(
            model,
            f"{name}.approach",
            held.selection,
            held.held,
            segs[-1][0],
            held.shape,
            lower_b,
            upper_b,
        )

    # free shared points
    for p in mission.points:
        if p.position is not None:
            continue
        P = model.add_vars(
            f"point.{p.name}", len(ws.lower), lb=lower_b, ub=upper_b, quantity=f"point.{p.name}"
        )
        Z = model.add_vars(f"point.{p.name}.H", (1, len(regions)), kind="binary")
        add_assignment(model, f"point.{p.name}.assign", Z)
        add_membership(
            model,
            f"point.{p.name}.member",
            P.index.reshape(1, 1, -1),
            Z,
            regions,
            lower_b,
            upper_b,
            disc.big_m,
        )
        result.points[p.name] = P

    def cols_of(n: str) -> np.ndarray | None:
        if n in result.points:
            return result.points[n].index
        return columns.get(n)

    for members in classes.groups().values():
        value = next((fixed[m] for m in members if m in fixed), None)
        var_members = [m for m in members if cols_of(m) is not None]
        if value is not None:
            for m in var_members:
                add_fixed(model, f"fix.{m}", cols_of(m), value)
        else:
            for m in var_members[1:]:
                add_equal(model, f"couple.{m}", cols_of(m), cols_of(var_members[0]))
    if result.trajectories:
        model.log_call("add_trajectory_endpoint_constraints")
    if result.chains:
        model.log_call("add_base_target_constraints")
    if result.grasps:
        model.log_call("add_end_effector_constraints")

    def operand_cols(v):
        if isinstance(v, ir.Ref):
            n = _node(v)
            group = classes.groups()[classes.find(n)]
            value = next((fixed[m] for m in group if m in fixed), None)
            if value is not None:
                return None, np.asarray(value, float)
            return next(cols_of(m) for m in group if cols_of(m) is not None), None
        return None, np.asarray(v, float)

    diameter = float(np.linalg.norm(upper_b - lower_b))
    for k, dist in enumerate(mission.distances):
        add_distance(
            model,
            f"distance{k}",
            operand_cols(dist.a),
            operand_cols(dist.b),
            dist.sense,
            dist.bound,
            diameter,
        )

    # spatial styles
    for a in mission.agents:
        if a.name in result.chains:
            for i, ins in enumerate(a.instructions):
                for j, s in enumerate(ins.sequence):
                    strip = ik.side_strip_box(obstacles[s.obstacle], s.side.value, lower_b, upper_b)
                    ik.add_chain_side(
                        model,
                        f"{a.name}.style{i}.{j}",
                        result.chains[a.name],
                        *strip,
                        lower_b,
                        upper_b,
                    )
            continue
        if a.name not in result.trajectories:
            continue
        traj = result.trajectories[a.name]
        # one set of crossing columns per ray and per circled obstacle, whichever styles use it
        counted: dict[tuple, VarBlock] = {}
        span = float(np.max(upper_b - lower_b))
        for i, ins in enumerate(a.instructions):
            events = []
            for j, s in enumerate(ins.sequence):
                key = _style_key(s)
                name = f"{a.name}.style{i}.{j}"
                if s.kind == "circle":
                    if key not in counted:
                        counted[key] = uav.add_circle_crossings(
                            model, f"{a.name}.circle.{s.obstacle}", traj, quadrants[s.obstacle]
                        )
                    ev = uav.add_circle(
                        model,
                        name,
                        traj,
                        quadrants[s.obstacle],
                        s.times,
                        s.direction,
                        crossings=counted[key],
                    )
                elif key in rays:
                    if key not in counted:
                        counted[key] = uav.add_ray_crossings(
                            model,
                            f"{a.name}.ray.{s.obstacle}.{s.side.value}",
                            traj,
                            *rays[key],
                            ray_of[key].across,
                            RAY_MARGIN * span,
                            span,
                        )
                    ev = uav.add_ray_pass(model, name, counted[key], s.times)
                else:
                    idx = pieces[key]
                    ev = uav.add_pass(model, name, traj, idx[0], (idx[1], idx[2]), s.times)
                events.append(ev)
            switch = None
            for j in range(1, len(events)):
                switch = uav.add_order(
                    model, f"{a.name}.style{i}.order{j}", events[j - 1], events[j], switch
                )

    _objective(mission, result, classes, fixed)
    return result


def _style_key(s: ir.Style) -> tuple:
    """The regions a style needs are made once per (kind, obstacle, side)."""
    return (s.kind, s.obstacle, s.side.value if s.side else None)


def _uav_route(
    a: ir.UavAgent,
    regions: list[Region],
    touch: np.ndarray,
    pieces: dict,
    quadrants: dict[str, np.ndarray],
    rays: dict[tuple, tuple[np.ndarray, np.ndarray]],
    classes: _Classes,
    fixed: dict,
    meets: dict[str, np.ndarray],
    search: str = "length",
) -> tuple[list[int] | None, np.ndarray | None]:
    """The shortest region route that meets the UAV's instructions (`compiler.route`), by
    length where the UAV's ends are known (fixed, or a meeting point's guess in `meets`), and
    its legs; the route of fewest regions where the writer's segment count is below the
    shortest one's length."""
    instructions = []
    for ins in a.instructions:
        seq = []
        for s in ins.sequence:
            if s.kind == "circle":
                seq.append(route.CircleStyle(quadrants[s.obstacle], s.times, s.direction))
            elif _style_key(s) in rays:
                below, above = rays[_style_key(s)]
                seq.append(
                    route.RayStyle(frozenset(below.tolist()), frozenset(above.tolist()), s.times)
                )
            else:
                main, e0, e1 = (
                    frozenset(p.tolist()) for p in pieces[(s.kind, s.obstacle, s.side.value)]
                )
                seq.append(route.PassStyle(main, (e0, e1), s.times))
        instructions.append(seq)
    ends, points = [], []
    for q in ("start", "goal"):
        node = f"{a.name}.{q}"
        p = _value_of(classes, fixed, node)
        if p is None:
            p = meets.get(classes.find(node))
        points.append(p)
        ends.append(
            range(len(regions))
            if p is None
            else [i for i, r in enumerate(regions) if r.contains(p)]
        )
    geometry = route.RouteGeometry(regions, points[0], points[1])
    path = route.shortest_route(touch, ends[0], ends[1], instructions, geometry)
    if path is not None and search == "gcs" and points[0] is not None and points[1] is not None:
        from m3pdsl.compiler.gcs import gcs_route

        found = gcs_route(
            regions,
            touch,
            ends[0],
            ends[1],
            instructions,
            points[0],
            points[1],
            time_limit=GCS_TIME_LIMIT_S,
            order=1,
            candidates=[path],
        )
        if found is not None:
            path = [int(r) for r in found.route]
    if path is not None and a.segments is not None and a.segments < len(path):
        path = route.shortest_route(touch, ends[0], ends[1], instructions)
    return path, None if path is None else geometry.legs(path)


GCS_TIME_LIMIT_S = 10.0  # the most one UAV's GCS route search may take (`lower(routes="gcs")`)


def _meeting_guesses(
    mission: ir.Mission, regions: list[Region], classes: _Classes, fixed: dict
) -> dict[str, np.ndarray]:
    """A guess for each free point that UAVs fly to or from (a meeting point): the centre of
    the region nearest, in the sum of straight-line distances, to the fixed other ends of the
    UAVs that share it. Only for the routes (`hints`): the MIP chooses the point itself."""
    ends: dict[str, list[np.ndarray]] = {}
    for a in mission.agents:
        if not isinstance(a, ir.UavAgent):
            continue
        for q, other in (("start", "goal"), ("goal", "start")):
            node = f"{a.name}.{q}"
            far = _value_of(classes, fixed, f"{a.name}.{other}")
            if _value_of(classes, fixed, node) is None and far is not None:
                ends.setdefault(classes.find(node), []).append(far)
    if not ends or not regions:
        return {}
    centres = np.array([r.chebyshev_center()[0] for r in regions], float)
    ok = np.isfinite(centres).all(axis=1)
    out = {}
    for root, far in ends.items():
        cost = sum(np.linalg.norm(centres - f, axis=1) for f in far)
        cost = np.where(ok, cost, np.inf)
        if np.isfinite(cost).any():
            out[root] = centres[int(np.argmin(cost))]
    return out


def _lower_biped(
    model: FlatModel,
    a: ir.BipedAgent,
    classes: _Classes,
    fixed: dict,
    regions: list[Region],
    disc: ir.Discretization,
    ws: ir.Workspace,
) -> Walk:
    """Footsteps in the walking frame the starting feet give (right to left foot is lateral)."""
    left = _value_of(classes, fixed, f"{a.name}.left")
    right = _value_of(classes, fixed, f"{a.name}.right")
    goal = _value_of(classes, fixed, f"{a.name}.goal")
    step = a.step_length or footstep.DEFAULT_STEP_LENGTH
    if left is not None and right is not None and np.linalg.norm(left - right) > 1e-9:
        e_lat = (left - right) / np.linalg.norm(left - right)
        mid = 0.5 * (left + right)
    else:
        e_lat, mid = np.array([-1.0, 0.0]), np.asarray(left if left is not None else right)
    forward = np.array([e_lat[1], -e_lat[0]])
    if a.steps is not None:
        n = a.steps
    else:
        far = (
            float(np.linalg.norm(goal - mid))
            if goal is not None and mid is not None
            else float(np.linalg.norm(np.subtract(ws.upper, ws.lower)))
        )
        # a sideways walk covers about half a step per step: room for that, and two spare
        n = catalog.default_step_count(far, step)
    fs = footstep.add_footsteps(
        model,
        a.name,
        n,
        regions,
        ws.lower,
        ws.upper,
        step,
        e_lat,
        big_m=disc.big_m,
    )
    return Walk(fs, np.zeros(2) if mid is None else np.asarray(mid, float), forward)


UAV_LENGTH_WEIGHT = 0.01
"""The weight of a UAV's `length` in the default objective, beside its `smoothness` (weight 1).

The paper minimizes jerk alone. Jerk alone does not price a detour: a zero-jerk parabola that
swings far out costs nothing, and a drone meeting others looped out to the far wall before
turning back. The control polygon's squared steps (`length`, the velocity's energy at a fixed
time per segment) at this weight make wide arcs cost; measured over the UAV bench missions it
shortens paths by about a fifth at the same solve time (`benchmarks/peers.py` reports the
length and the paper's curvature). Write `minimize smoothness(u)` for the paper's objective."""


def default_objective(mission: ir.Mission) -> ir.Objective:
    """The objective of a mission that states none: each UAV's smoothness plus
    `UAV_LENGTH_WEIGHT` times its length, each biped's step count plus 0.1 times its step
    length, and the grasp robustness of each hand (maximized)."""
    uavs = [a.name for a in mission.agents if isinstance(a, ir.UavAgent)]
    walkers = [a.name for a in mission.agents if isinstance(a, ir.BipedAgent)]
    hands = [a.name for a in mission.agents if isinstance(a, ir.FingersAgent | ir.GripperAgent)]
    terms = []
    if uavs:
        terms.append(ir.Term(measure=ir.Measure.SMOOTHNESS, agents=uavs))
        terms.append(ir.Term(weight=UAV_LENGTH_WEIGHT, measure=ir.Measure.LENGTH, agents=uavs))
    if walkers:
        terms.append(ir.Term(measure=ir.Measure.STEPS, agents=walkers))
        terms.append(ir.Term(weight=0.1, measure=ir.Measure.LENGTH, agents=walkers))
    if hands:
        terms.append(ir.Term(weight=-1.0, measure=ir.Measure.ROBUSTNESS, agents=hands))
    return ir.Objective(sense="minimize", terms=terms)


def _objective(mission: ir.Mission, result: Lowered, classes: _Classes, fixed: dict) -> None:
    model = result.model
    objective = mission.objective or default_objective(mission)
    if objective.sense == "maximize":
        model.sense = "maximize"
    for t_i, term in enumerate(objective.terms):
        for name in term.agents:
            label = f"objective{t_i}.{name}"
            m = term.measure.value
            if name in result.trajectories:
                traj = result.trajectories[name]
                norm = "l1" if m.endswith("_l1") else "l2"
                if m.startswith("smoothness"):
                    uav.add_smoothness(model, label, traj, term.weight, norm)
                    continue
                if m.startswith("length"):
                    uav.add_length(model, label, traj, term.weight, norm)
                    continue
            elif name in result.walks:
                walk = result.walks[name]
                fs = walk.steps
                if m == "steps":
                    footstep.add_step_count(model, label, fs, term.weight)
                    continue
                if m == "length":
                    footstep.add_step_length(model, label, fs, term.weight)
                    continue
                if m == "goal_error":
                    goal = _value_of(classes, fixed, f"{name}.goal")
                    if goal is not None:
                        footstep.add_goal_error(model, label, fs, goal, term.weight)
                    continue
                if m == "deviation":
                    footstep.add_lane_deviation(
                        model, label, fs, walk.start_mid, walk.forward, term.weight
                    )
                    continue
            elif name in result.grasps and m == "robustness":
                grasp.add_robustness(model, label, result.grasps[name].rho, term.weight)
                continue
            raise LoweringError(f"objective measure `{m}` does not apply to `{name}`")


def add_distance(
    model: FlatModel, name: str, a, b, sense: str, bound: float, diameter: float
) -> None:
    """distance(a, b) <= bound by an inscribed polytope (8 directions in 2D, a cube in 3D: the
    bound then holds exactly); >= bound by choosing one of the circumscribing directions."""
    (ca, va), (cb, vb) = a, b
    d = (ca if ca is not None else cb).size if (ca is not None or cb is not None) else len(va)
    if d == 2:
        angles = np.arange(8) * math.pi / 4
        U = np.column_stack([np.cos(angles), np.sin(angles)])
        inner = bound * math.cos(math.pi / 8)
    else:
        U = np.vstack([np.eye(3), -np.eye(3)])
        inner = bound / math.sqrt(3)
    K = U.shape[0]
    const = np.zeros(K)
    rows, cols, vals = [], [], []
    for cols_x, v_x, sign in ((ca, va, 1.0), (cb, vb, -1.0)):
        if cols_x is None:
            const += sign * (U @ v_x)
        else:
            for i in range(d):
                rows.append(np.arange(K))
                cols.append(np.full(K, cols_x[i]))
                vals.append(sign * U[:, i])
    if not rows:
        return  # both fixed: the checker already decided it
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    if sense == "<=":
        add_triplets(model, name, rows, cols, vals, K, "<=", inner - const)
        return
    s = model.add_vars(f"{name}.side", (1, K), kind="binary")
    add_assignment(model, f"{name}.pick", s)
    M = diameter + bound
    add_triplets(
        model,
        f"{name}.far",
        np.r_[rows, np.arange(K)],
        np.r_[cols, s.index.reshape(-1)],
        np.r_[vals, -M * np.ones(K)],
        K,
        ">=",
        bound - M - const,
    )

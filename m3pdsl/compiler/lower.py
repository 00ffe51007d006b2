"""Lowering: a checked mission (IR) to one flat MIP, choosing the discretization the writer left open.

Today this lowers UAV missions (one or several UAVs, shared points fixed or free, couplings,
distance bounds, spatial styles, objectives); other modalities are refused with a clear message
until their primitives exist.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from m3pdsl.geometry import shapes
from m3pdsl.geometry.regions import (
    Region,
    ring_boxes,
    safe_regions,
    side_boxes,
    split_quadrants,
    turning_centre,
)
from m3pdsl.ir import models as ir
from m3pdsl.model import FlatModel, VarBlock
from m3pdsl.primitives import uav
from m3pdsl.primitives.common import (
    add_assignment,
    add_equal,
    add_fixed,
    add_membership,
    add_triplets,
)

DEFAULT_SIDE_WIDTH = 0.2


class LoweringError(Exception):
    """The mission is valid but asks for something the lowering cannot build yet."""


@dataclass
class Lowered:
    model: FlatModel
    regions: list[Region]
    trajectories: dict[str, uav.Trajectory] = field(default_factory=dict)
    points: dict[str, VarBlock] = field(default_factory=dict)
    infeasible: str | None = None  # a reason known before solving (no room for a side box, ...)
    region_time_s: float = 0.0


def obstacle_shape(o: ir.Obstacle) -> shapes.ConvexShape:
    s = o.shape
    return shapes.box(s.lower, s.upper) if isinstance(s, ir.Box) else shapes.polygon(s.vertices)


def default_segments(agent: ir.UavAgent) -> int:
    """Enough segments for the route: a base, plus room for each side box and ring turn."""
    n = 6
    for ins in agent.instructions:
        for s in ins.sequence:
            n += 3 * s.times if s.kind == "pass" else 5 * s.times
    return n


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


def lower(mission: ir.Mission) -> Lowered:
    import time

    unsupported = sorted({a.modality for a in mission.agents if a.modality != "uav"})
    if unsupported:
        raise LoweringError(
            f"solving {', '.join(unsupported)} agents is not available yet: this build lowers uav "
            "missions only (`m3p check` still checks the whole mission)"
        )
    ws = mission.workspace
    lower_b, upper_b = np.asarray(ws.lower, float), np.asarray(ws.upper, float)
    disc = mission.discretization or ir.Discretization()
    width = disc.side_width or DEFAULT_SIDE_WIDTH
    obstacles = {o.name: obstacle_shape(o) for o in mission.obstacles}
    obs_list = list(obstacles.values())
    model = FlatModel(name="mission")

    # regions: IRIS from the mission's fixed points first, then free cells; then style boxes
    t0 = time.perf_counter()
    seeds = [p.position for p in mission.points if p.position is not None]
    for a in mission.agents:
        seeds += [q for q in (a.start, a.goal) if isinstance(q, list)]
    n_regions = disc.regions or max(4, 2 * len(obs_list) + 4)
    regions = safe_regions(
        lower_b, upper_b, obs_list, seeds, max_regions=n_regions, rng_seed=disc.seed or 0
    )
    model.log_call("generate_iris_regions")
    style_regions: dict[tuple, tuple[int, ...]] = {}
    reason = None
    for a in mission.agents:
        for ins in a.instructions:
            for s in ins.sequence:
                key = (s.kind, s.obstacle, s.side.value if s.side else None)
                if key in style_regions:
                    continue
                shape = obstacles[s.obstacle]
                if s.kind == "pass":
                    got = side_boxes(
                        shape, s.side.value, s.obstacle, lower_b, upper_b, width, obs_list
                    )
                    boxes = [] if isinstance(got, str) else [got.main, *got.ends]
                else:
                    got = ring_boxes(shape, s.obstacle, lower_b, upper_b, width, obs_list)
                    boxes = [] if isinstance(got, str) else list(got)
                if isinstance(got, str):
                    reason = reason or got
                    continue
                style_regions[key] = tuple(range(len(regions), len(regions) + len(boxes)))
                regions.extend(boxes)
    if style_regions:
        model.log_call("augment_iris_regions")
    # cut the regions at the axes of every circled obstacle, so ray crossings become transitions
    origin = np.arange(len(regions))
    quadrants: dict[str, np.ndarray] = {}
    for key in style_regions:
        if key[0] != "circle" or key[1] in quadrants:
            continue
        cut = split_quadrants(regions, turning_centre(obstacles[key[1]]))
        regions = cut.regions
        origin = origin[cut.parent]
        quadrants = {k: q[cut.parent] for k, q in quadrants.items()}
        quadrants[key[1]] = cut.quadrant
    pieces = {
        key: tuple(np.flatnonzero(np.isin(origin, [i])) for i in idx)
        for key, idx in style_regions.items()
    }
    region_time = time.perf_counter() - t0
    result = Lowered(model, regions, region_time_s=region_time)
    if reason is not None:
        result.infeasible = reason
        return result

    # trajectories
    for a in mission.agents:
        n = a.segments or default_segments(a)
        result.trajectories[a.name] = uav.add_trajectory(
            model, a.name, n, regions, lower_b, upper_b, disc.big_m, disc.membership or "bigm"
        )

    # shared points, couplings
    classes = _Classes()
    fixed: dict[str, list[float]] = {}
    for p in mission.points:
        classes.find(p.name)
        if p.position is not None:
            fixed[p.name] = p.position
        else:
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
    columns: dict[str, np.ndarray] = {f"point:{n}": P.index for n, P in result.points.items()}

    def node(ref: ir.Ref) -> str:
        return ref.name if ref.quantity is None else f"{ref.name}.{ref.quantity}"

    for a in mission.agents:
        traj = result.trajectories[a.name]
        columns[f"{a.name}.start"] = traj.start
        columns[f"{a.name}.goal"] = traj.goal
        for q in ("start", "goal"):
            v = getattr(a, q)
            here = f"{a.name}.{q}"
            classes.find(here)
            if isinstance(v, ir.Ref):
                classes.union(here, node(v))
            elif v is not None:
                fixed[here] = v
    for c in mission.couplings:
        lhs = node(c.lhs)
        classes.find(lhs)
        if isinstance(c.rhs, ir.Ref):
            classes.union(lhs, node(c.rhs))
        else:
            fixed[lhs] = c.rhs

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
    model.log_call("add_trajectory_endpoint_constraints")

    def operand_cols(v):
        if isinstance(v, ir.Ref):
            n = node(v)
            root = classes.find(n)
            group = classes.groups()[root]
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
        traj = result.trajectories[a.name]
        for i, ins in enumerate(a.instructions):
            events = []
            for j, s in enumerate(ins.sequence):
                idx = pieces[(s.kind, s.obstacle, s.side.value if s.side else None)]
                name = f"{a.name}.style{i}.{j}"
                if s.kind == "pass":
                    events.append(
                        uav.add_pass(model, name, traj, idx[0], (idx[1], idx[2]), s.times)
                    )
                else:
                    events.append(
                        uav.add_circle(
                            model, name, traj, quadrants[s.obstacle], s.times, s.direction
                        )
                    )
            for j in range(1, len(events)):
                uav.add_order(model, f"{a.name}.style{i}.order{j}", events[j - 1], events[j])

    # objective
    objective = mission.objective or ir.Objective(
        sense="minimize",
        terms=[ir.Term(measure=ir.Measure.SMOOTHNESS, agents=[a.name for a in mission.agents])],
    )
    if objective.sense == "maximize":
        model.sense = "maximize"
    for t_i, term in enumerate(objective.terms):
        for name in term.agents:
            traj = result.trajectories[name]
            label = f"objective{t_i}.{name}"
            m = term.measure.value
            if m.startswith("smoothness"):
                uav.add_smoothness(
                    model, label, traj, term.weight, "l1" if m.endswith("_l1") else "l2"
                )
            elif m.startswith("length"):
                uav.add_length(model, label, traj, term.weight, "l1" if m.endswith("_l1") else "l2")
            else:
                raise LoweringError(f"objective measure `{m}` does not apply to uav `{name}`")
    return result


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

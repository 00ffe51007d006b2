"""The paper's 23 LLM-callable functions (appendix "LLM-Callable API"), CVXPY-native.

Each function calls the primitives on the session's flat model and returns what the paper's
programs expect: initialization functions return ``cp.Variable``s (one per variable block) and a
``var_dict``; constraint functions return a list of CVXPY constraints, one per constraint block
the primitive wrote (see :mod:`m3pdsl.handbook.session`). A program may mix in its own
variables and constraints: a ``cp.Variable`` passed where a point or an assignment is expected
is adopted as a block, any other expression is equated in CVXPY directly.

Where a paper function covers only part of a primitive that builds several parts at once
(a chain's variables before its regions are known, footsteps whose walking frame comes from
their starting feet), the handbook calls the primitive's own part-builders in the order the
program asks for them.
"""

from __future__ import annotations

import dataclasses
import difflib
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import cvxpy as cp
import numpy as np

from m3pdsl.compiler.lower import MIN_ROBUSTNESS, RAY_MARGIN, default_resolution
from m3pdsl.geometry import shapes
from m3pdsl.geometry.objects import Contacts, sample_boundary
from m3pdsl.geometry.regions import (
    Ray,
    ray_sides,
    ring_boxes,
    safe_regions,
    side_boxes,
    side_ray,
    split_at_ray,
    split_quadrants,
    turning_centre,
)
from m3pdsl.handbook.geometry import (
    SafeRegion,
    SpatialStyle,
    SpatialStyles,
    as_regions,
    parse_obstacle_map,
    points,
    styles_of,
    vec,
)
from m3pdsl.handbook.session import (
    PHASES,
    ROLES,
    Agent,
    HandbookError,
    HandbookWarning,
    ObjectiveSpec,
    Session,
    api,
    current,
)
from m3pdsl.model import VarBlock
from m3pdsl.primitives import footstep, grasp, ik, uav
from m3pdsl.primitives.common import (
    add_assignment,
    add_equal,
    add_fixed,
    add_membership,
    stack_regions,
    tight_big_m,
)

DEFAULT_GRASP_FINGERS = 2
"""The paper's grasp selects two contacts (two fingers)."""


# -- helpers ---------------------------------------------------------------------------------


def _workspace(s: Session, what: str) -> tuple[np.ndarray, np.ndarray]:
    if s.workspace is None:
        raise HandbookError(f"{what} needs the workspace bounds: call generate_iris_regions first")
    return s.workspace


def _dim(s: Session) -> int:
    return 2 if s.workspace is None else s.workspace[0].size


def _is_expr(v: Any) -> bool:
    return isinstance(v, cp.Expression)


def _as_list(v: Any) -> list[Any] | None:
    """The items when `v` is a list of variables (a multi-UAV C_list / H_list), else None."""
    if isinstance(v, list | tuple) and v and all(_is_expr(x) for x in v):
        return list(v)
    return None


def _emit(s: Session, n0: int) -> list[cp.Constraint]:
    """The CVXPY constraints of the blocks written since the model had `n0` of them."""
    return s.constraints(s.since(n0))


def _block(s: Session, v: Any, what: str) -> VarBlock:
    """The block a variable shows (a program's own variable is adopted)."""
    if not isinstance(v, cp.Variable):
        raise HandbookError(f"{what} must be a cvxpy Variable, got {type(v).__name__}")
    blk = s.block_of(v)
    return blk if blk is not None else s.adopt(v)


def _agent(s: Session, v: Any, kinds: tuple[str, ...], what: str, fn: str) -> Agent:
    a = s.agent_of(v, kinds)
    if a is None:
        made = {
            "uav": "initialize_trajectory_problem",
            "arm": "initialize_kinematic_problem",
            "gripper": "initialize_grasp_problem",
            "biped": "initialize_footstep_problem",
            "fingers": "initialize_finger_selection_problem",
        }
        makers = " or ".join(dict.fromkeys(made[k] for k in kinds))
        raise HandbookError(f"{fn}: {what} must be a variable made by {makers}")
    return a


def _value(v: Any) -> Any:
    """A point given as numbers, or an expression (a list holding expressions is stacked)."""
    if isinstance(v, list | tuple) and any(_is_expr(x) for x in v):
        return cp.hstack([cp.reshape(x, (x.size,), order="C") if _is_expr(x) else x for x in v])
    return v


def _equate(s: Session, name: str, cols: np.ndarray, value: Any, what: str) -> list[cp.Constraint]:
    """Rows `x[cols] = value`: fixed for numbers, joined for variables (through the model),
    an equality in CVXPY for other expressions. Returns the CVXPY-only constraints."""
    value = _value(value)
    if value is None:
        return []
    cols = np.asarray(cols, np.int64).reshape(-1)
    with s.placed(PHASES["couplings"]):
        if _is_expr(value):
            if value.size != cols.size:
                raise HandbookError(f"{what} has {value.size} entries, expected {cols.size}")
            vcols = s.columns(value)
            if vcols is not None:
                add_equal(s.model, s.row_name(name), cols, vcols)
                return []
            flat = value if value.ndim == 1 else cp.reshape(value, (value.size,), order="C")
            return [s.selection(cols) == flat]
        v = vec(value, what)
        if v.size != cols.size:
            raise HandbookError(f"{what} has {v.size} coordinates, expected {cols.size}")
        add_fixed(s.model, s.row_name(name), cols, v)
    return []


def _scope(s: Session, base: str) -> str:
    """`base`, or `base#k` when a block named `base...` exists already."""
    names = {b.name for b in s.model.constraint_blocks} | {b.name for b in s.model.var_blocks}
    names |= {t.name for t in s.model.objective_terms}
    taken = any(n == base or n.startswith(base + ".") for n in names)
    if not taken:
        return base
    k = 1
    while any(n == f"{base}#{k}" or n.startswith(f"{base}#{k}.") for n in names):
        k += 1
    return f"{base}#{k}"


def _warn_small_big_m(big_m: float, regions: list, lo: np.ndarray, hi: np.ndarray) -> None:
    """Warn when `big_m` is below a region row's largest violation over the workspace: such a
    row then cuts off points that the region's assignment should leave free."""
    A, b, _ = stack_regions(regions)
    need = float(tight_big_m(A, b, lo, hi).max())
    if big_m < need - 1e-9:
        warnings.warn(
            f"big_M = {big_m:g} is below {need:.3g}, the largest violation of a region's row over "
            f"the workspace {lo.tolist()} .. {hi.tolist()}: points assigned elsewhere may be cut "
            "off (the problem can become infeasible); give at least that, or M=None for a tight "
            "M per row",
            HandbookWarning,
            stacklevel=4,
        )


def _check_regions(H: VarBlock, regions: list, what: str) -> None:
    if H.shape[-1] != len(regions):
        raise HandbookError(
            f"{what}: the assignment has {H.shape[-1]} region columns but {len(regions)} regions "
            "were given (initialize with len(iris_regions) of the regions you pass)"
        )


# -- initialization --------------------------------------------------------------------------


@api
def generate_iris_regions(
    bounding_lb: Any,
    bounding_ub: Any,
    endpoints: Any,
    num_regions: int,
    obstacle_map: Mapping[str, Any],
) -> tuple[list[SafeRegion], list[np.ndarray], SpatialStyles, list[str]]:
    """Convex collision-free regions (Drake IRIS) seeded at `endpoints` first, then at the free
    cells between the obstacles, at most `num_regions` of them.

    Returns ``(iris_regions, obstacles_list_plt, styles, obstacle_keys)``: the regions (with
    ``.A()``/``.b()``), each obstacle's vertices (for plotting), the spatial instructions of
    the obstacle map (filled in by :func:`augment_iris_regions`) and the obstacle names.
    """
    s = current()
    lo, hi = vec(bounding_lb, "bounding_lb"), vec(bounding_ub, "bounding_ub")
    if lo.size != hi.size or np.any(hi <= lo):
        raise HandbookError(f"workspace bounds {lo.tolist()} .. {hi.tolist()} are not a box")
    specs = parse_obstacle_map(obstacle_map, lo.size)
    seeds = [] if endpoints is None else points(endpoints, "endpoints", lo.size)
    for i, p in enumerate(seeds):
        if p.size != lo.size:
            raise HandbookError(f"endpoint {i} has {p.size} coordinates, the workspace {lo.size}")
    n = int(num_regions)
    if n < 1:
        raise HandbookError(f"num_regions must be at least 1, got {num_regions!r}")
    regions = safe_regions(lo, hi, [o.shape for o in specs], [p.tolist() for p in seeds], n)
    if not regions:
        raise HandbookError(
            "IRIS found no free seed: every endpoint and cell is inside an obstacle"
        )
    s.workspace = (lo, hi)
    return (
        [SafeRegion(r) for r in regions],
        [np.array(o.shape.vertices, float) for o in specs],
        styles_of(specs),
        [o.name for o in specs],
    )


@api
def augment_iris_regions(
    iris_regions: Any,
    obstacle_map: Mapping[str, Any],
    styles: Any,
    side_width: float,
    *,
    rays: Any = None,
) -> tuple[list[SafeRegion], SpatialStyles]:
    """Add the side boxes of every spatial instruction: for a pass a box along the side and one
    at each end of it, for a circle four boxes around the obstacle (and every region cut at the
    obstacle's axes, so the turns can be counted). In 2D every region is also cut where the ray
    of a pass style runs (from the obstacle's centre out through that side, as the verifier
    counts it), so that a UAV's crossings of it are transitions between regions.

    `rays` (keyword, optional) names the pass styles whose rays the regions are cut at: the
    indices of the styles (in `styles`) or the styles themselves; by default every pass style's
    (a UAV's pass needs its ray, an arm's only its side, ``[]`` leaves the regions uncut).

    Returns ``(iris_regions, styles)``: the regions with the boxes appended and the styles with
    their region indices. The styles list given is filled in place (and returned), so a program
    may keep using the name it got from :func:`generate_iris_regions`.
    """
    s = current()
    lo, hi = _workspace(s, "augment_iris_regions")
    regions = as_regions(iris_regions)
    specs = parse_obstacle_map(obstacle_map, lo.size)
    shape_of = {o.name: o.shape for o in specs}
    obs = [o.shape for o in specs]
    if isinstance(styles, list) and styles and all(isinstance(x, SpatialStyle) for x in styles):
        work = styles
        if any(x.augmented for x in styles):
            work = SpatialStyles(
                dataclasses.replace(
                    x,
                    main=None,
                    ends=None,
                    quadrant=None,
                    num_regions=None,
                    strip=None,
                    refused=None,
                    ray=None,
                    sides=None,
                )
                for x in styles
            )
    else:
        work = styles_of(specs)
    width = float(side_width)
    if not width > 0:
        raise HandbookError(f"side_width must be positive, got {side_width!r}")
    boxes: dict[tuple, tuple[int, ...]] = {}
    refused: dict[tuple, str] = {}  # pass styles whose side box finds no room
    for st in work:
        if st.obstacle not in shape_of:
            raise HandbookError(f"style for {st.obstacle!r}: no such obstacle in obstacle_map")
        key = (st.relation, st.obstacle, st.side)
        if key in boxes:
            continue
        shape = shape_of[st.obstacle]
        if st.relation == "pass":
            if lo.size == 2 and st.side in ("front", "back"):
                raise HandbookError(
                    f"obstacle {st.obstacle!r}: style {st.side!r} needs a 3D workspace"
                )
            got = side_boxes(shape, st.side, st.obstacle, lo, hi, width, obs)
            new = [] if isinstance(got, str) else [got.main, *got.ends]
        else:
            got = ring_boxes(shape, st.obstacle, lo, hi, width, obs)
            new = [] if isinstance(got, str) else list(got)
        if isinstance(got, str):
            if st.relation == "pass" and lo.size == 2:
                # an arm needs no box, only the strip (`ik.add_chain_side`): a UAV that follows
                # this style is refused in add_spatial_relation_constraints, as in the lowering
                refused[key] = got
                continue
            raise HandbookError(got)
        boxes[key] = tuple(range(len(regions), len(regions) + len(new)))
        regions.extend(new)
    # cut the regions where the verifier's rays run, in the order of the styles, as the
    # compiler's lowering does: the axes of every circled obstacle, and in 2D the ray of every
    # pass style in `rays` (`primitives.uav`: the style rows count those transitions)
    cut_at = _ray_keys(work, rays) if lo.size == 2 else set()
    origin = np.arange(len(regions))
    quadrants: dict[str, np.ndarray] = {}
    ray_of: dict[tuple, Ray] = {}
    for st in work:
        key = (st.relation, st.obstacle, st.side)
        if st.relation == "circle" and st.obstacle not in quadrants:
            cut = split_quadrants(regions, turning_centre(shape_of[st.obstacle]))
            quadrants = {k: q[cut.parent] for k, q in quadrants.items()}
            quadrants[st.obstacle] = cut.quadrant
        elif st.relation == "pass" and key in cut_at and key in boxes and key not in ray_of:
            ray_of[key] = side_ray(shape_of[st.obstacle], st.side)
            cut = split_at_ray(regions, ray_of[key])
            quadrants = {k: q[cut.parent] for k, q in quadrants.items()}
        else:
            continue
        regions = cut.regions
        origin = origin[cut.parent]
    sides = {key: ray_sides(regions, ray) for key, ray in ray_of.items()}
    for st in work:
        st.num_regions = len(regions)
        if st.relation == "pass":
            key = (st.relation, st.obstacle, st.side)
            st.ray, st.sides = ray_of.get(key), sides.get(key)
            if lo.size == 2:
                st.strip = ik.side_strip_box(shape_of[st.obstacle], st.side, lo, hi)
            if key in refused:
                st.main, st.ends, st.refused = None, None, refused[key]
                continue
            pieces = [tuple(int(j) for j in np.flatnonzero(origin == i)) for i in boxes[key]]
            st.main, st.ends = pieces[0], (pieces[1], pieces[2])
        else:
            st.quadrant = quadrants[st.obstacle]
    return [SafeRegion(r) for r in regions], work


def _ray_keys(work: list[SpatialStyle], rays: Any) -> set[tuple]:
    """The (relation, obstacle, side) of the pass styles `augment_iris_regions` cuts at."""
    if rays is None:
        chosen = list(work)
    else:
        if isinstance(rays, SpatialStyle | int | np.integer):
            rays = [rays]
        chosen = []
        for r in rays:
            if isinstance(r, SpatialStyle):
                chosen.append(r)
            elif isinstance(r, int | np.integer) and not isinstance(r, bool):
                if not 0 <= r < len(work):
                    raise HandbookError(f"rays: no style {r!r} among the {len(work)} styles")
                chosen.append(work[int(r)])
            else:
                raise HandbookError(f"rays: {r!r} is neither a style nor a style's index")
    return {(x.relation, x.obstacle, x.side) for x in chosen if x.relation == "pass"}


@api
def initialize_trajectory_problem(num_segments: int | Sequence[int], num_regions: int) -> Any:
    """Cubic Bezier control points ``C`` (shown as a ``(4 N, d)`` matrix: row ``4 j + k`` is
    control point k of segment j) and the binary region assignment ``H`` (N, regions).

    Returns ``(C, H, var_dict)``; with a list of segment counts (several UAVs)
    ``(C_list, H_list, var_dict)`` with keys ``C_i``, ``H_i`` (and ``C``, ``H`` the lists).
    """
    s = current()
    multi = isinstance(num_segments, list | tuple | np.ndarray)
    counts = [int(n) for n in (num_segments if multi else [num_segments])]
    R = int(num_regions)
    if R < 1 or any(n < 1 for n in counts):
        raise HandbookError(
            f"need at least one segment and one region, got {num_segments!r}, {num_regions!r}"
        )
    d = _dim(s)
    lo, hi = s.workspace if s.workspace is not None else (np.full(d, -np.inf), np.full(d, np.inf))
    Cs, Hs = [], []
    var_dict: dict[str, Any] = {}
    for i, N in enumerate(counts):
        name = s.fresh("uav")
        C = s.model.add_vars(
            f"{name}.C",
            (N, 4, d),
            lb=np.broadcast_to(lo, (N, 4, d)),
            ub=np.broadcast_to(hi, (N, 4, d)),
            quantity=f"{name}.control_points",
        )
        H = s.model.add_vars(f"{name}.H", (N, R), kind="binary", quantity=f"{name}.regions")
        own = {"C": s.var(C), "H": s.var(H)}
        s.add_agent(Agent(name, "uav", own, {"traj": uav.Trajectory(C, H)}), [C, H])
        Cs.append(own["C"])
        Hs.append(own["H"])
        if multi:
            var_dict[f"C_{i}"], var_dict[f"H_{i}"] = own["C"], own["H"]
    if not multi:
        var_dict.update(C=Cs[0], H=Hs[0])
        return Cs[0], Hs[0], var_dict
    var_dict.update(C=Cs, H=Hs)
    return Cs, Hs, var_dict


def _init_chain(kind: str, link_lengths: Any, n_poly: int, num_intermediate: int, base: Any):
    s = current()
    lengths = vec(link_lengths, "link_lengths")
    if np.any(lengths <= 0):
        raise HandbookError(f"link lengths must be positive, got {lengths.tolist()}")
    facets = int(n_poly)
    if facets != n_poly or facets < 3:
        raise HandbookError(f"n_poly must be an integer of at least 3, got {n_poly!r}")
    K = int(num_intermediate)
    if num_intermediate != K or K < 0:
        raise HandbookError(
            f"num_intermediate must be a nonnegative integer, got {num_intermediate!r}"
        )
    b = vec(base, "base")
    if b.size != 2:
        raise HandbookError(f"chains are planar: base must be [x, y], got {b.tolist()}")
    if s.workspace is not None and s.workspace[0].size == 2:
        lo, hi = s.workspace
    else:
        reach = float(lengths.sum())
        lo, hi = b - reach, b + reach
    name = s.fresh(kind)
    L = lengths.size
    m = s.model
    group = s.counts()
    with s.placed(PHASES["agent"], group, ROLES["chain"]):
        P, U, Z, Q = ik.chain_variables(m, name, L, facets, K, lo, hi)
    with s.placed(PHASES["agent"], group, ROLES["rotation"]):
        W = m.add_vars(f"{name}.W", (L, facets, 3), lb=0.0, ub=1.0)
    chain = ik.Chain(P, U, Z, None, Q, W, tuple(float(x) for x in lengths), K, facets)  # type: ignore[arg-type]
    pivots, rotations = s.var(P), s.var(U)
    collision = s.var(Q) if Q is not None else pivots
    var_dict = {
        "pivots": pivots,
        "rotations": rotations,
        "collision_points": collision,
        "sectors": s.var(Z),
    }
    data = {"chain": chain, "lower": lo, "upper": hi, "base": b, "group": group}
    agent = Agent(name, kind, var_dict, data)
    s.add_agent(agent, [blk for blk in (P, U, Z, Q, W) if blk is not None])
    return agent, pivots, rotations, collision, var_dict


@api
def initialize_kinematic_problem(
    link_lengths: Sequence[float], n_poly: int, num_intermediate: int, base: Any
) -> tuple[cp.Variable, cp.Variable, cp.Variable, dict[str, Any]]:
    """A planar chain: pivots (L+1, 2), link directions (L, 2) in a relaxation of SO(2) with
    `n_poly` facets, and `num_intermediate` collision points per link ((L K, 2)).

    Returns ``(pivots, rotations, collision_points, var_dict)``; ``var_dict["H"]`` (the region
    assignment of every sub-segment) appears once :func:`add_collision_free_constraints` ran.
    """
    _, P, U, Q, var_dict = _init_chain("arm", link_lengths, n_poly, num_intermediate, base)
    return P, U, Q, var_dict


@api
def initialize_grasp_problem(
    link_lengths: Sequence[float], n_poly: int, num_intermediate: int, base: Any
) -> tuple[cp.Variable, cp.Variable, cp.Variable, dict[str, Any]]:
    """The gripper's chain from `base` (as :func:`initialize_kinematic_problem`) and, on the
    object of :func:`build_grasp_object`, the selection of the contacts its tip holds
    (``var_dict["selection"]``, ``["radius"]``, ``["contacts"]``)."""
    s = current()
    agent, P, U, Q, var_dict = _init_chain("gripper", link_lengths, n_poly, num_intermediate, base)
    obj = next((o for o in reversed(s.objects) if o["kind"] == "grasp"), None)
    if obj is not None:
        cand = next((c for c in reversed(s.candidates) if c["shape"] is obj["shape"]), None)
        contacts = (
            cand["contacts"]
            if cand is not None
            else sample_boundary(obj["shape"], default_resolution(obj["shape"]))
        )
        hand = _add_selection(
            s, "grasp", contacts, obj["shape"], DEFAULT_GRASP_FINGERS, agent.data["group"]
        )
        hand.data["chain_agent"] = agent.name
        agent.data["hand"] = hand.name
        var_dict.update(
            selection=hand.var_dict["selection"],
            radius=hand.var_dict["radius"],
            contacts=hand.var_dict["contacts"],
        )
    return P, U, Q, var_dict


@api
def initialize_footstep_problem(
    num_regions: int, steps: int, step_length: float | None = None
) -> tuple[cp.Variable, cp.Variable, dict[str, Any]]:
    """Footstep contacts (steps, 2) (steps 0 and 1 are the starting left and right feet), their
    activity, region assignment (steps, regions), terminal indicator and terminal contact.

    `step_length` (the paper's ``step_dist``, default 1.5) sizes the reachable octagon.
    Returns ``(positions, region_assignments, var_dict)``.
    """
    s = current()
    N, R = int(steps), int(num_regions)
    if N < 2:
        raise HandbookError(f"a biped needs at least 2 steps (the starting feet), got {steps!r}")
    if R < 1:
        raise HandbookError(f"num_regions must be at least 1, got {num_regions!r}")
    lo, hi = _workspace(s, "initialize_footstep_problem")
    if lo.size != 2:
        raise HandbookError("footsteps are planar: the workspace must be 2D")
    name = s.fresh("biped")
    m = s.model
    a_lb = np.zeros(N)
    a_lb[:2] = 1.0
    P = m.add_vars(f"{name}.P", (N, 2), lb=lo, ub=hi, quantity=f"{name}.footsteps")
    act = m.add_vars(f"{name}.active", N, kind="binary", lb=a_lb, quantity=f"{name}.active")
    H = m.add_vars(f"{name}.H", (N, R), kind="binary", quantity=f"{name}.regions")
    term = m.add_vars(f"{name}.terminal", N, kind="binary", quantity=f"{name}.terminal")
    p_term = m.add_vars(f"{name}.goal", 2, lb=lo, ub=hi, quantity=f"{name}.goal")
    var_dict = {
        "positions": s.var(P),
        "H": s.var(H),
        "active": s.var(act),
        "terminal": s.var(term),
        "goal": s.var(p_term),
    }
    data = {
        "P": P,
        "active": act,
        "H": H,
        "terminal": term,
        "p_term": p_term,
        "lower": lo,
        "upper": hi,
        "step_length": float(step_length) if step_length else footstep.DEFAULT_STEP_LENGTH,
    }
    s.add_agent(Agent(name, "biped", var_dict, data), [P, act, H, term, p_term])
    return var_dict["positions"], var_dict["H"], var_dict


def _add_selection(
    s: Session,
    kind: str,
    contacts: Contacts,
    shape,
    count: int,
    group: tuple[int, int] | None = None,
) -> Agent:
    """A contact selection through the primitive; its rows wait for the API calls that own them.
    `group` places its blocks with a gripper's chain (default: a group of its own)."""
    name = s.fresh("fingers" if kind == "fingers" else "hand")
    nv, nc = len(s.model.var_blocks), len(s.model.constraint_blocks)
    group = (nv, nc) if group is None else group
    if count < 1 or count > len(contacts):
        raise HandbookError(
            f"cannot select {count} contacts out of {len(contacts)} candidates: give a finer "
            "delta to sample_finger_contact_candidates"
        )
    with s.placed(PHASES["agent"], group, ROLES["selection"]):
        sel = grasp.add_contact_selection(
            s.model, name, contacts, count, "fingers" if kind == "fingers" else "gripper"
        )
    rows = s.since(nc)
    position = [b.name for b in rows if b.name == f"{name}.position"]
    parked = {
        "add_end_effector_constraints": position,
        "add_contact_selection_constraints": [b.name for b in rows if b.name not in position],
    }
    radius = cp.Variable((), name=f"{name}.rho", bounds=[0.0, np.inf])
    var_dict = {
        "selection": s.var(sel.F),
        "chi": s.var(sel.chi),
        "contacts": s.var(sel.X),
        "radius": radius,
    }
    data = {
        "selection": sel,
        "shape": shape,
        "radius": radius,
        "rho": None,
        "tied": False,
        "group": group,
    }
    agent = Agent(name, "fingers", var_dict, data, parked)
    s.add_agent(agent, s.model.var_blocks[nv:])
    return agent


@api
def initialize_finger_selection_problem(
    n_fingers: int, num_points: int
) -> tuple[cp.Variable, cp.Variable, dict[str, Any]]:
    """Select `n_fingers` distinct contacts among the `num_points` candidates sampled last by
    :func:`sample_finger_contact_candidates`: the selection ``F`` (fingers, candidates), each
    finger on one candidate, and the robustness radius.

    Returns ``(selection, radius, var_dict)``.
    """
    s = current()
    n = int(num_points)
    cand = next((c for c in reversed(s.candidates) if len(c["contacts"]) == n), None)
    if cand is None:
        have = [len(c["contacts"]) for c in s.candidates]
        raise HandbookError(
            f"no {n} sampled contact candidates (sampled so far: {have or 'none'}): call "
            "sample_finger_contact_candidates first and pass len(sampled_points)"
        )
    agent = _add_selection(s, "fingers", cand["contacts"], cand["shape"], int(n_fingers))
    return agent.var_dict["selection"], agent.var_dict["radius"], agent.var_dict


def _polygon(vertices_list: Any) -> shapes.ConvexShape:
    if isinstance(vertices_list, shapes.ConvexShape):
        return vertices_list
    v = np.asarray(vertices_list, float)
    if v.ndim != 2 or v.shape[1] != 2:
        raise HandbookError(f"vertices_list must be a list of [x, y] vertices, got shape {v.shape}")
    why = shapes.polygon_problem(v)
    if why:
        raise HandbookError(f"the object is not a convex polygon: {why}")
    return shapes.polygon(v)


@api
def build_finger_select_object(vertices_list: Any) -> shapes.ConvexShape:
    """The object for finger selection: a convex polygon (half-spaces and vertices)."""
    shape = _polygon(vertices_list)
    current().objects.append({"shape": shape, "kind": "fingers"})
    return shape


@api
def build_grasp_object(vertices_list: Any) -> shapes.ConvexShape:
    """The object a gripper grasps: a convex polygon its links keep out of."""
    shape = _polygon(vertices_list)
    current().objects.append({"shape": shape, "kind": "grasp"})
    return shape


@api
def sample_finger_contact_candidates(
    obj: Any, delta: float, delta_n: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Candidate contacts on the object's boundary at most `delta` apart (corners excluded) and
    their outward unit normals; `delta_n` moves every point that far along its normal.

    Returns ``(sampled_points, sampled_normals)``, each (N, 2).
    """
    s = current()
    shape = _polygon(obj)
    if not any(o["shape"] is shape for o in s.objects):
        s.objects.append({"shape": shape, "kind": "fingers"})
    d = float(delta)
    if not d > 0:
        raise HandbookError(f"delta must be positive, got {delta!r}")
    contacts = sample_boundary(shape, d)
    pts = contacts.points + float(delta_n or 0.0) * contacts.normals
    s.candidates.append({"contacts": contacts, "shape": shape, "points": pts})
    return pts.copy(), contacts.normals.copy()


# -- constraints -------------------------------------------------------------------------------


@api
def add_segment_assignment_constraints(H: Any) -> list[cp.Constraint]:
    """Each row of `H` (one per segment) picks exactly one region."""
    s = current()
    n0 = len(s.model.constraint_blocks)
    for h in _as_list(H) or [H]:
        blk = _block(s, h, "H")
        if len(blk.shape) == 1:
            blk = dataclasses.replace(blk, shape=(1, blk.shape[0]))
        if len(blk.shape) != 2:
            raise HandbookError(f"H must be a (segments, regions) matrix, got shape {blk.shape}")
        owner = s.agent_of(h)
        add_assignment(s.model, _scope(s, f"{owner.name if owner else blk.name}.assign"), blk)
    return _emit(s, n0)


@api
def add_region_membership_constraints(
    C: Any, H: Any, iris_regions: Any, M: float | None = None, *, big_M: float | None = None
) -> list[cp.Constraint]:
    """Big-M region membership: every point of group j lies in the region row j of `H` picks.

    `C` is a trajectory's control points (each segment's four points), footstep positions
    (each active step in one region) or any (groups, ..., d) point variable with `H` of shape
    (groups, regions). `M` (or `big_M`) None gives every row its own tight M from the workspace.
    """
    s = current()
    M = big_M if M is None else M
    big_m = None if M is None else float(M)
    regions = as_regions(iris_regions)
    Cs, Hs = _as_list(C), _as_list(H)
    if Cs is not None or Hs is not None:
        if Cs is None or Hs is None or len(Cs) != len(Hs):
            raise HandbookError("C and H must be lists of the same length, or single variables")
        pairs = list(zip(Cs, Hs, strict=True))
    else:
        pairs = [(C, H)]
    if big_m is not None and s.workspace is not None and regions[0].dim == s.workspace[0].size:
        _warn_small_big_m(big_m, regions, *s.workspace)
    n0 = len(s.model.constraint_blocks)
    for c, h in pairs:
        Hblk = _block(s, h, "H")
        if len(Hblk.shape) == 1:
            Hblk = dataclasses.replace(Hblk, shape=(1, Hblk.shape[0]))
        _check_regions(Hblk, regions, "add_region_membership_constraints")
        if big_m is None:
            lo, hi = _workspace(s, "a membership with M=None (tight big-M)")
        else:
            lo, hi = s.workspace if s.workspace is not None else (None, None)
        agent = s.agent_of(c)
        if agent is not None and agent.kind == "uav" and s.block_of(c) is agent.data["traj"].C:
            pts = agent.data["traj"].C.index
            add_membership(
                s.model, _scope(s, f"{agent.name}.member"), pts, Hblk, regions, lo, hi, big_m
            )
            continue
        if agent is not None and agent.kind == "biped" and s.block_of(c) is agent.data["P"]:
            footstep.add_step_regions(
                s.model,
                _scope(s, agent.name),
                agent.data["P"],
                agent.data["active"],
                Hblk,
                regions,
                lo,
                hi,
                big_m,
            )
            continue
        with s.placed(PHASES["points"]):
            cols = s.columns(c)
            if cols is None:
                raise HandbookError("C must be a variable (or an index of one) holding points")
            dim = regions[0].dim
            if cols.size % (Hblk.shape[0] * dim):
                raise HandbookError(
                    f"C has {cols.size} entries: not {Hblk.shape[0]} groups of {dim}-D points"
                )
            pts = cols.reshape(Hblk.shape[0], -1, dim)
            add_membership(s.model, _scope(s, "points.member"), pts, Hblk, regions, lo, hi, big_m)
    return _emit(s, n0)


@api
def add_collision_free_constraints(
    points: Any,
    iris_regions: Any,
    safety: float = 0.0,
    big_M: float | None = None,
    projection_clearance: bool = False,
) -> list[cp.Constraint]:
    """Keep the robot's geometry in free space through region assignment.

    For a chain (its collision points or pivots): every sub-segment between consecutive
    collision points lies, both ends, in one region shrunk by `safety` (so the whole link is
    collision-free), and ``var_dict["H"]`` gets that assignment; `projection_clearance` also
    keeps the chain projected onto exact link lengths clear (:func:`m3pdsl.primitives.ik.add_chain`).
    For any other (k, d) point variable: each point in one region.
    """
    s = current()
    regions = as_regions(iris_regions)
    n0 = len(s.model.constraint_blocks)
    agent = s.agent_of(points, ("arm", "gripper"))
    if agent is not None:
        lo, hi = agent.data["lower"], agent.data["upper"]
        chain: ik.Chain = agent.data["chain"]
        L, K = chain.num_links, chain.samples
        base = _scope(s, f"{agent.name}.collision")
        group = agent.data["group"]
        with s.placed(PHASES["agent"], group, ROLES["regions"]):
            H = s.model.add_vars(
                f"{base}.H", (L * (K + 1), len(regions)), kind="binary", quantity=f"{base}.regions"
            )
        s.claim(agent, H)
        chain = dataclasses.replace(chain, H=H)
        agent.data["chain"] = chain
        with s.placed(PHASES["agent"], group, ROLES["chain"]):
            ik.add_assignment(s.model, f"{base}.assign", H)
            margin = np.full(L * (K + 1) + 1, float(safety))
            if projection_clearance:
                margin += ik.length_error_bound(chain.facets) * ik.arc_lengths(chain.links, K)
            ik.add_subsegment_membership(
                s.model, f"{base}.member", chain, regions, lo, hi, margin, big_M
            )
        agent.var_dict["H"] = s.var(H)
        return _emit(s, n0)
    with s.placed(PHASES["points"]):
        cols = s.columns(points)
        if cols is None:
            raise HandbookError("points must be a variable (or an index of one) holding points")
        dim = regions[0].dim
        if cols.size % dim:
            raise HandbookError(f"points has {cols.size} entries: not {dim}-D points")
        pts = cols.reshape(-1, 1, dim)
        lo, hi = _workspace(s, "add_collision_free_constraints on free points")
        base = _scope(s, "points.collision")
        H = s.model.add_vars(f"{base}.H", (pts.shape[0], len(regions)), kind="binary")
        add_assignment(s.model, f"{base}.assign", H)
        add_membership(s.model, f"{base}.member", pts, H, regions, lo, hi, big_M)
    return _emit(s, n0)


def _active_styles(styles: Any) -> list[SpatialStyle]:
    if styles is None:
        return []
    if isinstance(styles, SpatialStyle):
        styles = [styles]
    values = list(styles.values()) if isinstance(styles, Mapping) else list(styles)
    out = [v for v in values if isinstance(v, SpatialStyle)]
    rest = [v for v in values if not isinstance(v, SpatialStyle)]
    for v in rest:
        if isinstance(v, str | type(None)) and (v is None or v.strip().lower() in ("", "none")):
            continue
        raise HandbookError(
            f"style {v!r} has no side boxes: pass the styles that augment_iris_regions returns"
        )
    for st in out:
        if not st.augmented:
            raise HandbookError(
                f"style {st!r} has no side boxes yet: call augment_iris_regions first"
            )
    return out


@api
def add_spatial_relation_constraints(H: Any, styles: Any) -> list[cp.Constraint]:
    """The spatial instructions: a UAV passes each styled obstacle on its side (through the side
    box, from one end box to the other) or circles it; an arm has a point of its chain in the
    strip beyond that side of the obstacle (inside the workspace)."""
    s = current()
    active = _active_styles(styles)
    n0 = len(s.model.constraint_blocks)
    with s.placed(PHASES["styles"]):
        _spatial_relations(s, H, active)
    return _emit(s, n0)


def _spatial_relations(s: Session, H: Any, active: list[SpatialStyle]) -> None:
    for h in _as_list(H) or [H]:
        if not active:
            break
        agent = _agent(
            s,
            h,
            ("uav", "arm", "gripper"),
            "H",
            "add_spatial_relation_constraints",
        )
        if agent.kind == "uav":
            traj: uav.Trajectory = agent.data["traj"]
            R = traj.H.shape[1]
        else:
            chain: ik.Chain = agent.data["chain"]
            if chain.H is None or s.block_of(h) is not chain.H:
                raise HandbookError(
                    "add_spatial_relation_constraints: for an arm pass var_dict['H'] (made by "
                    "add_collision_free_constraints)"
                )
            R = chain.H.shape[1]
        for st in active:
            if st.num_regions != R:
                raise HandbookError(
                    f"style {st!r} refers to {st.num_regions} regions but H has {R} columns"
                )
            name = _scope(s, f"{agent.name}.style.{st.obstacle}")
            if agent.kind == "uav":
                if st.relation == "pass" and st.main is None:
                    raise HandbookError(st.refused or f"style {st!r} has no side boxes")
                _uav_style(s, agent, traj, name, st)
            elif st.relation == "pass":
                if st.strip is None:
                    raise HandbookError(f"style {st!r}: an arm passes sides in a 2D workspace")
                if np.any(st.strip[0] > st.strip[1]):
                    raise HandbookError(
                        f"no part of the workspace lies {st.side} of `{st.obstacle}` for the "
                        f"arm `{agent.name}` to pass it"
                    )
                lo, hi = _workspace(s, "add_spatial_relation_constraints")
                ik.add_chain_side(s.model, name, chain, *st.strip, lo, hi)
            else:
                raise HandbookError(f"an arm cannot circle {st.obstacle!r}: only side styles")


def _uav_style(s: Session, agent: Agent, traj: uav.Trajectory, name: str, st: SpatialStyle) -> None:
    """One style of a UAV, as the compiler's lowering writes it: one set of crossing columns
    per ray and per circled obstacle (kept with the agent, whichever styles and calls use it),
    a 2D pass counted on its ray, a 3D pass through its side box, a circle by its quarter
    turns."""
    counted: dict[tuple, VarBlock] = agent.data.setdefault("crossings", {})
    if st.relation == "circle":
        key = ("circle", st.obstacle, np.asarray(st.quadrant).tobytes())
        if key not in counted:
            counted[key] = uav.add_circle_crossings(
                s.model, _scope(s, f"{agent.name}.circle.{st.obstacle}"), traj, st.quadrant
            )
        uav.add_circle(
            s.model,
            name,
            traj,
            st.quadrant,
            st.times,
            st.direction,
            crossings=counted[key],
        )
    elif st.ray is not None and st.sides is not None:
        below, above = st.sides
        key = ("ray", st.obstacle, st.side, below.tobytes(), above.tobytes())
        if key not in counted:
            lo, hi = _workspace(s, "add_spatial_relation_constraints")
            span = float(np.max(hi - lo))
            counted[key] = uav.add_ray_crossings(
                s.model,
                _scope(s, f"{agent.name}.ray.{st.obstacle}.{st.side}"),
                traj,
                below,
                above,
                st.ray.across,
                RAY_MARGIN * span,
                span,
            )
        uav.add_ray_pass(s.model, name, counted[key], st.times)
    else:
        uav.add_pass(s.model, name, traj, st.main, st.ends, st.times)


@api
def add_trajectory_continuity_constraints(C: Any) -> list[cp.Constraint]:
    """C0, C1 and C2 continuity where consecutive Bezier segments join."""
    s = current()
    n0 = len(s.model.constraint_blocks)
    for c in _as_list(C) or [C]:
        agent = _agent(s, c, ("uav",), "C", "add_trajectory_continuity_constraints")
        traj: uav.Trajectory = agent.data["traj"]
        if traj.segments > 1:
            uav.add_continuity(s.model, _scope(s, agent.name), traj.C)
    return _emit(s, n0)


def _footsteps(agent: Agent, e_lat: np.ndarray) -> footstep.Footsteps:
    d = agent.data
    step = d["step_length"]
    return footstep.Footsteps(
        d["P"],
        d["active"],
        d["H"],
        d["terminal"],
        d["p_term"],
        step,
        footstep.unit_lateral(e_lat),
        footstep.default_min_separation(step),
        footstep.default_stance_width(step),
        d["lower"],
        d["upper"],
    )


def _feet_lateral(agent: Agent) -> np.ndarray | None:
    left, right = agent.data.get("left"), agent.data.get("right")
    if left is None or right is None or np.linalg.norm(left - right) < 1e-9:
        return None
    return (left - right) / np.linalg.norm(left - right)


def _activity(s: Session, agent: Agent) -> None:
    if agent.data.get("activity"):
        return
    e = agent.data.get("e_lat")
    fs = _footsteps(agent, e if e is not None else np.array([-1.0, 0.0]))
    footstep.add_activity(s.model, _scope(s, f"{agent.name}.activity"), fs)
    agent.data["activity"] = True


def _biped_endpoints(s: Session, agent: Agent, start: Any, goal: Any) -> list[cp.Constraint]:
    d = agent.data
    out: list[cp.Constraint] = []
    if start is not None:
        if isinstance(start, Mapping):
            feet = [start.get("left"), start.get("right")]
        elif _is_expr(start):
            if start.size != 4:
                raise HandbookError("a biped's start is [left_foot, right_foot]")
            feet = [start[0], start[1]] if start.ndim == 2 else [start[0:2], start[2:4]]
        else:
            feet = list(start)
            if len(feet) != 2 or not all(_is_expr(f) or np.size(f) == 2 for f in feet):
                raise HandbookError(
                    f"a biped's start is [left_foot, right_foot] (two [x, y] points), got {start!r}"
                )
        for k, (label, foot) in enumerate(zip(("left", "right"), feet, strict=True)):
            out += _equate(s, f"{agent.name}.{label}", d["P"].index[k], foot, f"{label} foot")
            if foot is not None and not _is_expr(foot):
                d[label] = vec(foot, f"{label} foot")
        e = _feet_lateral(agent)
        used = d.get("e_lat")
        if e is not None and used is not None and float(np.dot(e, used)) < 1 - 1e-9:
            raise HandbookError(
                f"the starting feet give the lateral direction {np.round(e, 6).tolist()} but the "
                f"reachability rows were built for {np.round(used, 6).tolist()}: call "
                "add_trajectory_endpoint_constraints before add_reachability_constraints, or "
                "pass e_lat= to add_reachability_constraints"
            )
    if goal is not None:
        out += _equate(s, f"{agent.name}.goal", d["p_term"].index, goal, "goal")
        if not _is_expr(_value(goal)):
            d["goal"] = vec(goal, "goal")
    _activity(s, agent)
    return out


@api
def add_trajectory_endpoint_constraints(C: Any, start: Any, goal: Any) -> list[cp.Constraint]:
    """Anchor the start and the goal: a trajectory's first and last control point, a biped's
    starting feet (``start = [left, right]``) and terminal step, a chain's base and tip.

    A point is a list of numbers or an expression: a ``cp.Variable`` of the program's own (a
    meeting point) makes the endpoint equal to it. None leaves that end free. For a list of
    trajectories, `start` and `goal` hold one entry per trajectory.
    """
    s = current()
    n0 = len(s.model.constraint_blocks)
    out: list[cp.Constraint] = []
    Cs = _as_list(C)
    if Cs is not None:
        starts = [None] * len(Cs) if start is None else list(start)
        goals = [None] * len(Cs) if goal is None else list(goal)
        if len(starts) != len(Cs) or len(goals) != len(Cs):
            raise HandbookError(
                f"for {len(Cs)} trajectories give one start and one goal each (lists of {len(Cs)})"
            )
        items = list(zip(Cs, starts, goals, strict=True))
    else:
        items = [(C, start, goal)]
    for c, st, gl in items:
        agent = _agent(
            s,
            c,
            ("uav", "biped", "arm", "gripper"),
            "C",
            "add_trajectory_endpoint_constraints",
        )
        if agent.kind == "uav":
            traj: uav.Trajectory = agent.data["traj"]
            out += _equate(s, f"{agent.name}.start", traj.start, st, "start")
            out += _equate(s, f"{agent.name}.goal", traj.goal, gl, "goal")
        elif agent.kind == "biped":
            out += _biped_endpoints(s, agent, st, gl)
        else:
            chain: ik.Chain = agent.data["chain"]
            out += _equate(s, f"{agent.name}.base", chain.base, st, "start")
            out += _equate(s, f"{agent.name}.target", chain.tip, gl, "goal")
            _tip_tied(s, agent, gl)
    return _emit(s, n0) + out


@api
def add_reachability_constraints(
    positions: Any, step_length: float | None = None, e_lat: Any = None
) -> list[cp.Constraint]:
    """Each footstep lands in the reachable octagon around its nominal placement from the
    previous one, on its own side (left/right alternate); inactive steps stay put.

    The walking frame's lateral direction is the starting feet's (right to left) when
    :func:`add_trajectory_endpoint_constraints` gave them already, else `e_lat`, else -x.
    """
    s = current()
    agent = _agent(s, positions, ("biped",), "positions", "add_reachability_constraints")
    d = agent.data
    if step_length is not None:
        d["step_length"] = float(step_length)
    if e_lat is not None:
        e = footstep.unit_lateral(e_lat)
    else:
        e = _feet_lateral(agent)
        if e is None:
            e = d.get("e_lat") if d.get("e_lat") is not None else np.array([-1.0, 0.0])
    d["e_lat"] = e
    n0 = len(s.model.constraint_blocks)
    fs = _footsteps(agent, e)
    A_r, b_r = footstep.reach_polytope(fs.step_length, fs.e_lat)
    footstep.add_transitions(s.model, _scope(s, f"{agent.name}.steps"), fs, A_r, b_r)
    _activity(s, agent)
    return _emit(s, n0)


@api
def add_kinematic_constraints(
    pivots: Any, rotations: Any, link_lengths: Sequence[float]
) -> list[cp.Constraint]:
    """Forward kinematics ``p_i = p_{i-1} + l_i u_i``, each link direction ``u_i`` in one sector
    of the SO(2) relaxation, and the collision points interpolated along the links."""
    s = current()
    agent = _agent(s, pivots, ("arm", "gripper"), "pivots", "add_kinematic_constraints")
    chain: ik.Chain = agent.data["chain"]
    if rotations is not None and s.agent_of(rotations) is not agent:
        raise HandbookError("add_kinematic_constraints: rotations belong to another chain")
    lengths = vec(link_lengths, "link_lengths")
    if lengths.size != chain.num_links or not np.allclose(lengths, chain.links):
        raise HandbookError(
            f"link_lengths {lengths.tolist()} differ from the chain's {list(chain.links)}"
        )
    n0 = len(s.model.constraint_blocks)
    name = _scope(s, f"{agent.name}.kinematics")
    with s.placed(PHASES["agent"], agent.data["group"], ROLES["chain"]):
        ik.add_forward_kinematics(s.model, name, chain.P, chain.U, lengths)
        ik.add_sector_choice(s.model, name, chain.Z)
        ik.add_rotation_hull(
            s.model, name, chain.U, chain.Z, chain.W, ik.sector_triangles(chain.facets)
        )
        if chain.Q is not None:
            ik.add_interpolation(s.model, name, chain.P, chain.Q)
    return _emit(s, n0)


@api
def add_base_target_constraints(
    base_pivot: Any, end_pivot: Any, start: Any, goal: Any
) -> list[cp.Constraint]:
    """Fix a chain's base pivot at `start` and its end pivot at `goal` (either may be None, or
    a variable to meet)."""
    s = current()
    n0 = len(s.model.constraint_blocks)
    out: list[cp.Constraint] = []
    agent = s.agent_of(base_pivot, ("arm", "gripper")) or s.agent_of(end_pivot, ("arm", "gripper"))
    bcols, ecols = s.columns(base_pivot), s.columns(end_pivot)
    numeric = not _is_expr(_value(start)) and not _is_expr(_value(goal))
    if agent is not None and numeric:
        chain: ik.Chain = agent.data["chain"]
        is_base = bcols is not None and np.array_equal(bcols.reshape(-1), chain.base)
        is_tip = ecols is not None and np.array_equal(ecols.reshape(-1), chain.tip)
        if is_base and is_tip:
            with s.placed(PHASES["couplings"]):
                ik.add_base_target(
                    s.model,
                    _scope(s, agent.name),
                    chain,
                    None if start is None else vec(start, "start"),
                    None if goal is None else vec(goal, "goal"),
                )
            return _emit(s, n0)
    for pivot, cols, value, what in (
        (base_pivot, bcols, start, "start"),
        (end_pivot, ecols, goal, "goal"),
    ):
        if value is None:
            continue
        if cols is None:
            if not _is_expr(pivot):
                raise HandbookError(f"add_base_target_constraints: the {what} pivot is no variable")
            v = _value(value)
            flat = cp.reshape(pivot, (pivot.size,), order="C")
            out.append(
                flat == (cp.reshape(v, (v.size,), order="C") if _is_expr(v) else vec(v, what))
            )
            continue
        prefix = agent.name if agent is not None else "pivot"
        out += _equate(s, f"{prefix}.{'base' if what == 'start' else 'target'}", cols, value, what)
    if agent is not None and ecols is not None:
        chain = agent.data["chain"]
        if np.array_equal(ecols.reshape(-1), chain.tip):
            _tip_tied(s, agent, goal)
    return _emit(s, n0) + out


def _cols_of(s: Session, value: Any) -> np.ndarray | None:
    """The model columns a point expression shows (flat), or None."""
    v = _value(value)
    if not _is_expr(v):
        return None
    cols = s.columns(v, adopt=False)
    return None if cols is None else np.asarray(cols, np.int64).reshape(-1)


def _tip_tied(s: Session, chain_agent: Agent, goal: Any) -> None:
    """Note the variable a chain's tip was made equal to; a contact held there already (given
    as `end_effector` before the chain's tip was tied) keeps the chain off its object."""
    cols = _cols_of(s, goal)
    if cols is None:
        return
    chain_agent.data["tip_tied"] = cols
    for hand in list(s.agents.values()):
        held = hand.data.get("end_effector") if hand.kind == "fingers" else None
        if held is not None and np.array_equal(held, cols):
            _keep_off_object(s, chain_agent, hand)


def _chain_holding(s: Session, cols: np.ndarray) -> Agent | None:
    """The chain whose tip `cols` are, or whose tip was made equal to the variable `cols` show."""
    for a in s.agents.values():
        if a.kind not in ("arm", "gripper"):
            continue
        tied = a.data.get("tip_tied")
        if np.array_equal(a.data["chain"].tip, cols) or (
            tied is not None and np.array_equal(tied, cols)
        ):
            return a
    return None


def _keep_off_object(s: Session, chain_agent: Agent, hand: Agent) -> None:
    """The rows of a chain whose tip holds the hand's contact, as the compiler's lowering writes
    them (:func:`m3pdsl.primitives.grasp.add_object_avoidance` and
    :func:`~m3pdsl.primitives.grasp.add_tip_on_held_face`): every sub-segment but the last
    keeps out of the object, and the last one reaches the held contact from outside its face."""
    if hand.data.get("held_by") is not None:
        return
    held: grasp.HeldContact = hand.data["held"]
    hand.data["held_by"] = chain_agent.name
    lo, hi = chain_agent.data["lower"], chain_agent.data["upper"]
    segs = chain_agent.data["chain"].subsegments()
    shape = hand.data["shape"]
    with s.placed(PHASES["holding"]):
        Z = grasp.add_object_avoidance(
            s.model, _scope(s, f"{chain_agent.name}.avoid"), segs[:-1], shape, lo, hi
        )
        grasp.add_tip_on_held_face(
            s.model,
            _scope(s, f"{chain_agent.name}.approach"),
            hand.data["selection"],
            held,
            segs[-1][0],
            shape,
            lo,
            hi,
        )
    s.claim(chain_agent, Z)


def _hand(s: Session, selection: Any, fn: str) -> Agent:
    return _agent(s, selection, ("fingers",), "selection", fn)


@api
def add_contact_selection_constraints(selection: Any) -> list[cp.Constraint]:
    """Each finger on exactly one candidate, no candidate taken twice (the fingers ordered, so
    a grasp has one assignment), the selected count fixed, contacts counted per face."""
    s = current()
    agent = _hand(s, selection, "add_contact_selection_constraints")
    names = agent.parked["add_contact_selection_constraints"]
    return s.constraints(s.model.constraint_block(n) for n in names)


@api
def add_end_effector_constraints(
    selection: Any, points: Any, end_effector: Any = None
) -> list[cp.Constraint]:
    """Contact positions ``X_j = sum_i F_ji c_i`` of the selected candidates `points`, and
    (where the workspace is known) the held contact, one of the selected contacts. For a
    gripper (or with `end_effector` given: ``pivots[-1]``, or a point a chain's tip was made
    equal to) the chain's tip holds it, approaching it from outside its face, with its links
    kept off the object; another `end_effector` (a point, a variable) is made equal to it."""
    s = current()
    agent = _hand(s, selection, "add_end_effector_constraints")
    sel: grasp.ContactSelection = agent.data["selection"]
    if points is not None and len(np.asarray(points, float).reshape(-1, 2)) != len(sel.candidates):
        raise HandbookError(
            f"points has {len(np.asarray(points).reshape(-1, 2))} candidates, the selection "
            f"{len(sel.candidates)}"
        )
    n0 = len(s.model.constraint_blocks)
    out = s.constraints(
        s.model.constraint_block(n) for n in agent.parked["add_end_effector_constraints"]
    )
    chain_agent = s.agents.get(agent.data.get("chain_agent", ""))
    # the held contact (the mission's `hand.contact`: one of the selected contacts, which a
    # chain's tip may hold) is made wherever the workspace bounds it, as the compiler does
    known = chain_agent is not None or end_effector is not None or s.workspace is not None
    if known and not agent.data["tied"]:
        lo, hi = (
            (chain_agent.data["lower"], chain_agent.data["upper"])
            if chain_agent is not None
            else _workspace(s, "add_end_effector_constraints")
        )
        group = agent.data["group"]
        with s.placed(PHASES["agent"], group, ROLES["held"]):
            held = grasp.add_held_contact(s.model, _scope(s, f"{agent.name}.held"), sel, lo, hi)
        s.claim(agent, held.Y)
        s.claim(agent, held.h)
        agent.data["tied"] = True
        agent.data["held"] = held
        if isinstance(end_effector, cp.Constant):
            end_effector = end_effector.value  # a fixed contact: rows fixing it, as for numbers
        if chain_agent is None and end_effector is None:
            pass  # no chain holds it (yet): the contact is free among the selected ones
        elif chain_agent is not None and end_effector is None:
            chain: ik.Chain = chain_agent.data["chain"]
            with s.placed(PHASES["agent"], group, ROLES["tip"]):
                add_equal(s.model, _scope(s, f"{chain_agent.name}.tip"), chain.tip, held.Y.index)
            _keep_off_object(s, chain_agent, agent)
        elif not _is_expr(_value(end_effector)):
            out += _equate(s, f"{agent.name}.end_effector", held.Y.index, end_effector, "contact")
        else:
            with s.placed(PHASES["couplings"]):
                cols = s.columns(end_effector)
            if cols is not None:
                flat = np.asarray(cols, np.int64).reshape(-1)
                agent.data["end_effector"] = flat
                # a chain's tip (pivots[-1], or the variable its tip was made equal to) holds
                # the contact: it keeps off the object as a gripper's does
                holder = _chain_holding(s, flat)
                tip = holder is not None and np.array_equal(holder.data["chain"].tip, flat)
                where = (PHASES["agent"], group, ROLES["tip"]) if tip else (PHASES["couplings"],)
                with s.placed(*where):
                    add_equal(s.model, _scope(s, f"{agent.name}.end_effector"), cols, held.Y.index)
                if holder is not None:
                    _keep_off_object(s, holder, agent)
            else:
                e = end_effector
                out.append(cp.reshape(e, (e.size,), order="C") == s.var(held.Y))
    return out + _emit(s, n0)


@api
def add_wrench_constraints(
    points: Any, normals: Any, friction_coef: float, directions: Any = None
) -> list[cp.Constraint]:
    """Force closure of the selected contacts (polyhedral friction cones, wrench balance along
    14 test directions) with robustness ``radius`` at least a small positive margin.

    The rows are for the contact selection over these `points` (the latest one without wrench
    rows yet, as the paper's signature names no selection); `normals` are the outward normals.
    """
    s = current()
    pts = np.asarray(points, float).reshape(-1, 2)
    nrm = np.asarray(normals, float).reshape(-1, 2)
    if pts.shape != nrm.shape:
        raise HandbookError(f"{len(pts)} points but {len(nrm)} normals")
    hands = [a for a in reversed(list(s.agents.values())) if a.kind == "fingers"]
    agent = next(
        (
            a
            for a in hands
            if len(a.data["selection"].candidates) == len(pts) and a.data["rho"] is None
        ),
        None,
    ) or next((a for a in hands if len(a.data["selection"].candidates) == len(pts)), None)
    if agent is None:
        raise HandbookError(
            f"no contact selection over {len(pts)} candidates: call "
            "initialize_finger_selection_problem(n_fingers, len(sampled_points)) first"
        )
    sel: grasp.ContactSelection = agent.data["selection"]
    mu = float(friction_coef)
    if not mu >= 0:
        raise HandbookError(f"friction_coef must be nonnegative, got {friction_coef!r}")
    n = np.linalg.norm(nrm, axis=1, keepdims=True)
    if np.any(n < 1e-12):
        raise HandbookError("a contact normal is zero")
    if np.array_equal(pts, sel.candidates.points) and np.array_equal(nrm, sel.candidates.normals):
        contacts = sel.candidates  # the sampled candidates, unchanged (as the lowering has them)
    else:
        contacts = Contacts(pts, nrm / n, sel.candidates.faces)
    n0 = len(s.model.constraint_blocks)
    name = _scope(s, f"{agent.name}.wrench")
    with s.placed(PHASES["agent"], agent.data["group"], ROLES["wrench"]):
        rho = grasp.add_wrench(
            s.model,
            name,
            dataclasses.replace(sel, candidates=contacts),
            agent.data["shape"],
            mu,
            directions,
        )
        s.model.add_constraint(s.row_name(f"{name}.closure"), [(rho, 1.0)], ">=", MIN_ROBUSTNESS)
    s.claim(agent, rho)
    if agent.data["rho"] is None:
        s.bind(rho, agent.data["radius"])
    else:
        s.var(rho)
    agent.data["rho"] = rho
    for blk in s.model.var_blocks:
        if blk.name.startswith(name + "."):
            s.claim(agent, blk)
    return _emit(s, n0)


# -- objective -------------------------------------------------------------------------------


def _smoothness(s: Session, a: Agent, name: str, w: float) -> None:
    uav.add_smoothness(s.model, name, a.data["traj"], w, "l2")


def _length(s: Session, a: Agent, name: str, w: float) -> None:
    uav.add_length(s.model, name, a.data["traj"], w, "l2")


def _fs(a: Agent) -> footstep.Footsteps:
    e = a.data.get("e_lat")
    return _footsteps(a, e if e is not None else np.array([-1.0, 0.0]))


def _step_count(s: Session, a: Agent, name: str, w: float) -> None:
    footstep.add_step_count(s.model, name, _fs(a), w)


def _step_length(s: Session, a: Agent, name: str, w: float) -> None:
    footstep.add_step_length(s.model, name, _fs(a), w)


def _goal_error(s: Session, a: Agent, name: str, w: float) -> None:
    goal = a.data.get("goal")
    if goal is None:
        raise HandbookError("goal_error needs the biped's goal: give it to the endpoint call")
    footstep.add_goal_error(s.model, name, _fs(a), goal, w)


def _lane(s: Session, a: Agent, name: str, w: float) -> None:
    left, right = a.data.get("left"), a.data.get("right")
    if left is None or right is None:
        raise HandbookError("lane_deviation needs the starting feet: give them first")
    fs = _fs(a)
    forward = np.array([fs.e_lat[1], -fs.e_lat[0]])
    footstep.add_lane_deviation(s.model, name, fs, 0.5 * (left + right), forward, w)


def _robustness(s: Session, a: Agent, name: str, w: float) -> None:
    if a.data["rho"] is None:
        raise HandbookError("grasp robustness needs add_wrench_constraints first")
    grasp.add_robustness(s.model, name, a.data["rho"], -w)


def _posture(s: Session, a: Agent, name: str, w: float) -> None:
    ik.add_chain_posture(s.model, name, a.data["chain"], w)


_TERMS: dict[str, tuple[tuple[str, ...], Any]] = {
    "trajectory_smoothness": (("uav",), _smoothness),
    "trajectory_length": (("uav",), _length),
    "step_count": (("biped",), _step_count),
    "step_length": (("biped",), _step_length),
    "goal_error": (("biped",), _goal_error),
    "lane_deviation": (("biped",), _lane),
    "grasp_robustness": (("fingers",), _robustness),
    "joint_displacement": (("arm", "gripper"), _posture),
}
_ALIASES = {
    "smoothness": "trajectory_smoothness",
    "jerk": "trajectory_smoothness",
    "min_jerk": "trajectory_smoothness",
    "minimum_jerk": "trajectory_smoothness",
    "trajectory_jerk": "trajectory_smoothness",
    "length": "trajectory_length",
    "path_length": "trajectory_length",
    "num_steps": "step_count",
    "footstep_count": "step_count",
    "steps": "step_count",
    "robustness": "grasp_robustness",
    "grasp_quality": "grasp_robustness",
    "maximize_robustness": "grasp_robustness",
    "posture": "joint_displacement",
}
_FEASIBILITY = {"feasibility", "feasible", "none", "zero", ""}


def _terms(objective_terms: Any) -> list[tuple[str, float]]:
    if objective_terms is None:
        return []
    if isinstance(objective_terms, str):
        items: list[Any] = [objective_terms]
    elif isinstance(objective_terms, Mapping):
        items = list(objective_terms.items())
    else:
        items = list(objective_terms)
    out = []
    for it in items:
        name, w = (it, 1.0) if isinstance(it, str) else (it[0], float(it[1]))
        key = str(name).strip().lower().replace(" ", "_").replace("-", "_")
        key = _ALIASES.get(key, key)
        if key in _FEASIBILITY:
            continue
        if key not in _TERMS:
            known = sorted([*_TERMS, *_ALIASES, "feasibility"])
            close = difflib.get_close_matches(key, known, n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise HandbookError(
                f"unknown objective term {name!r}{hint} (known: {', '.join(sorted([*_TERMS, 'feasibility']))})"
            )
        out.append((key, w))
    return out


@api
def add_objective(objective_terms: Any) -> cp.Minimize:
    """The objective: a list of term names (or ``{name: weight}``) applied to the robots set up
    since the last solve. ``"trajectory_smoothness"`` is the paper's integrated squared jerk,
    ``"feasibility"`` no objective; also ``"trajectory_length"``, ``"step_count"``,
    ``"step_length"``, ``"goal_error"``, ``"lane_deviation"``, ``"grasp_robustness"``
    (maximized), ``"joint_displacement"``.

    Returns a ``cp.Minimize``; :func:`solve_problem` keeps only the terms of robots whose
    variables its constraints use, and adds the rows of the terms' auxiliary variables.
    """
    s = current()
    with s.placed(PHASES["objective"]):
        return _add_objective(s, objective_terms)


def _add_objective(s: Session, objective_terms: Any) -> cp.Minimize:
    names = s.open_agents or list(s.agents)
    terms: list[tuple[str, Any, Any, list[cp.Constraint]]] = []
    term_names: list[list[str]] = []
    for key, w in _terms(objective_terms):
        kinds, build = _TERMS[key]
        agents = [s.agents[n] for n in names if s.agents[n].kind in kinds]
        if key == "grasp_robustness":
            agents = [a for a in agents if a.data.get("rho") is not None] or agents
        if not agents:
            raise HandbookError(
                f"objective term {key!r} applies to {' or '.join(kinds)} variables, and the "
                "program has set up none since its last solve"
            )
        for a in agents:
            nt, nc = len(s.model.objective_terms), len(s.model.constraint_blocks)
            build(s, a, _scope(s, f"objective.{a.name}.{key}"), w)
            expr, l1 = s.objective_expression(s.model.objective_terms[nt:])
            terms.append((a.name, expr, l1, _emit(s, nc)))
            term_names.append([t.name for t in s.model.objective_terms[nt:]])
    total = sum((t[1] for t in terms), start=cp.Constant(0.0))
    objective = cp.Minimize(total)
    s.objectives[id(objective)] = ObjectiveSpec(objective, terms, term_names)
    return objective

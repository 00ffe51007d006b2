"""Biped footstep planning on flat ground (Deits and Tedrake 2014; the paper's footstep MIP).

Step `i` has a planar contact `p_i`, an activity bit `a_i` and a region assignment `H[i]` with
`sum_r H[i, r] = a_i`: active steps lie in one convex safe region, inactive ones are free of the
regions. Steps 0 and 1 are the starting left and right feet (always active); sides alternate by
index (even: left, `sigma = +1`; odd: right, `sigma = -1`). Activity is monotone and the terminal
indicator marks the last active step, whose position `p_term` is what a goal or a coupling names.

Inactive steps are pinned to the step before them. That makes every inactive step equal the
terminal one (so `p_term = p_{N-1}`, added as a valid tightening), and it gives the smallest
valid big-M of each relaxed row: an inactive transition has `p_{i+1} - p_i = 0`, so the
reachability rows need no relaxation at all and the lateral rows need only `M = min_separation`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from m3pdsl.geometry.regions import Region
from m3pdsl.model import FlatModel, VarBlock
from m3pdsl.primitives.common import add_membership, add_triplets

DEFAULT_STEP_LENGTH = 1.5
"""The paper's footstep example (`step_dist = 1.5`)."""
STANCE_RATIO = 1.0 / 3.0
"""Nominal stance width over step length: 0.5 for the paper's 1.5, the example's starting feet
0.5 apart (a person's stance is about a third of a stride too)."""
SEPARATION_RATIO = 0.1
"""Minimum lateral separation over step length: keeps the feet from crossing or touching, well
below the nominal stance so the nominal step stays feasible."""
REACH_FACETS = 8
"""Facets of the reachable polygon: an octagon inscribed in the disc of radius `step_length`,
so no step reaches farther than `step_length` from its nominal placement (at most 8% short of it
along a facet's normal)."""


def side_signs(steps: int) -> np.ndarray:
    """`sigma_i`: +1 for a left step (even index), -1 for a right step (odd index)."""
    return np.where(np.arange(steps) % 2 == 0, 1.0, -1.0)


def unit_lateral(e_lat) -> np.ndarray:
    """The lateral direction as a unit 2-vector (right foot towards left foot)."""
    e = np.asarray(e_lat, float).reshape(-1)
    n = float(np.linalg.norm(e))
    if e.shape != (2,) or not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"e_lat must be a nonzero 2-vector, got {e_lat!r}")
    return e / n


def reach_polytope(step_length: float, e_lat) -> tuple[np.ndarray, np.ndarray]:
    """`{q : A q <= b}`: where the next foot may land relative to its nominal placement.

    A regular octagon inscribed in the disc of radius `step_length`, with one facet facing the
    walking direction (perpendicular to `e_lat`). Rows of `A` are unit normals.
    """
    e = unit_lateral(e_lat)
    base = np.arctan2(e[1], e[0])
    ang = base + np.arange(REACH_FACETS) * (2 * np.pi / REACH_FACETS)
    A = np.column_stack([np.cos(ang), np.sin(ang)])
    b = np.full(REACH_FACETS, float(step_length) * np.cos(np.pi / REACH_FACETS))
    return A, b


def nominal_offsets(steps: int, stance_width: float, e_lat) -> np.ndarray:
    """`Delta_nom` of each transition `i -> i+1` (rows 0..steps-2): `sigma_{i+1} w e_lat`."""
    return side_signs(steps)[1:, None] * float(stance_width) * unit_lateral(e_lat)[None, :]


def default_min_separation(step_length: float) -> float:
    return SEPARATION_RATIO * float(step_length)


def default_stance_width(step_length: float) -> float:
    return STANCE_RATIO * float(step_length)


@dataclass(frozen=True)
class Footsteps:
    """Handles of one biped's variables and the parameters its rows were built with.

    `P` (N, 2) contacts, `active` (N) binary, `H` (N, R) region assignment, `terminal` (N) binary
    (1 on the last active step), `p_term` (2) the terminal contact.
    """

    P: VarBlock
    active: VarBlock
    H: VarBlock
    terminal: VarBlock
    p_term: VarBlock
    step_length: float
    e_lat: np.ndarray
    min_separation: float
    stance_width: float
    lower: np.ndarray
    upper: np.ndarray

    @property
    def steps(self) -> int:
        return self.P.shape[0]

    @property
    def goal(self) -> np.ndarray:
        """Columns of `p_term`: the point a goal fixes or a coupling ties."""
        return self.p_term.index

    @property
    def left(self) -> np.ndarray:
        """Columns of `p_0`, the starting left foot."""
        return self.P[0]

    @property
    def right(self) -> np.ndarray:
        """Columns of `p_1`, the starting right foot."""
        return self.P[1]

    @property
    def sides(self) -> np.ndarray:
        return side_signs(self.steps)


def _rows(model: FlatModel, name: str, parts, n_rows: int, sense: str, rhs) -> None:
    """Rows from `[(row ids, column ids, values), ...]`; columns and values broadcast (numpy rules)
    to the shape of their row ids."""
    rows, cols, vals = [], [], []
    for r, c, v in parts:
        r = np.asarray(r)
        rows.append(r.reshape(-1))
        cols.append(np.broadcast_to(np.asarray(c), r.shape).reshape(-1))
        vals.append(np.broadcast_to(np.asarray(v, float), r.shape).reshape(-1))
    add_triplets(
        model,
        name,
        np.concatenate(rows),
        np.concatenate(cols),
        np.concatenate(vals),
        n_rows,
        sense,
        rhs,
    )


def add_footsteps(
    model: FlatModel,
    name: str,
    steps: int,
    regions: Sequence[Region],
    lower,
    upper,
    step_length: float,
    e_lat,
    big_m: float | None = None,
    min_separation: float | None = None,
    stance_width: float | None = None,
) -> Footsteps:
    """The footstep MIP of one biped: contacts, activity, regions, terminal step, reachability.

    `steps` counts the two starting feet. `big_m` is the region-membership constant (the paper's
    `M`); None gives each membership row its own tight M from the workspace box. The other
    relaxed rows always take their smallest valid M (see the module docstring). The starting
    feet and the goal are left free: fix `fs.left`, `fs.right`, `fs.goal` or couple them.
    """
    if steps < 2:
        raise ValueError(f"a biped needs at least 2 steps (the starting feet), got {steps}")
    if not step_length > 0:
        raise ValueError(f"step_length must be positive, got {step_length!r}")
    if not regions:
        raise ValueError("footsteps need at least one safe region")
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    if lo.shape != (2,) or hi.shape != (2,):
        raise ValueError("footsteps are planar: lower and upper must be 2-vectors")
    e = unit_lateral(e_lat)
    d_min = default_min_separation(step_length) if min_separation is None else min_separation
    w = default_stance_width(step_length) if stance_width is None else stance_width
    d_min, w = float(d_min), float(w)
    if d_min < 0 or w < 0:
        raise ValueError(f"min_separation and stance_width must be >= 0, got {d_min:g}, {w:g}")
    A_r, b_r = reach_polytope(step_length, e)
    if np.any(A_r @ (-w * e) > b_r + 1e-12):
        raise ValueError(
            f"stance_width {w:g} is wider than the reachable octagon of step_length "
            f"{step_length:g} allows: standing still would be out of reach"
        )

    N, R = int(steps), len(regions)
    a_lb = np.zeros(N)
    a_lb[:2] = 1.0
    P = model.add_vars(f"{name}.P", (N, 2), lb=lo, ub=hi, quantity=f"{name}.footsteps")
    act = model.add_vars(f"{name}.active", N, kind="binary", lb=a_lb, quantity=f"{name}.active")
    H = model.add_vars(f"{name}.H", (N, R), kind="binary", quantity=f"{name}.regions")
    term = model.add_vars(f"{name}.terminal", N, kind="binary", quantity=f"{name}.terminal")
    p_term = model.add_vars(f"{name}.goal", 2, lb=lo, ub=hi, quantity=f"{name}.goal")
    model.log_call("initialize_footstep_problem")
    fs = Footsteps(P, act, H, term, p_term, float(step_length), e, d_min, w, lo, hi)

    add_step_regions(model, name, P, act, H, regions, lo, hi, big_m)

    add_activity(model, name, fs)
    model.log_call("add_trajectory_endpoint_constraints")
    add_transitions(model, name, fs, A_r, b_r)
    model.log_call("add_reachability_constraints")
    return fs


def add_step_regions(
    model: FlatModel,
    name: str,
    P: VarBlock,
    active: VarBlock,
    H: VarBlock,
    regions: Sequence[Region],
    lower,
    upper,
    big_m: float | None = None,
) -> None:
    """Each active step in exactly one region (`sum_r H[i, r] = a_i`) and inside it (big-M);
    an inactive step is free of the regions."""
    N, R = H.shape
    i = np.arange(N)
    _rows(
        model,
        f"{name}.assign",
        [(np.broadcast_to(i[:, None], (N, R)), H.index, 1.0), (i, active.index, -1.0)],
        N,
        "==",
        0.0,
    )
    add_membership(model, f"{name}.member", P.index[:, None, :], H, regions, lower, upper, big_m)
    model.log_call("add_region_membership_constraints")


def add_activity(model: FlatModel, name: str, fs: Footsteps) -> None:
    """Monotone activity, the terminal indicator of the last active step, and `p_term`."""
    N = fs.steps
    a, t, P, pt = fs.active.index, fs.terminal.index, fs.P.index, fs.p_term.index
    j = np.arange(N - 1)
    _rows(model, f"{name}.monotone", [(j, a[:-1], 1.0), (j, a[1:], -1.0)], N - 1, ">=", 0.0)
    # delta_i = a_i - a_{i+1} (a_N = 0): the paper's delta_i <= a_i, sum delta = 1, and the
    # last-active rule delta_i >= a_i - a_{i+1}, in one equality.
    i = np.arange(N)
    _rows(
        model,
        f"{name}.terminal_last",
        [(i, t, 1.0), (i, a, -1.0), (j, a[1:], 1.0)],
        N,
        "==",
        0.0,
    )
    _rows(model, f"{name}.terminal_one", [(np.zeros(N, np.int64), t, 1.0)], 1, "==", 1.0)
    # -M (1 - delta_i) <= p_term - p_i <= M (1 - delta_i), M the workspace extent per axis
    M = fs.upper - fs.lower
    r = np.arange(2 * N).reshape(N, 2)
    for sign, tag in ((1.0, "le"), (-1.0, "ge")):
        _rows(
            model,
            f"{name}.terminal_{tag}",
            [
                (r, pt, sign),
                (r, P, -sign),
                (r, t[:, None], M),
            ],
            2 * N,
            "<=",
            np.tile(M, N),
        )
    _rows(
        model,
        f"{name}.terminal_pin",
        [(np.arange(2), pt, 1.0), (np.arange(2), P[-1], -1.0)],
        2,
        "==",
        0.0,
    )


def add_transitions(
    model: FlatModel, name: str, fs: Footsteps, A_r: np.ndarray, b_r: np.ndarray
) -> None:
    """Per transition `i -> i+1`: reachability, lateral separation, and pinning when inactive."""
    N = fs.steps
    P, a = fs.P.index, fs.active.index
    n = N - 1
    sig = fs.sides[1:]
    nom = nominal_offsets(N, fs.stance_width, fs.e_lat)
    src, dst, a_next = P[:-1], P[1:], a[1:]

    # A_r (p_{i+1} - p_i - nom_i) <= b_r: an inactive transition (p_{i+1} = p_i) satisfies it,
    # since standing still is reachable (checked in add_footsteps), so no big-M is needed.
    J = len(b_r)
    rows = np.broadcast_to(np.arange(n * J).reshape(n, J, 1), (n, J, 2))
    _rows(
        model,
        f"{name}.reach",
        [(rows, dst[:, None, :], A_r), (rows, src[:, None, :], -A_r)],
        n * J,
        "<=",
        (b_r[None, :] + nom @ A_r.T).reshape(-1),
    )

    # sigma_{i+1} e.(p_{i+1} - p_i) >= d_min - M (1 - a_{i+1}), M = d_min (pinned when inactive)
    r = np.broadcast_to(np.arange(n)[:, None], (n, 2))
    c = sig[:, None] * fs.e_lat[None, :]
    M = fs.min_separation
    _rows(
        model,
        f"{name}.lateral",
        [(r, dst, c), (r, src, -c), (np.arange(n), a_next, -M)],
        n,
        ">=",
        fs.min_separation - M,
    )

    # |p_{i+1} - p_i| <= reach a_{i+1} per axis: equal when inactive, within reach when active
    reach = _reach_extent(A_r, b_r) + np.abs(nom).max(axis=0)
    r2 = np.arange(2 * n).reshape(n, 2)
    for sign, tag in ((1.0, "le"), (-1.0, "ge")):
        _rows(
            model,
            f"{name}.pin_{tag}",
            [
                (r2, dst, sign),
                (r2, src, -sign),
                (r2, a_next[:, None], -reach),
            ],
            2 * n,
            "<=",
            0.0,
        )


def reach_vertices(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Vertices of `{q : A q <= b}` for facets ordered by angle (as `reach_polytope` gives)."""
    A2, b2 = np.roll(A, -1, axis=0), np.roll(b, -1)
    return np.array(
        [np.linalg.solve(np.vstack([A[k], A2[k]]), [b[k], b2[k]]) for k in range(len(b))]
    )


def _reach_extent(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Half-widths of the bounding box of the reachable polygon, per axis."""
    return np.abs(reach_vertices(A, b)).max(axis=0)


# -- objective terms -------------------------------------------------------------------------


def add_step_count(model: FlatModel, name: str, fs: Footsteps, weight: float) -> None:
    """`weight * sum_i a_i`: fewer footsteps (the two starting feet count too)."""
    model.add_linear_objective(name, [(fs.active, 1.0)], weight)
    model.log_call("add_objective")


def add_step_length(model: FlatModel, name: str, fs: Footsteps, weight: float) -> VarBlock:
    """`weight * sum_i Lambda_i`, `Lambda_i` the L1 length of the transition into step `i+1`.

    The paper's rows `Lambda >= +-(p_{i+1} - p_i) - M (1 - a_{i+1})`, `0 <= Lambda <= M a_{i+1}`
    with the smallest valid M: 0 in the first (an inactive step is pinned, so its transition has
    zero length) and the reach extent in the second. Returns `Lambda` (N-1, 2).
    """
    N = fs.steps
    n = N - 1
    lam = model.add_vars(f"{name}.Lambda", (n, 2), lb=0.0)
    P, a = fs.P.index, fs.active.index
    A_r, b_r = reach_polytope(fs.step_length, fs.e_lat)
    reach = _reach_extent(A_r, b_r) + np.abs(nominal_offsets(N, fs.stance_width, fs.e_lat)).max(0)
    r = np.arange(2 * n).reshape(n, 2)
    for sign, tag in ((1.0, "pos"), (-1.0, "neg")):
        _rows(
            model,
            f"{name}.{tag}",
            [(r, P[1:], sign), (r, P[:-1], -sign), (r, lam.index, -1.0)],
            2 * n,
            "<=",
            0.0,
        )
    _rows(
        model,
        f"{name}.off",
        [(r, lam.index, 1.0), (r, a[1:, None], -reach)],
        2 * n,
        "<=",
        0.0,
    )
    model.add_linear_objective(name, [(lam, 1.0)], weight)
    model.log_call("add_objective")
    return lam


def add_goal_error(model: FlatModel, name: str, fs: Footsteps, goal, weight: float) -> VarBlock:
    """`weight * ||p_term - goal||_1` through slacks `eps >= +-(p_term - goal)`. Returns eps."""
    g = np.asarray(goal, float).reshape(-1)
    if g.shape != (2,):
        raise ValueError(f"a footstep goal is a 2D point, got {goal!r}")
    eps = model.add_vars(f"{name}.eps", 2, lb=0.0)
    r = np.arange(2)
    for sign, tag in ((1.0, "pos"), (-1.0, "neg")):
        _rows(
            model,
            f"{name}.{tag}",
            [(r, fs.goal, sign), (r, eps.index, -1.0)],
            2,
            "<=",
            sign * g,
        )
    model.add_linear_objective(name, [(eps, 1.0)], weight)
    model.log_call("add_objective")
    return eps


def lane_normal(lane_direction) -> np.ndarray:
    """The unit normal to the left of a lane's direction."""
    f = np.asarray(lane_direction, float).reshape(-1)
    n = float(np.linalg.norm(f))
    if f.shape != (2,) or n < 1e-12:
        raise ValueError(f"lane_direction must be a nonzero 2-vector, got {lane_direction!r}")
    return np.array([-f[1], f[0]]) / n


def add_lane_deviation(
    model: FlatModel,
    name: str,
    fs: Footsteps,
    lane_origin,
    lane_direction,
    weight: float,
) -> VarBlock:
    """`weight * sum_i d_i`, `d_i` the lateral distance of active step `i` from its side's lane.

    The lane of a side is the line through `lane_origin + sigma_i (stance_width / 2) n` along
    `lane_direction` (`n` its left normal, `sigma_i` +1 left, -1 right): the paper's nominal
    placement `p_nom = p_bar + sigma w_s n_lat`, measured across the lane only. With the paper's
    rows `d >= +-(n.p_i - c_i) - M (1 - a_i)`, `0 <= d <= M a_i`, M the largest offset in the
    workspace, so `d_i = 0` for inactive steps. Returns `d` (N).
    """
    N = fs.steps
    n_lat = lane_normal(lane_direction)
    o = np.asarray(lane_origin, float).reshape(-1)
    c = n_lat @ o + fs.sides * (fs.stance_width / 2.0)
    corners = np.array(
        [[x, y] for x in (fs.lower[0], fs.upper[0]) for y in (fs.lower[1], fs.upper[1])]
    )
    proj = corners @ n_lat
    M = np.maximum(np.abs(proj.max() - c), np.abs(proj.min() - c))
    d = model.add_vars(f"{name}.d", N, lb=0.0)
    P, a = fs.P.index, fs.active.index
    i = np.arange(N)
    r2 = np.broadcast_to(i[:, None], (N, 2))
    for sign, tag in ((1.0, "pos"), (-1.0, "neg")):
        _rows(
            model,
            f"{name}.{tag}",
            [(r2, P, sign * n_lat[None, :]), (i, d.index, -1.0), (i, a, M)],
            N,
            "<=",
            sign * c + M,
        )
    _rows(model, f"{name}.off", [(i, d.index, 1.0), (i, a, -M)], N, "<=", 0.0)
    model.add_linear_objective(name, [(d, 1.0)], weight)
    model.log_call("add_objective")
    return d

"""Planar articulated chains (the paper's IK, after Dai et al. 2019, in 2D): pivots, link directions
in a piecewise-linear relaxation of SO(2), linear forward kinematics, region-based collision.

Rotation relaxation with `N` facets. The circle is cut into `N` sectors `[theta_k, theta_k+1]`,
`theta_k = 2 pi k / N`, with vertices `v_k = (cos theta_k, sin theta_k)`. A binary `Z[i, k]` picks
the sector of link `i` (`sum_k Z[i, k] = 1`), and inside sector `k` the unit direction `u_i` lies in
the triangle `v_k, v_k+1, t_k` bounded by the chord (`n_k . u >= cos(pi/N)`, `n_k` the sector's
mid direction) and the tangent lines at its vertices (`v_k . u <= 1`, `v_k+1 . u <= 1`), with
`t_k = n_k / cos(pi/N)` where they meet. The union of the triangles is an outer approximation of
the circle: `cos(pi/N) <= |u_i| <= 1/cos(pi/N)`, so each link's realised length lies within the
ratio `[cos(pi/N), 1/cos(pi/N)]` of its true length (`length_ratio_bounds`), a relative error of
at most `1/cos(pi/N) - 1` (`length_error_bound`): 8.2% at 8 facets, 2.0% at 16, 0.5% at 32.

Two encodings of the triangles: `rotation="hull"` (default) is the exact disjunctive (Balas)
formulation over the triangles' vertices, `u_i = sum_k sum_j W[i, k, j] V[k, j]`,
`sum_j W[i, k, j] = Z[i, k]`, `W >= 0`, whose LP relaxation is the convex hull of the union (ideal);
`rotation="bigm"` writes the chord and the two bounding rays of each sector with a tight big-M and
the tangent lines once for all sectors (the circumscribed polygon holds whatever the sector).

Collision: each link is split into `samples + 1` sub-segments by points interpolated linearly
between its pivots. Each sub-segment is assigned to one safe region (a row of binary `H`) and
*both* of its end points must lie in that region, shrunk by `safety`
(`A_r q <= b_r - safety |a_r| + M (1 - H)`). By convexity the whole sub-segment lies in the region,
so the relaxed chain is exactly collision-free, not only at its sample points. This is stronger
than the paper's per-point assignment, whose links may cut a corner of an obstacle between two
samples assigned to different regions. The rows are written here rather than with
`common.add_membership` because each point may carry its own margin (`projection_clearance`).

Projection: a relaxed chain's links may be off by the length error, so the chain with the same
directions and exact lengths (the arm a controller would realise) drifts from the base outward,
by at most `length_error_bound(facets)` times the arc length at each point. `projection_clearance`
adds exactly that to each point's margin, so the projected chain is collision-free as well.

Side instructions (`pass left of NAME`, `add_chain_side`): some collision point of the chain (a
pivot or an interior sample point) lies in the half-strip beyond that side of the obstacle's
bounding box, clipped to the workspace (`side_strip_box`), picked by one binary per point with
big-M box rows. This is the arm verifier's test on the solved pivots; whether the chain keeps
clear of the obstacle stays with its regions, so the strip needs no side box among them.

Witness: IRIS regions grown from a few seeds can leave a thin passage out of every region (the
chain reaching over a shelf's corner, issue 25), and a margin that grows with the arc length can
leave a chain that passes close to an obstacle far from the base no room at 16 facets. Neither
says the mission has no plan. `find_witness` samples joint angles (the last two links closing on
the target) for a chain with exact lengths, clear of every obstacle; `witness_regions` gives one
convex region per link of it (the workspace cut by a separating line per obstacle), and
`facets_for_room` the fewest facets whose margin still fits in them. With both, the witness
itself satisfies every row of the chain (base and target fixed, no side instruction), so that
MIP is feasible whenever a witness is found whose room needs no more than 128 facets.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from m3pdsl.geometry.regions import Region, box_region
from m3pdsl.geometry.shapes import ConvexShape, side_strip
from m3pdsl.model import FlatModel, VarBlock
from m3pdsl.primitives.common import (
    add_fixed,
    add_membership,
    add_triplets,
    stack_regions,
    tight_big_m,
)

DEFAULT_FACETS = 16
"""Rotation facets when a mission gives none: link lengths within 2.0%, and the fewest facets with
which `projection_clearance` solved every problem of `benchmarks/ik_facets.py` (9 of 9; 6 of 9 at
8 facets, 8 of 9 at 12) at about the same solve time (median 0.07 s with CVXPY + HiGHS against
0.05 s at 8; 0.13 s at 32). The lowering raises it where an arm's witness chain needs more
(`facets_for_room`)."""

ROTATION_FORMULATIONS = ("hull", "bigm")

FACET_LADDER = (16, 24, 32, 48, 64, 96, 128)
"""The facet counts `facets_for_room` picks from: the first whose projection clearance fits the
room a witness chain has (16 is `DEFAULT_FACETS`; 128 keeps links within 0.03%)."""

ROOM_SHARE = 0.95
"""The share of a witness chain's room that the link-length error may take (`facets_for_room`):
the rest keeps the witness strictly inside its regions, away from the solver's tolerances."""

WITNESS_SAMPLES = 4096


def length_ratio_bounds(facets: int) -> tuple[float, float]:
    """The range of `realised length / true length` a link can have under `facets` facets."""
    c = float(np.cos(np.pi / _check_facets(facets)))
    return c, 1.0 / c


def length_error_bound(facets: int) -> float:
    """The largest relative link-length error `| |p_i - p_i-1| - l_i | / l_i` under `facets`
    facets: `1/cos(pi/N) - 1` (the tangent corner; the chord side gives `1 - cos(pi/N)`, less)."""
    return length_ratio_bounds(facets)[1] - 1.0


def _check_facets(facets: int) -> int:
    n = int(facets)
    if n != facets or n < 3:
        raise ValueError(f"facets must be an integer of at least 3, got {facets!r}")
    return n


def sector_triangles(facets: int) -> np.ndarray:
    """The triangles `(v_k, v_k+1, t_k)` of every sector, shape (facets, 3, 2)."""
    n = _check_facets(facets)
    theta = 2.0 * np.pi * np.arange(n + 1) / n
    v = np.column_stack([np.cos(theta), np.sin(theta)])
    mid = theta[:-1] + np.pi / n
    t = np.column_stack([np.cos(mid), np.sin(mid)]) / np.cos(np.pi / n)
    return np.stack([v[:-1], v[1:], t], axis=1)


@dataclass(frozen=True)
class Chain:
    """Handles of one planar chain.

    `P` pivots (L+1, 2) with `P[0]` the base and `P[L]` the tip; `U` link directions (L, 2);
    `Z` sector choices (L, facets); `Q` interior collision points (L, samples, 2), None when
    `samples` is 0; `H` region assignment of every sub-segment (L (samples+1), regions);
    `W` the hull weights (L, facets, 3), None with the big-M encoding.
    """

    P: VarBlock
    U: VarBlock
    Z: VarBlock
    H: VarBlock
    Q: VarBlock | None
    W: VarBlock | None
    links: tuple[float, ...]
    samples: int
    facets: int

    @property
    def num_links(self) -> int:
        return len(self.links)

    @property
    def base(self) -> np.ndarray:
        return self.P[0]

    @property
    def tip(self) -> np.ndarray:
        return self.P[-1]

    def points_columns(self) -> np.ndarray:
        """Global columns of every collision point in chain order, shape (L (samples+1) + 1, 2):
        pivot 0, the interior points of link 1, pivot 1, ..., pivot L."""
        L, K = self.num_links, self.samples
        cols = np.empty((L, K + 1, 2), np.int64)
        cols[:, 0] = self.P.index[:-1]
        if self.Q is not None:
            cols[:, 1:] = self.Q.index
        return np.vstack([cols.reshape(-1, 2), self.P.index[-1:]])

    def subsegment_columns(self) -> np.ndarray:
        """Columns of both end points of every sub-segment, shape (L (samples+1), 2, 2)."""
        pts = self.points_columns()
        return np.stack([pts[:-1], pts[1:]], axis=1)

    def subsegments(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """`(cols_a, cols_b)` of every sub-segment, each of shape (2,), in chain order."""
        return [(s[0], s[1]) for s in self.subsegment_columns()]

    def link_of_subsegment(self) -> np.ndarray:
        """The link (0-based) each sub-segment belongs to."""
        return np.repeat(np.arange(self.num_links), self.samples + 1)


def add_chain(
    model: FlatModel,
    name: str,
    links: Sequence[float],
    regions: Sequence[Region],
    lower,
    upper,
    facets: int = DEFAULT_FACETS,
    samples: int = 4,
    safety: float = 0.0,
    big_m: float | None = None,
    rotation: str = "hull",
    projection_clearance: bool = False,
) -> Chain:
    """A planar chain of `links` in the workspace box `[lower, upper]`: pivots, relaxed link
    directions with `facets` facets, forward kinematics, and every sub-segment (`samples` interior
    points per link) inside one of `regions` shrunk by `safety`. `big_m` None gives each
    membership row its own tight M from the workspace box; the rotation rows always get theirs.
    Base and target are left free (`add_base_target`).

    With `projection_clearance` every collision point keeps, beyond `safety`, the distance its
    projection onto exact link lengths can move it (`length_error_bound(facets)` times its arc
    length from the base), so the projected chain is collision-free too; the tip then needs that
    much room around the target (`projection_shift_bound`)."""
    lengths = np.asarray(links, float).reshape(-1)
    if lengths.size == 0 or not np.all(np.isfinite(lengths)) or np.any(lengths <= 0):
        raise ValueError(f"links must be positive lengths, got {list(links)!r}")
    n = _check_facets(facets)
    K = int(samples)
    if samples != K or K < 0:
        raise ValueError(f"samples must be a nonnegative integer, got {samples!r}")
    if rotation not in ROTATION_FORMULATIONS:
        raise ValueError(
            f"unknown rotation formulation {rotation!r}; use {' or '.join(ROTATION_FORMULATIONS)}"
        )
    if not regions:
        raise ValueError(f"chain `{name}` needs at least one safe region")
    if not safety >= 0:
        raise ValueError(f"safety must be nonnegative, got {safety!r}")
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    if lo.shape != (2,) or hi.shape != (2,):
        raise ValueError(f"chains are planar: the workspace must be 2D, got {lo.shape}")
    L = lengths.size
    R = len(regions)

    tri = sector_triangles(n)
    P, U, Z, Q = chain_variables(model, name, L, n, K, lo, hi)
    H = model.add_vars(f"{name}.H", (L * (K + 1), R), kind="binary", quantity=f"{name}.regions")
    W = None
    if rotation == "hull":
        W = model.add_vars(f"{name}.W", (L, n, 3), lb=0.0, ub=1.0)
    model.log_call("initialize_kinematic_problem")

    add_forward_kinematics(model, name, P, U, lengths)
    add_sector_choice(model, name, Z)
    if W is not None:
        add_rotation_hull(model, name, U, Z, W, tri)
    else:
        add_rotation_bigm(model, name, U, Z, n)
    if Q is not None:
        add_interpolation(model, name, P, Q)
    model.log_call("add_kinematic_constraints")

    chain = Chain(P, U, Z, H, Q, W, tuple(float(x) for x in lengths), K, n)
    add_assignment(model, f"{name}.assign", H)
    margin = np.full(L * (K + 1) + 1, float(safety))
    if projection_clearance:
        margin += length_error_bound(n) * arc_lengths(lengths, K)
    add_subsegment_membership(model, f"{name}.member", chain, regions, lo, hi, margin, big_m)
    model.log_call("add_collision_free_constraints")
    return chain


def chain_variables(model: FlatModel, name: str, links: int, facets: int, samples: int, lo, hi):
    """The variables of a chain of `links` links: pivots P (inside the box `[lo, hi]`), relaxed
    link directions U (inside the box of the `facets`-gon's sector triangles), the sector
    binaries Z, and the `samples` interior points of each link Q (None for 0)."""
    L, K = links, samples
    ubox = np.abs(sector_triangles(facets)).reshape(-1, 2).max(axis=0)
    P = model.add_vars(
        f"{name}.P",
        (L + 1, 2),
        lb=np.broadcast_to(lo, (L + 1, 2)),
        ub=np.broadcast_to(hi, (L + 1, 2)),
        quantity=f"{name}.pivots",
    )
    U = model.add_vars(
        f"{name}.U",
        (L, 2),
        lb=np.broadcast_to(-ubox, (L, 2)),
        ub=np.broadcast_to(ubox, (L, 2)),
        quantity=f"{name}.directions",
    )
    Z = model.add_vars(f"{name}.Z", (L, facets), kind="binary", quantity=f"{name}.sectors")
    Q = None
    if K:
        Q = model.add_vars(
            f"{name}.Q",
            (L, K, 2),
            lb=np.broadcast_to(lo, (L, K, 2)),
            ub=np.broadcast_to(hi, (L, K, 2)),
        )
    return P, U, Z, Q


def arc_lengths(links: Sequence[float], samples: int) -> np.ndarray:
    """Nominal distance along the chain from the base to every collision point, in chain order."""
    lengths = np.asarray(links, float)
    t = np.arange(samples + 1) / (samples + 1)
    start = np.r_[0.0, np.cumsum(lengths)[:-1]]
    return np.r_[(start[:, None] + t[None, :] * lengths[:, None]).reshape(-1), lengths.sum()]


def projection_shift_bound(links: Sequence[float], facets: int) -> float:
    """How far projecting a relaxed chain onto exact link lengths (from the base) can move its
    tip: `length_error_bound(facets) * sum(links)`; pivot i moves at most the same with the
    first i links."""
    return length_error_bound(facets) * float(np.sum(links))


def add_subsegment_membership(
    model: FlatModel,
    name: str,
    chain: Chain,
    regions: Sequence[Region],
    lower: np.ndarray,
    upper: np.ndarray,
    margin: np.ndarray,
    big_m: float | None,
) -> None:
    """Both end points of sub-segment g in the region `H[g]` picks, each point q shrunk by its own
    `margin[q]`: `A_r q <= b_r - margin[q] |a_r| + M (1 - H[g, r])`. With `big_m` None each row
    gets the tight M from the workspace box, and rows the whole box satisfies are dropped."""
    A, b, which = stack_regions(regions)
    norms = np.linalg.norm(A, axis=1)
    pts = chain.points_columns()
    G = pts.shape[0] - 1
    m = b.size
    g = np.repeat(np.arange(G), 2 * m)
    e = np.tile(np.repeat(np.arange(2), m), G)
    i = np.tile(np.arange(m), 2 * G)
    q = g + e
    rhs = b[i] - margin[q] * norms[i]
    if big_m is None:
        M = tight_big_m(A, b, lower, upper)[i] + margin[q] * norms[i]
    else:
        M = np.full(i.size, float(big_m))
    keep = M > 1e-9
    g, i, q, rhs, M = g[keep], i[keep], q[keep], rhs[keep], M[keep]
    n_rows = g.size
    r = np.arange(n_rows)
    add_triplets(
        model,
        name,
        np.r_[np.repeat(r, 2), r],
        np.r_[pts[q].reshape(-1), chain.H.index[g, which[i]]],
        np.r_[A[i].reshape(-1), M],
        n_rows,
        "<=",
        rhs + M,
    )


def add_forward_kinematics(
    model: FlatModel, name: str, P: VarBlock, U: VarBlock, lengths: np.ndarray
) -> None:
    """`P[i+1] - P[i] - l_i U[i] = 0`, one row per link and coordinate."""
    L = lengths.size
    m = 2 * L
    r = np.arange(m)
    add_triplets(
        model,
        f"{name}.fk",
        np.r_[r, r, r],
        np.r_[P.index[1:].reshape(-1), P.index[:-1].reshape(-1), U.index.reshape(-1)],
        np.r_[np.ones(m), -np.ones(m), -np.repeat(lengths, 2)],
        m,
        "==",
        0.0,
    )


def add_sector_choice(model: FlatModel, name: str, Z: VarBlock) -> None:
    L, n = Z.shape
    add_triplets(
        model,
        f"{name}.sector",
        np.repeat(np.arange(L), n),
        Z.index.reshape(-1),
        np.ones(L * n),
        L,
        "==",
        1.0,
    )


def add_rotation_hull(
    model: FlatModel, name: str, U: VarBlock, Z: VarBlock, W: VarBlock, tri: np.ndarray
) -> None:
    """`sum_j W[i, k, j] = Z[i, k]` and `U[i] = sum_{k, j} W[i, k, j] tri[k, j]`."""
    L, n, _ = W.shape
    m = L * n
    r = np.arange(m)
    add_triplets(
        model,
        f"{name}.hull_weight",
        np.r_[np.repeat(r, 3), r],
        np.r_[W.index.reshape(-1), Z.index.reshape(-1)],
        np.r_[np.ones(3 * m), -np.ones(m)],
        m,
        "==",
        0.0,
    )
    rows, cols, vals = [], [], []
    for c in range(2):
        row = np.arange(L) * 2 + c
        rows += [row, np.repeat(row, 3 * n)]
        cols += [U.index[:, c], W.index.reshape(-1)]
        vals += [np.ones(L), -np.tile(tri[:, :, c].reshape(-1), L)]
    add_triplets(
        model,
        f"{name}.hull_point",
        np.concatenate(rows),
        np.concatenate(cols),
        np.concatenate(vals),
        2 * L,
        "==",
        0.0,
    )


def add_rotation_bigm(model: FlatModel, name: str, U: VarBlock, Z: VarBlock, n: int) -> None:
    """The circumscribed polygon (`v_k . u <= 1` for all k) for every link, and per sector its
    chord and bounding rays with a tight M (the largest violation over all triangles' vertices)."""
    L = U.shape[0]
    tri = sector_triangles(n)
    v = tri[:, 0]
    rows = np.repeat(np.arange(L * n), 2)
    cols = np.repeat(U.index, n, axis=0).reshape(-1)
    vals = np.tile(v.reshape(-1), L)
    add_triplets(model, f"{name}.tangent", rows, cols, vals, L * n, "<=", 1.0)

    c = np.cos(np.pi / n)
    mid = (tri[:, 0] + tri[:, 1]) / (2.0 * c)
    # per sector: chord -n_k.u <= -c; rays -cross(v_k, u) <= 0 and -cross(u, v_k+1) <= 0
    a_ray0 = np.column_stack([tri[:, 0, 1], -tri[:, 0, 0]])
    a_ray1 = np.column_stack([-tri[:, 1, 1], tri[:, 1, 0]])
    A = np.stack([-mid, a_ray0, a_ray1], axis=1)  # (n, 3, 2)
    b = np.stack([np.full(n, -c), np.zeros(n), np.zeros(n)], axis=1)
    verts = tri.reshape(-1, 2)
    M = np.maximum((A @ verts.T).max(axis=2) - b, 0.0)  # (n, 3)
    k = np.tile(np.repeat(np.arange(n), 3), L)
    j = np.tile(np.arange(3), L * n)
    i = np.repeat(np.arange(L), 3 * n)
    m = k.size
    r = np.arange(m)
    add_triplets(
        model,
        f"{name}.sector_rows",
        np.r_[np.repeat(r, 2), r],
        np.r_[U.index[i].reshape(-1), Z.index[i, k]],
        np.r_[A[k, j].reshape(-1), M[k, j]],
        m,
        "<=",
        b[k, j] + M[k, j],
    )


def add_interpolation(model: FlatModel, name: str, P: VarBlock, Q: VarBlock) -> None:
    """`Q[i, k] = (1 - t_k) P[i] + t_k P[i+1]`, `t_k = (k+1) / (samples+1)`."""
    L, K, _ = Q.shape
    t = np.arange(1, K + 1) / (K + 1)
    tt = np.repeat(np.tile(t, L), 2)
    q = Q.index.reshape(-1)
    p0 = np.repeat(P.index[:-1], K, axis=0).reshape(-1)
    p1 = np.repeat(P.index[1:], K, axis=0).reshape(-1)
    m = q.size
    r = np.arange(m)
    add_triplets(
        model,
        f"{name}.interp",
        np.r_[r, r, r],
        np.r_[q, p0, p1],
        np.r_[np.ones(m), tt - 1.0, -tt],
        m,
        "==",
        0.0,
    )


def add_assignment(model: FlatModel, name: str, H: VarBlock) -> None:
    n, R = H.shape
    add_triplets(
        model, name, np.repeat(np.arange(n), R), H.index.reshape(-1), np.ones(n * R), n, "==", 1.0
    )


def add_base_target(model: FlatModel, name: str, chain: Chain, base=None, target=None) -> None:
    """Fix the base pivot at `base` and the tip at `target`, each where given (a point coupled
    to another agent is joined by the lowering instead)."""
    if base is not None:
        add_fixed(model, f"{name}.base", chain.base, np.asarray(base, float).reshape(2))
    if target is not None:
        add_fixed(model, f"{name}.target", chain.tip, np.asarray(target, float).reshape(2))
    if base is not None or target is not None:
        model.log_call("add_base_target_constraints")


def side_strip_box(shape: ConvexShape, side: str, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """The half-strip beyond `side` of `shape`'s bounding box (`shapes.side_strip`, what the
    arm verifier tests) clipped to the workspace box `[lower, upper]`, as (lower, upper)
    corners; empty (some lower corner above its upper) where no part of the workspace lies on
    that side."""
    lo, hi = side_strip(shape, side)
    return np.maximum(lo, np.asarray(lower, float)), np.minimum(hi, np.asarray(upper, float))


def add_chain_side(
    model: FlatModel, name: str, chain: Chain, strip_lower, strip_upper, lower, upper
) -> VarBlock:
    """Some collision point of the chain (a pivot or an interior sample point, `points_columns`)
    lies in the box `[strip_lower, strip_upper]` (`side_strip_box`): the paper's
    `add_spatial_relation_constraints` for arms, e.g. "style": "left" for `pass left of NAME`.

    One binary `S[q]` per point picks the point that is in the box, `sum_q S[q] >= 1`, with
    `common.add_membership`'s big-M rows (the tight M from the workspace box `[lower, upper]`,
    the pivots' own bounds). This is the arm verifier's side check (`verify.arm`): it tests the
    solved pivots themselves, not their projection onto exact link lengths, so the box needs no
    margin; it asks a point only where the verifier accepts any point of a link, so a chain whose
    link crosses the strip between two sample points is not found. Whether the chain keeps clear
    of the obstacles is left to its regions (`add_chain`). Returns S, shape (points, 1)."""
    slo, shi = np.asarray(strip_lower, float), np.asarray(strip_upper, float)
    if slo.shape != (2,) or shi.shape != (2,) or not np.all(np.isfinite(np.r_[slo, shi])):
        raise ValueError(
            f"the side strip of `{name}` must be a finite planar box, got [{slo}, {shi}]"
        )
    if np.any(slo > shi):
        raise ValueError(f"the side strip of `{name}` is empty: [{slo}, {shi}]")
    pts = chain.points_columns()
    S = model.add_vars(f"{name}.S", (pts.shape[0], 1), kind="binary")
    strip = box_region(slo, shi, f"strip:{name}")
    add_membership(model, f"{name}.in_strip", pts[:, None, :], S, [strip], lower, upper)
    n = pts.shape[0]
    add_triplets(
        model, f"{name}.some", np.zeros(n, np.int64), S.index[:, 0], np.ones(n), 1, ">=", 1
    )
    model.log_call("add_spatial_relation_constraints")
    return S


def add_chain_posture(model: FlatModel, name: str, chain: Chain, weight: float) -> None:
    """`weight * sum_i |U[i+1] - U[i]|_1`: the L1 change of direction between consecutive links
    (a relaxed joint displacement), which prefers straight, unfolded arms."""
    L = chain.num_links
    if L < 2:
        return
    m = 2 * (L - 1)
    t = model.add_vars(f"{name}.bend", m, lb=0.0)
    r = np.arange(m)
    a = chain.U.index[1:].reshape(-1)
    b = chain.U.index[:-1].reshape(-1)
    one = np.ones(m)
    for sign, tag in ((1.0, "pos"), (-1.0, "neg")):
        add_triplets(
            model,
            f"{name}.bend_{tag}",
            np.r_[r, r, r],
            np.r_[a, b, t.index],
            np.r_[sign * one, -sign * one, -one],
            m,
            "<=",
            0.0,
        )
    model.log_call("add_objective")
    model.add_linear_objective(name, [(t, 1.0)], weight)


# --------------------------------------------------------------------------------------------
# a witness chain: exact link lengths, clear of the obstacles, found by sampling joint angles


@dataclass(frozen=True)
class Witness:
    """A chain with exact link lengths from base to target, found without the MIP.

    `gaps[i]` is a lower bound on how far link i keeps from every obstacle (the gap along the
    best separating axis, `segment_gaps`) and its pivots from the workspace walls; `room` the
    largest relative link-length error its points could absorb, `min_i gaps[i] / reach[i]`
    with `reach[i]` the arc length from the base to the far end of link i (`chain_room`);
    `axes` and `offsets` give, per link and obstacle, the separating line
    `axes . x <= offsets` that keeps the link on its side with at least its gap
    (`witness_regions`)."""

    pivots: np.ndarray  # (L+1, 2)
    gaps: np.ndarray  # (L,)
    room: float
    axes: np.ndarray  # (L, obstacles, 2)
    offsets: np.ndarray  # (L, obstacles)

    @property
    def clearance(self) -> float:
        return float(self.gaps.min())


def segment_gaps(
    p0: np.ndarray, p1: np.ndarray, shape
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For segments `p0 p1` (arrays of shape (..., 2)) and a convex polygon, the separation along
    the best axis among the polygon's face normals and the segment's normal (> 0: apart by at
    least that much, a lower bound on the Euclidean distance), that axis `a` (unit) and the
    offset `c` with `a . x <= c` on the whole polygon's far side: the segment satisfies
    `a . x <= c - gap`."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    A = np.asarray(shape.A, float)
    faces = A / np.linalg.norm(A, axis=1)[:, None]  # (m, 2)
    d = p1 - p0
    n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    nn = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(nn > 1e-12, n / np.maximum(nn, 1e-300), faces[0])
    axes = np.concatenate(
        [np.broadcast_to(faces, p0.shape[:-1] + faces.shape), n[..., None, :]], axis=-2
    )  # (..., m+1, 2)
    V = np.asarray(shape.vertices, float)
    ov = np.einsum("...kc,vc->...kv", axes, V)
    omin, omax = ov.min(axis=-1), ov.max(axis=-1)
    s0 = np.einsum("...kc,...c->...k", axes, p0)
    s1 = np.einsum("...kc,...c->...k", axes, p1)
    smin, smax = np.minimum(s0, s1), np.maximum(s0, s1)
    below = omin - smax  # the segment below the polygon along the axis
    above = smin - omax
    gap_k = np.maximum(below, above)
    k = np.argmax(gap_k, axis=-1)

    def take(x):
        return np.take_along_axis(x, k[..., None], axis=-1)[..., 0]

    gap = take(gap_k)
    flip = take(above) > take(below)
    a = np.take_along_axis(axes, k[..., None, None], axis=-2)[..., 0, :]
    a = np.where(flip[..., None], -a, a)
    c = np.where(flip, -take(omax), take(omin))
    return gap, a, c


def link_gaps(pivots: np.ndarray, obstacles: Sequence, lower, upper) -> np.ndarray:
    """`Witness.gaps` of chains `pivots` (..., L+1, 2), shape (..., L): per link the smallest
    separating-axis gap to any obstacle and of its two pivots to the workspace walls."""
    P = np.asarray(pivots, float)
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    wall = np.minimum(P - lo, hi - P).min(axis=-1)
    g = np.minimum(wall[..., :-1], wall[..., 1:])
    for o in obstacles:
        g = np.minimum(g, segment_gaps(P[..., :-1, :], P[..., 1:, :], o)[0])
    return g


def chain_room(gaps: np.ndarray, links: Sequence[float]) -> np.ndarray:
    """`Witness.room` from `link_gaps`: `min_i gaps[i] / reach[i]`. A relaxed chain whose
    links err by at most this much relative to their lengths needs, at each collision point of
    link i, a margin `err * arc <= err * reach[i] <= gaps[i]` (`projection_clearance`), which
    the witness has in its own regions; negative where a link meets an obstacle or a wall."""
    reach = np.cumsum(np.asarray(links, float))
    return (np.asarray(gaps, float) / reach).min(axis=-1)


def close_chains(links: Sequence[float], base, target, angles: np.ndarray) -> np.ndarray:
    """Chains with exact `links` from `base` to `target`, shape (n, L+1, 2): the first L-2 links
    at the absolute `angles` (n, L-2), the last two closing on the target by two-link IK (both
    elbows; draws from which the target is out of their reach are dropped)."""
    lengths = np.asarray(links, float)
    b, t = np.asarray(base, float).reshape(2), np.asarray(target, float).reshape(2)
    L = lengths.size
    if L == 1:
        ok = abs(np.linalg.norm(t - b) - lengths[0]) <= 1e-9 * max(1.0, lengths[0])
        return np.stack([b, t])[None] if ok else np.empty((0, 2, 2))
    th = np.asarray(angles, float)
    if th.ndim != 2 or th.shape[1] != L - 2:
        raise ValueError(f"angles must have shape (n, {L - 2}), got {th.shape}")
    n = th.shape[0]
    steps = lengths[: L - 2, None] * np.stack([np.cos(th), np.sin(th)], axis=-1)
    head = b + np.concatenate([np.zeros((n, 1, 2)), np.cumsum(steps, axis=1)], axis=1)
    p = head[:, -1]
    d = t - p
    r = np.linalg.norm(d, axis=1)
    l1, l2 = lengths[-2], lengths[-1]
    ok = (r <= l1 + l2) & (r >= abs(l1 - l2)) & (r > 1e-12)
    head, p, d, r = head[ok], p[ok], d[ok], r[ok]
    a = (l1**2 - l2**2 + r**2) / (2.0 * r)
    h = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
    e = d / r[:, None]
    nrm = np.column_stack([-e[:, 1], e[:, 0]])
    out = []
    for sign in (1.0, -1.0):
        elbow = p + a[:, None] * e + sign * h[:, None] * nrm
        tip = np.broadcast_to(t, elbow.shape)
        out.append(np.concatenate([head, elbow[:, None], tip[:, None]], axis=1))
    return np.concatenate(out, axis=0)


def _free_angles(chains: np.ndarray) -> np.ndarray:
    """The absolute angles of the first L-2 links of `chains` (n, L+1, 2)."""
    d = np.diff(chains[:, :-2], axis=1)
    return np.arctan2(d[..., 1], d[..., 0])


def find_witness(
    links: Sequence[float],
    base,
    target,
    obstacles: Sequence,
    lower,
    upper,
    samples: int = WITNESS_SAMPLES,
    rng_seed: int = 0,
    rounds: int = 3,
) -> Witness | None:
    """A clear chain with exact `links` from `base` to `target`: the most `chain_room` among
    `close_chains` from `samples` uniform draws of the free joint angles, then `rounds` of draws
    around the best so far, each with half the spread; None if every chain drawn meets an
    obstacle or a wall. Deterministic for the same inputs."""
    lengths = np.asarray(links, float).reshape(-1)
    free = max(lengths.size - 2, 0)
    rng = np.random.default_rng(rng_seed)

    def best_of(chains):
        if chains.shape[0] == 0:
            return None, -np.inf
        room = chain_room(link_gaps(chains, obstacles, lower, upper), lengths)
        k = int(np.argmax(room))
        return chains[k], float(room[k])

    n = samples if free else 1
    best, room = best_of(close_chains(lengths, base, target, rng.uniform(0, 2 * np.pi, (n, free))))
    spread = 0.25
    for _ in range(rounds if best is not None and free else 0):
        centre = _free_angles(best[None])[0]
        th = centre + rng.normal(0.0, spread, (max(samples // 8, 1), free))
        spread *= 0.5
        more, r = best_of(close_chains(lengths, base, target, th))
        if r > room:
            best, room = more, r
    if best is None or not room > 0:
        return None
    L = lengths.size
    axes = np.zeros((L, len(obstacles), 2))
    offsets = np.zeros((L, len(obstacles)))
    for j, o in enumerate(obstacles):
        _, axes[:, j], offsets[:, j] = segment_gaps(best[:-1], best[1:], o)
    gaps = link_gaps(best, obstacles, lower, upper)
    return Witness(best, gaps, room, axes, offsets)


def witness_regions(witness: Witness, lower, upper, label: str) -> list[Region]:
    """One convex region per link of `witness`: the workspace box cut by each obstacle's
    separating line (`Witness.axes`), so the region holds the whole link with its gap
    (`Witness.gaps`) to every face and meets no obstacle's interior."""
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    eye = np.eye(2)
    out = []
    for i in range(witness.pivots.shape[0] - 1):
        A = np.vstack([eye, -eye, witness.axes[i]])
        b = np.concatenate([hi, -lo, witness.offsets[i]])
        out.append(Region(A, b, f"{label}:{i}"))
    return out


def facets_for_room(room: float) -> int:
    """The fewest facets of `FACET_LADDER` whose length error (`length_error_bound`) is at most
    `ROOM_SHARE` of a witness's `room`, so the projection clearance keeps the witness feasible
    in its regions; the largest where none is."""
    for n in FACET_LADDER:
        if length_error_bound(n) <= ROOM_SHARE * room:
            return n
    return FACET_LADDER[-1]

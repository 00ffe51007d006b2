"""Verify grasps against the object's geometry, independently of the MIP.

Contacts are checked on their own: on the boundary, distinct, each on one face (a corner has no
single normal), and in force closure with normals recomputed from the shape. Force closure is
decided twice: an LP (scipy's HiGHS) finds weights `lambda >= t` summing to 1 that balance the
`2k` primitive wrenches, and the wrenches must span R^3 (then the origin is interior to their hull
iff `t > 0`); the robustness radius comes from the hull's facets (qhull).

The robustness radius is that of the MIP's wrench set: `W = sum_i conv(0, w_i1, w_i2)`, every
contact pushing with normal force at most 1 (the Q_inf metric), in the frame of
:func:`m3pdsl.geometry.objects.wrench_frame`. The MIP's `rho` is W's shortest radius over its
tested directions only, so `rho * directions_inradius <= robustness_radius <= rho`
(see :func:`m3pdsl.primitives.grasp.add_wrench`). `metric="l1"` gives the hull of the primitive
wrenches instead (total normal force at most 1, the Ferrari-Canny Q_1 metric).
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import product

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from m3pdsl.geometry.objects import contact_wrenches, wrench_frame
from m3pdsl.geometry.shapes import ConvexShape, distance_to_point
from m3pdsl.verify.verdict import Check

MAX_LINF_CONTACTS = 10


def _unit(shape: ConvexShape) -> tuple[np.ndarray, np.ndarray]:
    norms = np.linalg.norm(shape.A, axis=1)
    return shape.A / norms[:, None], shape.b / norms


def _fmt(p) -> str:
    return "(" + ", ".join(f"{float(x):.6g}" for x in np.ravel(p)) + ")"


def boundary_distance(shape: ConvexShape, p) -> float:
    """Euclidean distance from a point to the shape's boundary (inside or outside)."""
    A, b = _unit(shape)
    x = np.asarray(p, float)
    depth = float(np.min(b - A @ x))
    return depth if depth >= 0 else distance_to_point(shape, x)


def contact_normals(shape: ConvexShape, contacts: np.ndarray, tol: float) -> np.ndarray:
    """Outward unit normal of the face each contact is on, (k, 2); NaN where a contact is within
    `tol` of no face or of two (a corner)."""
    A, b = _unit(shape)
    gap = np.abs(np.asarray(contacts, float) @ A.T - b[None, :])
    near = gap <= tol
    out = np.full((len(gap), 2), np.nan)
    one = near.sum(axis=1) == 1
    out[one] = A[np.argmax(near[one], axis=1)]
    return out


def _wrenches(contacts: np.ndarray, normals: np.ndarray, shape: ConvexShape, friction: float):
    centre, scale = wrench_frame(shape)
    return contact_wrenches(contacts, normals, friction, centre, scale)


def _hull_radius(points: np.ndarray) -> float:
    """Signed radius of the largest origin-centred ball in the hull: > 0 iff the origin is
    interior; 0 for a hull without volume."""
    try:
        hull = ConvexHull(points)
    except QhullError:
        return 0.0
    return float(-hull.equations[:, 3].max())


def robustness_radius(
    contacts: np.ndarray, shape: ConvexShape, friction: float, metric: str = "linf", tol=1e-4
) -> float:
    """Radius of the largest origin-centred ball in the grasp's wrench set (<= 0: no force
    closure). `linf`: each contact's normal force at most 1 (the MIP's set, at most
    `MAX_LINF_CONTACTS` contacts); `l1`: their total at most 1."""
    c = np.asarray(contacts, float).reshape(-1, 2)
    n = contact_normals(shape, c, tol)
    if np.isnan(n).any():
        raise ValueError("a contact is off the boundary or at a corner: its normal is undefined")
    W = _wrenches(c, n, shape, float(friction))  # (k, 2, 3)
    if metric == "l1":
        return _hull_radius(np.vstack([W.reshape(-1, 3), np.zeros((1, 3))]))
    if metric != "linf":
        raise ValueError(f"unknown metric {metric!r}; use 'linf' or 'l1'")
    if len(c) > MAX_LINF_CONTACTS:
        raise ValueError(f"the linf radius enumerates 3^k sums; {len(c)} contacts are too many")
    choices = np.concatenate([np.zeros((len(c), 1, 3)), W], axis=1)  # (k, 3, 3)
    picks = np.array(list(product(range(3), repeat=len(c))))  # (3^k, k)
    sums = choices[np.arange(len(c))[None, :], picks].sum(axis=1)
    return _hull_radius(sums)


def closure_margin(wrenches: np.ndarray) -> tuple[float, int]:
    """`(t, rank)`: the largest `t` with weights `lambda_j >= t`, `sum lambda = 1` and
    `sum lambda_j w_j = 0` (-inf when none balance), and the rank of the wrenches."""
    Wm = np.asarray(wrenches, float).reshape(-1, 3)
    m = len(Wm)
    rank = int(np.linalg.matrix_rank(Wm, tol=1e-9))
    # variables (lambda_1..m, t); maximize t
    c = np.r_[np.zeros(m), -1.0]
    A_eq = np.vstack([np.c_[Wm.T, np.zeros(3)], np.r_[np.ones(m), 0.0]])
    b_eq = np.r_[np.zeros(3), 1.0]
    A_ub = np.c_[-np.eye(m), np.ones(m)]
    res = linprog(
        c,
        A_ub=A_ub,
        b_ub=np.zeros(m),
        A_eq=A_eq,
        b_eq=b_eq,
        bounds=[(0, None)] * m + [(None, None)],
        method="highs",
    )
    return (float(-res.fun) if res.status == 0 else -np.inf), rank


def verify_contacts(
    name: str,
    contacts: np.ndarray,
    shape: ConvexShape,
    friction: float,
    tol: float = 1e-4,
    margin: float = 1e-6,
) -> list[Check]:
    """Checks of `k` contacts (k, 2) on a planar convex object: on the boundary, distinct, each on
    one face, and force closure with friction `friction`; the closure check's value is the
    robustness radius (Q_inf, see the module docstring)."""
    c = np.asarray(contacts, float).reshape(-1, 2)
    k = len(c)
    checks: list[Check] = []
    dist = np.array([boundary_distance(shape, p) for p in c])
    worst = int(np.argmax(dist)) if k else 0
    checks.append(
        Check(
            "contacts on boundary",
            bool(k) and bool(dist.max() <= tol),
            f"all {k} contacts within {tol:g} of the object's boundary"
            if k and dist.max() <= tol
            else (
                "no contacts"
                if not k
                else f"contact {worst} at {_fmt(c[worst])} is {dist[worst]:.3g} from the "
                f"boundary (tolerance {tol:g})"
            ),
            name,
            float(dist.max()) if k else None,
        )
    )
    if k > 1:
        d = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=2)
        d[np.diag_indices(k)] = np.inf
        a, b = np.unravel_index(int(np.argmin(d)), d.shape)
        ok = bool(d[a, b] > tol)
        checks.append(
            Check(
                "contacts distinct",
                ok,
                f"closest pair {d[a, b]:.3g} apart"
                if ok
                else f"contacts {a} and {b} coincide at {_fmt(c[a])} ({d[a, b]:.3g} apart)",
                name,
                float(d[a, b]),
            )
        )
    normals = contact_normals(shape, c, tol)
    bad = np.flatnonzero(np.isnan(normals[:, 0]))
    checks.append(
        Check(
            "contact normals",
            bad.size == 0,
            "every contact lies on exactly one face"
            if bad.size == 0
            else f"contact {int(bad[0])} at {_fmt(c[bad[0]])} is on no single face (off the "
            "boundary or at a corner, where the normal is undefined)",
            name,
            float(bad.size),
        )
    )
    if bad.size or not k:
        checks.append(
            Check("force closure", False, "undefined without a normal at every contact", name)
        )
        return checks
    W = _wrenches(c, normals, shape, float(friction))
    t, rank = closure_margin(W)
    radius = robustness_radius(c, shape, friction, tol=tol) if k <= MAX_LINF_CONTACTS else None
    if radius is None:
        radius = _hull_radius(W.reshape(-1, 3))
    ok = rank == 3 and t > margin and radius > margin
    if ok:
        detail = (
            f"origin inside the wrench hull: weights >= {t:.3g}, robustness radius {radius:.4g}"
        )
    elif rank < 3:
        detail = f"the {2 * k} contact wrenches span only {rank} of the 3 wrench dimensions"
    elif t == -np.inf:
        detail = "no positive combination of the contact wrenches balances: the grasp can be pushed"
    elif t <= margin:
        detail = (
            f"the contact wrenches balance only with a weight <= {margin:g} (best {t:.3g}): "
            "the origin is on the hull's boundary, some wrench cannot be resisted"
        )
    else:
        detail = f"robustness radius {radius:.3g} is not above the margin {margin:g}"
    checks.append(Check("force closure", bool(ok), detail, name, float(radius)))
    return checks


def _max_depth(shape: ConvexShape, p: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """`(depth, t)`: the largest `min_f (b_f - a_f . x)` along `x = p + t (q - p)`, exact."""
    A, b = _unit(shape)
    u = b - A @ p
    v = A @ (q - p)
    du = u[:, None] - u[None, :]
    dv = v[:, None] - v[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = du / dv
    ts = ts[np.isfinite(ts) & (ts > 0) & (ts < 1)]
    ts = np.r_[0.0, 1.0, ts]
    depth = (u[None, :] - ts[:, None] * v[None, :]).min(axis=1)
    i = int(np.argmax(depth))
    return float(depth[i]), float(ts[i])


def verify_segments_outside(
    name: str,
    segments: Sequence[tuple[np.ndarray, np.ndarray]] | np.ndarray,
    shape: ConvexShape,
    tol: float = 1e-6,
    allow_tip: bool = True,
    clearance: float = 0.0,
) -> list[Check]:
    """No link enters the object: along every segment `(p, q)` (chain order, the last one ending
    at the tip) the depth inside the object stays below `-clearance + tol`, exactly (the depth is
    concave along a segment; its breakpoints are checked). With `allow_tip` the last segment only
    has to stay out (depth <= tol): its tip touches the contact."""
    segs = np.asarray(segments, float).reshape(-1, 2, 2)
    n = len(segs)
    worst_excess, worst = -np.inf, None
    for s in range(n):
        depth, t = _max_depth(shape, segs[s, 0], segs[s, 1])
        limit = tol if (allow_tip and s == n - 1) else tol - clearance
        if depth - limit > worst_excess:
            worst_excess, worst = depth - limit, (s, depth, t)
    if worst is None:
        return [Check("links outside object", True, "no segments", name, 0.0)]
    s, depth, t = worst
    ok = bool(worst_excess <= 0)
    point = segs[s, 0] + t * (segs[s, 1] - segs[s, 0])
    detail = (
        f"all {n} segments outside the object (deepest {depth:.3g}, segment {s})"
        if ok
        else f"segment {s} reaches {depth:.3g} inside the object at {_fmt(point)} (t={t:.3f})"
    )
    return [Check("links outside object", ok, detail, name, depth)]

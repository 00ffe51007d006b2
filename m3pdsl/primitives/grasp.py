"""Contact selection, planar force closure and object avoidance (the paper's grasp and finger
selection MIPs, after Liu et al. 2020, reduced to the plane).

Wrenches are `(fx, fy, tau / r)` in R^3 (see :mod:`m3pdsl.geometry.objects` for the frame).
Finger selection is :func:`add_contact_selection` + :func:`add_wrench` + :func:`add_robustness`;
a gripper adds :func:`add_object_avoidance` for its links and :func:`add_tip_on_contact_face`
for the link that ends on the contact.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from m3pdsl.geometry.objects import Contacts, contact_wrenches, wrench_frame
from m3pdsl.geometry.shapes import ConvexShape
from m3pdsl.model import FlatModel, VarBlock
from m3pdsl.primitives.common import add_assignment, add_triplets, tight_big_m

_OBJECT_CALLS = {
    "fingers": (
        "build_finger_select_object",
        "sample_finger_contact_candidates",
        "initialize_finger_selection_problem",
    ),
    "gripper": ("build_grasp_object",),
}


@dataclass(frozen=True)
class ContactSelection:
    """Handles of one contact selection: `chi` (N,) binary, candidate i is used; `F` (count, N),
    finger j on candidate i (0/1 whenever `chi` is); `X` (count, 2) contact positions;
    `per_face` (faces,) integer, contacts on each face the candidates lie on."""

    F: VarBlock
    chi: VarBlock
    X: VarBlock
    per_face: VarBlock
    candidates: Contacts

    @property
    def count(self) -> int:
        return self.F.shape[0]

    def contact(self, j: int) -> np.ndarray:
        """Global columns (2,) of contact j's position."""
        return self.X[j]


def add_contact_selection(
    model: FlatModel, name: str, candidates: Contacts, count: int, modality: str = "fingers"
) -> ContactSelection:
    """Pick `count` distinct candidates: `chi` (N,) binary with `sum chi = count`, finger j on
    candidate i by `F` (count, N) with rows summing to 1 and `sum_j F_ji = chi_i`, and
    `X_j = sum_i F_ji c_i` as equality rows (other agents couple to `X_j`'s columns).

    Fingers are interchangeable, so finger j takes the j-th selected candidate in index order:
    with the cumulative sums `G_ji = sum_{i' <= i} F_ji'`, `G_{j+1,i} <= G_{j,i-1}`. Given a
    binary `chi` these rows leave exactly one `F`, and it is 0/1, so `F` is declared continuous
    and the solver branches on the N entries of `chi` only (no symmetric copies of a grasp; on
    the paper's pentagon this is 2-3x faster than a binary F ordered by index sums). The integer
    counts `per_face` (contacts on each face) give the solver strong branching variables.
    `modality` ("fingers" or "gripper") only chooses which paper API names enter the call log.
    """
    N = len(candidates)
    if count < 1 or count > N:
        raise ValueError(f"{name}: cannot select {count} contacts out of {N} candidates")
    if modality not in _OBJECT_CALLS:
        raise ValueError(f"{name}: unknown modality {modality!r}; use 'fingers' or 'gripper'")
    for call in _OBJECT_CALLS[modality]:
        model.log_call(call)
    jj, ii = np.meshgrid(np.arange(count), np.arange(N), indexing="ij")
    allowed = (ii >= jj) & (ii <= N - count + jj)
    chi = model.add_vars(f"{name}.chi", N, kind="binary", quantity=f"{name}.selected")
    F = model.add_vars(f"{name}.F", (count, N), lb=0.0, ub=allowed.astype(float))
    G = model.add_vars(f"{name}.G", (count, N), lb=0.0, ub=1.0)
    c = candidates.points
    X = model.add_vars(
        f"{name}.X", (count, 2), lb=c.min(axis=0), ub=c.max(axis=0), quantity=f"{name}.contacts"
    )
    add_triplets(
        model, f"{name}.count", np.zeros(N, np.int64), chi.index, np.ones(N), 1, "==", count
    )
    add_assignment(model, f"{name}.one_each", F)
    # chi_i - sum_j F_ji = 0
    add_triplets(
        model,
        f"{name}.chi",
        np.r_[np.arange(N), np.tile(np.arange(N), count)],
        np.r_[chi.index, F.index.reshape(-1)],
        np.r_[np.ones(N), -np.ones(count * N)],
        N,
        "==",
        0.0,
    )
    # G_ji - G_j,i-1 - F_ji = 0, row j * N + i
    r = np.arange(count * N)
    prev = ii.reshape(-1) > 0
    add_triplets(
        model,
        f"{name}.cumulative",
        np.r_[r, r, r[prev]],
        np.r_[G.index.reshape(-1), F.index.reshape(-1), G.index.reshape(-1)[r[prev] - 1]],
        np.r_[np.ones(count * N), -np.ones(count * N), -np.ones(int(prev.sum()))],
        count * N,
        "==",
        0.0,
    )
    if count > 1:
        # G_{j+1,i} - G_{j,i-1} <= 0, row j * N + i
        j1, i1 = jj[:-1].reshape(-1), ii[:-1].reshape(-1)
        r = np.arange(j1.size)
        later = i1 > 0
        add_triplets(
            model,
            f"{name}.order",
            np.r_[r, r[later]],
            np.r_[G.index[j1 + 1, i1], G.index[j1[later], i1[later] - 1]],
            np.r_[np.ones(r.size), -np.ones(int(later.sum()))],
            r.size,
            "<=",
            0.0,
        )
    faces, face_of = np.unique(candidates.faces, return_inverse=True)
    nf = faces.size
    per_face = model.add_vars(f"{name}.per_face", nf, kind="integer", lb=0.0, ub=float(count))
    add_triplets(
        model,
        f"{name}.per_face",
        np.r_[np.arange(nf), face_of],
        np.r_[per_face.index, chi.index],
        np.r_[np.ones(nf), -np.ones(N)],
        nf,
        "==",
        0.0,
    )
    model.log_call("add_contact_selection_constraints")
    # X[j, d] - sum_i F_ji c_i[d] = 0, row j * 2 + d
    jx, dx = np.meshgrid(np.arange(count), np.arange(2), indexing="ij")
    jx, dx = jx.reshape(-1), dx.reshape(-1)
    rows = np.r_[np.arange(2 * count), np.repeat(np.arange(2 * count), N)]
    cols = np.r_[X.index[jx, dx], F.index[jx].reshape(-1)]
    vals = np.r_[np.ones(2 * count), -c[:, dx].T.reshape(-1)]
    add_triplets(model, f"{name}.position", rows, cols, vals, 2 * count, "==", 0.0)
    model.log_call("add_end_effector_constraints")
    return ContactSelection(F, chi, X, per_face, candidates)


def wrench_directions(count: int = 14) -> np.ndarray:
    """Deterministic, near-uniform, antipodally symmetric unit test directions in R^3, (D, 3).

    6: the axes; 14: axes and cube diagonals (the default); 26: also the cube's edge midpoints;
    any other count: a Fibonacci sphere (not symmetric).
    """
    axes = np.vstack([np.eye(3), -np.eye(3)])
    diag = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    edges = np.array([v for v in np.ndindex(3, 3, 3) if sum(x != 1 for x in v) == 2]) - 1.0
    sets = {6: axes, 14: np.vstack([axes, diag]), 26: np.vstack([axes, diag, edges])}
    if count in sets:
        d = np.asarray(sets[count], float)
    else:
        if count < 4:
            raise ValueError(f"need at least 4 wrench directions to span R^3, got {count}")
        k = np.arange(count) + 0.5
        z = 1.0 - 2.0 * k / count
        phi = np.pi * (1.0 + 5**0.5) * k
        s = np.sqrt(1.0 - z**2)
        d = np.column_stack([s * np.cos(phi), s * np.sin(phi), z])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def directions_inradius(directions: np.ndarray) -> float:
    """Radius of the largest origin-centred ball inside the hull of the unit directions: the
    MIP's `rho` times this is a lower bound on the true inscribed radius (:func:`add_wrench`)."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(np.asarray(directions, float))
    return float(max(0.0, -hull.equations[:, 3].max()))


def add_wrench(
    model: FlatModel,
    name: str,
    selection: ContactSelection,
    shape: ConvexShape,
    friction: float,
    directions: np.ndarray | int | None = None,
) -> VarBlock:
    """Force closure of the selected contacts with robustness `rho` (one variable, returned).

    The paper's formulation, in the plane: candidate i's friction pyramid has the generators
    `-n_i +- mu t_i` (normal force 1), with wrenches `w_ik` (:func:`wrench_frame`); for every
    test direction d (default: the 14 of :func:`wrench_directions`)
    `sum_{i,k} w_ik alpha_ikd = gamma_d w_d`, `alpha >= 0`, `sum_k alpha_ikd <= chi_i` (only
    selected contacts push, each with normal force at most 1), `gamma_d >= rho >= 0`.

    Built in an equivalent, smaller form: candidate i pushes with normal force
    `a_id = sum_k alpha_ikd <= chi_i`, and since the torque of a tangential force is the same
    anywhere on a face's line, each face needs only one tangential force `T_fd` with
    `|T_fd| <= mu sum_{i on f} a_id` (half the columns of the generator form, same LP bound).
    `gamma_d = rho` loses nothing (the wrench set is convex and contains the origin).

    What `rho` means: `W` = the wrenches the selected contacts can apply (normal force <= 1 each).
    `rho` at the optimum is the shortest of W's radii along the tested directions only, so it is
    an upper bound on W's true inscribed radius `r*` (a gap between directions goes unseen) and
    `rho * directions_inradius(D) <= r* <= rho` (W contains the hull of the `rho w_d`): for the
    default 14 directions that factor is 0.807, so `rho > 0` certifies force closure.
    """
    cand = selection.candidates
    N = len(cand)
    if directions is None or isinstance(directions, int | np.integer):
        D = wrench_directions(14 if directions is None else int(directions))
    else:
        D = np.asarray(directions, float)
        D = D / np.linalg.norm(D, axis=1, keepdims=True)
    nd = len(D)
    mu = float(friction)
    centre, scale = wrench_frame(shape)
    faces, face_of = np.unique(cand.faces, return_inverse=True)
    nf = faces.size
    first = np.array([np.flatnonzero(face_of == f)[0] for f in range(nf)])
    unit = contact_wrenches(cand.points, cand.normals, 1.0, centre, scale)  # (N, 2, 3)
    push_w = 0.5 * (unit[:, 0] + unit[:, 1])  # unit normal force, (N, 3)
    slide_w = 0.5 * (unit[first, 0] - unit[first, 1])  # unit tangential force, same on a face
    a = model.add_vars(f"{name}.push", (N, nd), lb=0.0)
    T = model.add_vars(f"{name}.slide", (nf, nd))
    rho = model.add_vars(f"{name}.rho", (), lb=0.0, quantity=f"{name}.robustness")
    # a_id - chi_i <= 0
    ii, dd = np.meshgrid(np.arange(N), np.arange(nd), indexing="ij")
    ii, dd = ii.reshape(-1), dd.reshape(-1)
    m = N * nd
    rr = np.arange(m)
    add_triplets(
        model,
        f"{name}.cap",
        np.r_[rr, rr],
        np.r_[a.index[ii, dd], selection.chi.index[ii]],
        np.r_[np.ones(m), -np.ones(m)],
        m,
        "<=",
        0.0,
    )
    # +-T_fd - mu sum_{i on f} a_id <= 0, rows (f, d) then (f, d) again for the minus sign
    fr = face_of[ii] * nd + dd
    nfd = nf * nd
    ff, fd = np.meshgrid(np.arange(nf), np.arange(nd), indexing="ij")
    tcols = T.index[ff.reshape(-1), fd.reshape(-1)]
    add_triplets(
        model,
        f"{name}.friction",
        np.r_[np.arange(nfd), fr, nfd + np.arange(nfd), nfd + fr],
        np.r_[tcols, a.index[ii, dd], tcols, a.index[ii, dd]],
        np.r_[np.ones(nfd), np.full(m, -mu), -np.ones(nfd), np.full(m, -mu)],
        2 * nfd,
        "<=",
        0.0,
    )
    # sum_i push_w[i, e] a_id + sum_f slide_w[f, e] T_fd - rho D[d, e] = 0, row d * 3 + e
    e3 = np.arange(3)
    rows = [
        (dd[:, None] * 3 + e3[None, :]).reshape(-1),
        (fd.reshape(-1)[:, None] * 3 + e3[None, :]).reshape(-1),
        np.arange(3 * nd),
    ]
    cols = [
        np.repeat(a.index[ii, dd], 3),
        np.repeat(tcols, 3),
        np.full(3 * nd, int(rho.index)),
    ]
    vals = [push_w[ii].reshape(-1), slide_w[ff.reshape(-1)].reshape(-1), -D.reshape(-1)]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    keep = vals != 0
    add_triplets(model, f"{name}.balance", rows[keep], cols[keep], vals[keep], 3 * nd, "==", 0.0)
    model.log_call("add_wrench_constraints")
    return rho


def add_robustness(model: FlatModel, name: str, rho: VarBlock, weight: float = 1.0) -> None:
    """Objective term `weight * rho`. The lowering picks the sign: `+1` when the model maximizes,
    a negative weight in a minimized objective (e.g. `minimize length(a) - robustness(hand)`)."""
    model.add_linear_objective(name, [(rho, 1.0)], weight)
    model.log_call("add_objective")


def _unit_rows(shape: ConvexShape) -> tuple[np.ndarray, np.ndarray]:
    norms = np.linalg.norm(shape.A, axis=1)
    return shape.A / norms[:, None], shape.b / norms


def add_object_avoidance(
    model: FlatModel,
    name: str,
    segments: Sequence[tuple[np.ndarray, np.ndarray]],
    shape: ConvexShape,
    lower,
    upper,
    margin: float = 0.0,
) -> VarBlock:
    """Keep each segment `(p, q)` (global columns (2,) each) out of the convex object: a binary
    per face picks one face, and both endpoints lie at least `margin` beyond that face's line
    (`a_f . p >= b_f + margin - M_f (1 - Z_sf)`, tight M_f from the box `lower..upper`).

    Sufficient, not necessary: a segment that misses the object only thanks to its own direction
    (cutting past a corner) is excluded. Returns Z (segments, faces).
    """
    A, b = _unit_rows(shape)
    nf = len(b)
    ns = len(segments)
    Z = model.add_vars(f"{name}.Z", (ns, nf), kind="binary")
    add_assignment(model, f"{name}.pick", Z)
    ends = np.array([[np.asarray(p), np.asarray(q)] for p, q in segments], dtype=np.int64)
    M = tight_big_m(-A, -(b + margin), lower, upper)  # (nf,)
    s, e, f = np.meshgrid(np.arange(ns), np.arange(2), np.arange(nf), indexing="ij")
    s, e, f = s.reshape(-1), e.reshape(-1), f.reshape(-1)
    keep = M[f] > 1e-12
    s, e, f = s[keep], e[keep], f[keep]
    if s.size:
        m = s.size
        r = np.arange(m)
        coords = ends[s, e]  # (m, 2)
        add_triplets(
            model,
            f"{name}.outside",
            np.r_[np.repeat(r, 2), r],
            np.r_[coords.reshape(-1), Z.index[s, f]],
            np.r_[-A[f].reshape(-1), M[f]],
            m,
            "<=",
            -(b[f] + margin) + M[f],
        )
    model.log_call("add_collision_free_constraints")
    return Z


def add_tip_on_contact_face(
    model: FlatModel,
    name: str,
    selection: ContactSelection,
    j: int,
    other_end: np.ndarray,
    shape: ConvexShape,
    lower,
    upper,
    margin: float = 0.0,
) -> None:
    """The link that ends on contact j approaches from outside: its other endpoint (global
    columns (2,)) lies at least `margin` beyond the line of the face contact j's candidate is on
    (`a_f . q >= b_f + margin - M_f (1 - sum_{i on f} F_ji)`, one row per face).

    Equating the tip with `selection.contact(j)` is the caller's coupling.
    """
    A, b = _unit_rows(shape)
    faces = selection.candidates.faces
    q = np.asarray(other_end, dtype=np.int64).reshape(2)
    M = tight_big_m(-A, -(b + margin), lower, upper)
    rows, cols, vals = [], [], []
    used = np.unique(faces)
    for r, f in enumerate(used):
        on = np.flatnonzero(faces == f)
        rows.append(np.full(2 + on.size, r))
        cols.append(np.r_[q, selection.F.index[j, on]])
        vals.append(np.r_[-A[f], np.full(on.size, max(M[f], 0.0))])
    add_triplets(
        model,
        f"{name}.approach",
        np.concatenate(rows),
        np.concatenate(cols),
        np.concatenate(vals),
        used.size,
        "<=",
        -(b[used] + margin) + np.maximum(M[used], 0.0),
    )
    model.log_call("add_collision_free_constraints")


@dataclass(frozen=True)
class HeldContact:
    """The contact a tip holds: `Y` (2,) equals the selected contact `j` with `h[j] = 1`."""

    Y: VarBlock
    h: VarBlock


def add_held_contact(
    model: FlatModel, name: str, selection: ContactSelection, lower, upper
) -> HeldContact:
    """A point `Y` equal to one of the selected contacts, the solver choosing which (binary `h`,
    `sum h = 1`, `|Y - X_j| <= M (1 - h_j)` per coordinate with M the workspace box's extent).

    This is what `hand.contact` names: any one of the fingers' contacts, so a kinematic chain
    coupled to it can take the contact it reaches best; the fingers stay interchangeable
    (the selection's ordering of candidates is untouched)."""
    k = selection.count
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    Y = model.add_vars(f"{name}.Y", 2, lb=lo, ub=hi, quantity=f"{name}.contact")
    h = model.add_vars(f"{name}.h", k, kind="binary")
    add_triplets(model, f"{name}.pick", np.zeros(k, np.int64), h.index, np.ones(k), 1, "==", 1.0)
    M = hi - lo
    rows, cols, vals, rhs = [], [], [], []
    r = 0
    for j in range(k):
        for c in range(2):
            for sign in (1.0, -1.0):
                rows.append(np.full(3, r))
                cols.append(np.r_[Y.index[c], selection.X.index[j, c], h.index[j]])
                vals.append(np.r_[sign, -sign, M[c]])
                rhs.append(M[c])
                r += 1
    add_triplets(
        model,
        f"{name}.equal",
        np.concatenate(rows),
        np.concatenate(cols),
        np.concatenate(vals),
        r,
        "<=",
        np.asarray(rhs),
    )
    model.log_call("add_end_effector_constraints")
    return HeldContact(Y, h)


def add_tip_on_held_face(
    model: FlatModel,
    name: str,
    selection: ContactSelection,
    held: HeldContact,
    other_end: np.ndarray,
    shape: ConvexShape,
    lower,
    upper,
) -> None:
    """As :func:`add_tip_on_contact_face` for the held contact: the link ending on it keeps its
    other endpoint beyond the line of that contact's face (`a_f . q >= b_f` when `h_j = 1` and
    finger j is on face f; relaxed by two tight big-Ms otherwise)."""
    A, b = _unit_rows(shape)
    faces = selection.candidates.faces
    q = np.asarray(other_end, dtype=np.int64).reshape(2)
    M = np.maximum(tight_big_m(-A, -b, lower, upper), 0.0)
    used = np.unique(faces)
    rows, cols, vals, rhs = [], [], [], []
    r = 0
    for j in range(selection.count):
        for f in used:
            on = np.flatnonzero(faces == f)
            rows.append(np.full(3 + on.size, r))
            cols.append(np.r_[q, selection.F.index[j, on], held.h.index[j]])
            vals.append(np.r_[-A[f], np.full(on.size, M[f]), M[f]])
            rhs.append(-b[f] + 2 * M[f])
            r += 1
    add_triplets(
        model,
        f"{name}.approach",
        np.concatenate(rows),
        np.concatenate(cols),
        np.concatenate(vals),
        r,
        "<=",
        np.asarray(rhs),
    )
    model.log_call("add_collision_free_constraints")

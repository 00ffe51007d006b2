"""UAV trajectories as cubic Bezier segments in convex safe regions (Deits and Tedrake 2015; the
paper's UAV MIQP and its spatial-style extension).

Each segment's four control points lie in the region its assignment picks (so the whole segment
does, by the convex-hull property); consecutive segments join with C0, C1 and C2 continuity.
Spatial styles are counts of crossings between region pairs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from m3pdsl.geometry.regions import Region
from m3pdsl.model import FlatModel, VarBlock
from m3pdsl.primitives.common import (
    add_assignment,
    add_crossings,
    add_hull_membership,
    add_membership,
    add_triplets,
)

# rows of the continuity equalities: coefficients on (C[j, 0..3], C[j+1, 0..3])
_CONTINUITY = {
    "c0": ([0, 0, 0, 1], [-1, 0, 0, 0]),
    "c1": ([0, 0, -1, 1], [1, -1, 0, 0]),
    "c2": ([0, 1, -2, 1], [-1, 2, -1, 0]),
}
_JERK = np.array([-6.0, 18.0, -18.0, 6.0])  # 6 (C3 - 3 C2 + 3 C1 - C0)


@dataclass(frozen=True)
class Trajectory:
    """Handles of one UAV's variables: control points C (N, 4, d), assignment H (N, R)."""

    C: VarBlock
    H: VarBlock

    @property
    def segments(self) -> int:
        return self.C.shape[0]

    @property
    def start(self) -> np.ndarray:
        return self.C[0, 0]

    @property
    def goal(self) -> np.ndarray:
        return self.C[-1, 3]


def add_trajectory(
    model: FlatModel,
    name: str,
    segments: int,
    regions: Sequence[Region],
    lower,
    upper,
    big_m: float | None = None,
    membership: str = "bigm",
) -> Trajectory:
    """Control points, one region per segment, region membership (big-M, or the convex-hull
    formulation with `membership="hull"`) and C0/C1/C2 continuity."""
    d = len(lower)
    lo = np.broadcast_to(np.asarray(lower, float), (segments, 4, d))
    hi = np.broadcast_to(np.asarray(upper, float), (segments, 4, d))
    C = model.add_vars(
        f"{name}.C", (segments, 4, d), lb=lo, ub=hi, quantity=f"{name}.control_points"
    )
    H = model.add_vars(
        f"{name}.H", (segments, len(regions)), kind="binary", quantity=f"{name}.regions"
    )
    model.log_call("initialize_trajectory_problem")
    add_assignment(model, f"{name}.assign", H)
    model.log_call("add_segment_assignment_constraints")
    if membership == "hull":
        add_hull_membership(model, f"{name}.member", C.index, H, regions)
    else:
        add_membership(model, f"{name}.member", C.index, H, regions, lower, upper, big_m)
    model.log_call("add_region_membership_constraints")
    if segments > 1:
        add_continuity(model, name, C)
        model.log_call("add_trajectory_continuity_constraints")
    return Trajectory(C, H)


def add_continuity(model: FlatModel, name: str, C: VarBlock) -> None:
    n, _, d = C.shape
    j = np.arange(n - 1)
    for order, (left, right) in _CONTINUITY.items():
        rows, cols, vals = [], [], []
        for dim in range(d):
            r = j * d + dim
            for k in range(4):
                if left[k]:
                    rows.append(r)
                    cols.append(C.index[j, k, dim])
                    vals.append(np.full(n - 1, float(left[k])))
                if right[k]:
                    rows.append(r)
                    cols.append(C.index[j + 1, k, dim])
                    vals.append(np.full(n - 1, float(right[k])))
        add_triplets(
            model,
            f"{name}.{order}",
            np.concatenate(rows),
            np.concatenate(cols),
            np.concatenate(vals),
            (n - 1) * d,
            "==",
            0.0,
        )


def _segment_rows(C: VarBlock, coef: np.ndarray, pairs: Sequence[tuple[int, int]] = ()):
    """Triplets of one row per (segment, dim) with `coef` on the 4 control points."""
    n, _, d = C.shape
    rows, cols, vals = [], [], []
    for k in range(4):
        if coef[k]:
            rows.append(np.arange(n * d))
            cols.append(C.index[:, k, :].reshape(-1))
            vals.append(np.full(n * d, coef[k]))
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), n * d


def jerk_matrix(model: FlatModel, C: VarBlock):
    import scipy.sparse as sp

    rows, cols, vals, n = _segment_rows(C, _JERK)
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, model.num_vars))


def step_matrix(model: FlatModel, C: VarBlock):
    """Rows C[j, k+1] - C[j, k] for k = 0..2: the control polygon's steps."""
    import scipy.sparse as sp

    n, _, d = C.shape
    rows, cols, vals = [], [], []
    for k in range(3):
        base = k * n * d
        r = base + np.arange(n * d)
        rows += [r, r]
        cols += [C.index[:, k + 1, :].reshape(-1), C.index[:, k, :].reshape(-1)]
        vals += [np.ones(n * d), -np.ones(n * d)]
    return sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(3 * n * d, model.num_vars),
    )


def add_abs_objective(model: FlatModel, name: str, A, weight: float) -> None:
    """weight * ||A x||_1 through t >= |A x|."""
    m = A.shape[0]
    t = model.add_vars(f"{name}.abs", m, lb=0.0)
    import scipy.sparse as sp

    A = sp.csr_matrix(A)
    A = sp.csr_matrix((A.data, A.indices, A.indptr), shape=(m, model.num_vars))
    T = sp.csr_matrix((np.ones(m), (np.arange(m), t.index)), shape=(m, model.num_vars))
    model.add_rows(f"{name}.abs_pos", A - T, "<=", np.zeros(m))
    model.add_rows(f"{name}.abs_neg", -A - T, "<=", np.zeros(m))
    model.add_linear_objective(name, [(t, 1.0)], weight)


def add_norm_objective(model: FlatModel, name: str, A, weight: float, norm: str = "l2") -> None:
    """weight * ||A x||^2 (l2) or weight * ||A x||_1 (l1)."""
    if norm == "l2":
        model.add_sum_squares(name, A, 0.0, weight)
    else:
        add_abs_objective(model, name, A, weight)
    model.log_call("add_objective")


def add_smoothness(
    model: FlatModel, name: str, traj: Trajectory, weight: float, norm: str = "l2"
) -> None:
    """Integrated jerk of each segment (unit time per segment), squared (l2) or absolute (l1)."""
    add_norm_objective(model, name, jerk_matrix(model, traj.C), weight, norm)


def add_length(
    model: FlatModel, name: str, traj: Trajectory, weight: float, norm: str = "l2"
) -> None:
    """Path-length proxy: the control polygon's steps, squared (l2) or absolute (l1)."""
    add_norm_objective(model, name, step_matrix(model, traj.C), weight, norm)


# -- spatial styles --------------------------------------------------------------------------


@dataclass(frozen=True)
class StyleEvents:
    """Crossing indicator columns of one style: `starts` (entering) and `ends` (completing), each
    shaped (segments - 1, k) so `order` can compare when they happen; `max_starts` bounds how
    many start events there can be (None: as many as there are columns)."""

    starts: np.ndarray
    ends: np.ndarray
    times: int
    max_starts: int | None = None


def add_pass(
    model: FlatModel,
    name: str,
    traj: Trajectory,
    main: Sequence[int],
    ends: tuple[Sequence[int], Sequence[int]],
    times: int,
) -> StyleEvents:
    """Pass through the side box `main` between its end boxes, `times` times (either way). Each
    box is given as the set of region indices it became (a cut may split a box into pieces)."""
    e0, e1 = ends
    pairs = [(e0, main), (e1, main), (main, e0), (main, e1)]
    X = add_crossings(model, f"{name}.X", traj.H, pairs)
    into0, into1, out0, out1 = (X.index[:, k] for k in range(4))
    n = into0.size
    one, neg = np.ones(n), -np.ones(n)
    rows = [
        (np.r_[into0, into1], np.r_[one, one], "==", times),  # enters the side box `times` times
        (np.r_[out0, out1], np.r_[one, one], "==", times),  # and leaves it as often
        (np.r_[into0, out1], np.r_[one, neg], "==", 0.0),  # from end 0, out through end 1
        (np.r_[into1, out0], np.r_[one, neg], "==", 0.0),  # or the other way round
    ]
    for k, (cols, vals, sense, rhs) in enumerate(rows):
        add_triplets(
            model, f"{name}.count{k}", np.zeros(cols.size, np.int64), cols, vals, 1, sense, rhs
        )
    model.log_call("add_spatial_relation_constraints")
    return StyleEvents(X.index[:, [0, 1]], X.index[:, [2, 3]], times, times)


def add_circle(
    model: FlatModel,
    name: str,
    traj: Trajectory,
    quadrant: np.ndarray,
    times: int,
    direction: str | None,
) -> StyleEvents:
    """Wind `times` times around a centre, given the quadrant (0..3, counter-clockwise) of every
    region after `geometry.regions.split_quadrants` cut them at the centre's axes.

    The four rays from the centre (along +x, +y, -x, -y) separate neighbouring quadrants, so a
    crossing of ray j is a transition between quadrant j-1 and quadrant j. The net number of
    counter-clockwise crossings of every ray must be at least `times` (or at most -`times` for
    `cw`; with no direction a binary picks one). Four rays a quarter turn apart, each crossed
    net `times` times, force the swept angle above 2 pi times - pi / 2, which is what the
    verifier asks. A jump to the opposite quadrant (only possible over or under the obstacle in
    3D) is forbidden, as its turning direction is undefined.
    """
    quadrant = np.asarray(quadrant)
    Q = [np.flatnonzero(quadrant == q) for q in range(4)]
    ccw = [(Q[(j - 1) % 4], Q[j]) for j in range(4)]
    cw = [(Q[j], Q[(j - 1) % 4]) for j in range(4)]
    X = add_crossings(model, f"{name}.X", traj.H, ccw + cw)
    n = X.shape[0]
    H = traj.H.index
    diag_rows, diag_cols = [], []
    r = 0
    for q in range(4):
        opp = Q[(q + 2) % 4]
        if Q[q].size == 0 or opp.size == 0:
            continue
        for a in range(n):
            cols = np.r_[H[a, Q[q]], H[a + 1, opp]]
            diag_rows.append(np.full(cols.size, r))
            diag_cols.append(cols)
            r += 1
    if r:
        cols = np.concatenate(diag_cols)
        add_triplets(
            model,
            f"{name}.no_jump",
            np.concatenate(diag_rows),
            cols,
            np.ones(cols.size),
            r,
            "<=",
            1,
        )
    if direction is None:
        delta = model.add_vars(f"{name}.ccw", (), kind="binary").index.reshape(-1)
    for j in range(4):
        c_ccw, c_cw = X.index[:, j], X.index[:, 4 + j]
        cols = np.r_[c_ccw, c_cw]
        vals = np.r_[np.ones(n), -np.ones(n)]
        rows = np.zeros(2 * n, np.int64)
        if direction == "ccw":
            add_triplets(model, f"{name}.net{j}", rows, cols, vals, 1, ">=", times)
        elif direction == "cw":
            add_triplets(model, f"{name}.net{j}", rows, cols, vals, 1, "<=", -times)
        else:
            # net >= times when delta = 1, net <= -times when delta = 0 (|net| <= n always)
            big = n + times
            add_triplets(
                model,
                f"{name}.net{j}.ccw",
                np.r_[rows, 0],
                np.r_[cols, delta],
                np.r_[vals, -big],
                1,
                ">=",
                times - big,
            )
            add_triplets(
                model,
                f"{name}.net{j}.cw",
                np.r_[rows, 0],
                np.r_[cols, delta],
                np.r_[vals, -big],
                1,
                "<=",
                -times,
            )
    model.log_call("add_spatial_relation_constraints")
    return StyleEvents(X.index, X.index, times, None)


def add_order(model: FlatModel, name: str, first: StyleEvents, then: StyleEvents) -> None:
    """Every completing event of `first` comes before every starting event of `then`:
    ends_first[a] + (1/K) sum_{b <= a} starts_then[b] <= 1 for each a, K an upper bound on the
    number of start events counted."""
    n = first.ends.shape[0]
    rows, cols, vals = [], [], []
    for a in range(n):
        e = first.ends[a]
        s = then.starts[: a + 1].reshape(-1)  # transitions at or before a
        K = s.size if then.max_starts is None else max(1, min(s.size, then.max_starts))
        rows += [np.full(e.size + s.size, a)]
        cols += [np.r_[e, s]]
        vals += [np.r_[np.ones(e.size), np.full(s.size, 1.0 / K)]]
    add_triplets(
        model, name, np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), n, "<=", 1.0
    )
    model.log_call("add_spatial_relation_constraints")

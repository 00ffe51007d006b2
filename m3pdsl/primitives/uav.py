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
#
# What the verifier (`verify.uav`) calls doing a style: `pass SIDE of O` (2D) is crossing the ray
# from O's centre out through its SIDE face at least `times` times, either way; `circle O` is
# sweeping at least 2 pi times - pi / 2 around O's centre; and `a then b` is that a is first
# complete before b is. The regions are cut so that every such crossing is a region transition
# (`geometry.regions.split_at_ray`, `split_quadrants`), which the rows below count.


@dataclass(frozen=True)
class Progress:
    """A count over the transitions between segments: +1 for each column of `up` that is 1 at a
    transition, -1 for each of `down`. Both are shaped (segments - 1, k); at most one column of
    the two is 1 at any transition."""

    up: np.ndarray
    down: np.ndarray

    @property
    def transitions(self) -> int:
        return self.up.shape[0]


def _progress(up: np.ndarray, down: np.ndarray | None = None) -> Progress:
    up = np.asarray(up).reshape(up.shape[0], -1)
    down = np.zeros((up.shape[0], 0), np.int64) if down is None else np.asarray(down)
    return Progress(up, down.reshape(up.shape[0], -1))


@dataclass(frozen=True)
class StyleEvents:
    """What `add_order` needs of one style. It is surely complete once one of the `done`
    counts reaches `need` (each under its guard: a binary column and the value it must take, or
    None); the verifier may already call it complete once any `start` count exceeds `cap`."""

    done: tuple[tuple[Progress, tuple[int, int] | None], ...]
    need: int
    start: tuple[Progress, ...]
    cap: int
    times: int

    @property
    def transitions(self) -> int:
        return self.done[0][0].transitions


def add_pass(
    model: FlatModel,
    name: str,
    traj: Trajectory,
    main: Sequence[int],
    ends: tuple[Sequence[int], Sequence[int]],
    times: int,
) -> StyleEvents:
    """Pass through the side box `main` between its end boxes, `times` times (either way): the
    paper's side-box rows, which `lower` keeps for 3D (the verifier's gate there is the slab the
    side box lies in). Each box is given as the set of region indices it became (a cut may split
    a box into pieces). Entries and exits alternate and each exit leaves through the other end
    from the entry before it, so `times 2` is two runs through, not two dips in and out."""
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
    if n > 1:
        # over every prefix: no more exits to end 1 than entries from end 0 (nor to end 0 than
        # from end 1), and between no exit more than entries and one entry more than exits
        r, c = np.nonzero(np.tril(np.ones((n, n), bool)))  # row a sums transitions b <= a
        ones = np.ones(r.size)
        for k, (out, into) in enumerate(((out1, into0), (out0, into1))):
            add_triplets(
                model,
                f"{name}.pair{k}",
                np.r_[r, r],
                np.r_[out[c], into[c]],
                np.r_[ones, -ones],
                n,
                "<=",
                0.0,
            )
        rr = np.r_[r, r, r, r]
        cc = np.r_[into0[c], into1[c], out0[c], out1[c]]
        vv = np.r_[ones, ones, -ones, -ones]
        add_triplets(model, f"{name}.alternate_hi", rr, cc, vv, n, "<=", 1.0)
        add_triplets(model, f"{name}.alternate_lo", rr, cc, vv, n, ">=", 0.0)
    model.log_call("add_spatial_relation_constraints")
    entries = _progress(X.index[:, [0, 1]])
    exits = _progress(X.index[:, [2, 3]])
    return StyleEvents(((exits, None),), times, (entries,), times - 1, times)


def add_ray_crossings(
    model: FlatModel,
    name: str,
    traj: Trajectory,
    below: Sequence[int],
    above: Sequence[int],
    across: int,
    margin: float,
    span: float,
) -> VarBlock:
    """Crossings of a 2D ray whose line is `x[across] = const`, given the regions that touch the
    ray from either side of its line (`geometry.regions.ray_sides`): X[a, 0] when the curve goes
    from `below` to `above` between segments a and a+1, X[a, 1] the other way. Each crossing
    leaves the line at least `margin` fast (in control-point steps), so a curve that only
    touches the line and turns back is no crossing, for the MIP as for the verifier; `span`
    bounds any control-point step across the line (the workspace's width)."""
    X = add_crossings(model, f"{name}.X", traj.H, [(below, above), (above, below)])
    n = X.shape[0]
    if n:
        C = traj.C.index
        a = np.arange(n)
        step = (C[a + 1, 1, across], C[a + 1, 0, across])
        for k, sign in ((0, 1.0), (1, -1.0)):
            # sign * (C[a+1, 1] - C[a+1, 0]) >= margin when X[a, k] is 1
            add_triplets(
                model,
                f"{name}.leave{k}",
                np.r_[a, a, a],
                np.r_[step[0], step[1], X.index[:, k]],
                np.r_[np.full(n, sign), np.full(n, -sign), np.full(n, -(margin + span))],
                n,
                ">=",
                -span,
            )
    return X


def add_ray_pass(model: FlatModel, name: str, crossings: VarBlock, times: int) -> StyleEvents:
    """`pass SIDE of O` in 2D: the ray (`add_ray_crossings`) is crossed at least `times` times,
    either way; it is complete at the `times`-th crossing."""
    cols = crossings.index.reshape(-1)
    add_triplets(
        model,
        f"{name}.count",
        np.zeros(cols.size, np.int64),
        cols,
        np.ones(cols.size),
        1,
        ">=",
        times,
    )
    model.log_call("add_spatial_relation_constraints")
    p = _progress(crossings.index)
    return StyleEvents(((p, None),), times, (p,), times - 1, times)


def add_circle_crossings(
    model: FlatModel, name: str, traj: Trajectory, quadrant: np.ndarray
) -> VarBlock:
    """Quarter turns around a centre, given the quadrant (0..3, counter-clockwise) of every
    region after `geometry.regions.split_quadrants` cut them at the centre's axes: X[a, j] when
    the curve crosses ray j (along +x, +y, -x, -y) counter-clockwise between segments a and
    a+1, X[a, 4 + j] clockwise. A jump to the opposite quadrant (only possible over or under the
    obstacle in 3D) is forbidden, as its turning direction is undefined."""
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
    return X


def add_circle(
    model: FlatModel,
    name: str,
    traj: Trajectory,
    quadrant: np.ndarray,
    times: int,
    direction: str | None,
    crossings: VarBlock | None = None,
) -> StyleEvents:
    """Wind `times` times around a centre (`add_circle_crossings`, made here unless given).

    The net number of counter-clockwise crossings of every ray must be at least `times` (or at
    most -`times` for `cw`; with no direction a binary picks one). Four rays a quarter turn
    apart, each crossed net `times` times, are 4 `times` net quarter turns, which force the swept
    angle above 2 pi times - pi / 2, what the verifier asks (at the end of the path, and first
    at the transition where they are reached); below 4 `times` - 1 quarter turns the angle is
    still short of it.
    """
    X = add_circle_crossings(model, name, traj, quadrant) if crossings is None else crossings
    n = X.shape[0]
    delta = None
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
    ccw = _progress(X.index[:, :4], X.index[:, 4:])
    cw = _progress(X.index[:, 4:], X.index[:, :4])
    need, cap = 4 * times, 4 * times - 2
    if direction == "ccw":
        return StyleEvents(((ccw, None),), need, (ccw,), cap, times)
    if direction == "cw":
        return StyleEvents(((cw, None),), need, (cw,), cap, times)
    d = int(delta[0])
    return StyleEvents(((ccw, (d, 1)), (cw, (d, 0))), need, (ccw, cw), cap, times)


def _sum_rows(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(row, column) triplets of one row per transition summing the columns of `p` there."""
    n, k = p.shape
    return np.repeat(np.arange(n), k), p.reshape(-1)


def add_order(
    model: FlatModel,
    name: str,
    first: StyleEvents,
    then: StyleEvents,
    within: VarBlock | None = None,
) -> VarBlock | None:
    """`first then then`: a switch Z (binary, one per transition, Z[a] = 1 from the switch on)
    such that `first` is complete by its transitions before the switch and `then` cannot yet be
    complete by them. With `within` (the switch of the pair before in the same chain) this switch
    comes no earlier than that one. Products with Z are linearised exactly: u' <= u, u' <= 1 - Z
    counts an up-event before the switch, d' >= d - Z every down-event there."""
    n = first.transitions
    if n == 0:
        return None
    Z = model.add_vars(f"{name}.after", n, kind="binary")
    z = Z.index.reshape(-1)
    a = np.arange(n)
    if n > 1:
        add_triplets(
            model,
            f"{name}.monotone",
            np.r_[a[:-1], a[:-1]],
            np.r_[z[:-1], z[1:]],
            np.r_[np.ones(n - 1), -np.ones(n - 1)],
            n - 1,
            "<=",
            0.0,
        )
    if within is not None:
        w = within.index.reshape(-1)
        add_triplets(
            model,
            f"{name}.after_previous",
            np.r_[a, a],
            np.r_[z, w],
            np.r_[np.ones(n), -np.ones(n)],
            n,
            "<=",
            0.0,
        )

    def before(label: str, cols: np.ndarray, kind: str) -> np.ndarray:
        """Per transition, a column equal to (the sum of) `cols` there while Z = 0: bounded above
        by it (`kind` "up", so it can only undercount) or below (`kind` "down")."""
        v = model.add_vars(f"{name}.{label}", n, lb=0.0, ub=1.0).index.reshape(-1)
        r, c = _sum_rows(cols)
        if kind == "up":
            add_triplets(
                model,
                f"{name}.{label}.le",
                np.r_[a, r],
                np.r_[v, c],
                np.r_[np.ones(n), -np.ones(c.size)],
                n,
                "<=",
                0.0,
            )
            add_triplets(
                model,
                f"{name}.{label}.open",
                np.r_[a, a],
                np.r_[v, z],
                np.r_[np.ones(n), np.ones(n)],
                n,
                "<=",
                1.0,
            )
        else:
            add_triplets(
                model,
                f"{name}.{label}.ge",
                np.r_[a, r, a],
                np.r_[v, c, z],
                np.r_[np.ones(n), -np.ones(c.size), np.ones(n)],
                n,
                ">=",
                0.0,
            )
        return v

    for k, (p, guard) in enumerate(first.done):
        up = before(f"done{k}.up", p.up, "up")
        cols, vals = [up], [np.ones(n)]
        if p.down.shape[1]:
            cols.append(before(f"done{k}.down", p.down, "down"))
            vals.append(-np.ones(n))
        rhs = float(first.need)
        if guard is not None:
            big = first.need + n
            col, value = guard
            cols.append(np.array([col]))
            vals.append(np.array([-big if value == 1 else big], float))
            rhs -= big if value == 1 else 0
        cols, vals = np.concatenate(cols), np.concatenate(vals)
        add_triplets(
            model, f"{name}.done{k}", np.zeros(cols.size, np.int64), cols, vals, 1, ">=", rhs
        )
    for k, p in enumerate(then.start):
        # the up-events before the switch may not be dropped (v >= u - Z), the down-events
        # after it count still, which only loosens rows already met at the switch
        v = before(f"wait{k}.up", p.up, "down")
        if not p.down.shape[1]:
            add_triplets(
                model,
                f"{name}.wait{k}",
                np.zeros(n, np.int64),
                v,
                np.ones(n),
                1,
                "<=",
                float(then.cap),
            )
            continue
        rr, cc = np.nonzero(np.tril(np.ones((n, n), bool)))  # row a sums transitions b <= a
        dr, dc = _sum_rows(p.down)
        # down-events at transition b enter every row a >= b
        rows_d = np.concatenate([np.arange(b, n) for b in dr])
        cols_d = np.concatenate([np.full(n - b, col) for b, col in zip(dr, dc, strict=True)])
        add_triplets(
            model,
            f"{name}.wait{k}",
            np.r_[rr, rows_d],
            np.r_[v[cc], cols_d],
            np.r_[np.ones(rr.size), -np.ones(rows_d.size)],
            n,
            "<=",
            float(then.cap),
        )
    model.log_call("add_spatial_relation_constraints")
    return Z

"""Building blocks every primitive shares: bulk sparse rows, region membership, equalities, crossings.

Rows are assembled as COO triplets over the model's global columns and added as one block each,
never one scalar constraint at a time.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from m3pdsl.geometry.regions import Region
from m3pdsl.model import FlatModel, VarBlock


def add_triplets(
    model: FlatModel, name: str, rows, cols, vals, n_rows: int, sense: str, rhs
) -> None:
    """Add `n_rows` rows given as (row, column, value) triplets over global columns."""
    A = sp.csr_matrix(
        (np.asarray(vals, float), (np.asarray(rows, np.int64), np.asarray(cols, np.int64))),
        shape=(n_rows, model.num_vars),
    )
    model.add_rows(name, A, sense, np.broadcast_to(np.asarray(rhs, float), (n_rows,)))


def stack_regions(regions: Sequence[Region]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All regions' half-spaces stacked: (A, b, region index of each row)."""
    A = np.vstack([r.A for r in regions])
    b = np.concatenate([r.b for r in regions])
    which = np.concatenate([np.full(len(r.b), i) for i, r in enumerate(regions)])
    return A, b, which


def tight_big_m(A: np.ndarray, b: np.ndarray, lower, upper) -> np.ndarray:
    """Per row, the largest violation `a.x - b` over the workspace box: the smallest valid big-M."""
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    return np.maximum(A * lo, A * hi).sum(axis=1) - b


def add_assignment(model: FlatModel, name: str, H: VarBlock) -> None:
    """Each row of H (one per point set) picks exactly one region: sum_r H[j, r] = 1."""
    n, R = H.shape
    rows = np.repeat(np.arange(n), R)
    add_triplets(model, name, rows, H.index.reshape(-1), np.ones(n * R), n, "==", 1.0)


def add_membership(
    model: FlatModel,
    name: str,
    points: np.ndarray,
    H: VarBlock,
    regions: Sequence[Region],
    lower,
    upper,
    big_m: float | None = None,
) -> None:
    """Big-M region membership: `A_r p <= b_r + M (1 - H[j, r])` for every point p of group j.

    `points` holds global column indices with shape (groups, points per group, dim); group j is
    assigned by row j of H. With `big_m` None each row gets its own tight M from the workspace
    box, and rows that the whole workspace satisfies are dropped.
    """
    A, b, which = stack_regions(regions)
    M = tight_big_m(A, b, lower, upper) if big_m is None else np.full(len(b), float(big_m))
    keep = M > 1e-9
    A, b, which, M = A[keep], b[keep], which[keep], M[keep]
    groups, per, d = points.shape
    m = len(b)
    # one row per (group, point, half-space)
    g = np.repeat(np.arange(groups), per * m)
    k = np.tile(np.repeat(np.arange(per), m), groups)
    i = np.tile(np.arange(m), groups * per)
    n_rows = g.size
    row_ids = np.arange(n_rows)
    coord_cols = points[g, k][:, :]  # (rows, d)
    rows = np.concatenate([np.repeat(row_ids, d), row_ids])
    cols = np.concatenate([coord_cols.reshape(-1), H.index[g, which[i]]])
    vals = np.concatenate([A[i].reshape(-1), M[i]])
    add_triplets(model, name, rows, cols, vals, n_rows, "<=", b[i] + M[i])


def add_equal(model: FlatModel, name: str, a: np.ndarray, b: np.ndarray) -> None:
    """Columns `a` equal columns `b`, entrywise."""
    a, b = np.asarray(a).reshape(-1), np.asarray(b).reshape(-1)
    n = a.size
    rows = np.concatenate([np.arange(n), np.arange(n)])
    add_triplets(
        model,
        name,
        rows,
        np.concatenate([a, b]),
        np.concatenate([np.ones(n), -np.ones(n)]),
        n,
        "==",
        0.0,
    )


def add_fixed(model: FlatModel, name: str, cols: np.ndarray, value) -> None:
    """Columns equal a constant vector."""
    cols = np.asarray(cols).reshape(-1)
    n = cols.size
    add_triplets(
        model, name, np.arange(n), cols, np.ones(n), n, "==", np.asarray(value, float).reshape(-1)
    )


def add_crossings(
    model: FlatModel,
    name: str,
    H: VarBlock,
    pairs: Sequence[tuple[int | Sequence[int], int | Sequence[int]]],
) -> VarBlock:
    """Crossing indicators X[a, e] = h_P(a) * h_Q(a+1) for each pair e = (P, Q) of region sets,
    where h_P(a) = sum_{p in P} H[a, p] is 1 when segment a lies in a region of P. Linearised as
    the paper's `X <= H_p,a`, `X <= H_q,a+1`, `X >= H_p,a + H_q,a+1 - 1`, which is exact because
    each segment has exactly one region. A set may be a single region index. Returns X, shape
    (segments - 1, pairs)."""
    n = H.shape[0] - 1
    P = len(pairs)
    X = model.add_vars(name, (n, P), lb=0.0, ub=1.0)
    sets = [
        (np.atleast_1d(np.asarray(p, np.int64)), np.atleast_1d(np.asarray(q, np.int64)))
        for p, q in pairs
    ]
    le_from, le_to, ge_both = ([], [], []), ([], [], []), ([], [], [])
    row = 0
    for a in range(n):
        for e, (ps, qs) in enumerate(sets):
            x = X.index[a, e]
            hp, hq = H.index[a, ps], H.index[a + 1, qs]
            for (rows, cols, vals), hcols in ((le_from, hp), (le_to, hq)):
                rows.append(np.full(1 + hcols.size, row))
                cols.append(np.r_[x, hcols])
                vals.append(np.r_[1.0, -np.ones(hcols.size)])
            ge_both[0].append(np.full(1 + hp.size + hq.size, row))
            ge_both[1].append(np.r_[x, hp, hq])
            ge_both[2].append(np.r_[1.0, -np.ones(hp.size + hq.size)])
            row += 1
    for suffix, (rows, cols, vals), sense, rhs in (
        ("le_from", le_from, "<=", 0.0),
        ("le_to", le_to, "<=", 0.0),
        ("ge_both", ge_both, ">=", -1.0),
    ):
        add_triplets(
            model,
            f"{name}.{suffix}",
            np.concatenate(rows),
            np.concatenate(cols),
            np.concatenate(vals),
            row,
            sense,
            rhs,
        )
    return X


def add_hull_membership(
    model: FlatModel,
    name: str,
    points: np.ndarray,
    H: VarBlock,
    regions: Sequence[Region],
) -> VarBlock:
    """Convex-hull ("perspective") membership: each point of group j is split over the regions,
    `p = sum_r y_r` with `A_r y_r <= b_r H[j, r]`; a bounded region forces `y_r = 0` when
    `H[j, r] = 0`. Tighter than big-M, with R copies of every point. Returns the copies Y,
    shaped (groups, regions, points per group, dim)."""
    groups, per, d = points.shape
    R = len(regions)
    Y = model.add_vars(f"{name}.Y", (groups, R, per, d))
    # p - sum_r y_r = 0
    g, k, i = np.meshgrid(np.arange(groups), np.arange(per), np.arange(d), indexing="ij")
    g, k, i = g.reshape(-1), k.reshape(-1), i.reshape(-1)
    n = g.size
    rows = [np.arange(n)] + [np.arange(n)] * R
    cols = [points[g, k, i]] + [Y.index[g, r, k, i] for r in range(R)]
    vals = [np.ones(n)] + [-np.ones(n)] * R
    add_triplets(
        model,
        f"{name}.split",
        np.concatenate(rows),
        np.concatenate(cols),
        np.concatenate(vals),
        n,
        "==",
        0.0,
    )
    # A_r y_r - b_r H[j, r] <= 0, one row per (group, region row, point)
    A, b, which = stack_regions(regions)
    m = len(b)
    gg = np.repeat(np.arange(groups), per * m)
    kk = np.tile(np.repeat(np.arange(per), m), groups)
    ii = np.tile(np.arange(m), groups * per)
    n_rows = gg.size
    row_ids = np.arange(n_rows)
    ycols = Y.index[gg, which[ii], kk]  # (rows, d)
    add_triplets(
        model,
        f"{name}.member",
        np.concatenate([np.repeat(row_ids, d), row_ids]),
        np.concatenate([ycols.reshape(-1), H.index[gg, which[ii]]]),
        np.concatenate([A[ii].reshape(-1), -b[ii]]),
        n_rows,
        "<=",
        0.0,
    )
    return Y

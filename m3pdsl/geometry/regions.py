"""Convex safe regions: IRIS through Drake, seeded deterministically, plus free-space cells.

`safe_regions` grows IRIS regions (`pydrake.geometry.optimization.Iris`, obstacles as convex
sets, the workspace box as domain) from the mission's own points first, then from the centres of
an exact cell decomposition of the free space (for box obstacles these cells cover it with few
convex pieces), then from seeded random samples, skipping seeds an earlier region already holds.
The same inputs give the same regions.

`box_cover` is the exact alternative for worlds of axis-aligned boxes: boxes whose union is the
free space, found on the grid the box faces cut (no IRIS, well under a second at 128 boxes).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from m3pdsl.geometry.shapes import ConvexShape, box, overlap_depth

_MARGIN = 1e-6


class OutOfTime(RuntimeError):
    """A geometric step stopped at the caller's deadline (the solve's time limit)."""


@dataclass(frozen=True)
class Region:
    """`{x : A x <= b}`, with a label saying where it came from (`iris:3`, `side:lower:left`)."""

    A: np.ndarray
    b: np.ndarray
    label: str

    @property
    def dim(self) -> int:
        return self.A.shape[1]

    def contains(self, p, tol: float = 1e-9) -> bool:
        return bool(np.all(self.A @ np.asarray(p, float) <= self.b + tol))

    def chebyshev_center(self) -> tuple[np.ndarray, float]:
        """The centre and radius of the largest ball inside (an LP: Drake's, about five times
        faster than scipy's for these sizes; scipy's where Drake cannot take the region), and a
        negative radius for an empty region."""
        norms = np.linalg.norm(self.A, axis=1)
        if np.all(np.isfinite(self.b)) and np.all(norms > 0):
            from pydrake.geometry.optimization import HPolyhedron

            try:
                c = np.asarray(HPolyhedron(self.A, self.b).ChebyshevCenter(), float)
            except RuntimeError:  # infeasible (or unbounded): Drake's LP reports it so
                return self._chebyshev_scipy(norms)
            return c, float(np.min((self.b - self.A @ c) / norms))
        return self._chebyshev_scipy(norms)

    def _chebyshev_scipy(self, norms: np.ndarray) -> tuple[np.ndarray, float]:
        from scipy.optimize import linprog

        d = self.dim
        c = np.zeros(d + 1)
        c[-1] = -1.0
        res = linprog(
            c,
            A_ub=np.column_stack([self.A, norms]),
            b_ub=self.b,
            bounds=[(None, None)] * d + [(0, None)],
        )
        if res.status != 0:
            return np.full(d, np.nan), -1.0
        return res.x[:d], float(res.x[-1])


def _to_drake(shape: ConvexShape):
    from pydrake.geometry.optimization import HPolyhedron, VPolytope

    return VPolytope(HPolyhedron(shape.A, shape.b))


def free_cells(
    lower, upper, obstacles: list[ConvexShape], deadline: float | None = None
) -> list[np.ndarray]:
    """Centres of the grid cells cut by every obstacle's bounding coordinates that are obstacle-free.

    For axis-aligned boxes each free cell lies wholly in free space; for polygons the centres are
    still good seeds.
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    d = lower.size
    cuts = []
    for i in range(d):
        c = {lower[i], upper[i]}
        for o in obstacles:
            lo, hi = o.bounds()
            c.update(x for x in (lo[i], hi[i]) if lower[i] < x < upper[i])
        cuts.append(np.array(sorted(c)))
    mids = [0.5 * (c[:-1] + c[1:]) for c in cuts]
    total = int(np.prod([len(m) for m in mids]))
    if total > MAX_SEED_CELLS:
        # a world of many obstacles in 3D cuts hundreds of millions of cells: seeds from an
        # evenly thinned grid of at most MAX_SEED_CELLS (the regions need far fewer seeds)
        keep = (MAX_SEED_CELLS / total) ** (1.0 / d)
        mids = [
            m[np.unique(np.linspace(0, len(m) - 1, max(1, int(len(m) * keep))).round().astype(int))]
            for m in mids
        ]
    grid = np.array(np.meshgrid(*mids, indexing="ij")).reshape(d, -1).T
    return list(grid[~inside_any(obstacles, grid, _MARGIN, deadline=deadline)])


MAX_SEED_CELLS = 1_000_000
"""The most grid cells `free_cells` tests as seeds (2D worlds of up to 500 obstacles stay under
it whole)."""


def inside_any(
    shapes_: list,
    points: np.ndarray,
    tol: float,
    chunk: int = 65536,
    deadline: float | None = None,
) -> np.ndarray:
    """Per row of `points`, whether it lies in any of `shapes_` (each `A x <= b + tol`): one
    product per shape over chunks of points, not a Python loop over points and shapes."""
    points = np.atleast_2d(np.asarray(points, float))
    out = np.zeros(len(points), bool)
    for lo in range(0, len(points), chunk):
        if deadline is not None and time.perf_counter() > deadline:
            raise OutOfTime("the time limit ran out while placing the seeds of the safe regions")
        block = points[lo : lo + chunk]
        hit = out[lo : lo + chunk]
        for sh in shapes_:
            rest = np.flatnonzero(~hit)
            if rest.size == 0:
                break
            hit[rest] = _inside(sh.A, sh.b + tol, block[rest])
    return out


def _inside(A: np.ndarray, b: np.ndarray, points: np.ndarray) -> np.ndarray:
    """`A x <= b` for every row x of `points`: one matrix-vector product per half-space (a
    product with the few columns of `A` at once is several times slower in numpy)."""
    ok = np.ones(len(points), bool)
    for a_k, b_k in zip(A, b, strict=True):
        ok &= points @ a_k <= b_k
    return ok


def safe_regions(
    lower,
    upper,
    obstacles: list[ConvexShape],
    seeds: list,
    max_regions: int | None = None,
    rng_seed: int = 0,
    samples: int = 200,
    deadline: float | None = None,
) -> list[Region]:
    """IRIS regions from `seeds` (mission points, in order), then free cells, then random samples.

    A seed already inside a region, or inside an obstacle, is skipped. With `max_regions` None
    every cell and sample seed is tried, so the regions cover the free space as IRIS can.
    With `deadline` (a `time.perf_counter()` value) growing stops with `OutOfTime` once it has
    passed.
    """
    from pydrake.geometry.optimization import HPolyhedron, Iris, IrisOptions

    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    domain = HPolyhedron.MakeBox(lower, upper)
    drake_obstacles = [_to_drake(o) for o in obstacles]
    options = IrisOptions()
    options.random_seed = rng_seed
    options.require_sample_point_is_contained = True  # else a region may leave out its own seed

    rng = np.random.default_rng(rng_seed)
    random_seeds = rng.uniform(lower, upper, size=(samples, lower.size))
    candidates = (
        [np.asarray(s, float) for s in seeds]
        + free_cells(lower, upper, obstacles, deadline=deadline)
        + list(random_seeds)
    )

    pts = np.asarray(candidates, float).reshape(-1, lower.size)
    # a candidate outside the workspace or in an obstacle is never a seed; one inside a region
    # grown before it is skipped (marked as each region is added)
    skip = np.any(pts < lower, axis=1) | np.any(pts > upper, axis=1)
    skip |= inside_any(obstacles, pts, _MARGIN, deadline=deadline)
    regions: list[Region] = []
    for i in range(len(pts)):
        if max_regions is not None and len(regions) >= max_regions:
            break
        if skip[i]:
            continue
        if deadline is not None and time.perf_counter() > deadline:
            raise OutOfTime(
                f"the time limit ran out while growing safe regions ({len(regions)} grown"
                + (f" of {max_regions})" if max_regions is not None else ")")
            )
        hp = Iris(drake_obstacles, pts[i], domain, options)
        region = Region(np.asarray(hp.A()), np.asarray(hp.b()), f"iris:{len(regions)}")
        regions.append(region)
        rest = i + 1 + np.flatnonzero(~skip[i + 1 :])
        skip[rest] = _inside(region.A, region.b - _MARGIN, pts[rest])
    return regions


def box_region(lower, upper, label: str) -> Region:
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    d = lo.size
    eye = np.eye(d)
    return Region(np.vstack([eye, -eye]), np.concatenate([hi, -lo]), label)


def _compressed_grid(lower, upper, boxes: list[ConvexShape], tol: float):
    """The cuts along each axis (every box's clipped bounds and the walls, those closer than
    `tol` merged) and the grid of cells between them, True where a cell is free."""
    d = lower.size
    los, his = [], []
    for o in boxes:
        lo, hi = o.bounds()
        lo, hi = np.maximum(lo, lower), np.minimum(hi, upper)
        if np.all(hi > lo):
            los.append(lo)
            his.append(hi)
    los = np.reshape(los, (-1, d))
    his = np.reshape(his, (-1, d))
    cuts, lo_i, hi_i = [], [], []
    for i in range(d):
        c = np.unique(np.concatenate([[lower[i], upper[i]], los[:, i], his[:, i]]))
        keep = np.r_[True, np.diff(c) > tol]  # a sliver between almost equal cuts is no room
        keep[-1] = True
        c = c[keep]
        if len(c) > 2 and c[-1] - c[-2] <= tol:
            c = np.delete(c, -2)
        cuts.append(c)
        # each bound to its nearest cut (a merged one moves by tol at most)
        lo_i.append(np.abs(los[:, i, None] - c).argmin(axis=1))
        hi_i.append(np.abs(his[:, i, None] - c).argmin(axis=1))
    free = np.ones(tuple(len(c) - 1 for c in cuts), bool)
    for k in range(len(los)):
        free[tuple(slice(lo_i[i][k], hi_i[i][k]) for i in range(d))] = False
    return cuts, free


MAX_COVER_CELLS = 5_000_000
"""The most cells `box_cover`'s grid may have: its prefix sums take 8 bytes a cell, its masks and
scores some 20 more (about 140 MB at the cap); 1,000 boxes in 2D are at most 4 million cells, but
in 3D 200 boxes can already cut 64 million."""


def cover_cells(lower, upper, boxes: list[ConvexShape]) -> int:
    """How many cells `box_cover`'s grid has at most: the product over the axes of the distinct
    box bounds strictly inside the workspace, plus one (merging cuts within `tol` only lowers it)."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    total = 1
    for i in range(lower.size):
        inner = {
            float(x)
            for o in boxes
            for x in (o.bounds()[0][i], o.bounds()[1][i])
            if lower[i] < x < upper[i]
        }
        total *= len(inner) + 1
    return total


def box_cover(
    lower,
    upper,
    boxes: list[ConvexShape],
    prune: bool = True,
    label: str = "cover",
    tol: float = 1e-9,
    deadline: float | None = None,
) -> list[Region]:
    """Boxes whose union is exactly the free space of a world of axis-aligned box obstacles
    (`shapes.is_axis_box`; parts outside the workspace are clipped, touching and overlapping
    boxes are fine).

    The box faces cut the workspace into a grid of cells, each inside an obstacle or free
    (`free_cells`' coordinate compression). Free cells are taken in the order of their free
    extent (the product of the lengths of the free runs through them along each axis, largest
    first); each one not yet covered seeds a box that grows, one cell at a time and in turn in
    every direction, while all its cells are free (an O(1) test on prefix sums), and then covers
    its cells. Boxes overlap where they grow over covered cells, so neighbours share a face or
    more. With `prune` a box whose every cell another box also covers is dropped (smallest
    first). The cover is complete by construction: its size is set by the geometry. Cuts closer
    than `tol` times the workspace's size are merged (boxes that meet up to rounding leave no
    sliver between them; a region may reach that far into an obstacle). Each box is a `Region`
    labelled `{label}:k`. The grid may hold at most `MAX_COVER_CELLS` cells (`cover_cells`:
    else ValueError); with `deadline` (a `time.perf_counter()` value) the growing stops with
    `OutOfTime` once it has passed."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    d = lower.size
    cells = cover_cells(lower, upper, boxes)
    if cells > MAX_COVER_CELLS:
        raise ValueError(
            f"the exact cover's grid would have {cells:.3g} cells, over {MAX_COVER_CELLS:.3g}"
        )
    cuts, free = _compressed_grid(lower, upper, boxes, tol * float(np.max(upper - lower)))
    shape = free.shape
    if not free.any():
        return []
    # prefix sums of blocked cells: P[j] = blocked cells with every index below j
    P = np.zeros(tuple(n + 1 for n in shape), np.int64)
    sums = (~free).astype(np.int64)
    for i in range(d):
        sums = sums.cumsum(axis=i)
    P[(slice(1, None),) * d] = sums
    corners = [
        (tuple(bool(bit >> i & 1) for i in range(d)), (-1) ** (d - bin(bit).count("1")))
        for bit in range(2**d)
    ]

    def blocked(a, b) -> int:  # blocked cells in the half-open cell box [a, b)
        return sum(
            s * P[tuple(b[i] if hi else a[i] for i, hi in enumerate(pick))] for pick, s in corners
        )

    # the seed order: the largest free extent first
    widths = [np.diff(c) for c in cuts]
    score = np.ones(shape)
    for i in range(d):
        score = score * _free_runs(free, widths[i], i)
    order = np.argsort(-score, axis=None, kind="stable")
    covered = ~free
    cover: list[tuple[list[int], list[int]]] = []
    flat_covered = covered.reshape(-1)
    for step, flat in enumerate(order):
        if flat_covered[flat]:
            continue
        if deadline is not None and step % 64 == 0 and time.perf_counter() > deadline:
            raise OutOfTime(
                f"the time limit ran out while covering the free space ({len(cover)} boxes so far)"
            )
        a = list(np.unravel_index(flat, shape))
        b = [x + 1 for x in a]
        growing = [True] * (2 * d)
        while any(growing):
            for k in range(2 * d):
                if not growing[k]:
                    continue
                i, up = divmod(k, 2)
                na, nb = a.copy(), b.copy()
                if up:
                    if b[i] == shape[i]:
                        growing[k] = False
                        continue
                    na[i], nb[i] = b[i], b[i] + 1
                else:
                    if a[i] == 0:
                        growing[k] = False
                        continue
                    na[i], nb[i] = a[i] - 1, a[i]
                if blocked(na, nb):
                    growing[k] = False
                elif up:
                    b[i] += 1
                else:
                    a[i] -= 1
        covered[tuple(slice(a[i], b[i]) for i in range(d))] = True
        cover.append((a, b))
    if prune:
        count = np.zeros(shape, np.int64)
        for a, b in cover:
            count[tuple(slice(a[i], b[i]) for i in range(d))] += 1
        size = [np.prod([cuts[i][b[i]] - cuts[i][a[i]] for i in range(d)]) for a, b in cover]
        kept = [True] * len(cover)
        for j in np.argsort(size, kind="stable"):
            sl = tuple(slice(cover[j][0][i], cover[j][1][i]) for i in range(d))
            if count[sl].min() >= 2:
                count[sl] -= 1
                kept[j] = False
        cover = [c for c, k in zip(cover, kept, strict=True) if k]
    return [
        box_region(
            [cuts[i][a[i]] for i in range(d)], [cuts[i][b[i]] for i in range(d)], f"{label}:{k}"
        )
        for k, (a, b) in enumerate(cover)
    ]


def _free_runs(free: np.ndarray, width: np.ndarray, axis: int) -> np.ndarray:
    """For every cell, the length (in workspace units, `width` the cells' widths along `axis`)
    of the run of free cells along `axis` through it (0 for a blocked cell)."""
    f = np.moveaxis(free, axis, -1)
    w = np.broadcast_to(width, f.shape) * f
    # a run's id: blocked cells end runs; the run length is the sum of widths over the run
    start = np.concatenate([np.ones((*f.shape[:-1], 1), bool), f[..., 1:] & ~f[..., :-1]], -1)
    run_id = np.cumsum(start | ~f, axis=-1)
    lines = np.arange(int(np.prod(f.shape[:-1]))).reshape((*f.shape[:-1], 1))
    key = (lines * (f.shape[-1] + 1) + run_id).reshape(-1)
    totals = np.bincount(key, weights=w.reshape(-1))
    out = totals[key].reshape(f.shape) * f
    return np.moveaxis(out, -1, axis)


# side -> (axis, +1 beyond the upper face / -1 beyond the lower face); 2D uses x and y only.
_SIDE_AXES_2D = {"left": (0, -1), "right": (0, 1), "below": (1, -1), "above": (1, 1)}
_SIDE_AXES_3D = {
    "left": (0, -1),
    "right": (0, 1),
    "front": (1, -1),
    "back": (1, 1),
    "below": (2, -1),
    "above": (2, 1),
}


@dataclass(frozen=True)
class SideBoxes:
    """The paper's `augment_iris_regions` for one `pass SIDE of OBSTACLE`: a box along the side
    (`main`) and one at each end of it (`ends`), overlapping `main` so a path can run through."""

    main: Region
    ends: tuple[Region, Region]


def _clear(lo, hi, obstacles: list[ConvexShape], own: ConvexShape) -> bool:
    """Whether the box [lo, hi] keeps out of every obstacle but `own` (touching is fine)."""
    probe = box(lo, hi)
    return not any(o is not own and overlap_depth(probe, o) > 1e-9 for o in obstacles)


def side_boxes(
    obstacle: ConvexShape,
    side: str,
    name: str,
    lower,
    upper,
    width: float,
    obstacles: list[ConvexShape],
) -> SideBoxes | str:
    """Side boxes of `obstacle` for passing it on `side`, or the reason there is no room."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    d = lower.size
    axes = _SIDE_AXES_2D if d == 2 else _SIDE_AXES_3D
    axis, sign = axes[side]
    through = 1 if axis == 0 else 0  # the direction a pass runs along the side
    olo, ohi = obstacle.bounds()
    lo, hi = olo.copy(), ohi.copy()
    if sign < 0:
        lo[axis], hi[axis] = olo[axis] - width, olo[axis]
    else:
        lo[axis], hi[axis] = ohi[axis], ohi[axis] + width
    if lo[axis] < lower[axis] - 1e-9 or hi[axis] > upper[axis] + 1e-9:
        room = (olo[axis] - lower[axis]) if sign < 0 else (upper[axis] - ohi[axis])
        return (
            f"no room to pass {side} of `{name}`: it leaves {max(room, 0):.3g} to the workspace "
            f"wall, the side box needs {width:g}"
        )
    ends = []
    for a, b in (
        (olo[through] - width, olo[through] + width),
        (ohi[through] - width, ohi[through] + width),
    ):
        elo, ehi = lo.copy(), hi.copy()
        elo[through], ehi[through] = max(a, lower[through]), min(b, upper[through])
        if ehi[through] - elo[through] < width * 0.5:
            return f"no room to pass {side} of `{name}`: it touches the workspace wall"
        ends.append((elo, ehi))
    for blo, bhi in [(lo, hi), *ends]:
        if not _clear(blo, bhi, obstacles, obstacle):
            return f"no room to pass {side} of `{name}`: another obstacle blocks that side"
    label = f"side:{name}:{side}"
    return SideBoxes(
        box_region(lo, hi, label),
        (box_region(*ends[0], f"{label}:end0"), box_region(*ends[1], f"{label}:end1")),
    )


def ring_boxes(
    obstacle: ConvexShape, name: str, lower, upper, width: float, obstacles: list[ConvexShape]
) -> tuple[Region, Region, Region, Region] | str:
    """Four boxes around an obstacle in the xy-plane (below, right, above, left: counter-clockwise),
    overlapping at the corners, for `circle`; or the reason there is no room."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    olo, ohi = obstacle.bounds()
    w = width
    x0, y0, x1, y1 = olo[0], olo[1], ohi[0], ohi[1]
    if (
        x0 - w < lower[0] - 1e-9
        or x1 + w > upper[0] + 1e-9
        or y0 - w < lower[1] - 1e-9
        or y1 + w > upper[1] + 1e-9
    ):
        return f"no room to circle `{name}`: it lies closer than {w:g} to the workspace wall"
    rest_lo, rest_hi = olo[2:], ohi[2:]
    rects = {
        "below": ((x0 - w, y0 - w), (x1 + w, y0)),
        "right": ((x1, y0 - w), (x1 + w, y1 + w)),
        "above": ((x0 - w, y1), (x1 + w, y1 + w)),
        "left": ((x0 - w, y0 - w), (x0, y1 + w)),
    }
    out = []
    for side, (lo2, hi2) in rects.items():
        lo = np.concatenate([lo2, rest_lo])
        hi = np.concatenate([hi2, rest_hi])
        if not _clear(lo, hi, obstacles, obstacle):
            return f"no room to circle `{name}`: another obstacle blocks its {side} side"
        out.append(box_region(lo, hi, f"ring:{name}:{side}"))
    return tuple(out)


def regions_overlap(a: Region, b: Region, margin: float = 1e-7) -> bool:
    """Whether two regions share a point (with `margin` slack in every row): one small LP."""
    from scipy.optimize import linprog

    A = np.vstack([a.A, b.A])
    rhs = np.concatenate([a.b, b.b]) - margin
    res = linprog(np.zeros(a.dim), A_ub=A, b_ub=rhs, bounds=[(None, None)] * a.dim, method="highs")
    return res.status == 0


def region_vertices(region: Region) -> np.ndarray:
    """The vertices of a bounded, full-dimensional region (qhull, from its Chebyshev centre)."""
    from scipy.spatial import HalfspaceIntersection

    centre, radius = region.chebyshev_center()
    if not radius > 0:
        raise ValueError(f"region {region.label} has no interior")
    hs = HalfspaceIntersection(np.column_stack([region.A, -region.b]), centre)
    return np.unique(np.round(hs.intersections, 12), axis=0)


def adjacency(regions: list[Region], tol: float = 1e-9) -> np.ndarray:
    """Which regions share a point (touching counts, as in `components`): a symmetric boolean
    matrix with a true diagonal.

    Separating-axis tests over the regions' own facet normals, from their vertices, decide most
    pairs at once; in 2D they are exact, and so they are for two axis-aligned boxes. Another 3D
    pair no facet normal separates may still be separated by an edge-edge axis, so it gets the
    exact LP (`regions_overlap`)."""
    n = len(regions)
    if n == 0:
        return np.zeros((0, 0), bool)
    verts = [region_vertices(r) for r in regions]
    starts = np.r_[0, np.cumsum([len(v) for v in verts])[:-1]]
    V = np.vstack(verts)
    apart = np.zeros((n, n), bool)
    for i, r in enumerate(regions):
        # the lowest value of each of region i's facet rows over every other region's vertices
        low = np.minimum.reduceat(r.A @ V.T - r.b[:, None], starts, axis=1)
        apart[i] = (low > tol).any(axis=0)
    apart |= apart.T
    touch = ~apart
    np.fill_diagonal(touch, True)
    if regions[0].dim > 2:
        # two boxes (every row on an axis) are apart exactly when an axis separates them
        boxy = np.array([bool(np.all(np.count_nonzero(r.A, axis=1) == 1)) for r in regions])
        for i, j in np.argwhere(np.triu(touch, 1)):
            if boxy[i] and boxy[j]:
                continue
            if not regions_overlap(regions[i], regions[j], margin=-tol):
                touch[i, j] = touch[j, i] = False
    return touch


def components(regions: list[Region]) -> list[int]:
    """Connected components of the graph of regions that share a point (touching counts: a curve
    can pass from one to the other at a common boundary point, as it does between the pieces
    `split_quadrants` cuts): the component index of every region."""
    from scipy.sparse.csgraph import connected_components

    if not regions:
        return []
    _, labels = connected_components(adjacency(regions), directed=False)
    return labels.tolist()


def turning_centre(obstacle: ConvexShape) -> np.ndarray:
    """The point in the xy-plane that `circle` turns around: the mean of the obstacle's vertices.
    The formulation's quadrants and the verifier's winding angle both use it."""
    return np.asarray(obstacle.vertices, float).mean(axis=0)[:2]


@dataclass(frozen=True)
class Quadrants:
    """Regions cut so that each lies in one closed quadrant around `centre` (xy-plane).

    `quadrant[i]` is the quadrant of region i (0: x >= cx, y >= cy; then counter-clockwise);
    `parent[i]` the index, in the list before the cut, of the region it was cut from.
    """

    regions: list[Region]
    quadrant: np.ndarray
    parent: np.ndarray
    centre: np.ndarray


_QUADRANT_SIGNS = ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))


def split_quadrants(regions: list[Region], centre, min_radius: float = 1e-6) -> Quadrants:
    """Cut every region that straddles the lines x = cx or y = cy through `centre` into its
    full-dimensional quadrant pieces. A curve that stays in its segments' regions can then only
    cross one of the four rays from the centre where one segment's region is in one quadrant and
    the next segment's in the neighbouring one: crossings of the rays become region transitions,
    which is what makes `circle` count turns exactly."""
    c = np.asarray(centre, float)[:2]
    out: list[Region] = []
    quadrant: list[int] = []
    parent: list[int] = []
    for i, r in enumerate(regions):
        pieces = []
        for q, (sx, sy) in enumerate(_QUADRANT_SIGNS):
            cut = np.zeros((2, r.dim))
            cut[0, 0], cut[1, 1] = -sx, -sy
            piece = Region(
                np.vstack([r.A, cut]), np.concatenate([r.b, [-sx * c[0], -sy * c[1]]]), r.label
            )
            if piece.chebyshev_center()[1] > min_radius:
                pieces.append((q, piece))
        if len(pieces) == 1:
            pieces = [(pieces[0][0], r)]
        for q, piece in pieces:
            label = r.label if len(pieces) == 1 else f"{r.label}|q{q}"
            out.append(Region(piece.A, piece.b, label))
            quadrant.append(q)
            parent.append(i)
    return Quadrants(out, np.asarray(quadrant, np.int64), np.asarray(parent, np.int64), c)


@dataclass(frozen=True)
class Ray:
    """The ray `pass SIDE of O` is counted on in 2D (`verify.uav`): from O's centre (the mean of
    its vertices) along `axis` toward `sign`, from where it leaves O (`face`, a distance from the
    centre) to the workspace wall. It lies on the line `x[across] = centre[across]`."""

    centre: np.ndarray
    axis: int
    sign: int
    face: float

    @property
    def across(self) -> int:
        return 1 - self.axis

    @property
    def value(self) -> float:
        return float(self.centre[self.across])


def side_ray(obstacle: ConvexShape, side: str) -> Ray:
    axis, sign = _SIDE_AXES_2D[side]
    c = np.asarray(obstacle.vertices, float).mean(axis=0)
    e = np.zeros(2)
    e[axis] = sign
    ae = obstacle.A @ e
    out = ae > 0
    face = float(np.min((obstacle.b[out] - obstacle.A[out] @ c) / ae[out]))
    return Ray(c, axis, sign, face)


def _on_line(region: Region, ray: Ray, tol: float) -> tuple[float, float, float] | None:
    """Where a 2D region meets the ray's line: (lowest, highest signed offset of its vertices
    from the line, position along the ray of the middle of the common part), or None when the
    region keeps off the line."""
    V = region_vertices(region)
    d = V[:, ray.across] - ray.value
    along = ray.sign * (V[:, ray.axis] - ray.centre[ray.axis])
    lo, hi = float(d.min()), float(d.max())
    if lo > tol or hi < -tol:
        return None
    on = list(along[np.abs(d) <= tol])
    neg, pos = np.flatnonzero(d < -tol), np.flatnonzero(d > tol)
    for i in neg:
        t = d[i] / (d[i] - d[pos])
        on.extend(along[i] + t * (along[pos] - along[i]))
    return lo, hi, 0.5 * (min(on) + max(on))


@dataclass(frozen=True)
class RayCut:
    """Regions after `split_at_ray`; `parent[i]` is the index, before the cut, of region i."""

    regions: list[Region]
    parent: np.ndarray


def split_at_ray(
    regions: list[Region], ray: Ray, min_radius: float = 1e-6, tol: float = 1e-9
) -> RayCut:
    """Cut every 2D region that straddles the ray's line where the ray runs (beyond the obstacle
    on its side) into its two full-dimensional halves. A curve that stays in its segments'
    regions can then cross the ray only where one segment's region lies on one side of the line
    and the next segment's on the other: ray crossings become region transitions (`ray_sides`).
    A region meets the line on one side of a convex obstacle only, so the regions that meet it
    on the other side are left whole. A half thinner than `min_radius` is dropped."""
    out: list[Region] = []
    parent: list[int] = []
    for i, r in enumerate(regions):
        pieces = [r]
        met = _on_line(r, ray, tol)
        if met is not None and met[0] < -tol and met[1] > tol and met[2] > 0:
            halves = []
            for s in (1.0, -1.0):  # x[across] <= value, then >= value
                row = np.zeros((1, r.dim))
                row[0, ray.across] = s
                halves.append(
                    Region(
                        np.vstack([r.A, row]), np.r_[r.b, s * ray.value], f"{r.label}|{'<>'[s < 0]}"
                    )
                )
            # a sliver half is dropped, not kept inside its whole region: the curve could cross
            # the ray in it uncounted
            pieces = [h for h in halves if h.chebyshev_center()[1] > min_radius] or [r]
        out.extend(pieces)
        parent.extend([i] * len(pieces))
    return RayCut(out, np.asarray(parent, np.int64))


def ray_sides(regions: list[Region], ray: Ray, tol: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """The regions that touch the ray from below its line (`x[across] <= value`) and from above
    it, after `split_at_ray`: a curve crosses the ray exactly where it goes from a region of one
    set into one of the other (they share a point only on the ray)."""
    below, above = [], []
    for i, r in enumerate(regions):
        met = _on_line(r, ray, tol)
        if met is None or met[2] <= 0:
            continue
        lo, hi, _ = met
        if hi <= tol:
            below.append(i)
        elif lo >= -tol:
            above.append(i)
    return np.asarray(below, np.int64), np.asarray(above, np.int64)

"""Convex safe regions: IRIS through Drake, seeded deterministically, plus free-space cells.

`safe_regions` grows IRIS regions (`pydrake.geometry.optimization.Iris`, obstacles as convex
sets, the workspace box as domain) from the mission's own points first, then from the centres of
an exact cell decomposition of the free space (for box obstacles these cells cover it with few
convex pieces), then from seeded random samples, skipping seeds an earlier region already holds.
The same inputs give the same regions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from m3pdsl.geometry.shapes import ConvexShape

_MARGIN = 1e-6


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
        """The centre and radius of the largest ball inside (an LP)."""
        from scipy.optimize import linprog

        norms = np.linalg.norm(self.A, axis=1)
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


def free_cells(lower, upper, obstacles: list[ConvexShape]) -> list[np.ndarray]:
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
    grid = np.array(np.meshgrid(*mids, indexing="ij")).reshape(d, -1).T
    return [p for p in grid if not any(o.contains(p, tol=_MARGIN) for o in obstacles)]


def safe_regions(
    lower,
    upper,
    obstacles: list[ConvexShape],
    seeds: list,
    max_regions: int | None = None,
    rng_seed: int = 0,
    samples: int = 200,
) -> list[Region]:
    """IRIS regions from `seeds` (mission points, in order), then free cells, then random samples.

    A seed already inside a region, or inside an obstacle, is skipped. With `max_regions` None
    every cell and sample seed is tried, so the regions cover the free space as IRIS can.
    """
    from pydrake.geometry.optimization import HPolyhedron, Iris, IrisOptions

    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    domain = HPolyhedron.MakeBox(lower, upper)
    drake_obstacles = [_to_drake(o) for o in obstacles]
    options = IrisOptions()
    options.random_seed = rng_seed

    rng = np.random.default_rng(rng_seed)
    random_seeds = rng.uniform(lower, upper, size=(samples, lower.size))
    candidates = (
        [np.asarray(s, float) for s in seeds]
        + free_cells(lower, upper, obstacles)
        + list(random_seeds)
    )

    regions: list[Region] = []
    for p in candidates:
        if max_regions is not None and len(regions) >= max_regions:
            break
        if np.any(p < lower) or np.any(p > upper):
            continue
        if any(o.contains(p, tol=_MARGIN) for o in obstacles):
            continue
        if any(r.contains(p, tol=-_MARGIN) for r in regions):
            continue
        hp = Iris(drake_obstacles, p, domain, options)
        regions.append(Region(np.asarray(hp.A()), np.asarray(hp.b()), f"iris:{len(regions)}"))
    return regions

"""Convex shapes and IRIS safe regions against plain geometry (sampling), not against themselves."""

from __future__ import annotations

import numpy as np
import pytest

from m3pdsl.geometry import shapes
from m3pdsl.geometry.regions import free_cells, safe_regions


@pytest.mark.parametrize(
    ("verts", "problem"),
    [
        ([(0, 0), (1, 0), (0, 1)], None),
        ([(0, 0), (0, 1), (1, 0)], None),  # clockwise is fine
        ([(0, 0), (2, 0), (2, 2), (1, 0.5), (0, 2)], "not convex"),
        ([(0, 0), (1, 1), (1, 0), (0, 1)], "not convex"),  # bow tie
        ([(0, 0), (1, 1), (2, 2)], "collinear"),
        ([(0, 0), (1, 0), (1, 0), (0, 1)], "coincide"),
        ([(0, 0), (1, 0)], "at least 3"),
        # a pentagram: every turn goes the same way but the edges wind twice
        ([(np.cos(a), np.sin(a)) for a in np.arange(5) * 4 * np.pi / 5], "not simple"),
    ],
)
def test_polygon_problem(verts, problem):
    found = shapes.polygon_problem(verts)
    if problem is None:
        assert found is None
    else:
        assert found is not None and problem in found


def test_polygon_halfspaces_match_sampling():
    verts = [(0, 0), (2, 0), (3, 1), (1, 2)]
    poly = shapes.polygon(verts[::-1])  # orientation does not matter
    from matplotlib.path import Path

    path = Path(verts)
    pts = np.random.default_rng(0).uniform(-1, 4, (2000, 2))
    inside = path.contains_points(pts)
    ours = np.array([poly.contains(p) for p in pts])
    assert np.mean(inside == ours) > 0.999


def test_overlap_and_distance():
    a = shapes.box([0, 0], [1, 1])
    assert shapes.overlap_depth(a, shapes.box([0.5, 0.5], [2, 2])) > 0
    assert shapes.overlap_depth(a, shapes.box([1.5, 0], [2, 1])) < 0
    assert shapes.overlap_depth(a, shapes.polygon([(1.2, 0), (2, 0), (1.2, 2)])) < 0
    assert shapes.distance_to_point(a, (3, 1)) == pytest.approx(2.0)
    assert shapes.distance_to_point(a, (0.5, 0.5)) == 0.0


OBSTACLES = [
    shapes.box([0.6, -1.8], [1.4, -0.8]),
    shapes.box([-0.5, -0.4], [0.5, 0.5]),
    shapes.polygon([(-2, 1), (-1, 1), (-1.5, 2)]),
]


def test_free_cells_avoid_obstacles():
    cells = free_cells([-3, -3], [3, 3], OBSTACLES)
    assert cells
    assert not any(o.contains(c) for c in cells for o in OBSTACLES)


def test_safe_regions_are_collision_free_contain_seeds_and_are_deterministic():
    seeds = [(2.2, -2.2), (-1.2, 1.8)]
    regions = safe_regions([-3, -3], [3, 3], OBSTACLES, seeds, max_regions=12)
    assert 2 <= len(regions) <= 12
    assert regions[0].contains(seeds[0]) and regions[1].contains(seeds[1])
    rng = np.random.default_rng(3)
    for r in regions:
        # rejection-sample points of the region: none may be inside an obstacle's interior
        pts = rng.uniform(-3, 3, (3000, 2))
        pts = pts[np.all(pts @ r.A.T <= r.b, axis=1)]
        for o in OBSTACLES:
            assert not any(o.contains_strictly(p, margin=1e-6) for p in pts), r.label
        center, radius = r.chebyshev_center()
        assert radius > 0 and r.contains(center)
    again = safe_regions([-3, -3], [3, 3], OBSTACLES, seeds, max_regions=12)
    assert all(
        np.allclose(a.A, b.A) and np.allclose(a.b, b.b) for a, b in zip(regions, again, strict=True)
    )


def test_safe_regions_cover_free_space():
    regions = safe_regions([-3, -3], [3, 3], OBSTACLES, [(2.2, -2.2)])
    pts = np.random.default_rng(1).uniform(-3, 3, (3000, 2))
    free = [p for p in pts if not any(o.contains(p) for o in OBSTACLES)]
    covered = np.mean([any(r.contains(p) for r in regions) for p in free])
    assert covered > 0.9


def test_split_quadrants_puts_every_piece_in_one_closed_quadrant():
    from m3pdsl.geometry.regions import box_region, split_quadrants

    regions = [
        box_region([-2, -2], [2, -1], "below"),  # straddles x = 0: two pieces
        box_region([1, 1], [2, 2], "corner"),  # inside quadrant 0: unchanged
        box_region([-2, -2], [-1, 2], "left"),  # straddles y = 0
    ]
    cut = split_quadrants(regions, [0.0, 0.0])
    assert [r.label for r in cut.regions] == [
        "below|q2",
        "below|q3",
        "corner",
        "left|q1",
        "left|q2",
    ]
    assert cut.quadrant.tolist() == [2, 3, 0, 1, 2]
    assert cut.parent.tolist() == [0, 0, 1, 2, 2]
    signs = {0: (1, 1), 1: (-1, 1), 2: (-1, -1), 3: (1, -1)}
    pts = np.random.default_rng(0).uniform(-2, 2, size=(400, 2))
    for r, q in zip(cut.regions, cut.quadrant, strict=True):
        assert r.chebyshev_center()[1] > 0
        sx, sy = signs[int(q)]
        inside = pts[[r.contains(p) for p in pts]]
        assert len(inside) > 0
        assert np.all(sx * inside[:, 0] >= -1e-9) and np.all(sy * inside[:, 1] >= -1e-9)

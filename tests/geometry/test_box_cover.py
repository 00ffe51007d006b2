"""The exact cover of a box world's free space (`box_cover`) against sampling and LPs, and a mission
lowered and solved on it."""

from __future__ import annotations

import time

import numpy as np
import pytest

from m3pdsl.compiler import compile_text
from m3pdsl.compiler.lower import lower
from m3pdsl.geometry import shapes
from m3pdsl.geometry.regions import Region, box_cover, components
from m3pdsl.pipeline import _knobs, solve_mission


def random_boxes(n: int, d: int, seed: int, lo=0.0, hi=10.0, size=(0.5, 2.5)) -> list:
    """Boxes that may overlap, touch or stick out of [lo, hi]^d."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(*size, (n, d))
    a = rng.uniform(lo - 0.5, hi - 0.5, (n, d))
    return [shapes.box(x, x + w) for x, w in zip(a, s, strict=True)]


def assert_exact_cover(lower, upper, boxes, regions, samples=20000, seed=0, lp=True):
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    d = lower.size
    # every region is a box inside the workspace
    for r in regions:
        lo, hi = -r.b[d:], r.b[:d]
        assert np.all(lo >= lower - 1e-12) and np.all(hi <= upper + 1e-12), r.label
        assert np.all(hi > lo), r.label
    # free <=> in some region, at random points (a boundary point has measure zero)
    pts = np.random.default_rng(seed).uniform(lower, upper, (samples, d))
    blocked = np.zeros(len(pts), bool)
    for o in boxes:
        blo, bhi = o.bounds()
        blocked |= np.all((pts > blo) & (pts < bhi), axis=1)
    covered = np.zeros(len(pts), bool)
    for r in regions:
        covered |= np.all(pts @ r.A.T <= r.b, axis=1)
    assert not np.any(covered & blocked), "a region reaches into an obstacle"
    assert np.all(covered | blocked), "free space left uncovered"
    # and no region shares interior with an obstacle: their boxes overlap along some axis by
    # nothing, and the largest ball in both (an LP) is a point at most
    R_lo = np.array([-r.b[d:] for r in regions]).reshape(-1, d)
    R_hi = np.array([r.b[:d] for r in regions]).reshape(-1, d)
    for o in boxes:
        blo, bhi = o.bounds()
        depth = (np.minimum(R_hi, bhi) - np.maximum(R_lo, blo)).min(axis=1)
        assert np.all(depth <= 1e-9), o.bounds()
    for r in regions if lp else ():
        for o in boxes:
            both = Region(np.vstack([r.A, o.A]), np.concatenate([r.b, o.b]), "both")
            assert both.chebyshev_center()[1] <= 1e-9, (r.label, o.bounds())


def test_is_axis_box():
    assert shapes.is_axis_box(shapes.box([0, 0], [1, 2]))
    assert shapes.is_axis_box(shapes.box([0, 0, 0], [1, 2, 3]))
    assert shapes.is_axis_box(shapes.polygon([(0, 0), (0, 1), (2, 1), (2, 0)]))  # a rectangle
    assert not shapes.is_axis_box(shapes.polygon([(0, 0), (1, 0), (0, 1)]))
    assert not shapes.is_axis_box(shapes.polygon([(1, 0), (0, 1), (-1, 0), (0, -1)]))


@pytest.mark.parametrize("seed", range(4))
def test_cover_is_exact_in_2d(seed):
    boxes = random_boxes(12, 2, seed)
    regions = box_cover([0, 0], [10, 10], boxes)
    assert all(r.label.startswith("cover:") for r in regions)
    assert_exact_cover([0, 0], [10, 10], boxes, regions, seed=seed)


@pytest.mark.parametrize("seed", range(2))
def test_cover_is_exact_in_3d(seed):
    boxes = random_boxes(8, 3, seed, size=(1.0, 4.0))
    regions = box_cover([0, 0, 0], [10, 10, 10], boxes)
    assert_exact_cover([0, 0, 0], [10, 10, 10], boxes, regions, seed=seed)


def test_touching_overlapping_and_outside_boxes():
    boxes = [
        shapes.box([1, 1], [3, 2]),
        shapes.box([3, 1], [4, 3]),  # touches the first along x = 3
        shapes.box([3.5, 2.5], [5, 4]),  # overlaps the second
        shapes.box([-2, 6], [2, 7]),  # sticks out of the left wall
        shapes.box([8, 8], [12, 12]),  # out over a corner
        shapes.box([20, 20], [21, 21]),  # wholly outside: ignored
        shapes.box([0.1 + 0.2, 5], [1, 5.5]),  # meets the next one at 0.3 up to rounding
        shapes.box([-1, 5], [0.3, 5.5]),
    ]
    regions = box_cover([0, 0], [10, 10], boxes)
    assert_exact_cover([0, 0], [10, 10], boxes, regions)
    # no sliver between the boxes that meet at 0.1 + 0.2 = 0.30000000000000004
    for r in regions:
        lo, hi = -r.b[2:], r.b[:2]
        assert np.min(hi - lo) > 1e-6, r.label


def test_a_box_world_without_obstacles_is_one_region_and_a_full_one_none():
    (r,) = box_cover([0, 0], [4, 2], [])
    assert np.allclose(r.b, [4, 2, 0, 0])
    assert box_cover([0, 0], [4, 2], [shapes.box([-1, -1], [5, 3])]) == []


def test_regions_connect_as_the_free_space_does():
    # a wall across the workspace: two pieces; with a gap in it, one
    wall = [shapes.box([4, -1], [5, 11])]
    assert len(set(components(box_cover([0, 0], [10, 10], wall)))) == 2
    gap = [shapes.box([4, -1], [5, 4]), shapes.box([4, 4.5], [5, 11])]
    assert len(set(components(box_cover([0, 0], [10, 10], gap)))) == 1


def test_the_cover_is_fast_at_128_boxes():
    boxes = random_boxes(128, 2, 0, size=(0.2, 0.6))
    t = time.perf_counter()
    regions = box_cover([0, 0], [10, 10], boxes)
    assert time.perf_counter() - t < 2.0  # about 0.1 s on a free core
    assert_exact_cover([0, 0], [10, 10], boxes, regions, samples=5000, lp=False)


WORLD = """workspace [0, 6] x [0, 6]
obstacle a = box (1, 0) .. (2, 4.5)
obstacle b = box (2, 4.5) .. (3, 5)
obstacle c = box (3.5, 1.5) .. (6.5, 2.5)
obstacle d = box (4, 3.5) .. (5, 6)
agent drone : uav { start (0.5, 0.5) goal (5.5, 5.5) }
minimize smoothness(drone)
"""


def test_a_box_world_mission_solves_and_verifies_on_the_cover():
    mission = compile_text(WORLD)
    sol = solve_mission(mission, time_limit=60)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()
    assert sol.lowered.region_source == "cover"
    assert all(r.label.startswith("cover:") for r in sol.lowered.regions)
    # the cover is exact: there is no region count to refine
    assert ("discretize", "regions") not in _knobs(mission, sol.lowered)


def test_a_region_count_by_hand_keeps_iris():
    mission = compile_text(WORLD.replace("minimize", "discretize { regions 6 }\nminimize"))
    low = lower(mission)
    assert low.region_source == "iris" and len(low.regions) <= 6
    assert all(r.label.startswith("iris:") for r in low.regions)
    assert _knobs(mission, low)[("discretize", "regions")] == 6


def test_a_polygon_keeps_iris():
    text = WORLD.replace(
        "obstacle d = box (4, 3.5) .. (5, 6)", "obstacle d = polygon [(4, 3.5), (5, 3.5), (4.5, 6)]"
    )
    assert lower(compile_text(text)).region_source == "iris"

"""A UAV's region route by GCS over the product graph (`compiler.gcs`): real Clarabel solves."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from m3pdsl.compiler import compile_text, route
from m3pdsl.compiler.gcs import gcs_route, route_length
from m3pdsl.compiler.lower import lower
from m3pdsl.geometry.regions import adjacency, box_cover
from m3pdsl.geometry.shapes import box
from tests.solve.test_solve_uav import ROOT

START, GOAL = np.array([-2.5, -2.5]), np.array([2.5, 2.5])


@pytest.fixture(scope="module")
def box_world():
    """Three boxes in [-3, 3]^2 and the exact cover of the free space (boxes that overlap)."""
    obstacles = [
        box([-1.5, -2], [-0.5, 1]),
        box([0.5, -1], [1.5, 2.5]),
        box([-0.2, 1.5], [0.3, 3]),
    ]
    regions = box_cover([-3, -3], [3, 3], obstacles)
    touch = adjacency(regions)
    starts = [i for i, r in enumerate(regions) if r.contains(START)]
    goals = [i for i, r in enumerate(regions) if r.contains(GOAL)]
    return regions, touch, starts, goals


def _is_product_path(touch, starts, goals, instructions, path) -> bool:
    """Whether `path` is a source-to-target walk of `route.product_graph` (a move's progress
    follows from its regions, so the walk is determined by them)."""
    states, edges, sources, targets = route.product_graph(touch, starts, goals, instructions)
    succ: dict[int, dict[int, int]] = {}
    for a, b in edges:
        succ.setdefault(a, {})[states[b][0]] = b
    here = [i for i in sources if states[i][0] == path[0]]
    if not here:
        return False
    i = here[0]
    for r in path[1:]:
        if r not in succ.get(i, {}):
            return False
        i = succ[i][r]
    return i in targets


def test_a_route_through_a_box_world(box_world):
    regions, touch, starts, goals = box_world
    got = gcs_route(regions, touch, starts, goals, [], START, GOAL)
    assert got is not None
    path = got.route
    assert regions[path[0]].contains(START) and regions[path[-1]].contains(GOAL)
    assert all(touch[a, b] for a, b in itertools.pairwise(path))
    assert all(a != b for a, b in itertools.pairwise(path))
    # one segment per visit, each in its region, joined C0 and C1, from the start to the goal
    P = got.control_points
    assert P.shape == (len(path), 4, 2)
    for r, pts in zip(path, P, strict=True):
        assert all(regions[r].contains(p, tol=1e-5) for p in pts)
    np.testing.assert_allclose(P[0, 0], START, atol=1e-5)
    np.testing.assert_allclose(P[-1, -1], GOAL, atol=1e-5)
    np.testing.assert_allclose(P[:-1, -1], P[1:, 0], atol=1e-5)
    np.testing.assert_allclose(P[:-1, -1] - P[:-1, -2], P[1:, 1] - P[1:, 0], atol=1e-4)
    assert got.relaxation_cost <= got.rounded_cost + 1e-6
    # its control polygon is a polyline through the route: no shorter than the best one
    best = route_length(regions, path, START, GOAL)
    assert got.length >= best - 1e-5
    # no longer than Dijkstra's route, by its portals or by its own best polyline
    geo = route.RouteGeometry(regions, START, GOAL)
    dij = route.shortest_route(touch, starts, goals, [], geometry=geo)
    assert got.length <= 1.03 * float(geo.legs(dij).sum())
    assert best <= 1.03 * route_length(regions, dij, START, GOAL)


def test_the_polyline_order_is_the_best_polyline(box_world):
    """Degree 1 and no C1: the curve is the shortest polyline through its route's regions."""
    regions, touch, starts, goals = box_world
    got = gcs_route(regions, touch, starts, goals, [], START, GOAL, order=1, visit_cost=0)
    assert got is not None
    assert got.length == pytest.approx(route_length(regions, got.route, START, GOAL), rel=1e-4)


def test_no_route_without_fixed_ends_or_beyond_the_size_guard(box_world):
    regions, touch, starts, goals = box_world
    assert gcs_route(regions, touch, starts, goals, [], None, GOAL) is None
    assert gcs_route(regions, touch, starts, goals, [], START, None) is None
    assert gcs_route(regions, touch, starts, goals, [], START, GOAL, max_states=2) is None


def test_a_route_meets_the_instructions(monkeypatch):
    """`pass left of bottom then pass above upper` (the paper's example), on the inputs the
    lowering gives its route search: GCS's route is a path of the product graph, so every
    instruction is met as the MIP's rows count it."""
    calls = []
    original = route.shortest_route

    def spy(touch, starts, goals, instructions, geometry=None):
        calls.append((touch, list(starts), list(goals), instructions))
        return original(touch, starts, goals, instructions, geometry)

    monkeypatch.setattr(route, "shortest_route", spy)
    low = lower(compile_text((ROOT / "tests/missions/uav_left_top.m3p").read_text()))
    monkeypatch.undo()
    touch, starts, goals, instructions = calls[0]  # the drone's (its only UAV)
    assert instructions and len(instructions[0]) == 2
    start, goal = np.array([1.8, 0.3]), np.array([-0.4, 2.0])
    got = gcs_route(low.regions, touch, starts, goals, instructions, start, goal, time_limit=60)
    assert got is not None
    assert _is_product_path(touch, starts, goals, instructions, got.route)
    # a route that ignores the instructions is no path of it
    plain = route.shortest_route(touch, starts, goals, [])
    assert not _is_product_path(touch, starts, goals, instructions, plain)
    geo = route.RouteGeometry(low.regions, start, goal)
    dij = route.shortest_route(touch, starts, goals, instructions, geometry=geo)
    assert route_length(low.regions, got.route, start, goal) <= 1.05 * route_length(
        low.regions, dij, start, goal
    )
    # given Dijkstra's route as a candidate (and one that is no path, which is left out), the
    # result is no longer than it
    got = gcs_route(
        low.regions,
        touch,
        starts,
        goals,
        instructions,
        start,
        goal,
        order=1,
        visit_cost=0,
        candidates=[plain, dij],
    )
    assert got is not None
    assert _is_product_path(touch, starts, goals, instructions, got.route)
    assert got.length <= route_length(low.regions, dij, start, goal) + 1e-5

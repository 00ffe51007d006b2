"""How the one MIP is searched (`solve_mission(strategy=auto|route|gcs|joint)`): the routes' plan
first, the whole MIP after; and the default UAV objective, which prices detours."""

from __future__ import annotations

import numpy as np
import pytest

from m3pdsl.backends import Status
from m3pdsl.compiler import compile_text
from m3pdsl.compiler.lower import UAV_LENGTH_WEIGHT, default_objective, lower
from m3pdsl.compiler.route import RouteGeometry, shortest_route, spread
from m3pdsl.geometry.regions import adjacency
from m3pdsl.ir import models as ir
from m3pdsl.pipeline import solve_mission

STYLED = """
workspace [-3, 3] x [-3, 3]
obstacle a = box (-1.4, -0.4) .. (-0.6, 0.4)
obstacle b = box (0.6, -0.4) .. (1.4, 0.4)
agent u : uav {
  start (-2.5, -2)
  goal (2.5, 2)
  pass below a then pass above b
}
"""

MEETING = """
workspace [-3, 3] x [-3, 3]
obstacle a = box (-0.4, -0.4) .. (0.4, 0.4)
point m free
agent u1 : uav { start (-2.5, -2.5) goal m }
agent u2 : uav { start (2.5, -2.5) goal m }
agent u3 : uav { start (0, 2.5) goal m }
"""


@pytest.mark.parametrize("strategy", ["route", "gcs", "auto", "joint"])
def test_every_strategy_gives_a_verified_plan(strategy):
    sol = solve_mission(compile_text(STYLED), strategy=strategy, time_limit=30)
    assert sol.plan is not None and sol.verified, sol.message
    if strategy != "joint":
        assert "hint 1 of 3 (from the compiler's routes) completed" in sol.message
    if strategy in ("route", "gcs"):
        assert sol.status is Status.FEASIBLE
        assert "not proved for the model" in sol.message


def test_the_whole_mip_only_replaces_the_routes_plan_with_a_better_one():
    mission = compile_text(STYLED)
    route = solve_mission(mission, strategy="route", time_limit=30)
    auto = solve_mission(mission, strategy="auto", time_limit=30)
    assert auto.result.objective <= route.result.objective * (1 + 1e-6) + 1e-9


def test_a_free_meeting_point_gets_a_guess_for_the_routes():
    """Three UAVs to a point nobody fixes: each is routed to the guess (so the routes' plan is a
    QP whose meeting point lies in every route's last region), and the plan verifies."""
    mission = compile_text(MEETING)
    low = lower(mission)
    assert set(low.routes) == {"u1", "u2", "u3"}
    last = [low.regions[low.routes[n][-1]] for n in ("u1", "u2", "u3")]
    sol = solve_mission(mission, strategy="route", time_limit=30)
    assert sol.verified, sol.message
    meet = sol.points["m"]
    assert all(r.contains(meet, tol=1e-6) for r in last)


def test_the_route_by_length_is_no_longer_than_the_route_of_fewest_regions():
    mission = compile_text(STYLED.replace("pass below a then pass above b", ""))
    low = lower(mission)
    touch = adjacency(low.regions)
    start, goal = np.array([-2.5, -2.0]), np.array([2.5, 2.0])
    starts = [i for i, r in enumerate(low.regions) if r.contains(start)]
    goals = [i for i, r in enumerate(low.regions) if r.contains(goal)]
    geo = RouteGeometry(low.regions, start, goal)
    by_length = shortest_route(touch, starts, goals, [], geo)
    fewest = shortest_route(touch, starts, goals, [])
    assert by_length is not None and fewest is not None
    assert geo.legs(by_length).sum() <= geo.legs(fewest).sum() + 1e-9


def test_spread_shares_spare_segments_by_length():
    out = spread([4, 7, 9], 10, legs=[8.0, 1.0, 1.0])
    assert out.tolist().count(4) > out.tolist().count(7)
    assert sorted(set(out.tolist())) == [4, 7, 9] and len(out) == 10
    assert out.tolist() == sorted(out.tolist(), key=[4, 7, 9].index)  # the route's order kept
    assert spread([1, 2], 4).tolist() == [1, 1, 2, 2]  # no lengths: evenly


def test_the_default_objective_prices_a_uavs_length():
    mission = compile_text(MEETING)
    obj = default_objective(mission)
    measures = {(t.measure, t.weight) for t in obj.terms}
    assert (ir.Measure.SMOOTHNESS, 1.0) in measures
    assert (ir.Measure.LENGTH, UAV_LENGTH_WEIGHT) in measures
    # a mission that states the paper's objective keeps it
    paper = compile_text(MEETING + "minimize smoothness(u1) + smoothness(u2) + smoothness(u3)\n")
    # one sum of squares per UAV and measure: jerk and length by default, jerk alone as written
    assert len(lower(mission).model.sum_squares_terms()) == 6
    assert len(lower(paper).model.sum_squares_terms()) == 3

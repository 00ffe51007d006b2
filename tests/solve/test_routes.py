"""Routes through the safe regions (`compiler.route`): the segment count a UAV gets, and the
hints that lead the solver to a first solution where its own search finds none."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from m3pdsl.backends import Status
from m3pdsl.backends.solve import solve
from m3pdsl.compiler import compile_text, load_mission
from m3pdsl.compiler.lower import ROUTE_SLACK, default_segments, lower
from m3pdsl.compiler.route import spread
from m3pdsl.geometry.regions import adjacency, regions_overlap
from m3pdsl.pipeline import solve_mission
from tests.solve.test_solve_uav import ROOT

# Two circles in a row, around boxes 0.1 apart (benchmarks/uav.py, seed 0, m029): HiGHS finds no
# assignment of its own within a minute (the route's hint gives one). The `then` rows of before
# issue 25 allowed no turn around box1 until box2 was circled, and proved 16 segments infeasible.
TWO_CIRCLES = """
workspace [-3, 3] x [-3, 3]
obstacle box1 = box (0.32, 0.15) .. (1.03, 1.04)
obstacle box2 = box (-1.05, -0.83) .. (-0.26, -0.18)
obstacle box3 = box (0.34, -2.52) .. (1.19, -1.65)
agent uav1 : uav {
  start (-1.8, -1.07)
  goal (2.06, 1.39)
  circle box2 cw then circle box1
}
minimize smoothness(uav1)
"""

# A circle, then a circle around the next box: the route wraps both (the first at least 4
# quarter turns before the second makes 3), more regions than the default count's 16 segments.
LONG_ROUTE = """
workspace [-5, 5] x [-4, 4]
obstacle b = box (-0.5, -0.5) .. (0.5, 0.5)
obstacle c = box (2.5, -1) .. (3.5, 1)
agent drone : uav { start (-4.5, -3) goal (4.5, 3) circle b then circle c }
minimize smoothness(drone)
"""

STYLED = [
    TWO_CIRCLES,
    (ROOT / "tests/missions/uav_left_top.m3p").read_text(),
    (ROOT / "tests/missions/uav_circle_twice.m3p").read_text(),
]


@pytest.mark.parametrize("text", STYLED, ids=["two_circles", "left_top", "circle_twice"])
def test_a_route_meets_the_style_rows_of_the_mip(text):
    """The search's idea of the styles is the MIP's: with the route's regions fixed, the rows
    that only look at regions (assignment, crossings, counts, order) are satisfiable."""
    low = lower(compile_text(text))
    assert low.routes
    C = set()
    for tr in low.trajectories.values():
        C |= set(tr.C.index.reshape(-1).tolist())
    model = low.model

    def regions_only(name: str) -> bool:
        return not set(model.constraint_block(name).A.indices.tolist()) & C

    cols, vals = low.hints()[0]  # the route itself (its corridors follow)
    combinatorial = model.restricted(regions_only).with_columns_fixed(cols, vals)
    assert solve(combinatorial, time_limit=30).status is Status.OPTIMAL
    # and the same route backwards turns the other way, or passes in the other order
    name, path = next(iter(low.routes.items()))
    H = low.trajectories[name].H
    v = np.zeros(H.shape)
    v[np.arange(H.shape[0]), spread(path[::-1], H.shape[0])] = 1
    backwards = model.restricted(regions_only).with_columns_fixed(
        H.index.reshape(-1), v.reshape(-1)
    )
    assert solve(backwards, time_limit=30).status is Status.INFEASIBLE


def test_the_segment_count_fits_the_route():
    mission = compile_text(LONG_ROUTE)
    low = lower(mission)
    path = low.routes["drone"]
    assert len(path) > default_segments(mission.agents[0])
    assert low.trajectories["drone"].segments == math.ceil(ROUTE_SLACK * len(path))
    touch = adjacency(low.regions)
    assert all(touch[a, b] for a, b in itertools.pairwise(path))
    assert low.regions[path[0]].contains([-4.5, -3])
    assert low.regions[path[-1]].contains([4.5, 3])
    # a count the writer gives is kept
    fixed = compile_text(LONG_ROUTE.replace("goal (4.5, 3)", "goal (4.5, 3) segments 30"))
    assert lower(fixed).trajectories["drone"].segments == 30


@pytest.mark.parametrize(("backend", "solver"), [("cvxpy", "highs"), ("pyomo", "scip")])
def test_two_circles_in_a_row_solve_and_verify_from_the_route(backend, solver):
    sol = solve_mission(compile_text(TWO_CIRCLES), backend=backend, solver=solver, time_limit=8)
    assert sol.status is Status.FEASIBLE, sol.message
    assert "hint 1 of 3" in sol.message
    assert sol.verified, sol.verdict.summary()


def test_spread_keeps_every_visit_in_order():
    assert spread([3, 1, 4], 3).tolist() == [3, 1, 4]
    assert spread([3, 1, 4], 7).tolist() == [3, 3, 3, 1, 1, 4, 4]
    with pytest.raises(ValueError, match="cannot follow"):
        spread([3, 1, 4], 2)


@pytest.mark.parametrize("name", ["uav_left_top", "uav_circle_twice", "uav_3d", "footstep_corner"])
def test_adjacency_agrees_with_one_lp_per_pair(name):
    regions = lower(load_mission(ROOT / "tests/missions" / f"{name}.m3p")).regions
    touch = adjacency(regions)
    n = len(regions)
    exact = np.array(
        [
            [i == j or regions_overlap(regions[i], regions[j], margin=-1e-9) for j in range(n)]
            for i in range(n)
        ]
    )
    assert (touch == exact).all()
    assert 0 < touch.sum() < n * n


def test_too_few_segments_for_the_route_are_named_in_the_message():
    text = TWO_CIRCLES.replace("goal (2.06, 1.39)", "goal (2.06, 1.39) segments 12")
    low = lower(compile_text(text))
    assert low.hints() == []
    sol = solve_mission(compile_text(text), time_limit=3)
    assert not sol.status.has_solution
    assert f"give `segments {len(low.routes['uav1'])}` or more" in sol.message


def test_the_python_translation_gets_the_compilers_count():
    from m3pdsl.translate.to_python import mission_to_program

    mission = compile_text(LONG_ROUTE)
    n = lower(mission).trajectories["drone"].segments
    assert n > default_segments(mission.agents[0])
    assert f"num_segments = {n}\n" in mission_to_program(mission)

"""`then` chains, circles and repeated passes: the MIP's style rows ask what the verifier asks
(issue 25 item 3, issue 31 item 5).

The verifier calls `pass SIDE of O` (2D) done at its `times`-th crossing of the ray from O's
centre through that side, `circle O` done where the swept angle first reaches 2 pi times - pi / 2,
and `a then b` met when a is done before b. Every case below is a real solve (CVXPY + HiGHS)
whose plan must verify; where the old rows excluded every plan, a hand-made one shows that the
verifier takes it.
"""

from __future__ import annotations

import numpy as np
import pytest

from m3pdsl.backends import Status
from m3pdsl.backends.solve import solve
from m3pdsl.compiler import compile_text
from m3pdsl.compiler.lower import lower
from m3pdsl.compiler.route import spread
from m3pdsl.geometry.regions import (
    adjacency,
    box_region,
    ray_sides,
    side_ray,
    split_at_ray,
)
from m3pdsl.geometry.shapes import box
from m3pdsl.pipeline import solve_mission
from m3pdsl.verify import verify_uav
from m3pdsl.verify.mission import Plan, verify_mission
from tests.solve.test_solve_uav import ROOT
from tests.verify.test_verify_uav import spline, straight

TWO_BOXES = """
workspace [-5, 5] x [-4, 4]
obstacle b = box (-0.5, -0.5) .. (0.5, 0.5)
obstacle c = box (2.5, -1) .. (3.5, 1)
agent drone : uav {{ start (-4.5, -3) goal (4.5, 3) {styles} }}
minimize smoothness(drone)
"""

# The +x ray of `b` runs along y = 0 to the wall, through `c`: the way from below `c` up to the
# goal crosses it after the pass, which the old rows forbade (every crossing of a circle's rays
# had to come before the next style began): infeasible at every segment count.
CIRCLE_THEN_PASS = TWO_BOXES.format(styles="circle b then pass below c")
PASS_THEN_CIRCLE = TWO_BOXES.format(styles="pass below c then circle b")
CIRCLE_THEN_CIRCLE = TWO_BOXES.format(styles="circle b then circle c")
TWICE_THEN_PASS = TWO_BOXES.format(styles="pass above b times 2 then pass below c")

SLALOM = """
workspace [-5, 5] x [-3, 3]
obstacle p1 = box (-2.8, -1) .. (-2.2, 1)
obstacle p2 = box (-0.3, -1) .. (0.3, 1)
obstacle p3 = box (2.2, -1) .. (2.8, 1)
agent drone : uav {
  start (-4.5, 0)
  goal (4.5, 0)
  pass above p1 then pass below p2 then pass above p3
}
minimize smoothness(drone)
"""

# issue 31 item 5: corpus missions with one more instruction, whose plans failed verification
GRASP = (ROOT / "tests/missions/uav_ik_grasp.m3p").read_text()
ABOVE_THEN_BELOW = GRASP.replace(
    "  pass below pillar\n", "  pass below pillar\n  pass above pillar then pass below pillar\n"
)
LEFT_TOP = (ROOT / "tests/missions/uav_left_top.m3p").read_text()
# `times 2` was two entries and two exits of the side box in any pairing: in and back out of the
# same end twice met it without a single crossing
LEFT_TWICE = LEFT_TOP.replace(
    "obstacle upper = box (-1.3, 0) .. (-0.3, 0.7)\n",
    "obstacle upper = box (-1.3, 0) .. (-0.3, 0.7)\n"
    "obstacle extra = box (0.456, -0.304) .. (1.235, 0.300)\n",
).replace(
    "  pass left of bottom then pass above upper\n",
    "  pass left of bottom then pass above upper\n  pass left of upper times 2\n",
)
# circling `upper` crosses its above ray four times: the first must come after `pass left of
# bottom`, and crossings outside the side box counted for nothing in the old rows
CIRCLE_FOUR = LEFT_TOP.replace(
    "  pass left of bottom then pass above upper\n",
    "  pass left of bottom then pass above upper\n  circle upper times 4 ccw\n",
)

FAST = {
    "circle_then_pass": CIRCLE_THEN_PASS,
    "pass_then_circle": PASS_THEN_CIRCLE,
    "twice_then_pass": TWICE_THEN_PASS,
    "slalom": SLALOM,
}
SLOW = {
    "circle_then_circle": CIRCLE_THEN_CIRCLE,
    "above_then_below_beside_below": ABOVE_THEN_BELOW,
    "left_twice": LEFT_TWICE,
    "circle_four": CIRCLE_FOUR,
}
ALL = {**FAST, **SLOW}
# a route that meets its styles flown backwards too: its loop around `b` goes below `c` twice
SYMMETRIC = {"pass_then_circle"}


def test_the_verifier_takes_a_hand_made_circle_then_pass():
    """Start, once around `b` counter-clockwise, below `c`, up to the goal across b's +x ray:
    a C2 path (a clamped cubic B-spline) that every check accepts."""
    mission = compile_text(CIRCLE_THEN_PASS)
    path = spline(
        (-4.5, -3),
        (-1.5, -1.8),
        (1.4, -1.4),
        (1.5, 1.4),
        (-1.4, 1.5),
        (-1.6, -1.2),
        (0.5, -1.8),
        (3, -2),
        (4.4, -1.6),
        (4.5, 3),
    )
    v = verify_mission(mission, Plan(paths={"drone": path}))
    assert v.ok, v.summary()
    # the same path with the styles the other way round is out of order
    v = verify_mission(compile_text(PASS_THEN_CIRCLE), Plan(paths={"drone": path}))
    assert [c.name for c in v.failures()] == ["order"]


@pytest.mark.parametrize("name", list(ALL))
def test_the_route_meets_the_style_rows_and_backwards_does_not(name):
    """The route search (`compiler.route`) follows the MIP's rows: with its regions fixed, the
    rows that look only at regions hold; the same regions flown backwards break them."""
    low = lower(compile_text(ALL[name]))
    assert "drone" in low.routes
    model = low.model
    C = set(low.trajectories["drone"].C.index.reshape(-1).tolist())

    def regions_only(block: str) -> bool:
        return not set(model.constraint_block(block).A.indices.tolist()) & C

    rows = model.restricted(regions_only)
    cols, vals = low.hints()[0]  # the route itself (its corridors follow)
    assert solve(rows.with_columns_fixed(cols, vals), time_limit=20).status is Status.OPTIMAL
    path = low.routes["drone"]
    H = low.trajectories["drone"].H
    v = np.zeros(H.shape)
    v[np.arange(H.shape[0]), spread(path[::-1], H.shape[0])] = 1
    backwards = rows.with_columns_fixed(H.index.reshape(-1), v.reshape(-1))
    if name in SYMMETRIC:
        return
    assert solve(backwards, time_limit=20).status is Status.INFEASIBLE


def _solves(text: str, time_limit: float):
    sol = solve_mission(compile_text(text), time_limit=time_limit)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()
    return sol


@pytest.mark.parametrize("name", list(FAST))
def test_a_chain_solves_and_verifies(name):
    _solves(FAST[name], 20)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SLOW))
def test_a_longer_chain_solves_and_verifies(name):
    _solves(SLOW[name], 60)


# --------------------------------------------------------------------------------------------
# the pieces


def test_ray_cut_makes_every_crossing_a_transition():
    """`split_at_ray` cuts the regions the ray runs through, and not those meeting its line on
    the obstacle's other side; `ray_sides` gives the pieces on either side of the ray."""
    obstacle = box((-0.5, -0.5), (0.5, 0.5))
    ray = side_ray(obstacle, "below")
    assert ray.axis == 1 and ray.sign == -1 and ray.face == pytest.approx(0.5)
    under = box_region((-2, -3), (2, -0.5), "under")
    over = box_region((-2, 0.5), (2, 3), "over")
    left = box_region((-2, -3), (-0.5, 3), "left")
    cut = split_at_ray([under, over, left], ray)
    assert [r.label for r in cut.regions] == ["under|<", "under|>", "over", "left"]
    assert cut.parent.tolist() == [0, 0, 1, 2]
    below, above = ray_sides(cut.regions, ray)
    assert below.tolist() == [0] and above.tolist() == [1]  # `left` keeps off the line
    touch = adjacency(cut.regions)
    assert touch[0, 1] and not touch[1, 3]


def test_a_dip_within_tolerance_over_a_ray_is_no_crossing():
    """A curve that runs along the ray's line and strays over it by 1e-7 (a solver's tolerance)
    neither passes nor completes early; one that goes across does."""
    mission = compile_text(
        """
        workspace [-3, 3] x [-3, 3]
        obstacle o = box (-0.5, -0.5) .. (0.5, 0.5)
        agent drone : uav { start (-2, -2) goal (-2, 2) pass below o }
        """
    )
    dip = straight((-2, -2), (-1e-3, -1.5), (1e-7, -1.4), (-1e-3, -1.3), (-2, 0), (-2, 2))
    (p,) = [
        c
        for c in verify_uav(mission, {"drone": dip}, samples_per_segment=4).checks
        if c.name == "pass"
    ]
    assert not p.ok and p.value == 0
    across = straight((-2, -2), (0.5, -1.5), (-2, 0), (-2, 2))
    (p,) = [
        c
        for c in verify_uav(mission, {"drone": across}, samples_per_segment=4).checks
        if c.name == "pass"
    ]
    assert p.ok and p.value == 2

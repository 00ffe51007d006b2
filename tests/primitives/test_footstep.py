"""Footstep MIP: build real models, solve them with HiGHS and SCIP through both backends, verify the
plans against the mission geometry, and check that the verifier rejects broken plans."""

from __future__ import annotations

import time

import numpy as np
import pytest

from m3pdsl.backends import Status, solve
from m3pdsl.geometry.regions import safe_regions
from m3pdsl.geometry.shapes import box
from m3pdsl.model import FlatModel
from m3pdsl.primitives import footstep as F
from m3pdsl.primitives.common import add_fixed
from m3pdsl.verify.biped import active_steps, verify_footsteps

# the paper's footstep example (tests/missions/footstep_corner.m3p)
PAPER = dict(
    lower=(-5.0, -5.0),
    upper=(15.0, 15.0),
    obstacles=[
        box((-0.2, 11.3), (2.1, 13.1)),
        box((2.9, 1.3), (5.4, 3.1)),
        box((11.0, -1.9), (12.7, -0.4)),
    ],
    left=(0.0, 0.0),
    right=(0.5, 0.0),
    goal=(14.0, 14.0),
)
# a small one: a wall across the way, deeper than one step, so the walk must go round it
SMALL = dict(
    lower=(-3.0, -1.0),
    upper=(3.0, 7.0),
    obstacles=[box((-1.2, 2.0), (1.0, 4.0))],
    left=(-0.25, 0.0),
    right=(0.25, 0.0),
    goal=(0.0, 6.0),
)
E_LAT = (-1.0, 0.0)  # from the starting right foot to the left foot, in both missions


def _regions(m):
    return safe_regions(m["lower"], m["upper"], m["obstacles"], [m["left"], m["right"], m["goal"]])


@pytest.fixture(scope="module")
def paper_regions():
    return _regions(PAPER)


@pytest.fixture(scope="module")
def small_regions():
    return _regions(SMALL)


def _build(mission, regions, steps, fix_goal=True, step_length=1.5, weights=(1.0, 0.1, 10.0)):
    model = FlatModel("footstep")
    fs = F.add_footsteps(
        model, "walker", steps, regions, mission["lower"], mission["upper"], step_length, E_LAT
    )
    add_fixed(model, "walker.left_fix", fs.left, mission["left"])
    add_fixed(model, "walker.right_fix", fs.right, mission["right"])
    if fix_goal:
        add_fixed(model, "walker.goal_fix", fs.goal, mission["goal"])
    w_steps, w_len, w_goal = weights
    F.add_step_count(model, "walker.steps", fs, w_steps)
    F.add_step_length(model, "walker.length", fs, w_len)
    F.add_goal_error(model, "walker.goal_error", fs, mission["goal"], w_goal)
    return model, fs


def _verify(mission, fs, steps, goal=True):
    return verify_footsteps(
        "walker",
        steps,
        mission["obstacles"],
        mission["lower"],
        mission["upper"],
        fs.step_length,
        fs.e_lat,
        fs.min_separation,
        fs.stance_width,
        left=mission["left"],
        right=mission["right"],
        goal=mission["goal"] if goal else None,
    )


def _failures(checks):
    return [c for c in checks if not c.ok]


# -- solving ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("backend", "solver"),
    [("cvxpy", "highs"), ("pyomo", "highs"), ("cvxpy", "scip"), ("pyomo", "scip")],
)
def test_small_walk_solves_and_verifies(small_regions, backend, solver):
    model, fs = _build(SMALL, small_regions, 12)
    result = solve(model, backend=backend, solver=solver, time_limit=60)
    assert result.status is Status.OPTIMAL, result.summary()
    steps = active_steps(result, fs)
    checks = _verify(SMALL, fs, steps)
    assert not _failures(checks), _failures(checks)
    assert {c.name for c in checks} >= {
        "biped.start",
        "biped.alternation",
        "biped.reach",
        "biped.workspace",
        "biped.collision",
        "biped.goal",
    }
    # the wall is deeper than a step: some foot lands beside it, not over it
    wall = SMALL["obstacles"][0]
    assert np.any((steps[:, 1] > 2.0 + 1e-6) & (steps[:, 1] < 4.0 - 1e-6))
    assert not any(wall.contains_strictly(p, margin=1e-6) for p in steps)
    assert model.call_log[:4] == [
        "initialize_footstep_problem",
        "add_region_membership_constraints",
        "add_trajectory_endpoint_constraints",
        "add_reachability_constraints",
    ]


def test_backends_agree_on_the_small_walk(small_regions):
    objectives = []
    for backend, solver in [("cvxpy", "highs"), ("pyomo", "scip")]:
        model, _ = _build(SMALL, small_regions, 12)
        objectives.append(solve(model, backend=backend, solver=solver, time_limit=60).objective)
    assert objectives[0] == pytest.approx(objectives[1], abs=1e-6)


def test_plan_read_back_is_clean(small_regions):
    """Inactive steps sit on the terminal step, the terminal indicator is on the last active
    step, p_term is that step, and the objective terms measure what they claim."""
    model, fs = _build(SMALL, small_regions, 12)
    result = solve(model, time_limit=60)
    assert result.status is Status.OPTIMAL, result.summary()
    a = result.value(fs.active)
    P = result.value(fs.P)
    n = int(a.sum())
    assert n < fs.steps  # the budget is not all used
    assert np.array_equal(a, (np.arange(fs.steps) < n).astype(float))
    assert np.array_equal(result.value(fs.terminal), (np.arange(fs.steps) == n - 1).astype(float))
    np.testing.assert_allclose(P[n:], np.broadcast_to(P[n - 1], (fs.steps - n, 2)), atol=1e-6)
    np.testing.assert_allclose(result.x[fs.goal], SMALL["goal"], atol=1e-6)
    H = result.value(fs.H)
    np.testing.assert_array_equal(H.sum(axis=1), a)
    for i in range(n):
        assert small_regions[int(np.argmax(H[i]))].contains(P[i], tol=1e-6)
    lam = result.value(model.block("walker.length.Lambda"))
    np.testing.assert_allclose(lam, np.abs(np.diff(P, axis=0)), atol=1e-6)
    expected = n + 0.1 * np.abs(np.diff(P, axis=0)).sum()
    assert result.objective == pytest.approx(expected, abs=1e-5)


def test_paper_example_needs_more_than_fifteen_steps_with_a_fixed_goal(paper_regions):
    """With e_lat = (-1, 0) the walk to (14, 14) is mostly sideways: 15 steps cannot reach the
    goal (proved by the solver), 18 can; the paper's soft goal walks 15 steps towards it."""
    model, _ = _build(PAPER, paper_regions, 15)
    assert solve(model, time_limit=60).status is Status.INFEASIBLE

    times = []
    for _ in range(3):
        model, fs = _build(PAPER, paper_regions, 18)
        t0 = time.perf_counter()
        result = solve(model, backend="cvxpy", solver="highs", time_limit=60)
        times.append(time.perf_counter() - t0)
        assert result.status is Status.OPTIMAL, result.summary()
    steps = active_steps(result, fs)
    checks = _verify(PAPER, fs, steps)
    assert not _failures(checks), _failures(checks)
    assert len(steps) == 18
    print(f"paper example, 18 steps, cvxpy/HiGHS: median {np.median(times):.3f} s wall")

    model, fs = _build(PAPER, paper_regions, 15, fix_goal=False)
    result = solve(model, time_limit=60)
    assert result.status is Status.OPTIMAL, result.summary()
    steps = active_steps(result, fs)
    assert not _failures(_verify(PAPER, fs, steps, goal=False))
    eps = result.value(model.block("walker.goal_error.eps"))
    np.testing.assert_allclose(eps, np.abs(steps[-1] - PAPER["goal"]), atol=1e-6)
    assert len(steps) == 15 and eps.sum() > 1.0


@pytest.mark.parametrize(("backend", "solver"), [("cvxpy", "highs"), ("pyomo", "scip")])
def test_goal_beyond_the_step_budget_is_infeasible(small_regions, backend, solver):
    model, _ = _build(SMALL, small_regions, 5)
    assert solve(model, backend=backend, solver=solver, time_limit=60).status is Status.INFEASIBLE


def test_lane_deviation_pulls_the_feet_onto_their_lanes():
    """Open ground, a lane along +y through x = 1: with a heavy lane weight every active foot
    stands on its side's lane line, and the deviation reads back as measured."""
    lower, upper = (-2.0, -1.0), (4.0, 8.0)
    regions = safe_regions(lower, upper, [], [(0.0, 0.0)])
    model = FlatModel("lane")
    fs = F.add_footsteps(model, "w", 10, regions, lower, upper, 1.5, E_LAT)
    add_fixed(model, "l", fs.left, (0.75, 0.0))
    add_fixed(model, "r", fs.right, (1.25, 0.0))
    add_fixed(model, "g", fs.goal, (0.75, 6.0))
    F.add_step_count(model, "steps", fs, 1.0)
    d = F.add_lane_deviation(model, "lane", fs, (1.0, 0.0), (0.0, 1.0), 5.0)
    result = solve(model, time_limit=60)
    assert result.status is Status.OPTIMAL, result.summary()
    a = result.value(fs.active)
    P = result.value(fs.P)
    lane_x = 1.0 - fs.sides * fs.stance_width / 2.0  # left of +y is -x
    np.testing.assert_allclose(result.value(d), a * np.abs(P[:, 0] - lane_x), atol=1e-6)
    np.testing.assert_allclose(result.value(d), 0.0, atol=1e-6)


def test_too_wide_a_stance_is_refused(small_regions):
    with pytest.raises(ValueError, match="stance_width"):
        F.add_footsteps(
            FlatModel(), "w", 6, small_regions, (-3, -1), (3, 7), 1.0, E_LAT, stance_width=2.0
        )


def test_reach_polytope_is_an_inscribed_octagon():
    A, b = F.reach_polytope(1.5, (0.0, 1.0))
    v = F.reach_vertices(A, b)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.5)
    np.testing.assert_allclose(np.linalg.norm(A, axis=1), 1.0)
    assert np.all(A @ np.zeros(2) <= b)


# -- the verifier rejects broken plans ---------------------------------------------------------


def _good_plan():
    """A hand-made plan for SMALL that passes, going round the wall on the right."""
    return np.array(
        [
            [-0.25, 0.0],
            [0.25, 0.0],
            [0.05, 1.2],
            [1.4, 1.9],
            [1.2, 3.1],
            [1.6, 4.3],
            [0.5, 5.0],
            [0.8, 6.0],
            [0.0, 6.0],
        ]
    )


class _Params:
    step_length = 1.5
    e_lat = np.array(E_LAT)
    min_separation = F.default_min_separation(1.5)
    stance_width = F.default_stance_width(1.5)


def _check(plan, **kw):
    return {c.name: c for c in _verify({**SMALL, **kw}, _Params, plan)}


def test_hand_made_plan_passes():
    checks = _check(_good_plan())
    assert all(c.ok for c in checks.values()), [c for c in checks.values() if not c.ok]


def test_verifier_rejects_a_foot_in_an_obstacle():
    plan = _good_plan()
    plan[4] = [0.4, 3.1]  # inside the wall, still reachable
    checks = _check(plan)
    assert not checks["biped.collision"].ok
    assert "step 4" in checks["biped.collision"].detail
    assert checks["biped.collision"].value == pytest.approx(0.6)
    named = verify_footsteps(
        "w",
        plan,
        SMALL["obstacles"],
        (-3, -1),
        (3, 7),
        1.5,
        E_LAT,
        0.15,
        0.5,
        obstacle_names=["wall"],
    )
    assert "inside obstacle `wall`" in next(c for c in named if c.name == "biped.collision").detail


def test_verifier_accepts_a_foot_on_the_boundary_only_within_tol():
    plan = _good_plan()
    plan[4] = [1.0, 3.1]  # on the wall's right face
    assert _check(plan)["biped.collision"].ok
    plan[4] = [1.0 - 1e-3, 3.1]
    assert not _check(plan)["biped.collision"].ok


def test_verifier_rejects_broken_alternation():
    plan = _good_plan()
    plan[3] = [-0.3, 1.9]  # the right foot crosses over to the left of step 2
    checks = _check(plan)
    assert not checks["biped.alternation"].ok
    assert "step 3 (right)" in checks["biped.alternation"].detail


def test_verifier_rejects_a_step_too_long():
    plan = _good_plan()
    plan[5] = [1.6, 5.0]  # 1.9 ahead of step 4
    checks = _check(plan)
    assert not checks["biped.reach"].ok
    assert "step 5" in checks["biped.reach"].detail
    assert checks["biped.alternation"].ok


def test_verifier_rejects_wrong_start_goal_and_workspace():
    plan = _good_plan()
    assert not _check(plan, left=(-0.5, 0.0))["biped.start"].ok
    assert not _check(plan, goal=(0.0, 6.5))["biped.goal"].ok
    shifted = plan + np.array([0.0, 1.5])
    assert not _check(shifted)["biped.workspace"].ok
    bad = verify_footsteps("w", plan[:1], [], (-3, -1), (3, 7), 1.5, E_LAT, 0.15, 0.5)
    assert [c.ok for c in bad] == [False]

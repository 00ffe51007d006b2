"""Planar arm chains: build real MIPs, solve them with HiGHS and SCIP through both backends, and
check the pivots with the arm verifier; and the verifier rejecting hand-made wrong chains."""

from __future__ import annotations

import importlib.util
import itertools
from pathlib import Path

import numpy as np
import pytest

from m3pdsl.backends import Status, solve
from m3pdsl.compiler import compile_text
from m3pdsl.compiler.lower import lower
from m3pdsl.geometry.regions import Region, safe_regions
from m3pdsl.geometry.shapes import box, distance_to_point, polygon
from m3pdsl.model import FlatModel
from m3pdsl.pipeline import solve_mission
from m3pdsl.primitives.common import add_fixed
from m3pdsl.primitives.ik import (
    DEFAULT_FACETS,
    FACET_LADDER,
    add_base_target,
    add_chain,
    add_chain_posture,
    add_chain_side,
    facets_for_room,
    find_witness,
    length_error_bound,
    length_ratio_bounds,
    projection_shift_bound,
    sector_triangles,
    side_strip_box,
    witness_regions,
)
from m3pdsl.verify.arm import project_chain, segment_depth, verify_chain
from m3pdsl.verify.mission import ArmPlan, Plan, verify_mission

LO, HI = (-2.0, -2.0), (2.0, 2.0)
OBSTACLES = {
    "top": box((-0.1, -0.2), (0.7, 0.7)),
    "second": box((0.2, -1.3), (1.2, -0.6)),
}
LINKS = [0.9, 1.0, 0.4, 0.5, 0.6]
BASE, TARGET = (-1.6, -1.4), (0.6, 0.8)


@pytest.fixture(scope="module")
def regions():
    return safe_regions(LO, HI, list(OBSTACLES.values()), [BASE, TARGET])


def solve_arm(regions, facets=8, samples=4, backend="cvxpy", solver="highs", **kw):
    side = kw.pop("side", None)
    model = FlatModel("arm")
    chain = add_chain(model, "arm", LINKS, regions, LO, HI, facets, samples, **kw)
    add_base_target(model, "arm", chain, BASE, TARGET)
    if side is not None:  # (obstacle name, side)
        strip = side_strip_box(OBSTACLES[side[0]], side[1], LO, HI)
        add_chain_side(model, "arm.side", chain, *strip, LO, HI)
    result = solve(model, backend=backend, solver=solver, time_limit=60)
    return model, chain, result


def failed(checks):
    return [c for c in checks if not c.ok]


# --------------------------------------------------------------------------------------------
# the relaxation


@pytest.mark.parametrize("facets", [3, 4, 8, 16, 32])
def test_sector_triangles_bound_the_circle(facets):
    tri = sector_triangles(facets)
    rmin, rmax = length_ratio_bounds(facets)
    norms = np.linalg.norm(tri, axis=2)
    assert norms.max() == pytest.approx(rmax)
    chord_mid = np.linalg.norm(tri[:, :2].mean(axis=1), axis=1)
    assert chord_mid == pytest.approx(np.full(facets, rmin))
    assert length_error_bound(facets) == pytest.approx(1 / np.cos(np.pi / facets) - 1)
    assert length_error_bound(DEFAULT_FACETS) < 0.021


def test_bad_arguments_are_refused(regions):
    model = FlatModel()
    with pytest.raises(ValueError, match="positive lengths"):
        add_chain(model, "a", [1.0, -1.0], regions, LO, HI, 8, 2)
    with pytest.raises(ValueError, match="facets"):
        add_chain(model, "b", [1.0], regions, LO, HI, 2, 2)
    with pytest.raises(ValueError, match="rotation formulation"):
        add_chain(model, "c", [1.0], regions, LO, HI, 8, 2, rotation="sos")
    with pytest.raises(ValueError, match="planar"):
        add_chain(model, "d", [1.0], regions, (0, 0, 0), (1, 1, 1), 8, 2)


def test_chain_handles_and_call_log(regions):
    model = FlatModel()
    chain = add_chain(model, "arm", LINKS, regions, LO, HI, 8, 3)
    add_base_target(model, "arm", chain, BASE, TARGET)
    L = len(LINKS)
    assert chain.P.shape == (L + 1, 2) and chain.U.shape == (L, 2)
    assert chain.Z.shape == (L, 8) and chain.H.shape == (L * 4, len(regions))
    assert list(chain.base) == list(chain.P.index[0]) and list(chain.tip) == list(chain.P.index[-1])
    pts = chain.points_columns()
    assert pts.shape == (L * 4 + 1, 2)
    assert list(pts[::4].reshape(-1)) == list(chain.P.index.reshape(-1))
    segs = chain.subsegments()
    assert len(segs) == L * 4 and all(a.shape == (2,) for a, _ in segs)
    assert all(list(b) == list(a2) for (_, b), (a2, _) in itertools.pairwise(segs))
    assert model.call_log == [
        "initialize_kinematic_problem",
        "add_kinematic_constraints",
        "add_collision_free_constraints",
        "add_base_target_constraints",
    ]


# --------------------------------------------------------------------------------------------
# solving and verifying


@pytest.mark.parametrize(
    ("backend", "solver"),
    [("cvxpy", "highs"), ("pyomo", "highs"), ("cvxpy", "scip"), ("pyomo", "scip")],
)
def test_two_obstacle_arm_solves_and_verifies(regions, backend, solver):
    _, chain, res = solve_arm(regions, 16, 4, backend, solver, projection_clearance=True)
    assert res.status.has_solution, res.message
    P = res.value(chain.P)
    checks = verify_chain("arm", P, LINKS, OBSTACLES, LO, HI, base=BASE, target=TARGET, facets=16)
    assert not failed(checks), [c.detail for c in failed(checks)]
    names = {c.name for c in checks}
    assert {"base", "target", "link_length", "workspace", "collision", "projection"} <= names


def relaxed_checks_hold(checks, links, facets):
    """Everything but the projection holds, and the projection moves the tip within the bound."""
    assert not [c for c in failed(checks) if c.name != "projection"], [
        c.detail for c in failed(checks)
    ]
    proj = next(c for c in checks if c.name == "projection")
    assert proj.value <= projection_shift_bound(links, facets) + 1e-6


@pytest.mark.parametrize("rotation", ["hull", "bigm"])
@pytest.mark.parametrize("facets", [4, 8, DEFAULT_FACETS])
def test_rotation_encodings_keep_lengths_within_the_bound(regions, rotation, facets):
    _, chain, res = solve_arm(regions, facets, 2, rotation=rotation, safety=0.02)
    assert res.status.has_solution, res.message
    U = res.value(chain.U)
    rmin, rmax = length_ratio_bounds(facets)
    norms = np.linalg.norm(U, axis=1)
    assert np.all(norms >= rmin - 1e-6) and np.all(norms <= rmax + 1e-6)
    checks = verify_chain("arm", res.value(chain.P), LINKS, OBSTACLES, LO, HI, BASE, TARGET, facets)
    relaxed_checks_hold(checks, LINKS, facets)


def test_mission_as_written_in_the_paper(regions):
    # ik_two_obstacles.m3p: facets 8, samples 10, no margin
    _, chain, res = solve_arm(regions, 8, 10)
    assert res.status.has_solution, res.message
    checks = verify_chain("arm", res.value(chain.P), LINKS, OBSTACLES, LO, HI, BASE, TARGET, 8)
    relaxed_checks_hold(checks, LINKS, 8)


def test_too_few_facets_for_projection_clearance_is_infeasible(regions):
    # the target is 0.1 above `top`: the projected tip may drift 0.28 at 8 facets, 0.067 at 16
    assert projection_shift_bound(LINKS, 8) > 0.1 > projection_shift_bound(LINKS, 16)
    _, _, res = solve_arm(regions, 8, 4, projection_clearance=True)
    assert res.status is Status.INFEASIBLE


def test_one_region_per_link_without_samples(regions):
    # each whole link in one convex region: feasible with the slack of 8 facets
    _, chain, res = solve_arm(regions, 8, 0)
    assert res.status.has_solution, res.message
    checks = verify_chain("arm", res.value(chain.P), LINKS, OBSTACLES, LO, HI, BASE, TARGET, 8)
    relaxed_checks_hold(checks, LINKS, 8)


@pytest.mark.parametrize("side", ["left", "above"])
def test_side_style_puts_a_point_of_the_chain_in_the_strip(regions, side):
    # no side box among the regions: one collision point of the chain in the strip beyond the
    # side (`side_strip_box`), the projected chain clear as well
    model, chain, res = solve_arm(
        regions, 16, 4, side=("top", side), safety=0.01, projection_clearance=True
    )
    assert res.status.has_solution, res.message
    sides = [(OBSTACLES["top"], side)]
    checks = verify_chain(
        "arm", res.value(chain.P), LINKS, OBSTACLES, LO, HI, BASE, TARGET, 16, sides=sides
    )
    assert not failed(checks), [c.detail for c in failed(checks)]
    assert next(c for c in checks if c.name == "side").ok
    # the points the binaries pick are collision points inside the strip
    S = res.value(model.block("arm.side.S")).reshape(-1)
    picked = res.x[chain.points_columns()[S > 0.5]]
    lo, hi = side_strip_box(OBSTACLES["top"], side, LO, HI)
    assert picked.size and np.all((picked >= lo - 1e-6) & (picked <= hi + 1e-6))


def test_side_out_of_reach_is_infeasible():
    # the right side of `top` cannot be visited on the way to a target 0.1 above it
    regs = safe_regions(LO, HI, list(OBSTACLES.values()), [BASE, TARGET])
    _, _, res = solve_arm(regs, 16, 4, side=("top", "right"))
    assert res.status is Status.INFEASIBLE
    _, _, free = solve_arm(regs, 16, 4)
    assert free.status.has_solution


def _fixed_chain(pivots, side, samples=2):
    """A chain fixed to `pivots` (links their own lengths, one region: the whole workspace) with
    the side rows of `side` of `top`: feasible exactly when a collision point is in the strip."""
    P = np.asarray(pivots, float)
    links = np.linalg.norm(np.diff(P, axis=0), axis=1)
    model = FlatModel("fixed")
    ws = [Region(np.vstack([np.eye(2), -np.eye(2)]), np.r_[HI, np.negative(LO)], "ws")]
    chain = add_chain(model, "arm", links, ws, LO, HI, 16, samples)
    add_fixed(model, "arm.fixed", chain.P.index, P)
    add_chain_side(
        model, "arm.side", chain, *side_strip_box(OBSTACLES["top"], side, LO, HI), LO, HI
    )
    return solve(model, time_limit=60)


# the chain of the issue: it passes `top` on the left (pivot 2 is in the strip) and verifies
ISSUE_CHAIN = [
    (-1.6, -1.4),
    (-1.187, -0.6),
    (-0.655, 0.246),
    (-0.397, 0.552),
    (0.002, 0.853),
    (0.6, 0.8),
]

ARM_MISSION = """
workspace [-2, 2] x [-2, 2]
obstacle top = box (-0.1, -0.2) .. (0.7, 0.7)
obstacle second = box (0.2, -1.3) .. (1.2, -0.6)
agent arm : arm {
  links [0.9, 1, 0.4, 0.5, 0.6]
  base (-1.6, -1.4)
  target (0.6, 0.8)
  samples 2
  pass SIDE
}
"""


def test_the_side_rows_accept_the_issues_chain_where_the_verifier_does():
    # the verifier's side check and the MIP's rows agree on every side of `top` for the chain
    # fixed: it meets `left` (pivot 2) and `above` (pivot 4), not `right` nor `below`
    for side, want in (("left", True), ("above", True), ("right", False), ("below", False)):
        checks = verify_chain(
            "arm", ISSUE_CHAIN, LINKS, OBSTACLES, LO, HI, sides=[(OBSTACLES["top"], side)]
        )
        assert next(c for c in checks if c.name == "side").ok is want, side
        res = _fixed_chain(ISSUE_CHAIN, side)
        assert res.status is (Status.OPTIMAL if want else Status.INFEASIBLE), (side, res.status)


def test_the_issues_chain_verifies_and_the_mission_solves_with_pass_left():
    mission = compile_text(ARM_MISSION.replace("SIDE", "left of top"))
    plan = Plan(arms={"arm": ArmPlan(np.asarray(ISSUE_CHAIN), DEFAULT_FACETS)})
    assert verify_mission(mission, plan).ok
    low = lower(mission)
    assert low.infeasible is None
    sol = solve_mission(mission, time_limit=60)
    assert sol.verified, sol.verdict.summary()
    side = next(c for c in sol.verdict.checks if c.name == "side")
    assert side.ok and "left strip" in side.detail


def test_an_arm_side_needs_no_room_for_a_side_box():
    # `pebble` blocks the left side box of `top` (no room at any width the pipeline tries), but
    # not the strip: an arm is not refused, a UAV still is
    pebble = "obstacle pebble = box (-0.3, -0.3) .. (-0.2, -0.15)\nagent arm"
    text = ARM_MISSION.replace("SIDE", "left of top").replace("agent arm", pebble)
    mission = compile_text(text)
    assert lower(mission).infeasible is None
    sol = solve_mission(mission, time_limit=60)
    assert sol.verified, sol.verdict.summary()
    uav = text + "agent drone : uav {\n  start (-1.8, 1.8)\n  goal (-1.8, -1.0)\n"
    uav += "  pass left of top\n}\n"
    assert "no room to pass left of `top`" in (lower(compile_text(uav)).infeasible or "")


def test_a_side_the_arm_cannot_reach_is_still_refused():
    # out of reach of base and target: proved before solving (a side within reach that the
    # chain cannot get around to: `test_side_out_of_reach_is_infeasible`, and `pass right of
    # top` in tests/solve/test_solve_modalities.py)
    sol = solve_mission(compile_text(ARM_MISSION.replace("SIDE", "right of second")), time_limit=60)
    assert sol.status is Status.INFEASIBLE
    assert "cannot `pass right of second`" in sol.message


def test_posture_objective_is_the_l1_bend_between_links(regions):
    model = FlatModel("arm")
    chain = add_chain(model, "arm", LINKS, regions, LO, HI, 16, 2, projection_clearance=True)
    add_base_target(model, "arm", chain, BASE, TARGET)
    add_chain_posture(model, "arm.posture", chain, 1.0)
    res = solve(model, time_limit=60)
    assert res.status is Status.OPTIMAL, res.message
    U = res.value(chain.U)
    assert res.objective == pytest.approx(np.abs(np.diff(U, axis=0)).sum(), abs=1e-5)
    checks = verify_chain("arm", res.value(chain.P), LINKS, OBSTACLES, LO, HI, BASE, TARGET, 16)
    assert not failed(checks), [c.detail for c in failed(checks)]
    assert "add_objective" in model.call_log


def test_enclosed_target_is_infeasible():
    walls = [box((0.8, 0.8), (2.0, 1.0)), box((0.8, 0.8), (1.0, 2.0))]
    base, target = (0.0, 0.0), (1.5, 1.5)  # within reach, but walled in with the corner
    regs = safe_regions(LO, HI, walls, [base, target])
    model = FlatModel()
    chain = add_chain(model, "arm", LINKS, regs, LO, HI, 8, 2)
    add_base_target(model, "arm", chain, base, target)
    res = solve(model, time_limit=60)
    assert res.status is Status.INFEASIBLE, res.message


def test_target_out_of_reach_is_infeasible(regions):
    model = FlatModel()
    chain = add_chain(model, "arm", [0.5, 0.5], regions, LO, HI, 8, 2)
    add_base_target(model, "arm", chain, BASE, TARGET)
    assert solve(model, time_limit=60).status is Status.INFEASIBLE


# --------------------------------------------------------------------------------------------
# the verifier on hand-made chains


LEFT_ANGLES = [np.pi / 2, np.pi / 2, 0.0, np.pi / 2, 0.0]  # up the left side, clear of both


def exact_chain(base, angles, links=LINKS):
    steps = np.column_stack([np.cos(angles), np.sin(angles)]) * np.asarray(links)[:, None]
    return np.vstack([base, np.asarray(base) + np.cumsum(steps, axis=0)])


def test_segment_depth_is_exact_between_samples():
    sq = box((0, 0), (1, 1))
    depth, where = segment_depth((-0.5, 0.5), (1.5, 0.5), sq)
    assert depth == pytest.approx(0.5) and where == pytest.approx([0.5, 0.5])
    # clips a corner: both ends and any coarse samples are outside
    depth, _ = segment_depth((-0.1, 0.9), (0.1, 1.1), sq)
    assert depth == pytest.approx(0.0, abs=1e-12)
    depth, _ = segment_depth((-0.1, 0.85), (0.15, 1.1), sq)
    assert depth > 0.0
    depth, _ = segment_depth((0.0, 1.0), (1.0, 1.0), sq)  # along a face: touching
    assert depth == pytest.approx(0.0, abs=1e-12)
    tri = polygon([(0, 0), (2, 0), (0, 2)])
    depth, _ = segment_depth((2, 2), (3, 3), tri)
    assert depth < 0


def test_exact_chain_with_no_target_passes():
    P = exact_chain((-1.6, -1.4), LEFT_ANGLES)
    checks = verify_chain("arm", P, LINKS, OBSTACLES, LO, HI, base=(-1.6, -1.4))
    assert not failed(checks), [c.detail for c in failed(checks)]
    proj = next(c for c in checks if c.name == "projection")
    assert proj.value == pytest.approx(0.0, abs=1e-12)


def test_link_through_an_obstacle_is_rejected():
    # pivots all outside `top`, link 3 cuts straight through it
    P = np.array([[-1.6, -1.4], [-1.6, -0.5], [-0.6, 0.25], [-0.2, 0.25], [0.3, 0.25]])
    links = np.linalg.norm(np.diff(P, axis=0), axis=1)
    P[-1] = [1.0, 0.25]
    links[-1] = 1.2
    checks = verify_chain("arm", P, links, OBSTACLES, LO, HI)
    bad = failed(checks)
    assert any(c.name == "collision" and "`top`" in c.detail for c in bad), bad
    hit = next(c for c in bad if c.name == "collision")
    assert "link 4" in hit.detail and hit.value == pytest.approx(0.4)
    assert all(c.agent == "arm" for c in checks)


def test_corner_cut_is_rejected_even_with_pivots_outside():
    P = np.array([[-0.4, 0.35], [0.1, 0.85]])  # clips the corner (-0.1, 0.7) of `top`
    checks = verify_chain("arm", P, [np.hypot(0.5, 0.5)], OBSTACLES, LO, HI)
    hit = [c for c in failed(checks) if c.name == "collision"]
    assert len(hit) == 1 and hit[0].value == pytest.approx(0.025)


def test_wrong_length_and_missed_target_are_rejected():
    angles = LEFT_ANGLES
    P = exact_chain((-1.6, -1.4), angles)
    wrong = list(LINKS)
    wrong[1] = 1.3
    checks = verify_chain("arm", P, wrong, OBSTACLES, LO, HI, (-1.6, -1.4), TARGET, facets=8)
    bad = {c.name: c for c in failed(checks)}
    assert "link_length" in bad and "link 2" in bad["link_length"].detail
    assert bad["link_length"].value == pytest.approx(0.3 / 1.3)
    assert "target" in bad and "base" not in bad
    # 5% short is within the 8-facet bound, not within tol
    P = exact_chain((-1.6, -1.4), angles, np.asarray(LINKS) * 0.95)
    assert not failed(verify_chain("arm", P, LINKS, OBSTACLES, LO, HI, facets=8))
    assert "link_length" in {
        c.name for c in failed(verify_chain("arm", P, LINKS, OBSTACLES, LO, HI))
    }


def test_projection_that_collides_is_rejected():
    # the relaxed chain is clear of `top` by a little; exact lengths push the tip link into it
    P = np.array([[-1.0, 0.3], [-0.5, 0.3], [-0.12, 0.3]])
    links = [0.5, 0.38 * 1.08]
    checks = verify_chain("arm", P, links, OBSTACLES, LO, HI, facets=8)
    bad = {c.name: c for c in failed(checks)}
    assert set(bad) == {"projection"}, [c.detail for c in failed(checks)]
    assert "`top`" in bad["projection"].detail
    assert bad["projection"].value == pytest.approx(0.38 * 0.08)
    assert project_chain(P, links)[-1] == pytest.approx([-0.5 + 0.38 * 1.08, 0.3])


def test_workspace_and_shape_are_checked():
    P = np.array([[-1.6, -1.4], [-1.6, -2.3]])
    bad = failed(verify_chain("arm", P, [0.9], OBSTACLES, LO, HI))
    assert any(c.name == "workspace" and "pivot 1" in c.detail for c in bad)
    bad = failed(verify_chain("arm", np.zeros((3, 2)), LINKS, OBSTACLES, LO, HI))
    assert [c.name for c in bad] == ["pivots"]


def test_side_is_rejected_when_the_chain_stays_away():
    P = exact_chain((-1.6, -1.4), LEFT_ANGLES)
    sides = [(OBSTACLES["second"], "above"), (OBSTACLES["top"], "right")]
    checks = verify_chain("arm", P, LINKS, OBSTACLES, LO, HI, sides=sides)
    side = [c for c in checks if c.name == "side"]
    assert [c.ok for c in side] == [False, False]
    P2 = np.array([[-1.6, -1.4], [0.0, -0.4], [1.0, -0.4]])
    lk = np.linalg.norm(np.diff(P2, axis=0), axis=1)
    ok = verify_chain("arm", P2, lk, OBSTACLES, LO, HI, sides=sides)
    assert [c.ok for c in ok if c.name == "side"] == [True, False]


# --------------------------------------------------------------------------------------------
# witness chains: the lowering's own exact chain, its regions and the facets it asks for (#25)

SHELF = """
workspace [-2, 2] x [-2, 2]
obstacle shelf = box (0.2, 0.3) .. (1.4, 0.5)
obstacle post = box (-0.9, -1.2) .. (-0.6, 0.8)
agent arm : arm { links [1, 0.8, 0.9] base (0, -1.2) target (0.9, 0.9) }
satisfy
"""
SHELF_OBS = [box((0.2, 0.3), (1.4, 0.5)), box((-0.9, -1.2), (-0.6, 0.8))]
SHELF_ARM = ([1.0, 0.8, 0.9], (0.0, -1.2), (0.9, 0.9))

# drawn by benchmarks/arm_witness.py (seed 0: #16, #20, #27 infeasible at 16 facets and
# feasible at 32 before the witness, #17 infeasible at both; seed 2 with --gap 0.003 0.04:
# #3 and #8, infeasible at 16, 32 and 64, the last now at 48 facets)
WITNESSED = [
    "obstacle o0 = box (0.51, 0.91) .. (1.22, 1.37)\nobstacle o1 = box (0.01, 0.04) .. (0.67, 0.37)\n"
    "obstacle o2 = box (-0.67, 0.4) .. (0.06, 0.94)\n"
    "agent arm : arm { links [1.05, 0.57, 0.59] base (-0.42, 1.5) target (0.859755, -0.126919) }",
    "obstacle o0 = box (-1.45, 0.52) .. (-0.71, 0.95)\nobstacle o1 = box (-2, -0.13) .. (-1.85, 0.51)\n"
    "obstacle o2 = box (-2, -0.58) .. (-1.52, -0.17)\n"
    "agent arm : arm { links [0.61, 0.72] base (-1.54, 1.05) target (-1.362844, -0.160678) }",
    "obstacle o0 = box (-1.08, 0.18) .. (-0.49, 0.93)\nobstacle o1 = box (-0.86, -0.86) .. (-0.34, -0.58)\n"
    "agent arm : arm { links [0.49, 0.48, 0.77] base (0.23, 0.06) target (-1.075124, -0.663796) }",
    "obstacle o0 = box (0.38, -0.44) .. (0.61, -0.16)\nobstacle o1 = box (0.97, 0.03) .. (1.76, 0.91)\n"
    "obstacle o2 = box (1.28, -1.14) .. (2, -0.33)\n"
    "agent arm : arm { links [1.01, 0.73, 0.42, 0.92] base (0.99, 1.58) target (1.189280, -1.178670) }",
    "obstacle o0 = box (1.64, -0.74) .. (1.9, -0.43)\nobstacle o1 = box (1.01, -0.58) .. (1.46, 0.07)\n"
    "agent arm : arm { links [1.09, 1.07] base (1.66, -0.87) target (1.449947, 1.268348) }",
    "obstacle o0 = box (0.71, -1.57) .. (1.5, -1.26)\nobstacle o1 = box (0.27, -0.87) .. (0.99, -0.36)\n"
    "obstacle o2 = box (1.24, -0.12) .. (1.5, 0.36)\n"
    "agent arm : arm { links [0.72, 0.5, 1.05] base (0.5, -1.38) target (1.288755, 0.563425) }",
]


def witnessed(body: str) -> str:
    return "workspace [-2, 2] x [-2, 2]\n" + body + "\nsatisfy\n"


def test_a_witness_has_exact_lengths_and_passes_the_verifier():
    links, base, target = SHELF_ARM
    w = find_witness(links, base, target, SHELF_OBS, LO, HI)
    assert w is not None and w.pivots.shape == (4, 2)
    assert np.linalg.norm(np.diff(w.pivots, axis=0), axis=1) == pytest.approx(links, abs=1e-9)
    assert w.pivots[0] == pytest.approx(base) and w.pivots[-1] == pytest.approx(target)
    assert w.clearance > 0 and w.room == pytest.approx(np.min(w.gaps / np.cumsum(links)))
    checks = verify_chain("arm", w.pivots, links, SHELF_OBS, LO, HI, base, target)
    assert not failed(checks), [c.detail for c in failed(checks)]
    # each link's gap is a lower bound on its Euclidean distance to the obstacles
    t = np.linspace(0.0, 1.0, 201)[:, None]
    for i in range(len(links)):
        pts = (1 - t) * w.pivots[i] + t * w.pivots[i + 1]
        dist = min(distance_to_point(o, p) for o in SHELF_OBS for p in pts)
        assert 0 < w.gaps[i] <= dist + 1e-9
    again = find_witness(links, base, target, SHELF_OBS, LO, HI)
    assert np.array_equal(again.pivots, w.pivots)  # deterministic


def test_witness_regions_hold_their_link_and_meet_no_obstacle():
    links, base, target = SHELF_ARM
    w = find_witness(links, base, target, SHELF_OBS, LO, HI)
    regs = witness_regions(w, LO, HI, "witness")
    assert len(regs) == len(links)
    for i, r in enumerate(regs):
        norms = np.linalg.norm(r.A, axis=1)
        for p in w.pivots[i : i + 2]:
            assert np.all(r.A @ p <= r.b - w.gaps[i] * norms + 1e-9)
        for o in SHELF_OBS:
            both = Region(np.vstack([r.A, o.A]), np.concatenate([r.b, o.b]), "both")
            assert both.chebyshev_center()[1] <= 1e-9


def test_no_witness_for_a_walled_in_target():
    walls = [box((0.8, 0.8), (2.0, 1.0)), box((0.8, 0.8), (1.0, 2.0))]
    assert find_witness(LINKS, (0.0, 0.0), (1.5, 1.5), walls, LO, HI) is None
    assert find_witness([0.5, 0.5], BASE, TARGET, [], LO, HI) is None  # out of reach
    one = find_witness([0.5], (0.0, 0.0), (0.3, 0.4), [], LO, HI)
    assert one is not None and one.pivots[-1] == pytest.approx([0.3, 0.4])


def test_facets_rise_only_as_far_as_the_witness_needs():
    assert facets_for_room(1.0) == DEFAULT_FACETS == FACET_LADDER[0]
    assert facets_for_room(1e-9) == FACET_LADDER[-1]
    rooms = np.geomspace(1e-4, 0.1, 40)
    picked = [facets_for_room(r) for r in rooms]
    assert picked == sorted(picked, reverse=True)
    for r, n in zip(rooms, picked, strict=True):
        if n != FACET_LADDER[-1]:
            assert length_error_bound(n) <= r
        if n != FACET_LADDER[0]:
            smaller = FACET_LADDER[FACET_LADDER.index(n) - 1]
            assert length_error_bound(smaller) > 0.9 * r


def test_the_iris_cover_alone_misses_the_shelf_passage():
    """The cause of #25's shelf: no IRIS region holds the chain where it passes over the
    shelf's corner, whatever the facets and without any projection clearance; one region per
    link of the witness chain gives it room at the default 16 facets."""
    links, base, target = SHELF_ARM
    iris = safe_regions(LO, HI, SHELF_OBS, [base, target], max_regions=8)
    for facets in (16, 32):
        model = FlatModel("arm")
        chain = add_chain(model, "arm", links, iris, LO, HI, facets, 4)
        add_base_target(model, "arm", chain, base, target)
        assert solve(model, time_limit=60).status is Status.INFEASIBLE
    w = find_witness(links, base, target, SHELF_OBS, LO, HI)
    assert facets_for_room(w.room) == 16
    regs = iris + witness_regions(w, LO, HI, "witness")
    model = FlatModel("arm")
    chain = add_chain(model, "arm", links, regs, LO, HI, 16, 4, projection_clearance=True)
    add_base_target(model, "arm", chain, base, target)
    res = solve(model, time_limit=60)
    assert res.status.has_solution, res.message
    checks = verify_chain("arm", res.value(chain.P), links, SHELF_OBS, LO, HI, base, target, 16)
    assert not failed(checks), [c.detail for c in failed(checks)]


def test_the_shelf_mission_solves_and_verifies_at_the_defaults():
    # a box world: the exact cover of its free space (`box_cover`) holds the passage at once
    sol = solve_mission(compile_text(SHELF), time_limit=60)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()
    assert sol.lowered.region_source == "cover" and not sol.refinement
    # with the paper's IRIS cover (a region count given by hand, the default one) it has no
    # plan; the first refinement adds the witness's regions
    iris = SHELF.replace("satisfy", "discretize { regions 8 }\nsatisfy")
    sol = solve_mission(compile_text(iris), time_limit=60)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()
    assert sol.lowered.region_source == "iris"
    assert len(sol.refinement) == 2 and "arm" in sol.lowered.witnesses
    assert "arm" not in lower(compile_text(iris)).witnesses  # the paper's MIP, the handbook's


@pytest.mark.parametrize("body", WITNESSED, ids=[f"m{i}" for i in range(len(WITNESSED))])
def test_witnessed_thin_passages_solve_at_the_defaults(body):
    sol = solve_mission(compile_text(witnessed(body)), time_limit=60)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()


def test_facets_the_mission_gives_stay_and_the_default_rises_where_needed():
    text = witnessed(WITNESSED[-1])
    low = lower(compile_text(text), witnesses=True)
    w = low.witnesses["arm"]
    assert low.chains["arm"].facets == facets_for_room(w.room) > DEFAULT_FACETS
    assert length_error_bound(low.chains["arm"].facets) <= w.room
    fixed = lower(
        compile_text(text.replace(" }\nsatisfy", " facets 24 }\nsatisfy")), witnesses=True
    )
    assert fixed.chains["arm"].facets == 24


def _draw_module():
    spec = importlib.util.spec_from_file_location(
        "arm_witness", Path(__file__).resolve().parents[2] / "benchmarks" / "arm_witness.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_drawn_witnessed_missions_solve_and_verify():
    """A small sample of `benchmarks/arm_witness.py`: arms near boxes whose witness chain (drawn
    joint angles, exact lengths) passes `verify_mission`; each solves and verifies."""
    bench = _draw_module()
    rng = np.random.default_rng(7)
    for _ in range(6):
        text, P, _, _ = bench.draw_mission(rng, (0.005, 0.1))
        mission = compile_text(text)
        assert verify_mission(mission, Plan(arms={"arm": ArmPlan(P, 16)})).ok
        sol = solve_mission(mission, time_limit=60)
        assert sol.status.has_solution, f"{text}\n{sol.message}"
        assert sol.verified, sol.verdict.summary()


def test_a_grippers_side_in_the_papers_format_poses_the_same_mip():
    # the handbook's add_spatial_relation_constraints writes the lowering's side rows
    # (`ik.add_chain_side` on `SpatialStyle.strip`); a gripper's chain has no witness regions,
    # so the two models agree entry for entry
    from m3pdsl.translate.roundtrip import model_difference

    text = """
workspace [-3, 3] x [-3, 3]
obstacle shelf = box (-2.5, 1.2) .. (-1.2, 1.6)
obstacle post = box (0.2, -0.2) .. (0.5, 0.1)
object cup = polygon [(0.8, 0.6), (1.4, 0.6), (1.1, 1.2)]
agent grip : gripper {
  object cup
  links [0.9, 0.7, 0.5]
  base (-0.3, -0.6)
  friction 0.5
  count 3
  samples 2
  resolution 0.2
  pass above post
}
maximize robustness(grip)
"""
    assert model_difference(compile_text(text)) is None

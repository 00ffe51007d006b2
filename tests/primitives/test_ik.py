"""Planar arm chains: build real MIPs, solve them with HiGHS and SCIP through both backends, and
check the pivots with the arm verifier; and the verifier rejecting hand-made wrong chains."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from m3pdsl.backends import Status, solve
from m3pdsl.geometry.regions import safe_regions, side_boxes
from m3pdsl.geometry.shapes import box, polygon
from m3pdsl.model import FlatModel
from m3pdsl.primitives.ik import (
    DEFAULT_FACETS,
    add_base_target,
    add_chain,
    add_chain_posture,
    add_chain_side,
    length_error_bound,
    length_ratio_bounds,
    projection_shift_bound,
    sector_triangles,
)
from m3pdsl.verify.arm import project_chain, segment_depth, verify_chain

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
    if side is not None:
        add_chain_side(model, "arm.side", chain, side)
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


@pytest.mark.parametrize(("side", "clear"), [("left", False), ("above", True)])
def test_side_style_puts_the_chain_beside_the_obstacle(side, clear):
    obs = list(OBSTACLES.values())
    sb = side_boxes(OBSTACLES["top"], side, "top", LO, HI, 0.2, obs)
    assert not isinstance(sb, str), sb
    regs = [*safe_regions(LO, HI, obs, [BASE, TARGET]), sb.main]
    _, chain, res = solve_arm(
        regs, 16, 4, side=len(regs) - 1, safety=0.01, projection_clearance=clear
    )
    assert res.status.has_solution, res.message
    sides = [(OBSTACLES["top"], side)]
    checks = verify_chain(
        "arm", res.value(chain.P), LINKS, OBSTACLES, LO, HI, BASE, TARGET, 16, sides=sides
    )
    if clear:
        assert not failed(checks), [c.detail for c in failed(checks)]
    else:
        relaxed_checks_hold(checks, LINKS, 16)
    assert next(c for c in checks if c.name == "side").ok


def test_side_out_of_reach_is_infeasible():
    # the right side of `top` cannot be visited on the way to a target 0.1 above it
    obs = list(OBSTACLES.values())
    sb = side_boxes(OBSTACLES["top"], "right", "top", LO, HI, 0.2, obs)
    regs = [*safe_regions(LO, HI, obs, [BASE, TARGET]), sb.main]
    _, _, res = solve_arm(regs, 16, 4, side=len(regs) - 1)
    assert res.status is Status.INFEASIBLE
    _, _, free = solve_arm(regs, 16, 4)
    assert free.status.has_solution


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

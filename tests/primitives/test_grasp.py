"""Finger selection and grasp primitives: real MIPs solved by HiGHS and SCIP through both backends,
checked by the independent grasp verifier (which must also reject bad contacts)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from m3pdsl.backends import Status, solve
from m3pdsl.compiler import load_mission
from m3pdsl.geometry import shapes
from m3pdsl.geometry.objects import sample_boundary, wrench_frame
from m3pdsl.model import FlatModel
from m3pdsl.primitives import grasp
from m3pdsl.primitives.common import add_equal, add_fixed
from m3pdsl.primitives.uav import add_abs_objective
from m3pdsl.verify.grasp import (
    robustness_radius,
    verify_contacts,
    verify_segments_outside,
)

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
PAIRS = [("cvxpy", "highs"), ("pyomo", "highs"), ("cvxpy", "scip"), ("pyomo", "scip")]


def _object(mission_file: str) -> tuple[shapes.ConvexShape, object]:
    mission = load_mission(MISSIONS / mission_file)
    obj = mission.objects[0]
    return shapes.polygon(obj.shape.vertices), mission.agents[0]


PENTAGON, HAND = _object("fingers_pentagon.m3p")
TRIANGLE, GRIP = _object("grasp_triangle.m3p")


def _finger_selection(shape, count, friction, resolution, sense="maximize"):
    cand = sample_boundary(shape, resolution)
    model = FlatModel("fingers", sense=sense)
    sel = grasp.add_contact_selection(model, "hand", cand, count)
    rho = grasp.add_wrench(model, "hand", sel, shape, friction)
    grasp.add_robustness(model, "hand.robustness", rho, 1.0 if sense == "maximize" else -1.0)
    return model, sel, rho


def _solve(model, backend="cvxpy", solver="highs"):
    res = solve(model, backend=backend, solver=solver, time_limit=60)
    assert res.status is Status.OPTIMAL, res.message
    assert model.violation(res.x).worst < 1e-6
    return res


def _assert_grasp(res, sel, rho, shape, friction):
    X = res.value(sel.X)
    chi = res.value(sel.chi)
    np.testing.assert_allclose(X, sel.candidates.points[chi > 0.5], atol=1e-7)
    checks = verify_contacts("hand", X, shape, friction)
    assert all(c.ok for c in checks), [c for c in checks if not c.ok]
    r = float(res.value(rho))
    radius = robustness_radius(X, shape, friction)
    inner = grasp.directions_inradius(grasp.wrench_directions())
    assert inner * r - 1e-6 <= radius <= r + 1e-6
    return X, r


# -- sampling --------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [PENTAGON, TRIANGLE, shapes.box((0, 0), (2, 1))])
def test_candidates_lie_on_faces_with_outward_normals_and_no_corners(shape):
    c = sample_boundary(shape, 0.1)
    A, b = shape.A, shape.b
    assert np.abs(np.einsum("ij,ij->i", A[c.faces], c.points) - b[c.faces]).max() < 1e-12
    assert np.allclose(c.normals, A[c.faces] / np.linalg.norm(A[c.faces], axis=1)[:, None])
    assert (c.points @ A.T <= b + 1e-12).all()
    to_corner = np.linalg.norm(c.points[:, None] - shape.vertices[None], axis=2).min()
    assert to_corner > 0.05
    gaps = np.linalg.norm(np.diff(c.points, axis=0), axis=1)[np.diff(c.faces) == 0]
    assert gaps.max() <= 0.1 + 1e-12 and np.ptp(gaps) < 0.05
    again = sample_boundary(shape, 0.1)
    assert np.array_equal(again.points, c.points) and np.array_equal(again.faces, c.faces)


def test_coarse_resolution_keeps_one_candidate_per_edge_midpoint():
    c = sample_boundary(PENTAGON, 10.0)
    assert len(c) == 5 and len(set(c.faces.tolist())) == 5
    mids = 0.5 * (PENTAGON.vertices + np.roll(PENTAGON.vertices, -1, axis=0))
    assert np.linalg.norm(c.points[:, None] - mids[None], axis=2).min(axis=1).max() < 1e-12


def test_wrench_frame_is_centroid_and_circumradius():
    centre, scale = wrench_frame(shapes.box((0, 0), (2, 1)))
    assert centre == pytest.approx([1.0, 0.5])
    assert scale == pytest.approx(np.hypot(1.0, 0.5))


# -- finger selection ----------------------------------------------------------------------


def test_paper_pentagon_coarse_four_fingers_force_closure():
    model, sel, rho = _finger_selection(PENTAGON, HAND.count, HAND.friction, 0.3)
    res = _solve(model)
    _, r = _assert_grasp(res, sel, rho, PENTAGON, HAND.friction)
    assert r == pytest.approx(1.866424, abs=1e-4)
    for call in (
        "build_finger_select_object",
        "sample_finger_contact_candidates",
        "initialize_finger_selection_problem",
        "add_contact_selection_constraints",
        "add_end_effector_constraints",
        "add_wrench_constraints",
        "add_objective",
    ):
        assert call in model.call_log


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["cvxpy", "pyomo"])
def test_paper_pentagon_at_the_missions_resolution(backend):
    model, sel, rho = _finger_selection(PENTAGON, HAND.count, HAND.friction, HAND.resolution)
    res = _solve(model, backend, "highs")
    _, r = _assert_grasp(res, sel, rho, PENTAGON, HAND.friction)
    assert r == pytest.approx(1.923230, abs=1e-4)


@pytest.mark.parametrize(("backend", "solver"), PAIRS)
def test_triangle_two_fingers_on_every_backend(backend, solver):
    resolution = 0.1 if solver == "highs" else 0.3
    model, sel, rho = _finger_selection(TRIANGLE, 2, 1.0, resolution)
    res = _solve(model, backend, solver)
    X, r = _assert_grasp(res, sel, rho, TRIANGLE, 1.0)
    assert r > 0.3
    assert X[0] != pytest.approx(X[1])


def test_triangle_three_fingers_with_the_missions_friction():
    model, sel, rho = _finger_selection(TRIANGLE, 3, GRIP.friction, 0.1)
    res = _solve(model)
    _, r = _assert_grasp(res, sel, rho, TRIANGLE, GRIP.friction)
    assert r == pytest.approx(0.670820, abs=1e-4)


def test_two_fingers_cannot_close_the_triangle_at_friction_one_half():
    """Apex 53.1 degrees, base angles 63.4: two contacts need atan(mu) > 26.57 degrees."""
    model, sel, rho = _finger_selection(TRIANGLE, 2, GRIP.friction, 0.1)
    res = _solve(model)
    assert float(res.value(rho)) == pytest.approx(0.0, abs=1e-7)
    closure = verify_contacts("hand", res.value(sel.X), TRIANGLE, GRIP.friction)[-1]
    assert closure.name == "force closure" and not closure.ok


def test_robustness_in_a_minimized_objective_has_negative_weight():
    up, _, rho_u = _finger_selection(TRIANGLE, 2, 1.0, 0.3)
    down, _, rho_d = _finger_selection(TRIANGLE, 2, 1.0, 0.3, sense="minimize")
    a, b = _solve(up), _solve(down)
    assert float(a.value(rho_u)) == pytest.approx(float(b.value(rho_d)), abs=1e-7)
    assert a.objective == pytest.approx(-b.objective, abs=1e-7)


def test_selection_rejects_more_fingers_than_candidates():
    with pytest.raises(ValueError, match="cannot select 6"):
        grasp.add_contact_selection(FlatModel(), "h", sample_boundary(TRIANGLE, 10.0), 6)


# -- verifier rejects ------------------------------------------------------------------------


def _failed(checks) -> set[str]:
    return {c.name for c in checks if not c.ok}


def test_verifier_rejects_two_frictionless_contacts_on_one_face():
    square = shapes.box((-1, -1), (1, 1))
    checks = verify_contacts("h", [(-0.5, -1.0), (0.5, -1.0)], square, friction=0.0)
    assert _failed(checks) == {"force closure"}
    assert "span only" in checks[-1].detail


def test_verifier_rejects_frictionless_antipodal_contacts_but_accepts_them_with_friction():
    square = shapes.box((-1, -1), (1, 1))
    pts = [(0.0, -1.0), (0.0, 1.0)]
    assert _failed(verify_contacts("h", pts, square, friction=0.0)) == {"force closure"}
    assert _failed(verify_contacts("h", pts, square, friction=0.5)) == set()
    assert robustness_radius(pts, square, 0.5) > 0.1


def test_verifier_rejects_a_contact_off_the_boundary():
    checks = verify_contacts("h", [(1.1, 0.6), (1.0, 0.8), (1.3, 0.9)], TRIANGLE, 1.0)
    assert {"contacts on boundary", "contact normals", "force closure"} <= _failed(checks)
    on_boundary = next(c for c in checks if c.name == "contacts on boundary")
    assert on_boundary.value == pytest.approx(0.2 / np.sqrt(5), abs=1e-9)


def test_verifier_rejects_duplicate_and_corner_contacts():
    dup = verify_contacts("h", [(1.1, 0.6), (1.1, 0.6), (1.25, 0.9)], TRIANGLE, 1.0)
    assert "contacts distinct" in _failed(dup)
    corner = verify_contacts("h", [(1.1, 1.2), (1.1, 0.6)], TRIANGLE, 1.0)
    assert {"contact normals", "force closure"} <= _failed(corner)


# -- object avoidance ------------------------------------------------------------------------

LOWER, UPPER = (-3.0, -3.0), (3.0, 3.0)


def _l1_to(model, name, cols, target, weight):
    """weight * |x - target|_1 over two columns, through a fixed copy of the target."""
    anchor = model.add_vars(f"{name}.target", 2)
    add_fixed(model, f"{name}.fix", anchor.index, target)
    n = model.num_vars
    A = sp.csr_matrix(
        (np.r_[1.0, 1.0, -1.0, -1.0], ([0, 1, 0, 1], np.r_[cols, anchor.index])), shape=(2, n)
    )
    add_abs_objective(model, name, A, weight)


def _chain_past_triangle(avoid: bool):
    model = FlatModel("avoid")
    P = model.add_vars("P", (3, 2), lb=LOWER, ub=UPPER)
    add_fixed(model, "ends", np.r_[P[0], P[2]], [0.5, 0.9, 1.7, 0.9])
    if avoid:
        grasp.add_object_avoidance(
            model, "links", [(P[0], P[1]), (P[1], P[2])], TRIANGLE, LOWER, UPPER
        )
    _l1_to(model, "pull", P[1], [1.1, 0.8], 1.0)
    res = _solve(model)
    return model, res.value(P)


def test_avoidance_keeps_a_pulled_chain_outside_the_triangle():
    model, P = _chain_past_triangle(avoid=True)
    assert P[1] == pytest.approx([1.1, 1.2], abs=1e-6)
    checks = verify_segments_outside("chain", [(P[0], P[1]), (P[1], P[2])], TRIANGLE)
    assert all(c.ok for c in checks), checks
    assert "add_collision_free_constraints" in model.call_log
    _, free = _chain_past_triangle(avoid=False)
    bad = verify_segments_outside("chain", [(free[0], free[1]), (free[1], free[2])], TRIANGLE)
    assert not bad[0].ok and bad[0].value > 0.1


def _fingers_with_links(approach: bool):
    cand = sample_boundary(TRIANGLE, 0.3)
    model = FlatModel("grip", sense="maximize")
    sel = grasp.add_contact_selection(model, "grip", cand, 2, modality="gripper")
    rho = grasp.add_wrench(model, "grip", sel, TRIANGLE, 1.0)
    grasp.add_robustness(model, "grip.robustness", rho)
    Q = model.add_vars("wrist", (2, 2), lb=LOWER, ub=UPPER)
    tips = model.add_vars("tip", (2, 2), lb=LOWER, ub=UPPER)
    for j in range(2):
        add_equal(model, f"tip{j}", tips[j], sel.contact(j))
        if approach:
            grasp.add_tip_on_contact_face(
                model, f"grip.approach{j}", sel, j, Q[j], TRIANGLE, LOWER, UPPER, margin=0.05
            )
        _l1_to(model, f"pull{j}", Q[j], [1.1, 0.8], -0.01)
    res = _solve(model)
    return res.value(Q), res.value(tips), res.value(sel.X)


def test_tip_link_approaches_its_contact_from_outside():
    Q, tips, X = _fingers_with_links(approach=True)
    assert tips == pytest.approx(X, abs=1e-7)
    assert all(c.ok for c in verify_contacts("grip", X, TRIANGLE, 1.0))
    for j in range(2):
        link = [(Q[j], tips[j])]
        assert verify_segments_outside("grip", link, TRIANGLE)[0].ok
        strict = verify_segments_outside("grip", link, TRIANGLE, allow_tip=False, clearance=0.01)
        assert not strict[0].ok
    Q_free, tips_free, _ = _fingers_with_links(approach=False)
    assert not verify_segments_outside("grip", [(Q_free[0], tips_free[0])], TRIANGLE)[0].ok

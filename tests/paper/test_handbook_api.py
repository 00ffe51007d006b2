"""The handbook's accepted input variants, its run log, the program's own variables, styles,
the grasp functions, solver choice and its error messages."""

from __future__ import annotations

import json

import cvxpy as cp
import numpy as np
import pytest

import m3pdsl.handbook as handbook
from m3pdsl.handbook.runner import main, run_program
from m3pdsl.handbook.session import HandbookError, reset_session
from m3pdsl.ir import models as ir
from m3pdsl.verify import verify_chain, verify_contacts, verify_uav
from m3pdsl.verify.grasp import verify_segments_outside

PAPER_API = [
    "generate_iris_regions",
    "augment_iris_regions",
    "initialize_trajectory_problem",
    "initialize_kinematic_problem",
    "initialize_footstep_problem",
    "initialize_finger_selection_problem",
    "initialize_grasp_problem",
    "build_finger_select_object",
    "sample_finger_contact_candidates",
    "build_grasp_object",
    "add_segment_assignment_constraints",
    "add_region_membership_constraints",
    "add_collision_free_constraints",
    "add_spatial_relation_constraints",
    "add_trajectory_continuity_constraints",
    "add_trajectory_endpoint_constraints",
    "add_reachability_constraints",
    "add_kinematic_constraints",
    "add_base_target_constraints",
    "add_contact_selection_constraints",
    "add_end_effector_constraints",
    "add_wrench_constraints",
    "add_objective",
    "solve_problem",
]

BOX = {"obst": {"lb": [[-0.5], [-0.5]], "ub": [[0.5], [0.5]], "style": "none"}}


def _mission(obstacle_map, start, goal, styles=()):
    return ir.Mission(
        workspace=ir.Workspace(lower=[-2, -2], upper=[2, 2]),
        obstacles=[
            ir.Obstacle(
                name=k,
                shape=ir.Box(lower=np.ravel(v["lb"]).tolist(), upper=np.ravel(v["ub"]).tolist()),
            )
            for k, v in obstacle_map.items()
        ],
        agents=[
            ir.UavAgent(
                name="u",
                start=start,
                goal=goal,
                instructions=[ir.Instruction(sequence=[s]) for s in styles],
            )
        ],
    )


def test_exports_exactly_the_papers_24_names():
    assert sorted(handbook.__all__) == sorted(PAPER_API)
    assert len(handbook.__all__) == 24
    assert all(callable(getattr(handbook, n)) for n in handbook.__all__)
    # the sandbox keeps its own copy, to tell a paper program without importing the handbook
    from m3pdsl.sandbox import PAPER_API as SANDBOX_API

    assert sorted(SANDBOX_API) == sorted(handbook.__all__)


def test_run_log_file_and_model_call_log(tmp_path):
    log = tmp_path / "run_log.txt"
    prog = """
regions, _, styles, keys = generate_iris_regions([-2, -2], [2, 2], [[-1.5, 0], [1.5, 0]], 4, om)
C, H, var_dict = initialize_trajectory_problem(3, len(regions))
cons = add_segment_assignment_constraints(H)
cons += add_region_membership_constraints(C, H, regions, 10.0)
cons += add_trajectory_continuity_constraints(C)
cons += add_trajectory_endpoint_constraints(C, [-1.5, 0], [1.5, 0])
status, cost, solution = solve_problem(cons, add_objective(["feasibility"]), var_dict)
"""
    r = run_program(f"om = {BOX!r}\n" + prog, run_log=log)
    want = [
        "generate_iris_regions",
        "initialize_trajectory_problem",
        "add_segment_assignment_constraints",
        "add_region_membership_constraints",
        "add_trajectory_continuity_constraints",
        "add_trajectory_endpoint_constraints",
        "add_objective",
        "solve_problem",
    ]
    assert r.calls == want
    assert log.read_text().split() == want
    assert r.session.model.call_log == want  # the primitives' own log lines are replaced
    assert handbook.call_log() == want  # what m3pdsl.sandbox reads
    assert r.namespace["status"] == "optimal"
    assert r.namespace["keys"] == ["obst"]


@pytest.mark.parametrize(
    "lb, ub",
    [
        ([[-0.5], [-0.5]], [[0.5], [0.5]]),
        ([-0.5, -0.5], [0.5, 0.5]),
        (np.array([[-0.5], [-0.5]]), np.array([[0.5], [0.5]])),
        (np.array([-0.5, -0.5]), np.array([0.5, 0.5])),
    ],
)
def test_obstacle_bound_formats_give_the_same_regions(lb, ub):
    reset_session()
    om = {"obst": {"lb": lb, "ub": ub, "style": "none"}}
    regions, plt, styles, keys = handbook.generate_iris_regions(
        np.array([-2.0, -2.0]), [2, 2], [[-1.5, 0.0], [1.5, 0.0]], 6, om
    )
    reset_session()
    ref, *_ = handbook.generate_iris_regions([-2, -2], [2, 2], [[-1.5, 0], [1.5, 0]], 6, BOX)
    assert len(regions) == len(ref)
    for a, b in zip(regions, ref, strict=True):
        assert a.A().shape[1] == 2 and a.b().ndim == 1
        np.testing.assert_allclose(a.A(), b.A())
        np.testing.assert_allclose(a.b(), b.b())
    np.testing.assert_allclose(plt[0], [[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    assert list(styles) == [] and keys == ["obst"]


def test_drake_regions_and_a_point_of_the_programs_own_as_goal():
    from pydrake.geometry.optimization import HPolyhedron

    reset_session()
    regions, *_ = handbook.generate_iris_regions([-2, -2], [2, 2], [[-1.5, 0], [1.5, 0]], 6, BOX)
    drake = [HPolyhedron(r.A(), r.b()) for r in regions]  # Drake's own regions are accepted
    C, H, _ = handbook.initialize_trajectory_problem(4, len(drake))
    meet = cp.Variable(2, name="meet")  # the program's own variable, adopted as a block
    offset = cp.Variable(2, name="offset")  # and an expression of another: equated in CVXPY
    cons = handbook.add_segment_assignment_constraints(H)
    cons += handbook.add_region_membership_constraints(C, H, drake, big_M=10.0)
    cons += handbook.add_trajectory_continuity_constraints(C)
    cons += handbook.add_trajectory_endpoint_constraints(C, meet + offset, [1.5, 0.0])
    cons += [meet == np.array([-1.5, 0.2]), offset == np.array([0.0, -0.2])]
    status, _, sol = handbook.solve_problem(
        cons, handbook.add_objective(["trajectory_smoothness"]), {"C": C, "meet": meet}
    )
    assert status in ("optimal", "feasible")
    np.testing.assert_allclose(sol["C"][0], [-1.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(sol["meet"], [-1.5, 0.2], atol=1e-6)
    verdict = verify_uav(_mission(BOX, [-1.5, 0.0], [1.5, 0.0]), {"u": sol["C"].reshape(-1, 4, 2)})
    assert verdict.ok, str(verdict)


def test_circle_style():
    om = {"o": {"lb": [-0.5, -0.5], "ub": [0.5, 0.5], "style": "circle_ccw"}}
    prog = f"""
om = {om!r}
regions, _, styles, _ = generate_iris_regions([-2, -2], [2, 2], [[-1.5, -1.5], [1.5, 1.5]], 4, om)
regions, styles = augment_iris_regions(regions, om, styles, 0.3)
C, H, var_dict = initialize_trajectory_problem(8, len(regions))
cons = add_segment_assignment_constraints(H)
cons += add_region_membership_constraints(C, H, regions, None)
cons += add_spatial_relation_constraints(H, styles)
cons += add_trajectory_continuity_constraints(C)
cons += add_trajectory_endpoint_constraints(C, [-1.5, -1.5], [1.5, 1.5])
status, cost, solution = solve_problem(cons, add_objective(["trajectory_length"]), var_dict)
"""
    ns = run_program(prog).namespace
    assert ns["status"] in ("optimal", "feasible")
    style = ir.Style(kind="circle", obstacle="o", direction="ccw")
    mission = _mission(om, [-1.5, -1.5], [1.5, 1.5], [style])
    verdict = verify_uav(mission, {"u": ns["solution"]["C"].reshape(-1, 4, 2)})
    assert verdict.ok, str(verdict)


GRASP = """
link_lengths = [1.0, 1.0, 0.8]
base = [-1.0, -1.5]
obj = build_grasp_object([[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]])
sampled_points, sampled_normals = sample_finger_contact_candidates(obj, 0.2, 0.0)
obstacle_map = {"obst1": {"lb": [-1.5, 0.5], "ub": [-0.8, 1.5], "style": "none"}}
iris_regions, _, styles, _ = generate_iris_regions([-3, -3], [3, 3], [base], 12, obstacle_map)
pivots, rotations, collision_points, var_dict = initialize_grasp_problem(link_lengths, 16, 3, base)
selection = var_dict["selection"]
constraints = []
constraints += add_base_target_constraints(pivots[0], pivots[-1], base, None)
constraints += add_kinematic_constraints(pivots, rotations, link_lengths)
constraints += add_collision_free_constraints(collision_points, iris_regions)
constraints += add_contact_selection_constraints(selection)
constraints += add_end_effector_constraints(selection, sampled_points)
constraints += add_wrench_constraints(sampled_points, sampled_normals, 0.8)
objective = add_objective(["grasp_robustness"])
status, cost, solution = solve_problem(constraints, objective, var_dict)
"""


def test_grasp_program():
    ns = run_program(GRASP).namespace
    assert ns["status"] == "optimal"
    sol = ns["solution"]
    assert ns["cost"] == pytest.approx(-sol["radius"])
    bad = [c.detail for c in verify_contacts("g", sol["contacts"], ns["obj"], 0.8) if not c.ok]
    assert not bad, bad
    tip = sol["pivots"][-1]
    assert min(np.linalg.norm(sol["contacts"] - tip, axis=1)) < 1e-6  # the tip holds a contact
    from m3pdsl.geometry import shapes

    obs = {"obst1": shapes.box([-1.5, 0.5], [-0.8, 1.5])}
    checks = verify_chain(
        "g", sol["pivots"], [1.0, 1.0, 0.8], obs, [-3, -3], [3, 3], [-1, -1.5], facets=16
    )
    assert all(c.ok for c in checks), [c.detail for c in checks if not c.ok]
    segs = np.stack([sol["pivots"][:-1], sol["pivots"][1:]], axis=1)
    assert all(c.ok for c in verify_segments_outside("g", segs, ns["obj"]))


def test_scip_solves_the_miqp_natively_no_worse():
    def solve(solver):
        reset_session()
        regions, *_ = handbook.generate_iris_regions(
            [-2, -2], [2, 2], [[-1.5, 0], [1.5, 0]], 4, BOX
        )
        C, H, vd = handbook.initialize_trajectory_problem(4, len(regions))
        cons = handbook.add_segment_assignment_constraints(H)
        cons += handbook.add_region_membership_constraints(C, H, regions, 10.0)
        cons += handbook.add_trajectory_continuity_constraints(C)
        cons += handbook.add_trajectory_endpoint_constraints(C, [-1.5, 0], [1.5, 0])
        obj = handbook.add_objective({"trajectory_smoothness": 1.0})
        status, cost, _ = handbook.solve_problem(cons, obj, vd, solver=solver)
        from m3pdsl.handbook.session import current

        return status, cost, current().last_solve["strategy"]

    s1, c1, strategy1 = solve("highs")
    s2, c2, strategy2 = solve("scip")
    assert (strategy1, strategy2) == ("milp+qp", "native")
    assert s1 in ("optimal", "feasible") and s2 == "optimal"
    assert c2 <= c1 + 1e-4 * max(1.0, abs(c1))


def test_messages_say_what_to_do():
    reset_session()
    om = {"obst": {"lb": [-0.5, -0.5], "ub": [0.5, 0.5], "style": "left"}}
    regions, _, styles, _ = handbook.generate_iris_regions([-2, -2], [2, 2], [[-1.5, 0]], 4, om)
    C, H, _ = handbook.initialize_trajectory_problem(3, len(regions))
    with pytest.raises(HandbookError, match="augment_iris_regions first"):
        handbook.add_spatial_relation_constraints(H, styles)
    with pytest.raises(HandbookError, match="did you mean trajectory_smoothness"):
        handbook.add_objective(["trajectory_smothness"])
    with pytest.raises(HandbookError, match="region columns"):
        handbook.add_region_membership_constraints(C, H, regions[:-1], 10.0)
    with pytest.raises(HandbookError, match="unknown style 'sideways'"):
        handbook.generate_iris_regions(
            [-2, -2], [2, 2], [[-1.5, 0]], 4, {"o": {**BOX["obst"], "style": "sideways"}}
        )
    with pytest.raises(HandbookError, match="sample_finger_contact_candidates first"):
        handbook.initialize_finger_selection_problem(4, 30)


def test_runner_main_reports_a_failing_program(tmp_path, capsys):
    prog = tmp_path / "p.py"
    prog.write_text("regions = generate_iris_regions([-1, -1], [1, 1], None, 2, {})\nfoo()\n")
    assert main([str(prog), "--run-log", str(tmp_path / "run_log.txt")]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["calls"] == ["generate_iris_regions"]
    assert report["error"].startswith("NameError")
    assert (tmp_path / "run_log.txt").read_text() == "generate_iris_regions\n"


def _walk(order: str, left, right, goal):
    reset_session()
    regions, *_ = handbook.generate_iris_regions([-1, -1], [6, 6], [left, right, goal], 6, {})
    P, H, vd = handbook.initialize_footstep_problem(len(regions), 10)
    cons = handbook.add_region_membership_constraints(P, H, regions)
    if order == "endpoints first":
        cons += handbook.add_trajectory_endpoint_constraints(P, [left, right], goal)
        cons += handbook.add_reachability_constraints(P)
    else:
        cons += handbook.add_reachability_constraints(P)
        cons += handbook.add_trajectory_endpoint_constraints(P, [left, right], goal)
    return handbook.solve_problem(cons, handbook.add_objective(["step_count"]), vd)


def test_footsteps_take_their_walking_frame_from_the_feet():
    from m3pdsl.primitives.footstep import default_min_separation, default_stance_width
    from m3pdsl.verify import verify_footsteps

    left, right, goal = [0.0, 0.5], [0.0, 0.0], [4.0, 0.5]  # feet side by side along y
    status, cost, sol = _walk("endpoints first", left, right, goal)
    assert status == "optimal"
    steps = sol["positions"][sol["active"] > 0.5]
    assert cost == pytest.approx(len(steps))
    checks = verify_footsteps(
        "b",
        steps,
        [],
        [-1, -1],
        [6, 6],
        1.5,
        np.subtract(left, right),
        default_min_separation(1.5),
        default_stance_width(1.5),
        left,
        right,
        goal,
    )
    assert all(c.ok for c in checks), [c.detail for c in checks if not c.ok]
    with pytest.raises(HandbookError, match="before add_reachability_constraints"):
        _walk("reachability first", left, right, goal)


def test_time_limit_splits_the_milp_qp_stages():
    import time

    from m3pdsl.handbook.session import current

    reset_session()
    om = {"o": {"lb": [-0.5, -0.5], "ub": [0.5, 0.5], "style": "circle"}}
    regions, _, styles, _ = handbook.generate_iris_regions(
        [-2, -2], [2, 2], [[-1.5, -1.5], [1.5, 1.5]], 8, om
    )
    regions, styles = handbook.augment_iris_regions(regions, om, styles, 0.3)
    C, H, vd = handbook.initialize_trajectory_problem(10, len(regions))
    cons = handbook.add_segment_assignment_constraints(H)
    cons += handbook.add_region_membership_constraints(C, H, regions, None)
    cons += handbook.add_spatial_relation_constraints(H, styles)
    cons += handbook.add_trajectory_continuity_constraints(C)
    cons += handbook.add_trajectory_endpoint_constraints(C, [-1.5, -1.5], [1.5, 1.5])
    t0 = time.perf_counter()
    status, cost, sol = handbook.solve_problem(
        cons, handbook.add_objective(["trajectory_smoothness"]), vd, time_limit=3.0
    )
    assert time.perf_counter() - t0 < 10.0
    assert current().last_solve["strategy"] == "milp+qp"
    assert status in ("feasible", "optimal", "time_limit")
    if status != "time_limit":
        assert sol["C"] is not None and cost is not None

"""The paper's example programs (appendix "LLMM3P Bench Data Example" and the LLM output of
"LLM Prompt") run unchanged on the handbook, except for the fixes listed with each test, and
their solutions pass the mission verifiers (built from the programs' own data).

The listings are in tests/paper/programs/*.txt verbatim (of the LLM output its <code> block).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from paper_programs import (
    boxes,
    control_points,
    ir_obstacles,
    passes,
    run,
    source,
    workspace,
)

import m3pdsl.handbook as handbook
from m3pdsl.ir import models as ir
from m3pdsl.primitives.footstep import default_min_separation, default_stance_width
from m3pdsl.verify import verify_chain, verify_contacts, verify_footsteps, verify_uav

SOLVED = ("optimal", "feasible")

# The paper's IK (8 facets) relaxes each link's length by up to 8.2%; the projection of the
# relaxed chain onto exact link lengths is not part of its formulation, so that check of
# verify_chain is left out (every other one, collision of the relaxed chain included, holds).
RELAXED_CHAIN_CHECKS_SKIPPED = {"projection"}

FIXES = {
    "uav": [],
    "ik": [],
    "footstep": [
        (
            "big_M = 10.0",
            "big_M = 30.0",
            "the workspace is 20 x 20: with M = 10 the rows of far regions cut off every point "
            "(the smallest valid M here is 18.5; the handbook warns)",
        ),
        (
            "steps = 15",
            "steps = 18",
            "15 steps (13 moves of at most 1.39 m along the diagonal octagon facet, step length "
            "1.5) cannot cover the 19.6 m from the feet to (14, 14); 18 is the fewest that can",
        ),
    ],
    "finger_selection": [
        (
            "[0.4, 0.3],",
            "[0.7, 0.5],",
            "the listed pentagon is not convex (it turns inward at (0.4, 0.3)); the vertex of "
            "tests/missions/fingers_pentagon.m3p makes it convex",
        )
    ],
    "multi_uav": [],
    "uav_ik": [
        (
            "handoff_seed = [0.2, 0.4]",
            "handoff_seed = [0.3, 0.7]",
            "the seed is inside obst2 ([-0.5, 0.5] x [-0.4, 0.5]); moved to the handoff point",
        ),
        (
            "ik_target = [-1.2, 1.5]",
            "ik_target = [-1.2, 1.8]",
            "the target is inside obst3 ([-1.8, -0.8] x [0.8, 1.6]); moved just above it",
        ),
        (
            "shared_meet_pos=[0.3,0.2]",
            "shared_meet_pos=[0.3,0.7]",
            "the handoff (UAV goal, arm base) is inside obst2; moved just above it",
        ),
    ],
    "ik_footstep": [],
    "multi_uav_rendezvous": [
        (
            "generate_iris_regions(bounding_lb,bounding_ub,start_1,goal_last,",
            "generate_iris_regions(bounding_lb,bounding_ub,[start_1,goal_last],",
            "wrong arity: the endpoints are one list argument",
        ),
        (
            "    constraints += add_trajectory_endpoint_constraints(C,start_pos,goal_pos)",
            "    start_pos = [start_1, goal_last][uav_idx]\n"
            "    goal_pos = shared_points_list[0]\n"
            "    constraints += add_trajectory_endpoint_constraints(C,start_pos,goal_pos)",
            "start_pos and goal_pos are undefined: each UAV starts at its station and ends at "
            "the shared point, as the program's <think> says",
        ),
        (
            "status, cost, H_vals, C_vals = solve_problem",
            "status, cost, solution = solve_problem",
            "solve_problem returns (status, cost, solution)",
        ),
    ],
}


def _failures(checks, skip=frozenset()) -> list[str]:
    return [f"{c.name}: {c.detail}" for c in checks if not c.ok and c.name not in skip]


def _check_log(name: str, calls: list[str]) -> None:
    """Every handbook function the program calls is in the run log, and nothing else."""
    text = source(name, FIXES[name])
    called = {n for n in handbook.__all__ if re.search(rf"\b{n}\s*\(", text)}
    assert set(calls) == called
    assert calls[-1] == "solve_problem"


def _chain_checks(ns: dict, sol: dict, base, target, sides=()) -> list[str]:
    obs = boxes(ns["obstacle_map"])
    checks = verify_chain(
        "arm",
        sol["pivots"],
        ns["link_lengths"],
        obs,
        ns["bounding_lb"],
        ns["bounding_ub"],
        base,
        target,
        facets=ns["n_poly"],
        sides=[(obs[k], side) for k, side in sides],
    )
    return _failures(checks, RELAXED_CHAIN_CHECKS_SKIPPED)


def _footstep_checks(ns: dict, sol: dict, goal, step_length: float = 1.5) -> list[str]:
    steps = sol["positions"][sol["active"] > 0.5]
    left, right = np.asarray(ns["start_left"], float), np.asarray(ns["start_right"], float)
    checks = verify_footsteps(
        "biped",
        steps,
        list(boxes(ns["obstacle_map"]).values()),
        ns["bounding_lb"],
        ns["bounding_ub"],
        step_length,
        left - right,
        default_min_separation(step_length),
        default_stance_width(step_length),
        left,
        right,
        goal,
    )
    return _failures(checks)


def test_uav():
    r = run("uav", FIXES["uav"])
    ns = r.namespace
    assert ns["status"] in SOLVED
    _check_log("uav", r.calls)
    mission = ir.Mission(
        workspace=workspace(ns),
        obstacles=ir_obstacles(ns["obstacle_map"]),
        agents=[
            ir.UavAgent(
                name="uav",
                start=ns["start_pos"],
                goal=ns["goal_pos"],
                instructions=passes(ns["obstacle_map"]),
            )
        ],
    )
    verdict = verify_uav(mission, {"uav": control_points(ns["solution"]["C"])})
    assert verdict.ok, str(verdict)
    assert r.last_solve["strategy"] == "milp+qp"  # squared jerk on HiGHS
    assert ns["cost"] == pytest.approx(r.last_solve["cost"])


def test_ik():
    r = run("ik", FIXES["ik"])
    ns = r.namespace
    assert ns["status"] == "optimal"
    _check_log("ik", r.calls)
    sides = [("obst1", "above")]  # "style": "top"
    bad = _chain_checks(ns, ns["solution"], ns["base_location"], ns["target_location"], sides=sides)
    assert not bad, bad


def test_footstep():
    r = run("footstep", FIXES["footstep"])
    ns = r.namespace
    assert ns["status"] == "optimal"
    _check_log("footstep", r.calls)
    bad = _footstep_checks(ns, ns["solution"], ns["goal_pos"])
    assert not bad, bad


def test_footstep_listing_as_printed_is_infeasible_and_warned():
    with pytest.warns(handbook.functions.HandbookWarning, match="big_M = 10"):
        r = run("footstep")
    assert r.namespace["status"] == "infeasible"
    assert r.namespace["cost"] is None


def test_finger_selection():
    r = run("finger_selection", FIXES["finger_selection"])
    ns = r.namespace
    assert ns["status"] == "optimal"
    _check_log("finger_selection", r.calls)
    F = ns["solution"]["selection"]
    assert F.shape == (ns["n_fingers"], len(ns["sampled_points"]))
    contacts = F @ ns["sampled_points"]
    bad = _failures(verify_contacts("hand", contacts, ns["obj"], ns["friction_coef"]))
    assert not bad, bad
    assert ns["solution"]["radius"] >= 1e-3


def test_multi_uav():
    r = run("multi_uav", FIXES["multi_uav"])
    ns = r.namespace
    assert [s["status"] for s in r.session.solves] == ["feasible", "feasible"]
    _check_log("multi_uav", r.calls)
    # The code (the contract) gives both UAVs both obstacles' styles, although the mission text
    # assigns one to each; the second solve leaves UAV 1's values alone.
    styles = passes(ns["obstacle_map"])
    mission = ir.Mission(
        workspace=workspace(ns),
        obstacles=ir_obstacles(ns["obstacle_map"]),
        agents=[
            ir.UavAgent(
                name=f"uav{k}",
                start=ns[f"start_pos_uav{k}"],
                goal=ns["shared_meet_pos"],
                instructions=styles,
            )
            for k in (1, 2)
        ],
    )
    paths = {f"uav{k}": control_points(ns[f"C_uav{k}"].value) for k in (1, 2)}
    verdict = verify_uav(mission, paths)
    assert verdict.ok, str(verdict)


def test_uav_ik():
    r = run("uav_ik", FIXES["uav_ik"])
    ns = r.namespace
    # the straight flight crosses obst1's right-side ray, which is what passing right is (the
    # verifier's ray, and the formulation's since #25): its zero jerk is proved optimal
    assert [s["status"] for s in r.session.solves] == ["optimal", "optimal"]
    _check_log("uav_ik", r.calls)
    mission = ir.Mission(
        workspace=workspace(ns),
        obstacles=ir_obstacles(ns["obstacle_map"]),
        agents=[
            ir.UavAgent(
                name="uav",
                start=ns["uav_start"],
                goal=ns["shared_meet_pos"],
                instructions=passes(ns["obstacle_map"]),
            )
        ],
    )
    verdict = verify_uav(mission, {"uav": control_points(ns["C_uav"].value)})
    assert verdict.ok, str(verdict)
    bad = _chain_checks(ns, ns["solution"], ns["shared_meet_pos"], ns["ik_target"])
    assert not bad, bad


def test_ik_footstep():
    r = run("ik_footstep", FIXES["ik_footstep"])
    ns = r.namespace
    assert [s["status"] for s in r.session.solves] == ["optimal", "optimal"]
    _check_log("ik_footstep", r.calls)
    walk = {k: v.value for k, v in ns["var_dict_foot"].items()}
    bad = _footstep_checks(ns, walk, ns["shared_base"])
    assert not bad, bad
    bad = _chain_checks(ns, ns["solution"], ns["shared_base"], ns["ik_target"])
    assert not bad, bad


def test_multi_uav_rendezvous():
    r = run("multi_uav_rendezvous", FIXES["multi_uav_rendezvous"])
    ns = r.namespace
    assert ns["status"] in SOLVED
    _check_log("multi_uav_rendezvous", r.calls)
    sol = ns["solution"]
    style = [ir.Instruction(sequence=[ir.Style(kind="pass", obstacle="obst1", side="left")])]
    mission = ir.Mission(
        workspace=workspace(ns),
        obstacles=ir_obstacles(ns["obstacle_map"]),
        points=[ir.SharedPoint(name="meet")],
        agents=[
            ir.UavAgent(
                name=f"uav{k}",
                start=np.ravel(start).tolist(),
                goal=ir.Ref(name="meet"),
                instructions=style,
            )
            for k, start in ((1, ns["start_1"]), (2, ns["goal_last"]))
        ],
    )
    paths = {f"uav{k}": control_points(sol[f"C_{k - 1}"]) for k in (1, 2)}
    verdict = verify_uav(mission, paths, points={"meet": sol["shared_points_0"]})
    assert verdict.ok, str(verdict)
    # the program's own region binaries for the meeting point pick one region
    assert sol["z_shared_point_0"].sum() == 1

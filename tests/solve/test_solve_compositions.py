"""The paper's eight multi-modal compositions solve jointly in one MIP and verify, through both
backends with the default solver; an over-constrained interface is infeasible, naming it."""

from __future__ import annotations

from pathlib import Path

import pytest

from m3pdsl.backends import Status
from m3pdsl.compiler import compile_text, load_mission
from m3pdsl.pipeline import solve_mission

MISSIONS = Path(__file__).resolve().parents[1] / "missions"

COMPOSITIONS = {
    "footstep+ik": "footstep_ik.m3p",
    "uav+ik": "uav_ik_handoff.m3p",
    "footstep+uav": "footstep_uav_meet.m3p",
    "multi-uav": "multi_uav_rendezvous.m3p",
    "multi-footstep": "multi_footstep.m3p",
    "multi-ik": "multi_ik.m3p",
    "footstep+ik+grasp": "footstep_ik_grasp.m3p",
    "uav+ik+grasp": "uav_ik_grasp.m3p",
}


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["cvxpy", "pyomo"])
@pytest.mark.parametrize("composition", list(COMPOSITIONS))
def test_composition_solves_jointly_and_verifies(composition, backend):
    mission = load_mission(MISSIONS / COMPOSITIONS[composition])
    sol = solve_mission(mission, backend=backend, time_limit=20)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()
    agents = {a.name for a in mission.agents}
    solved = set(sol.plan.paths) | set(sol.plan.arms) | set(sol.plan.walks) | set(sol.plan.grasps)
    assert agents <= solved
    links = [c for c in sol.verdict.checks if c.name in ("coupling", "start", "goal")]
    assert links and all(c.ok for c in links)


def test_an_over_constrained_interface_has_no_plan_naming_the_coupling():
    """Both bipeds must end at the meeting point, but it is fixed out of the second one's reach
    in its steps: each walk alone is fine, the coupling is not."""
    text = (MISSIONS / "multi_footstep.m3p").read_text()
    text = text.replace("point meet = (0, 2)", "point meet free").replace(
        "minimize steps(alice) + steps(bob)",
        "distance(meet, alice.left) <= 1\ndistance(meet, bob.left) <= 1\n"
        "minimize steps(alice) + steps(bob)",
    )
    sol = solve_mission(compile_text(text), time_limit=30)
    # the MIP is infeasible at every refinement, but nothing proves the mission itself is
    assert sol.status is Status.NO_PLAN
    assert "no plan was found for all together" in sol.message
    assert "`alice.goal = meet`" in sol.message and "distance(meet, bob.left)" in sol.message


def test_a_grasp_that_cannot_close_proves_the_joint_mission_infeasible():
    """The drone, the gripper's chain and the hand share one MIP, but no two points of the
    object's faces hold it in force closure at this friction: the proof comes before any MIP, in
    the hand's terms, and the paper-format program of the same mission (whose hands-alone check
    finds no closure among the candidates) gets the same status."""
    from m3pdsl.handbook.session import current, reset_session
    from m3pdsl.translate import mission_to_program

    mission = load_mission(MISSIONS / "uav_ik_grasp_no_closure.m3p")
    sol = solve_mission(mission, time_limit=10)
    assert sol.status is Status.INFEASIBLE
    assert "no two points on the faces of `part` hold it in force closure" in sol.message
    assert sol.result is None and sol.times["proofs"] < 5

    import m3pdsl.handbook as hb

    reset_session()
    scope = {"__name__": "__main__", **{k: getattr(hb, k) for k in hb.__all__}}
    exec(compile(mission_to_program(mission), "program.py", "exec"), scope)
    (solved,) = current().solves
    assert solved["status"] == "infeasible" and solved["strategy"] == "hands alone"


def test_the_hands_alone_check_leaves_a_grasp_that_closes_to_the_joint_solve():
    mission = load_mission(MISSIONS / "uav_ik_grasp.m3p")
    low = __import__("m3pdsl.compiler.lower", fromlist=["lower"]).lower(mission)
    from m3pdsl.pipeline import hands_alone

    (g,) = low.grasps.values()
    assert g.blocks and all(b.startswith("grip.") for b in g.blocks)
    assert not any(b.startswith("grip.tip") for b in g.blocks)
    assert hands_alone(mission, low, time_limit=10) is None

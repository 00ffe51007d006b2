"""Arms, bipeds, fingers and grippers solve end to end and verify, through both backends with
HiGHS and SCIP; blocked missions come back infeasible with a reason in the mission's terms."""

from __future__ import annotations

import pytest

from m3pdsl.backends import Status
from m3pdsl.compiler import compile_text
from m3pdsl.diagnostics import MissionError
from m3pdsl.pipeline import solve_mission

PAIRS = [("cvxpy", "highs"), ("pyomo", "highs"), ("cvxpy", "scip"), ("pyomo", "scip")]

ARM = """
workspace [-2, 2] x [-2, 2]
obstacle top = box (-0.1, -0.2) .. (0.7, 0.7)
obstacle second = box (0.2, -1.3) .. (1.2, -0.6)
agent arm : arm {
  links [0.9, 1, 0.4, 0.5, 0.6]
  base (-1.6, -1.4)
  target (0.6, 0.8)
  samples 2
}
"""

BIPED = """
workspace [-3, 3] x [-3, 3]
obstacle rock = box (-0.6, -0.5) .. (0.6, 0.3)
agent walker : biped {
  left (-0.3, -2.5)
  right (0.3, -2.5)
  goal (0, 2)
  steps 12
  step_length 1
}
minimize steps(walker) + 0.1 * length(walker)
"""

FINGERS = """
workspace [-2, 2] x [-2, 2]
object block = polygon [(-0.5, -0.5), (0.5, -0.5), (0, 0.6)]
agent hand : fingers { object block count 3 friction 0.5 resolution 0.3 }
maximize robustness(hand)
"""

GRIPPER = """
workspace [-3, 3] x [-3, 3]
obstacle shelf = box (-2.5, 1.2) .. (-1.2, 1.6)
object cup = polygon [(0.8, 0.6), (1.4, 0.6), (1.1, 1.2)]
agent grip : gripper {
  object cup
  links [0.9, 0.7, 0.5]
  base (-0.3, -0.6)
  friction 0.5
  count 3
  samples 2
  resolution 0.2
}
maximize robustness(grip)
"""


@pytest.mark.parametrize(("backend", "solver"), PAIRS)
@pytest.mark.parametrize(
    "text", [ARM, BIPED, FINGERS, GRIPPER], ids=["arm", "biped", "fingers", "gripper"]
)
def test_each_modality_solves_and_verifies(text, backend, solver):
    sol = solve_mission(compile_text(text), backend=backend, solver=solver, time_limit=60)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()


def test_the_plan_reads_back_as_geometry():
    sol = solve_mission(compile_text(BIPED + "\n"), time_limit=60)
    steps = sol.plan.walks["walker"].steps
    assert steps[0].tolist() == pytest.approx([-0.3, -2.5])
    assert steps[-1].tolist() == pytest.approx([0, 2], abs=1e-6)
    js = sol.to_json()
    assert len(js["footsteps"]["walker"]) == len(steps)
    arm = solve_mission(compile_text(ARM), time_limit=60)
    assert arm.plan.arms["arm"].pivots.shape == (6, 2)
    names = [c.name for c in arm.verdict.checks]
    assert {"link_length", "projection", "collision"} <= set(names)


def test_a_side_style_on_an_arm_is_met_or_refused_with_a_reason():
    sol = solve_mission(
        compile_text(ARM.replace("samples 2", "samples 2\n  pass above top")), time_limit=60
    )
    assert sol.verified, sol.verdict.summary()
    assert any(c.name == "side" and c.ok for c in sol.verdict.checks)
    # a point of the chain in the strip left of `top` (not a link in a 0.2 wide side box)
    sol = solve_mission(
        compile_text(ARM.replace("samples 2", "samples 2\n  pass left of top")), time_limit=60
    )
    assert sol.verified, sol.verdict.summary()
    assert any(c.name == "side" and c.ok and "left strip" in c.detail for c in sol.verdict.checks)
    # a side the chain cannot reach with its tip 0.1 above `top` is still refused
    sol = solve_mission(
        compile_text(ARM.replace("samples 2", "samples 2\n  pass right of top")), time_limit=60
    )
    assert sol.status is Status.NO_PLAN
    assert "reaches its target, but not with `pass right of top`" in sol.message


def test_target_out_of_reach_is_caught_by_the_checker():
    with pytest.raises(MissionError) as err:
        compile_text(
            ARM.replace("target (0.6, 0.8)", "target (1.9, 1.9)").replace(
                "links [0.9, 1, 0.4, 0.5, 0.6]", "links [0.5, 0.5]"
            )
        )
    assert any(d.code.startswith("E4") for d in err.value.diagnostics)


def _penned(right_wall: str) -> str:
    """The ARM mission with its target moved into a pen of three walls over `top`."""
    walls = (
        "obstacle l = box (0.3, 0.7) .. (0.4, 1.3)\n"
        f"obstacle r = box {right_wall}\n"
        "obstacle t = box (0.4, 1.2) .. (0.8, 1.3)\n"
    )
    return ARM.replace("agent arm", walls + "agent arm").replace(
        "target (0.6, 0.8)", "target (0.6, 0.9)"
    )


def test_a_target_behind_a_narrow_gap_has_no_plan_and_says_why():
    """A 0.1 gap at the pen's corner: a curve could slip in, straight links cannot, but nothing
    here proves that, so the answer is `no plan at this discretization`, not `infeasible`."""
    sol = solve_mission(compile_text(_penned("(0.8, 0.7) .. (0.9, 1.3)")), time_limit=60)
    assert sol.status is Status.NO_PLAN
    assert "found no way to reach its target" in sol.message
    assert "tried" in sol.message and "arm facets 16, 32, 64" in sol.message


def test_a_walled_in_target_is_infeasible_with_its_proof():
    sol = solve_mission(compile_text(_penned("(0.7, 0.6) .. (0.9, 1.3)")), time_limit=60)
    assert sol.status is Status.INFEASIBLE and sol.result is None  # proved before any MIP
    assert "cannot reach its target" in sol.message and "different pieces" in sol.message


def test_a_walk_with_too_few_steps_is_infeasible_with_a_reason():
    sol = solve_mission(compile_text(BIPED.replace("steps 12", "steps 5")), time_limit=60)
    assert sol.status is Status.INFEASIBLE
    assert "cannot reach its goal" in sol.message and "or more" in sol.message


def test_two_contacts_without_closure_say_so():
    text = FINGERS.replace("count 3", "count 2").replace("friction 0.5", "friction 0.1")
    sol = solve_mission(compile_text(text), time_limit=60)
    assert sol.status is Status.INFEASIBLE
    assert "force closure" in sol.message

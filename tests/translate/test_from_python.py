"""Programs in the paper's format back to missions, by static analysis: the translator's own
output round-trips, the paper's listings read as the missions they pose, and what cannot be
translated is named with its line."""

from __future__ import annotations

from pathlib import Path

import pytest

from m3pdsl.compiler import run_front_end
from m3pdsl.compiler.printer import mission_to_text
from m3pdsl.ir import models as ir
from m3pdsl.translate import mission_to_program
from m3pdsl.translate.from_python import UntranslatableProgram, program_to_mission

TESTS = Path(__file__).parents[1]
MISSIONS = sorted((TESTS / "missions").glob("*.m3p"))
LISTINGS = TESTS / "paper" / "programs"


def _mission(path: Path) -> ir.Mission:
    res = run_front_end(path.read_text(), str(path))
    assert res.ok, path
    return res.mission


def _ordered(mission: ir.Mission) -> bool:
    return any(len(i.sequence) > 1 for a in mission.agents for i in getattr(a, "instructions", []))


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.stem)
def test_generated_programs_round_trip(path):
    mission = _mission(path)
    program = mission_to_program(mission)
    back = program_to_mission(program)
    assert back.skipped == []
    again = mission_to_program(back.mission)
    if _ordered(mission):  # the order is the one thing the paper's API cannot say
        assert "Note: the order" in program and "Note: the order" not in again
        assert program_to_mission(again).mission == back.mission
    else:
        assert again == program
    # the mission read back is a valid mission of the language
    text = mission_to_text(back.mission)
    res = run_front_end(text, "back.m3p")
    assert res.ok, [d.message for d in res.diagnostics]
    assert [a.name for a in back.mission.agents] == [a.name for a in mission.agents] or (
        len(mission.agents) == 1
    )


def _listing(name: str) -> str:
    path = LISTINGS / f"{name}.txt"
    if not path.exists():
        pytest.skip(f"the paper's listing {name} is not in tests/paper/programs")
    return path.read_text()


def test_the_paper_uav_listing():
    m = program_to_mission(_listing("uav")).mission
    assert m.workspace.lower == [-3.0, -3.0] and [o.name for o in m.obstacles] == ["obst1", "obst2"]
    (drone,) = m.agents
    assert drone.start == [1.8, 0.3] and drone.goal == [-0.4, 2.0] and drone.segments == 12
    styles = [(s.obstacle, s.side) for i in drone.instructions for s in i.sequence]
    assert styles == [("obst1", ir.Side.BELOW), ("obst2", ir.Side.ABOVE)]
    assert m.objective.terms[0].measure is ir.Measure.SMOOTHNESS
    assert m.discretization.regions == 32 and m.discretization.big_m == 10.0


def test_the_paper_ik_footstep_listing_shares_its_stance():
    m = program_to_mission(_listing("ik_footstep")).mission
    assert [p.name for p in m.points] == ["shared_base"]
    walker, arm = m.agents
    assert walker.modality == "biped" and arm.modality == "arm"
    assert walker.goal == ir.Ref(name="shared_base") == arm.base
    assert arm.links == [0.8, 0.7, 0.5, 0.4] and arm.facets == 8 and arm.samples == 10


def test_the_paper_multi_uav_listing_gives_both_uavs_every_style():
    m = program_to_mission(_listing("multi_uav")).mission
    assert [a.goal for a in m.agents] == [ir.Ref(name="shared_meet_pos")] * 2
    for a in m.agents:  # the listing passes the one styles list to both
        assert {s.obstacle for i in a.instructions for s in i.sequence} == {"obst1", "obst2"}


def test_what_cannot_be_translated_is_named():
    with pytest.raises(UntranslatableProgram) as err:
        program_to_mission(_listing("multi_uav_rendezvous"))
    text = str(err.value)
    assert "line 28:" in text and "generate_iris_regions" in text
    assert "line 38:" in text and "`num_safe_regions` is not defined" in text
    assert "`enumerate` is not one of the handbook's functions" in text


def test_cvxpy_constraints_of_its_own_are_reported_and_the_rest_kept():
    program = mission_to_program(_mission(TESTS / "missions" / "ik_two_obstacles.m3p"))
    program += "import cvxpy as cp\nx = cp.Variable(2)\nconstraints += [cp.norm(x) <= 1]\nif True:\n    pass\n"
    back = program_to_mission(program)
    assert back.mission.agents[0].modality == "arm"
    assert len(back.skipped) == 2
    assert back.skipped[0].startswith("line ") and "cp.norm" in back.skipped[0]
    assert "`If` are outside the paper's format" in back.skipped[1]


def test_a_syntax_error_names_its_line():
    with pytest.raises(UntranslatableProgram, match="line 2: syntax error"):
        program_to_mission("x = 1\ny = (\n")

"""Joint against sequential: the interfaces chosen together with the motions, or stage by stage."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from m3pdsl.backends import Status
from m3pdsl.compiler import load_mission
from m3pdsl.pipeline import solve_mission

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def test_sequential_fails_where_the_first_stage_picks_a_bad_interface():
    """The drone chooses the handoff for its own smoothness; the arm then cannot reach."""
    mission = load_mission(MISSIONS / "uav_ik_handoff.m3p")
    seq = solve_mission(mission, strategy="sequential", time_limit=60)
    assert seq.status is Status.NO_PLAN  # the first stage's choice, not the mission
    assert "stage 2 of 2 (`arm`) found no plan with the interfaces" in seq.message
    assert "`arm.base` = `handoff` = (" in seq.message
    joint = solve_mission(mission, time_limit=60)
    assert joint.verified, joint.verdict.summary()


def test_sequential_plans_are_verified_as_a_whole():
    mission = load_mission(MISSIONS / "multi_footstep.m3p")
    seq = solve_mission(mission, strategy="sequential", time_limit=60)
    assert seq.verified, seq.verdict.summary()
    assert set(seq.plan.walks) == {a.name for a in mission.agents}
    goals = [c for c in seq.verdict.checks if c.name == "coupling"]
    assert {c.agent for c in goals} == {"alice", "bob"} and all(c.ok for c in goals)


def test_cli_takes_the_strategy():
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "m3pdsl",
            "solve",
            str(MISSIONS / "uav_ik_handoff.m3p"),
            "--strategy",
            "sequential",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 7, proc.stdout + proc.stderr  # no plan, not a proof
    assert "stage 2 of 2" in proc.stdout


def test_sequential_keeps_a_distance_bound_on_a_shared_point():
    """`distance(meet, (0, 1)) <= 1.5` names no agent: the first stage, which picks `meet`,
    must still honour it."""
    mission = load_mission(MISSIONS / "multi_uav_rendezvous.m3p")
    seq = solve_mission(mission, strategy="sequential", time_limit=30)
    assert seq.verified, seq.verdict.summary()
    (bound,) = [c for c in seq.verdict.checks if c.name == "distance"]
    assert bound.ok and bound.value <= 1.5 + 1e-6

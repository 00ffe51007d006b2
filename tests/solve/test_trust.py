"""Statuses that never overclaim, a discretization the compiler refines itself, bounded solves.

`infeasible` is a proof about the mission (`compiler.proofs`); a MIP without a solution at its
discretization is `no plan at this discretization` (exit 7), after refinement; every solve runs
under a time limit (60 s unless the mission or the caller says otherwise, `none` to lift it)."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from m3pdsl.backends import Status
from m3pdsl.backends.solve import DEFAULT_TIME_LIMIT, resolve_time_limit
from m3pdsl.compiler import compile_text, load_mission
from m3pdsl.compiler.proofs import prove_infeasible
from m3pdsl.ir import models as ir
from m3pdsl.pipeline import mission_time_limit, solve_mission

MISSIONS = Path(__file__).resolve().parents[1] / "missions"

PROVED = {
    "a goal walled in by four abutting boxes": (
        "workspace [-3, 3] x [-3, 3]\n"
        "obstacle n = box (0.5, 1.5) .. (1.5, 1.7)\nobstacle s = box (0.5, 0.3) .. (1.5, 0.5)\n"
        "obstacle w = box (0.3, 0.3) .. (0.5, 1.7)\nobstacle e = box (1.5, 0.3) .. (1.7, 1.7)\n"
        "agent d : uav { start (-2, -2) goal (1, 1) }\n",
        "lie in different pieces of the free space",
    ),
    "eight steps for a long walk": (
        "workspace [-10, 10] x [-10, 10]\n"
        "agent w : biped { left (-0.3, 0) right (0.3, 0) goal (0, 9) steps 8 }\n",
        "cannot reach its goal (0, 9) in `steps 8`",
    ),
    "two fingers with little friction on a triangle": (
        "workspace [-2, 2] x [-2, 2]\nobject tri = polygon [(-1, -0.6), (1, -0.6), (0, 0.9)]\n"
        "agent h : fingers { object tri count 2 friction 0.2 }\n",
        "no two points on the faces of `tri`",
    ),
    "an arm told to lie beyond its reach": (
        "workspace [-3, 3] x [-3, 3]\nobstacle o = box (1.5, -0.5) .. (2, 0.5)\n"
        "agent a : arm { links [0.5, 0.5] base (-1, 0) target (-0.5, 0.5) pass right of o }\n",
        "cannot `pass right of o`",
    ),
    "a circle around an obstacle on the wall": (
        "workspace [-3, 3] x [-3, 3]\nobstacle post = box (-3, -0.5) .. (-2, 0.5)\n"
        "agent d : uav { start (1, -2) goal (1, 2) circle post }\n",
        "no room to circle `post`",
    ),
}


@pytest.mark.parametrize("case", sorted(PROVED))
def test_an_impossible_mission_is_infeasible_with_its_proof_quickly(case):
    text, proof = PROVED[case]
    sol = solve_mission(compile_text(text), time_limit=30)
    assert sol.status is Status.INFEASIBLE, sol.message
    assert proof in sol.message
    assert sol.result is None and sol.times["proofs"] < 2  # no MIP was needed


def _expected(path: Path) -> str:
    return re.search(r"^# expect: (\w+)", path.read_text(), re.MULTILINE).group(1)


@pytest.mark.parametrize("path", sorted(MISSIONS.glob("*.m3p")), ids=lambda p: p.stem)
def test_no_proof_fires_on_a_mission_that_has_a_plan(path):
    mission = load_mission(path)
    found = prove_infeasible(mission)
    if _expected(path) == "solved":
        assert found is None, found
    else:
        assert found is not None


NARROW = (
    "workspace [-3, 3] x [-3, 3]\n"
    "obstacle x = box (-0.5, -2.85) .. (0.5, 0)\n"  # 0.15 below it: less than the side width
    "agent d : uav { start (-2, -2) goal (2, -2) pass below x }\n"
)


def test_the_compiler_refines_what_the_mission_left_open():
    sol = solve_mission(compile_text(NARROW), time_limit=60)
    assert sol.verified, sol.message
    assert len(sol.refinement) == 2
    assert [r[("discretize", "side_width")] for r in sol.refinement] == [0.2, 0.1]
    assert "refined once" in sol.message and "side_width 0.2, 0.1" in sol.message


def test_without_refinement_the_answer_is_no_plan_never_infeasible():
    sol = solve_mission(compile_text(NARROW + "discretize { refine off }\n"), time_limit=60)
    assert sol.status is Status.NO_PLAN
    assert sol.message.startswith("no plan at this discretization")
    assert "tried " in sol.message and "side_width 0.2" in sol.message
    assert "refine off" in sol.message


def test_what_the_mission_fixes_by_hand_stays_fixed_and_is_named():
    text = NARROW + "discretize { side_width 0.2 }\n"
    sol = solve_mission(compile_text(text), time_limit=60)
    assert sol.status is Status.NO_PLAN
    assert all(r[("discretize", "side_width")] == 0.2 for r in sol.refinement)
    assert "the mission fixes what the compiler would refine: lower `side_width`" in sol.message


def test_time_limits_default_bound_and_lift():
    assert resolve_time_limit(None) == DEFAULT_TIME_LIMIT == 60.0
    assert resolve_time_limit("none") is None and resolve_time_limit(float("inf")) is None
    assert mission_time_limit(None, ir.SolveSettings(time_limit=5)) == 5.0
    assert mission_time_limit(7, ir.SolveSettings(time_limit=5)) == 7.0
    assert mission_time_limit(None, ir.SolveSettings(time_limit="none")) is None
    mission = compile_text(
        "workspace [-1, 1] x [-1, 1]\nagent d : uav { start (-0.5, 0) goal (0.5, 0) }\n"
        "solve { time_limit none }\n"
    )
    assert mission.solve.time_limit == "none"
    assert solve_mission(mission).verified


SLALOM = (
    "workspace [-5, 5] x [-3, 3]\n"
    "obstacle p1 = box (-2.6, -3) .. (-2.4, 0.5)\n"
    "obstacle p2 = box (-0.1, -0.5) .. (0.1, 3)\n"
    "obstacle p3 = box (2.4, -3) .. (2.6, 0.5)\n"
    "agent drone : uav { start (-4.5, -2) goal (4.5, -2) "
    "pass above p1 then pass below p2 then pass above p3 }\n"
    "minimize smoothness(drone)\n"
)


@pytest.mark.slow
def test_a_solve_ends_near_its_limit():
    """The slalom that once ran for minutes without a limit: with 8 s, the whole solve (proofs,
    regions, every refinement round) ends within a few seconds of it."""
    t0 = time.perf_counter()
    sol = solve_mission(compile_text(SLALOM), time_limit=8)
    wall = time.perf_counter() - t0
    assert wall <= 8 + 5, (wall, sol.times)
    assert sol.status in (Status.OPTIMAL, Status.FEASIBLE, Status.TIME_LIMIT), sol.message
    if sol.plan is not None:
        assert sol.verified, sol.verdict.summary()


def _m3p(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "m3pdsl.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_cli_exit_codes_tell_no_plan_from_infeasible(tmp_path):
    short = tmp_path / "short.m3p"
    short.write_text(
        "workspace [-3, 3] x [-3, 3]\nobstacle box1 = box (-0.5, -0.5) .. (0.5, 0.5)\n"
        "agent d : uav { start (-2.5, -2.5) goal (2.5, 2.5) segments 3 circle box1 ccw }\n"
    )
    proc = _m3p("solve", str(short), "--time-limit", "30")
    assert proc.returncode == 7, proc.stdout + proc.stderr
    assert "no_plan" in proc.stdout and "`d` has 3 segments" in proc.stdout
    walled = tmp_path / "walled.m3p"
    walled.write_text(PROVED["a goal walled in by four abutting boxes"][0])
    proc = _m3p("solve", str(walled))
    assert proc.returncode == 3, proc.stdout + proc.stderr
    proc = _m3p("solve", str(walled), "--time-limit", "-1")
    assert proc.returncode == 2 and "positive seconds" in proc.stderr
    proc = _m3p("solve", str(walled), "--time-limit", "none")
    assert proc.returncode == 3

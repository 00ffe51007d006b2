"""UAV missions end to end: lower, solve with real solvers, verify against the mission geometry."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from m3pdsl.backends import Status
from m3pdsl.compiler import compile_text, load_mission
from m3pdsl.pipeline import solve_mission

ROOT = Path(__file__).resolve().parents[2]
TWO_BOXES = ROOT / "examples" / "uav_two_boxes.m3p"


@pytest.mark.parametrize(
    ("backend", "solver"),
    [("cvxpy", "highs"), ("pyomo", "highs"), ("cvxpy", "scip"), ("pyomo", "scip")],
)
def test_plain_uav_solves_and_verifies(backend, solver):
    sol = solve_mission(load_mission(TWO_BOXES), backend=backend, solver=solver, time_limit=60)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()
    path = sol.paths["drone"]
    assert path.shape == (6, 4, 2)
    assert path[0, 0] == pytest.approx([-2.5, -2.5], abs=1e-6)
    assert path[-1, 3] == pytest.approx([2.5, 2.5], abs=1e-6)


def test_backends_agree_on_the_objective():
    mission = load_mission(TWO_BOXES)
    a = solve_mission(mission, backend="cvxpy", solver="highs", time_limit=60)
    b = solve_mission(mission, backend="pyomo", solver="highs", time_limit=60)
    assert a.result.objective == pytest.approx(b.result.objective, abs=1e-6)


MEET = """
workspace [-3, 3] x [-3, 3]
obstacle block = box (-0.5, -0.5) .. (0.5, 0.5)
point meet free
agent a : uav { start (-2.5, -2.5) goal meet segments 4 }
agent b : uav { start (2.5, 2.5) goal meet segments 4 }
distance(meet, (2, -2)) <= 1
minimize length(a) + length(b)
"""


def test_two_uavs_meet_at_a_free_point_within_range():
    sol = solve_mission(compile_text(MEET), time_limit=60)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()
    meet = sol.points["meet"]
    assert sol.paths["a"][-1, 3] == pytest.approx(meet, abs=1e-6)
    assert sol.paths["b"][-1, 3] == pytest.approx(meet, abs=1e-6)
    assert ((meet - [2, -2]) ** 2).sum() ** 0.5 <= 1 + 1e-6


def test_circle_wedged_against_the_wall_is_infeasible_with_a_reason():
    mission = compile_text(
        "workspace [-3, 3] x [-3, 3]\n"
        "obstacle post = box (-3, -0.5) .. (-2, 0.5)\n"
        "agent d : uav { start (1, -2) goal (1, 2) circle post }\n"
    )
    sol = solve_mission(mission)
    assert sol.status is Status.INFEASIBLE
    assert "no room to circle `post`" in sol.message


def test_cli_solve_writes_json_and_picture(tmp_path):
    out_json, out_png = tmp_path / "r.json", tmp_path / "r.png"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "m3pdsl",
            "solve",
            str(TWO_BOXES),
            "--json",
            str(out_json),
            "--plot",
            str(out_png),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "verified: all checks passed" in proc.stdout
    report = json.loads(out_json.read_text())
    assert report["verified"] is True
    assert "add_trajectory_continuity_constraints" in report["call_log"]
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_solve_exit_codes(tmp_path):
    wedged = tmp_path / "w.m3p"
    wedged.write_text(
        "workspace [-3, 3] x [-3, 3]\nobstacle post = box (-3, -0.5) .. (-2, 0.5)\n"
        "agent d : uav { start (1, -2) goal (1, 2) circle post }\n"
    )
    proc = subprocess.run(
        [sys.executable, "-m", "m3pdsl", "solve", str(wedged)], capture_output=True, text=True
    )
    assert proc.returncode == 3, proc.stdout + proc.stderr
    arm = ROOT / "tests" / "missions" / "ik_two_obstacles.m3p"
    proc = subprocess.run(
        [sys.executable, "-m", "m3pdsl", "solve", str(arm)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "m3pdsl", "solve", str(arm), "--solver", "copt"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 6, proc.stdout + proc.stderr
    assert "highs" in proc.stderr


BOX = "workspace [-3, 3] x [-3, 3]\nobstacle box1 = box (-0.6, -0.6) .. (0.6, 0.6)\n"


@pytest.mark.parametrize(
    ("style", "start", "goal"),
    [
        ("pass left of box1", (0, -2.5), (0, 2.5)),
        ("pass right of box1", (0, -2.5), (0, 2.5)),
        ("pass above box1", (-2.5, 0), (2.5, 0)),
        ("pass below box1", (-2.5, 0), (2.5, 0)),
        ("pass left of box1 then pass above box1", (0, -2.5), (2.5, 0)),
    ],
)
@pytest.mark.parametrize(("backend", "solver"), [("cvxpy", "highs"), ("pyomo", "highs")])
def test_spatial_styles_solve_and_verify(style, start, goal, backend, solver):
    text = BOX + f"agent d : uav {{ start {start} goal {goal} segments 9 {style} }}\n"
    sol = solve_mission(compile_text(text), backend=backend, solver=solver, time_limit=60)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()


@pytest.mark.parametrize("direction", ["ccw", "cw", ""])
def test_circle_counts_net_turns_in_every_direction(direction):
    """Crossings of four rays from the centre, counted net, force a whole turn: a plan that
    winds back, or starts its count on a corner where ring boxes overlap, cannot pass."""
    text = BOX + (
        # the box cover's shortest route for a whole turn and on to the goal visits 12 regions
        "agent d : uav { start (-2.5, -2.5) goal (2.5, 2.5) segments 12 "
        f"circle box1 {direction} }}\nsatisfy\n"
    )
    sol = solve_mission(compile_text(text), time_limit=60)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()
    (check,) = [c for c in sol.verdict.checks if c.name == "circle"]
    if direction:
        assert (check.value > 0) == (direction == "ccw")
    assert abs(check.value) >= 2 * 3.14159 - 3.14159 / 2


def test_the_wrong_side_fails_verification():
    """A plan for `pass left` checked against `pass right`: the verifier reads the geometry."""
    left = compile_text(
        BOX + "agent d : uav { start (0, -2.5) goal (0, 2.5) segments 7 pass left of box1 }\n"
    )
    right = compile_text(
        BOX + "agent d : uav { start (0, -2.5) goal (0, 2.5) segments 7 pass right of box1 }\n"
    )
    sol = solve_mission(left, time_limit=60)
    assert sol.verified
    from m3pdsl.verify import verify_uav

    verdict = verify_uav(right, sol.paths)
    assert [c.name for c in verdict.failures()] == ["pass"]


THREE = """
workspace [-3, 3] x [-3, 3]
obstacle block = box (-0.4, -0.4) .. (0.4, 0.4)
point meet free
agent a : uav { start (-2.5, -2.5) goal meet segments 4 }
agent b : uav { start (2.5, -2.5) goal meet segments 4 }
agent c : uav { start (0, 2.5) goal meet segments 4 }
distance(a.start, meet) >= 2
minimize length(a, b, c)
"""


def test_three_uavs_meet_with_a_lower_distance_bound():
    sol = solve_mission(compile_text(THREE), time_limit=60)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()
    meet = sol.points["meet"]
    assert ((meet - [-2.5, -2.5]) ** 2).sum() ** 0.5 >= 2 - 1e-6


def test_gurobi_on_a_small_mission():
    from m3pdsl.backends import LicenseLimitError, SolverError

    mission = compile_text(
        BOX + "agent d : uav { start (0, -2.5) goal (0, 2.5) segments 3 }\nminimize length_l1(d)\n"
    )
    try:
        sol = solve_mission(mission, backend="pyomo", solver="gurobi", time_limit=30)
    except LicenseLimitError as err:
        pytest.skip(f"Gurobi's size-limited license refuses this model: {err}")
    except SolverError as err:
        if "not installed" in str(err):
            pytest.skip(f"gurobipy is not installed: {err}")
        raise
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()


@pytest.mark.parametrize("suffix", [".lp", ".mps"])
def test_export_reads_back_in_highs_with_the_same_milp_optimum(tmp_path, suffix):
    import highspy

    mission = compile_text(
        BOX + "agent d : uav { start (0, -2.5) goal (0, 2.5) segments 4 }\nminimize length_l1(d)\n"
    )
    out = tmp_path / f"m{suffix}"
    proc = subprocess.run(
        [sys.executable, "-m", "m3pdsl", "export", "-", str(out)],
        input=BOX
        + "agent d : uav { start (0, -2.5) goal (0, 2.5) segments 4 }\nminimize length_l1(d)\n",
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    assert h.readModel(str(out)) == highspy.HighsStatus.kOk
    h.run()
    direct = solve_mission(mission, time_limit=60)
    assert h.getInfo().objective_function_value == pytest.approx(
        direct.result.objective, rel=1e-6, abs=1e-6
    )


def test_convex_hull_membership_gives_the_same_optimum():
    from m3pdsl.compiler.printer import mission_to_text

    base = mission_to_text(load_mission(TWO_BOXES))
    bigm = solve_mission(compile_text(base + "discretize { membership bigm }\n"), time_limit=60)
    hull = solve_mission(compile_text(base + "discretize { membership hull }\n"), time_limit=60)
    assert bigm.verified and hull.verified
    assert hull.result.objective == pytest.approx(bigm.result.objective, abs=1e-6)
    assert hull.lowered.model.stats().num_vars > bigm.lowered.model.stats().num_vars


def test_a_start_close_to_two_boxes_lies_in_a_region():
    """benchmarks/uav.py seed 0 mission m012: IRIS grew a region that left its own seed out."""
    mission = load_mission(ROOT / "tests" / "missions" / "multi_uav_seed_in_region.m3p")
    sol = solve_mission(mission, time_limit=60)
    assert sol.status.has_solution, sol.message
    assert sol.verified, sol.verdict.summary()


def test_cli_solve_stdout_is_the_report_only():
    proc = subprocess.run(
        [sys.executable, "-m", "m3pdsl", "solve", str(TWO_BOXES)], capture_output=True, text=True
    )
    assert proc.returncode == 0
    assert proc.stdout.splitlines()[0].startswith(f"{TWO_BOXES}: optimal")
    assert "HiGHS" not in proc.stdout.splitlines()[0]


def test_infeasible_plans_say_why():
    walled = compile_text(
        "workspace [-3, 3] x [-3, 3]\nobstacle wall = box (-0.2, -3) .. (0.2, 3)\n"
        "agent d : uav { start (-2, 0) goal (2, 0) segments 4 }\n"
    )
    sol = solve_mission(walled, time_limit=30)
    assert sol.status is Status.INFEASIBLE  # a proof about the free space, before any MIP
    assert "lie in different pieces of the free space" in sol.message and sol.result is None
    short = compile_text(
        BOX + "agent d : uav { start (-2.5, -2.5) goal (2.5, 2.5) segments 3 circle box1 ccw }\n"
    )
    sol = solve_mission(short, time_limit=30)
    # too few segments fixed by hand: no plan at this discretization, never `infeasible`
    assert sol.status is Status.NO_PLAN
    assert sol.message.startswith("no plan at this discretization")
    # the route the compiler finds says how many
    assert "`d` has 3 segments" in sol.message and "or more" in sol.message

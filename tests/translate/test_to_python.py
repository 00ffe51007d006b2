"""Missions translated to programs in the paper's format: their shape, their format, and (with the
handbook) that they run in the sandbox and solve, UAV plans verified against the mission."""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from m3pdsl.compiler import run_front_end
from m3pdsl.ir import models as ir
from m3pdsl.sandbox import PAPER_API, run_program
from m3pdsl.translate import mission_to_program
from m3pdsl.translate.to_python import DEFAULT_GRASP_FINGERS

MISSIONS = sorted((Path(__file__).parents[1] / "missions").glob("*.m3p"))
BUILTINS = {"len", "range"}
# Cheap enough for every run; the others are marked slow (each solves a real MIP in the sandbox).
QUICK = {"ik_two_obstacles", "multi_uav_seed_in_region"}


def _mission(path: Path) -> ir.Mission:
    res = run_front_end(path.read_text(), str(path))
    assert res.ok, path
    return res.mission


def _source(text: str) -> ir.Mission:
    res = run_front_end(text, "test.m3p")
    assert res.ok, res.diagnostics
    return res.mission


def _calls(tree: ast.AST) -> set[str]:
    """Every called name: `f` for `f(...)`, `cp.x.y` for attribute calls."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f, parts = node.func, []
            while isinstance(f, ast.Attribute):
                parts.append(f.attr)
                f = f.value
            assert isinstance(f, ast.Name), ast.dump(node.func)
            out.add(".".join([f.id, *reversed(parts)]))
    return out


def _ruff() -> list[str] | None:
    exe = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    return [exe] if Path(exe).exists() else None


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.stem)
def test_program_parses_and_calls_only_the_api(path):
    mission = _mission(path)
    text = mission_to_program(mission)
    assert text == mission_to_program(mission)  # deterministic
    tree = ast.parse(text)
    imports = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert imports <= {"cvxpy", "numpy"}
    assert not any(isinstance(n, ast.ImportFrom) for n in ast.walk(tree))
    for name in _calls(tree):
        root = name.split(".")[0]
        assert name in PAPER_API or name in BUILTINS or root in ("cp", "np"), name
    assert "solve_problem" in _calls(tree) and "add_objective" in _calls(tree)
    assert "constraints = []" in text


def test_programs_are_ruff_formatted():
    ruff = _ruff()
    if ruff is None:
        pytest.skip("ruff is not installed")
    for path in MISSIONS:
        text = mission_to_program(_mission(path))
        for extra in (["--isolated", "--line-length", "88"], ["--isolated"]):
            done = subprocess.run(
                [*ruff, "format", "--check", *extra, "--stdin-filename", "prog.py", "-"],
                input=text,
                capture_output=True,
                text=True,
            )
            assert done.returncode == 0, f"{path.stem}: {done.stdout}{done.stderr}"


def test_the_paper_uav_listing_shape():
    text = mission_to_program(_mission(MISSIONS[0].with_name("uav_left_top.m3p")))
    assert "start_pos = [1.8, 0.3]\ngoal_pos = [-0.4, 2.0]\n" in text
    assert (
        '"lb": [[0.0], [-1.5]],\n        "ub": [[0.9], [-0.7]],\n        "style": "left",' in text
    )
    assert '"style": "top",' in text
    assert "C, H, var_dict = initialize_trajectory_problem(num_segments, len(iris_regions))" in text
    assert "constraints += add_spatial_relation_constraints(H, styles)" in text
    assert 'objective = add_objective(["trajectory_smoothness"])' in text
    assert text.rstrip().endswith(
        "status, cost, solution = solve_problem(constraints, objective, var_dict)"
    )
    assert "Note: the order of the spatial instructions of `drone`" in text


def test_multi_uav_shares_a_point_variable_and_one_trajectory_problem():
    text = mission_to_program(_mission(MISSIONS[0].with_name("multi_uav_rendezvous.m3p")))
    assert 'meet = cp.Variable(2, name="meet")' in text
    assert "constraints += add_collision_free_constraints(meet, iris_regions)" in text
    assert "goal_list = [meet, meet]" in text
    assert "styles_list = [[styles[0]], [styles[1]]]" in text
    assert "C_list, H_list, var_dict = initialize_trajectory_problem(" in text
    assert "directions @ (meet - np.array([0.0, 1.0])) <= 1.5 * np.cos(np.pi / 8)" in text
    assert 'var_dict["meet"] = meet' in text


def test_styles_times_couplings_and_objective_weights():
    mission = _source(
        """
        workspace [-3, 3] x [-3, 3]
        obstacle pole = box (-0.4, -0.4) .. (0.4, 0.4)
        obstacle rock = polygon [(1, 1), (2, 1), (1.5, 2)]
        agent a : uav { start (-2.5, -2.5) circle pole times 2 ccw }
        agent b : uav { start (-2.5, 2.5) goal (2.5, 2.5) pass right of pole pass above rock }
        agent w : biped { left (-2.5, 0) right (-2.1, 0) steps 8 }
        w.goal = a.goal
        distance(a.goal, b.goal) >= 1
        minimize smoothness(a) + 2 * smoothness(b) + steps(w)
        """
    )
    text = mission_to_program(mission)
    ast.parse(text)
    assert '"style": ["circle_ccw", "right"],' in text
    assert '"vertices": [[1.0, 1.0], [2.0, 1.0], [1.5, 2.0]],' in text
    assert "styles[0].times = 2  # circle_ccw pole 2 times" in text
    assert "styles_list = [[styles[0]], [styles[1], styles[2]]]" in text
    # a's goal is coupled to the walker's: one variable, tied by both endpoint calls
    assert 'a_goal = cp.Variable(2, name="a_goal")' in text
    assert "goal_list = [a_goal, goal_b]" in text
    assert "positions,\n    [start_left, start_right],\n    a_goal,\n)" in text
    assert "far_0 = cp.Variable(8, boolean=True" in text
    assert 'add_objective(["trajectory_smoothness", "step_count"])' in text
    assert "add_objective applies `trajectory_smoothness` to every robot of its kind" in text


def test_holding_chains_get_regions_without_the_object():
    text = mission_to_program(_mission(MISSIONS[0].with_name("footstep_ik_grasp.m3p")))
    assert "chain_regions, _, chain_styles, _ = generate_iris_regions(" in text
    assert "chain_regions,\n    projection_clearance=True," in text
    assert "end_effector=arm_target" in text
    assert 'arm_target = cp.Variable(2, name="arm_target")' in text


def test_grasp_contact_count_matches_the_handbook():
    import m3pdsl.handbook.functions as functions

    assert functions.DEFAULT_GRASP_FINGERS == DEFAULT_GRASP_FINGERS
    text = mission_to_program(_mission(MISSIONS[0].with_name("grasp_triangle.m3p")))
    assert "initialize_grasp_problem selects 2 contacts and `grip` needs 3" in text
    assert "end_effector=pivots[-1]" in text


def _run_and_check(path: Path) -> None:
    mission = _mission(path)
    result = run_program(mission_to_program(mission), mission, time_limit=240)
    assert result["status"] == "ok", (result["error"], result["stderr"][-2000:])
    assert result["call_log"][-1] == "solve_problem"
    if re.search(r"^# expect: infeasible$", path.read_text(), re.MULTILINE):
        assert result["solve_status"] == "infeasible", result["solve_status"]
        return
    assert result["solve_status"] in ("optimal", "feasible"), result["solve_status"]
    ver = result["verification"]
    assert not ver["unmapped"], ver["unmapped"]
    assert set(ver["mapped"]) >= {a.name for a in mission.agents}
    failed = [c for c in ver["verdict"]["checks"] if not c["ok"]]
    ordered = any(
        len(i.sequence) > 1 for a in mission.agents for i in getattr(a, "instructions", [])
    )
    if ordered:  # the paper's API cannot order styles: only the order may fail
        assert all(c["name"] == "order" for c in failed), failed
    else:
        assert not failed and ver["ok"] is True, failed


@pytest.mark.parametrize("path", [p for p in MISSIONS if p.stem in QUICK], ids=lambda p: p.stem)
def test_programs_run_in_the_sandbox_and_solve(path):
    _run_and_check(path)


# The heaviest programs (two circles' worth of segments, three agents with a gripper) take one to
# two minutes each through the handbook's CVXPY path; the compiler's own tests solve the same
# missions, so CI runs the rest.
HEAVY = {"multi_uav_rendezvous", "uav_circle_twice", "uav_ik_grasp"}


@pytest.mark.slow
@pytest.mark.parametrize(
    "path", [p for p in MISSIONS if p.stem not in QUICK | HEAVY], ids=lambda p: p.stem
)
def test_programs_run_in_the_sandbox_and_solve_slow(path):
    _run_and_check(path)

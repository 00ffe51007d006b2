"""Issue 31, item 5: the pipeline's own plans pass its own verifier on the styled missions that
once ended in exit 5, under every strategy; and plans the MIP admits under other objectives
(random linear ones over the control points, which push a plan to the edges of what the rows
allow) verify too, so the formulation is no looser than the verifier's checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from m3pdsl.backends.solve import solve
from m3pdsl.compiler.frontend import compile_text
from m3pdsl.compiler.lower import lower
from m3pdsl.pipeline import solve_mission
from m3pdsl.verify.mission import Plan, verify_mission

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def _with(path: str, after: str, extra: str) -> str:
    text = (MISSIONS / path).read_text()
    assert after in text
    return text.replace(after, f"{after}\n{extra}", 1)


def case_grasp_above_then_below() -> str:
    """`uav_ik_grasp.m3p` with `pass above pillar then pass below pillar` beside its own
    `pass below pillar`."""
    return _with(
        "uav_ik_grasp.m3p", "  pass below pillar", "  pass above pillar then pass below pillar"
    )


def case_left_twice() -> str:
    """The paper's UAV example with an obstacle in the way and `pass left of upper times 2`."""
    text = _with(
        "uav_left_top.m3p",
        "obstacle upper = box (-1.3, 0) .. (-0.3, 0.7)",
        "obstacle extra = box (0.456, -0.304) .. (1.235, 0.300)",
    )
    return text.replace(
        "  pass left of bottom then pass above upper",
        "  pass left of bottom then pass above upper\n  pass left of upper times 2",
    )


def case_circle_four_ccw() -> str:
    """The paper's UAV example with `circle upper times 4 ccw`."""
    return _with(
        "uav_left_top.m3p",
        "  pass left of bottom then pass above upper",
        "  circle upper times 4 ccw",
    )


CASES = {
    "grasp_above_then_below": case_grasp_above_then_below,
    "left_twice": case_left_twice,
    "circle_four_ccw": case_circle_four_ccw,
}


def _failed(sol) -> list[str]:
    return [] if sol.verdict is None else [c.detail for c in sol.verdict.checks if not c.ok]


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("strategy", ["auto", "joint"])
def test_styled_plan_verifies(case: str, strategy: str) -> None:
    mission = compile_text(CASES[case](), f"{case}.m3p")
    sol = solve_mission(mission, time_limit=60, strategy=strategy)
    assert sol.plan is not None, sol.message
    assert sol.verified, _failed(sol)


def _random_objective_plans(text: str, count: int, seed: int, time_limit: float):
    """Plans the lowered MIP admits, each under its own random linear objective on every UAV's
    control points (the mission's objective dropped), searched from the compiler's routes."""
    mission = compile_text(text)
    rng = np.random.default_rng(seed)
    for k in range(count):
        low = lower(mission)
        fresh = low.model.without_objective()  # the same columns and rows, another objective
        for name, tr in low.trajectories.items():
            fresh.add_linear_objective(f"random:{name}", [(tr.C, rng.normal(size=tr.C.size))])
        res = solve(fresh, time_limit=time_limit, hints=low.hints(), search="hint+full")
        if res.x is None:
            continue
        paths = {n: res.x[tr.C.index] for n, tr in low.trajectories.items()}
        points = {n: res.x[P.index] for n, P in low.points.items()}
        yield k, mission, Plan(paths=paths, points=points)


@pytest.mark.slow
@pytest.mark.parametrize("case", ["left_twice", "circle_four_ccw"])
def test_plans_under_random_objectives_verify(case: str) -> None:
    got = 0
    for k, mission, plan in _random_objective_plans(CASES[case](), 2, seed=31, time_limit=8):
        got += 1
        verdict = verify_mission(mission, plan)
        assert verdict.ok, (k, [c.detail for c in verdict.checks if not c.ok])
    assert got, "no plan under any random objective"

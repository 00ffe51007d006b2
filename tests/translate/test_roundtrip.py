"""Round trip on generated missions: each mission as a Python program, run in the sandbox, gets
the status the mission path gets and the objective within 1e-6 relative
(`m3pdsl.translate.roundtrip`): both paths pose and solve the same MIP.

The 52 missions are 4 of each of the 13 bench families (`roundtrip_tasks`); the first of each
single-modal family (one per modality) runs in the quick test, the other 47 in the slow one,
each solving the missions the run selected two at a time when its first test runs (the suite
runs without `-n`; under pytest-xdist each test solves its own).
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from m3pdsl.bench.generate import FAMILIES, SINGLE_MODAL
from m3pdsl.compiler import run_front_end
from m3pdsl.translate.roundtrip import (
    OBJECTIVE_RTOL,
    PER_FAMILY,
    SOLVED,
    draw,
    model_difference,
    relative_difference,
    roundtrip,
    roundtrip_drawn,
    roundtrip_tasks,
)

SEED = 0
TASKS = roundtrip_tasks(PER_FAMILY)
BY_ID = {t.id: t for t in TASKS}
QUICK = [next(t.id for t in TASKS if t.family == f) for f in SINGLE_MODAL]
SLOW = [t.id for t in TASKS if t.id not in QUICK]
WORKERS = max(1, min(2, os.cpu_count() or 1))
CORPUS = sorted((Path(__file__).parents[1] / "missions").glob("*.m3p"))
# Where a program cannot pose the mission's MIP entry for entry (each says why; the objectives
# still agree, see the round trips):
NOT_THE_SAME_MIP = {
    # a fingers-only program makes no regions, so the handbook knows no workspace to bound the
    # held contact by; the lowering gives every hand one (2 + count columns its objective does
    # not use)
    "fingers_pentagon": "columns",
    "finger-selection": "columns",
    # `a then b`: the paper's API has no order between spatial instructions
    "uav_left_top": "rows",
    # a fixed shared point is a constant in a program: the same rows fix the points it names,
    # in the order of the agents rather than the point's first
    "multi_footstep": "other rows",
}


@cache
def _drawn(task_id: str):
    return draw(BY_ID[task_id], SEED)


@cache
def _records(ids: tuple[str, ...]) -> dict[str, dict]:
    drawn = [_drawn(i) for i in ids]
    if WORKERS == 1 or len(ids) < 2:
        return {d.id: roundtrip_drawn(d) for d in drawn}
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=WORKERS, mp_context=ctx) as pool:
        return {r["id"]: r for r in pool.map(roundtrip_drawn, drawn)}


def _check(r: dict) -> None:
    assert r["error"] is None, r
    if "model_difference" in r:
        expected = NOT_THE_SAME_MIP.get(r["family"])
        diff = r["model_difference"]
        assert diff is None if expected is None else expected in diff, diff
    assert r["status_match"], (r["dsl_status"], r["python_status"])
    if r["dsl_status"] == "optimal":
        # the same MIP has the same optimum; a `feasible` stop at a limit depends on the load
        assert r["objective_rel_diff"] <= OBJECTIVE_RTOL, r
    # the program's plan verifies against the mission wherever the mission path's does
    assert r["python_verified"] or not r["dsl_verified"], r["python_failed_checks"]
    assert r["status_match"] and (r["objective_match"] or r["dsl_status"] != "optimal")


def test_the_round_trip_draws_52_missions_over_the_13_families():
    assert len(TASKS) == 52 == len(QUICK) + len(SLOW)
    assert [t.family for t in TASKS] == [f for f in FAMILIES for _ in range(PER_FAMILY)]
    assert not any(t.infeasible for t in TASKS)
    assert roundtrip_tasks(PER_FAMILY) == TASKS  # deterministic
    d = _drawn(QUICK[0])
    assert draw(BY_ID[QUICK[0]], SEED).mission == d.mission  # the same IR when drawn again
    assert d.mission.solve is None  # no solve settings the program would have to pass on


@pytest.mark.parametrize("path", CORPUS, ids=lambda p: p.stem)
def test_the_program_poses_the_missions_mip(path):
    res = run_front_end(path.read_text(), str(path))
    assert res.ok
    diff = model_difference(res.mission)
    expected = NOT_THE_SAME_MIP.get(path.stem)
    assert diff is None if expected is None else expected in diff, diff


def test_relative_difference():
    assert relative_difference(None, 1.0) is None
    assert relative_difference(2.0, 2.0) == 0.0
    assert relative_difference(1e-16, 3e-19) < 1e-15  # absolute below 1
    assert relative_difference(100.0, 100.0001) == pytest.approx(1e-6)
    assert relative_difference(-1.5, 1.5) == pytest.approx(2.0)


def _record(task_id: str, request) -> dict:
    """The round trip of `task_id`, solved with those of the other tests of this function that
    the run selected, two at a time (each on its own under pytest-xdist)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        ids: tuple[str, ...] = (task_id,)
    else:
        name = request.node.originalname
        ids = tuple(
            item.callspec.params["task_id"]
            for item in request.session.items
            if getattr(item, "originalname", None) == name
        )
    return _records(ids)[task_id]


@pytest.mark.parametrize("task_id", QUICK)
def test_round_trip_one_mission_per_modality(task_id, request):
    r = _record(task_id, request)
    _check(r)
    assert r["dsl_status"] in SOLVED and r["both_verified"]
    assert np.isfinite(r["dsl_s"]) and np.isfinite(r["python_s"])


@pytest.mark.slow
@pytest.mark.parametrize("task_id", SLOW)
def test_round_trip_every_generated_mission(task_id, request):
    _check(_record(task_id, request))


def test_a_single_round_trip_in_process():
    """`roundtrip` itself (not through the worker pool): the record's fields."""
    r = roundtrip(_drawn(QUICK[2]).mission)  # a footstep mission, a pure MILP
    assert set(r) >= {"dsl_status", "python_status", "objective_rel_diff", "both_verified"}
    # the same MIP on HiGHS both ways; the mission's goes to HiGHS as arrays (the direct
    # backend), the program's through CVXPY: equal up to the last bits of a float
    assert r["match"] and r["objective_rel_diff"] <= 1e-12


def test_a_program_of_its_own_is_flat_where_affine_and_cvxpy_otherwise():
    import cvxpy as cp

    import m3pdsl.handbook as hb
    from m3pdsl.handbook.session import current, reset_session

    def setup():
        reset_session()
        om = {"o": {"lb": [-0.5, -0.5], "ub": [0.5, 0.5], "style": "none"}}
        regions, *_ = hb.generate_iris_regions([-2, -2], [2, 2], [[-1.5, 0], [1.5, 0]], 4, om)
        C, H, vd = hb.initialize_trajectory_problem(4, len(regions))
        meet = cp.Variable(2, name="meet")
        cons = hb.add_segment_assignment_constraints(H)
        cons += hb.add_region_membership_constraints(C, H, regions)
        cons += hb.add_trajectory_continuity_constraints(C)
        cons += hb.add_trajectory_endpoint_constraints(C, [-1.5, 0], meet)
        cons += [meet[1] >= 1.0, cp.sum(meet) <= 2.5]  # rows of the program's own
        return cons, meet, vd

    cons, meet, vd = setup()  # the handbook's objective: the flat model
    status, cost, sol = hb.solve_problem(cons, hb.add_objective(["trajectory_smoothness"]), vd)
    assert status in SOLVED and current().last_solve["model"] == "flat"
    assert meet.value[1] >= 1.0 - 1e-7 and meet.value.sum() <= 2.5 + 1e-7
    assert np.allclose(sol["C"][-1], np.r_[meet.value, meet.value, meet.value, meet.value][-2:])

    cons, meet, vd = setup()  # an affine objective of its own: still flat
    status, cost, _ = hb.solve_problem(cons, cp.Minimize(meet[0] + 2 * meet[1]), vd)
    assert status == "optimal" and current().last_solve["model"] == "flat"
    assert cost == pytest.approx(meet.value[0] + 2 * meet.value[1], abs=1e-7)

    cons, meet, vd = setup()  # a quadratic objective of its own: through CVXPY
    status, cost, _ = hb.solve_problem(cons, cp.Minimize(cp.sum_squares(meet - [1.0, 1.5])), vd)
    assert status in SOLVED and current().last_solve["model"] == "cvxpy"

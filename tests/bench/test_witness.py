"""Witnessed missions: every family yields missions whose witness plans (built without the MIP)
pass `verify_mission`, the same for the same seed; a few of them solved through the pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from m3pdsl.bench.witness import (
    FAMILIES,
    bspline_bezier,
    classify,
    witness,
    witnessed_missions,
)
from m3pdsl.compiler import compile_text
from m3pdsl.geometry import shapes
from m3pdsl.ir import models as ir
from m3pdsl.verify.arm import segment_depth
from m3pdsl.verify.mission import verify_mission
from m3pdsl.verify.uav import verify_uav

pytest.importorskip("ompl", reason="witness UAV paths and walks are planned with OMPL")


def _box(o: ir.Obstacle) -> shapes.ConvexShape:
    return shapes.box(o.shape.lower, o.shape.upper)


def _arrays(plan) -> dict[str, np.ndarray]:
    out = {f"path.{k}": v for k, v in plan.paths.items()}
    out |= {f"point.{k}": np.asarray(v) for k, v in plan.points.items()}
    out |= {f"arm.{k}": a.pivots for k, a in plan.arms.items()}
    out |= {f"walk.{k}": w.steps for k, w in plan.walks.items()}
    out |= {f"grasp.{k}": g.contacts for k, g in plan.grasps.items()}
    return out


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_yields_witnesses_that_verify(family):
    (w,) = witnessed_missions(1, seed=3, families=[family])
    assert w.family == family and w.text.startswith(f"# family: {family}\n")
    mission = compile_text(w.text)  # real mission text: it compiles to the mission verified
    assert mission == w.mission
    verdict = verify_mission(mission, w.plan)
    assert verdict.ok, verdict.summary()
    modalities = {a.modality for a in mission.agents}
    assert set(w.plan.paths) == {a.name for a in mission.agents if a.modality == "uav"}
    assert ("biped" in modalities) == bool(w.plan.walks)
    assert bool(modalities & {"arm", "gripper"}) == bool(w.plan.arms)
    assert bool(modalities & {"fingers", "gripper"}) == bool(w.plan.grasps)
    assert all(w.how.get(a.name) for a in mission.agents), w.how


def test_witnesses_are_deterministic_per_seed():
    fams = ["uav", "footstep", "grasp", "multi-uav"]
    one = list(witnessed_missions(1, seed=7, families=fams))
    two = list(witnessed_missions(1, seed=7, families=fams))
    for a, b in zip(one, two, strict=True):
        assert a.text == b.text
        pa, pb = _arrays(a.plan), _arrays(b.plan)
        assert pa.keys() == pb.keys()
        assert all(np.array_equal(pa[k], pb[k]) for k in pa), a.family
    other = list(witnessed_missions(1, seed=8, families=fams))
    assert [w.text for w in other] != [w.text for w in one]


def test_uav_witnesses_cover_circles_and_then_chains():
    """The uav family cycles its recipes: a circle and `then` chains of two and three styles
    come up within the first seven missions, each flown by a C2 path that verifies."""
    ws = [witness("uav", 0, i) for i in range(7)]
    styles = [
        [len(ins.sequence) for ins in a.instructions]
        for w in ws
        for a in w.mission.agents
        if isinstance(a, ir.UavAgent)
    ]
    kinds = {
        s.kind for w in ws for a in w.mission.agents for ins in a.instructions for s in ins.sequence
    }
    assert "circle" in kinds
    assert any(2 in s for s in styles) and any(3 in s for s in styles)
    for w in ws:
        for c in w.plan.paths.values():
            assert c.ndim == 3 and c.shape[1:] == (4, 2)
            assert np.allclose(c[1:, 1] - c[1:, 0], c[:-1, 3] - c[:-1, 2], atol=1e-9)  # C1


def test_multi_uav_has_three_or_four_uavs_and_ik_arms_near_obstacles():
    ns = [len(witness("multi-uav", 0, i).mission.agents) for i in range(4)]
    assert max(ns) >= 3
    gaps = []
    for i in range(6):
        w = witness("ik", 0, i)
        P = w.plan.arms["arm"].pivots
        gaps.append(
            min(
                -segment_depth(P[k], P[k + 1], _box(o))[0]
                for o in w.mission.obstacles
                for k in range(len(P) - 1)
            )
        )
    assert 0 < min(gaps) < 0.1  # some chain passes within 0.1 of a box, none touches one


def test_bspline_bezier_is_c2_and_ends_on_its_points():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [2.0, 1.5], [3.0, 0.0]])
    c = bspline_bezier(pts)
    assert c.shape == (len(pts) + 1, 4, 2)
    assert np.array_equal(c[0, 0], pts[0]) and np.array_equal(c[-1, 3], pts[-1])
    m = ir.Mission(
        workspace=ir.Workspace(lower=[-1, -1], upper=[4, 4]),
        agents=[ir.UavAgent(name="d", start=[0.0, 0.0], goal=[3.0, 0.0])],
    )
    verdict = verify_uav(m, {"d": c})
    assert verdict.ok, verdict.summary()


# the families whose solves take a few seconds on this machine
CHEAP = ("uav", "ik", "footstep", "finger-selection", "footstep+ik", "multi-ik")


@pytest.mark.slow
def test_witnessed_missions_solve_and_verify_through_the_pipeline():
    """One mission of each cheap family, solved with the defaults: none may come back
    infeasible (its witness is a plan), and each must verify."""
    from m3pdsl.pipeline import solve_mission

    outcomes = {}
    for w in witnessed_missions(1, seed=0, families=CHEAP):
        sol = solve_mission(w.mission, time_limit=60)
        outcomes[w.id] = (classify(sol), sol.message)
    assert not [k for k, (o, _) in outcomes.items() if o == "infeasible"], outcomes
    assert all(o == "solved" for o, _ in outcomes.values()), outcomes

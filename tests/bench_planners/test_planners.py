"""benchmarks/planners.py: OMPL's RRT* and BIT* beside the MIP on one planar mission with a style,
and the paper's smoothness measure on known polylines."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "planners.py"


@pytest.fixture(scope="module")
def planners():
    spec = importlib.util.spec_from_file_location("bench_planners_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_discrete_curvature_on_known_polylines(planners):
    line = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    assert planners.smoothness(line, 0.05) == pytest.approx(0.0, abs=1e-12)
    corner = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    # a right angle on a sample: one second difference of length sqrt(2) * spacing
    assert planners.smoothness(corner, 0.1) == pytest.approx(math.sqrt(2) * 0.1, rel=1e-9)
    pts = planners.resample(corner, 0.1)
    assert np.allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), 0.1)


def test_both_planners_on_a_planar_mission(planners):
    pytest.importorskip(
        "ompl", reason="OMPL's Python bindings are not installed: pip install -e '.[planners]'"
    )
    from uav_missions import generate_mission

    planners.seed_ompl(0)
    gm = generate_mission(0, 2)  # one UAV, `pass left of box2`
    assert gm.n_uavs == 1 and gm.n_styles == 1
    row = planners.run_mission(gm, planners.Options(planner_time=0.5))
    assert "error" not in row, row.get("traceback")
    assert row["mip"]["verified"]
    (uav,) = row["uavs"]
    assert [w["why"].split(" (")[0] for w in uav["waypoints"]] == [
        "start",
        "pass left of box2",
        "pass left of box2",
        "goal",
    ]
    for name in planners.PLANNERS:
        rec = uav["planners"][name]
        assert rec["found"], name
        for variant in planners.VARIANTS:
            m = rec[variant]
            assert m["ok"] and m["collision_free"] and m["styles_ok"], (name, variant, m)
            assert 0 < m["length_ratio"] < 2 and math.isfinite(m["smoothness_ratio"])
            # the planner connects the same points, so it cannot beat the straight line
            assert m["length"] >= np.linalg.norm(
                np.subtract(uav["waypoints"][-1]["point"], uav["waypoints"][0]["point"])
            )
    summary = planners.summarize([row])
    assert summary["planners"]["RRT*"]["raw"]["all"]["ok"] == 1

"""Issue 31: the time limit holds while lowering. A world of many polygon obstacles spends its
time growing IRIS regions, before any solver runs; the solve's deadline stops that growth and the
answer is TIME_LIMIT (exit 4), not a solve that runs on for minutes."""

from __future__ import annotations

import random
import time

import numpy as np

from m3pdsl.backends import Status
from m3pdsl.compiler.frontend import compile_text
from m3pdsl.compiler.lower import obstacle_shape
from m3pdsl.geometry import regions
from m3pdsl.pipeline import solve_mission


def _triangles(n: int, seed: int = 1) -> str:
    rng = random.Random(seed)
    lines = ["workspace [0, 100] x [0, 100]"]
    for i in range(n):
        x, y = rng.uniform(5, 95), rng.uniform(5, 95)
        lines.append(
            f"obstacle o{i} = polygon [({x:.2f}, {y:.2f}), ({x + 0.8:.2f}, {y:.2f}), "
            f"({x + 0.3:.2f}, {y + 0.9:.2f})]"
        )
    lines.append("agent d : uav {\n  start (1, 1)\n  goal (99, 99)\n}")
    return "\n".join(lines) + "\n"


def test_time_limit_holds_while_growing_regions() -> None:
    mission = compile_text(_triangles(150))
    t0 = time.perf_counter()
    sol = solve_mission(mission, time_limit=3)
    took = time.perf_counter() - t0
    # growing all 304 regions takes 40 s and more here; the deadline stops it near 3 s (the
    # margin is for a cold import of Drake on a loaded machine)
    assert took < 3 + 12, took
    assert sol.status is Status.TIME_LIMIT, sol.message
    assert "safe regions" in sol.message


def test_time_limit_holds_in_a_3d_box_world() -> None:
    """120 boxes in 3D: too many cells for the exact cover, so IRIS; the seeds' grid is thinned
    and both the seeds and the growing stop at the deadline."""
    rng = random.Random(2)
    lines = ["workspace [0, 20] x [0, 20] x [0, 20]"]
    for i in range(120):
        x, y, z = (rng.uniform(2, 16) for _ in range(3))
        s = rng.uniform(0.1, 0.6)
        lines.append(
            f"obstacle o{i} = box ({x:.3f}, {y:.3f}, {z:.3f}) .. "
            f"({x + s:.3f}, {y + s:.3f}, {z + s:.3f})"
        )
    lines.append("agent d : uav { start (0.5, 0.5, 0.5) goal (19.5, 19.5, 19.5) }")
    mission = compile_text("\n".join(lines) + "\n")
    t0 = time.perf_counter()
    sol = solve_mission(mission, time_limit=2)
    assert time.perf_counter() - t0 < 2 + 12
    assert sol.status is Status.TIME_LIMIT, sol.message


def test_safe_regions_deadline_raises() -> None:
    mission = compile_text(_triangles(40))
    obs = [obstacle_shape(o) for o in mission.obstacles]
    ws = mission.workspace
    try:
        regions.safe_regions(ws.lower, ws.upper, obs, [], max_regions=50, deadline=0.0)
    except regions.OutOfTime as e:
        assert "safe regions" in str(e)
    else:
        raise AssertionError("a deadline in the past did not stop the growth")


def test_free_cells_match_the_pointwise_test() -> None:
    """The vectorized cell filter keeps exactly the centres no obstacle contains."""
    mission = compile_text(_triangles(30, seed=7))
    obs = [obstacle_shape(o) for o in mission.obstacles]
    ws = mission.workspace
    got = np.array(regions.free_cells(ws.lower, ws.upper, obs))
    lo, hi = np.asarray(ws.lower), np.asarray(ws.upper)
    cuts = []
    for i in range(2):
        c = {lo[i], hi[i]}
        for o in obs:
            b0, b1 = o.bounds()
            c.update(x for x in (b0[i], b1[i]) if lo[i] < x < hi[i])
        cuts.append(np.array(sorted(c)))
    mids = [0.5 * (c[:-1] + c[1:]) for c in cuts]
    grid = np.array(np.meshgrid(*mids, indexing="ij")).reshape(2, -1).T
    want = np.array([p for p in grid if not any(o.contains(p, tol=1e-6) for o in obs)])
    assert got.shape == want.shape and np.array_equal(got, want)

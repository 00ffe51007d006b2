"""The maze and styled mission sets (m3pdsl.bench.uav) and benchmarks/peers.py on tiny missions
(real solves: ours, the paper's formulation on SCIP, GCS, RRT*, BIT*)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from m3pdsl.bench.uav import MAZE_WALL, maze_mission, mission_set, styled_missions
from m3pdsl.bench.validate import environment_problems
from m3pdsl.compiler import compile_text
from m3pdsl.ir import models as ir

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "peers.py"


def _boxes(m: ir.Mission) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array([o.shape.lower for o in m.obstacles], float)
    hi = np.array([o.shape.upper for o in m.obstacles], float)
    return lo, hi


def _inside(p, lo, hi, margin=0.0) -> bool:
    return bool(np.any(np.all((p > lo - margin) & (p < hi + margin), axis=1)))


@pytest.mark.parametrize(("cells", "walls"), [(5, 11), (10, 48), (15, 105)])
def test_maze_is_a_perfect_maze_of_merged_walls(cells, walls):
    gm = maze_mission(cells, 0)
    m = gm.mission
    assert gm.n_obstacles == len(m.obstacles) == walls  # seed 0; other seeds differ a little
    assert gm.n_uavs == 1 and gm.n_styles == 0 and not m.agents[0].instructions
    compile_text(gm.text, gm.id)
    lo, hi = _boxes(m)
    assert np.all(lo >= 0) and np.all(hi <= cells)
    assert np.allclose((hi - lo).min(axis=1), MAZE_WALL)  # thin boxes, each one wall thick
    assert environment_problems(m) == []  # the bench's V(E): no two obstacles overlap
    for i in range(len(lo)):
        over = np.all(np.minimum(hi[i], hi) - np.maximum(lo[i], lo) > 1e-9, axis=1)
        assert over.sum() == 1, m.obstacles[i].name
    a = m.agents[0]
    start, goal = np.array(a.start), np.array(a.goal)
    assert start.tolist() == [0.5, 0.5] and goal.tolist() == [cells - 0.5, cells - 0.5]
    assert not _inside(start, lo, hi, margin=0.4) and not _inside(goal, lo, hi, margin=0.4)
    # passages: the middle of each inner cell edge is free or walled; a perfect maze is a tree
    edges = []
    for i in range(cells):
        for j in range(cells):
            if i + 1 < cells:
                edges.append(((i, j), (i + 1, j), (i + 1.0, j + 0.5)))
            if j + 1 < cells:
                edges.append(((i, j), (i, j + 1), (i + 0.5, j + 1.0)))
    open_ = [(u, v) for u, v, mid in edges if not _inside(np.array(mid), lo, hi)]
    assert len(open_) == cells * cells - 1
    seen, todo = {(0, 0)}, [(0, 0)]
    while todo:
        c = todo.pop()
        for u, v in open_:
            for x, y in ((u, v), (v, u)):
                if x == c and y not in seen:
                    seen.add(y)
                    todo.append(y)
    assert len(seen) == cells * cells
    assert maze_mission(cells, 0).text == gm.text  # seeded
    assert maze_mission(cells, 1).text != gm.text


def test_styled_missions_compile_and_say_what_they_should():
    got = styled_missions(0)
    assert [g.id for g in got] == [
        "circle2-s0",
        "then3-s0",
        "slalom3-s0",
        "meet4-s0",
        "meet6-s0",
    ]
    for g in got:
        compile_text(g.text, g.id)
    circle, then, slalom, meet4, meet6 = (g.mission for g in got)
    (st,) = circle.agents[0].instructions[0].sequence
    assert (st.kind, st.times) == ("circle", 2) and "circle o times 2" in got[0].text
    (ins,) = then.agents[0].instructions
    assert [(s.kind, s.side.value, s.obstacle) for s in ins.sequence] == [
        ("pass", "left", "a"),
        ("pass", "above", "b"),
        ("pass", "right", "c"),
    ]
    assert "pass left of a then pass above b then pass right of c" in got[1].text
    assert [i.sequence[0].side.value for i in slalom.agents[0].instructions] == [
        "above",
        "below",
        "above",
    ]
    for m, n in ((meet4, 4), (meet6, 6)):
        assert len(m.agents) == n and [p.name for p in m.points] == ["meet"]
        assert all(a.goal == ir.Ref(name="meet") for a in m.agents)
    assert [g.text for g in styled_missions(0)] == [g.text for g in got]
    assert [g.text for g in styled_missions(1)] != [g.text for g in got]
    # the sets of benchmarks/uav.py and peers.py
    sets = mission_set("all", 2, 0)
    assert [g.set for g in sets] == ["random"] * 2 + ["styled"] * 2 + ["mazes"] * 2
    assert [g.id for g in sets[2:]] == ["circle2-s0", "then3-s0", "maze05-s0", "maze10-s0"]


@pytest.fixture(scope="module")
def peers():
    pytest.importorskip("ompl", reason="OMPL's Python bindings are not installed")
    pytest.importorskip("pydrake", reason="Drake is not installed")
    spec = importlib.util.spec_from_file_location("bench_peers_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_peers_on_a_small_maze(peers, tmp_path, capsys):
    out = tmp_path / "peers.json"
    args = ["--set", "mazes", "--count", "1", "--time-limit", "10", "--planner-time", "0.2"]
    assert peers.main([*args, "--no-warmup", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for m in peers.METHODS:
        assert f"maze05-s0  mazes  {m}" in text, m
    doc = json.loads(out.read_text())
    runs = doc["missions"][0]["runs"]
    assert list(runs) == list(peers.METHODS)
    for m in ("ours", "gcs", "rrt*", "bit*"):
        assert runs[m]["verified"], (m, runs[m])
        assert runs[m]["length"] > 4 * np.sqrt(2) and runs[m]["curvature"] > 0
    assert runs["paper-scip"]["status"] in ("optimal", "feasible", "time_limit"), runs["paper-scip"]
    assert runs["paper-scip"]["big_m"] == 10.0
    gurobi = runs["paper-gurobi"]
    assert gurobi["status"] != "error", gurobi
    if gurobi["status"] == "skipped":
        assert "licen" in gurobi["message"]
    s = doc["summary"]
    assert s["ours"]["time_ratio_vs_ours"] == pytest.approx(1.0)
    assert s["gcs"]["length_ratio_vs_gcs"] == pytest.approx(1.0)


def test_peers_skip_with_reasons_and_take_our_waypoints(peers, tmp_path, capsys):
    out = tmp_path / "peers.json"
    args = ["--set", "random", "--count", "1", "--time-limit", "10", "--planner-time", "0.2"]
    assert peers.main([*args, "--methods", "ours,gcs,rrt*", "--no-warmup", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    (m,) = doc["missions"]
    assert m["uavs"] == 2 and m["styles"] == 2
    runs = m["runs"]
    assert list(runs) == ["ours", "gcs", "rrt*"]
    assert runs["gcs"]["status"] == "skipped" and "one UAV" in runs["gcs"]["message"]
    if runs["ours"]["verified"]:
        # the planner connects our plan's gates: start, two per pass, goal, per UAV
        assert runs["rrt*"]["status"] == "found" and runs["rrt*"]["legs"] >= 4
    else:
        assert runs["rrt*"]["status"] == "skipped"

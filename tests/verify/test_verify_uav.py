"""The UAV verifier on hand-made Bezier paths against small missions."""

from __future__ import annotations

import numpy as np
import pytest

from m3pdsl.compiler import compile_text
from m3pdsl.ir import models as ir
from m3pdsl.verify import Check, Verdict, bezier_points, verify_uav

# --------------------------------------------------------------------------------------------
# helpers


def straight(*waypoints) -> np.ndarray:
    """One straight Bezier segment (collinear, evenly spaced control points) per leg: C0 only."""
    w = np.asarray(waypoints, float)
    p, q = w[:-1], w[1:]
    return np.stack([p, p + (q - p) / 3, p + 2 * (q - p) / 3, q], axis=1)


def spline(*deboor) -> np.ndarray:
    """A clamped uniform cubic B-spline as Bezier segments: C2, through the first and last point."""
    d = np.asarray(deboor, float)
    d = np.vstack([d[:1], d[:1], d, d[-1:], d[-1:]])
    segs = []
    for i in range(len(d) - 3):
        p0, p1, p2, p3 = d[i : i + 4]
        segs.append(
            [(p0 + 4 * p1 + p2) / 6, (2 * p1 + p2) / 3, (p1 + 2 * p2) / 3, (p1 + 4 * p2 + p3) / 6]
        )
    return np.array(segs)


def box_obstacle(name, lower, upper) -> ir.Obstacle:
    return ir.Obstacle(name=name, shape=ir.Box(lower=list(lower), upper=list(upper)))


def uav(name="drone", start=(-2.0, 0.0), goal=(2.0, 0.0), instructions=()) -> ir.UavAgent:
    def spec(p):
        return p if isinstance(p, ir.Ref) else list(p)

    return ir.UavAgent(
        name=name, start=spec(start), goal=spec(goal), instructions=list(instructions)
    )


def mission(obstacles=(), agents=(), dim=2, **kw) -> ir.Mission:
    ws = ir.Workspace(lower=[-3.0] * dim, upper=[3.0] * dim)
    return ir.Mission(workspace=ws, obstacles=list(obstacles), agents=list(agents), **kw)


def ins(*styles) -> ir.Instruction:
    return ir.Instruction(sequence=list(styles))


def pass_(side, obstacle, times=1) -> ir.Style:
    return ir.Style(kind="pass", obstacle=obstacle, side=ir.Side(side), times=times)


def circle(obstacle, times=1, direction=None) -> ir.Style:
    return ir.Style(kind="circle", obstacle=obstacle, times=times, direction=direction)


def only(v: Verdict, name: str, agent: str | None = "drone") -> list[Check]:
    return [c for c in v.checks if c.name == name and (agent is None or c.agent == agent)]


def one(v: Verdict, name: str, agent: str | None = "drone") -> Check:
    (c,) = only(v, name, agent)
    return c


CENTER = box_obstacle("center", (-0.5, -0.5), (0.5, 0.5))
AROUND = spline((-2, 0), (-2, 1.5), (2, 1.5), (2, 0))


# --------------------------------------------------------------------------------------------
# curves


def test_bezier_points_samples_each_segment_and_ends_at_the_goal():
    c = straight((0, 0), (3, 0), (3, 3))
    pts = bezier_points(c, 4)
    assert pts.shape == (9, 2)
    np.testing.assert_allclose(pts[:5, 0], [0, 0.75, 1.5, 2.25, 3])
    np.testing.assert_allclose(pts[-1], [3, 3])
    curved = np.array([[[0, 0], [0, 1], [1, 1], [1, 0]]], float)
    np.testing.assert_allclose(bezier_points(curved, 2)[1], [0.5, 0.75])


def test_spline_helper_is_c2():
    v = verify_uav(mission([CENTER], [uav()]), {"drone": AROUND})
    assert all(one(v, k).ok for k in ("C0", "C1", "C2"))


# --------------------------------------------------------------------------------------------
# collision, workspace, continuity, start and goal


def test_straight_path_through_an_obstacle_fails_with_its_name():
    m = mission([CENTER], [uav()])
    v = verify_uav(m, {"drone": straight((-2, 0), (2, 0))})
    assert not v.ok
    col = one(v, "collision")
    assert not col.ok
    assert "`center`" in col.detail
    assert "segment 0 at t=0.375" in col.detail
    assert col.value == pytest.approx(0.5, abs=1e-3)
    assert "collision [drone]" in v.summary() and "center" in v.summary()


def test_a_path_through_a_grasp_object_fails_too():
    """Objects are obstacles for a UAV (the lowering's regions avoid them): so for the verifier."""
    m = mission([], [uav()]).model_copy(
        update={
            "objects": [
                ir.GraspObject(name="cup", shape=ir.Box(lower=[-0.5, -0.5], upper=[0.5, 0.5]))
            ]
        }
    )
    v = verify_uav(m, {"drone": straight((-2, 0), (2, 0))})
    col = one(v, "collision")
    assert not col.ok and "`cup`" in col.detail


def test_path_around_the_obstacle_passes():
    v = verify_uav(mission([CENTER], [uav()]), {"drone": AROUND})
    assert v.ok, v.summary()
    assert v.summary().startswith("all ")
    assert one(v, "collision").value > 0.1


def test_corner_cut_between_samples_is_caught():
    tri = ir.Obstacle(name="tri", shape=ir.Polygon(vertices=[[0, 0], [1, 0], [0, 1]]))
    path = straight((-0.5, 0.6), (0.6, -0.5))
    v = verify_uav(
        mission([tri], [uav(start=(-0.5, 0.6), goal=(0.6, -0.5))]),
        {"drone": path},
        samples_per_segment=1,
    )
    col = one(v, "collision")
    assert not col.ok and "`tri`" in col.detail


def test_touching_an_obstacle_face_is_not_a_collision():
    v = verify_uav(
        mission([CENTER], [uav(start=(-2, 0.5), goal=(2, 0.5))]),
        {"drone": straight((-2, 0.5), (2, 0.5))},
    )
    assert one(v, "collision").ok


def test_path_leaving_the_workspace_fails():
    path = np.array([[[-2, 2], [-1, 5], [1, 5], [2, 2]]], float)
    v = verify_uav(mission([], [uav(start=(-2, 2), goal=(2, 2))]), {"drone": path})
    ws = one(v, "workspace")
    assert not ws.ok
    assert ws.value == pytest.approx(1.25, abs=1e-3)
    assert "y above the wall at 3" in ws.detail


def test_c1_break_is_reported_at_its_joint():
    path = straight((-2, -2), (-1, -2), (2, -2))
    v = verify_uav(mission([CENTER], [uav(start=(-2, -2), goal=(2, -2))]), {"drone": path})
    assert one(v, "C0").ok
    c1 = one(v, "C1")
    assert not c1.ok
    assert "between segments 0 and 1" in c1.detail
    assert c1.value == pytest.approx(2 / 3)


def test_wrong_goal_fails_by_how_much():
    path = spline((-2, 0), (-2, 1.5), (2, 1.5), (2, 0.5))
    v = verify_uav(mission([CENTER], [uav()]), {"drone": path})
    g = one(v, "goal")
    assert not g.ok
    assert g.value == pytest.approx(0.5)
    assert "(2, 0.5) vs (2, 0)" in g.detail
    assert one(v, "start").ok


def test_missing_or_malformed_path_fails():
    m = mission([CENTER], [uav()])
    assert not one(verify_uav(m, {}), "path").ok
    assert "expected (N, 4, 2)" in one(verify_uav(m, {"drone": np.zeros((2, 3, 2))}), "path").detail


# --------------------------------------------------------------------------------------------
# shared points, couplings, distances

MEET = """
workspace [-3, 3] x [-3, 3]
obstacle middle = box (-0.4, -0.6) .. (0.6, 0)
point meet free
agent uav1 : uav { start (2.4, -1.8) goal meet }
agent uav2 : uav { start (-2.3, 1.7) goal meet }
distance(meet, (0, 1)) <= 1.5
"""


def test_free_meeting_point_where_the_uavs_end_apart_fails():
    m = compile_text(MEET)
    paths = {
        "uav1": spline((2.4, -1.8), (1.5, 1), (1, 1)),
        "uav2": spline((-2.3, 1.7), (0, 1.5), (1.2, 1)),
    }
    v = verify_uav(m, paths, points={"meet": np.array([1.0, 1.0])})
    assert one(v, "goal", "uav1").ok
    bad = one(v, "goal", "uav2")
    assert not bad.ok and bad.value == pytest.approx(0.2)
    assert "uav2.goal = meet" in bad.detail


def test_free_meeting_point_where_the_uavs_meet_passes():
    m = compile_text(MEET)
    paths = {
        "uav1": spline((2.4, -1.8), (1.5, 1), (1, 1)),
        "uav2": spline((-2.3, 1.7), (0, 1.5), (1, 1)),
    }
    v = verify_uav(m, paths, points={"meet": [1.0, 1.0]})
    assert v.ok, v.summary()
    assert one(v, "point", None).ok
    assert one(v, "distance", None).value == pytest.approx(1.0)


def test_free_point_without_a_solved_position_fails():
    m = compile_text(MEET)
    paths = {
        "uav1": spline((2.4, -1.8), (1.5, 1), (1, 1)),
        "uav2": spline((-2.3, 1.7), (0, 1.5), (1, 1)),
    }
    v = verify_uav(m, paths)
    assert "no solved position" in one(v, "goal", "uav1").detail
    assert not v.ok


def test_free_point_inside_an_obstacle_fails():
    m = compile_text(MEET)
    paths = {"uav1": spline((2.4, -1.8), (0.1, -0.3)), "uav2": spline((-2.3, 1.7), (0.1, -0.3))}
    v = verify_uav(m, paths, points={"meet": [0.1, -0.3]})
    p = one(v, "point", None)
    assert not p.ok and "`middle`" in p.detail


def test_distance_bound_violated():
    m = compile_text(MEET.replace("<= 1.5", "<= 0.5"))
    paths = {
        "uav1": spline((2.4, -1.8), (1.5, 1), (1, 1)),
        "uav2": spline((-2.3, 1.7), (0, 1.5), (1, 1)),
    }
    v = verify_uav(m, paths, points={"meet": [1, 1]})
    d = one(v, "distance", None)
    assert not d.ok
    assert "violated by 0.5" in d.detail
    assert [c.name for c in v.failures()] == ["distance"]


def test_top_level_coupling_between_uavs():
    m = mission(
        [],
        [uav("a", start=(-2, -2), goal=(0, 0)), ir.UavAgent(name="b", goal=[2, 2])],
        couplings=[
            ir.Coupling(
                lhs=ir.Ref(name="b", quantity="start"), rhs=ir.Ref(name="a", quantity="goal")
            )
        ],
    )
    good = {"a": straight((-2, -2), (0, 0)), "b": straight((0, 0), (2, 2))}
    assert one(verify_uav(m, good), "coupling", None).ok
    bad = {"a": straight((-2, -2), (0, 0)), "b": straight((0.1, 0), (2, 2))}
    c = one(verify_uav(m, bad), "coupling", None)
    assert not c.ok and "b.start = a.goal" in c.detail


def test_other_modalities_are_checked_from_their_solved_quantities():
    src = """
    workspace [-3, 3] x [-3, 3]
    point handoff free
    agent drone : uav { start (2.2, -2.2) goal handoff }
    agent arm : arm { links [0.8, 0.7] base drone.goal target (-1.2, 1.8) }
    distance(arm.target, drone.start) >= 1
    """
    m = compile_text(src)
    path = {"drone": spline((2.2, -2.2), (1, 1))}
    v = verify_uav(m, path, points={"handoff": [1, 1]})
    assert v.ok, v.summary()
    assert not [c for c in v.checks if c.agent == "arm"]  # nothing claimed without the arm's plan
    assert one(v, "distance", None).value > 1  # the arm's target is fixed in the IR
    solved = {"arm.base": [1, 1], "arm.target": [-1.2, 1.8]}
    v = verify_uav(m, path, points={"handoff": [1, 1]}, quantities=solved)
    assert v.ok, v.summary()
    assert "both at" in one(v, "coupling", "arm").detail
    v = verify_uav(m, path, points={"handoff": [1, 1]}, quantities={**solved, "arm.base": [0, 1]})
    assert [c.name for c in v.failures()] == ["coupling"]


def test_verdict_json_and_summary():
    v = verify_uav(mission([CENTER], [uav()]), {"drone": straight((-2, 0), (2, 0))})
    js = v.to_json()
    assert js["ok"] is False and js["failures"] == len(v.failures())
    assert {"name", "ok", "detail", "agent", "value"} <= set(js["checks"][0])
    assert len(v.summary().splitlines()) == len(v.failures())


# --------------------------------------------------------------------------------------------
# spatial instructions

LEFT = spline((0, -2), (-1.5, -1), (-1.5, 1), (0, 2))
RIGHT = spline((0, -2), (1.5, -1), (1.5, 1), (0, 2))


@pytest.mark.parametrize("side", ["left", "right"])
def test_pass_left_vs_right_of_a_box(side):
    m = mission(
        [CENTER], [uav(start=(0, -2), goal=(0, 2), instructions=[ins(pass_(side, "center"))])]
    )
    good, bad = (LEFT, RIGHT) if side == "left" else (RIGHT, LEFT)
    ok = verify_uav(m, {"drone": good})
    assert ok.ok, ok.summary()
    wrong = verify_uav(m, {"drone": bad})
    (f,) = wrong.failures()
    assert f.name == "pass" and f.value == 0
    other = "right" if side == "left" else "left"
    assert f"crosses the {side} ray 0 times, needs at least 1" in f.detail
    assert f"other rays: {other} 1" in f.detail


def test_pass_left_of_a_polygon():
    tri = ir.Obstacle(name="tri", shape=ir.Polygon(vertices=[[-0.5, -0.5], [0.5, -0.5], [0, 0.6]]))
    m = mission([tri], [uav(start=(0, -2), goal=(0, 2), instructions=[ins(pass_("left", "tri"))])])
    assert verify_uav(m, {"drone": LEFT}).ok
    assert not verify_uav(m, {"drone": RIGHT}).ok


def test_passing_twice():
    zigzag = spline((-2, -2), (-2, -2), (-1.5, 2), (-1.5, 2), (-1, -2), (-1, -2))
    twice = mission(
        [CENTER],
        [uav(start=(-2, -2), goal=(-1, -2), instructions=[ins(pass_("left", "center", 2))])],
    )
    v = verify_uav(twice, {"drone": zigzag})
    assert v.ok, v.summary()
    assert one(v, "pass").value == 2
    # `times N` asks for at least N passes on that side (the paper's side-box crossings do not
    # forbid more): the zigzag meets `pass left` once as well, and fails `times 3`
    once = twice.model_copy(deep=True)
    once.agents[0].instructions = [ins(pass_("left", "center"))]
    assert one(verify_uav(once, {"drone": zigzag}), "pass").ok
    thrice = twice.model_copy(deep=True)
    thrice.agents[0].instructions = [ins(pass_("left", "center", 3))]
    p = one(verify_uav(thrice, {"drone": zigzag}), "pass")
    assert not p.ok and "2 times, needs at least 3" in p.detail


def test_crossings_inside_the_obstacle_do_not_count():
    # The ray's first half-width lies inside `center`; a path cannot legally cross there, but a
    # colliding path that does must not be counted as passing left.
    path = straight((-0.2, -2), (-0.2, 2))
    m = mission(
        [CENTER],
        [uav(start=(-0.2, -2), goal=(-0.2, 2), instructions=[ins(pass_("left", "center"))])],
    )
    v = verify_uav(m, {"drone": path})
    assert not one(v, "pass").ok and not one(v, "collision").ok


def _circle_path(turns: float, ccw: bool, n: int = 48) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi * turns, int(n * turns) + 1) * (1 if ccw else -1)
    return straight(*np.column_stack([1.5 * np.cos(a), 1.5 * np.sin(a)]))


@pytest.mark.parametrize(
    ("style", "ccw", "ok"),
    [
        (circle("center", 1, "ccw"), True, True),
        (circle("center", 1, "ccw"), False, False),
        (circle("center", 1, "cw"), False, True),
        (circle("center", 1), False, True),
        (circle("center", 2, "ccw"), True, False),
    ],
)
def test_circle_once(style, ccw, ok):
    m = mission([CENTER], [uav(start=(1.5, 0), goal=(1.5, 0), instructions=[ins(style)])])
    c = one(verify_uav(m, {"drone": _circle_path(1, ccw)}, samples_per_segment=8), "circle")
    assert c.ok is ok, c.detail
    assert c.value == pytest.approx(2 * np.pi if ccw else -2 * np.pi)


def test_circle_twice_passes_times_2():
    m = mission(
        [CENTER],
        [uav(start=(1.5, 0), goal=(1.5, 0), instructions=[ins(circle("center", 2, "ccw"))])],
    )
    assert one(verify_uav(m, {"drone": _circle_path(2, True)}, samples_per_segment=8), "circle").ok


ORDER = """
workspace [-3, 3] x [-3, 3]
obstacle low = box (-0.5, -1.5) .. (0.5, -0.5)
obstacle high = box (-0.5, 0.5) .. (0.5, 1.5)
agent drone : uav {
  start (-1.5, -2.5)
  goal (-1.5, 2.5)
  pass left of low then pass left of high
}
"""


def test_ordered_instructions_in_order_pass_and_reversed_fail():
    m = compile_text(ORDER)
    up = spline((-1.5, -2.5), (-1.5, 2.5))
    v = verify_uav(m, {"drone": up})
    assert v.ok, v.summary()
    down = compile_text(ORDER.replace("low then pass left of high", "high then pass left of low"))
    w = verify_uav(down, {"drone": up})
    assert [c.name for c in w.failures()] == ["order"]
    assert "`pass left of low` is completed at" in w.failures()[0].detail


def test_order_with_an_incomplete_style_fails():
    m = compile_text(ORDER.replace("pass left of high", "pass right of high"))
    v = verify_uav(m, {"drone": spline((-1.5, -2.5), (-1.5, 2.5))})
    assert {c.name for c in v.failures()} == {"pass", "order"}
    assert "never completed" in one(v, "order").detail


# --------------------------------------------------------------------------------------------
# 3D

COLUMN = box_obstacle("column", (-0.5, -0.5, 0), (0.5, 0.5, 2.5))


def _gate_mission(side):
    return mission(
        [COLUMN],
        [uav(start=(-2, -2, 1), goal=(2, -2, 1), instructions=[ins(pass_(side, "column"))])],
        dim=3,
    )


def test_3d_gate_front_of_a_column():
    path = spline((-2, -2, 1), (2, -2, 1))
    v = verify_uav(_gate_mission("front"), {"drone": path})
    assert v.ok, v.summary()
    assert one(v, "pass").value == 1
    back = one(verify_uav(_gate_mission("back"), {"drone": path}), "pass")
    assert not back.ok and "0 times, needs at least 1" in back.detail


def test_3d_gate_above_the_column_is_not_in_front():
    path = spline((-2, -2, 1), (-1, -2, 2.8), (1, -2, 2.8), (2, -2, 1))
    v = verify_uav(_gate_mission("front"), {"drone": path})
    assert not one(v, "pass").ok


def test_3d_gate_visited_twice():
    m = mission(
        [COLUMN],
        [
            uav(
                start=(-2, -2, 1),
                goal=(-2, -2, 1.5),
                instructions=[ins(pass_("front", "column", 2))],
            )
        ],
        dim=3,
    )
    path = straight((-2, -2, 1), (2, -2, 1), (2, -2, 1.5), (-2, -2, 1.5))
    assert one(verify_uav(m, {"drone": path}), "pass").value == 2


def test_ray_crossing_through_a_sample_counts_once_and_a_touch_not_at_all():
    m = mission(
        [CENTER],
        [uav(start=(-1.5, -1), goal=(-1.5, 1), instructions=[ins(pass_("left", "center"))])],
    )
    through = verify_uav(m, {"drone": straight((-1.5, -1), (-1.5, 1))}, samples_per_segment=2)
    assert one(through, "pass").value == 1
    m.agents[0].goal = [-1.0, -1.0]
    touch = verify_uav(
        m, {"drone": straight((-1.5, -1), (-1.2, 0), (-1, -1))}, samples_per_segment=2
    )
    assert one(touch, "pass").value == 0

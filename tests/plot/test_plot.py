"""Mission pictures: files written, artists present, regions turned into polygons."""

from __future__ import annotations

import itertools
import struct

import matplotlib.pyplot as plt
import numpy as np
import pytest

from m3pdsl.compiler import compile_text
from m3pdsl.geometry.regions import Region
from m3pdsl.geometry.shapes import box, polygon, signed_area
from m3pdsl.plot import bezier_curve, plot_mission, region_polygon

UAV_LEFT_TOP = """
workspace [-3, 3] x [-3, 3]
obstacle bottom = box (0, -1.5) .. (0.9, -0.7)
obstacle upper = box (-1.3, 0) .. (-0.3, 0.7)

agent drone : uav {
  start (1.8, 0.3)
  goal (-0.4, 2)
  pass left of bottom then pass above upper
}

minimize smoothness(drone)
"""

RENDEZVOUS = """
workspace [-3, 3] x [-3, 3]
obstacle lower = box (0.5, -2) .. (1.4, -0.8)
obstacle upper = box (-1.5, 0.7) .. (-0.5, 1.8)
obstacle middle = box (-0.4, -0.6) .. (0.6, 0)

point meet free
point beacon = (2, 2)

agent uav1 : uav {
  start (2.4, -1.8)
  goal meet
}

agent uav2 : uav {
  start (-2.3, 1.7)
  goal meet
}

minimize smoothness(uav1) + smoothness(uav2)
"""

FOOTSTEP_IK_GRASP = """
workspace [-4, 4] x [-4, 4]
obstacle table = box (1, -0.5) .. (2.5, 0.5)
object cup = polygon [(1.5, 0.6), (2, 0.6), (1.75, 1)]

point stance free

agent walker : biped {
  left (-3, -3)
  right (-2.6, -3)
  goal stance
  steps 14
}

agent arm : arm {
  links [0.8, 0.6, 0.4]
  base stance
}

agent hand : fingers {
  object cup
  count 2
  friction 0.6
}

arm.target = hand.contact
minimize steps(walker) - robustness(hand)
"""

UAV_3D = """
workspace [-3, 3] x [-3, 3] x [0, 3]
obstacle column = box (-0.5, -0.5, 0) .. (0.5, 0.5, 2.5)
obstacle slab = box (1, -2, 0) .. (2, 2, 1)

agent drone : uav {
  start (-2, -2, 0.5)
  goal (2.5, 2, 1.5)
  pass front of column
}

minimize smoothness(drone)
"""

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, "not a PNG file"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def assert_sensible_png(path) -> None:
    assert path.exists()
    w, h = png_size(path)
    assert 300 <= w <= 4000 and 300 <= h <= 4000, (w, h)


def chain_path(waypoints) -> np.ndarray:
    """Straight-line cubic Bezier segments through the waypoints: (N, 4, d)."""
    w = np.asarray(waypoints, float)
    return np.array(
        [[a, a + (b - a) / 3, a + 2 * (b - a) / 3, b] for a, b in itertools.pairwise(w)]
    )


def box_region(lower, upper, label) -> Region:
    s = box(lower, upper)
    return Region(s.A, s.b, label)


def gids(ax, prefix: str) -> list[str]:
    """gids of the axes' patches, lines, texts and collections that start with `prefix`."""
    arts = list(ax.patches) + list(ax.lines) + list(ax.texts) + list(ax.collections)
    return [a.get_gid() for a in arts if (a.get_gid() or "").startswith(prefix)]


def legend_labels(ax) -> list[str]:
    leg = ax.get_legend()
    assert leg is not None
    return [t.get_text() for t in leg.get_texts()]


def by_gid(ax, gid: str):
    found = [a for a in list(ax.lines) + list(ax.patches) if a.get_gid() == gid]
    assert len(found) == 1, (gid, found)
    return found[0]


# --- region_polygon ---------------------------------------------------------------------------


def _is_cyclic_rotation(got: np.ndarray, expected: np.ndarray) -> bool:
    n = len(expected)
    return any(np.allclose(np.roll(got, k, axis=0), expected, atol=1e-7) for k in range(n))


def test_region_polygon_box_corners_in_order():
    verts = region_polygon(box_region((0, 1), (2, 3), "iris:0"))
    assert verts is not None and verts.shape == (4, 2)
    ccw = np.array([[0, 1], [2, 1], [2, 3], [0, 3]], float)
    assert _is_cyclic_rotation(verts, ccw)
    assert signed_area(verts) == pytest.approx(4.0)


def test_region_polygon_triangle():
    tri = np.array([[0, 0], [2, 0], [1, 1.5]], float)
    s = polygon(tri)
    verts = region_polygon(Region(s.A, s.b, "iris:1"))
    assert verts is not None and verts.shape == (3, 2)
    assert _is_cyclic_rotation(verts, tri)


def test_region_polygon_redundant_and_unnormalized_rows():
    A = np.array([[2.0, 0], [1, 0], [0, 3], [-1, 0], [0, -1], [1, 1]])
    b = np.array([2.0, 1, 3, 0, 0, 5])  # [0, 1] x [0, 1]; the last two rows are redundant
    verts = region_polygon(Region(A, b, "iris:2"))
    assert verts is not None and len(verts) == 4
    assert signed_area(verts) == pytest.approx(1.0)


def test_region_polygon_empty_degenerate_unbounded():
    eye = np.eye(2)
    empty = Region(np.vstack([eye[:1], -eye[:1]]), np.array([0.0, -1.0]), "iris:3")  # x<=0, x>=1
    assert region_polygon(empty) is None
    segment = Region(np.vstack([eye, -eye]), np.array([0.0, 1.0, 0.0, 0.0]), "iris:4")  # x = 0
    assert region_polygon(segment) is None
    half_plane = Region(eye[:1], np.array([0.0]), "side:a:left")  # x <= 0
    assert region_polygon(half_plane) is None
    clipped = region_polygon(half_plane, clip=([-3, -3], [3, 3]))
    assert clipped is not None and signed_area(clipped) == pytest.approx(18.0)


def test_region_polygon_rejects_3d():
    with pytest.raises(ValueError, match="2D"):
        region_polygon(box_region((0, 0, 0), (1, 1, 1), "iris:0"))


def test_bezier_curve_samples_and_endpoints():
    ctrl = chain_path([[0, 0], [1, 0], [1, 1]])
    curve = bezier_curve(ctrl, samples_per_segment=20)
    assert curve.shape == (2 * 20 - 1, 2)
    assert np.allclose(curve[0], [0, 0]) and np.allclose(curve[-1], [1, 1])
    assert np.allclose(curve[19], [1, 0])  # the joint is sampled once


# --- plot_mission -----------------------------------------------------------------------------


def test_task_alone(tmp_path):
    mission = compile_text(UAV_LEFT_TOP)
    out = tmp_path / "task.png"
    before = plt.get_fignums()
    fig = plot_mission(mission, out=out)
    assert plt.get_fignums() == before  # nothing registered with pyplot
    assert_sensible_png(out)
    ax = fig.axes[0]
    assert sorted(gids(ax, "obstacle:")) == ["obstacle:bottom", "obstacle:upper"]
    assert sorted(gids(ax, "obstacle-label:")) == ["obstacle-label:bottom", "obstacle-label:upper"]
    assert by_gid(ax, "uav:drone:start").get_marker() == "o"
    assert by_gid(ax, "uav:drone:goal").get_marker() == "*"
    assert np.allclose(by_gid(ax, "uav:drone:start").get_xydata(), [[1.8, 0.3]])
    labels = legend_labels(ax)
    assert {"obstacle", "drone", "start", "goal"} <= set(labels)
    assert ax.get_xlabel() == "x" and ax.get_ylabel() == "y"
    assert ax.get_aspect() == 1.0


def test_regions_and_path(tmp_path):
    mission = compile_text(UAV_LEFT_TOP)
    regions = [
        box_region((-3, -3), (0, 0), "iris:0"),
        box_region((0, 0), (3, 3), "iris:1"),
        box_region((-3, 0.7), (3, 3), "iris:2"),
        box_region((-3, -3), (0, 3), "side:bottom:left"),
        box_region((-3, 0.7), (3, 3), "side:upper:above"),
        Region(np.array([[1.0, 0], [-1, 0]]), np.array([0.0, -1.0]), "iris:3"),  # empty
    ]
    ctrl = chain_path([[1.8, 0.3], [1.5, -2.2], [-0.6, -1.6], [-1.8, 1.2], [-0.4, 2]])
    out = tmp_path / "path.png"
    fig = plot_mission(
        mission,
        regions=regions,
        uav_paths={"drone": ctrl},
        title="left of bottom, over upper",
        out=out,
        samples_per_segment=30,
    )
    assert_sensible_png(out)
    ax = fig.axes[0]
    assert len(gids(ax, "region:iris:")) == 3  # the empty one is skipped
    assert len(gids(ax, "region:side:")) == 2
    labels = legend_labels(ax)
    assert labels.count("IRIS region") == 1 and labels.count("side region") == 1
    assert labels.count("drone") == 1
    curve = by_gid(ax, "uav:drone")
    assert len(curve.get_xydata()) == 4 * 30 - 3
    assert len(by_gid(ax, "uav:drone:joints").get_xydata()) == 3
    assert np.allclose(by_gid(ax, "uav:drone:goal").get_xydata(), [[-0.4, 2]])
    assert ax.get_title() == "left of bottom, over upper"


def test_two_uavs_and_shared_points(tmp_path):
    mission = compile_text(RENDEZVOUS)
    meet = [0.2, 1.0]
    paths = {
        "uav1": chain_path([[2.4, -1.8], [2.0, 0.2], meet]),
        "uav2": chain_path([[-2.3, 1.7], [-1.0, 0.3], meet]),
    }
    out = tmp_path / "rendezvous.png"
    fig = plot_mission(mission, uav_paths=paths, points={"meet": meet}, out=out)
    assert_sensible_png(out)
    ax = fig.axes[0]
    assert len(gids(ax, "obstacle:")) == 3
    c1 = by_gid(ax, "uav:uav1").get_color()
    c2 = by_gid(ax, "uav:uav2").get_color()
    assert c1 != c2
    free = by_gid(ax, "point:meet")
    assert free.get_marker() == "D" and np.allclose(free.get_xydata(), [meet])
    fixed = by_gid(ax, "point:beacon")
    assert fixed.get_marker() == "s" and np.allclose(fixed.get_xydata(), [[2, 2]])
    assert sorted(gids(ax, "point-label:")) == ["point-label:beacon", "point-label:meet"]
    labels = legend_labels(ax)
    assert {"uav1", "uav2", "shared point (fixed)", "shared point (solved)"} <= set(labels)


def test_unsolved_free_point_is_not_drawn(tmp_path):
    fig = plot_mission(compile_text(RENDEZVOUS), out=tmp_path / "task.png")
    ax = fig.axes[0]
    assert gids(ax, "point:") == ["point:beacon"]
    assert len(gids(ax, "uav:")) == 2  # the two fixed starts; the goals are the free point


def test_arm_footsteps_contacts(tmp_path):
    mission = compile_text(FOOTSTEP_IK_GRASP)
    steps = [((-3 + 0.35 * i, -3 + 0.3 * i), "L" if i % 2 == 0 else "R") for i in range(8)]
    chain = np.array([[0.6, 0.4], [1.0, 1.09], [1.55, 1.19], [1.625, 0.8]])
    contacts = [((1.625, 0.8), (0.85, -0.53)), ((1.875, 0.8), (-0.85, -0.53))]
    out = tmp_path / "grasp.png"
    fig = plot_mission(
        mission,
        points={"stance": [0.6, 0.4]},
        arm_chains={"arm": chain},
        footsteps={"walker": steps},
        contacts={"hand": contacts},
        out=out,
    )
    assert_sensible_png(out)
    ax = fig.axes[0]
    assert gids(ax, "object:") == ["object:cup"]
    assert len(by_gid(ax, "arm:arm").get_xydata()) == 4
    assert by_gid(ax, "arm:arm:base").get_marker() == "s"
    assert len(by_gid(ax, "biped:walker:L").get_xydata()) == 4
    assert len(by_gid(ax, "biped:walker:R").get_xydata()) == 4
    assert len(gids(ax, "biped:walker:step:")) == 8
    assert len(by_gid(ax, "contacts:hand").get_xydata()) == 2
    assert gids(ax, "contacts:hand:normals") == ["contacts:hand:normals"]
    labels = legend_labels(ax)
    assert {"arm", "walker (left)", "walker (right)", "hand contacts", "object"} <= set(labels)
    left, right = by_gid(ax, "biped:walker:L"), by_gid(ax, "biped:walker:R")
    assert left.get_markerfacecolor() != right.get_markerfacecolor()


def test_biped_initial_feet_without_plan():
    fig = plot_mission(compile_text(FOOTSTEP_IK_GRASP))
    ax = fig.axes[0]
    assert np.allclose(by_gid(ax, "biped:walker:L").get_xydata(), [[-3, -3]])
    assert np.allclose(by_gid(ax, "biped:walker:R").get_xydata(), [[-2.6, -3]])
    assert gids(ax, "biped:walker:step:") == []


def test_3d_mission(tmp_path):
    mission = compile_text(UAV_3D)
    ctrl = chain_path([[-2, -2, 0.5], [0, -1.2, 1.0], [2.5, 2, 1.5]])
    out = tmp_path / "uav3d.png"
    regions = [box_region((-3, -3, 0), (3, 3, 3), "iris:0")]
    fig = plot_mission(mission, uav_paths={"drone": ctrl}, regions=regions, out=out)
    assert_sensible_png(out)
    ax = fig.axes[0]
    assert ax.name == "3d"
    assert sorted(c.get_gid() for c in ax.collections if c.get_gid()) == [
        "obstacle:column",
        "obstacle:slab",
        "workspace",
    ]
    assert ax.get_zlabel() == "z"
    (line,) = [ln for ln in ax.lines if ln.get_gid() == "uav:drone"]
    assert len(line.get_data_3d()[2]) == 2 * 50 - 1
    assert {"obstacle", "drone"} <= set(legend_labels(ax))


@pytest.mark.parametrize("suffix", [".pdf", ".svg"])
def test_other_formats(tmp_path, suffix):
    out = tmp_path / f"task{suffix}"
    plot_mission(compile_text(UAV_LEFT_TOP), out=out)
    assert out.exists() and out.stat().st_size > 1000


def test_bad_inputs(tmp_path):
    mission = compile_text(UAV_LEFT_TOP)
    with pytest.raises(ValueError, match="png"):
        plot_mission(mission, out=tmp_path / "task.jpg")
    with pytest.raises(ValueError, match="3D"):
        plot_mission(mission, uav_paths={"drone": np.zeros((2, 4, 3))})

"""Pictures of missions and their solutions (matplotlib, Agg only: never a window).

`plot_mission` draws what the IR says (workspace frame, obstacles, grasp objects, fixed starts,
goals, targets and shared points) and, where given, what a solve produced: safe regions, UAV
Bezier paths, solved free points, arm chains, footsteps and grasp contacts. The colours follow
the paper's 2D figures: grey obstacles, orange/blue UAVs, a green shared point, red/blue
footsteps, grey/brown arm links, a red target marker and blue contact dots.

Figures are made with `matplotlib.figure.Figure` on an Agg canvas, never through pyplot: no
window opens whatever the session's backend, nothing is registered in pyplot's state (nothing to
close) and the global backend is left as the caller set it. Each drawn element carries a `gid`
(`obstacle:<name>`, `object:<name>`, `region:<label>`, `uav:<name>`, ...) so tests and SVG
readers can find it.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.patheffects as patheffects
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.patches import Polygon as PolygonPatch

from m3pdsl.ir import models as ir

__all__ = ["bezier_curve", "plot_mission", "region_polygon"]

# Colours (the paper's conventions where it states them).
OBSTACLE_FACE = "#a6a6a6"
OBSTACLE_EDGE = "#555555"
OBJECT_FACE = "#f4c27a"
OBJECT_EDGE = "#a0622d"
POINT_COLOR = "#2ca02c"
TARGET_COLOR = "#d62728"
CONTACT_COLOR = "#1f4fd6"
UAV_COLORS = ["#ff7f0e", "#1f77b4", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]
ARM_COLORS = ["#6e6e6e", "#8c564b", "#4a6c8c", "#7a5c99"]
FOOT_COLORS = [("#d62728", "#1f77b4"), ("#ff7f0e", "#17becf"), ("#9467bd", "#2ca02c")]
REGION_STYLES = {
    "iris": {"color": "#3a7dc9", "linestyle": "-", "label": "IRIS region"},
    "side": {"color": "#8e44ad", "linestyle": "--", "label": "side region"},
}
OTHER_REGION_COLORS = ["#16a085", "#c0392b", "#7f8c8d"]

_TEXT_HALO = [patheffects.withStroke(linewidth=2.5, foreground="white")]
_SUFFIXES = {".png", ".pdf", ".svg"}


# ---------------------------------------------------------------------------------------------
# Geometry helpers


def region_polygon(region, clip=None, tol: float = 1e-9) -> np.ndarray | None:
    """The vertices of the 2D region `{x : A x <= b}`, counter-clockwise, or None.

    The half-spaces are intersected (scipy's HalfspaceIntersection) from the region's Chebyshev
    centre and the vertices ordered by angle about their mean. `clip` (`(lower, upper)`) bounds
    an unbounded region by a box first. None when the region is empty, has no interior (a
    segment or a point) or is unbounded without a clip.
    """
    from scipy.spatial import HalfspaceIntersection

    from m3pdsl.geometry.regions import Region

    A = np.atleast_2d(np.asarray(region.A, float))
    b = np.asarray(region.b, float).reshape(-1)
    if A.shape[1] != 2:
        raise ValueError(f"region_polygon draws 2D regions; this one is {A.shape[1]}D")
    if clip is not None:
        lo, hi = (np.asarray(v, float).reshape(-1)[:2] for v in clip)
        A = np.vstack([A, np.eye(2), -np.eye(2)])
        b = np.concatenate([b, hi, -lo])
    norms = np.linalg.norm(A, axis=1)
    zero = norms <= tol
    if np.any(b[zero] < -tol):
        return None  # 0 <= b with b < 0: empty
    A, b, norms = A[~zero], b[~zero], norms[~zero]
    if len(A) < 3:
        return None
    A, b = A / norms[:, None], b / norms
    center, radius = Region(A, b, "").chebyshev_center()
    if not radius > tol or not np.all(np.isfinite(center)):
        return None
    try:
        hs = HalfspaceIntersection(np.column_stack([A, -b]), center)
    except Exception:  # qhull refuses degenerate or unbounded input
        return None
    pts = np.asarray(hs.intersections, float)
    if pts.size == 0 or not np.all(np.isfinite(pts)):
        return None
    scale = max(1.0, float(np.abs(pts).max()))
    unique: list[np.ndarray] = []
    for p in pts:
        if all(np.linalg.norm(p - q) > 1e-7 * scale for q in unique):
            unique.append(p)
    if len(unique) < 3:
        return None
    v = np.array(unique)
    mid = v.mean(axis=0)
    order = np.argsort(np.arctan2(v[:, 1] - mid[1], v[:, 0] - mid[0]))
    return v[order]


def bezier_curve(control_points, samples_per_segment: int = 50) -> np.ndarray:
    """Sample a piecewise cubic Bezier curve given as (N, 4, d) control points: (M, d) points."""
    ctrl = np.asarray(control_points, float)
    if ctrl.ndim == 2:
        ctrl = ctrl[None]
    if ctrl.ndim != 3 or ctrl.shape[1] != 4:
        raise ValueError(f"cubic Bezier control points must be (N, 4, d), got {ctrl.shape}")
    n = max(2, int(samples_per_segment))
    t = np.linspace(0.0, 1.0, n)
    basis = np.stack([(1 - t) ** 3, 3 * t * (1 - t) ** 2, 3 * t**2 * (1 - t), t**3], axis=1)
    pieces = [basis @ seg for seg in ctrl]
    return np.vstack([pieces[0]] + [p[1:] for p in pieces[1:]])


def _shape_vertices(shape) -> np.ndarray:
    if isinstance(shape, ir.Box):
        lo, hi = np.asarray(shape.lower, float), np.asarray(shape.upper, float)
        if lo.size == 2:
            return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        return np.vstack([lo, hi])
    return np.asarray(shape.vertices, float)


def _shape_center(shape) -> np.ndarray:
    if isinstance(shape, ir.Box):
        return 0.5 * (np.asarray(shape.lower, float) + np.asarray(shape.upper, float))
    v = np.asarray(shape.vertices, float)
    return v.mean(axis=0)


def _cuboid_faces(lower, upper) -> list[np.ndarray]:
    (x0, y0, z0), (x1, y1, z1) = lower, upper
    c = np.array(
        [
            [x0, y0, z0],
            [x1, y0, z0],
            [x1, y1, z0],
            [x0, y1, z0],
            [x0, y0, z1],
            [x1, y0, z1],
            [x1, y1, z1],
            [x0, y1, z1],
        ]
    )
    idx = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 3, 7, 4]]
    return [c[i] for i in idx]


def _vector(spec) -> np.ndarray | None:
    """A fixed point of the IR, or None for a reference."""
    if spec is None or isinstance(spec, ir.Ref):
        return None
    return np.asarray(spec, float)


# ---------------------------------------------------------------------------------------------
# The picture


class _Legend:
    """One legend entry per kind, grouped: regions, bodies, agents, markers, shared points."""

    GROUPS = ("region", "body", "agent", "marker", "point")

    def __init__(self) -> None:
        self.handles: dict[str, tuple[str, object]] = {}

    def add(self, label: str, handle, group: str = "agent") -> None:
        self.handles.setdefault(label, (group, handle))

    def marker(
        self,
        label: str,
        marker: str,
        color: str,
        size: float = 8,
        edge: str = "k",
        group: str = "marker",
    ) -> None:
        handle = Line2D(
            [],
            [],
            linestyle="none",
            marker=marker,
            markersize=size,
            markerfacecolor=color,
            markeredgecolor=edge,
        )
        self.add(label, handle, group)

    def entries(self) -> tuple[list, list[str]]:
        labels = sorted(self.handles, key=lambda k: self.GROUPS.index(self.handles[k][0]))
        return [self.handles[k][1] for k in labels], labels


def plot_mission(
    mission: ir.Mission,
    *,
    regions: Sequence | None = None,
    uav_paths: Mapping[str, object] | None = None,
    points: Mapping[str, Sequence[float]] | None = None,
    arm_chains: Mapping[str, object] | None = None,
    footsteps: Mapping[str, Sequence] | None = None,
    contacts: Mapping[str, Sequence] | None = None,
    title: str | None = None,
    out: str | Path | None = None,
    samples_per_segment: int = 50,
) -> Figure:
    """Draw a mission and, where given, its solution; return the Figure (saved to `out` if set).

    - `regions`: objects with `A`, `b`, `label` (geometry.regions.Region); 2D only. Labels
      `iris:*` and `side:*` get one style and one legend entry per kind.
    - `uav_paths`: agent name -> (N, 4, d) cubic Bezier control points.
    - `points`: shared point name -> solved position (for free points).
    - `arm_chains`: agent name -> (L+1, 2) joint positions, base first.
    - `footsteps`: agent name -> [((x, y), "L" | "R"), ...] in walking order.
    - `contacts`: agent name -> [((x, y), (nx, ny)), ...] contact points and normals.
    - `out`: a .png, .pdf or .svg path, written at 150 dpi.
    """
    dim = mission.workspace.dim
    if dim not in (2, 3):
        raise ValueError(f"plot_mission draws 2D and 3D missions; this one is {dim}D")
    if out is not None and Path(out).suffix.lower() not in _SUFFIXES:
        raise ValueError(f"out must end in .png, .pdf or .svg, got {str(out)!r}")

    lower = np.asarray(mission.workspace.lower, float)
    upper = np.asarray(mission.workspace.upper, float)
    span = float(np.max(upper - lower))
    legend = _Legend()

    if dim == 2:
        w, h = upper - lower
        height = 5.0
        width = float(np.clip(height * w / h, 3.5, 9.0)) + 2.3  # room for the legend
        fig = Figure(figsize=(width, height))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
    else:
        import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3d projection)

        fig = Figure(figsize=(8.0, 6.0))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1, projection="3d")

    draw = _Draw2D(ax, span, legend) if dim == 2 else _Draw3D(ax, span, legend)
    draw.workspace(lower, upper)
    if regions and dim == 2:
        draw.regions(regions, lower, upper)
    for o in mission.obstacles:
        draw.body(o.name, o.shape, "obstacle")
    for o in mission.objects:
        draw.body(o.name, o.shape, "object")

    uav_paths = dict(uav_paths or {})
    arm_chains = dict(arm_chains or {})
    footsteps = dict(footsteps or {})
    contacts = dict(contacts or {})
    uav_index = arm_index = biped_index = 0
    colors: dict[str, str] = {}
    for agent in mission.agents:
        if isinstance(agent, ir.UavAgent):
            colors[agent.name] = UAV_COLORS[uav_index % len(UAV_COLORS)]
            uav_index += 1
        elif isinstance(agent, ir.ArmAgent | ir.GripperAgent):
            colors[agent.name] = ARM_COLORS[arm_index % len(ARM_COLORS)]
            arm_index += 1
    foot_colors: dict[str, tuple[str, str]] = {}
    for agent in mission.agents:
        if isinstance(agent, ir.BipedAgent):
            foot_colors[agent.name] = FOOT_COLORS[biped_index % len(FOOT_COLORS)]
            biped_index += 1
    for name in uav_paths:
        colors.setdefault(name, UAV_COLORS[len(colors) % len(UAV_COLORS)])
    for name in arm_chains:
        colors.setdefault(name, ARM_COLORS[len(colors) % len(ARM_COLORS)])
    for name in footsteps:
        foot_colors.setdefault(name, FOOT_COLORS[len(foot_colors) % len(FOOT_COLORS)])

    # Solutions first, so that the fixed markers of the task sit on top of them.
    for name, ctrl in uav_paths.items():
        ctrl = np.asarray(ctrl, float)
        if ctrl.ndim == 2:
            ctrl = ctrl[None]
        if ctrl.shape[-1] != dim:
            raise ValueError(f"path of {name!r} is {ctrl.shape[-1]}D in a {dim}D workspace")
        draw.uav_path(name, ctrl, colors[name], samples_per_segment)
    for name, chain in arm_chains.items():
        draw.arm_chain(name, np.asarray(chain, float), colors[name])
    for name, steps in footsteps.items():
        draw.footsteps(name, steps, foot_colors[name])
    for name, cs in contacts.items():
        draw.contacts(name, cs)

    # The task's fixed points.
    for agent in mission.agents:
        if isinstance(agent, ir.UavAgent) and agent.name not in uav_paths:
            start, goal = _vector(agent.start), _vector(agent.goal)
            if start is not None:
                draw.marker(start, "o", colors[agent.name], f"uav:{agent.name}:start", 8)
                legend.marker("start", "o", "#bbbbbb", 7)
            if goal is not None:
                draw.marker(goal, "*", colors[agent.name], f"uav:{agent.name}:goal", 14)
                legend.marker("goal", "*", "#bbbbbb", 11)
            if start is not None or goal is not None:
                legend.add(agent.name, Line2D([], [], color=colors[agent.name], lw=2))
        elif isinstance(agent, ir.ArmAgent | ir.GripperAgent):
            base = _vector(agent.base)
            if base is not None and agent.name not in arm_chains:
                draw.marker(base, "s", colors[agent.name], f"arm:{agent.name}:base", 8)
                legend.add(agent.name, Line2D([], [], color=colors[agent.name], lw=4))
            target = _vector(agent.target) if isinstance(agent, ir.ArmAgent) else None
            if target is not None:
                draw.marker(target, "X", TARGET_COLOR, f"arm:{agent.name}:target", 10, "white")
                legend.marker("target", "X", TARGET_COLOR, 9, "white")
        elif isinstance(agent, ir.BipedAgent):
            if agent.name not in footsteps:
                feet = [(_vector(agent.left), "L"), (_vector(agent.right), "R")]
                feet = [(p, s) for p, s in feet if p is not None]
                if feet:
                    draw.footsteps(agent.name, feet, foot_colors[agent.name], numbered=False)
            goal = _vector(agent.goal)
            if goal is not None:
                draw.marker(goal, "*", foot_colors[agent.name][0], f"biped:{agent.name}:goal", 14)
                legend.marker("goal", "*", "#bbbbbb", 11)

    # Shared points: fixed from the IR (squares), free ones where solved (diamonds).
    solved = {k: np.asarray(v, float) for k, v in (points or {}).items()}
    declared = {p.name for p in mission.points}
    for p in mission.points:
        if p.position is not None:
            draw.point(p.name, np.asarray(p.position, float), fixed=True)
        elif p.name in solved:
            draw.point(p.name, solved[p.name], fixed=False)
    for name, pos in solved.items():
        if name not in declared:
            draw.point(name, pos, fixed=False)

    draw.finish(lower, upper)
    if title:
        ax.set_title(title)
    if legend.handles:
        handles, labels = legend.entries()
        ax.legend(
            handles,
            labels,
            loc="upper left",
            bbox_to_anchor=(1.02, 1.0),
            borderaxespad=0.0,
            frameon=False,
            fontsize=9,
            handlelength=1.8,
        )
    fig.tight_layout()
    draw.labels()  # placed once the layout fixes the scale
    if out is not None:
        fig.savefig(out, dpi=150, bbox_inches="tight")
    return fig


class _Draw2D:
    def __init__(self, ax, span: float, legend: _Legend) -> None:
        self.ax, self.span, self.legend = ax, span, legend
        self.bodies: list[tuple[str, np.ndarray, str, PolygonPatch]] = []
        self.point_labels: list[tuple[str, np.ndarray]] = []

    def workspace(self, lower, upper) -> None:
        (x0, y0), (x1, y1) = lower, upper
        self.ax.plot(
            [x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="k", lw=1.2, zorder=5, gid="workspace"
        )

    def regions(self, regions, lower, upper) -> None:
        others: dict[str, dict] = {}
        for r in regions:
            label = str(getattr(r, "label", "") or "region")
            kind = label.split(":", 1)[0]
            style = REGION_STYLES.get(kind)
            if style is None:
                if kind not in others:
                    color = OTHER_REGION_COLORS[len(others) % len(OTHER_REGION_COLORS)]
                    others[kind] = {"color": color, "linestyle": ":", "label": f"{kind} region"}
                style = others[kind]
            verts = region_polygon(r, clip=(lower, upper))
            if verts is None:
                continue
            patch = PolygonPatch(
                verts,
                closed=True,
                facecolor=to_rgba(style["color"], 0.06),
                edgecolor=to_rgba(style["color"], 0.75),
                linewidth=0.9,
                linestyle=style["linestyle"],
                zorder=1,
                gid=f"region:{label}",
            )
            self.ax.add_patch(patch)
            self.legend.add(
                style["label"],
                Patch(
                    facecolor=to_rgba(style["color"], 0.15),
                    edgecolor=style["color"],
                    linestyle=style["linestyle"],
                ),
                "region",
            )

    def body(self, name: str, shape, kind: str) -> None:
        face, edge = (
            (OBSTACLE_FACE, OBSTACLE_EDGE) if kind == "obstacle" else (OBJECT_FACE, OBJECT_EDGE)
        )
        patch = PolygonPatch(
            _shape_vertices(shape),
            closed=True,
            facecolor=face,
            edgecolor=edge,
            linewidth=1.0,
            zorder=3,
            gid=f"{kind}:{name}",
        )
        self.ax.add_patch(patch)
        self.bodies.append((name, _shape_vertices(shape), kind, patch))
        self.legend.add(kind, Patch(facecolor=face, edgecolor=edge), "body")

    def uav_path(self, name: str, ctrl: np.ndarray, color: str, samples: int) -> None:
        curve = bezier_curve(ctrl, samples)
        self.ax.plot(
            curve[:, 0], curve[:, 1], color=color, lw=2.2, zorder=6, gid=f"uav:{name}", label=name
        )
        joints = ctrl[:-1, 3]
        if len(joints):
            self.ax.plot(
                joints[:, 0],
                joints[:, 1],
                linestyle="none",
                marker="o",
                markersize=3.5,
                markerfacecolor=color,
                markeredgecolor="white",
                markeredgewidth=0.6,
                zorder=7,
                gid=f"uav:{name}:joints",
            )
        self.marker(ctrl[0, 0], "o", color, f"uav:{name}:start", 8)
        self.marker(ctrl[-1, 3], "*", color, f"uav:{name}:goal", 14)
        self.legend.add(name, Line2D([], [], color=color, lw=2.2))
        self.legend.marker("start", "o", "#bbbbbb", 7)
        self.legend.marker("goal", "*", "#bbbbbb", 11)

    def marker(self, p, marker: str, color: str, gid: str, size: float, edge: str = "k") -> None:
        self.ax.plot(
            [p[0]],
            [p[1]],
            linestyle="none",
            marker=marker,
            markersize=size,
            markerfacecolor=color,
            markeredgecolor=edge,
            markeredgewidth=0.8,
            zorder=9,
            gid=gid,
        )

    def arm_chain(self, name: str, chain: np.ndarray, color: str) -> None:
        self.ax.plot(
            chain[:, 0],
            chain[:, 1],
            color=color,
            lw=4.5,
            solid_capstyle="round",
            zorder=7,
            gid=f"arm:{name}",
        )
        self.ax.plot(
            chain[1:-1, 0],
            chain[1:-1, 1],
            linestyle="none",
            marker="o",
            markersize=6,
            markerfacecolor="white",
            markeredgecolor="k",
            markeredgewidth=1.0,
            zorder=8,
            gid=f"arm:{name}:joints",
        )
        self.ax.plot(
            [chain[-1, 0]],
            [chain[-1, 1]],
            linestyle="none",
            marker="o",
            markersize=5,
            markerfacecolor="k",
            zorder=8,
            gid=f"arm:{name}:tip",
        )
        self.marker(chain[0], "s", color, f"arm:{name}:base", 9)
        self.legend.add(name, Line2D([], [], color=color, lw=4.5))

    def footsteps(self, name: str, steps, colors: tuple[str, str], numbered: bool = True) -> None:
        for side, color in zip("LR", colors, strict=True):
            idx = [i for i, (_, s) in enumerate(steps) if str(s).upper().startswith(side)]
            if not idx:
                continue
            pts = np.array([np.asarray(steps[i][0], float)[:2] for i in idx])
            self.ax.plot(
                pts[:, 0],
                pts[:, 1],
                linestyle="none",
                marker="s",
                markersize=10 if numbered else 8,
                markerfacecolor=color,
                markeredgecolor="k",
                markeredgewidth=0.6,
                alpha=0.9,
                zorder=7,
                gid=f"biped:{name}:{side}",
            )
            if numbered:
                for i, p in zip(idx, pts, strict=True):
                    self.ax.text(
                        p[0],
                        p[1],
                        str(i),
                        ha="center",
                        va="center",
                        fontsize=5.5,
                        color="white",
                        fontweight="bold",
                        zorder=8,
                        gid=f"biped:{name}:step:{i}",
                    )
            label = f"{name} ({'left' if side == 'L' else 'right'})"
            self.legend.marker(label, "s", color, 8, group="agent")

    def contacts(self, name: str, cs) -> None:
        if not cs:
            return
        pts = np.array([np.asarray(p, float)[:2] for p, _ in cs])
        nrm = np.array([np.asarray(n, float)[:2] for _, n in cs])
        lengths = np.linalg.norm(nrm, axis=1, keepdims=True)
        nrm = np.divide(nrm, lengths, out=np.zeros_like(nrm), where=lengths > 0)
        scale = 0.05 * self.span
        self.ax.quiver(
            pts[:, 0],
            pts[:, 1],
            nrm[:, 0] * scale,
            nrm[:, 1] * scale,
            angles="xy",
            scale_units="xy",
            scale=1.0,
            color=CONTACT_COLOR,
            width=0.004,
            zorder=8,
            gid=f"contacts:{name}:normals",
        )
        self.ax.plot(
            pts[:, 0],
            pts[:, 1],
            linestyle="none",
            marker="o",
            markersize=6,
            markerfacecolor=CONTACT_COLOR,
            markeredgecolor="white",
            markeredgewidth=0.8,
            zorder=9,
            gid=f"contacts:{name}",
        )
        self.legend.marker(f"{name} contacts", "o", CONTACT_COLOR, 7, "white", "agent")

    def point(self, name: str, pos: np.ndarray, fixed: bool) -> None:
        marker = "s" if fixed else "D"
        self.marker(pos, marker, POINT_COLOR, f"point:{name}", 8 if fixed else 9)
        self.point_labels.append((name, np.asarray(pos, float)[:2]))
        label = "shared point (fixed)" if fixed else "shared point (solved)"
        self.legend.marker(label, marker, POINT_COLOR, 7, group="point")

    def finish(self, lower, upper) -> None:
        pad = 0.03 * (upper - lower)
        self.ax.set_xlim(lower[0] - pad[0], upper[0] + pad[0])
        self.ax.set_ylim(lower[1] - pad[1], upper[1] + pad[1])
        self.ax.set_aspect("equal", adjustable="box")
        self.ax.set_xlabel("x")
        self.ax.set_ylabel("y")
        self.ax.grid(True, color="#e6e6e6", lw=0.6, zorder=0)
        self.ax.set_axisbelow(True)

    def labels(self) -> None:
        """Names of bodies and shared points, each where it covers the least of the drawing."""
        self.ax.apply_aspect()
        ppd = self._points_per_unit()
        placer = _LabelPlacer(self.ax, ppd, [patch for *_, patch in self.bodies])
        size = 8.0
        for name, verts, kind, _ in self.bodies:
            half = np.array([0.31 * size * len(name), 0.65 * size]) / ppd
            lo, hi = verts.min(axis=0), verts.max(axis=0)
            c = 0.5 * (lo + hi)
            room = 0.9 if len(verts) == 4 else 0.55
            color = "#222222" if kind == "obstacle" else "#5a3210"
            if np.all(2 * half < room * (hi - lo)):
                centre = verts.mean(axis=0)  # fits inside: the paper's habit
                placer.taken.append((centre - half, centre + half))
                self._text(centre, name, size, color, f"{kind}-label:{name}", inside=True)
                continue
            g = 3.0 / ppd
            candidates = [
                (c[0], hi[1] + g + half[1]),
                (c[0], lo[1] - g - half[1]),
                (hi[0] + g + half[0], c[1]),
                (lo[0] - g - half[0], c[1]),
            ]
            centre = placer.place(candidates, half, avoid_shapes=False)
            self._text(centre, name, size, color, f"{kind}-label:{name}")
        size = 9.0
        for name, pos in self.point_labels:
            half = np.array([0.31 * size * len(name), 0.65 * size]) / ppd
            g = 5.0 / ppd
            dirs = [(1, 1), (-1, 1), (1, -1), (-1, -1), (1, 0), (-1, 0), (0, 1), (0, -1)]
            candidates = [pos + np.array(d) * (g + half) for d in dirs]
            centre = placer.place(candidates, half, exclude=(pos, 7.0 / ppd))
            self._text(centre, name, size, "#1b6e1b", f"point-label:{name}")

    def _text(self, xy, name, size, color, gid, inside: bool = False) -> None:
        self.ax.text(
            xy[0],
            xy[1],
            name,
            ha="center",
            va="center",
            fontsize=size,
            color=color,
            zorder=4 if inside else 10,
            clip_on=True,
            path_effects=None if inside else _TEXT_HALO,
            gid=gid,
        )

    def _points_per_unit(self) -> float:
        """Typographic points per data unit (equal aspect: one number)."""
        fig = self.ax.figure
        box = self.ax.get_position()
        x0, x1 = self.ax.get_xlim()
        y0, y1 = self.ax.get_ylim()
        w_pt = box.width * fig.get_figwidth() * 72.0
        h_pt = box.height * fig.get_figheight() * 72.0
        return min(w_pt / (x1 - x0), h_pt / (y1 - y0))


class _LabelPlacer:
    """Greedy label placement: of the candidate boxes, the one farthest from what is drawn."""

    def __init__(self, ax, ppd: float, patches) -> None:
        self.ax, self.ppd = ax, ppd
        self.shapes = [np.asarray(p.get_path().vertices, float) for p in patches]
        self.drawn = self._drawn_points()
        self.taken: list[tuple[np.ndarray, np.ndarray]] = []

    def _drawn_points(self) -> np.ndarray:
        """Points along every drawn line and marker, lines densified to ~3 pt spacing."""
        out = [np.zeros((0, 2))]
        polylines = [np.vstack([v, v[:1]]) for v in self.shapes]  # body outlines
        for line in self.ax.lines:
            if line.get_gid() == "workspace":
                continue
            xy = np.asarray(line.get_xydata(), float)
            if len(xy) == 0:
                continue
            out.append(xy)
            if line.get_linestyle() not in ("None", "none", "", " ") and len(xy) > 1:
                polylines.append(xy)
        for xy in polylines:
            for a, b in itertools.pairwise(xy):
                n = int(np.linalg.norm(b - a) * self.ppd / 3.0)
                if n > 1:
                    t = np.linspace(0.0, 1.0, n)[:, None]
                    out.append(a + t * (b - a))
        for coll in self.ax.collections:  # quiver arrows, scatter
            offsets = np.asarray(coll.get_offsets(), float)
            if offsets.ndim == 2 and offsets.shape[1] == 2:
                out.append(offsets)
        return np.vstack(out)

    def place(self, candidates, half, exclude=None, avoid_shapes: bool = True) -> np.ndarray:
        x0, x1 = self.ax.get_xlim()
        y0, y1 = self.ax.get_ylim()
        cap = 10.0 / self.ppd
        drawn = self.drawn
        if exclude is not None:
            p, r = exclude
            drawn = drawn[np.linalg.norm(drawn - p, axis=1) > r]
        best, best_score = None, -np.inf
        for rank, centre in enumerate(candidates):
            centre = np.asarray(centre, float)
            lo, hi = centre - half, centre + half
            score = cap
            if len(drawn):
                gaps = np.maximum(np.abs(drawn - centre) - half, 0.0)
                score = min(cap, float(np.linalg.norm(gaps, axis=1).min()))
            if lo[0] < x0 or hi[0] > x1 or lo[1] < y0 or hi[1] > y1:
                score -= 10 * cap
            corners = np.array([lo, hi, [lo[0], hi[1]], [hi[0], lo[1]], centre])
            if avoid_shapes and any(_inside_any(v, corners) for v in self.shapes):
                score -= 2 * cap
            if any(np.all(lo < t_hi) and np.all(t_lo < hi) for t_lo, t_hi in self.taken):
                score -= 5 * cap
            score -= 1e-3 * cap * rank
            if score > best_score:
                best, best_score = centre, score
        self.taken.append((best - half, best + half))
        return best


def _inside_any(vertices: np.ndarray, pts: np.ndarray) -> bool:
    """Whether any of `pts` lies inside the convex polygon `vertices` (either orientation)."""
    v = np.asarray(vertices, float)
    if len(v) > 1 and np.allclose(v[0], v[-1]):
        v = v[:-1]
    e = np.roll(v, -1, axis=0) - v
    cross = e[None, :, 0] * (pts[:, None, 1] - v[None, :, 1]) - e[None, :, 1] * (
        pts[:, None, 0] - v[None, :, 0]
    )
    return bool(np.any(np.all(cross > 0, axis=1) | np.all(cross < 0, axis=1)))


class _Draw3D:
    def __init__(self, ax, span: float, legend: _Legend) -> None:
        self.ax, self.span, self.legend = ax, span, legend

    def workspace(self, lower, upper) -> None:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        faces = _cuboid_faces(lower, upper)
        edges = []
        for f in faces:
            for i in range(4):
                edges.append([f[i], f[(i + 1) % 4]])
        self.ax.add_collection3d(
            Line3DCollection(edges, colors="k", linewidths=0.6, alpha=0.5, gid="workspace")
        )

    def regions(self, regions, lower, upper) -> None:  # regions are not drawn in 3D
        return

    def labels(self) -> None:  # 3D labels are drawn with their bodies
        return

    def body(self, name: str, shape, kind: str) -> None:
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        if not isinstance(shape, ir.Box):
            return  # polygons are planar shapes; a 3D mission has only boxes
        face, edge = (
            (OBSTACLE_FACE, OBSTACLE_EDGE) if kind == "obstacle" else (OBJECT_FACE, OBJECT_EDGE)
        )
        coll = Poly3DCollection(
            _cuboid_faces(shape.lower, shape.upper),
            facecolors=face,
            edgecolors=edge,
            linewidths=0.6,
            alpha=0.3,
            gid=f"{kind}:{name}",
        )
        self.ax.add_collection3d(coll)
        top = np.array(shape.upper, float)
        c = _shape_center(shape)
        self.ax.text(c[0], c[1], top[2], name, ha="center", va="bottom", fontsize=8, zorder=10)
        self.legend.add(kind, Patch(facecolor=face, edgecolor=edge, alpha=0.5), "body")

    def uav_path(self, name: str, ctrl: np.ndarray, color: str, samples: int) -> None:
        curve = bezier_curve(ctrl, samples)
        self.ax.plot(curve[:, 0], curve[:, 1], curve[:, 2], color=color, lw=2.2, gid=f"uav:{name}")
        joints = ctrl[:-1, 3]
        if len(joints):
            self.ax.plot(
                joints[:, 0],
                joints[:, 1],
                joints[:, 2],
                linestyle="none",
                marker="o",
                markersize=3.5,
                color=color,
                gid=f"uav:{name}:joints",
            )
        self.marker(ctrl[0, 0], "o", color, f"uav:{name}:start", 8)
        self.marker(ctrl[-1, 3], "*", color, f"uav:{name}:goal", 14)
        self.legend.add(name, Line2D([], [], color=color, lw=2.2))
        self.legend.marker("start", "o", "#bbbbbb", 7)
        self.legend.marker("goal", "*", "#bbbbbb", 11)

    def marker(self, p, marker: str, color: str, gid: str, size: float, edge: str = "k") -> None:
        p = np.asarray(p, float)
        if p.size < 3:
            return
        self.ax.plot(
            [p[0]],
            [p[1]],
            [p[2]],
            linestyle="none",
            marker=marker,
            markersize=size,
            markerfacecolor=color,
            markeredgecolor=edge,
            markeredgewidth=0.8,
            gid=gid,
        )

    def arm_chain(self, name: str, chain: np.ndarray, color: str) -> None:
        if chain.shape[1] < 3:
            return  # planar arms live in 2D missions
        self.ax.plot(chain[:, 0], chain[:, 1], chain[:, 2], color=color, lw=4, marker="o")
        self.marker(chain[0], "s", color, f"arm:{name}:base", 9)
        self.legend.add(name, Line2D([], [], color=color, lw=4))

    def footsteps(self, name, steps, colors, numbered: bool = True) -> None:
        return  # footsteps are planar

    def contacts(self, name, cs) -> None:
        return  # contacts are planar

    def point(self, name: str, pos: np.ndarray, fixed: bool) -> None:
        if pos.size < 3:
            return
        marker = "s" if fixed else "D"
        self.marker(pos, marker, POINT_COLOR, f"point:{name}", 8 if fixed else 9)
        self.ax.text(pos[0], pos[1], pos[2], f"  {name}", fontsize=9, color="#1b6e1b")
        label = "shared point (fixed)" if fixed else "shared point (solved)"
        self.legend.marker(label, marker, POINT_COLOR, 7, group="point")

    def finish(self, lower, upper) -> None:
        self.ax.set_xlim(lower[0], upper[0])
        self.ax.set_ylim(lower[1], upper[1])
        self.ax.set_zlim(lower[2], upper[2])
        self.ax.set_box_aspect(tuple(upper - lower))
        self.ax.set_xlabel("x")
        self.ax.set_ylabel("y")
        self.ax.set_zlabel("z")

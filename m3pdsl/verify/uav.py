"""Verify UAV trajectories against the mission's own geometry, not against the MIP.

A UAV's solution is a chain of cubic Bezier segments, `(N, 4, d)` control points. The checks are
the paper's Phi_init / Phi_goal / Phi_dyn and the spatial styles, decided by geometry:

- start, goal and couplings: the curve's end points against the IR (coordinates, shared points,
  other UAVs' end points), every coupling with both sides coinciding within `tol`;
- C0, C1, C2 continuity at every joint;
- workspace containment and collision, on the dense polyline of the curve (`bezier_points`); the
  collision test clips each polyline segment against each obstacle's half-spaces, so it is exact
  for the polyline, not a point-sampling test;
- `pass SIDE of O` by crossings of the ray from O's centre through its SIDE face (2D) or visits
  to the slab between O and the workspace wall on that side (3D); `circle O` by the unwrapped
  angle the curve sweeps around O's centre; `a then b` by when each style is first completed;
- distance bounds on the solved quantities.

Polyline vertex `i` is curve parameter `u = i / samples_per_segment`; `u = j + t` is Bezier
segment `j` (0-based) at its local parameter `t`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from m3pdsl.compiler.catalog import QUANTITIES
from m3pdsl.geometry import shapes
from m3pdsl.geometry.regions import turning_centre
from m3pdsl.ir import models as ir
from m3pdsl.verify.verdict import Check, Verdict

_AXIS = {
    ir.Side.LEFT: (0, -1.0),
    ir.Side.RIGHT: (0, 1.0),
    ir.Side.BELOW: (1, -1.0),
    ir.Side.ABOVE: (1, 1.0),
}
_AXIS_3D = {
    ir.Side.LEFT: (0, -1.0),
    ir.Side.RIGHT: (0, 1.0),
    ir.Side.FRONT: (1, -1.0),
    ir.Side.BACK: (1, 1.0),
    ir.Side.BELOW: (2, -1.0),
    ir.Side.ABOVE: (2, 1.0),
}
_COORD = "xyz"


# --------------------------------------------------------------------------------------------
# curves


def bezier_points(control: np.ndarray, samples_per_segment: int) -> np.ndarray:
    """The polyline through `samples_per_segment` equal parameter steps of every segment.

    `control` is `(N, 4, d)`; the result is `(N * s + 1, d)`: each segment's samples at
    `t = 0, 1/s, ..., (s-1)/s`, then the last segment's end point.
    """
    c = np.asarray(control, float)
    if c.ndim != 3 or c.shape[1] != 4:
        raise ValueError(f"control points must have shape (N, 4, d), got {c.shape}")
    s = int(samples_per_segment)
    if s < 1:
        raise ValueError(f"samples_per_segment must be at least 1, got {samples_per_segment}")
    t = np.arange(s) / s
    u = 1.0 - t
    basis = np.stack([u**3, 3 * u**2 * t, 3 * u * t**2, t**3], axis=1)  # (s, 4)
    body = np.einsum("sk,nkd->nsd", basis, c).reshape(-1, c.shape[2])
    return np.vstack([body, c[-1, 3][None, :]])


def _clip(p0: np.ndarray, p1: np.ndarray, A: np.ndarray, b: np.ndarray):
    """Segments `p0[i] -> p1[i]` clipped to `{x : A x <= b}`: (t_in, t_out, hit), vectorised."""
    d = p1 - p0
    num = b[None, :] - p0 @ A.T
    den = d @ A.T
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = num / den
    t_in = np.maximum(0.0, np.where(den < 0, ratio, -np.inf).max(axis=1))
    t_out = np.minimum(1.0, np.where(den > 0, ratio, np.inf).min(axis=1))
    parallel_out = np.any((den == 0) & (num < 0), axis=1)
    return t_in, t_out, (t_in <= t_out) & ~parallel_out


def _depth(shape: shapes.ConvexShape, p: np.ndarray) -> np.ndarray:
    """How far points lie inside the shape (its rows are unit normals); negative outside."""
    return (shape.b[None, :] - p @ shape.A.T).min(axis=1)


def _deepest(obstacles: list[shapes.ConvexShape], pts: np.ndarray, chunk: int = 4096):
    """`_depth(shape, pts).max()` for every shape at once: the points against all their rows
    in chunks, each shape's rows reduced together."""
    if not obstacles:
        return np.zeros(0)
    A = np.vstack([o.A for o in obstacles])
    b = np.concatenate([o.b for o in obstacles])
    starts = np.r_[0, np.cumsum([o.A.shape[0] for o in obstacles])[:-1]]
    best = np.full(len(obstacles), -np.inf)
    for k in range(0, len(pts), chunk):
        slack = b[None, :] - pts[k : k + chunk] @ A.T  # (points, rows)
        depth = np.minimum.reduceat(slack, starts, axis=1)  # (points, obstacles)
        best = np.maximum(best, depth.max(axis=0))
    return best


def _shape(o: ir.Obstacle) -> shapes.ConvexShape:
    if isinstance(o.shape, ir.Box):
        return shapes.box(o.shape.lower, o.shape.upper)
    return shapes.polygon(o.shape.vertices)


def _fmt(v) -> str:
    return "(" + ", ".join(f"{float(x):.6g}" for x in np.ravel(v)) + ")"


def _where(u: float, n: int) -> str:
    j = min(int(np.floor(u)), n - 1)
    return f"segment {j} at t={u - j:.4f}"


def _style_text(st: ir.Style) -> str:
    if st.kind == "pass":
        text = f"pass {st.side.value} of {st.obstacle}"
    else:
        text = f"circle {st.obstacle}"
    if st.times != 1:
        text += f" times {st.times}"
    if st.direction is not None:
        text += f" {st.direction}"
    return text


# --------------------------------------------------------------------------------------------
# solved quantities


@dataclass(frozen=True)
class _Value:
    """A solved point, or why there is none: `here` False means another verifier owns it."""

    point: np.ndarray | None
    why: str = ""
    here: bool = True


def _spec_text(spec: ir.Ref | list[float]) -> str:
    return str(spec) if isinstance(spec, ir.Ref) else _fmt(spec)


class _Solution:
    def __init__(
        self,
        mission: ir.Mission,
        curves: dict[str, np.ndarray],
        points: dict,
        tol,
        quantities: dict[str, np.ndarray] | None = None,
    ):
        self.mission = mission
        self.curves = curves
        self.points = points
        self.quantities = quantities or {}
        self.tol = tol
        self.dim = mission.workspace.dim
        self.shared = {p.name: p for p in mission.points}
        self.agents = {a.name: a for a in mission.agents}

    def value(self, spec: ir.Ref | list[float]) -> _Value:
        if not isinstance(spec, ir.Ref):
            return _Value(np.asarray(spec, float))
        if spec.quantity is None:
            sp = self.shared.get(spec.name)
            if sp is None:
                return _Value(None, f"there is no shared point `{spec.name}`")
            if sp.position is not None:
                return _Value(np.asarray(sp.position, float))
            if spec.name not in self.points:
                return _Value(None, f"free point `{spec.name}` has no solved position in `points`")
            return _Value(np.asarray(self.points[spec.name], float))
        agent = self.agents.get(spec.name)
        if agent is None:
            return _Value(None, f"there is no agent `{spec.name}`")
        if isinstance(agent, ir.UavAgent):
            if spec.quantity not in ("start", "goal"):
                return _Value(None, f"uav `{spec.name}` has no point quantity `{spec.quantity}`")
            c = self.curves.get(spec.name)
            if c is None:
                return _Value(None, f"uav `{spec.name}` has no valid path")
            return _Value(c[0, 0] if spec.quantity == "start" else c[-1, 3])
        solved = self.quantities.get(f"{spec.name}.{spec.quantity}")
        if solved is not None:
            return _Value(np.asarray(solved, float))
        given = getattr(agent, spec.quantity, None)
        if isinstance(given, list):
            return _Value(np.asarray(given, float))
        return _Value(
            None,
            f"`{spec}` is solved by the {agent.modality} `{spec.name}`: not verified here",
            here=False,
        )

    def coincide(self, name, agent, lhs, rhs, label: str) -> Check:
        """Both sides resolved and within `tol` of each other."""
        a, b = self.value(lhs), self.value(rhs)
        for v in (a, b):
            if v.point is None:
                return Check(name, not v.here, f"{label}: {v.why}", agent)
        if a.point.shape != b.point.shape:
            return Check(
                name,
                False,
                f"{label}: {_fmt(a.point)} and {_fmt(b.point)} have different dimensions",
                agent,
            )
        off = float(np.linalg.norm(a.point - b.point))
        if off <= self.tol:
            return Check(name, True, f"{label}: both at {_fmt(a.point)}", agent, off)
        return Check(
            name,
            False,
            f"{label}: {_fmt(a.point)} vs {_fmt(b.point)}, {off:.6g} apart (tol {self.tol:g})",
            agent,
            off,
        )


# --------------------------------------------------------------------------------------------
# the checks


def _path_check(name: str, raw, dim: int) -> tuple[Check, np.ndarray | None]:
    if raw is None:
        return Check("path", False, f"no path given for uav `{name}`", name), None
    c = np.asarray(raw, float)
    if c.ndim != 3 or c.shape[0] < 1 or c.shape[1] != 4 or c.shape[2] != dim:
        return (
            Check(
                "path",
                False,
                f"the path of `{name}` has shape {c.shape}; expected (N, 4, {dim}) control points",
                name,
            ),
            None,
        )
    if not np.all(np.isfinite(c)):
        return Check(
            "path", False, f"the path of `{name}` has non-finite control points", name
        ), None
    return Check("path", True, f"{c.shape[0]} cubic Bezier segments in {dim}D", name), c


def _continuity(name: str, c: np.ndarray, tol: float) -> list[Check]:
    if c.shape[0] < 2:
        return [Check(k, True, "one segment: no joints", name, 0.0) for k in ("C0", "C1", "C2")]
    left, right = c[:-1], c[1:]
    gaps = {
        "C0": left[:, 3] - right[:, 0],
        "C1": (left[:, 3] - left[:, 2]) - (right[:, 1] - right[:, 0]),
        "C2": (left[:, 3] - 2 * left[:, 2] + left[:, 1])
        - (right[:, 0] - 2 * right[:, 1] + right[:, 2]),
    }
    what = {"C0": "position", "C1": "first derivative", "C2": "second derivative"}
    out = []
    for k, g in gaps.items():
        norms = np.linalg.norm(g, axis=1)
        j = int(np.argmax(norms))
        worst = float(norms[j])
        bad = int(np.sum(norms > tol))
        if worst <= tol:
            out.append(
                Check(k, True, f"worst {what[k]} jump {worst:.3g} (tol {tol:g})", name, worst)
            )
        else:
            out.append(
                Check(
                    k,
                    False,
                    f"{what[k]} jumps by {worst:.6g} between segments {j} and {j + 1} "
                    f"(tol {tol:g}; {bad} of {len(norms)} joints broken)",
                    name,
                    worst,
                )
            )
    return out


def _workspace(name, pts, ws: ir.Workspace, n, s, tol) -> Check:
    lo, hi = np.asarray(ws.lower, float), np.asarray(ws.upper, float)
    excess = np.maximum(lo - pts, pts - hi)  # per coordinate, > 0 outside
    per = excess.max(axis=1)
    worst = int(np.argmax(per))
    w = float(per[worst])
    if w <= tol:
        return Check("workspace", True, "stays inside the workspace", name, max(w, 0.0))
    first = int(np.flatnonzero(per > tol)[0])
    axis = int(np.argmax(excess[worst]))
    bound = "below" if pts[worst, axis] < lo[axis] else "above"
    wall = lo[axis] if bound == "below" else hi[axis]
    return Check(
        "workspace",
        False,
        f"leaves the workspace in {_where(first / s, n)} at {_fmt(pts[first])}; worst "
        f"{w:.6g} outside at {_fmt(pts[worst])} ({_COORD[axis]} {bound} the wall at {wall:g})",
        name,
        w,
    )


def _collisions(name, pts, obstacles, n, s, tol) -> list[Check]:
    p0_all, p1_all = pts[:-1], pts[1:]
    seg_lo, seg_hi = np.minimum(p0_all, p1_all), np.maximum(p0_all, p1_all)
    deepest = _deepest(list(obstacles.values()), pts)
    out = []
    for o_i, (oname, shape) in enumerate(obstacles.items()):
        # broad phase: only the pieces whose bounding box meets the obstacle's can enter it
        olo, ohi = shape.bounds()
        pad = abs(tol) * np.sqrt(pts.shape[1]) + 1e-12
        near = np.flatnonzero(np.all(seg_hi >= olo - pad, 1) & np.all(seg_lo <= ohi + pad, 1))
        p0, p1 = p0_all[near], p1_all[near]
        t_in, t_out, hit = _clip(p0, p1, shape.A, shape.b - tol)
        if not hit.any():
            gap = float(-deepest[o_i])
            out.append(Check("collision", True, f"clear of `{oname}`", name, gap))
            continue
        k = int(np.flatnonzero(hit)[0])
        entry = p0[k] + t_in[k] * (p1[k] - p0[k])
        idx = np.flatnonzero(hit)
        mids = p0[idx] + (0.5 * (t_in[idx] + t_out[idx]))[:, None] * (p1[idx] - p0[idx])
        cand = np.vstack([pts, mids])
        depths = _depth(shape, cand)
        w = int(np.argmax(depths))
        piece = int(near[k])  # the index of the entering piece along the whole polyline
        out.append(
            Check(
                "collision",
                False,
                f"enters obstacle `{oname}` in {_where((piece + t_in[k]) / s, n)} at "
                f"{_fmt(entry)}; "
                f"penetration depth {depths[w]:.6g} at the worst sample {_fmt(cand[w])}",
                name,
                float(depths[w]),
            )
        )
    return out


def _ray_crossings(pts, shape, side: ir.Side, ws: ir.Workspace, s: int, tol: float):
    """Curve parameters where the polyline crosses the ray from the centre out through `side`.

    The ray's part inside the obstacle is ignored; touching the ray's line without changing sides
    is no crossing, and so is an excursion within `tol` of it (a solver's feasibility tolerance
    lets a curve that only touches the line stray over it by about 1e-7).
    """
    axis, sign = _AXIS[side]
    other = 1 - axis
    c = shape.vertices.mean(axis=0)
    e = np.zeros(2)
    e[axis] = sign
    ae = shape.A @ e
    face = float(np.min((shape.b[ae > 0] - shape.A[ae > 0] @ c) / ae[ae > 0]))
    wall = (ws.upper[axis] - c[axis]) if sign > 0 else (c[axis] - ws.lower[axis])
    off = pts[:, other] - c[other]
    along = sign * (pts[:, axis] - c[axis])
    scale = max(1.0, float(np.abs(pts).max()))
    sgn = np.where(np.abs(off) <= max(tol, 1e-12 * scale), 0.0, np.sign(off))
    nz = np.flatnonzero(sgn)
    found: list[float] = []
    if nz.size >= 2:
        a, b = nz[:-1], nz[1:]
        change = sgn[a] != sgn[b]
        adj = change & (b == a + 1)
        ia = a[adj]
        t = off[ia] / (off[ia] - off[ia + 1])
        r = along[ia] + t * (along[ia + 1] - along[ia])
        keep = (r >= face - tol) & (r <= wall + tol)
        found.extend(((ia + t)[keep] / s).tolist())
        for i, j in zip(a[change & (b > a + 1)], b[change & (b > a + 1)], strict=True):
            on = np.arange(i + 1, j)
            inside = on[(along[on] >= face - tol) & (along[on] <= wall + tol)]
            if inside.size:
                found.append(float(inside[0]) / s)
    return sorted(found), c, face, wall


def _pass_2d(name, pts, shape, st: ir.Style, ws, n, s, tol) -> tuple[Check, float | None]:
    hits, c, face, wall = _ray_crossings(pts, shape, st.side, ws, s, tol)
    axis, sign = _AXIS[st.side]
    label = _style_text(st)
    others = []
    for side in _AXIS:
        if side != st.side:
            k = len(_ray_crossings(pts, shape, side, ws, s, tol)[0])
            if k:
                others.append(f"{side.value} {k}")
    ray = (
        f"the ray from {_fmt(c)} toward {'+' if sign > 0 else '-'}{_COORD[axis]}, counted from "
        f"{_COORD[axis]}={c[axis] + sign * face:g} to the wall at {_COORD[axis]}={c[axis] + sign * wall:g}"
    )
    done = hits[st.times - 1] if len(hits) >= st.times else None
    ok = len(hits) >= st.times
    times = f"{len(hits)} time{'s' if len(hits) != 1 else ''}"
    detail = f"{label}: crosses the {st.side.value} ray {times}, needs at least {st.times} ({ray})"
    if others:
        detail += f"; crossings of the other rays: {', '.join(others)}"
    if hits and ok:
        detail += "; at " + ", ".join(_where(u, n) for u in hits)
    return Check("pass", ok, detail, name, float(len(hits))), done


def _pass_3d(name, pts, shape, st: ir.Style, ws, n, s, tol) -> tuple[Check, float | None]:
    axis, sign = _AXIS_3D[st.side]
    lo, hi = shape.bounds()
    glo, ghi = lo.copy(), hi.copy()
    if sign < 0:
        glo[axis], ghi[axis] = ws.lower[axis], lo[axis]
    else:
        glo[axis], ghi[axis] = hi[axis], ws.upper[axis]
    gate = shapes.box(glo - tol, ghi + tol)
    t_in, t_out, hit = _clip(pts[:-1], pts[1:], gate.A, gate.b)
    joined = np.zeros_like(hit)
    joined[1:] = hit[1:] & hit[:-1] & (t_out[:-1] >= 1.0 - 1e-12) & (t_in[1:] <= 1e-12)
    starts = np.flatnonzero(hit & ~joined)
    nxt = np.append(joined[1:], False)
    ends = np.flatnonzero(hit & ~nxt)
    visits = [((a + t_in[a]) / s, (b + t_out[b]) / s) for a, b in zip(starts, ends, strict=True)]
    box = " x ".join(f"{_COORD[i]} in [{glo[i]:g}, {ghi[i]:g}]" for i in range(3))
    label = _style_text(st)
    ok = len(visits) >= st.times
    times = f"{len(visits)} time{'s' if len(visits) != 1 else ''}"
    detail = f"{label}: visits the {st.side.value} gate ({box}) {times}, needs at least {st.times}"
    if visits and ok:
        detail += "; from " + ", ".join(f"{_where(a, n)} to {_where(b, n)}" for a, b in visits)
    done = visits[st.times - 1][1] if len(visits) >= st.times else None
    return Check("pass", ok, detail, name, float(len(visits))), done


def _circle(name, pts, shape, st: ir.Style, n, s) -> tuple[Check, float | None]:
    c = turning_centre(shape)
    q = pts[:, :2] - c
    theta = np.arctan2(q[:, 1], q[:, 0])
    step = (np.diff(theta) + np.pi) % (2 * np.pi) - np.pi
    cum = np.concatenate([[0.0], np.cumsum(step)])
    total = float(cum[-1])
    need = 2 * np.pi * st.times - np.pi / 2
    if st.direction is None:
        ok = abs(total) >= need
        reached = np.flatnonzero(np.abs(cum) >= need)
        want = f"at least {need:.4f} rad either way"
    else:
        sgn = 1.0 if st.direction == "ccw" else -1.0
        ok = sgn * total >= need
        reached = np.flatnonzero(sgn * cum >= need)
        want = f"at least {need:.4f} rad {st.direction}"
    turn = "ccw" if total >= 0 else "cw"
    detail = (
        f"{_style_text(st)}: sweeps {abs(total):.4f} rad ({abs(total) / (2 * np.pi):.3f} turns) "
        f"{turn} around {_fmt(c)}, needs {want} ({st.times} turn{'s' if st.times != 1 else ''} "
        "less a quarter)"
    )
    done = reached[0] / s if reached.size else None
    if done is not None and ok:
        detail += f"; reached at {_where(done, n)}"
    return Check("circle", ok, detail, name, total), done


def _instructions(name, agent: ir.UavAgent, pts, obstacles, ws, n, s, tol) -> list[Check]:
    out = []
    dim = ws.dim
    for ins in agent.instructions:
        done: list[float | None] = []
        for st in ins.sequence:
            shape = obstacles.get(st.obstacle)
            if shape is None:
                out.append(
                    Check(st.kind, False, f"{_style_text(st)}: no obstacle `{st.obstacle}`", name)
                )
                done.append(None)
                continue
            if st.kind == "circle":
                chk, u = _circle(name, pts, shape, st, n, s)
            elif st.side is None or st.side not in (_AXIS if dim == 2 else _AXIS_3D):
                side = "no side" if st.side is None else f"side `{st.side.value}`"
                chk, u = Check("pass", False, f"{_style_text(st)}: {side} in {dim}D", name), None
            elif dim == 2:
                chk, u = _pass_2d(name, pts, shape, st, ws, n, s, tol)
            else:
                chk, u = _pass_3d(name, pts, shape, st, ws, n, s, tol)
            out.append(chk)
            done.append(u)
        if len(ins.sequence) > 1:
            out.append(_order(name, ins, done, n))
    return out


def _order(name, ins: ir.Instruction, done: list[float | None], n: int) -> Check:
    labels = [_style_text(st) for st in ins.sequence]
    chain = " then ".join(labels)
    missing = [lab for lab, u in zip(labels, done, strict=True) if u is None]
    if missing:
        return Check(
            "order",
            False,
            f"{chain}: cannot order, never completed: " + ", ".join(f"`{m}`" for m in missing),
            name,
        )
    for i in range(len(done) - 1):
        if not done[i] < done[i + 1]:
            return Check(
                "order",
                False,
                f"{chain}: `{labels[i + 1]}` is completed at {_where(done[i + 1], n)}, "
                f"not after `{labels[i]}` at {_where(done[i], n)}",
                name,
                done[i] - done[i + 1],
            )
    steps = ", ".join(f"`{lab}` at {_where(u, n)}" for lab, u in zip(labels, done, strict=True))
    return Check("order", True, f"{chain}: completed in order ({steps})", name)


def _free_points(mission: ir.Mission, points: dict, obstacles, tol) -> list[Check]:
    out = []
    lo, hi = np.asarray(mission.workspace.lower), np.asarray(mission.workspace.upper)
    for sp in mission.points:
        if sp.position is not None or sp.name not in points:
            continue
        p = np.asarray(points[sp.name], float)
        label = f"free point `{sp.name}` at {_fmt(p)}"
        if p.shape != lo.shape:
            out.append(Check("point", False, f"{label} is not a {lo.size}D point"))
            continue
        outside = float(np.max(np.maximum(lo - p, p - hi)))
        if outside > tol:
            out.append(Check("point", False, f"{label} is {outside:.6g} outside the workspace"))
            continue
        inside = [(o, float(_depth(sh, p[None])[0])) for o, sh in obstacles.items()]
        bad = [(o, d) for o, d in inside if d > tol]
        if bad:
            o, d = max(bad, key=lambda x: x[1])
            out.append(Check("point", False, f"{label} is {d:.6g} inside obstacle `{o}`", None, d))
        else:
            out.append(Check("point", True, f"{label} is in free space"))
    return out


def _distance(sol: _Solution, db: ir.DistanceBound) -> Check:
    label = f"distance({_spec_text(db.a)}, {_spec_text(db.b)}) {db.sense} {db.bound:g}"
    a, b = sol.value(db.a), sol.value(db.b)
    for v in (a, b):
        if v.point is None:
            return Check("distance", not v.here, f"{label}: {v.why}")
    d = float(np.linalg.norm(a.point - b.point))
    if db.sense == "<=":
        ok, over = d <= db.bound + sol.tol, d - db.bound
    else:
        ok, over = d >= db.bound - sol.tol, db.bound - d
    rel = "<=" if d <= db.bound else ">"
    if db.sense == ">=":
        rel = ">=" if d >= db.bound else "<"
    detail = f"{label}: the distance is {d:.6g} {rel} {db.bound:g}"
    if not ok:
        detail += f", violated by {over:.6g} (tol {sol.tol:g})"
    return Check("distance", ok, detail, None, d)


# --------------------------------------------------------------------------------------------
# entry point


def verify_uav(
    mission: ir.Mission,
    paths: dict[str, np.ndarray],
    points: dict[str, np.ndarray] | None = None,
    tol: float = 1e-5,
    samples_per_segment: int = 200,
    quantities: dict[str, np.ndarray] | None = None,
) -> Verdict:
    """Check every UAV of `mission` flying `paths[name]` ((N, 4, d) Bezier control points), the
    free points, the couplings and the distance bounds.

    `points` holds the solved positions of free shared points, `quantities` the solved point
    quantities of the other agents (`"arm.base"`, `"walker.goal"`, ...). A coupling or bound that
    needs a quantity not given there says "not verified here" and holds: the other modalities'
    own checks are in `verify.mission`.
    """
    points = dict(points or {})
    s = int(samples_per_segment)
    ws = mission.workspace
    obstacles = {o.name: _shape(o) for o in mission.obstacles}
    # objects are obstacles to a UAV and a free point as well (the lowering's regions avoid them)
    blocking = {**obstacles, **{o.name: _shape(o) for o in mission.objects}}
    uavs = [a for a in mission.agents if isinstance(a, ir.UavAgent)]
    verdict = Verdict()

    curves: dict[str, np.ndarray] = {}
    for a in uavs:
        chk, c = _path_check(a.name, paths.get(a.name), ws.dim)
        verdict.checks.append(chk)
        if c is not None:
            curves[a.name] = c
    sol = _Solution(mission, curves, points, tol, quantities)
    verdict.extend(_free_points(mission, points, blocking, tol))

    for a in uavs:
        c = curves.get(a.name)
        if c is None:
            continue
        n = c.shape[0]
        for q in ("start", "goal"):
            spec = getattr(a, q)
            if spec is not None:
                mine = ir.Ref(name=a.name, quantity=q)
                label = f"{a.name}.{q} = {_spec_text(spec)}"
                verdict.checks.append(sol.coincide(q, a.name, mine, spec, label))
        verdict.extend(_continuity(a.name, c, tol))
        pts = bezier_points(c, s)
        verdict.checks.append(_workspace(a.name, pts, ws, n, s, tol))
        verdict.extend(_collisions(a.name, pts, blocking, n, s, tol))
        verdict.extend(_instructions(a.name, a, pts, obstacles, ws, n, s, tol))

    for cp in mission.couplings:
        label = f"{cp.lhs} = {_spec_text(cp.rhs)}"
        verdict.checks.append(sol.coincide("coupling", None, cp.lhs, cp.rhs, label))
    for a in mission.agents:
        if isinstance(a, ir.UavAgent):
            continue
        for field_name in QUANTITIES[a.modality]:
            spec = getattr(a, field_name, None)
            if spec is None or f"{a.name}.{field_name}" not in sol.quantities:
                continue
            mine = ir.Ref(name=a.name, quantity=field_name)
            label = f"{a.name}.{field_name} = {_spec_text(spec)}"
            kind = "coupling" if isinstance(spec, ir.Ref) else field_name
            verdict.checks.append(sol.coincide(kind, a.name, mine, spec, label))
    verdict.extend(_distance(sol, db) for db in mission.distances)
    return verdict

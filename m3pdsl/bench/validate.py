"""The paper's environment validation V(E), on top of what the checker already rejects.

`compile_text` rejects points outside the workspace or on an obstacle, objects that overlap an
obstacle, obstacles wholly outside the workspace and a UAV that starts where it ends. V(E) also
asks (LLMM3P Bench, appendix "Data Generation Pipeline"): every entity inside the workspace
bounds, start and goal states distinct and collision-free, and objects that do not intersect.
:func:`environment_problems` adds what the checker leaves out:

* obstacles and objects lie wholly inside the workspace;
* no two obstacles, no two objects overlap (interiors: boxes that share an edge are allowed, which
  is how an infeasible-by-design mission walls a goal in);
* fixed points (starts, goals, feet, bases, targets, fixed shared points) are off the objects too;
* each agent's start and goal are at least `MIN_SEPARATION` apart (UAV start and goal, a biped's
  feet midpoint and goal, an arm's base and target), and no two agents start at the same point.
"""

from __future__ import annotations

import itertools

import numpy as np

from m3pdsl.geometry import shapes
from m3pdsl.ir import models as ir

TOL = 1e-9
MIN_SEPARATION = 0.1


def _shape(s) -> shapes.ConvexShape:
    return shapes.box(s.lower, s.upper) if isinstance(s, ir.Box) else shapes.polygon(s.vertices)


def _fixed(v) -> np.ndarray | None:
    return None if v is None or isinstance(v, ir.Ref) else np.asarray(v, float)


def _start_goal(a) -> tuple[np.ndarray | None, np.ndarray | None, str]:
    if a.modality == "uav":
        return _fixed(a.start), _fixed(a.goal), "start and goal"
    if a.modality == "biped":
        left, right = _fixed(a.left), _fixed(a.right)
        mid = None if left is None or right is None else 0.5 * (left + right)
        return mid, _fixed(a.goal), "feet and goal"
    if a.modality == "arm":
        return _fixed(a.base), _fixed(a.target), "base and target"
    if a.modality == "gripper":
        return _fixed(a.base), None, "base"
    return None, None, ""


def environment_problems(mission: ir.Mission) -> list[str]:
    """What V(E) finds wrong with a checked mission's environment; empty when it is valid."""
    out: list[str] = []
    lo = np.asarray(mission.workspace.lower, float)
    hi = np.asarray(mission.workspace.upper, float)
    solids = [(f"obstacle `{o.name}`", _shape(o.shape)) for o in mission.obstacles]
    objects = [(f"object `{o.name}`", _shape(o.shape)) for o in mission.objects]
    for what, s in solids + objects:
        a, b = s.bounds()
        if s.dim == lo.size and (np.any(a < lo - TOL) or np.any(b > hi + TOL)):
            out.append(f"{what} reaches outside the workspace")
    for group in (solids, objects):
        for (wa, sa), (wb, sb) in itertools.combinations(group, 2):
            if sa.dim == sb.dim == 2 and shapes.overlap_depth(sa, sb) > TOL:
                out.append(f"{wa} overlaps {wb}")
            elif sa.dim == sb.dim == 3:
                (a0, a1), (b0, b1) = sa.bounds(), sb.bounds()
                if np.all(np.minimum(a1, b1) - np.maximum(a0, b0) > TOL):
                    out.append(f"{wa} overlaps {wb}")
    points: list[tuple[str, np.ndarray]] = [
        (f"point `{p.name}`", np.asarray(p.position, float))
        for p in mission.points
        if p.position is not None
    ]
    for a in mission.agents:
        for q in ("start", "goal", "left", "right", "base", "target"):
            v = _fixed(getattr(a, q, None))
            if v is not None:
                points.append((f"`{a.name}.{q}`", v))
    for what, p in points:
        if np.any(p < lo - TOL) or np.any(p > hi + TOL):
            out.append(f"{what} lies outside the workspace")
        for name, s in solids + objects:
            if s.dim == p.size and s.contains(p, tol=TOL):
                out.append(f"{what} is on {name}")
    starts = []
    for a in mission.agents:
        s, g, label = _start_goal(a)
        if s is not None and g is not None and np.linalg.norm(s - g) < MIN_SEPARATION:
            out.append(f"`{a.name}` has its {label} closer than {MIN_SEPARATION}")
        if s is not None:
            starts.append((a.name, s))
    for (na, sa), (nb, sb) in itertools.combinations(starts, 2):
        if sa.size == sb.size and np.linalg.norm(sa - sb) < TOL:
            out.append(f"`{na}` and `{nb}` start at the same point")
    return out


__all__ = ["MIN_SEPARATION", "environment_problems"]

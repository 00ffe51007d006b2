"""Verify a biped's footsteps against the mission's geometry, not against the MIP.

The plan is the sequence of active contacts, `(n, 2)`: step 0 the starting left foot, step 1 the
right, then alternating. The checks re-evaluate, with numpy, what the footstep formulation
promises (`m3pdsl.primitives.footstep`): the starting feet, the lateral side of every step, the
reachable octagon around every step's nominal placement, workspace and obstacles for every foot
(the swing between contacts is not checked: the foot is lifted over obstacles), and the goal.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from m3pdsl.backends.result import SolveResult
from m3pdsl.geometry.shapes import ConvexShape
from m3pdsl.primitives.footstep import (
    Footsteps,
    nominal_offsets,
    reach_polytope,
    side_signs,
    unit_lateral,
)
from m3pdsl.verify.verdict import Check


def _fmt(v) -> str:
    return "(" + ", ".join(f"{float(x):.6g}" for x in np.ravel(v)) + ")"


def _side(i: int) -> str:
    return "left" if i % 2 == 0 else "right"


def active_steps(result: SolveResult, fs: Footsteps) -> np.ndarray:
    """The active contacts of a solved plan, in walking order, `(n_active, 2)`."""
    P = result.value(fs.P)
    active = result.value(fs.active) > 0.5
    return P[active]


def _start_check(name: str, steps: np.ndarray, left, right, tol: float) -> Check:
    off = []
    for i, (label, want) in enumerate((("left", left), ("right", right))):
        if want is None:
            continue
        d = float(np.linalg.norm(steps[i] - np.asarray(want, float)))
        off.append((d, f"{label} foot at {_fmt(steps[i])}, given {_fmt(want)}"))
    if not off:
        return Check("biped.start", True, "no starting feet given", name)
    worst = max(d for d, _ in off)
    text = "; ".join(t for _, t in off)
    if worst <= tol:
        return Check("biped.start", True, f"steps 0 and 1 are the given feet: {text}", name, worst)
    return Check("biped.start", False, f"{text}: {worst:.6g} apart (tol {tol:g})", name, worst)


def _alternation_check(
    name: str, steps: np.ndarray, e: np.ndarray, min_separation: float, tol: float
) -> Check:
    n = len(steps)
    sig = side_signs(n)[1:]
    lateral = sig * ((steps[1:] - steps[:-1]) @ e)
    short = min_separation - lateral
    worst = float(short.max())
    if worst <= tol:
        return Check(
            "biped.alternation",
            True,
            f"{n - 1} steps alternate left/right, each at least {float(lateral.min()):.6g} to "
            f"its side of the previous foot (min {min_separation:g})",
            name,
            float(lateral.min()),
        )
    k = int(np.flatnonzero(short > tol)[0])
    return Check(
        "biped.alternation",
        False,
        f"step {k + 1} ({_side(k + 1)}) at {_fmt(steps[k + 1])} is {float(lateral[k]):.6g} to "
        f"the {_side(k + 1)} of step {k} at {_fmt(steps[k])}, needs {min_separation:g} "
        f"({int(np.sum(short > tol))} transitions short, worst by {worst:.6g})",
        name,
        worst,
    )


def _reach_check(
    name: str,
    steps: np.ndarray,
    e: np.ndarray,
    step_length: float,
    stance_width: float,
    tol: float,
) -> Check:
    n = len(steps)
    A, b = reach_polytope(step_length, e)
    rel = steps[1:] - steps[:-1] - nominal_offsets(n, stance_width, e)
    excess = (rel @ A.T - b[None, :]).max(axis=1)
    worst = float(excess.max())
    lengths = np.linalg.norm(steps[1:] - steps[:-1], axis=1)
    if worst <= tol:
        return Check(
            "biped.reach",
            True,
            f"every step within reach (longest {float(lengths.max()):.6g} between feet)",
            name,
            float(lengths.max()),
        )
    k = int(np.flatnonzero(excess > tol)[0])
    return Check(
        "biped.reach",
        False,
        f"step {k + 1} at {_fmt(steps[k + 1])} is {float(lengths[k]):.6g} from step {k}, "
        f"{worst:.6g} beyond the reachable octagon of step_length {step_length:g} around its "
        f"nominal placement ({int(np.sum(excess > tol))} steps out of reach)",
        name,
        worst,
    )


def _workspace_check(name: str, steps: np.ndarray, lower, upper, tol: float) -> Check:
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    out = np.maximum(lo[None, :] - steps, steps - hi[None, :]).max(axis=1)
    k = int(np.argmax(out))
    worst = float(max(out[k], 0.0))
    if worst <= tol:
        return Check("biped.workspace", True, "every foot inside the workspace", name, worst)
    return Check(
        "biped.workspace",
        False,
        f"step {k} at {_fmt(steps[k])} is {worst:.6g} outside the workspace {_fmt(lo)}..{_fmt(hi)}",
        name,
        worst,
    )


def _collision_check(
    name: str,
    steps: np.ndarray,
    obstacles: Sequence[ConvexShape],
    labels: Sequence[str] | None,
    tol: float,
) -> Check:
    if not obstacles:
        return Check("biped.collision", True, "no obstacles", name)
    depth = np.column_stack(
        [
            ((o.b[None, :] - steps @ o.A.T) / np.linalg.norm(o.A, axis=1)).min(axis=1)
            for o in obstacles
        ]
    )
    worst = float(depth.max())
    if worst <= tol:
        return Check(
            "biped.collision",
            True,
            f"no foot inside an obstacle (least clearance {max(-worst, 0.0):.6g})",
            name,
            worst,
        )
    bad = depth > tol
    k = int(np.flatnonzero(bad.any(axis=1))[0])
    j = int(np.argmax(depth[k]))
    label = f"`{labels[j]}`" if labels is not None else str(j)
    return Check(
        "biped.collision",
        False,
        f"step {k} ({_side(k)}) at {_fmt(steps[k])} is {float(depth[k, j]):.6g} inside obstacle "
        f"{label} ({int(bad.any(axis=1).sum())} feet inside obstacles, deepest by {worst:.6g})",
        name,
        worst,
    )


def verify_footsteps(
    name: str,
    steps: np.ndarray,
    obstacles: Sequence[ConvexShape],
    lower,
    upper,
    step_length: float,
    e_lat,
    min_separation: float,
    stance_width: float,
    left=None,
    right=None,
    goal=None,
    tol: float = 1e-4,
    obstacle_names: Sequence[str] | None = None,
) -> list[Check]:
    """Checks of one biped's active contacts `steps` (n, 2) in walking order.

    A foot on an obstacle's boundary passes; one inside by more than `tol` fails. `left`,
    `right`, `goal` are checked where given (None: nothing to compare with); `obstacle_names` label the
    obstacles in the details.
    """
    s = np.asarray(steps, float)
    if s.ndim != 2 or s.shape[1] != 2 or len(s) < 2 or not np.isfinite(s).all():
        return [
            Check(
                "biped.steps",
                False,
                f"a plan needs at least the two starting feet as finite (n, 2) points, got "
                f"shape {s.shape}",
                name,
            )
        ]
    e = unit_lateral(e_lat)
    checks = [
        _start_check(name, s, left, right, tol),
        _alternation_check(name, s, e, float(min_separation), tol),
        _reach_check(name, s, e, float(step_length), float(stance_width), tol),
        _workspace_check(name, s, lower, upper, tol),
        _collision_check(name, s, obstacles, obstacle_names, tol),
    ]
    if goal is not None:
        g = np.asarray(goal, float)
        off = float(np.linalg.norm(s[-1] - g))
        ok = off <= tol
        detail = (
            f"terminal step {len(s) - 1} ({_side(len(s) - 1)}) at {_fmt(s[-1])}, goal {_fmt(g)}"
        )
        checks.append(
            Check(
                "biped.goal",
                ok,
                detail + ("" if ok else f": {off:.6g} apart (tol {tol:g})"),
                name,
                off,
            )
        )
    return checks

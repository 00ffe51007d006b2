"""Verify a planar arm's pivots against the mission's own geometry, not against the MIP.

The checks: base and target reached; every link's length against the mission's (within the
rotation relaxation's bound when the facets are known); the chain inside the workspace and clear
of every obstacle, decided exactly per link segment (the deepest point of a segment inside a
convex polygon is found on the segment's breakpoints, no sampling); the same collision test on the
chain projected onto exact rotations (each link's direction kept, its length made exact, from the
base outward), which is what a real arm with those joint angles would occupy; and each side
instruction by whether some point of the chain lies in the half-strip beyond that side of the
obstacle (an exact segment-against-box clip, touching within `tol` counts).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from m3pdsl.geometry.shapes import ConvexShape, side_strip
from m3pdsl.primitives.ik import length_ratio_bounds
from m3pdsl.verify.verdict import Check

SIDES = ("left", "right", "above", "below")


def _fmt(v) -> str:
    return "(" + ", ".join(f"{float(x):.6g}" for x in np.ravel(v)) + ")"


def segment_depth(p0, p1, shape: ConvexShape) -> tuple[float, np.ndarray]:
    """The deepest point of segment `p0 p1` inside `shape` and its depth
    `min_j (b_j - a_j . x) / |a_j|` (negative: the segment keeps out by at least that much along
    some face; for a convex polygon, > 0 exactly when the segment enters the interior).

    The depth along the segment is concave and piecewise linear in the parameter, so its maximum
    lies at an end or where two faces' lines cross."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    norms = np.linalg.norm(shape.A, axis=1)
    A, b = shape.A / norms[:, None], shape.b / norms
    d = p1 - p0
    slope = -(A @ d)
    icept = b - A @ p0
    ts = [0.0, 1.0]
    m = len(b)
    i, j = np.triu_indices(m, 1)
    ds = slope[i] - slope[j]
    ok = np.abs(ds) > 1e-15
    t = (icept[j[ok]] - icept[i[ok]]) / ds[ok]
    ts.extend(t[(t > 0.0) & (t < 1.0)].tolist())
    ts = np.asarray(ts)
    depth = (icept[None, :] + ts[:, None] * slope[None, :]).min(axis=1)
    k = int(np.argmax(depth))
    return float(depth[k]), p0 + ts[k] * d


def _clip_box(p0, p1, lo, hi) -> bool:
    """Whether segment `p0 p1` meets the closed box `[lo, hi]` (bounds may be infinite)."""
    t0, t1 = 0.0, 1.0
    d = p1 - p0
    for c in range(2):
        if abs(d[c]) < 1e-15:
            if p0[c] < lo[c] or p0[c] > hi[c]:
                return False
            continue
        a, b = (lo[c] - p0[c]) / d[c], (hi[c] - p0[c]) / d[c]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
        if t0 > t1:
            return False
    return True


def _named(obstacles) -> list[tuple[str, ConvexShape]]:
    if isinstance(obstacles, Mapping):
        return [(str(k), v) for k, v in obstacles.items()]
    return [(f"obstacle {i}", o) for i, o in enumerate(obstacles)]


def _chain_checks(
    name: str, P: np.ndarray, obstacles, lo, hi, tol: float, label: str, what: str
) -> list[Check]:
    """Workspace and collision checks of the chain `P`; `label` prefixes the check names."""
    out = []
    excess = np.maximum(lo - P, P - hi).max(axis=1)
    w = int(np.argmax(excess))
    if excess[w] <= tol:
        out.append(
            Check(f"{label}workspace", True, f"{what} stays inside the workspace", name, 0.0)
        )
    else:
        out.append(
            Check(
                f"{label}workspace",
                False,
                f"{what}: pivot {w} at {_fmt(P[w])} is {excess[w]:.6g} outside the workspace "
                f"[{_fmt(lo)}, {_fmt(hi)}]",
                name,
                float(excess[w]),
            )
        )
    for oname, shape in _named(obstacles):
        worst, where, link = -np.inf, None, -1
        hits = []
        for i in range(len(P) - 1):
            dep, x = segment_depth(P[i], P[i + 1], shape)
            if dep > tol:
                hits.append(i)
            if dep > worst:
                worst, where, link = dep, x, i
        if not hits:
            out.append(
                Check(
                    f"{label}collision",
                    True,
                    f"{what} clear of `{oname}` (clearance at least {-worst:.4g}, closest "
                    f"on link {link + 1})",
                    name,
                    float(-worst),
                )
            )
        else:
            others = f"; links entering it: {', '.join(str(i + 1) for i in hits)}"
            out.append(
                Check(
                    f"{label}collision",
                    False,
                    f"{what}: link {link + 1} enters `{oname}`, {worst:.6g} deep at "
                    f"{_fmt(where)} (tol {tol:g}){others}",
                    name,
                    float(worst),
                )
            )
    return out


def project_chain(pivots: np.ndarray, links: Sequence[float]) -> np.ndarray | None:
    """The chain with each link's direction kept and its length made exact, from `pivots[0]`
    outward; None if a link has no direction (zero length)."""
    P = np.asarray(pivots, float)
    d = np.diff(P, axis=0)
    n = np.linalg.norm(d, axis=1)
    if np.any(n <= 1e-12):
        return None
    steps = d / n[:, None] * np.asarray(links, float)[:, None]
    return np.vstack([P[:1], P[0] + np.cumsum(steps, axis=0)])


def verify_chain(
    name: str,
    pivots: np.ndarray,
    links: Sequence[float],
    obstacles: Sequence[ConvexShape] | Mapping[str, ConvexShape],
    workspace_lower,
    workspace_upper,
    base=None,
    target=None,
    facets: int | None = None,
    tol: float = 1e-4,
    sides: Sequence[tuple[ConvexShape, str]] = (),
) -> list[Check]:
    """Check one arm's solved `pivots` ((L+1, 2), base first) against the mission: `links`,
    `obstacles` (a list, or names to shapes), the workspace box, `base` and `target` where given,
    and `sides` as (obstacle, "left" | "right" | "above" | "below"). With `facets` the link
    lengths may deviate as the rotation relaxation allows; without, only by `tol`."""
    lengths = np.asarray(links, float).reshape(-1)
    P = np.asarray(pivots, float)
    L = lengths.size
    if P.shape != (L + 1, 2) or not np.all(np.isfinite(P)):
        return [
            Check(
                "pivots",
                False,
                f"expected {L + 1} finite planar pivots for {L} links, got shape {P.shape}"
                + ("" if np.all(np.isfinite(P)) else " with non-finite entries"),
                name,
            )
        ]
    lo, hi = np.asarray(workspace_lower, float), np.asarray(workspace_upper, float)
    out: list[Check] = []
    for what, want, got in (("base", base, P[0]), ("target", target, P[-1])):
        if want is None:
            continue
        off = float(np.linalg.norm(got - np.asarray(want, float)))
        ok = off <= tol
        detail = (
            f"{'base pivot' if what == 'base' else 'tip'} at {_fmt(got)}, {what} {_fmt(want)}, "
            f"{off:.3g} apart"
        )
        out.append(Check(what, ok, detail + ("" if ok else f" (tol {tol:g})"), name, off))

    real = np.linalg.norm(np.diff(P, axis=0), axis=1)
    ratio = real / lengths
    rel = np.abs(ratio - 1.0)
    k = int(np.argmax(rel))
    if facets is not None:
        rmin, rmax = length_ratio_bounds(facets)
        allowed = f"ratio within [{rmin:.6f}, {rmax:.6f}] ({facets} facets) + tol {tol:g}"
    else:
        rmin = rmax = 1.0
        allowed = f"ratio within 1 +- tol {tol:g}"
    bad = np.flatnonzero((ratio < rmin - tol) | (ratio > rmax + tol))
    if bad.size == 0:
        out.append(
            Check(
                "link_length",
                True,
                f"largest relative length error {rel[k]:.4%} on link {k + 1} "
                f"({real[k]:.6g} vs {lengths[k]:g}); {allowed}",
                name,
                float(rel[k]),
            )
        )
    else:
        i = int(bad[np.argmax(rel[bad])])
        out.append(
            Check(
                "link_length",
                False,
                f"link {i + 1} is {real[i]:.6g} long, the mission says {lengths[i]:g} "
                f"(ratio {ratio[i]:.6f}; {allowed}); {bad.size} of {L} links out of range",
                name,
                float(rel[i]),
            )
        )

    out += _chain_checks(name, P, obstacles, lo, hi, tol, "", "the chain")

    proj = project_chain(P, lengths)
    if proj is None:
        z = int(np.argmin(real))
        out.append(
            Check(
                "projection",
                False,
                f"link {z + 1} has zero length: no direction to project onto",
                name,
            )
        )
    else:
        tip = float(np.linalg.norm(proj[-1] - P[-1]))
        sub = _chain_checks(name, proj, obstacles, lo, hi, tol, "projected_", "projected chain")
        failed = [c for c in sub if not c.ok]
        detail = (
            f"exact link lengths move the tip by {tip:.4g} to {_fmt(proj[-1])}; "
            + ("projected chain is collision-free" if not failed else failed[0].detail)
            + (f" (and {len(failed) - 1} more)" if len(failed) > 1 else "")
        )
        out.append(Check("projection", not failed, detail, name, tip))

    for shape, side in sides:
        out.append(_side_check(name, P, shape, side, tol))
    return out


def _side_check(name: str, P: np.ndarray, shape: ConvexShape, side: str, tol: float) -> Check:
    olo, ohi = shape.bounds()
    label = f"{side} of the obstacle at [{_fmt(olo)}, {_fmt(ohi)}]"
    if side not in SIDES:
        return Check("side", False, f"{label}: unknown side, use one of {', '.join(SIDES)}", name)
    lo, hi = side_strip(shape, side)
    lo, hi = lo - tol, hi + tol
    links = [i + 1 for i in range(len(P) - 1) if _clip_box(P[i], P[i + 1], lo, hi)]
    if links:
        return Check(
            "side",
            True,
            f"{label}: links {', '.join(map(str, links))} reach the {side} strip",
            name,
            float(len(links)),
        )
    axis = 0 if side in ("left", "right") else 1
    strip = " x ".join(f"{'xy'[c]} in [{lo[c] + tol:g}, {hi[c] - tol:g}]" for c in range(2))
    return Check(
        "side",
        False,
        f"{label}: no point of the chain lies in the strip {strip} "
        f"({'xy'[axis]} of the pivots from {P[:, axis].min():.4g} to {P[:, axis].max():.4g})",
        name,
        0.0,
    )

"""Convex shapes as half-spaces: the one geometric kernel that checks, primitives and verify share.

A shape is `{x : A x <= b}`; boxes in any dimension, convex polygons in the plane. Containment,
overlap (a small LP-free separating-axis test for polygons and boxes) and distances are here so
that no stage re-derives them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EPS = 1e-9


@dataclass(frozen=True)
class ConvexShape:
    """`{x : A x <= b}` with its vertices where it is 2D (boxes in 3D keep only the corners)."""

    A: np.ndarray
    b: np.ndarray
    vertices: np.ndarray

    @property
    def dim(self) -> int:
        return self.A.shape[1]

    def contains(self, p, tol: float = 0.0) -> bool:
        """Inside or within `tol` of the boundary (a positive tol grows the shape)."""
        return bool(np.all(self.A @ np.asarray(p, float) <= self.b + tol))

    def contains_strictly(self, p, margin: float = 1e-9) -> bool:
        """Inside by more than `margin`: touching the boundary does not count."""
        return bool(np.all(self.A @ np.asarray(p, float) < self.b - margin))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)


def box(lower, upper) -> ConvexShape:
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    d = lo.size
    eye = np.eye(d)
    A = np.vstack([eye, -eye])
    b = np.concatenate([hi, -lo])
    if d == 2:
        verts = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    else:
        corners = np.array(np.meshgrid(*[[lo[i], hi[i]] for i in range(d)], indexing="ij"))
        verts = corners.reshape(d, -1).T
    return ConvexShape(A, b, verts)


def is_axis_box(shape: ConvexShape, tol: float = 1e-12) -> bool:
    """Whether the shape is an axis-aligned box: every half-space row is a signed unit vector,
    and each axis is bounded from both sides (a rectangle given as a polygon counts)."""
    A = np.asarray(shape.A, float)
    d = A.shape[1]
    norms = np.linalg.norm(A, axis=1)
    if np.any(norms <= 0):
        return False
    U = A / norms[:, None]
    axis = np.argmax(np.abs(U), axis=1)
    if np.any(np.abs(np.abs(U[np.arange(len(U)), axis]) - 1.0) > tol):
        return False
    sign = np.sign(U[np.arange(len(U)), axis])
    return all(
        np.any((axis == i) & (sign > 0)) and np.any((axis == i) & (sign < 0)) for i in range(d)
    )


def signed_area(vertices) -> float:
    v = np.asarray(vertices, float)
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def perimeter(shape: ConvexShape) -> float:
    """The length of a 2D shape's boundary."""
    v = np.asarray(shape.vertices, float)
    return float(np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=1).sum())


def polygon_problem(vertices) -> str | None:
    """Why these vertices are not a proper convex polygon, or None if they are.

    The tests run on the vertices divided by their largest magnitude (at least 1), so that no
    product of coordinates overflows, whatever finite coordinates come in.
    """
    v = np.asarray(vertices, float)
    n = len(v)
    if n < 3:
        return f"a polygon needs at least 3 vertices, got {n}"
    if not np.all(np.isfinite(v)):
        return "a vertex is not a finite number"
    v = v / max(1.0, float(np.abs(v).max()))
    edges = np.roll(v, -1, axis=0) - v
    lengths = np.linalg.norm(edges, axis=1)
    if np.any(lengths <= 1e-12):
        i = int(np.argmin(lengths))
        return f"vertices {i + 1} and {(i + 1) % n + 1} coincide"
    nxt = np.roll(edges, -1, axis=0)
    turn = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
    tol = 1e-12
    if np.any(turn > tol) and np.any(turn < -tol):
        area = signed_area(v)
        sign = np.sign(area) if abs(area) > tol else (np.sign(np.sum(np.sign(turn))) or 1.0)
        bad = int(np.nonzero(turn * sign < -tol)[0][0])
        return f"the polygon is not convex: it turns the other way at vertex {(bad + 1) % n + 1}"
    area = signed_area(v)
    if abs(area) <= tol:
        return "the vertices are collinear: the polygon has no area"
    total_turn = np.sum(np.abs(np.arctan2(turn, np.sum(edges * nxt, axis=1))))
    if total_turn > 2 * np.pi + 1e-6:
        return "the polygon is not simple: its edges wind around more than once"
    return None


def polygon(vertices) -> ConvexShape:
    """Half-spaces of a convex polygon given in either orientation."""
    v = np.asarray(vertices, float)
    if signed_area(v) < 0:
        v = v[::-1]
    edges = np.roll(v, -1, axis=0) - v
    normals = np.column_stack([edges[:, 1], -edges[:, 0]])
    norms = np.linalg.norm(normals, axis=1, keepdims=True)
    A = normals / norms
    b = np.einsum("ij,ij->i", A, v)
    return ConvexShape(A, b, v)


def overlap_depth(p: ConvexShape, q: ConvexShape) -> float:
    """Penetration along the best separating axis: > 0 means the interiors intersect."""
    axes = np.vstack([p.A, q.A])
    pp = p.vertices @ axes.T
    qq = q.vertices @ axes.T
    gaps = np.minimum(pp.max(axis=0) - qq.min(axis=0), qq.max(axis=0) - pp.min(axis=0))
    return float(gaps.min())


def distance_to_point(shape: ConvexShape, p) -> float:
    """Euclidean distance from a point to a 2D convex polygon (0 inside)."""
    x = np.asarray(p, float)
    if shape.contains(x):
        return 0.0
    v = shape.vertices
    w = np.roll(v, -1, axis=0)
    e = w - v
    t = np.clip(np.einsum("ij,ij->i", x - v, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
    closest = v + t[:, None] * e
    return float(np.min(np.linalg.norm(closest - x, axis=1)))


SIDES_2D = ("left", "right", "above", "below")


def side_strip(shape: ConvexShape, side: str) -> tuple[np.ndarray, np.ndarray]:
    """The half-strip beyond `side` of the shape's bounding box, as (lower, upper) corners."""
    if side not in SIDES_2D:
        raise ValueError(f"unknown side {side!r}; use one of {', '.join(SIDES_2D)}")
    olo, ohi = shape.bounds()
    lo, hi = olo.astype(float), ohi.astype(float)
    axis = 0 if side in ("left", "right") else 1
    if side in ("left", "below"):
        lo[axis], hi[axis] = -np.inf, olo[axis]
    else:
        lo[axis], hi[axis] = ohi[axis], np.inf
    return lo, hi

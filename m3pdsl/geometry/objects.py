"""Objects to grasp: candidate contacts on a planar convex object's boundary, and contact wrenches.

The paper's `build_finger_select_object` / `build_grasp_object` are :func:`shapes.polygon`;
`sample_finger_contact_candidates` (and the grasp's `get_object_surface_samples`) is
:func:`sample_boundary`. The planar wrench of a contact force is `(fx, fy, tau / r)` with the
torque taken about the object's area centroid and divided by its circumradius about that centroid
(:func:`wrench_frame`), so that force and torque of a unit normal force have comparable size.
Primitives (the MIP) and verify (the independent check) share these definitions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from m3pdsl.geometry.shapes import ConvexShape


@dataclass(frozen=True)
class Contacts:
    """Candidate contacts: `points` (N, 2) on the boundary, outward unit `normals` (N, 2), and
    `faces` (N,): the row of the shape's `A`/`b` (the face) each candidate lies on."""

    points: np.ndarray
    normals: np.ndarray
    faces: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def _edges(shape: ConvexShape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Counter-clockwise edges `(start, end, face row)` of a 2D shape."""
    if shape.dim != 2:
        raise ValueError(f"contacts are sampled on planar objects, got a {shape.dim}-D shape")
    v = np.asarray(shape.vertices, float)
    area = 0.5 * float(
        np.dot(v[:, 0], np.roll(v[:, 1], -1)) - np.dot(np.roll(v[:, 0], -1), v[:, 1])
    )
    if area < 0:
        v = v[::-1]
    w = np.roll(v, -1, axis=0)
    mid = 0.5 * (v + w)
    norms = np.linalg.norm(shape.A, axis=1)
    slack = np.abs(shape.b[None, :] - mid @ shape.A.T) / norms[None, :]
    return v, w, np.argmin(slack, axis=1)


def sample_boundary(shape: ConvexShape, resolution: float) -> Contacts:
    """Equidistant candidate contacts on every edge, corners excluded (their normal is ambiguous).

    An edge of length `L` gets `n = max(1, ceil(L / resolution) - 1)` points at `k L / (n + 1)`,
    `k = 1..n`: spacing at most `resolution` (for `L > resolution`) and at least one per edge.
    Deterministic: edges counter-clockwise from the shape's first vertex.
    """
    if not resolution > 0:
        raise ValueError(f"resolution must be positive, got {resolution!r}")
    start, end, faces = _edges(shape)
    normals = shape.A[faces] / np.linalg.norm(shape.A[faces], axis=1, keepdims=True)
    pts, nrm, fcs = [], [], []
    for s, e, f, n in zip(start, end, faces, normals, strict=True):
        length = float(np.linalg.norm(e - s))
        k = max(1, int(np.ceil(length / resolution - 1e-9)) - 1)
        t = np.arange(1, k + 1) / (k + 1)
        pts.append(s[None, :] + t[:, None] * (e - s)[None, :])
        nrm.append(np.repeat(n[None, :], k, axis=0))
        fcs.append(np.full(k, f, dtype=np.int64))
    return Contacts(np.vstack(pts), np.vstack(nrm), np.concatenate(fcs))


def wrench_frame(shape: ConvexShape) -> tuple[np.ndarray, float]:
    """`(centre, scale)`: the area centroid of a 2D shape and its circumradius about it."""
    v, w, _ = _edges(shape)
    cross = v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]
    area = 0.5 * cross.sum()
    centre = ((v + w) * cross[:, None]).sum(axis=0) / (6.0 * area)
    scale = float(np.linalg.norm(v - centre, axis=1).max())
    return centre, scale


def contact_wrenches(
    points: np.ndarray, normals: np.ndarray, friction: float, centre: np.ndarray, scale: float
) -> np.ndarray:
    """Primitive wrenches of the 2D friction pyramid, shape (N, 2, 3).

    Contact `i` pushes inward with the generators `-n_i +- mu t_i` (`t_i` is `n_i` turned by +90
    degrees); the wrench of a force `f` at `c` is `(f, (c - centre) x f / scale)`.
    """
    p = np.asarray(points, float)
    n = np.asarray(normals, float)
    t = np.column_stack([-n[:, 1], n[:, 0]])
    gens = np.stack([-n + friction * t, -n - friction * t], axis=1)
    r = (p - np.asarray(centre, float))[:, None, :]
    tau = (r[..., 0] * gens[..., 1] - r[..., 1] * gens[..., 0]) / scale
    return np.concatenate([gens, tau[..., None]], axis=2)

"""The paper's data formats: obstacle maps, spatial styles, and safe regions with Drake's accessors.

An obstacle map is ``{name: {"lb": ..., "ub": ..., "style": ...}}`` with bounds as ``[x, y]``,
``[[x], [y]]`` or numpy arrays of either shape (a ``"vertices"`` list instead gives a convex
polygon). A style is ``"none"``, a side (``"left"``, ``"right"``, ``"top"``/``"above"``,
``"bottom"``/``"below"``, ``"front"``, ``"back"``), ``"circle"`` (``"circle_ccw"``,
``"circle_cw"``), or a list of these.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from m3pdsl.geometry import shapes
from m3pdsl.geometry.regions import Ray, Region
from m3pdsl.handbook.session import HandbookError


class SafeRegion:
    """A convex safe region ``{x : A x <= b}`` with the accessors of Drake's ``HPolyhedron``
    (``A()``, ``b()``, ``ambient_dimension()``, ``PointInSet(x)``), as the paper's programs use."""

    __slots__ = ("region",)

    def __init__(self, region: Region) -> None:
        self.region = region

    def A(self) -> np.ndarray:
        return np.array(self.region.A, dtype=float)

    def b(self) -> np.ndarray:
        return np.array(self.region.b, dtype=float)

    def ambient_dimension(self) -> int:
        return self.region.dim

    def PointInSet(self, x: Any, tol: float = 1e-9) -> bool:
        return self.region.contains(np.asarray(x, float).reshape(-1), tol)

    def ChebyshevCenter(self) -> np.ndarray:
        return self.region.chebyshev_center()[0]

    @property
    def label(self) -> str:
        return self.region.label

    def __repr__(self) -> str:
        return f"SafeRegion({self.region.label!r}, {len(self.region.b)} faces)"


def as_region(obj: Any, k: int = 0) -> Region:
    """A :class:`Region` from a SafeRegion, a Region, a Drake HPolyhedron (anything with
    callable ``A()`` and ``b()``) or an ``(A, b)`` pair."""
    if isinstance(obj, SafeRegion):
        return obj.region
    if isinstance(obj, Region):
        return obj
    A = getattr(obj, "A", None)
    b = getattr(obj, "b", None)
    if callable(A) and callable(b):
        return Region(np.asarray(A(), float), np.asarray(b(), float).reshape(-1), f"program:{k}")
    if isinstance(obj, tuple | list) and len(obj) == 2:
        A, b = np.asarray(obj[0], float), np.asarray(obj[1], float).reshape(-1)
        if A.ndim == 2 and A.shape[0] == b.size:
            return Region(A, b, f"program:{k}")
    raise HandbookError(
        f"region {k} is a {type(obj).__name__}; expected a region from generate_iris_regions, "
        "a Drake HPolyhedron or an (A, b) pair"
    )


def as_regions(regions: Any) -> list[Region]:
    if isinstance(regions, SafeRegion | Region) or not hasattr(regions, "__iter__"):
        regions = [regions]
    out = [as_region(r, k) for k, r in enumerate(regions)]
    if not out:
        raise HandbookError("the list of safe regions is empty")
    return out


def vec(value: Any, what: str) -> np.ndarray:
    """A point as a flat float vector (``[x, y]``, ``[[x], [y]]``, numpy arrays)."""
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise HandbookError(f"{what} must be numbers like [x, y], got {value!r}") from None
    if a.size == 0 or not np.isfinite(a).all():
        raise HandbookError(f"{what} must be finite numbers like [x, y], got {value!r}")
    return a


def points(value: Any, what: str, dim: int | None = None) -> list[np.ndarray]:
    """One point or a list of points (each ``[x, y]`` or ``[[x], [y]]``), flattened."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is not None:
        if a.ndim == 1 or (a.ndim == 2 and a.shape[1] == 1 and (dim is None or a.shape[0] == dim)):
            return [vec(a, what)]
        if a.ndim in (2, 3):
            return [vec(p, f"{what}[{i}]") for i, p in enumerate(a)]
    if isinstance(value, list | tuple):
        return [vec(p, f"{what}[{i}]") for i, p in enumerate(value)]
    raise HandbookError(f"{what} must be a point or a list of points, got {value!r}")


@dataclass(frozen=True)
class ObstacleSpec:
    name: str
    shape: shapes.ConvexShape
    styles: tuple[tuple[str, str | None, str | None], ...]
    """(relation "pass" | "circle", side or None, direction or None) per style."""


_SIDES = {
    "left": "left",
    "right": "right",
    "top": "above",
    "above": "above",
    "up": "above",
    "over": "above",
    "upper": "above",
    "bottom": "below",
    "below": "below",
    "down": "below",
    "under": "below",
    "lower": "below",
    "front": "front",
    "back": "back",
}
_CIRCLES = {
    "circle": None,
    "around": None,
    "circle_around": None,
    "circle_ccw": "ccw",
    "ccw": "ccw",
    "counterclockwise": "ccw",
    "circle_cw": "cw",
    "cw": "cw",
    "clockwise": "cw",
}
_NONE = {"none", "", "no", "free", "null"}


def parse_style(value: Any, obstacle: str) -> tuple[tuple[str, str | None, str | None], ...]:
    """The styles one obstacle map entry asks for."""
    if value is None:
        return ()
    if isinstance(value, list | tuple):
        return tuple(s for v in value for s in parse_style(v, obstacle))
    if not isinstance(value, str):
        raise HandbookError(f"obstacle {obstacle!r}: style must be a string, got {value!r}")
    key = value.strip().lower().replace("-", "_").replace(" ", "_")
    for prefix in ("pass_", "from_", "on_", "fly_"):
        if key.startswith(prefix) and key[len(prefix) :] in _SIDES:
            key = key[len(prefix) :]
    if key.endswith("_side") and key[:-5] in _SIDES:
        key = key[:-5]
    if key in _NONE:
        return ()
    if key in _SIDES:
        return (("pass", _SIDES[key], None),)
    if key in _CIRCLES:
        return (("circle", None, _CIRCLES[key]),)
    known = sorted({*_SIDES, "circle", "circle_ccw", "circle_cw", "none"})
    raise HandbookError(
        f"obstacle {obstacle!r}: unknown style {value!r}; use one of {', '.join(known)}"
    )


def parse_obstacle_map(obstacle_map: Any, dim: int) -> list[ObstacleSpec]:
    if obstacle_map is None:
        return []
    if not isinstance(obstacle_map, Mapping):
        raise HandbookError(
            "obstacle_map must be a dict {name: {'lb': [...], 'ub': [...], 'style': ...}}, "
            f"got {type(obstacle_map).__name__}"
        )
    out = []
    for name, spec in obstacle_map.items():
        if not isinstance(spec, Mapping):
            raise HandbookError(f"obstacle {name!r}: expected a dict with 'lb' and 'ub'")
        if "vertices" in spec:
            v = np.asarray(spec["vertices"], float)
            why = shapes.polygon_problem(v)
            if why:
                raise HandbookError(f"obstacle {name!r}: {why}")
            shape = shapes.polygon(v)
        else:
            if "lb" not in spec or "ub" not in spec:
                raise HandbookError(f"obstacle {name!r}: needs 'lb' and 'ub' (or 'vertices')")
            lb, ub = vec(spec["lb"], f"obstacle {name!r} lb"), vec(spec["ub"], f"{name!r} ub")
            if lb.size != dim or ub.size != dim:
                raise HandbookError(
                    f"obstacle {name!r}: bounds have {lb.size} and {ub.size} coordinates, the "
                    f"workspace {dim}"
                )
            if np.any(ub <= lb):
                raise HandbookError(
                    f"obstacle {name!r}: ub {ub.tolist()} not above lb {lb.tolist()}"
                )
            shape = shapes.box(lb, ub)
        out.append(ObstacleSpec(str(name), shape, parse_style(spec.get("style"), str(name))))
    return out


@dataclass
class SpatialStyle:
    """One spatial instruction of the obstacle map and, once :func:`augment_iris_regions` has
    run, the regions that encode it: for a pass the side box ``main`` and its ``ends`` (each
    the indices of the pieces it became; None, with the reason in ``refused``, where the box
    finds no room) and in 2D the ``strip`` an arm's chain must reach (``ik.side_strip_box``)
    and, where the regions were cut at it, the ``ray`` a UAV's pass is counted on
    (``geometry.regions.side_ray``) with the regions that touch it from either ``sides`` of its
    line (``ray_sides``: below, above); for a circle the ``quadrant`` of every region."""

    obstacle: str
    relation: str
    side: str | None = None
    direction: str | None = None
    times: int = 1
    main: tuple[int, ...] | None = None
    ends: tuple[tuple[int, ...], tuple[int, ...]] | None = None
    quadrant: np.ndarray | None = None
    num_regions: int | None = None
    strip: tuple[np.ndarray, np.ndarray] | None = None
    refused: str | None = None
    ray: Ray | None = None
    sides: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def augmented(self) -> bool:
        return self.num_regions is not None

    def __repr__(self) -> str:
        what = self.side if self.relation == "pass" else f"circle{self.direction or ''}"
        where = f", regions {list(self.main)}" if self.main else ""
        return f"SpatialStyle({self.obstacle!r}, {what}{where})"


class SpatialStyles(list):
    """The spatial instructions of an obstacle map (a list of :class:`SpatialStyle`)."""


def styles_of(specs: list[ObstacleSpec]) -> SpatialStyles:
    return SpatialStyles(
        SpatialStyle(o.name, rel, side, direction)
        for o in specs
        for rel, side, direction in o.styles
    )

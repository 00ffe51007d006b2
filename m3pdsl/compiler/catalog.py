"""What each modality and settings block takes: parameters with types and ranges, point quantities.

One table drives the checker, the formatter's ordering and the documentation; adding a parameter
means adding a row here and using it in the lowering.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Kind(StrEnum):
    POINT = "point"  # (x, y[, z]) or a reference to a point quantity
    INT = "int"
    FLOAT = "float"
    FLOATS = "floats"  # [a, b, ...]
    OBJECT = "object"  # the name of a declared `object`
    WORD = "word"  # one of `words`


KIND_TEXT = {
    Kind.POINT: "a point `(x, y)` or a reference like `drone.goal`",
    Kind.INT: "an integer",
    Kind.FLOAT: "a number",
    Kind.FLOATS: "a list of numbers `[a, b, ...]`",
    Kind.OBJECT: "the name of an object",
    Kind.WORD: "one of the listed words",
}


@dataclass(frozen=True)
class ParamSpec:
    key: str
    kind: Kind
    doc: str
    required: bool = False
    minimum: float | None = None
    strict: bool = False  # minimum excluded
    words: tuple[str, ...] = ()
    field: str | None = None  # IR field name when it differs from the key

    @property
    def ir_field(self) -> str:
        return self.field or self.key

    def range_text(self) -> str:
        if self.minimum is None:
            return ""
        return f"{'>' if self.strict else '>='} {self.minimum:g}"


def _p(key, kind, doc, **kw) -> ParamSpec:
    return ParamSpec(key, kind, doc, **kw)


_POINT_UAV = (
    _p("start", Kind.POINT, "where the flight begins"),
    _p("goal", Kind.POINT, "where the flight ends"),
)

MODALITY_PARAMS: dict[str, tuple[ParamSpec, ...]] = {
    "uav": (
        *_POINT_UAV,
        _p("segments", Kind.INT, "number of cubic Bezier segments", minimum=1),
    ),
    "arm": (
        _p(
            "links",
            Kind.FLOATS,
            "link lengths from base to tip",
            required=True,
            minimum=0,
            strict=True,
        ),
        _p("base", Kind.POINT, "the first joint"),
        _p("target", Kind.POINT, "where the tip must be"),
        _p("facets", Kind.INT, "facets of the piecewise-linear SO(2) relaxation", minimum=4),
        _p("samples", Kind.INT, "collision samples per link", minimum=0),
    ),
    "biped": (
        _p("left", Kind.POINT, "starting left foot"),
        _p("right", Kind.POINT, "starting right foot"),
        _p("goal", Kind.POINT, "where the walk ends"),
        _p(
            "steps",
            Kind.INT,
            "maximum number of footsteps, the two starting feet included",
            minimum=3,
        ),
        _p("step_length", Kind.FLOAT, "longest step", minimum=0, strict=True),
    ),
    "fingers": (
        _p("object", Kind.OBJECT, "the object to grasp", required=True),
        _p("count", Kind.INT, "number of fingers", required=True, minimum=2),
        _p("friction", Kind.FLOAT, "Coulomb friction coefficient", required=True, minimum=0),
        _p(
            "resolution",
            Kind.FLOAT,
            "spacing of candidate contacts on the boundary",
            minimum=0,
            strict=True,
        ),
    ),
    "gripper": (
        _p("object", Kind.OBJECT, "the object to grasp", required=True),
        _p(
            "links",
            Kind.FLOATS,
            "link lengths from base to tip",
            required=True,
            minimum=0,
            strict=True,
        ),
        _p("base", Kind.POINT, "the first joint"),
        _p("friction", Kind.FLOAT, "Coulomb friction coefficient", required=True, minimum=0),
        _p("count", Kind.INT, "number of contacts", minimum=2),
        _p("facets", Kind.INT, "facets of the piecewise-linear SO(2) relaxation", minimum=4),
        _p("samples", Kind.INT, "collision samples per link", minimum=0),
        _p(
            "resolution",
            Kind.FLOAT,
            "spacing of candidate contacts on the boundary",
            minimum=0,
            strict=True,
        ),
    ),
}

# Point quantities of each modality that couplings and distance bounds may name. Those that are
# also parameters must end up determined (given, or coupled); the others are solver outputs.
QUANTITIES: dict[str, tuple[str, ...]] = {
    "uav": ("start", "goal"),
    "arm": ("base", "target"),
    "biped": ("left", "right", "goal"),
    "fingers": ("contact",),
    "gripper": ("base", "contact"),
}

REQUIRED_POINTS: dict[str, tuple[str, ...]] = {
    "uav": ("start", "goal"),
    "arm": ("base", "target"),
    "biped": ("left", "right", "goal"),
    "fingers": (),
    "gripper": ("base",),
}


# Modalities that move through the workspace and so can take spatial instructions.
STYLED = frozenset({"uav", "arm", "gripper"})
PLANAR = frozenset({"arm", "biped", "fingers", "gripper"})

# A `contact` is where a tip holds the object: it may only be coupled to an arm's target or a
# shared point.
CONTACT_PARTNERS = frozenset({("arm", "target")})

SETTINGS_PARAMS: dict[str, tuple[ParamSpec, ...]] = {
    "discretize": (
        _p("regions", Kind.INT, "number of convex safe regions", minimum=1),
        _p("big_m", Kind.FLOAT, "big-M constant of region membership", minimum=0, strict=True),
        _p(
            "side_width",
            Kind.FLOAT,
            "width of the side boxes of spatial styles",
            minimum=0,
            strict=True,
        ),
        _p("membership", Kind.WORD, "region membership formulation", words=("bigm", "hull")),
        _p("seed", Kind.INT, "seed of region sampling", minimum=0),
        _p(
            "refine",
            Kind.WORD,
            "raise what the mission leaves open when no plan is found at first",
            words=("auto", "off"),
        ),
    ),
    "solve": (
        _p("backend", Kind.WORD, "modelling layer", words=("cvxpy", "pyomo", "direct")),
        _p(
            "solver",
            Kind.WORD,
            "MIP solver",
            words=("highs", "scip", "gurobi", "cbc", "glpk", "cplex", "mosek", "xpress", "copt"),
        ),
        _p(
            "time_limit",
            Kind.FLOAT,
            "seconds (default 60), or `none` for no limit",
            minimum=0,
            strict=True,
            words=("none",),
        ),
        _p("gap", Kind.FLOAT, "relative MIP gap", minimum=0),
        _p("threads", Kind.INT, "solver threads", minimum=1),
        _p(
            "strategy",
            Kind.WORD,
            "auto, route, gcs, joint or sequential solve",
            words=("auto", "route", "gcs", "joint", "sequential"),
        ),
    ),
}

# Objective measures: which modalities they apply to and the sense they naturally go in.
MEASURES: dict[str, tuple[frozenset[str], str, str]] = {
    "smoothness": (frozenset({"uav"}), "minimize", "integrated squared jerk"),
    "smoothness_l1": (frozenset({"uav"}), "minimize", "integrated absolute jerk"),
    "length": (
        frozenset({"uav", "biped"}),
        "minimize",
        "path length (sum of squared control steps / step lengths)",
    ),
    "length_l1": (frozenset({"uav"}), "minimize", "L1 path length"),
    "steps": (frozenset({"biped"}), "minimize", "number of footsteps"),
    "goal_error": (frozenset({"biped"}), "minimize", "L1 distance of the last step to the goal"),
    "deviation": (frozenset({"biped"}), "minimize", "L1 deviation from the nominal lane"),
    "robustness": (frozenset({"fingers", "gripper"}), "maximize", "inscribed wrench-space radius"),
}

SIDES_2D = ("left", "right", "above", "below")
SIDES_3D = ("left", "right", "front", "back", "above", "below")

"""What each modality and settings block takes: parameters with types and ranges, point quantities.

One table drives the checker, the formatter's ordering and the documentation; adding a parameter
means adding a row here and using it in the lowering. The limits at the end say how large a value
or a mission may be, and why; the checker names the reason in its diagnostic (E306-E310).
"""

from __future__ import annotations

import math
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
    maximum: float | None = None  # included
    why: str = ""  # what goes wrong above `maximum`, said in the diagnostic
    length: bool = False  # a length in workspace units: at most COORDINATE_LIMIT, not too fine

    @property
    def ir_field(self) -> str:
        return self.field or self.key

    def range_text(self) -> str:
        if self.minimum is None:
            return ""
        return f"{'>' if self.strict else '>='} {self.minimum:g}"


def _p(key, kind, doc, **kw) -> ParamSpec:
    return ParamSpec(key, kind, doc, **kw)


# Why the values that have a hard maximum have it (counts that only make the model larger are
# bounded by the model-size estimate instead, `MAX_MODEL_ROWS`).
_FACETS_WHY = (
    "at 1024 facets the relaxation's rotation error (1 - cos(pi/1024), about 5e-6) is already "
    "below the solvers' tolerance: more facets only make the model larger"
)
_FRICTION_WHY = (
    "a friction cone with coefficient 1000 is within 0.06 degrees of a half-plane; larger "
    "values only make the cone's rows ill-conditioned"
)
_BIG_M_WHY = (
    "the solvers take a binary within 1e-6 of 0 or 1 as integral, so with a big-M over 1e6 a "
    "row that should be switched off by a whole unit is not; leave `big_m` out for a tight M "
    "per row"
)
_SEED_WHY = "IRIS takes its random seed as a C++ `int`"
_REGIONS_WHY = (
    "each region is one IRIS computation against every obstacle (200 of them already take "
    "about 30 s here)"
)
_TIME_WHY = "that is over 11 days; write `time_limit none` for no limit"
_GAP_WHY = "a relative gap of 1 already accepts any solution found"
_THREADS_WHY = "the solvers' thread pools are far smaller"

_POINT_UAV = (
    _p("start", Kind.POINT, "where the flight begins"),
    _p("goal", Kind.POINT, "where the flight ends"),
)

_LINKS = _p(
    "links",
    Kind.FLOATS,
    "link lengths from base to tip",
    required=True,
    minimum=0,
    strict=True,
    length=True,
)
_FACETS = _p(
    "facets",
    Kind.INT,
    "facets of the piecewise-linear SO(2) relaxation",
    minimum=4,
    maximum=1024,
    why=_FACETS_WHY,
)
_SAMPLES = _p("samples", Kind.INT, "collision samples per link", minimum=0)
_FRICTION = _p(
    "friction",
    Kind.FLOAT,
    "Coulomb friction coefficient",
    required=True,
    minimum=0,
    maximum=1e3,
    why=_FRICTION_WHY,
)
_RESOLUTION = _p(
    "resolution",
    Kind.FLOAT,
    "spacing of candidate contacts on the boundary",
    minimum=0,
    strict=True,
    length=True,
)

MODALITY_PARAMS: dict[str, tuple[ParamSpec, ...]] = {
    "uav": (
        *_POINT_UAV,
        _p("segments", Kind.INT, "number of cubic Bezier segments", minimum=1),
    ),
    "arm": (
        _LINKS,
        _p("base", Kind.POINT, "the first joint"),
        _p("target", Kind.POINT, "where the tip must be"),
        _FACETS,
        _SAMPLES,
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
        _p("step_length", Kind.FLOAT, "longest step", minimum=0, strict=True, length=True),
    ),
    "fingers": (
        _p("object", Kind.OBJECT, "the object to grasp", required=True),
        _p("count", Kind.INT, "number of fingers", required=True, minimum=2),
        _FRICTION,
        _RESOLUTION,
    ),
    "gripper": (
        _p("object", Kind.OBJECT, "the object to grasp", required=True),
        _LINKS,
        _p("base", Kind.POINT, "the first joint"),
        _FRICTION,
        _p("count", Kind.INT, "number of contacts", minimum=2),
        _FACETS,
        _SAMPLES,
        _RESOLUTION,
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
        _p(
            "regions",
            Kind.INT,
            "number of convex safe regions",
            minimum=1,
            maximum=1000,
            why=_REGIONS_WHY,
        ),
        _p(
            "big_m",
            Kind.FLOAT,
            "big-M constant of region membership",
            minimum=0,
            strict=True,
            maximum=1e6,
            why=_BIG_M_WHY,
        ),
        _p(
            "side_width",
            Kind.FLOAT,
            "width of the side boxes of spatial styles",
            minimum=0,
            strict=True,
            length=True,
        ),
        _p("membership", Kind.WORD, "region membership formulation", words=("bigm", "hull")),
        _p(
            "seed",
            Kind.INT,
            "seed of region sampling",
            minimum=0,
            maximum=2**31 - 1,
            why=_SEED_WHY,
        ),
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
            maximum=1e6,
            why=_TIME_WHY,
        ),
        _p("gap", Kind.FLOAT, "relative MIP gap", minimum=0, maximum=1, why=_GAP_WHY),
        _p(
            "threads",
            Kind.INT,
            "solver threads",
            minimum=1,
            maximum=256,
            why=_THREADS_WHY,
        ),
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


# ---------------------------------------------------------------------------------------------
# Limits: how large a mission may be, so that every value reaches the solver as a number it can
# use and the model fits one solve on this kind of machine. Each comes with its reason.

# Text the front end reads (E310): 1 Mi characters is a hundred times the largest mission of the
# corpus and the bench; tokens bound the parser's work (Lark takes about 30 us a token here).
MAX_SOURCE_CHARS = 1 << 20
MAX_TOKENS = 100_000

# Coordinates and lengths (E309): squares and products of coordinates stay far from float
# overflow, and the solvers' absolute tolerances (about 1e-6) stay meaningful.
COORDINATE_LIMIT = 1e6
# Lengths (E307): a side box, a contact spacing, a link or a step shorter than this share of the
# workspace (and than MIN_LENGTH) is below what the solvers' tolerance (about 1e-6 absolute,
# 1e-9 on the binaries) can tell apart from nothing.
MIN_LENGTH_SHARE = 1e-4
MIN_LENGTH = 1e-4
MIN_WORKSPACE_WIDTH = 1e-2  # an interval narrower than this leaves no room above the tolerances

# Objective weights (E306): a weight over 1e6 times another drowns it below the solver's
# relative tolerance.
MAX_WEIGHT = 1e6
TIMES_LIMIT = 100  # `times N` (E306): each repetition needs 3 to 5 more segments and crossings
TIMES_WHY = "each repetition needs 3 to 5 more segments and its own crossing binaries"

# Declarations (E308): the checker compares each point with every obstacle, the lowering makes
# two safe regions per obstacle; beyond these counts a mission is generated, not written.
MAX_OBSTACLES = 1000
MAX_OBJECTS = 100
MAX_AGENTS = 64
MAX_POINTS = 256
MAX_RELATIONS = 1000  # couplings and distance bounds together
MAX_STYLES = 200  # spatial instructions of one agent, `then` chains counted style by style
MAX_POLYGON_VERTICES = 256
MAX_LINKS = 32

# The model (E308). Measured here: a 2D UAV mission lowered to 97k rows peaks at 300 MB with the
# direct backend, 350 MB with CVXPY and 555 MB with Pyomo, about 4.5 KiB a row beyond the 130 MB
# the process starts with. One solve may take 2 GiB (the bench's and the scorers' workers run
# several side by side), so a model may have 2 GiB / 4.5 KiB, about 450k rows.
MODEL_MEMORY_BYTES = 2 << 30
BYTES_PER_ROW = 4608
MAX_MODEL_ROWS = MODEL_MEMORY_BYTES // BYTES_PER_ROW
# Rows of the lowering per unit, measured on the corpus (the estimate is 0.6 to 2.5 times the
# rows the lowering builds for every corpus mission):
ROWS_PER_SEGMENT_REGION = {2: 12, 3: 16}  # a UAV segment's membership in each safe region
REGIONS_PER_STYLE = {"pass": 4, "circle": 8}  # the lowering splits regions at side boxes, rings
ROWS_PER_SAMPLE_REGION = 8  # an arm link's collision sample in each region
ROWS_PER_FACET = 4  # an arm link's rotation facet
ROWS_PER_STEP_REGION = 6  # a footstep's membership in each region
ROWS_PER_CANDIDATE = 20  # a candidate contact's wrench rows, plus 2 per finger
# Safe regions (E308): IRIS (used where an obstacle is not a box, a `regions` count is given, or a
# gripper's chain needs its own regions) grows one region against every obstacle, about 0.5 ms a
# region and obstacle here (200 polygons, 404 regions asked: 28 s). The regions may take twice
# the default time limit; a box world with no `regions` gets an exact cover instead (3,000 boxes
# in about a second).
IRIS_SECONDS_PER_PAIR = 5e-4
MAX_REGION_SECONDS = 120.0
# the defaults the lowering takes where the mission is silent (`compiler.lower`)
DEFAULT_COUNT = 2  # a gripper's contacts
DEFAULT_SAMPLES = 4
DEFAULT_FACETS = 16
DEFAULT_CONTACTS = 16  # `lower.RESOLUTION_SHARE`: the default spacing is 1/16 of the perimeter


def default_region_count(obstacles: int, objects: int) -> int:
    """The safe regions the lowering asks for when the mission gives no `regions` (as
    `lower.region_count`): two per obstacle or object, and four more."""
    return max(4, 2 * (obstacles + objects) + 4)


def default_segment_count(styles: list[tuple[str, int]]) -> int:
    """The UAV segments the lowering takes when the mission gives none (as
    `lower.default_segments`): 6, and 3 per pass and 5 per circle, each `times` times."""
    return 6 + sum(3 * t if kind == "pass" else 5 * t for kind, t in styles)


def default_step_count(far: float, step_length: float) -> int:
    """The footsteps the lowering takes when the mission gives none (`lower`'s walk): room for
    a sideways walk over `far` and two spare."""
    return 4 + 2 * math.ceil(min(far / step_length, 1e15))

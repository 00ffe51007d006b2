"""The typed intermediate representation of a mission (pydantic; JSON in and out, a JSON Schema).

The IR is the checked mission: names resolved, values typed, nothing invented. Where the writer
left a discretization choice open the field is None and the compiler's lowering picks it. A
quantity given inside an agent block as a reference (`goal handoff`) stays there as a `Ref`; top
level couplings (`arm.base = drone.goal`) stay in `couplings`. Lowering treats both alike.

The models hold what mission text can write, so that every valid IR prints as text that parses
back to it (`compiler.printer`): names are identifiers and not the keywords of their place,
numbers are finite, integers are within what a number in the text holds exactly, vectors and
lists that the grammar cannot write empty are not empty. Ranges (how many segments, how large a
big-M) are the checker's, which an IR document goes through as text does
(`compiler.frontend.run_front_end_ir`).
"""

from __future__ import annotations

import re
from enum import StrEnum
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from m3pdsl.grammar.parser import RESERVED_FOR_AGENTS_AND_POINTS, RESERVED_FOR_OBSTACLES

IR_VERSION = 1

# an integer that a number in mission text holds exactly (it is read as a double)
INT_LIMIT = 2**53
Integer = Annotated[int, Field(ge=-INT_LIMIT, le=INT_LIMIT)]
Vector = Annotated[list[float], Field(min_length=1)]

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def _name(value: str) -> str:
    if not _NAME.match(value):
        raise ValueError(
            f"{value!r} is not a name: use letters, digits and `_`, not starting with a digit"
        )
    return value


def _reserved(words: tuple[str, ...]):
    def check(value: str) -> str:
        if value in words:
            raise ValueError(
                f"{value!r} is a keyword of the mission language and cannot be this name"
            )
        return value

    return AfterValidator(check)


Name = Annotated[str, AfterValidator(_name)]
AgentOrPointName = Annotated[Name, _reserved(RESERVED_FOR_AGENTS_AND_POINTS)]
ObstacleName = Annotated[Name, _reserved(RESERVED_FOR_OBSTACLES)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Workspace(_Model):
    lower: Vector
    upper: Vector

    @model_validator(mode="after")
    def _same_length(self) -> Workspace:
        if len(self.lower) != len(self.upper):
            raise ValueError(
                f"`lower` has {len(self.lower)} coordinates and `upper` {len(self.upper)}: "
                "give one interval per axis"
            )
        return self

    @property
    def dim(self) -> int:
        return len(self.lower)


class Box(_Model):
    kind: Literal["box"] = "box"
    lower: Vector
    upper: Vector


class Polygon(_Model):
    """A convex polygon (2D), vertices in the order written."""

    kind: Literal["polygon"] = "polygon"
    vertices: Annotated[list[Vector], Field(min_length=1)]


Shape = Annotated[Box | Polygon, Field(discriminator="kind")]


class Obstacle(_Model):
    name: ObstacleName
    shape: Shape


class GraspObject(_Model):
    name: Name
    shape: Shape


class Ref(_Model):
    """A shared point (`quantity` None) or an agent's point quantity (`drone.goal`)."""

    name: AgentOrPointName
    quantity: Name | None = None

    def __str__(self) -> str:
        return self.name if self.quantity is None else f"{self.name}.{self.quantity}"


PointSpec = Vector | Ref


class Side(StrEnum):
    LEFT = "left"
    RIGHT = "right"
    ABOVE = "above"
    BELOW = "below"
    FRONT = "front"
    BACK = "back"


class Style(_Model):
    """One spatial instruction: pass an obstacle on a side, or circle it, `times` times."""

    kind: Literal["pass", "circle"]
    obstacle: ObstacleName
    side: Side | None = None
    times: Integer = 1
    direction: Literal["cw", "ccw"] | None = None

    @model_validator(mode="after")
    def _fields_of_kind(self) -> Style:
        if self.kind == "pass" and (self.side is None or self.direction is not None):
            raise ValueError("a `pass` style has a `side` and no `direction`")
        if self.kind == "circle" and self.side is not None:
            raise ValueError("a `circle` style has no `side`")
        return self


class Instruction(_Model):
    """Styles in the order they must happen (`a then b`); a single style has no order."""

    sequence: Annotated[list[Style], Field(min_length=1)]


class UavAgent(_Model):
    modality: Literal["uav"] = "uav"
    name: AgentOrPointName
    start: PointSpec | None = None
    goal: PointSpec | None = None
    segments: Integer | None = None
    instructions: list[Instruction] = []


class ArmAgent(_Model):
    """A planar articulated chain from `base` whose tip reaches `target`."""

    modality: Literal["arm"] = "arm"
    name: AgentOrPointName
    links: list[float]
    base: PointSpec | None = None
    target: PointSpec | None = None
    facets: Integer | None = None
    samples: Integer | None = None
    instructions: list[Instruction] = []


class BipedAgent(_Model):
    modality: Literal["biped"] = "biped"
    name: AgentOrPointName
    left: PointSpec | None = None
    right: PointSpec | None = None
    goal: PointSpec | None = None
    steps: Integer | None = None
    step_length: float | None = None


class FingersAgent(_Model):
    """Contact selection on an object: `count` fingers, friction `friction`, no kinematics."""

    modality: Literal["fingers"] = "fingers"
    name: AgentOrPointName
    object: Name
    count: Integer
    friction: float
    resolution: float | None = None


class GripperAgent(_Model):
    """The paper's grasp: an arm chain from `base` whose tip holds contacts it selects on `object`."""

    modality: Literal["gripper"] = "gripper"
    name: AgentOrPointName
    object: Name
    links: list[float]
    base: PointSpec | None = None
    friction: float
    count: Integer | None = None
    facets: Integer | None = None
    samples: Integer | None = None
    resolution: float | None = None
    instructions: list[Instruction] = []


Agent = Annotated[
    UavAgent | ArmAgent | BipedAgent | FingersAgent | GripperAgent,
    Field(discriminator="modality"),
]


class SharedPoint(_Model):
    """A named point: fixed at `position`, or free (None) and chosen by the solver in free space."""

    name: AgentOrPointName
    position: Vector | None = None


class Coupling(_Model):
    lhs: Ref
    rhs: Ref | Vector


class DistanceBound(_Model):
    a: Ref | Vector
    b: Ref | Vector
    sense: Literal["<=", ">="]
    bound: float


class Measure(StrEnum):
    SMOOTHNESS = "smoothness"
    SMOOTHNESS_L1 = "smoothness_l1"
    LENGTH = "length"
    LENGTH_L1 = "length_l1"
    STEPS = "steps"
    GOAL_ERROR = "goal_error"
    DEVIATION = "deviation"
    ROBUSTNESS = "robustness"


class Term(_Model):
    weight: float = 1.0
    measure: Measure
    agents: Annotated[list[AgentOrPointName], Field(min_length=1)]


class Objective(_Model):
    sense: Literal["minimize", "maximize", "satisfy"]
    terms: list[Term] = []

    @model_validator(mode="after")
    def _terms_of_sense(self) -> Objective:
        # `minimize` with no terms is allowed here (the lowering's default objective of a
        # mission with only arms is one); it means `satisfy`, which is how it prints
        if self.sense == "satisfy" and self.terms:
            raise ValueError("`satisfy` has no terms")
        return self


class Discretization(_Model):
    regions: Integer | None = None
    big_m: float | None = None
    side_width: float | None = None
    membership: Literal["bigm", "hull"] | None = None
    seed: Integer | None = None
    # "auto" (the default): when the MIP has no solution, the compiler raises what the mission
    # left open (segments, regions, facets, resolution, side width, steps) and solves again
    refine: Literal["auto", "off"] | None = None


Backend = Literal["cvxpy", "pyomo", "direct"]
SolverName = Literal["highs", "scip", "gurobi", "cbc", "glpk", "cplex", "mosek", "xpress", "copt"]


class SolveSettings(_Model):
    backend: Backend | None = None
    solver: SolverName | None = None
    # seconds; None: the default (`pipeline.DEFAULT_TIME_LIMIT`); "none": no limit
    time_limit: float | Literal["none"] | None = None
    gap: float | None = None
    threads: Integer | None = None
    strategy: Literal["auto", "route", "gcs", "joint", "sequential"] | None = None


class Mission(_Model):
    version: Literal[1] = IR_VERSION
    workspace: Workspace
    obstacles: list[Obstacle] = []
    objects: list[GraspObject] = []
    agents: list[Agent] = []
    points: list[SharedPoint] = []
    couplings: list[Coupling] = []
    distances: list[DistanceBound] = []
    objective: Objective | None = None
    discretization: Discretization | None = None
    solve: SolveSettings | None = None

    def agent(self, name: str) -> UavAgent | ArmAgent | BipedAgent | FingersAgent | GripperAgent:
        for a in self.agents:
            if a.name == name:
                return a
        known = ", ".join(a.name for a in self.agents) or "none"
        raise KeyError(f"no agent {name!r} in this mission (agents: {known})")


def json_schema() -> dict:
    return Mission.model_json_schema()

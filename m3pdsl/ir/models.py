"""The typed intermediate representation of a mission (pydantic; JSON in and out, a JSON Schema).

The IR is the checked mission: names resolved, values typed, nothing invented. Where the writer
left a discretization choice open the field is None and the compiler's lowering picks it. A
quantity given inside an agent block as a reference (`goal handoff`) stays there as a `Ref`; top
level couplings (`arm.base = drone.goal`) stay in `couplings`. Lowering treats both alike.
"""

from __future__ import annotations

import re
from enum import StrEnum
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from m3pdsl.grammar.parser import RESERVED_FOR_AGENTS_AND_POINTS, RESERVED_FOR_OBSTACLES

IR_VERSION = 1

Vector = list[float]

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
    model_config = ConfigDict(extra="forbid")


class Workspace(_Model):
    lower: Vector
    upper: Vector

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
    vertices: list[Vector]


Shape = Annotated[Box | Polygon, Field(discriminator="kind")]


class Obstacle(_Model):
    name: ObstacleName
    shape: Shape


class GraspObject(_Model):
    name: Name
    shape: Shape


class Ref(_Model):
    """A shared point (`quantity` None) or an agent's point quantity (`drone.goal`)."""

    name: str
    quantity: str | None = None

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
    obstacle: str
    side: Side | None = None
    times: int = 1
    direction: Literal["cw", "ccw"] | None = None


class Instruction(_Model):
    """Styles in the order they must happen (`a then b`); a single style has no order."""

    sequence: list[Style]


class UavAgent(_Model):
    modality: Literal["uav"] = "uav"
    name: AgentOrPointName
    start: PointSpec | None = None
    goal: PointSpec | None = None
    segments: int | None = None
    instructions: list[Instruction] = []


class ArmAgent(_Model):
    """A planar articulated chain from `base` whose tip reaches `target`."""

    modality: Literal["arm"] = "arm"
    name: AgentOrPointName
    links: list[float]
    base: PointSpec | None = None
    target: PointSpec | None = None
    facets: int | None = None
    samples: int | None = None
    instructions: list[Instruction] = []


class BipedAgent(_Model):
    modality: Literal["biped"] = "biped"
    name: AgentOrPointName
    left: PointSpec | None = None
    right: PointSpec | None = None
    goal: PointSpec | None = None
    steps: int | None = None
    step_length: float | None = None


class FingersAgent(_Model):
    """Contact selection on an object: `count` fingers, friction `friction`, no kinematics."""

    modality: Literal["fingers"] = "fingers"
    name: AgentOrPointName
    object: str
    count: int
    friction: float
    resolution: float | None = None


class GripperAgent(_Model):
    """The paper's grasp: an arm chain from `base` whose tip holds contacts it selects on `object`."""

    modality: Literal["gripper"] = "gripper"
    name: AgentOrPointName
    object: str
    links: list[float]
    base: PointSpec | None = None
    friction: float
    count: int | None = None
    facets: int | None = None
    samples: int | None = None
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
    agents: list[str]


class Objective(_Model):
    sense: Literal["minimize", "maximize", "satisfy"]
    terms: list[Term] = []


class Discretization(_Model):
    regions: int | None = None
    big_m: float | None = None
    side_width: float | None = None
    membership: Literal["bigm", "hull"] | None = None
    seed: int | None = None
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
    threads: int | None = None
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

"""Typed AST of a mission. Every node keeps the span of the text it came from.

The AST is what was written, nothing resolved: names are identifiers, parameter values are
untyped. The compiler's checker turns it into the IR.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from m3pdsl.diagnostics import Span

NO_SPAN = Span(0, 0, 0, 0, 0, 0)


@dataclass(frozen=True, slots=True)
class Ident:
    text: str
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class Num:
    value: float
    span: Span = NO_SPAN
    text: str = ""


@dataclass(frozen=True, slots=True)
class Vec:
    items: tuple[Num, ...]
    span: Span = NO_SPAN

    @property
    def values(self) -> tuple[float, ...]:
        return tuple(n.value for n in self.items)


@dataclass(frozen=True, slots=True)
class ListVal:
    items: tuple[Value, ...]
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class Ref:
    """`name` (a point, object, option word) or `name.attr` (an agent's quantity)."""

    name: Ident
    attr: Ident | None = None
    span: Span = NO_SPAN

    @property
    def text(self) -> str:
        return self.name.text if self.attr is None else f"{self.name.text}.{self.attr.text}"


Value = Num | Vec | ListVal | Ref


@dataclass(frozen=True, slots=True)
class Interval:
    low: Num
    high: Num
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class Workspace:
    intervals: tuple[Interval, ...]
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class Box:
    lower: Vec
    upper: Vec
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class Polygon:
    vertices: tuple[Vec, ...]
    span: Span = NO_SPAN


Shape = Box | Polygon


@dataclass(frozen=True, slots=True)
class ObstacleDecl:
    name: Ident
    shape: Shape
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class ObjectDecl:
    name: Ident
    shape: Shape
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class Param:
    key: Ident
    value: Value
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class PassStyle:
    side: Ident
    obstacle: Ident
    times: Num | None = None
    with_of: bool = True
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class CircleStyle:
    obstacle: Ident
    times: Num | None = None
    direction: Ident | None = None
    span: Span = NO_SPAN


Style = PassStyle | CircleStyle


@dataclass(frozen=True, slots=True)
class Instruction:
    """One or more styles; with several, `then` orders them."""

    styles: tuple[Style, ...]
    span: Span = NO_SPAN


Item = Param | Instruction


@dataclass(frozen=True, slots=True)
class AgentDecl:
    name: Ident
    modality: Ident
    items: tuple[Item, ...]
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class PointDecl:
    name: Ident
    position: Vec | None
    span: Span = NO_SPAN


Operand = Ref | Vec


@dataclass(frozen=True, slots=True)
class Coupling:
    lhs: Ref
    rhs: Operand
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class Distance:
    a: Operand
    b: Operand
    cmp: str
    bound: Num
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class Term:
    sign: int
    weight: Num | None
    measure: Ident
    agents: tuple[Ident, ...]
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class Objective:
    sense: str
    terms: tuple[Term, ...]
    span: Span = NO_SPAN


@dataclass(frozen=True, slots=True)
class SettingsBlock:
    kind: str
    params: tuple[Param, ...]
    span: Span = NO_SPAN


Statement = (
    Workspace
    | ObstacleDecl
    | ObjectDecl
    | AgentDecl
    | PointDecl
    | Coupling
    | Distance
    | Objective
    | SettingsBlock
)


@dataclass(frozen=True, slots=True)
class Comment:
    text: str
    line: int
    column: int


@dataclass(frozen=True, slots=True)
class Mission:
    statements: tuple[Statement, ...]
    comments: tuple[Comment, ...] = field(default=())

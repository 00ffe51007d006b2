"""The front end as one pipeline function (MiniZinc's habit): parse, then check, in order.

Mission text and IR JSON go through the same checks. An IR document is validated against the IR's
models (names, finite numbers, vector lengths), printed as canonical mission text, and that text
is parsed and checked like any other; the printed text must parse back to the very IR it came
from (so an IR can carry no statement its text would not show). Diagnostics about an IR document
name the JSON path of the value (`agents[0].segments`) instead of a line and column.
"""

from __future__ import annotations

import bisect
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

from pydantic import ValidationError

from m3pdsl.compiler import catalog
from m3pdsl.compiler.check import check
from m3pdsl.compiler.printer import mission_to_ast, mission_to_text
from m3pdsl.diagnostics import MAX_RENDERED, Diagnostic, MissionError, Span, line_index
from m3pdsl.grammar import ast
from m3pdsl.grammar.parser import parse
from m3pdsl.ir import models as ir


@dataclass
class FrontEndResult:
    source: str
    filename: str
    tree: ast.Mission | None = None
    mission: ir.Mission | None = None
    diagnostics: list[Diagnostic] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.mission is not None and not any(d.is_error for d in self.diagnostics)

    def raise_for_errors(self) -> ir.Mission:
        if not self.ok:
            raise MissionError(self.diagnostics, self.source, self.filename)
        return self.mission


def run_front_end(
    source: str, filename: str = "<mission>", *, ir_json: bool | None = None
) -> FrontEndResult:
    """Parse and check mission text, or an IR JSON document (`ir_json`; by default when the
    filename ends in `.json`). Bad input gives diagnostics, never an exception."""
    if ir_json is None:
        ir_json = filename.endswith(".json")
    if ir_json:
        return run_front_end_ir(source, filename)
    result = FrontEndResult(source, filename)
    too_large = size_diagnostic(source)
    if too_large is not None:
        result.diagnostics = [too_large]
        return result
    try:
        result.tree = parse(source, filename)
    except MissionError as err:
        result.diagnostics = err.diagnostics
        return result
    result.mission, result.diagnostics = check(result.tree)
    return result


# a comment, or a token: a name, a number or one punctuation character (the grammar's terminals,
# closely enough to bound the parser's work)
_TOKEN = re.compile(r"#[^\n]*|[A-Za-z0-9_.+\-]+|[^\sA-Za-z0-9_.+\-]")
_TOO_LONG_HINT = "a mission this long is generated, not written: split it, or generate less"


def size_diagnostic(source: str) -> Diagnostic | None:
    """E310 when mission text is longer than `catalog.MAX_SOURCE_CHARS` characters or holds
    more than `catalog.MAX_TOKENS` tokens; found before the parser starts, in linear time."""
    if len(source) > catalog.MAX_SOURCE_CHARS:
        line, col = line_index(source).line_col(catalog.MAX_SOURCE_CHARS)
        return Diagnostic(
            "E310",
            f"the mission is {len(source):,} characters long, over the "
            f"{catalog.MAX_SOURCE_CHARS:,} the front end reads",
            Span.point(line, col, catalog.MAX_SOURCE_CHARS),
            _TOO_LONG_HINT,
        )
    count = 0
    for m in _TOKEN.finditer(source):
        if source[m.start()] == "#":
            continue
        count += 1
        if count > catalog.MAX_TOKENS:
            line, col = line_index(source).line_col(m.start())
            return Diagnostic(
                "E310",
                f"the mission has more than {catalog.MAX_TOKENS:,} tokens, the most the front "
                "end parses",
                Span.point(line, col, m.start()),
                _TOO_LONG_HINT,
            )
    return None


# ---------------------------------------------------------------------------------------------
# IR JSON


def run_front_end_ir(source: str, filename: str = "<mission.json>") -> FrontEndResult:
    """Check an IR JSON document as mission text is checked. Its diagnostics carry the JSON path
    of the value (`Diagnostic.path`) and no span; `tree` is the AST of its canonical text, set
    only when that text parses back to the same IR (what `m3p fmt` may print)."""
    result = FrontEndResult(source, filename)
    if len(source) > catalog.MAX_SOURCE_CHARS:
        result.diagnostics = [
            Diagnostic(
                "E310",
                f"the IR document is {len(source):,} characters long, over the "
                f"{catalog.MAX_SOURCE_CHARS:,} the front end reads",
                None,
                _TOO_LONG_HINT,
                path="$",
            )
        ]
        return result
    try:
        mission = ir.Mission.model_validate_json(source)
    except ValidationError as err:
        result.diagnostics = _validation_diagnostics(err)
        return result
    obj = mission.objective
    if obj is not None and obj.sense != "satisfy" and not obj.terms:
        result.diagnostics = [
            Diagnostic(
                "E311",
                f"`{obj.sense}` needs at least one term",
                None,
                'list the terms, or write `"sense": "satisfy"` for any plan',
                path="objective.terms",
            )
        ]
        return result
    text = mission_to_text(mission)
    res = run_front_end(text, filename, ir_json=False)
    if res.tree is None or _bare(res.tree) != _bare(mission_to_ast(mission)[0]):
        # a valid IR always prints as text that parses back to it; say so if one does not
        result.diagnostics = [_not_printable(text, res)]
        return result
    result.tree = res.tree
    paths = _PathTree(res.tree, mission)
    result.diagnostics = [
        replace(d, span=None, path=paths.at(d.span)) if d.span is not None else d
        for d in res.diagnostics
    ]
    if res.ok:
        if res.mission != mission:
            result.diagnostics.append(_not_printable(text, res))
        else:
            result.mission = res.mission
    return result


def _validation_diagnostics(err: ValidationError) -> list[Diagnostic]:
    """One E311 per pydantic error, at its JSON path (the first `MAX_RENDERED`, then a count)."""
    errors = err.errors(include_url=False)
    out = []
    for e in errors[:MAX_RENDERED]:
        path = json_path(e.get("loc", ()))
        given = e.get("input")
        kind = str(e.get("type", ""))
        quiet = isinstance(given, dict | list) or kind in ("value_error", "json_invalid")
        shown = "" if quiet else f" (got {_short(given)})"
        message = str(e.get("msg", "invalid value")).removeprefix("Value error, ")
        out.append(
            Diagnostic(
                "E311",
                f"{message}{shown}",
                None,
                "`m3p schema` prints the JSON Schema of the mission IR",
                path=path,
            )
        )
    if len(errors) > MAX_RENDERED:
        out.append(
            Diagnostic(
                "E311",
                f"and {len(errors) - MAX_RENDERED} more errors in the document",
                None,
                None,
                path="$",
            )
        )
    return out


def _short(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


_FIELD = re.compile(r"[a-z_][a-z0-9_]*\Z")
# the tags of the IR's discriminated unions, which pydantic's error locations carry
_TAGS = {"box", "polygon", "uav", "arm", "biped", "fingers", "gripper"}


def json_path(loc) -> str:
    """A pydantic error location as a JSON path: `agents[0].segments`; `$` is the document.
    Union members and tags in the location (`function-after[...]`, `list[float]`, `uav`) are
    not keys of the document and are left out."""
    out = ""
    for i, part in enumerate(loc):
        if isinstance(part, int):
            out += f"[{part}]"
        elif isinstance(part, str) and _FIELD.match(part):
            after_index = i > 0 and isinstance(loc[i - 1], int)
            if part in _TAGS and (after_index or loc[i - 1] == "shape"):
                continue
            out += f".{part}" if out else part
    return out or "$"


def _bare(node):
    """An AST node without its source positions (spans, number texts, comments), to compare the
    tree an IR prints as with the tree its text parses to."""
    if isinstance(node, tuple):
        return tuple(_bare(n) for n in node)
    if isinstance(node, ast.Mission):
        return _bare(node.statements)
    if not hasattr(node, "__dataclass_fields__"):
        return node
    changes = {}
    for name in node.__dataclass_fields__:
        value = getattr(node, name)
        if name == "span":
            changes[name] = ast.NO_SPAN
        elif name == "text" and isinstance(node, ast.Num):
            changes[name] = ""
        elif name == "with_of":
            changes[name] = True  # how `pass above` is written, not what it means
        elif isinstance(value, tuple) or hasattr(value, "__dataclass_fields__"):
            changes[name] = _bare(value)
    return replace(node, **changes)


def _not_printable(text: str, res: FrontEndResult) -> Diagnostic:
    why = (
        "; its text does not parse: " + res.diagnostics[0].message
        if res.tree is None and res.diagnostics
        else ""
    )
    return Diagnostic(
        "E312",
        f"this IR does not print as mission text with the same meaning{why}",
        None,
        "the IR can hold only what mission text writes: check names, numbers and lists against "
        "`m3p schema`",
        path="$",
    )


class _PathTree:
    """The JSON path of every node of the AST an IR printed as: a tree of source ranges, so
    that the innermost path of a position is a descent with bisection."""

    def __init__(self, tree: ast.Mission, m: ir.Mission):
        self.root = _Node(0, 1 << 62, "$")
        paths = ["workspace"]
        paths += [f"obstacles[{i}]" for i in range(len(m.obstacles))]
        paths += [f"objects[{i}]" for i in range(len(m.objects))]
        paths += [f"points[{i}]" for i in range(len(m.points))]
        paths += [f"agents[{i}]" for i in range(len(m.agents))]
        paths += [f"couplings[{i}]" for i in range(len(m.couplings))]
        paths += [f"distances[{i}]" for i in range(len(m.distances))]
        paths += ["objective"] if m.objective is not None else []
        paths += ["discretization"] if m.discretization is not None else []
        paths += ["solve"] if m.solve is not None else []
        for stmt, path in zip(tree.statements, paths, strict=True):
            self.root.add(_statement(stmt, path))
        self.root.seal()

    def at(self, span: Span) -> str:
        return self.root.find(span.start)


@dataclass
class _Node:
    start: int
    end: int
    path: str
    children: list[_Node] = field(default_factory=list)
    _starts: list[int] = field(default_factory=list)

    def add(self, child: _Node | None) -> None:
        if child is not None and child.end > child.start:
            self.children.append(child)

    def seal(self) -> None:
        self.children.sort(key=lambda c: c.start)
        self._starts = [c.start for c in self.children]
        for c in self.children:
            c.seal()

    def find(self, pos: int) -> str:
        node = self
        while True:
            k = bisect.bisect_right(node._starts, pos) - 1
            if k < 0 or not node.children[k].start <= pos < node.children[k].end:
                return node.path
            node = node.children[k]


def _leaf(node, path: str) -> _Node | None:
    sp = getattr(node, "span", None)
    return None if sp is None else _Node(sp.start, sp.end, path)


def _value(v, path: str) -> _Node | None:
    n = _leaf(v, path)
    if n is not None and isinstance(v, ast.Vec | ast.ListVal):
        for i, item in enumerate(v.items):
            n.add(_value(item, f"{path}[{i}]"))
    return n


def _statement(s, path: str) -> _Node | None:
    n = _leaf(s, path)
    if n is None:
        return None
    if isinstance(s, ast.Workspace):
        for i, iv in enumerate(s.intervals):
            n.add(_leaf(iv.low, f"{path}.lower[{i}]"))
            n.add(_leaf(iv.high, f"{path}.upper[{i}]"))
    elif isinstance(s, ast.ObstacleDecl | ast.ObjectDecl):
        n.add(_leaf(s.name, f"{path}.name"))
        shape = _leaf(s.shape, f"{path}.shape")
        if shape is not None:
            if isinstance(s.shape, ast.Box):
                shape.add(_value(s.shape.lower, f"{path}.shape.lower"))
                shape.add(_value(s.shape.upper, f"{path}.shape.upper"))
            else:
                for i, v in enumerate(s.shape.vertices):
                    shape.add(_value(v, f"{path}.shape.vertices[{i}]"))
        n.add(shape)
    elif isinstance(s, ast.PointDecl):
        n.add(_leaf(s.name, f"{path}.name"))
        if s.position is not None:
            n.add(_value(s.position, f"{path}.position"))
    elif isinstance(s, ast.AgentDecl):
        n.add(_leaf(s.name, f"{path}.name"))
        n.add(_leaf(s.modality, f"{path}.modality"))
        fields = {p.key: p.ir_field for p in catalog.MODALITY_PARAMS.get(s.modality.text, ())}
        k = 0
        for item in s.items:
            if isinstance(item, ast.Param):
                p = f"{path}.{fields.get(item.key.text, item.key.text)}"
                param = _leaf(item, p)
                if param is not None:
                    param.add(_value(item.value, p))
                n.add(param)
                continue
            ins = _leaf(item, f"{path}.instructions[{k}]")
            for j, st in enumerate(item.styles):
                sp = f"{path}.instructions[{k}].sequence[{j}]"
                style = _leaf(st, sp)
                if style is not None:
                    style.add(_leaf(st.obstacle, f"{sp}.obstacle"))
                    style.add(_leaf(st.times, f"{sp}.times") if st.times is not None else None)
                    if isinstance(st, ast.PassStyle):
                        style.add(_leaf(st.side, f"{sp}.side"))
                    elif st.direction is not None:
                        style.add(_leaf(st.direction, f"{sp}.direction"))
                if ins is not None:
                    ins.add(style)
            n.add(ins)
            k += 1
    elif isinstance(s, ast.Coupling):
        n.add(_value(s.lhs, f"{path}.lhs"))
        n.add(_value(s.rhs, f"{path}.rhs"))
    elif isinstance(s, ast.Distance):
        n.add(_value(s.a, f"{path}.a"))
        n.add(_value(s.b, f"{path}.b"))
        n.add(_leaf(s.bound, f"{path}.bound"))
    elif isinstance(s, ast.Objective):
        for i, t in enumerate(s.terms):
            tp = f"{path}.terms[{i}]"
            term = _leaf(t, tp)
            if term is not None:
                term.add(_leaf(t.weight, f"{tp}.weight") if t.weight is not None else None)
                term.add(_leaf(t.measure, f"{tp}.measure"))
                for j, a in enumerate(t.agents):
                    term.add(_leaf(a, f"{tp}.agents[{j}]"))
            n.add(term)
    elif isinstance(s, ast.SettingsBlock):
        fields = {p.key: p.ir_field for p in catalog.SETTINGS_PARAMS[s.kind]}
        for item in s.params:
            p = f"{path}.{fields.get(item.key.text, item.key.text)}"
            param = _leaf(item, p)
            if param is not None:
                param.add(_value(item.value, p))
            n.add(param)
    return n


def load_mission(path: str | Path) -> ir.Mission:
    """Read, parse and check a mission file; MissionError with every diagnostic if it is wrong."""
    p = Path(path)
    return run_front_end(p.read_text(), str(p)).raise_for_errors()


def compile_text(source: str, filename: str = "<mission>") -> ir.Mission:
    return run_front_end(source, filename).raise_for_errors()

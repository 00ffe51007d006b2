"""Print an AST as canonical mission text, keeping the comments where they were.

One layout: one statement a line, agent blocks one item a line indented by two spaces, numbers in
their shortest exact form. Printing is idempotent and `parse(print(ast))` gives the same AST up
to spans, so the same IR.
"""

from __future__ import annotations

import math

from m3pdsl.grammar import ast

INDENT = "  "


def num(x: float, text: str = "") -> str:
    if not math.isfinite(x):
        return text or repr(x)
    if x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def value(v: ast.Value) -> str:
    if isinstance(v, ast.Num):
        return num(v.value, v.text)
    if isinstance(v, ast.Vec):
        return "(" + ", ".join(num(n.value, n.text) for n in v.items) + ")"
    if isinstance(v, ast.ListVal):
        return "[" + ", ".join(value(e) for e in v.items) + "]"
    if isinstance(v, ast.Ref):
        return v.text
    raise TypeError(f"not a value: {v!r}")


def shape(s: ast.Shape) -> str:
    if isinstance(s, ast.Box):
        return f"box {value(s.lower)} .. {value(s.upper)}"
    return "polygon [" + ", ".join(value(v) for v in s.vertices) + "]"


def of_word(side: str) -> str:
    """` of` after the sides that read `left of`; `above` and `below` read without it."""
    return " of" if side in ("left", "right", "front", "back") else ""


def style(s: ast.Style) -> str:
    times = (
        f" times {num(s.times.value, s.times.text)}"
        if s.times is not None and s.times.value != 1
        else ""
    )
    if isinstance(s, ast.PassStyle):
        of = " of" if of_word(s.side.text) or s.obstacle.text == "of" else ""
        return f"pass {s.side.text}{of} {s.obstacle.text}{times}"
    direction = f" {s.direction.text}" if s.direction is not None else ""
    return f"circle {s.obstacle.text}{times}{direction}"


def item(i: ast.Item) -> str:
    if isinstance(i, ast.Param):
        return f"{i.key.text} {value(i.value)}"
    return " then ".join(style(s) for s in i.styles)


def term(t: ast.Term, first: bool) -> str:
    call = f"{t.measure.text}(" + ", ".join(a.text for a in t.agents) + ")"
    body = call if t.weight is None else f"{num(t.weight.value, t.weight.text)} * {call}"
    if first:
        return body
    return ("- " if t.sign < 0 else "+ ") + body


def statement_head(s: ast.Statement) -> str:
    """The whole statement for one-line kinds; the `agent ... {` line for agents."""
    if isinstance(s, ast.Workspace):
        return "workspace " + " x ".join(
            f"[{num(i.low.value, i.low.text)}, {num(i.high.value, i.high.text)}]"
            for i in s.intervals
        )
    if isinstance(s, ast.ObstacleDecl):
        return f"obstacle {s.name.text} = {shape(s.shape)}"
    if isinstance(s, ast.ObjectDecl):
        return f"object {s.name.text} = {shape(s.shape)}"
    if isinstance(s, ast.PointDecl):
        return f"point {s.name.text} " + (
            "free" if s.position is None else f"= {value(s.position)}"
        )
    if isinstance(s, ast.AgentDecl):
        return f"agent {s.name.text} : {s.modality.text} {{"
    if isinstance(s, ast.Coupling):
        return f"{s.lhs.text} = {value(s.rhs)}"
    if isinstance(s, ast.Distance):
        return f"distance({value(s.a)}, {value(s.b)}) {s.cmp} {num(s.bound.value, s.bound.text)}"
    if isinstance(s, ast.Objective):
        if s.sense == "satisfy":
            return "satisfy"
        return s.sense + " " + " ".join(term(t, i == 0) for i, t in enumerate(s.terms))
    if isinstance(s, ast.SettingsBlock):
        inner = " ".join(f"{p.key.text} {value(p.value)}" for p in s.params)
        return f"{s.kind} {{ {inner} }}" if inner else f"{s.kind} {{ }}"
    raise TypeError(f"not a statement: {s!r}")


class _Comments:
    """Comments by line, handed out once each as the printer walks down the source."""

    def __init__(self, comments: tuple[ast.Comment, ...]):
        self.pending = sorted(comments, key=lambda c: (c.line, c.column))

    def before(self, line: int) -> list[ast.Comment]:
        out = [c for c in self.pending if c.line < line]
        self.pending = [c for c in self.pending if c.line >= line]
        return out

    def on(self, line: int) -> ast.Comment | None:
        for c in self.pending:
            if c.line == line:
                self.pending.remove(c)
                return c
        return None

    def rest(self) -> list[ast.Comment]:
        out, self.pending = self.pending, []
        return out


def _with_trailing(text: str, c: ast.Comment | None) -> str:
    return f"{text}  {c.text}" if c is not None else text


def format_mission(mission: ast.Mission, blank_lines: list[bool] | None = None) -> str:
    """Canonical text of a parsed mission.

    Blank lines between statements are kept (at most one) when the AST came from source; for an
    AST without spans, `blank_lines[i]` says whether statement i starts a new paragraph.
    """
    comments = _Comments(mission.comments)
    out: list[str] = []
    prev_end = None
    for idx, s in enumerate(mission.statements):
        has_span = s.span.line > 0
        leading = comments.before(s.span.line) if has_span else []
        first_line = leading[0].line if leading else s.span.line
        if out:
            if has_span:
                gap = prev_end is not None and first_line > prev_end + 1
            else:
                gap = bool(blank_lines and blank_lines[idx])
            if gap:
                out.append("")
        out.extend(c.text for c in leading)
        if isinstance(s, ast.AgentDecl):
            out.append(
                _with_trailing(statement_head(s), comments.on(s.span.line) if has_span else None)
            )
            for it in s.items:
                if has_span:
                    out.extend(INDENT + c.text for c in comments.before(it.span.line))
                    tail = (
                        comments.on(it.span.end_line)
                        if it.span.end_line != s.span.end_line
                        else None
                    )
                else:
                    tail = None
                out.append(_with_trailing(INDENT + item(it), tail))
            if has_span:
                out.extend(INDENT + c.text for c in comments.before(s.span.end_line))
            out.append(_with_trailing("}", comments.on(s.span.end_line) if has_span else None))
        else:
            if has_span:
                inner = comments.before(s.span.end_line)
                out.extend(c.text for c in inner)
            out.append(
                _with_trailing(
                    statement_head(s), comments.on(s.span.end_line) if has_span else None
                )
            )
        prev_end = s.span.end_line if has_span else None
    rest = comments.rest()
    if rest:
        if out and prev_end is not None and rest[0].line > prev_end + 1:
            out.append("")
        out.extend(c.text for c in rest)
    return "\n".join(out) + "\n"

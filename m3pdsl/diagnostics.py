"""Diagnostics shared by every stage: a location, a code, a message that diagnoses, a hint that fixes.

Modelled on MiniZinc's errors: `file:line:col: error[CODE]: message`, the source line with the
span underlined, then a hint. The same record serialises to JSON for tools (a language model's
repair loop, the training rewards). A diagnostic about an IR JSON document has no span but the
JSON path of the value (`agents[0].segments`).

Rendering costs what it shows, not what the source holds: a line index built once per source
(line starts, bisect), a window of a long line around the column, and at most
`MAX_RENDERED` diagnostics, then a count of the rest.
"""

from __future__ import annotations

import json
import re
from bisect import bisect_right
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from functools import lru_cache

# Every diagnostic code, one line each: what the family is about. The checker, the parser and
# the IR front end use no other codes (a test holds them to this table).
CODES: dict[str, str] = {
    # syntax
    "E101": "a character that is not part of the language",
    "E102": "a token where the grammar takes something else",
    "E103": "the mission ends too early",
    # names
    "E201": "an unknown name",
    "E202": "a name declared twice",
    "E203": "an unknown parameter or setting",
    "E204": "a parameter given twice",
    "E205": "a required parameter missing",
    "E206": "an unknown quantity of an agent or point",
    "E207": "a name of the wrong kind",
    "E208": "a keyword used as a name",
    # values
    "E301": "a value of the wrong type",
    "E302": "a wrong number of coordinates or intervals",
    "E303": "a value below its range, not an integer, or not a finite number",
    "E304": "a word that is not one of the choices",
    "E305": "a missing or repeated statement",
    "E306": "a value above its range (named with the reason for the limit)",
    "E307": "a length finer than the solvers' tolerances can tell apart",
    "E308": "a mission whose model is larger than one solve may hold here",
    "E309": "a coordinate or length beyond the coordinate range",
    "E310": "mission text or an IR document over the size the front end reads",
    "E311": "an IR JSON document that is not a valid mission IR (at a JSON path)",
    "E312": "an IR mission that does not print as mission text with the same meaning",
    # geometry
    "E401": "an empty workspace interval",
    "E402": "an empty box",
    "E403": "a polygon that is not convex or not simple",
    "E404": "a degenerate polygon",
    "E405": "a point outside the workspace",
    "E406": "a point inside or on an obstacle",
    "E407": "a target out of an arm's reach",
    "E408": "an agent whose ends coincide",
    "E409": "a shape outside the workspace",
    "E410": "an object that overlaps an obstacle",
    # couplings
    "E501": "a coupling that cannot hold by its kinds",
    "E502": "a quantity fixed at two positions",
    "E503": "a quantity nothing determines",
    "E504": "a distance bound that cannot hold",
    # instructions
    "E601": "an instruction about an unknown obstacle",
    "E602": "contradictory instructions",
    "E603": "an instruction the agent or workspace cannot take",
    "E604": "an order of instructions that makes a cycle",
    "E605": "an instruction an arm's chain cannot follow",
    # objective
    "E701": "an unknown objective measure",
    "E702": "a measure that does not apply to the agent",
    "E703": "a measure driven the wrong way",
    "E704": "an objective term with weight 0",
    # warnings
    "W801": "an instruction given twice",
    "W802": "a point nothing uses",
    "W803": "an objective term given twice",
}

MAX_RENDERED = 100  # diagnostics `render_all` shows; a count stands for the rest
LINE_WINDOW = 160  # characters of a source line shown around the column


@dataclass(frozen=True, slots=True)
class Span:
    """A half-open source range; lines and columns are 1-based, offsets 0-based."""

    line: int
    column: int
    end_line: int
    end_column: int
    start: int = 0
    end: int = 0

    @staticmethod
    def point(line: int, column: int, offset: int = 0) -> Span:
        return Span(line, column, line, column + 1, offset, offset + 1)

    def cover(self, other: Span) -> Span:
        """The smallest span containing both."""
        a, _b = (self, other) if self.start <= other.start else (other, self)
        last = self if self.end >= other.end else other
        return Span(a.line, a.column, last.end_line, last.end_column, a.start, last.end)


class Severity(StrEnum):
    ERROR = "error"
    WARNING = "warning"


@dataclass(frozen=True, slots=True)
class Diagnostic:
    code: str
    message: str
    span: Span | None
    hint: str | None = None
    severity: Severity = Severity.ERROR
    path: str | None = None  # the JSON path of the value, for a diagnostic about IR JSON

    @property
    def is_error(self) -> bool:
        return self.severity is Severity.ERROR


class LineIndex:
    """Line starts of a source (lines end at `\\n` only, as Lark counts them): the line and
    column of an offset by bisection, a line's text by slicing; built once, linear."""

    __slots__ = ("source", "starts")

    def __init__(self, source: str):
        self.source = source
        self.starts = [0, *(m.end() for m in re.finditer("\n", source))]

    def __len__(self) -> int:
        return len(self.starts)

    def line_col(self, offset: int) -> tuple[int, int]:
        """1-based line and column of a 0-based offset."""
        line = bisect_right(self.starts, offset)
        return line, offset - self.starts[line - 1] + 1

    def line_text(self, line: int) -> str:
        if not 0 < line <= len(self.starts):
            return ""
        start = self.starts[line - 1]
        end = self.starts[line] - 1 if line < len(self.starts) else len(self.source)
        return self.source[start:end].removesuffix("\r")


@lru_cache(maxsize=8)
def line_index(source: str) -> LineIndex:
    """The index of a source, shared by every diagnostic about it (a str caches its hash)."""
    return LineIndex(source)


# control characters other than tab would reach the terminal as they are (escape sequences)
_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def printable(text: str) -> str:
    """Text safe to print on a terminal: each control character becomes `?` (width kept)."""
    return _CONTROL.sub("?", text)


def _window(text: str, column: int, width: int) -> tuple[str, int, int]:
    """At most `LINE_WINDOW` characters of a line around `column` and `width` after it:
    (shown text, column in it, width in it), `...` marking what is cut."""
    if len(text) <= LINE_WINDOW:
        return text, column, width
    lead = LINE_WINDOW // 3
    start = max(0, min(column - 1 - lead, len(text) - LINE_WINDOW))
    end = start + LINE_WINDOW
    head = "..." if start > 0 else ""
    tail = "..." if end < len(text) else ""
    shown = head + text[start:end] + tail
    col = column - start + len(head)
    return shown, col, max(1, min(width, end - (column - 1)))


def _source_line(source: str, line: int) -> str:
    return line_index(source).line_text(line)


def source_excerpt(diag: Diagnostic, source: str) -> str:
    """The part of the diagnostic's line that rendering shows (the whole line when short)."""
    if diag.span is None:
        return ""
    text = _source_line(source, diag.span.line)
    return printable(_window(text, diag.span.column, 1)[0])


def render(diag: Diagnostic, source: str, filename: str = "<mission>") -> str:
    """Render one diagnostic the way a compiler does: location, message, underlined line, hint."""
    if diag.span is None:
        where = f"{filename}: {diag.path}" if diag.path else filename
        head = f"{where}: {diag.severity.value}[{diag.code}]: {diag.message}"
        return printable(head + (f"\n  hint: {diag.hint}" if diag.hint else ""))
    sp = diag.span
    head = f"{filename}:{sp.line}:{sp.column}: {diag.severity.value}[{diag.code}]: {diag.message}"
    text = _source_line(source, sp.line).expandtabs(1)
    width = (sp.end_column - sp.column) if sp.end_line == sp.line else len(text) - sp.column + 1
    text, column, width = _window(text, sp.column, max(1, width))
    gutter = f"{sp.line:>5} | "
    underline = " " * (column - 1) + "^" * max(1, width)
    out = [head, gutter + text, " " * (len(gutter) - 2) + "| " + underline]
    if diag.hint:
        out.append(f"  hint: {diag.hint}")
    return printable("\n".join(out))


def render_all(diags: list[Diagnostic], source: str, filename: str = "<mission>") -> str:
    """The first `MAX_RENDERED` diagnostics, then a line counting the others."""
    shown = "\n\n".join(render(d, source, filename) for d in diags[:MAX_RENDERED])
    rest = diags[MAX_RENDERED:]
    if not rest:
        return shown
    errors = sum(d.is_error for d in rest)
    parts = [f"{errors} error{'s' * (errors != 1)}"] if errors else []
    if len(rest) - errors:
        parts.append(f"{len(rest) - errors} warning{'s' * (len(rest) - errors != 1)}")
    return shown + f"\n\n{filename}: ... and {len(rest)} more ({', '.join(parts)}) not shown"


def to_json_obj(diag: Diagnostic, source: str, filename: str = "<mission>") -> dict:
    obj: dict = {
        "file": filename,
        "severity": diag.severity.value,
        "code": diag.code,
        "message": diag.message,
        "hint": diag.hint,
    }
    if diag.path is not None:
        obj["path"] = diag.path
    if diag.span is not None:
        obj.update(asdict(diag.span))
        obj["source_line"] = source_excerpt(diag, source)
    return obj


def to_json(diags: list[Diagnostic], source: str, filename: str = "<mission>") -> str:
    return json.dumps([to_json_obj(d, source, filename) for d in diags], indent=2)


@dataclass
class MissionError(Exception):
    """Raised when a mission cannot go further; carries every diagnostic collected so far."""

    diagnostics: list[Diagnostic] = field(default_factory=list)
    source: str = ""
    filename: str = "<mission>"

    def __str__(self) -> str:
        return render_all(self.diagnostics, self.source, self.filename)

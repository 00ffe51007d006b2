"""Diagnostics shared by every stage: a location, a code, a message that diagnoses, a hint that fixes.

Modelled on MiniZinc's errors: `file:line:col: error[CODE]: message`, the source line with the
span underlined, then a hint. The same record serialises to JSON for tools (a language model's
repair loop, the training rewards).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from enum import StrEnum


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

    @property
    def is_error(self) -> bool:
        return self.severity is Severity.ERROR


def _source_line(source: str, line: int) -> str:
    lines = source.splitlines()
    return lines[line - 1] if 0 < line <= len(lines) else ""


def render(diag: Diagnostic, source: str, filename: str = "<mission>") -> str:
    """Render one diagnostic the way a compiler does: location, message, underlined line, hint."""
    if diag.span is None:
        head = f"{filename}: {diag.severity.value}[{diag.code}]: {diag.message}"
        return head + (f"\n  hint: {diag.hint}" if diag.hint else "")
    sp = diag.span
    head = f"{filename}:{sp.line}:{sp.column}: {diag.severity.value}[{diag.code}]: {diag.message}"
    text = _source_line(source, sp.line).expandtabs(1)
    gutter = f"{sp.line:>5} | "
    width = (sp.end_column - sp.column) if sp.end_line == sp.line else len(text) - sp.column + 1
    underline = " " * (sp.column - 1) + "^" * max(1, width)
    out = [head, gutter + text, " " * (len(gutter) - 2) + "| " + underline]
    if diag.hint:
        out.append(f"  hint: {diag.hint}")
    return "\n".join(out)


def render_all(diags: list[Diagnostic], source: str, filename: str = "<mission>") -> str:
    return "\n\n".join(render(d, source, filename) for d in diags)


def to_json_obj(diag: Diagnostic, source: str, filename: str = "<mission>") -> dict:
    obj: dict = {
        "file": filename,
        "severity": diag.severity.value,
        "code": diag.code,
        "message": diag.message,
        "hint": diag.hint,
    }
    if diag.span is not None:
        obj.update(asdict(diag.span))
        obj["source_line"] = _source_line(source, diag.span.line)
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

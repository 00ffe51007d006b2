"""The front end as one pipeline function (MiniZinc's habit): parse, then check, in order."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from m3pdsl.compiler.check import check
from m3pdsl.diagnostics import Diagnostic, MissionError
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


def run_front_end(source: str, filename: str = "<mission>") -> FrontEndResult:
    """Parse and check mission text. Bad input gives diagnostics, never an exception."""
    result = FrontEndResult(source, filename)
    try:
        result.tree = parse(source, filename)
    except MissionError as err:
        result.diagnostics = err.diagnostics
        return result
    result.mission, result.diagnostics = check(result.tree)
    return result


def load_mission(path: str | Path) -> ir.Mission:
    """Read, parse and check a mission file; MissionError with every diagnostic if it is wrong."""
    p = Path(path)
    return run_front_end(p.read_text(), str(p)).raise_for_errors()


def compile_text(source: str, filename: str = "<mission>") -> ir.Mission:
    return run_front_end(source, filename).raise_for_errors()

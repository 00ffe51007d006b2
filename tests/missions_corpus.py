"""The mission corpus: `tests/missions/*.m3p`, each with its family and expected outcome in a header.

# family: uav+ik
# expect: solved | infeasible | error CODE at LINE:COL
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

MISSIONS = Path(__file__).parent / "missions"

FAMILIES = (
    "uav",
    "ik",
    "footstep",
    "finger selection",
    "grasp",
    "footstep+ik",
    "uav+ik",
    "footstep+uav",
    "multi-uav",
    "multi-footstep",
    "multi-ik",
    "footstep+ik+grasp",
    "uav+ik+grasp",
)

_HEADER = re.compile(r"^#\s*(family|expect):\s*(.+?)\s*$", re.MULTILINE)
_ERROR = re.compile(r"^error\s+([EW]\d{3})\s+at\s+(\d+):(\d+)$")


@dataclass(frozen=True)
class Case:
    path: Path
    family: str
    expect: str  # solved | infeasible | error
    code: str | None = None
    line: int | None = None
    column: int | None = None

    @property
    def source(self) -> str:
        return self.path.read_text()

    @property
    def valid(self) -> bool:
        return self.expect in ("solved", "infeasible")


def load_case(path: Path) -> Case:
    fields = dict(_HEADER.findall(path.read_text()))
    if "family" not in fields or "expect" not in fields:
        raise ValueError(f"{path}: needs `# family:` and `# expect:` header lines")
    expect = fields["expect"]
    if expect in ("solved", "infeasible"):
        return Case(path, fields["family"], expect)
    m = _ERROR.match(expect)
    if not m:
        raise ValueError(f"{path}: cannot read `# expect: {expect}`")
    return Case(path, fields["family"], "error", m.group(1), int(m.group(2)), int(m.group(3)))


def all_cases() -> list[Case]:
    return [load_case(p) for p in sorted(MISSIONS.glob("**/*.m3p"))]


def valid_cases() -> list[Case]:
    return [c for c in all_cases() if c.valid]

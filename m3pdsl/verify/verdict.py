"""The outcome of verifying a solution: named checks, each holding or not, with a reason."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass, field


@dataclass(frozen=True)
class Check:
    """One property of a solution: `ok`, a `detail` that says what was found, by how much.

    `agent` names the robot the check is about (None for mission-wide checks); `value` is the
    measured quantity where there is one (a violation, a depth, a count, an angle, a distance).
    """

    name: str
    ok: bool
    detail: str
    agent: str | None = None
    value: float | None = None


@dataclass
class Verdict:
    checks: list[Check] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    def failures(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]

    def extend(self, checks: Iterable[Check]) -> None:
        self.checks.extend(checks)

    def to_json(self) -> dict:
        return {
            "ok": self.ok,
            "failures": len(self.failures()),
            "checks": [asdict(c) for c in self.checks],
        }

    def summary(self) -> str:
        """One line per failed check, or one line saying that all passed."""
        bad = self.failures()
        if not bad:
            return f"all {len(self.checks)} checks passed"
        return "\n".join(
            f"FAIL {c.name}" + (f" [{c.agent}]" if c.agent else "") + f": {c.detail}" for c in bad
        )

    def __str__(self) -> str:
        return self.summary()

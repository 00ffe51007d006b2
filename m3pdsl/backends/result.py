"""One status vocabulary and one result type for every backend and solver.

How a solve ended (:class:`Status`, ``message``) is kept apart from what was found (``x``,
``objective``, ``bound``): a time-limited solve can end with a solution (FEASIBLE) or without
(TIME_LIMIT).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from m3pdsl.model import FlatModel, VarBlock


class SolverError(RuntimeError):
    """A request no solver can serve as asked: unknown, missing, or lacking a capability."""


class LicenseLimitError(SolverError):
    """The solver's license is too small for the model (Gurobi's size-limited pip license)."""


class Status(enum.Enum):
    """How a solve ended."""

    OPTIMAL = "optimal"
    """Solved to optimality (within the requested gap for a MIP)."""
    FEASIBLE = "feasible"
    """A solution, not proven optimal: a limit was hit with an incumbent, or a heuristic strategy."""
    INFEASIBLE = "infeasible"
    """The mission itself has no plan: a proof in the mission's terms, independent of the
    discretization (a point in no free space, a target out of reach, too few steps for the
    distance, no force-closure grasp on the whole boundary, ...). A backend's solve says this
    of its model; the pipeline says it of a mission only with such a proof."""
    NO_PLAN = "no_plan"
    """No plan at the discretization used (segments, regions, facets, resolution, side width):
    the MIP is infeasible, or no solution was found within the time, after the compiler refined
    what the mission left open. The mission itself may still have a plan."""
    UNBOUNDED = "unbounded"
    TIME_LIMIT = "time_limit"
    """The time limit was hit before any solution was found."""
    ERROR = "error"
    """The solver failed or stopped for another reason without a solution; see ``message``."""

    @property
    def has_solution(self) -> bool:
        return self in (Status.OPTIMAL, Status.FEASIBLE)


@dataclass
class SolveResult:
    """What one call of :func:`m3pdsl.backends.solve` produced.

    ``objective`` is evaluated on the flat model at ``x`` (so it is comparable across backends);
    ``bound`` is a proven bound on the optimum (lower when minimizing) where one is known;
    ``gap = |objective - bound| / max(|objective|, 1e-10)``.  ``solve_time_s`` is the time
    the solver reported (all stages of a strategy together); ``wall_time_s`` adds building the
    backend's model.
    """

    status: Status
    objective: float | None
    bound: float | None
    gap: float | None
    x: np.ndarray | None
    solve_time_s: float
    solver: str
    backend: str
    message: str
    strategy: str = "native"
    wall_time_s: float = 0.0
    model: FlatModel | None = field(default=None, repr=False, compare=False)

    @property
    def has_solution(self) -> bool:
        return self.x is not None

    def value(self, block: VarBlock | str) -> np.ndarray:
        """The values of a block (or of a quantity/block name), shaped like the block.

        Binary and integer blocks are rounded to the nearest integer.
        """
        if isinstance(block, str):
            if self.model is None:
                raise KeyError(f"no model attached to this result to look up {block!r}")
            block = self.model.quantities.get(block) or self.model.block(block)
        if self.x is None:
            raise ValueError(
                f"no solution to read {block.name!r} from: status {self.status.name} ({self.message})"
            )
        v = block.take(self.x)
        return np.rint(v) + 0.0 if block.kind.is_integral else v

    def summary(self) -> str:
        obj = "-" if self.objective is None else f"{self.objective:.6g}"
        gap = "" if self.gap is None else f", gap {self.gap:.3g}"
        return (
            f"{self.backend}/{self.solver} [{self.strategy}]: {self.status.name}, objective {obj}"
            f"{gap}, {self.solve_time_s:.3f} s solve / {self.wall_time_s:.3f} s wall — {self.message}"
        )


def relative_gap(objective: float | None, bound: float | None) -> float | None:
    """``|objective - bound| / max(|objective|, 1e-10)`` (Gurobi's definition), or None."""
    if objective is None or bound is None or not np.isfinite(bound):
        return None
    return abs(objective - bound) / max(abs(objective), 1e-10)

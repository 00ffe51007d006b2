"""The contract between the solve entry point and a backend.

A backend turns a flat model into its layer's model in bulk, runs one solver once and reports a
:class:`RawSolve`: the solver's outcome in a small internal vocabulary, the point and the bound
it found.  Everything else (status, objective, gap, strategies, refusals) is decided once, in
:mod:`m3pdsl.backends.solve`, for all backends alike.
"""

from __future__ import annotations

import enum
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from m3pdsl.backends.capabilities import (
    Availability,
    AvailabilityReport,
    SolverCapabilities,
    gurobi_report,
    import_report,
)
from m3pdsl.backends.result import SolverError
from m3pdsl.model import FlatModel


class Outcome(enum.Enum):
    """How the solver itself says it stopped (before a solution's presence is considered)."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    INFEASIBLE_OR_UNBOUNDED = "infeasible_or_unbounded"
    TIME_LIMIT = "time_limit"
    OTHER_LIMIT = "other_limit"
    ERROR = "error"


# HiGHS's model status (`HighsModelStatus` names) as an outcome, for every layer that calls it
HIGHS_STATUS = {
    "kOptimal": Outcome.OPTIMAL,
    "kModelEmpty": Outcome.OPTIMAL,
    "kInfeasible": Outcome.INFEASIBLE,
    "kUnbounded": Outcome.UNBOUNDED,
    "kUnboundedOrInfeasible": Outcome.INFEASIBLE_OR_UNBOUNDED,
    "kTimeLimit": Outcome.TIME_LIMIT,
    "kIterationLimit": Outcome.OTHER_LIMIT,
    "kSolutionLimit": Outcome.OTHER_LIMIT,
    "kObjectiveBound": Outcome.OTHER_LIMIT,
    "kObjectiveTarget": Outcome.OTHER_LIMIT,
    "kInterrupt": Outcome.OTHER_LIMIT,
    "kMemoryLimit": Outcome.OTHER_LIMIT,
}


@dataclass(frozen=True)
class SolveOptions:
    """Solver settings every backend understands; None means the solver's default."""

    time_limit: float | None = None
    gap: float | None = None
    threads: int | None = None
    verbose: bool = False
    start: np.ndarray | None = None
    """A MIP start: a point the search may begin from (backends that cannot take one ignore it)."""


@dataclass
class RawSolve:
    """One solver run: the outcome, the point (full column vector) and a proven bound if any."""

    outcome: Outcome
    x: np.ndarray | None
    bound: float | None
    solver_status: str
    solve_time_s: float
    wall_time_s: float
    detail: str = ""


def first_line(exc: BaseException, limit: int = 200) -> str:
    """An exception's first line, at most `limit` characters."""
    text = str(exc).splitlines()[0] if str(exc) else ""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def raised(who: str, exc: BaseException, started: float) -> RawSolve:
    """What a modelling layer or solver API that raised gives: an ERROR outcome with the
    exception's first line, never a traceback (`who` names the layer: "CVXPY", "highs", ...)."""
    return RawSolve(
        Outcome.ERROR,
        None,
        None,
        "",
        0.0,
        time.perf_counter() - started,
        f"{who} raised {type(exc).__name__}: {first_line(exc)}",
    )


# SCIP parameters every backend sets: its NLP heuristics' Ipopt reads `scip_ipopt.opt` (MUMPS
# without METIS, which can abort the process; see that file)
SCIP_SAFE_PARAMS = {"nlpi/ipopt/optfile": str(Path(__file__).with_name("scip_ipopt.opt"))}


def prepare_highs_threads(threads: int | None) -> None:
    """HiGHS keeps one process-wide thread pool and refuses a ``threads`` option that differs
    from it; reset the pool so an explicit request is served."""
    if threads is None:
        return
    import highspy

    highspy.Highs.resetGlobalScheduler(True)


def quiet_highs_banner() -> None:
    """HiGHS prints a copyright banner to the process's stdout the first time a solver object is
    made. Make that first one with stdout pointed at /dev/null, so what a command prints (a
    report, or JSON another program reads) holds only its own output. Worker processes call it
    when they start: they share the parent's stdout."""
    import os
    import sys

    try:
        import highspy
    except ImportError:
        return
    sys.stdout.flush()
    saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


class Backend(ABC):
    """A modelling layer (CVXPY, Pyomo) that can hand a flat model to several solvers."""

    name: ClassVar[str]
    layer_module: ClassVar[str]

    @abstractmethod
    def known_solvers(self) -> tuple[SolverCapabilities, ...]:
        """Every solver this backend knows how to call, installed or not."""

    @abstractmethod
    def _layer_report(self, caps: SolverCapabilities) -> AvailabilityReport:
        """Whether the layer itself can reach the solver (its module already imported)."""

    @abstractmethod
    def solve_model(self, model: FlatModel, solver: str, options: SolveOptions) -> RawSolve:
        """Solve ``model`` as it is (no strategy) with ``solver``; never raise for a bad outcome."""

    def capabilities(self, solver: str) -> SolverCapabilities:
        """The capabilities of ``solver``; SolverError naming the known ones if unknown."""
        for caps in self.known_solvers():
            if caps.solver == solver:
                return caps
        raise SolverError(
            f"unknown solver {solver!r} for backend {self.name!r}; known: "
            f"{', '.join(c.solver for c in self.known_solvers())}; installed: "
            f"{', '.join(self.installed_solvers()) or 'none'}"
        )

    def availability(self, solver: str) -> AvailabilityReport:
        """Installed or not, and why (cached per process)."""
        return _availability(self, self.capabilities(solver))

    def installed_solvers(self) -> list[str]:
        return [c.solver for c in self.known_solvers() if _availability(self, c)]

    def require(self, solver: str) -> tuple[SolverCapabilities, AvailabilityReport]:
        """Capabilities and availability of an installed solver, or a SolverError saying why not."""
        caps = self.capabilities(solver)
        report = self.availability(solver)
        if not report:
            installed = ", ".join(self.installed_solvers()) or "none"
            what = (
                "is not installed"
                if report.availability is Availability.NOT_FOUND
                else "cannot be used"
            )
            raise SolverError(
                f"solver {solver!r} {what} for backend {self.name!r} ({report.reason}); "
                f"installed: {installed}"
            )
        return caps, report


_AVAILABILITY_CACHE: dict[tuple[str, str], AvailabilityReport] = {}


def _availability(backend: Backend, caps: SolverCapabilities) -> AvailabilityReport:
    key = (backend.name, caps.solver)
    if key not in _AVAILABILITY_CACHE:
        _AVAILABILITY_CACHE[key] = _probe(backend, caps)
    return _AVAILABILITY_CACHE[key]


def _probe(backend: Backend, caps: SolverCapabilities) -> AvailabilityReport:
    layer = import_report(backend.layer_module)
    if not layer:
        return AvailabilityReport(
            layer.availability, f"backend {backend.name!r} unavailable: {layer.reason}"
        )
    module = gurobi_report() if caps.module == "gurobipy" else import_report(caps.module)
    if not module:
        return module
    reached = backend._layer_report(caps)
    if not reached:
        return reached
    if module.availability is Availability.LICENSE_LIMITED:
        return module
    return AvailabilityReport(reached.availability, reached.reason or module.reason, module.version)

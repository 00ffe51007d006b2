"""Backends by name, and the table of every (backend, solver) pair for ``m3p solvers``."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from m3pdsl.backends.base import Backend
from m3pdsl.backends.capabilities import Availability
from m3pdsl.backends.cvxpy_backend import CvxpyBackend
from m3pdsl.backends.direct_backend import DirectBackend
from m3pdsl.backends.pyomo_backend import PyomoBackend
from m3pdsl.backends.result import SolverError
from m3pdsl.model import ProblemClass

BACKENDS: dict[str, type[Backend]] = {
    "cvxpy": CvxpyBackend,
    "pyomo": PyomoBackend,
    "direct": DirectBackend,
}
_INSTANCES: dict[str, Backend] = {}


def backend_names() -> tuple[str, ...]:
    return tuple(BACKENDS)


def get_backend(name: str) -> Backend:
    """The backend called ``name``; SolverError naming the known backends otherwise."""
    if name not in BACKENDS:
        raise SolverError(f"unknown backend {name!r}; known backends: {', '.join(BACKENDS)}")
    if name not in _INSTANCES:
        _INSTANCES[name] = BACKENDS[name]()
    return _INSTANCES[name]


@dataclass(frozen=True)
class SolverRow:
    """One line of :func:`solver_table`."""

    backend: str
    solver: str
    layer_name: str
    availability: Availability
    reason: str
    version: str | None
    lp: bool
    milp: bool
    qp: bool
    miqp: bool
    miqp_strategy: str
    time_limit: bool
    gap: bool
    threads: bool
    note: str

    @property
    def installed(self) -> bool:
        return bool(self.availability)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["availability"] = self.availability.name
        return d


def solver_table() -> list[SolverRow]:
    """Every (backend, solver) pair this package knows, installed or not, with the reason."""
    rows = []
    for name in BACKENDS:
        be = get_backend(name)
        for caps in be.known_solvers():
            rep = be.availability(caps.solver)
            strategy = "native" if caps.miqp else ("milp+qp" if caps.miqp_via_milp_qp else "-")
            rows.append(
                SolverRow(
                    backend=name,
                    solver=caps.solver,
                    layer_name=caps.layer_name,
                    availability=rep.availability,
                    reason=rep.reason,
                    version=rep.version,
                    lp=caps.lp,
                    milp=caps.milp,
                    qp=caps.qp,
                    miqp=caps.miqp,
                    miqp_strategy=strategy,
                    time_limit=caps.time_limit,
                    gap=caps.gap,
                    threads=caps.threads,
                    note=caps.note,
                )
            )
    return rows


def installed_pairs(problem_class: ProblemClass | None = None) -> list[tuple[str, str]]:
    """Installed (backend, solver) pairs, optionally only those that take ``problem_class``.

    A MIQP counts for solvers that serve it natively or through the milp+qp strategy.
    """
    out = []
    for row in solver_table():
        if not row.installed:
            continue
        if problem_class is not None:
            ok = {
                ProblemClass.LP: row.lp,
                ProblemClass.MILP: row.milp,
                ProblemClass.QP: row.qp,
                ProblemClass.MIQP: row.miqp_strategy != "-",
            }[problem_class]
            if not ok:
                continue
        out.append((row.backend, row.solver))
    return out

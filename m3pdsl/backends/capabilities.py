"""What each (backend, solver) pair can do, as data, and whether it is installed.

Installation is checked by importing the solver's Python module inside a function; a failed
import is reported with its ImportError text, never silently skipped.
"""

from __future__ import annotations

import enum
import functools
import importlib
from dataclasses import dataclass

from m3pdsl.model import FlatModel, ProblemClass


class Availability(enum.Enum):
    """Whether a solver can be used; truthy when it can (like Pyomo's ``Availability``)."""

    FULL = 2
    LICENSE_LIMITED = 1
    NOT_FOUND = 0
    BAD_LICENSE = -1
    BAD_VERSION = -2

    def __bool__(self) -> bool:
        return self.value > 0


@dataclass(frozen=True)
class AvailabilityReport:
    """An availability with the reason behind it (the ImportError text, the license found)."""

    availability: Availability
    reason: str = ""
    version: str | None = None

    def __bool__(self) -> bool:
        return bool(self.availability)


@dataclass(frozen=True)
class SolverCapabilities:
    """What one solver does through one backend.

    ``layer_name`` is the name the modelling layer uses (``cp.HIGHS``, Pyomo's ``scip_direct``);
    ``module`` is the Python module that must import for the solver to be there.
    """

    backend: str
    solver: str
    layer_name: str
    module: str
    lp: bool = True
    milp: bool = False
    qp: bool = False
    miqp: bool = False
    time_limit: bool = False
    gap: bool = False
    threads: bool = False
    note: str = ""

    def supports(self, problem_class: ProblemClass) -> bool:
        """Natively, without a strategy."""
        return {
            ProblemClass.LP: self.lp,
            ProblemClass.MILP: self.milp,
            ProblemClass.QP: self.qp,
            ProblemClass.MIQP: self.miqp,
        }[problem_class]

    @property
    def miqp_via_milp_qp(self) -> bool:
        """Whether the ``milp+qp`` strategy can serve a MIQP on this solver."""
        return self.milp and self.qp


def import_report(module: str) -> AvailabilityReport:
    """Import ``module``; NOT_FOUND with the ImportError text when it fails."""
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        return AvailabilityReport(Availability.NOT_FOUND, str(exc))
    except Exception as exc:  # a broken install raises anything at import
        return AvailabilityReport(
            Availability.BAD_VERSION, f"importing {module} failed: {type(exc).__name__}: {exc}"
        )
    version = getattr(mod, "__version__", None)
    if version is None:
        version = _distribution_version(module)
    return AvailabilityReport(Availability.FULL, "", None if version is None else str(version))


@functools.cache
def _distribution_version(module: str) -> str | None:
    import importlib.metadata as md

    top = module.split(".")[0]
    for dist in md.packages_distributions().get(top, []):
        try:
            return md.version(dist)
        except md.PackageNotFoundError:
            continue
    return None


@dataclass(frozen=True)
class RestrictedLicenseLimits:
    """Size limits of Gurobi's pip ("restricted") license, measured with gurobipy 14."""

    variables: int = 2000
    constraints: int = 2000
    variables_if_quadratic: int = 200

    def describe(self) -> str:
        return (
            f"Gurobi's restricted license allows {self.variables} variables/constraints "
            f"({self.variables_if_quadratic} variables when the objective is quadratic)"
        )

    def exceeded(self, num_vars: int, num_rows: int, quadratic: bool) -> bool:
        max_vars = self.variables_if_quadratic if quadratic else self.variables
        return num_vars > max_vars or num_rows > self.constraints

    def message(self, num_vars: int, num_rows: int, where: str = "") -> str:
        return (
            f"{self.describe()}; this model has {num_vars} variables and {num_rows} constraints"
            f"{where}. Install a full Gurobi license (https://www.gurobi.com/academia/) or use "
            "solver='highs' or 'scip'"
        )


GUROBI_RESTRICTED = RestrictedLicenseLimits()
GUROBI_SIZE_LIMIT_ERRNO = 10010


def is_gurobi_size_error(exc: BaseException) -> bool:
    """Whether an exception (or its cause chain) is Gurobi's 'model too large' error."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if getattr(e, "errno", None) == GUROBI_SIZE_LIMIT_ERRNO or "size-limited license" in str(e):
            return True
        e = e.__cause__ or e.__context__
    return False


@functools.cache
def gurobi_report() -> AvailabilityReport:
    """Import gurobipy and find which license it has, by solving an empty 2001-column model."""
    base = import_report("gurobipy")
    if not base:
        return base
    import gurobipy as gp

    version = ".".join(map(str, gp.gurobi.version()))
    try:
        env = gp.Env(empty=True)
        env.setParam("OutputFlag", 0)
        env.start()
    except gp.GurobiError as exc:
        return AvailabilityReport(
            Availability.BAD_LICENSE, f"no usable Gurobi license: {exc}", version
        )
    try:
        with gp.Model(env=env) as m:
            m.addVars(GUROBI_RESTRICTED.variables + 1)
            m.optimize()
    except gp.GurobiError as exc:
        if exc.errno == GUROBI_SIZE_LIMIT_ERRNO:
            return AvailabilityReport(
                Availability.LICENSE_LIMITED, GUROBI_RESTRICTED.describe(), version
            )
        return AvailabilityReport(
            Availability.BAD_LICENSE, f"Gurobi license check failed: {exc}", version
        )
    finally:
        env.dispose()
    return AvailabilityReport(Availability.FULL, "full license", version)


def check_gurobi_size(model: FlatModel, report: AvailabilityReport) -> None:
    """Refuse, before building anything, a model that Gurobi's restricted license cannot take."""
    from m3pdsl.backends.result import LicenseLimitError

    if report.availability is not Availability.LICENSE_LIMITED:
        return
    stats = model.stats()
    if GUROBI_RESTRICTED.exceeded(stats.num_vars, stats.num_rows, model.has_quadratic):
        raise LicenseLimitError(GUROBI_RESTRICTED.message(stats.num_vars, stats.num_rows))

"""Pytest parameters for every known (backend, solver) pair; missing ones skip with their reason."""

import pytest

from m3pdsl.backends import solver_table
from m3pdsl.model import ProblemClass


def pair_params(problem_class: ProblemClass, native_only: bool = False) -> list:
    """One ``pytest.param((backend, solver))`` per pair that takes ``problem_class``."""
    params = []
    for row in solver_table():
        takes = {
            ProblemClass.LP: row.lp,
            ProblemClass.MILP: row.milp,
            ProblemClass.QP: row.qp,
            ProblemClass.MIQP: row.miqp if native_only else row.miqp_strategy != "-",
        }[problem_class]
        if not takes:
            continue
        marks = []
        if not row.installed:
            reason = f"{row.backend}/{row.solver} {row.availability.name}: {row.reason}"
            marks.append(pytest.mark.skip(reason=reason))
        params.append(
            pytest.param((row.backend, row.solver), id=f"{row.backend}-{row.solver}", marks=marks)
        )
    return params

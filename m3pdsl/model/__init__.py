"""Backend-neutral flat MIP (the FlatZinc of m3pdsl): variable blocks, sparse rows, objective terms."""

from m3pdsl.model.flat import (
    ConstantTerm,
    ConstraintBlock,
    FlatModel,
    LinearTerm,
    ModelArrays,
    ModelError,
    ModelStats,
    ProblemClass,
    Sense,
    SumSquaresTerm,
    VarBlock,
    VarKind,
    Violation,
)

__all__ = [
    "ConstantTerm",
    "ConstraintBlock",
    "FlatModel",
    "LinearTerm",
    "ModelArrays",
    "ModelError",
    "ModelStats",
    "ProblemClass",
    "Sense",
    "SumSquaresTerm",
    "VarBlock",
    "VarKind",
    "Violation",
]

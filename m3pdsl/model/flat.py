"""The flat MIP: named variable blocks, blocks of sparse rows, a linear plus sum-of-squares objective.

Primitives write into a :class:`FlatModel` in bulk (one call per block of rows, never one scalar
at a time); backends read it back either block by block or stacked into :class:`ModelArrays`.
The model knows nothing about solvers.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np
import scipy.sparse as sp

if TYPE_CHECKING:
    from os import PathLike


class ModelError(ValueError):
    """A flat model was built or used inconsistently (bad shape, duplicate name, non-convexity)."""


class VarKind(enum.StrEnum):
    """Domain of a variable block."""

    CONTINUOUS = "continuous"
    BINARY = "binary"
    INTEGER = "integer"

    @property
    def is_integral(self) -> bool:
        return self is not VarKind.CONTINUOUS


class Sense(enum.StrEnum):
    """Direction of optimization."""

    MINIMIZE = "minimize"
    MAXIMIZE = "maximize"


class ProblemClass(enum.StrEnum):
    """What kind of program a model is; decides which solvers may take it."""

    LP = "LP"
    MILP = "MILP"
    QP = "QP"
    MIQP = "MIQP"

    @property
    def has_integers(self) -> bool:
        return self in (ProblemClass.MILP, ProblemClass.MIQP)

    @property
    def is_quadratic(self) -> bool:
        return self in (ProblemClass.QP, ProblemClass.MIQP)


ROW_SENSES = ("<=", "==", ">=")


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class VarBlock:
    """A named block of variables occupying columns ``offset .. offset+size`` of the model.

    Handles are immutable and shared with the models derived from a model
    (:meth:`FlatModel.linearized` appends columns after them; :meth:`FlatModel.with_integers_fixed`
    and :meth:`FlatModel.relaxed` swap in same-named copies at the same offset), so one handle
    reads the same entries out of a solution of any of them.
    """

    name: str
    shape: tuple[int, ...]
    kind: VarKind
    lb: np.ndarray = field(repr=False)
    ub: np.ndarray = field(repr=False)
    offset: int
    family: object = field(default=None, repr=False, compare=False)
    """Token of the model that created the block, shared by the models derived from it."""

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    @property
    def columns(self) -> slice:
        """The block's global columns as a slice."""
        return slice(self.offset, self.offset + self.size)

    @property
    def index(self) -> np.ndarray:
        """Global column index of every entry, with the block's shape (C order)."""
        return np.arange(self.offset, self.offset + self.size, dtype=np.int64).reshape(self.shape)

    def __getitem__(self, key: Any) -> np.ndarray:
        """Global column indices of a sub-block, e.g. ``block[:, 0]``."""
        return np.asarray(self.index[key], dtype=np.int64)

    def take(self, x: np.ndarray) -> np.ndarray:
        """This block's entries of a full solution vector, shaped like the block."""
        x = np.asarray(x, dtype=float)
        return x[self.offset : self.offset + self.size].reshape(self.shape)


@dataclass(frozen=True, eq=False)
class ConstraintBlock:
    """A named block of rows ``A x (<=|==|>=) b`` stored as ``lb <= A x <= ub``.

    ``A`` has as many columns as the model had when the block was added; later columns are zero.
    """

    name: str
    A: sp.csr_matrix = field(repr=False)
    lb: np.ndarray = field(repr=False)
    ub: np.ndarray = field(repr=False)
    sense: str
    row_offset: int

    @property
    def num_rows(self) -> int:
        return self.A.shape[0]

    @property
    def rows(self) -> slice:
        return slice(self.row_offset, self.row_offset + self.num_rows)

    def matrix(self, num_cols: int) -> sp.csr_matrix:
        """``A`` widened to ``num_cols`` columns (no copy of the data)."""
        A = self.A
        return sp.csr_matrix((A.data, A.indices, A.indptr), shape=(A.shape[0], num_cols))


@dataclass(frozen=True, eq=False)
class LinearTerm:
    """Objective term ``sum(coef[i] * x[col[i]])`` (weight already applied)."""

    name: str
    cols: np.ndarray = field(repr=False)
    coefs: np.ndarray = field(repr=False)


@dataclass(frozen=True, eq=False)
class SumSquaresTerm:
    """Objective term ``weight * ||A x - b||^2``; convex when minimizing with weight >= 0."""

    name: str
    A: sp.csr_matrix = field(repr=False)
    b: np.ndarray = field(repr=False)
    weight: float

    @property
    def num_rows(self) -> int:
        return self.A.shape[0]

    def matrix(self, num_cols: int) -> sp.csr_matrix:
        A = self.A
        return sp.csr_matrix((A.data, A.indices, A.indptr), shape=(A.shape[0], num_cols))


@dataclass(frozen=True, eq=False)
class ConstantTerm:
    """Objective term that is a plain number."""

    name: str
    value: float


ObjectiveTerm: TypeAlias = LinearTerm | SumSquaresTerm | ConstantTerm
Target: TypeAlias = "VarBlock | np.ndarray | Sequence[int] | int"
Terms: TypeAlias = "Sequence[tuple[Target, Any]]"


@dataclass(frozen=True)
class ModelStats:
    """Sizes of a flat model."""

    num_vars: int
    num_continuous: int
    num_binary: int
    num_integer: int
    num_rows: int
    num_equalities: int
    num_nonzeros: int
    num_square_rows: int
    num_var_blocks: int
    num_constraint_blocks: int
    problem_class: ProblemClass

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["problem_class"] = self.problem_class.value
        return d


@dataclass(frozen=True)
class Violation:
    """Largest violations of a point: rows, column bounds, integrality (all >= 0)."""

    rows: float
    bounds: float
    integrality: float

    @property
    def worst(self) -> float:
        return max(self.rows, self.bounds, self.integrality)


@dataclass(frozen=True, eq=False)
class ModelArrays:
    """A flat model stacked into arrays, the form most solver APIs take.

    The objective is ``c0 + c @ x + sum_k sq_w[k] * (sq_A[k] @ x - sq_b[k])**2`` to be minimized
    or maximized (``sense``); rows are ``row_lb <= A @ x <= row_ub`` (equalities have
    ``row_lb == row_ub``); ``integrality[j]`` is true for binary and integer columns.
    """

    A: sp.csr_matrix
    row_lb: np.ndarray
    row_ub: np.ndarray
    col_lb: np.ndarray
    col_ub: np.ndarray
    integrality: np.ndarray
    c: np.ndarray
    c0: float
    sq_A: sp.csr_matrix
    sq_b: np.ndarray
    sq_w: np.ndarray
    sense: Sense
    col_names: tuple[str, ...]
    row_names: tuple[str, ...]

    @property
    def num_cols(self) -> int:
        return self.A.shape[1]

    @property
    def num_rows(self) -> int:
        return self.A.shape[0]

    @property
    def has_quadratic(self) -> bool:
        return bool(self.sq_A.nnz) and bool(np.any(self.sq_w != 0))

    def quadratic_form(self) -> tuple[sp.csc_matrix, np.ndarray, float]:
        """``(P, q, r)`` with objective ``0.5 x'Px + q'x + r`` (P symmetric, sparse)."""
        W = sp.diags(self.sq_w)
        F = self.sq_A
        P = (2.0 * (F.T @ W @ F)).tocsc()
        P.sum_duplicates()
        P.eliminate_zeros()
        q = self.c - 2.0 * (F.T @ (self.sq_w * self.sq_b))
        r = self.c0 + float(np.sum(self.sq_w * self.sq_b**2))
        return P, np.asarray(q, dtype=float), r


def _as_shape(shape: int | Sequence[int]) -> tuple[int, ...]:
    if isinstance(shape, int | np.integer):
        shape = (int(shape),)
    out = tuple(int(s) for s in shape)
    if any(s < 0 for s in out):
        raise ModelError(f"shape {out} has a negative dimension")
    return out


def _bound_array(value: Any, shape: tuple[int, ...], what: str, block: str) -> np.ndarray:
    try:
        a = np.broadcast_to(np.asarray(value, dtype=float), shape)
    except ValueError:
        raise ModelError(
            f"variable block '{block}': {what} of shape {np.shape(value)} does not fit the "
            f"block's shape {shape}"
        ) from None
    if np.isnan(a).any():
        raise ModelError(f"variable block '{block}': {what} contains NaN")
    return _readonly(np.array(a, dtype=float).reshape(-1))


def _as_csr(A: Any, what: str) -> sp.csr_matrix:
    if sp.issparse(A):
        M = sp.csr_matrix(A, dtype=float, copy=True)
    else:
        arr = np.asarray(A, dtype=float)
        if arr.ndim != 2:
            raise ModelError(f"{what}: expected a 2-D matrix, got an array of shape {arr.shape}")
        M = sp.csr_matrix(arr)
    M.sum_duplicates()
    M.eliminate_zeros()
    if M.nnz and not np.isfinite(M.data).all():
        raise ModelError(f"{what}: the matrix has non-finite coefficients")
    return M


class FlatModel:
    """A backend-neutral mixed-integer program with a linear plus convex quadratic objective.

    Built in bulk by primitives; solved by :mod:`m3pdsl.backends`; written as LP/MPS through
    HiGHS.  Names of variable blocks, constraint blocks and objective terms are unique within
    their kind.
    """

    def __init__(self, name: str = "model", sense: Sense | str = Sense.MINIMIZE) -> None:
        self.name = name
        self._sense = Sense(sense)
        self._var_blocks: dict[str, VarBlock] = {}
        self._constraint_blocks: dict[str, ConstraintBlock] = {}
        self._objective: dict[str, ObjectiveTerm] = {}
        self._quantities: dict[str, VarBlock] = {}
        self._num_vars = 0
        self._num_rows = 0
        self._family = object()
        self.call_log: list[str] = []

    # -- basic properties -------------------------------------------------------------------

    @property
    def sense(self) -> Sense:
        return self._sense

    @sense.setter
    def sense(self, value: Sense | str) -> None:
        try:
            self._sense = Sense(value)
        except ValueError:
            raise ModelError(f"unknown sense {value!r}; use 'minimize' or 'maximize'") from None

    @property
    def num_vars(self) -> int:
        return self._num_vars

    @property
    def num_rows(self) -> int:
        return self._num_rows

    @property
    def var_blocks(self) -> tuple[VarBlock, ...]:
        return tuple(self._var_blocks.values())

    @property
    def constraint_blocks(self) -> tuple[ConstraintBlock, ...]:
        return tuple(self._constraint_blocks.values())

    @property
    def objective_terms(self) -> tuple[ObjectiveTerm, ...]:
        return tuple(self._objective.values())

    @property
    def quantities(self) -> Mapping[str, VarBlock]:
        """Mission quantity name (e.g. ``"drone.control_points"``) -> the block holding it."""
        return MappingProxyType(self._quantities)

    def __repr__(self) -> str:
        s = self.stats()
        return (
            f"FlatModel({self.name!r}, {s.problem_class.value}, {s.num_vars} vars "
            f"({s.num_binary} bin, {s.num_integer} int), {s.num_rows} rows, {s.num_nonzeros} nnz)"
        )

    # -- building -----------------------------------------------------------------------------

    def log_call(self, name: str) -> None:
        """Record that a primitive named ``name`` wrote into this model (the run log)."""
        self.call_log.append(str(name))

    def block(self, name: str) -> VarBlock:
        """The variable block called ``name``."""
        try:
            return self._var_blocks[name]
        except KeyError:
            raise ModelError(self._unknown("variable block", name, self._var_blocks)) from None

    def constraint_block(self, name: str) -> ConstraintBlock:
        try:
            return self._constraint_blocks[name]
        except KeyError:
            raise ModelError(
                self._unknown("constraint block", name, self._constraint_blocks)
            ) from None

    @staticmethod
    def _unknown(what: str, name: str, known: Iterable[str]) -> str:
        known = list(known)
        close = difflib.get_close_matches(name, known, n=3)
        hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        return f"no {what} named {name!r}{hint}"

    def add_vars(
        self,
        name: str,
        shape: int | Sequence[int] = (),
        kind: VarKind | str = VarKind.CONTINUOUS,
        lb: Any = -np.inf,
        ub: Any = np.inf,
        quantity: str | None = None,
    ) -> VarBlock:
        """Add a block of variables and return its handle.

        ``lb``/``ub`` broadcast to ``shape``; binary blocks are clipped to ``[0, 1]``.
        ``quantity`` also binds the block to a mission quantity name.
        """
        if not isinstance(name, str) or not name:
            raise ModelError(f"a variable block needs a non-empty name, got {name!r}")
        if name in self._var_blocks:
            raise ModelError(
                f"variable block {name!r} already exists (columns "
                f"{self._var_blocks[name].columns.start}..{self._var_blocks[name].columns.stop - 1})"
                "; give each block its own name"
            )
        try:
            kind = VarKind(kind)
        except ValueError:
            raise ModelError(
                f"variable block {name!r}: unknown kind {kind!r}; use one of "
                f"{', '.join(k.value for k in VarKind)}"
            ) from None
        shape_t = _as_shape(shape)
        lo = _bound_array(lb, shape_t, "lb", name)
        hi = _bound_array(ub, shape_t, "ub", name)
        if kind is VarKind.BINARY:
            lo = _readonly(np.maximum(lo, 0.0))
            hi = _readonly(np.minimum(hi, 1.0))
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            i = int(bad[0])
            raise ModelError(
                f"variable block {name!r}: lb > ub at flat entry {i} ({lo[i]} > {hi[i]}) "
                f"and {bad.size - 1} more"
            )
        block = VarBlock(name, shape_t, kind, lo, hi, self._num_vars, self._family)
        self._var_blocks[name] = block
        self._num_vars += block.size
        if quantity is not None:
            self.bind_quantity(quantity, block)
        return block

    def bind_quantity(self, quantity: str, block: VarBlock) -> None:
        """Map a mission quantity name to a block so a solution can be read back by name."""
        self._check_own_block(block)
        if quantity in self._quantities and self._quantities[quantity] is not block:
            raise ModelError(
                f"quantity {quantity!r} is already bound to block "
                f"{self._quantities[quantity].name!r}"
            )
        self._quantities[quantity] = block

    def _check_own_block(self, block: VarBlock) -> None:
        own = self._var_blocks.get(block.name)
        if (
            own is None
            or block.family is not self._family
            or own.offset != block.offset
            or own.shape != block.shape
        ):
            raise ModelError(
                f"variable block {block.name!r} does not belong to model {self.name!r}"
            )

    def _columns(self, target: Target, what: str) -> np.ndarray:
        if isinstance(target, VarBlock):
            self._check_own_block(target)
            return np.arange(target.offset, target.offset + target.size, dtype=np.int64)
        idx = np.asarray(target)
        if idx.dtype.kind not in "iu":
            raise ModelError(
                f"{what}: a term's target must be a VarBlock or an integer index array, "
                f"got dtype {idx.dtype}"
            )
        idx = idx.reshape(-1).astype(np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= self._num_vars):
            raise ModelError(
                f"{what}: column index out of range [0, {self._num_vars}) "
                f"(min {idx.min()}, max {idx.max()})"
            )
        return idx

    def _terms_matrix(self, terms: Terms, what: str) -> sp.csr_matrix:
        """Build the matrix over global columns from ``[(target, coefficient), ...]``.

        A coefficient is a scalar (``c * I``, one row per target entry) or a 2-D matrix of
        shape ``(rows, target size)``.  For an elementwise coefficient vector use
        ``scipy.sparse.diags(v)``; for a single row use ``v[None, :]``.
        """
        if not terms:
            raise ModelError(f"{what}: needs at least one (target, coefficient) term")
        pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        num_rows: int | None = None
        for k, term in enumerate(terms):
            try:
                target, coef = term
            except (TypeError, ValueError):
                raise ModelError(
                    f"{what}: term {k} must be a (target, coefficient) pair, got {term!r}"
                ) from None
            cols = self._columns(target, f"{what}, term {k}")
            if np.isscalar(coef) or (isinstance(coef, np.ndarray) and coef.ndim == 0):
                c = float(coef)
                if not math.isfinite(c):
                    raise ModelError(f"{what}, term {k}: coefficient {c} is not finite")
                M = sp.coo_matrix(
                    (np.full(cols.size, c), (np.arange(cols.size), np.arange(cols.size))),
                    shape=(cols.size, cols.size),
                )
            else:
                if not sp.issparse(coef) and np.ndim(coef) != 2:
                    raise ModelError(
                        f"{what}, term {k}: coefficient must be a scalar or a 2-D matrix "
                        f"(rows x {cols.size}), got shape {np.shape(coef)}; for elementwise "
                        "coefficients use scipy.sparse.diags(v), for one row use v[None, :]"
                    )
                M = _as_csr(coef, f"{what}, term {k}").tocoo()
                if M.shape[1] != cols.size:
                    raise ModelError(
                        f"{what}, term {k}: coefficient has {M.shape[1]} columns but the target "
                        f"has {cols.size} entries"
                    )
            if num_rows is None:
                num_rows = M.shape[0]
            elif M.shape[0] != num_rows:
                raise ModelError(
                    f"{what}, term {k}: {M.shape[0]} rows, but earlier terms have {num_rows}"
                )
            pieces.append((M.data, M.row, cols[M.col]))
        assert num_rows is not None
        data = np.concatenate([p[0] for p in pieces])
        rows = np.concatenate([p[1] for p in pieces])
        cols_all = np.concatenate([p[2] for p in pieces])
        return sp.csr_matrix((data, (rows, cols_all)), shape=(num_rows, self._num_vars))

    def add_rows(self, name: str, A: Any, sense: str, b: Any) -> ConstraintBlock:
        """Add the rows ``A x (<=|==|>=) b``; ``A`` is over the global columns (sparse or dense).

        ``A`` may have fewer columns than the model (columns added later are zero in it).
        """
        if not isinstance(name, str) or not name:
            raise ModelError(f"a constraint block needs a non-empty name, got {name!r}")
        if name in self._constraint_blocks:
            raise ModelError(
                f"constraint block {name!r} already exists; give each block its own name"
            )
        if sense not in ROW_SENSES:
            raise ModelError(
                f"constraint block {name!r}: unknown sense {sense!r}; use one of {', '.join(ROW_SENSES)}"
            )
        M = _as_csr(A, f"constraint block {name!r}")
        if M.shape[1] > self._num_vars:
            raise ModelError(
                f"constraint block {name!r}: matrix has {M.shape[1]} columns but the model has "
                f"{self._num_vars} variables"
            )
        m = M.shape[0]
        try:
            rhs = np.broadcast_to(np.asarray(b, dtype=float).reshape(-1), (m,)).copy()
        except ValueError:
            raise ModelError(
                f"constraint block {name!r}: right-hand side has {np.size(b)} entries for {m} rows"
            ) from None
        if np.isnan(rhs).any():
            raise ModelError(f"constraint block {name!r}: right-hand side contains NaN")
        bad = {"<=": -np.inf, ">=": np.inf}.get(sense)
        if (sense == "==" and not np.isfinite(rhs).all()) or (
            bad is not None and (rhs == bad).any()
        ):
            raise ModelError(
                f"constraint block {name!r}: right-hand side {bad if bad is not None else 'inf'} "
                f"makes a '{sense}' row infeasible"
            )
        if sense == "<=":
            lo, hi = np.full(m, -np.inf), rhs
        elif sense == ">=":
            lo, hi = rhs, np.full(m, np.inf)
        else:
            lo, hi = rhs, rhs.copy()
        M = sp.csr_matrix((M.data, M.indices, M.indptr), shape=(m, self._num_vars))
        for arr in (M.data, M.indices, M.indptr):
            arr.setflags(write=False)
        blk = ConstraintBlock(name, M, _readonly(lo), _readonly(hi), sense, self._num_rows)
        self._constraint_blocks[name] = blk
        self._num_rows += m
        return blk

    def add_constraint(self, name: str, terms: Terms, sense: str, rhs: Any) -> ConstraintBlock:
        """Add rows ``sum_k C_k x[target_k] (<=|==|>=) rhs`` from ``[(target_k, C_k), ...]``.

        A target is a :class:`VarBlock` or an integer array of global column indices; ``C_k`` is
        a scalar (``c * I``) or a matrix with one column per target entry (C order).
        """
        A = self._terms_matrix(terms, f"constraint block {name!r}")
        return self.add_rows(name, A, sense, rhs)

    def _check_objective_name(self, name: str) -> None:
        if not isinstance(name, str) or not name:
            raise ModelError(f"an objective term needs a non-empty name, got {name!r}")
        if name in self._objective:
            raise ModelError(f"objective term {name!r} already exists; give each term its own name")

    def add_linear_objective(self, name: str, c_terms: Terms, weight: float = 1.0) -> LinearTerm:
        """Add ``weight * sum_k c_k . x[target_k]``; ``c_k`` is a scalar or one value per entry."""
        self._check_objective_name(name)
        what = f"objective term {name!r}"
        if not c_terms:
            raise ModelError(f"{what}: needs at least one (target, coefficients) term")
        cols_l, vals_l = [], []
        for k, (target, coef) in enumerate(c_terms):
            cols = self._columns(target, f"{what}, term {k}")
            vals = np.asarray(coef, dtype=float).reshape(-1)
            if vals.size == 1:
                vals = np.full(cols.size, vals[0])
            elif vals.size != cols.size:
                raise ModelError(
                    f"{what}, term {k}: {vals.size} coefficients for {cols.size} target entries"
                )
            cols_l.append(cols)
            vals_l.append(vals * float(weight))
        cols = np.concatenate(cols_l)
        vals = np.concatenate(vals_l)
        if not np.isfinite(vals).all():
            raise ModelError(f"{what}: coefficients are not finite")
        term = LinearTerm(name, _readonly(cols), _readonly(vals))
        self._objective[name] = term
        return term

    def add_sum_squares(
        self, name: str, A: Any, b: Any = 0.0, weight: float = 1.0
    ) -> SumSquaresTerm:
        """Add ``weight * ||A x - b||^2``.

        ``A`` is a matrix over the global columns, or a list of ``(target, coefficient)`` terms
        as in :meth:`add_constraint`.  Convexity needs ``weight >= 0`` when minimizing and
        ``weight <= 0`` when maximizing; it is checked when the model is used.
        """
        self._check_objective_name(name)
        what = f"objective term {name!r}"
        if isinstance(A, list | tuple):
            M = self._terms_matrix(A, what)
        else:
            M = _as_csr(A, what)
            if M.shape[1] > self._num_vars:
                raise ModelError(
                    f"{what}: matrix has {M.shape[1]} columns but the model has {self._num_vars}"
                )
            M = sp.csr_matrix((M.data, M.indices, M.indptr), shape=(M.shape[0], self._num_vars))
        try:
            bb = np.broadcast_to(np.asarray(b, dtype=float).reshape(-1), (M.shape[0],)).copy()
        except ValueError:
            raise ModelError(f"{what}: b has {np.size(b)} entries for {M.shape[0]} rows") from None
        w = float(weight)
        if not (math.isfinite(w) and np.isfinite(bb).all()):
            raise ModelError(f"{what}: weight and b must be finite")
        term = SumSquaresTerm(name, M, _readonly(bb), w)
        self._objective[name] = term
        return term

    def add_objective_constant(self, name: str, value: float) -> ConstantTerm:
        """Add a constant to the objective."""
        self._check_objective_name(name)
        v = float(value)
        if not math.isfinite(v):
            raise ModelError(f"objective term {name!r}: constant {v} is not finite")
        term = ConstantTerm(name, v)
        self._objective[name] = term
        return term

    # -- inspection -----------------------------------------------------------------------------

    @property
    def has_integers(self) -> bool:
        return any(b.kind.is_integral and b.size for b in self._var_blocks.values())

    @property
    def has_quadratic(self) -> bool:
        return any(
            isinstance(t, SumSquaresTerm) and t.weight != 0 and t.A.nnz
            for t in self._objective.values()
        )

    def problem_class(self) -> ProblemClass:
        if self.has_quadratic:
            return ProblemClass.MIQP if self.has_integers else ProblemClass.QP
        return ProblemClass.MILP if self.has_integers else ProblemClass.LP

    def check_convex(self) -> None:
        """Raise :class:`ModelError` if a sum-of-squares weight makes the objective non-convex."""
        sign = 1.0 if self._sense is Sense.MINIMIZE else -1.0
        for t in self._objective.values():
            if isinstance(t, SumSquaresTerm) and sign * t.weight < 0:
                need = ">= 0" if sign > 0 else "<= 0"
                raise ModelError(
                    f"objective term {t.name!r} has weight {t.weight} but {self._sense.value} needs "
                    f"weight {need} for a convex problem"
                )

    def stats(self) -> ModelStats:
        """Counts of variables by kind, rows, nonzeros."""
        counts = dict.fromkeys(VarKind, 0)
        for b in self._var_blocks.values():
            counts[b.kind] += b.size
        blocks = self._constraint_blocks.values()
        return ModelStats(
            num_vars=self._num_vars,
            num_continuous=counts[VarKind.CONTINUOUS],
            num_binary=counts[VarKind.BINARY],
            num_integer=counts[VarKind.INTEGER],
            num_rows=self._num_rows,
            num_equalities=sum(b.num_rows for b in blocks if b.sense == "=="),
            num_nonzeros=sum(b.A.nnz for b in blocks),
            num_square_rows=sum(
                t.num_rows for t in self._objective.values() if isinstance(t, SumSquaresTerm)
            ),
            num_var_blocks=len(self._var_blocks),
            num_constraint_blocks=len(self._constraint_blocks),
            problem_class=self.problem_class(),
        )

    def column_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        blocks = list(self._var_blocks.values())
        if not blocks:
            return np.zeros(0), np.zeros(0)
        return np.concatenate([b.lb for b in blocks]), np.concatenate([b.ub for b in blocks])

    def integrality(self) -> np.ndarray:
        """Boolean vector: true for binary and integer columns."""
        out = np.zeros(self._num_vars, dtype=bool)
        for b in self._var_blocks.values():
            if b.kind.is_integral:
                out[b.columns] = True
        return out

    def linear_objective(self) -> tuple[np.ndarray, float]:
        """``(c, c0)``: the linear objective vector and constant (sum-of-squares excluded)."""
        c = np.zeros(self._num_vars)
        c0 = 0.0
        for t in self._objective.values():
            if isinstance(t, LinearTerm):
                np.add.at(c, t.cols, t.coefs)
            elif isinstance(t, ConstantTerm):
                c0 += t.value
        return c, c0

    def sum_squares_terms(self) -> tuple[SumSquaresTerm, ...]:
        return tuple(t for t in self._objective.values() if isinstance(t, SumSquaresTerm))

    def column_names(self) -> tuple[str, ...]:
        """File-safe, unique column names: ``block#i#j`` (characters outside ``[A-Za-z0-9_.]`` -> ``_``)."""
        names: list[str] = []
        for base, b in zip(_safe_names(self._var_blocks), self._var_blocks.values(), strict=True):
            if b.shape == ():
                names.append(base)
            else:
                names.extend(base + "#" + "#".join(map(str, ix)) for ix in np.ndindex(*b.shape))
        return tuple(names)

    def row_names(self) -> tuple[str, ...]:
        names: list[str] = []
        for base, b in zip(
            _safe_names(self._constraint_blocks), self._constraint_blocks.values(), strict=True
        ):
            names.extend(f"{base}#{i}" for i in range(b.num_rows))
        return tuple(names)

    def to_arrays(self, names: bool = False) -> ModelArrays:
        """Stack every block into one CSR matrix with row/column bounds, integrality and objective.

        Column and row names are only built when ``names`` is true (they cost time on big models).
        """
        self.check_convex()
        n = self._num_vars
        blocks = list(self._constraint_blocks.values())
        if blocks:
            A = sp.vstack([b.matrix(n) for b in blocks], format="csr")
            row_lb = np.concatenate([b.lb for b in blocks])
            row_ub = np.concatenate([b.ub for b in blocks])
        else:
            A = sp.csr_matrix((0, n))
            row_lb = row_ub = np.zeros(0)
        col_lb, col_ub = self.column_bounds()
        c, c0 = self.linear_objective()
        sq = [t for t in self.sum_squares_terms() if t.weight != 0]
        if sq:
            sq_A = sp.vstack([t.matrix(n) for t in sq], format="csr")
            sq_b = np.concatenate([t.b for t in sq])
            sq_w = np.concatenate([np.full(t.num_rows, t.weight) for t in sq])
        else:
            sq_A = sp.csr_matrix((0, n))
            sq_b = sq_w = np.zeros(0)
        return ModelArrays(
            A=A,
            row_lb=row_lb,
            row_ub=row_ub,
            col_lb=col_lb,
            col_ub=col_ub,
            integrality=self.integrality(),
            c=c,
            c0=c0,
            sq_A=sq_A,
            sq_b=sq_b,
            sq_w=sq_w,
            sense=self._sense,
            col_names=self.column_names() if names else (),
            row_names=self.row_names() if names else (),
        )

    def objective_value(self, x: np.ndarray) -> float:
        """The objective at a full solution vector ``x``."""
        x = self._check_x(x)
        c, c0 = self.linear_objective()
        val = c0 + float(c @ x)
        for t in self.sum_squares_terms():
            r = t.matrix(x.size) @ x - t.b
            val += t.weight * float(r @ r)
        return val

    def violation(self, x: np.ndarray) -> Violation:
        """Largest row, bound and integrality violation of ``x`` (absolute)."""
        x = self._check_x(x)
        rows = 0.0
        for b in self._constraint_blocks.values():
            ax = b.matrix(x.size) @ x
            rows = max(rows, float(np.max(np.maximum(b.lb - ax, ax - b.ub), initial=0.0)))
        lb, ub = self.column_bounds()
        bounds = float(np.max(np.maximum(lb - x, x - ub), initial=0.0))
        xi = x[self.integrality()]
        integ = float(np.max(np.abs(xi - np.rint(xi)), initial=0.0))
        return Violation(rows, bounds, integ)

    def _check_x(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != self._num_vars:
            raise ModelError(f"solution has {x.size} entries but the model has {self._num_vars}")
        return x

    # -- derived models -------------------------------------------------------------------------

    def _derived(self, suffix: str) -> FlatModel:
        m = FlatModel(f"{self.name}.{suffix}", self._sense)
        m._var_blocks = dict(self._var_blocks)
        m._constraint_blocks = dict(self._constraint_blocks)
        m._objective = dict(self._objective)
        m._quantities = dict(self._quantities)
        m._num_vars = self._num_vars
        m._num_rows = self._num_rows
        m._family = self._family
        m.call_log = list(self.call_log)
        return m

    def _fresh(self, base: str, taken: Mapping[str, Any]) -> str:
        name, k = base, 1
        while name in taken:
            name, k = f"{base}~{k}", k + 1
        return name

    def linearized(self) -> FlatModel:
        """The MILP counterpart: each ``w * ||Ax - b||^2`` becomes ``w * ||Ax - b||_1``.

        Each term gets nonnegative variables ``t`` (block ``<term>.abs``) with
        ``t >= A x - b`` and ``t >= b - A x`` and the objective ``w * sum(t)``.  Feasibility is
        unchanged, so the counterpart is infeasible exactly when the original is.
        """
        self.check_convex()
        m = self._derived("linearized")
        for t in self.sum_squares_terms():
            del m._objective[t.name]
            if t.weight == 0 or t.num_rows == 0:
                continue
            k = t.num_rows
            tv = m.add_vars(m._fresh(f"{t.name}.abs", m._var_blocks), (k,), lb=0.0)
            n = m.num_vars
            F = t.matrix(n)
            eye = sp.csr_matrix(
                (np.ones(k), (np.arange(k), tv.offset + np.arange(k))), shape=(k, n)
            )
            m.add_rows(m._fresh(f"{t.name}.abs_hi", m._constraint_blocks), eye - F, ">=", -t.b)
            m.add_rows(m._fresh(f"{t.name}.abs_lo", m._constraint_blocks), eye + F, ">=", t.b)
            m.add_linear_objective(m._fresh(f"{t.name}.l1", m._objective), [(tv, 1.0)], t.weight)
        return m

    def linearized_point(self, x: np.ndarray) -> np.ndarray:
        """The point of :meth:`linearized` that ``x`` gives: ``x`` with each term's ``t`` at
        ``|Ax - b|`` (a MIP start for the counterpart from a point of this model)."""
        x = self._check_x(x)
        parts = [x]
        for t in self.sum_squares_terms():
            if t.weight == 0 or t.num_rows == 0:
                continue
            parts.append(np.abs(t.matrix(self._num_vars) @ x - t.b))
        return np.concatenate(parts)

    def with_integers_fixed(self, x: np.ndarray) -> FlatModel:
        """A continuous copy with every binary/integer column fixed to ``round(x)``.

        Used to polish a MILP assignment: the result is an LP or convex QP.
        """
        x = self._check_x(x)
        m = self._derived("fixed")
        for name, b in self._var_blocks.items():
            if not b.kind.is_integral:
                continue
            v = np.rint(x[b.columns])
            v = np.clip(v, np.ceil(b.lb - 1e-9), np.floor(b.ub + 1e-9))
            m._var_blocks[name] = VarBlock(
                b.name,
                b.shape,
                VarKind.CONTINUOUS,
                _readonly(v.copy()),
                _readonly(v.copy()),
                b.offset,
            )
        m._quantities = {q: m._var_blocks[b.name] for q, b in self._quantities.items()}
        return m

    def with_columns_fixed(self, cols: np.ndarray, values: np.ndarray) -> FlatModel:
        """A copy with the given columns' bounds set to ``values`` (kinds kept): a partial
        assignment, such as a route's region binaries, for a search to complete. Raises
        ModelError for a value outside a column's bounds."""
        cols = np.asarray(cols, np.int64).reshape(-1)
        values = np.asarray(values, float).reshape(-1)
        if cols.size != values.size:
            raise ModelError(f"{cols.size} columns but {values.size} values")
        if cols.size and (cols.min() < 0 or cols.max() >= self._num_vars):
            raise ModelError(f"a column index is outside the model's {self._num_vars} columns")
        m = self._derived("partly_fixed")
        for name, b in self._var_blocks.items():
            inside = (cols >= b.offset) & (cols < b.offset + b.size)
            if not inside.any():
                continue
            at, v = cols[inside] - b.offset, values[inside]
            lb, ub = b.lb.reshape(-1).copy(), b.ub.reshape(-1).copy()
            if np.any(v < lb[at] - 1e-9) or np.any(v > ub[at] + 1e-9):
                raise ModelError(f"a value fixed in block {name!r} lies outside its bounds")
            lb[at], ub[at] = v, v
            m._var_blocks[name] = dataclasses.replace(
                b, lb=_readonly(lb.reshape(b.lb.shape)), ub=_readonly(ub.reshape(b.ub.shape))
            )
        m._quantities = {q: m._var_blocks[b.name] for q, b in self._quantities.items()}
        return m

    def relaxed(self) -> FlatModel:
        """The continuous relaxation (integrality dropped, bounds kept)."""
        m = self._derived("relaxed")
        for name, b in self._var_blocks.items():
            if b.kind.is_integral:
                m._var_blocks[name] = VarBlock(
                    b.name, b.shape, VarKind.CONTINUOUS, b.lb, b.ub, b.offset
                )
        m._quantities = {q: m._var_blocks[b.name] for q, b in self._quantities.items()}
        return m

    def without_objective(self) -> FlatModel:
        """The feasibility problem: same variables and rows, zero objective."""
        m = self._derived("feasibility")
        m._objective = {}
        return m

    def restricted(self, keep: Callable[[str], bool], suffix: str = "restricted") -> FlatModel:
        """The feasibility problem of some of the rows: every variable with its bounds and
        kind, the constraint blocks whose name ``keep`` accepts (in their order), no objective.

        A relaxation of this model whatever is kept: when it is infeasible, so is this model.
        Used to prove a mission infeasible from one agent's blocks alone."""
        m = self._derived(suffix)
        m._objective = {}
        m._constraint_blocks = {}
        m._num_rows = 0
        for b in self._constraint_blocks.values():
            if keep(b.name):
                m._constraint_blocks[b.name] = ConstraintBlock(
                    b.name, b.A, b.lb, b.ub, b.sense, m._num_rows
                )
                m._num_rows += b.num_rows
        return m

    # -- files ----------------------------------------------------------------------------------

    def write_lp(self, path: str | PathLike[str]) -> None:
        """Write CPLEX LP format (through HiGHS); HiGHS, SCIP and Gurobi read it back."""
        from m3pdsl.model.export import write_model

        write_model(self, path, "lp")

    def write_mps(self, path: str | PathLike[str]) -> None:
        """Write free MPS format (through HiGHS); HiGHS, SCIP and Gurobi read it back."""
        from m3pdsl.model.export import write_model

        write_model(self, path, "mps")


def _safe_names(items: Mapping[str, Any]) -> list[str]:
    out: list[str] = []
    seen: set[str] = set()
    for name in items:
        s = "".join(ch if (ch.isascii() and (ch.isalnum() or ch in "_.")) else "_" for ch in name)
        if (
            not s
            or s[0].isdigit()
            or s[0] == "."
            or (s[0] in "eE" and len(s) > 1 and (s[1].isdigit() or s[1] in "eE"))
        ):
            s = "_" + s
        base, k = s, 1
        while s in seen:
            s, k = f"{base}_{k}", k + 1
        seen.add(s)
        out.append(s)
    return out

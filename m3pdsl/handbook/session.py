"""The per-program session: one flat model, and the CVXPY view of its blocks.

Primitives write variable and constraint blocks into the session's :class:`FlatModel`; the
handbook hands the program one ``cp.Variable`` per variable block (same entries in C order; a
block of more than two dimensions is shown as a matrix whose last axis is the block's, which
keeps CVXPY on its fast 2-D canonicalization) and one ``A @ x (<=|==|>=) b`` per constraint
block, over only the blocks the rows touch. A ``cp.Variable`` of the program's own that is
passed to a handbook function is adopted as a block of its own, so the primitives can write
rows over it as well; the rows are then materialized over that very variable.

The session also keeps the run log: every handbook call, in order (the paper's
``run_log.txt``, read by the API-coverage reward). ``FlatModel.call_log`` holds the same list
(what the primitives log inside a call is replaced by the handbook function's own name).
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from cvxpy.atoms.affine.index import index as cp_index
from cvxpy.atoms.affine.index import special_index as cp_special_index

from m3pdsl.model import ConstraintBlock, FlatModel, LinearTerm, SumSquaresTerm, VarBlock
from m3pdsl.model.flat import ConstantTerm, VarKind

F = TypeVar("F", bound=Callable[..., Any])


class HandbookError(ValueError):
    """A handbook function was called with arguments it cannot use; the message says why."""


class HandbookWarning(UserWarning):
    """A call that runs but probably does not do what the program meant."""


def cp_shape(shape: tuple[int, ...]) -> tuple[int, ...]:
    """The shape of the ``cp.Variable`` that shows a block: the block's own up to 2-D, else
    ``(prod(shape[:-1]), shape[-1])`` (the same entries in C order)."""
    if len(shape) <= 2:
        return shape
    return (int(np.prod(shape[:-1])), shape[-1])


@dataclass
class Agent:
    """What the session knows about one robot's variables (handles into the model)."""

    name: str
    kind: str  # "uav" | "arm" | "gripper" | "biped" | "fingers"
    var_dict: dict[str, Any]
    data: dict[str, Any] = field(default_factory=dict)
    parked: dict[str, list[str]] = field(default_factory=dict)
    """API name -> constraint blocks a primitive wrote early that that API function returns."""


@dataclass
class ObjectiveSpec:
    """Per agent: the objective expression, its L1 counterpart (None where it is already
    linear) and the rows its auxiliary variables need."""

    objective: cp.Minimize
    terms: list[tuple[str, Any, Any, list[cp.Constraint]]]
    names: list[list[str]] = field(default_factory=list)
    """Per term, the names of the flat model's objective terms it is made of."""


class Session:
    """One program's flat model, its CVXPY view, its agents and its run log."""

    def __init__(self, run_log: str | Path | None = None) -> None:
        self.model = FlatModel(name="handbook")
        self.calls: list[str] = []
        self.run_log = Path(run_log) if run_log is not None else None
        if self.run_log is not None:
            self.run_log.write_text("")
        self._vars: dict[str, cp.Variable] = {}
        self._blocks: dict[int, VarBlock] = {}
        self.agents: dict[str, Agent] = {}
        self.agent_of_block: dict[str, str] = {}
        self.open_agents: list[str] = []
        self.workspace: tuple[np.ndarray, np.ndarray] | None = None
        self.objects: list[dict[str, Any]] = []
        self.candidates: list[dict[str, Any]] = []
        self.objectives: dict[int, ObjectiveSpec] = {}
        self.solves: list[dict[str, Any]] = []
        self._counts: dict[str, int] = {}
        # the block each CVXPY constraint of `constraints` shows (kept alive, so ids stay unique)
        self.block_of_constraint: dict[int, tuple[cp.Constraint, str]] = {}
        # where each block goes in the model `solve_problem` solves: (phase, group, role) by
        # block name (see `placed`)
        self.var_place: dict[str, tuple[int, int | None, int]] = {}
        self.row_place: dict[str, tuple[int, int | None, int]] = {}

    @property
    def last_solve(self) -> dict[str, Any] | None:
        """What the last :func:`solve_problem` reported (status, cost, strategy, times)."""
        return self.solves[-1] if self.solves else None

    # -- run log -------------------------------------------------------------------------------

    def log(self, name: str) -> None:
        self.calls.append(name)
        self.model.call_log.append(name)
        if self.run_log is not None:
            with self.run_log.open("a") as f:
                f.write(name + "\n")

    # -- names ---------------------------------------------------------------------------------

    def fresh(self, base: str) -> str:
        """`base0`, `base1`, ...: a new agent or block-group name."""
        k = self._counts.get(base, 0)
        self._counts[base] = k + 1
        return f"{base}{k}"

    def row_name(self, base: str) -> str:
        """A constraint-block name not used yet (`base`, `base~1`, ...)."""
        taken = {b.name for b in self.model.constraint_blocks}
        name, k = base, 1
        while name in taken:
            name, k = f"{base}~{k}", k + 1
        return name

    # -- placement ------------------------------------------------------------------------------

    @contextlib.contextmanager
    def placed(
        self, phase: int, group: tuple[int, int] | None = None, role: int = 0
    ) -> Iterator[None]:
        """Place the blocks written inside: `solve_problem` orders the model it solves by
        (phase, group, role, creation), the order the compiler's lowering writes the same blocks
        in (:data:`PHASES`), so that a program and its mission give the solver one model.

        `group` is the (variable, constraint) block counts when the group's agent was made: its
        blocks go where its first ones went, ordered by `role` (a chain's regions before its
        rotation weights, a gripper's contact selection after its chain). A block keeps the
        place of the innermost `placed` it was written in."""
        nv, nc = len(self.model.var_blocks), len(self.model.constraint_blocks)
        try:
            yield
        finally:
            gv, gc = (None, None) if group is None else group
            for b in self.model.var_blocks[nv:]:
                self.var_place.setdefault(b.name, (phase, gv, role))
            for b in self.model.constraint_blocks[nc:]:
                self.row_place.setdefault(b.name, (phase, gc, role))

    def counts(self) -> tuple[int, int]:
        """(variable blocks, constraint blocks) so far: a group's anchor for `placed`."""
        return len(self.model.var_blocks), len(self.model.constraint_blocks)

    # -- agents --------------------------------------------------------------------------------

    def add_agent(self, agent: Agent, blocks: Iterable[VarBlock]) -> Agent:
        self.agents[agent.name] = agent
        self.open_agents.append(agent.name)
        for b in blocks:
            self.agent_of_block[b.name] = agent.name
        return agent

    def claim(self, agent: Agent, block: VarBlock) -> None:
        self.agent_of_block[block.name] = agent.name

    def agent_of(self, expr: Any, kinds: tuple[str, ...] | None = None) -> Agent | None:
        """The agent owning the session variable `expr` (or the variable an index of it reads)."""
        v = _base_variable(expr)
        if v is None:
            return None
        blk = self._blocks.get(v.id)
        if blk is None:
            return None
        name = self.agent_of_block.get(blk.name)
        agent = self.agents.get(name) if name else None
        if agent is not None and kinds is not None and agent.kind not in kinds:
            return None
        return agent

    # -- variables -----------------------------------------------------------------------------

    def var(self, block: VarBlock) -> cp.Variable:
        """The ``cp.Variable`` showing `block` (created on first use)."""
        v = self._vars.get(block.name)
        if v is not None:
            return v
        kw: dict[str, Any] = {}
        shape = cp_shape(block.shape)
        lb, ub = block.lb.reshape(shape), block.ub.reshape(shape)
        if block.kind is VarKind.BINARY:
            kw["boolean"] = True
            if np.any(lb > 0) or np.any(ub < 1):
                kw["bounds"] = [lb, ub]
        else:
            if block.kind is VarKind.INTEGER:
                kw["integer"] = True
            if np.isfinite(lb).any() or np.isfinite(ub).any():
                kw["bounds"] = [lb, ub]
        v = cp.Variable(shape, name=block.name, **kw)
        self._vars[block.name] = v
        self._blocks[v.id] = block
        return v

    def bind(self, block: VarBlock, v: cp.Variable) -> None:
        """Show `block` by the existing variable `v` (created before the block existed)."""
        if v.size != block.size:
            raise HandbookError(
                f"variable {v.name()} has {v.size} entries, block {block.name!r} {block.size}"
            )
        self._vars[block.name] = v
        self._blocks[v.id] = block

    def block_of(self, v: cp.Variable) -> VarBlock | None:
        return self._blocks.get(v.id)

    def var_of(self, block_name: str) -> cp.Variable | None:
        """The ``cp.Variable`` showing a block, if one was made."""
        return self._vars.get(block_name)

    def adopt(self, v: cp.Variable) -> VarBlock:
        """The block of a program's own ``cp.Variable``, added to the model on first use."""
        blk = self._blocks.get(v.id)
        if blk is not None:
            return blk
        attrs = v.attributes
        if attrs.get("boolean") is True:
            kind = VarKind.BINARY
        elif attrs.get("integer") is True:
            kind = VarKind.INTEGER
        else:
            kind = VarKind.CONTINUOUS
        base = "program." + "".join(c if c.isalnum() or c in "_." else "_" for c in v.name())
        taken = {b.name for b in self.model.var_blocks}
        name, k = base, 1
        while name in taken:
            name, k = f"{base}~{k}", k + 1
        blk = self.model.add_vars(name, v.shape, kind=kind)
        self._vars[name] = v
        self._blocks[v.id] = blk
        return blk

    def columns(self, expr: Any, adopt: bool = True) -> np.ndarray | None:
        """Global columns of a variable or of an index of one, shaped like `expr`; None for any
        other expression (or a number)."""
        if isinstance(expr, cp.Variable):
            blk = self._blocks.get(expr.id)
            if blk is None:
                if not adopt:
                    return None
                blk = self.adopt(expr)
            return blk.index.reshape(expr.shape)
        if isinstance(expr, cp_index | cp_special_index) and len(expr.args) == 1:
            base = self.columns(expr.args[0], adopt)
            if base is None:
                return None
            return np.asarray(base[expr.key]).reshape(expr.shape)
        return None

    # -- blocks to CVXPY -----------------------------------------------------------------------

    def affine(self, A: sp.spmatrix) -> cp.Expression:
        """``A @ x`` over only the variable blocks `A` touches."""
        A = sp.csr_matrix(A)
        m = A.shape[0]
        cols = np.unique(A.indices)
        if cols.size == 0:
            return cp.Constant(np.zeros(m))
        blocks = [b for b in self.model.var_blocks if b.size]
        offsets = np.array([b.offset for b in blocks])
        which = np.unique(np.searchsorted(offsets, cols, side="right") - 1)
        Ac = A.tocsc()
        terms = []
        for i in which:
            b = blocks[int(i)]
            sub = Ac[:, b.offset : b.offset + b.size].tocsr()
            v = self.var(b)
            flat = v if v.ndim == 1 else cp.reshape(v, (b.size,), order="C")
            terms.append(sub @ flat)
        return functools.reduce(lambda x, y: x + y, terms)

    def selection(self, cols: np.ndarray) -> cp.Expression:
        """The expression whose entries are the columns `cols` (flattened, C order)."""
        c = np.asarray(cols, np.int64).reshape(-1)
        S = sp.csr_matrix(
            (np.ones(c.size), (np.arange(c.size), c)), shape=(c.size, self.model.num_vars)
        )
        return self.affine(S)

    def constraints(self, blocks: Iterable[ConstraintBlock]) -> list[cp.Constraint]:
        """One CVXPY constraint per block."""
        out: list[cp.Constraint] = []
        for blk in blocks:
            if blk.num_rows == 0:
                continue
            A = blk.A
            if blk.sense == "==":
                c = self.affine(A) == blk.ub
            else:
                rhs = blk.ub if blk.sense == "<=" else blk.lb
                keep = np.isfinite(rhs)
                if not keep.any():
                    continue
                if not keep.all():
                    A, rhs = A[keep], rhs[keep]
                e = self.affine(A)
                c = e <= rhs if blk.sense == "<=" else e >= rhs
            self.block_of_constraint[id(c)] = (c, blk.name)
            out.append(c)
        return out

    def since(self, n_blocks: int) -> list[ConstraintBlock]:
        """The constraint blocks added after the first `n_blocks`."""
        return list(self.model.constraint_blocks[n_blocks:])

    def objective_expression(self, terms: Iterable[Any]) -> tuple[Any, Any]:
        """The CVXPY expression of flat objective terms and its L1 counterpart (each
        ``w ||A x - b||^2`` becomes ``w ||A x - b||_1``, as :meth:`FlatModel.linearized`)."""
        expr: Any = 0.0
        l1: Any = 0.0
        for t in terms:
            if isinstance(t, LinearTerm):
                n = self.model.num_vars
                c = np.zeros(n)
                np.add.at(c, t.cols, t.coefs)
                row = self.affine(sp.csr_matrix(c[None, :]))
                e = cp.sum(row)
                expr, l1 = expr + e, l1 + e
            elif isinstance(t, SumSquaresTerm):
                if t.weight == 0 or t.num_rows == 0:
                    continue
                r = self.affine(t.A) - t.b
                expr = expr + t.weight * cp.sum_squares(r)
                l1 = l1 + t.weight * cp.norm1(r)
            elif isinstance(t, ConstantTerm):
                expr, l1 = expr + t.value, l1 + t.value
        return expr, l1


def _base_variable(expr: Any) -> cp.Variable | None:
    if isinstance(expr, cp.Variable):
        return expr
    if isinstance(expr, cp_index | cp_special_index) and len(expr.args) == 1:
        return _base_variable(expr.args[0])
    return None


PHASES = {
    "agent": 0,
    "holding": 1,
    "points": 2,
    "couplings": 3,
    "program": 4,
    "styles": 5,
    "objective": 6,
}
"""The order of the compiler's lowering (`m3pdsl.compiler.lower.lower`): each agent's own
variables and rows (in the agents' order), a holding chain's rows about its object, the free
shared points, the couplings and fixed points, the distance bounds (rows of the program's own),
the spatial instructions, the objective's terms."""

ROLES = {"chain": 0, "regions": 1, "rotation": 2, "selection": 3, "wrench": 4, "held": 5, "tip": 6}
"""A chain's and a gripper's blocks in the order `m3pdsl.primitives.ik.add_chain` and the
lowering of a hand write them (see `Session.placed`)."""


_current: Session | None = None


def current() -> Session:
    """The running program's session (one is started on first use)."""
    global _current
    if _current is None:
        _current = Session()
    return _current


def reset_session(run_log: str | Path | None = None) -> Session:
    """Start a fresh session (a new program); `run_log` names a file that gets one line per
    handbook call, as the paper's ``run_log.txt``."""
    global _current
    _current = Session(run_log)
    return _current


def api(fn: F) -> F:
    """Log every call of a handbook function in the session's run log."""
    name = fn.__name__

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        s = current()
        s.log(name)
        n = len(s.model.call_log)
        try:
            with s.placed(PHASES["agent"]):
                return fn(*args, **kwargs)
        finally:
            del s.model.call_log[n:]

    return wrapper  # type: ignore[return-value]

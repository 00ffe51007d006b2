"""The program's problem as one flat model, the compiler's own: what `solve_problem` solves.

The handbook's constraints are blocks of the session's :class:`FlatModel` (the primitives
wrote them), its objective the session's objective terms; the program's own CVXPY constraints
(a distance bound, a meeting point's region binaries) are affine rows over its variables. So
the problem is a flat model, and `solve_problem` hands it to :func:`m3pdsl.backends.solve`,
the very function `m3p solve` calls on the lowered mission: the same CVXPY build, the same
``milp+qp`` stages and statuses.

The blocks are ordered as the compiler's lowering writes them (by the place
:meth:`~m3pdsl.handbook.session.Session.placed` gave each: the agents' own blocks, a holding
chain's, the free points', the couplings', the program's rows, the spatial instructions', the
objective's), so that a program translated from a mission (`m3pdsl.translate`) gives the solver
the mission's model, row for row: a MIP with several optimal assignments is then answered the
same way by both.

A problem with a part that is not affine (a program's own quadratic objective or conic
constraint) or a parameter is not flattened; `solve_problem` then solves it through CVXPY as
it stands.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from m3pdsl.handbook.session import PHASES, Session
from m3pdsl.model import FlatModel, LinearTerm, SumSquaresTerm
from m3pdsl.model.flat import ConstantTerm


class NotFlat(Exception):
    """A part of the problem the flat model cannot hold (the message says which)."""


@dataclass
class Flat:
    """The flat model and, per session variable block in it, its columns there (C order); a
    block the couplings made an alias of another point reads that point's columns."""

    model: FlatModel
    columns: dict[str, np.ndarray]


@dataclass
class _Rows:
    A: sp.csr_matrix  # over the session model's columns
    sense: str
    rhs: np.ndarray


def _unit_value(v: cp.Variable) -> np.ndarray:
    return np.asarray(v.project(np.zeros(v.shape)), float)


def linear_form(expr: Any) -> tuple[dict[int, tuple[cp.Variable, sp.csc_matrix]], np.ndarray]:
    """An affine expression as `sum_v J_v^T vec(v) + c` (`vec` column-major, CVXPY's order):
    ({variable id: (variable, J_v)}, c); NotFlat for anything else."""
    if not isinstance(expr, cp.Expression):
        expr = cp.Constant(expr)
    if expr.parameters():
        raise NotFlat("the problem has parameters")
    if not expr.is_affine():
        raise NotFlat("a constraint or objective is not affine")
    variables = expr.variables()
    if any(not isinstance(v, cp.Variable) for v in variables):
        raise NotFlat("an expression holds a leaf that is not a variable")
    saved = [v.value for v in variables]
    try:
        for v in variables:
            v.value = _unit_value(v)
        value = expr.value
        grads = expr.grad if variables else {}
        f0 = np.asarray(value, float).reshape(-1, order="F")
        out = {}
        for v in variables:
            J = grads.get(v)
            if J is None:
                raise NotFlat("a constraint's coefficients cannot be read")
            J = sp.csc_matrix(J) if sp.issparse(J) else sp.csc_matrix(np.atleast_2d(J))
            if J.shape != (v.size, f0.size):
                J = J.reshape((v.size, f0.size))
            out[v.id] = (v, J)
            f0 = f0 - J.T @ np.asarray(v.value, float).reshape(-1, order="F")
    finally:
        for v, old in zip(variables, saved, strict=True):
            v.value = old
    return out, f0


def _program_rows(s: Session, c: cp.Constraint) -> _Rows:
    """A CVXPY constraint of the program's own as rows over the session's columns (its
    variables adopted as blocks)."""
    from cvxpy.constraints import Equality, Inequality, NonNeg, NonPos, Zero

    if isinstance(c, Equality):
        expr, sense = c.args[0] - c.args[1], "=="
    elif isinstance(c, Inequality):
        expr, sense = c.args[0] - c.args[1], "<="
    elif isinstance(c, Zero):
        expr, sense = c.args[0], "=="
    elif isinstance(c, NonPos):
        expr, sense = c.args[0], "<="
    elif isinstance(c, NonNeg):
        expr, sense = c.args[0], ">="
    else:
        raise NotFlat(f"a {type(c).__name__} constraint is not a row")
    grads, f0 = linear_form(expr)
    with s.placed(PHASES["program"]):
        for v, _ in grads.values():
            s.adopt(v)
    n = s.model.num_vars
    A = sp.csr_matrix((f0.size, n))
    for v, J in grads.values():
        cols = np.asarray(s.columns(v), np.int64).reshape(-1, order="F")
        S = sp.csr_matrix((np.ones(cols.size), (np.arange(cols.size), cols)), shape=(cols.size, n))
        A = A + (J.T @ S)
    return _Rows(_canonical(A), sense, -f0)


def _substituted(A: sp.csr_matrix, sub: np.ndarray, n: int) -> sp.csr_matrix:
    """`A` with column `j` read as column `sub[j]`."""
    return _canonical(sp.csr_matrix((A.data, sub[A.indices], A.indptr), shape=(A.shape[0], n)))


def _canonical(A: sp.spmatrix) -> sp.csr_matrix:
    """CSR with sorted, summed entries and no explicit zeros (as the primitives' rows are)."""
    A = sp.csr_matrix(A)
    A.sum_duplicates()
    A.eliminate_zeros()
    A.sort_indices()
    return A


def _quantities(s: Session) -> list[tuple[int, ...]]:
    """Every agent's point quantities (their columns), in the order the lowering couples them
    (its `_QUANTITY_FIELDS`, agent by agent)."""
    out: list[tuple[int, ...]] = []
    for a in s.agents.values():
        d = a.data
        if a.kind == "uav":
            out += [tuple(d["traj"].start.tolist()), tuple(d["traj"].goal.tolist())]
        elif a.kind in ("arm", "gripper"):
            out += [tuple(d["chain"].base.tolist()), tuple(d["chain"].tip.tolist())]
        elif a.kind == "biped":
            P = d["P"].index
            out += [tuple(P[0].tolist()), tuple(P[1].tolist()), tuple(d["p_term"].index.tolist())]
        elif a.kind == "fingers" and d.get("held") is not None:
            out.append(tuple(d["held"].Y.index.tolist()))
    return out


def _fix_or_equal(blk) -> tuple[tuple[int, ...], np.ndarray | tuple[int, ...]] | None:
    """A block `x[a] == value` ((a, value)) or `x[a] == x[b]` ((a, b)), else None."""
    if blk.sense != "==":
        return None
    A = sp.csr_matrix(blk.A)
    A.sum_duplicates()
    nnz = np.diff(A.indptr)
    if (nnz == 1).all() and np.all(A.data == 1.0):
        return tuple(A.indices.tolist()), np.asarray(blk.ub, float)
    if (nnz == 2).all() and not np.any(blk.ub):
        a, b = [], []
        for r in range(A.shape[0]):
            lo, hi = A.indptr[r], A.indptr[r + 1]
            got = dict(zip(A.data[lo:hi].tolist(), A.indices[lo:hi].tolist(), strict=True))
            if set(got) != {1.0, -1.0}:
                return None
            a.append(got[1.0])
            b.append(got[-1.0])
        return tuple(a), tuple(b)
    return None


def _couplings(
    s: Session, blocks: list, others: list[sp.csr_matrix]
) -> tuple[list[tuple[str, sp.csr_matrix, np.ndarray]], dict[int, int]] | None:
    """The coupling rows (fixed points, equal points) rewritten as the lowering writes them:
    one class of equal points at a time (classes and members in the lowering's order: free
    shared points, then the agents' quantities), `fix` rows for every member of a class with a
    value, else `member == first member` rows; a program's variable that only names a class
    (the translator's `arm_target`) is dropped for the class's first member. Returns the rows
    and {alias column: its first member's column}, or None where the rows are not such."""
    n = s.model.num_vars
    keys: dict[tuple[int, ...], tuple[int, int]] = {}
    for b in s.model.var_blocks:
        place = s.var_place.get(b.name)
        if b.name.startswith("program.") and place is not None and place[0] == PHASES["points"]:
            keys.setdefault(tuple(b.index.reshape(-1).tolist()), (0, len(keys)))
    for k, q in enumerate(_quantities(s)):
        keys.setdefault(q, (1, k))
    program_cols = np.zeros(n, bool)
    for b in s.model.var_blocks:
        if b.name.startswith("program."):
            program_cols[b.columns] = True
    parent: dict[tuple, tuple] = {}

    def find(x):
        parent.setdefault(x, x)
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    values: dict[tuple, np.ndarray] = {}
    for blk in blocks:
        got = _fix_or_equal(blk)
        if got is None:
            return None
        a, b = got
        for node in (a, b) if isinstance(b, tuple) else (a,):
            if node not in keys and not program_cols[list(node)].all():
                return None  # neither a quantity nor a program's point
            find(node)
        if isinstance(b, tuple):
            parent[find(a)] = find(b)
        else:
            values.setdefault(a, b)
    classes: dict[tuple, list[tuple]] = {}
    for node in list(parent):
        classes.setdefault(find(node), []).append(node)
    rows: list[tuple[str, sp.csr_matrix, np.ndarray]] = []
    alias: dict[int, int] = {}
    order = []
    for members in classes.values():
        known = sorted((m for m in members if m in keys), key=lambda m: keys[m])
        if not known:
            return None
        order.append((keys[known[0]], known, [m for m in members if m not in keys]))
    order.sort(key=lambda t: t[0])
    for _, known, aliases in order:
        value = next((values[m] for m in known + aliases if m in values), None)
        first = known[0]
        for m in aliases:
            if len(m) != len(first):
                return None
            alias.update(zip(m, first, strict=True))
        if value is not None:
            for m in known:
                k = len(m)
                A = sp.csr_matrix((np.ones(k), (np.arange(k), list(m))), shape=(k, n))
                rows.append((f"fix.{m[0]}", A, value))
            continue
        for m in known[1:]:
            k = len(m)
            if k != len(first):
                return None
            A = sp.csr_matrix(
                (np.r_[np.ones(k), -np.ones(k)], (np.r_[np.arange(k), np.arange(k)], [*m, *first])),
                shape=(k, n),
            )
            rows.append((f"couple.{m[0]}", A, np.zeros(k)))
    if alias:
        cols = np.fromiter(alias, np.int64)
        for A in others:
            if np.isin(A.indices, cols).any():
                return None  # an alias the program uses elsewhere: keep its rows as they are
    return rows, alias


def _bounds(s: Session, b) -> tuple[np.ndarray, np.ndarray]:
    """A block's bounds; a program's free point kept in a safe region (which lies in the
    workspace) also gets the workspace's, as the lowering gives its shared points."""
    lb, ub = b.lb.reshape(b.shape), b.ub.reshape(b.shape)
    place = s.var_place.get(b.name)
    free_point = b.name.startswith("program.") and place is not None
    if free_point and place[0] == PHASES["points"] and s.workspace is not None:
        lo, hi = s.workspace
        if b.shape and b.shape[-1] == lo.size and b.kind.value == "continuous":
            lb, ub = np.maximum(lb, lo), np.minimum(ub, hi)
    return lb, ub


def _key(place: tuple[int, int | None, int] | None, index: int) -> tuple[int, int, int, int]:
    phase, group, role = place if place is not None else (PHASES["agent"], None, 0)
    return (phase, index if group is None else group, role, index)


def flat_problem(
    s: Session,
    constraints: list[cp.Constraint],
    objective: Any,
    term_names: list[str] | None,
) -> Flat:
    """The flat model of the constraints (session blocks and the program's own rows) and the
    objective: the session's objective terms `term_names` when it came from `add_objective`,
    else the program's own (affine) objective. NotFlat where that cannot be."""
    model = s.model
    blocks: dict[str, None] = {}
    own: list[_Rows] = []
    for c in constraints:
        hit = s.block_of_constraint.get(id(c))
        if hit is not None and hit[0] is c:
            blocks.setdefault(hit[1])
        else:
            own.append(_program_rows(s, c))
    sense = "minimize"
    terms: list[Any] = []
    own_objective = None
    if term_names is not None:
        by_name = {t.name: t for t in model.objective_terms}
        terms = [by_name[n] for n in term_names]
    elif objective is not None:
        if isinstance(objective, cp.Maximize):
            sense = "maximize"
        expr = objective.args[0] if isinstance(objective, cp.Minimize | cp.Maximize) else objective
        if not isinstance(expr, cp.Expression) or expr.size != 1:
            raise NotFlat("the objective is not a scalar expression")
        own_objective = _program_rows(s, expr == 0)  # its coefficients, as a row
    n = model.num_vars
    rows = [model.constraint_block(name) for name in blocks]
    couplings = [b for b in rows if s.row_place.get(b.name, (None,))[0] == PHASES["couplings"]]
    canon = None
    if couplings:
        rest = [b for b in rows if b not in couplings]
        canon = _couplings(s, couplings, [sp.csr_matrix(b.A) for b in rest])
    alias: dict[int, int] = {}
    if canon is not None:
        rows = rest
        coupling_rows, alias = canon
        if alias:
            sub = np.arange(n)
            sub[np.fromiter(alias, np.int64)] = np.fromiter(alias.values(), np.int64)
            own = [_Rows(_substituted(r.A, sub, n), r.sense, r.rhs) for r in own]
            if own_objective is not None:
                r = own_objective
                own_objective = _Rows(_substituted(r.A, sub, n), r.sense, r.rhs)
    # the variable blocks the rows and terms touch
    touched = np.zeros(n, bool)
    for blk in rows:
        touched[blk.A.indices] = True
    for r in own:
        touched[r.A.indices] = True
    if canon is not None:
        for _, A, _ in coupling_rows:
            touched[A.indices] = True
    if own_objective is not None:
        touched[own_objective.A.indices] = True
    for t in terms:
        if isinstance(t, LinearTerm):
            touched[t.cols] = True
        elif isinstance(t, SumSquaresTerm):
            touched[t.A.indices] = True
    var_blocks = [
        (i, b) for i, b in enumerate(model.var_blocks) if b.size and touched[b.columns].any()
    ]
    var_blocks.sort(key=lambda ib: _key(s.var_place.get(ib[1].name), ib[0]))
    out = FlatModel(name="handbook", sense=sense)
    remap = np.full(n, -1, np.int64)
    columns: dict[str, np.ndarray] = {}
    for _, b in var_blocks:
        lb, ub = _bounds(s, b)
        nb = out.add_vars(b.name, b.shape, b.kind, lb, ub)
        remap[b.columns] = nb.index.reshape(-1)
        columns[b.name] = nb.index.reshape(-1)
    for b in model.var_blocks:  # a point only the couplings named reads its class's first
        idx = b.index.reshape(-1)
        if b.name not in columns and idx.size and all(int(c) in alias for c in idx):
            columns[b.name] = remap[[alias[int(c)] for c in idx]]

    def moved(A: sp.spmatrix) -> sp.csr_matrix:
        A = sp.csr_matrix(A)
        cols = remap[A.indices]
        if (cols < 0).any():
            raise NotFlat("a row touches a variable outside the problem")  # not expected
        return sp.csr_matrix((A.data, cols, A.indptr), shape=(A.shape[0], out.num_vars))

    index = {b.name: i for i, b in enumerate(model.constraint_blocks)}
    placed = [
        (_key(s.row_place.get(blk.name), index[blk.name]), blk.name, blk, None) for blk in rows
    ]
    last = len(index)
    for k, r in enumerate(own):
        placed.append((_key((PHASES["program"], None, 0), last + k), f"program.rows{k}", None, r))
    if canon is not None:
        for k, (name, A, rhs) in enumerate(coupling_rows):
            key = _key((PHASES["couplings"], None, 0), k)
            placed.append((key, name, None, _Rows(A, "==", rhs)))
    placed.sort(key=lambda p: p[0])
    taken = set(index)
    for _, name, blk, r in placed:
        if blk is not None:
            rhs = blk.lb if blk.sense == ">=" else blk.ub
            out.add_rows(name, moved(blk.A), blk.sense, rhs)
        else:
            while name in taken:
                name += "~"
            taken.add(name)
            out.add_rows(name, moved(r.A), r.sense, r.rhs)
    for t in terms:
        if isinstance(t, LinearTerm):
            out.add_linear_objective(t.name, [(remap[t.cols], t.coefs)], 1.0)
        elif isinstance(t, SumSquaresTerm):
            out.add_sum_squares(t.name, moved(t.A), t.b, t.weight)
        elif isinstance(t, ConstantTerm):
            out.add_objective_constant(t.name, t.value)
    if own_objective is not None:
        A = moved(own_objective.A)
        if A.nnz:
            out.add_linear_objective("objective", [(A.indices, A.data)], 1.0)
        c0 = -float(own_objective.rhs[0])  # the row is `a.x + c0 == 0`: rhs = -c0
        if c0:
            out.add_objective_constant("objective.constant", c0)
    return Flat(out, columns)


def write_back(s: Session, flat: Flat, x: np.ndarray | None) -> None:
    """The solution into the variables showing the flat model's blocks (None: no solution)."""
    for name, cols in flat.columns.items():
        v = s.var_of(name)
        if v is None:
            continue
        if x is None:
            v.value = None
            continue
        value = np.asarray(x, float)[cols].reshape(v.shape if v.ndim else ())
        v.value = v.project(value)


__all__ = ["Flat", "NotFlat", "flat_problem", "linear_form", "write_back"]

"""LP/MPS files of a flat model, written by HiGHS from the stacked arrays (no hand-written writer)."""

from __future__ import annotations

from os import PathLike, fspath
from typing import Any

import numpy as np
import scipy.sparse as sp

from m3pdsl.model.flat import FlatModel, ModelError, Sense

CONSTANT_COLUMN = "obj.constant"


def to_highs_model(model: FlatModel, names: bool = True, constant_as_column: bool = False) -> Any:
    """A ``highspy.HighsModel`` (LP part plus Hessian) holding ``model``.

    HiGHS minimizes ``c'x + 0.5 x'Qx + offset``; ``Q`` is passed as its lower triangle.
    With ``constant_as_column`` the objective constant becomes a column fixed at 1 (this is how
    Gurobi writes LP files: its LP reader ignores a bare constant in the objective).
    """
    import highspy

    arrays = model.to_arrays(names=names)
    P, q, r = arrays.quadratic_form()
    A = arrays.A.tocsc()
    col_lb, col_ub = arrays.col_lb, arrays.col_ub
    integrality = arrays.integrality
    col_names = list(arrays.col_names)
    n = arrays.num_cols
    if constant_as_column and r != 0.0:
        A = sp.hstack([A, sp.csc_matrix((A.shape[0], 1))], format="csc")
        q = np.append(q, r)
        r = 0.0
        col_lb = np.append(col_lb, 1.0)
        col_ub = np.append(col_ub, 1.0)
        integrality = np.append(integrality, False)
        if names:
            col_names.append(CONSTANT_COLUMN)
        P = sp.csc_matrix(
            (P.data, P.indices, np.append(P.indptr, P.indptr[-1])), shape=(n + 1, n + 1)
        )
        n += 1

    hm = highspy.HighsModel()
    lp = hm.lp_
    lp.num_col_ = n
    lp.num_row_ = A.shape[0]
    lp.col_cost_ = np.asarray(q, dtype=float)
    lp.col_lower_ = np.asarray(col_lb, dtype=float)
    lp.col_upper_ = np.asarray(col_ub, dtype=float)
    lp.row_lower_ = np.asarray(arrays.row_lb, dtype=float)
    lp.row_upper_ = np.asarray(arrays.row_ub, dtype=float)
    lp.offset_ = float(r)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.num_col_ = n
    lp.a_matrix_.num_row_ = A.shape[0]
    lp.a_matrix_.start_ = A.indptr.astype(np.int32)
    lp.a_matrix_.index_ = A.indices.astype(np.int32)
    lp.a_matrix_.value_ = A.data.astype(float)
    if integrality.any():
        lp.integrality_ = [
            highspy.HighsVarType.kInteger if i else highspy.HighsVarType.kContinuous
            for i in integrality
        ]
    lp.sense_ = (
        highspy.ObjSense.kMaximize if arrays.sense is Sense.MAXIMIZE else highspy.ObjSense.kMinimize
    )
    if names:
        lp.col_names_ = col_names
        lp.row_names_ = list(arrays.row_names)
    if P.nnz:
        L = sp.tril(P, format="csc")
        hess = hm.hessian_
        hess.dim_ = n
        hess.format_ = highspy.HessianFormat.kTriangular
        hess.start_ = L.indptr.astype(np.int32)
        hess.index_ = L.indices.astype(np.int32)
        hess.value_ = L.data.astype(float)
    return hm


def write_model(model: FlatModel, path: str | PathLike[str], fmt: str) -> None:
    """Write ``model`` as ``fmt`` (``"lp"`` or ``"mps"``) to ``path`` via ``Highs.writeModel``."""
    import highspy

    if fmt not in ("lp", "mps"):
        raise ModelError(f"unknown file format {fmt!r}; use 'lp' or 'mps'")
    target = fspath(path)
    if not target.endswith("." + fmt):
        raise ModelError(
            f"HiGHS picks the format from the extension; {target!r} should end in .{fmt}"
        )
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    status = h.passModel(to_highs_model(model, names=True, constant_as_column=(fmt == "lp")))
    if status == highspy.HighsStatus.kError:
        raise ModelError(f"HiGHS rejected model {model.name!r} while preparing {target!r}")
    status = h.writeModel(target)
    if status != highspy.HighsStatus.kOk:
        raise ModelError(f"HiGHS could not write {target!r} (status {status.name})")

"""The flat model: blocks, rows, objective terms, derived models (no solver needed)."""

import numpy as np
import pytest
import scipy.sparse as sp

from m3pdsl.model import FlatModel, ModelError, ProblemClass, Sense, VarKind


def small_model() -> FlatModel:
    m = FlatModel("small")
    x = m.add_vars("x", (2, 3), lb=-1.0, ub=2.0, quantity="drone.control_points")
    b = m.add_vars("b", 3, "binary")
    k = m.add_vars("k", (), "integer", lb=0, ub=7)
    m.add_constraint("link", [(x[0], 1.0), (b, -2.0)], "<=", 0.0)
    m.add_rows("sum", sp.csr_matrix(np.ones((1, m.num_vars))), ">=", 1.0)
    m.add_constraint("fix_k", [(k, np.array([[1.0]]))], "==", 3.0)
    m.add_linear_objective("lin", [(x, 2.0), (b, [1.0, 2.0, 3.0])], weight=0.5)
    m.add_sum_squares("sq", [(x[1], 1.0)], b=[1.0, 0.0, -1.0], weight=2.0)
    m.add_objective_constant("const", 4.0)
    return m


def test_blocks_have_offsets_shapes_and_index_arrays():
    m = small_model()
    x, b, k = m.block("x"), m.block("b"), m.block("k")
    assert (x.offset, b.offset, k.offset) == (0, 6, 9)
    assert x.index.shape == (2, 3) and x.index[1, 2] == 5
    assert k.shape == () and k.size == 1 and int(k.index) == 9
    np.testing.assert_array_equal(x[:, 0], [0, 3])
    assert b.kind is VarKind.BINARY and np.all(b.lb == 0) and np.all(b.ub == 1)
    assert m.num_vars == 10 and m.num_rows == 3 + 1 + 1
    assert m.quantities["drone.control_points"] is x


def test_binary_bounds_are_clipped_and_bounds_checked():
    m = FlatModel()
    b = m.add_vars("b", 2, "binary", lb=-3, ub=[1, 0])
    np.testing.assert_array_equal(b.lb, [0, 0])
    np.testing.assert_array_equal(b.ub, [1, 0])
    with pytest.raises(ModelError, match="lb > ub"):
        m.add_vars("bad", 3, lb=[0, 2, 0], ub=1)
    with pytest.raises(ModelError, match="NaN"):
        m.add_vars("nan", 2, lb=np.nan)
    with pytest.raises(ModelError, match="unknown kind"):
        m.add_vars("kind", 2, "boolean")
    with pytest.raises(ModelError, match="does not fit"):
        m.add_vars("shape", 3, lb=[0, 1])


def test_duplicate_names_are_refused_clearly():
    m = small_model()
    with pytest.raises(ModelError, match="variable block 'x' already exists"):
        m.add_vars("x", 2)
    with pytest.raises(ModelError, match="constraint block 'link' already exists"):
        m.add_constraint("link", [(m.block("b"), 1.0)], "<=", 1.0)
    with pytest.raises(ModelError, match="objective term 'sq' already exists"):
        m.add_linear_objective("sq", [(m.block("b"), 1.0)])
    with pytest.raises(ModelError, match="did you mean 'x'"):
        m.block("xx")


def test_terms_build_rows_over_global_columns():
    m = small_model()
    blk = m.constraint_block("link")
    dense = blk.matrix(m.num_vars).toarray()
    expected = np.zeros((3, 10))
    expected[[0, 1, 2], [0, 1, 2]] = 1.0
    expected[[0, 1, 2], [6, 7, 8]] = -2.0
    np.testing.assert_array_equal(dense, expected)
    np.testing.assert_array_equal(blk.ub, 0.0)
    assert np.all(np.isneginf(blk.lb))


def test_term_errors_name_the_problem():
    m = small_model()
    x = m.block("x")
    with pytest.raises(ModelError, match=r"scipy\.sparse\.diags"):
        m.add_constraint("c1", [(x, np.ones(6))], "<=", 1.0)
    with pytest.raises(ModelError, match="has 5 columns but the target has 6"):
        m.add_constraint("c2", [(x, np.ones((1, 5)))], "<=", 1.0)
    with pytest.raises(ModelError, match="earlier terms have 6"):
        m.add_constraint("c3", [(x, 1.0), (m.block("b"), 1.0)], "<=", 1.0)
    with pytest.raises(ModelError, match="out of range"):
        m.add_constraint("c4", [(np.array([3, 99]), 1.0)], "<=", 1.0)
    with pytest.raises(ModelError, match="unknown sense"):
        m.add_constraint("c5", [(x, 1.0)], "<", 1.0)
    with pytest.raises(ModelError, match="makes a '<=' row infeasible"):
        m.add_constraint("c6", [(x, 1.0)], "<=", -np.inf)
    with pytest.raises(ModelError, match="6 entries for 1 rows"):
        m.add_constraint("c7", [(x, np.ones((1, 6)))], "<=", np.ones(6))
    other = FlatModel("other").add_vars("x", (2, 3))
    with pytest.raises(ModelError, match="does not belong"):
        m.add_constraint("c8", [(other, np.ones((1, 6)))], "<=", 1.0)


def test_rows_added_before_later_columns_are_zero_there():
    m = FlatModel()
    a = m.add_vars("a", 2)
    m.add_rows("early", np.array([[1.0, 2.0]]), "==", 3.0)
    m.add_vars("later", 3)
    arrays = m.to_arrays()
    assert arrays.A.shape == (1, 5)
    np.testing.assert_array_equal(arrays.A.toarray(), [[1, 2, 0, 0, 0]])
    assert arrays.row_lb[0] == arrays.row_ub[0] == 3.0
    with pytest.raises(ModelError, match="has 6 columns but the model has 5"):
        m.add_rows("wide", np.ones((1, 6)), "<=", 1.0)
    assert a.size == 2


def test_to_arrays_stacks_blocks_bounds_and_objective():
    m = small_model()
    arr = m.to_arrays(names=True)
    assert arr.A.shape == (5, 10) and arr.A.format == "csr"
    np.testing.assert_array_equal(arr.integrality, [False] * 6 + [True] * 4)
    np.testing.assert_array_equal(arr.col_lb[:6], -1.0)
    assert arr.col_ub[9] == 7
    np.testing.assert_array_equal(arr.c, [1, 1, 1, 1, 1, 1, 0.5, 1, 1.5, 0])
    assert arr.c0 == 4.0
    assert arr.sense is Sense.MINIMIZE
    assert arr.col_names[0] == "x#0#0" and arr.col_names[9] == "k"
    assert arr.row_names[:3] == ("link#0", "link#1", "link#2")


def test_quadratic_form_matches_objective_value():
    m = small_model()
    arr = m.to_arrays()
    P, q, r = arr.quadratic_form()
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = rng.normal(size=m.num_vars)
        assert 0.5 * x @ (P @ x) + q @ x + r == pytest.approx(m.objective_value(x))
    x = np.zeros(10)
    assert m.objective_value(x) == pytest.approx(4.0 + 2.0 * (1 + 0 + 1))


def test_convexity_is_checked_against_the_sense():
    m = small_model()
    m.sense = "maximize"
    with pytest.raises(ModelError, match="needs weight <= 0"):
        m.to_arrays()
    with pytest.raises(ModelError, match="unknown sense"):
        m.sense = "up"


def test_problem_class_and_stats():
    m = small_model()
    s = m.stats()
    assert m.problem_class() is ProblemClass.MIQP
    assert (s.num_continuous, s.num_binary, s.num_integer) == (6, 3, 1)
    assert (s.num_rows, s.num_equalities, s.num_square_rows) == (5, 1, 3)
    assert s.num_nonzeros == 6 + 10 + 1
    assert s.as_dict()["problem_class"] == "MIQP"
    assert m.linearized().problem_class() is ProblemClass.MILP
    assert m.relaxed().problem_class() is ProblemClass.QP
    assert m.without_objective().problem_class() is ProblemClass.MILP


def test_linearized_replaces_squares_by_l1_with_shared_handles():
    m = small_model()
    lin = m.linearized()
    assert lin.block("x") is m.block("x")
    t = lin.block("sq.abs")
    assert t.shape == (3,) and t.offset == m.num_vars and np.all(t.lb == 0)
    assert lin.num_rows == m.num_rows + 6
    assert m.num_vars == 10 and "sq" not in [o.name for o in lin.objective_terms]
    rng = np.random.default_rng(1)
    x = rng.normal(size=10)
    resid = x[3:6] - np.array([1.0, 0.0, -1.0])
    full = np.concatenate([x, np.abs(resid)])
    c, c0 = m.linear_objective()
    assert lin.objective_value(full) == pytest.approx(c0 + c @ x + 2.0 * np.abs(resid).sum())
    assert lin.violation(np.concatenate([x, np.abs(resid)])).rows <= m.violation(x).rows + 1e-12
    short = np.concatenate([x, np.abs(resid) - 0.1])
    assert lin.violation(short).rows == pytest.approx(max(0.1, m.violation(x).rows), rel=1e-9)


def test_with_integers_fixed_and_relaxed():
    m = small_model()
    x = np.zeros(10)
    x[6:9] = [0.9999, 0.2, 1.0]
    x[9] = 3.4
    fixed = m.with_integers_fixed(x)
    assert not fixed.has_integers
    np.testing.assert_array_equal(fixed.block("b").lb, [1, 0, 1])
    np.testing.assert_array_equal(fixed.block("b").ub, [1, 0, 1])
    assert fixed.block("k").lb[0] == fixed.block("k").ub[0] == 3
    assert fixed.quantities["drone.control_points"] is m.block("x")
    relaxed = m.relaxed()
    assert relaxed.block("b").kind is VarKind.CONTINUOUS
    np.testing.assert_array_equal(relaxed.block("k").ub, 7)


def test_with_columns_fixed_keeps_kinds_and_other_bounds():
    m = small_model()
    b = m.block("b")
    part = m.with_columns_fixed(b.index[[0, 2]], [1.0, 0.0])
    assert part.has_integers
    assert part.block("b").kind is b.kind
    np.testing.assert_array_equal(part.block("b").lb, [1, 0, 0])
    np.testing.assert_array_equal(part.block("b").ub, [1, 1, 0])
    np.testing.assert_array_equal(part.block("x").lb, m.block("x").lb)
    np.testing.assert_array_equal(m.block("b").ub, [1, 1, 1])  # the original is untouched
    with pytest.raises(ModelError, match="outside its bounds"):
        m.with_columns_fixed(b.index[:1], [2.0])
    with pytest.raises(ModelError, match="outside the model"):
        m.with_columns_fixed([10], [0.0])


def test_quantities_call_log_and_violation():
    m = small_model()
    m.log_call("uav_segments")
    m.log_call("objective_jerk")
    assert m.call_log == ["uav_segments", "objective_jerk"]
    assert m.linearized().call_log == m.call_log
    with pytest.raises(ModelError, match="already bound"):
        m.bind_quantity("drone.control_points", m.block("b"))
    m.bind_quantity("drone.switches", m.block("b"))
    with pytest.raises(TypeError):
        m.quantities["x"] = m.block("x")
    x = np.zeros(10)
    v = m.violation(x)
    assert v.rows == pytest.approx(3.0) and v.bounds == 0 and v.integrality == 0
    x[9] = 3.0
    assert m.violation(x).worst == 0.0
    x[0] = 5.0
    assert m.violation(x).bounds == pytest.approx(3.0)
    x[0] = 0.0
    x[9] = 3.5
    assert m.violation(x).integrality == pytest.approx(0.5)
    with pytest.raises(ModelError, match="11 entries"):
        m.objective_value(np.zeros(11))


def test_file_names_are_sanitized_and_unique():
    m = FlatModel()
    m.add_vars("seg[0].z", 2)
    m.add_vars("seg_0_.z", 1)
    m.add_vars("3d", ())
    m.add_vars("e1", ())
    names = m.column_names()
    assert names == ("seg_0_.z#0", "seg_0_.z#1", "seg_0_.z_1#0", "_3d", "_e1")
    assert len(set(names)) == len(names)


def test_bulk_building_is_fast_enough_for_big_blocks():
    m = FlatModel()
    n = 20_000
    x = m.add_vars("x", n)
    v = m.add_vars("v", n - 1)
    D = sp.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))
    m.add_constraint("dyn", [(x, D), (v, -0.1)], "==", 0.0)
    m.add_sum_squares("smooth", [(v, 1.0)], 0.0, 1e-2)
    arr = m.to_arrays()
    assert arr.A.nnz == 3 * (n - 1)


def test_restricted_keeps_the_columns_and_the_chosen_rows_only():
    from m3pdsl.backends import rows_infeasible, solve

    m = FlatModel("r")
    x = m.add_vars("x", (2,), lb=0.0, ub=10.0)
    z = m.add_vars("z", (1,), kind="binary")
    m.add_constraint("sum", [(x, np.array([[1.0, 1.0]]))], "<=", 1.0)
    m.add_constraint("big", [(x[0], 1.0)], ">=", 3.0)  # with `sum`: infeasible
    m.add_constraint("z", [(z, 1.0)], ">=", 1.0)
    m.add_linear_objective("obj", [(x, np.array([1.0, 1.0]))])
    r = m.restricted(lambda n: n in ("sum", "z"))
    assert r.num_vars == m.num_vars and [b.name for b in r.constraint_blocks] == ["sum", "z"]
    assert r.num_rows == 2 and r.constraint_blocks[1].row_offset == 1
    assert not r.objective_terms and r.integrality().tolist() == m.integrality().tolist()
    assert solve(r).status.has_solution
    assert solve(m).status.value == "infeasible"
    assert rows_infeasible(m, lambda n: n in ("sum", "big"))
    assert not rows_infeasible(m, lambda n: n != "big")

"""LP/MPS files written through HiGHS read back in HiGHS, SCIP and Gurobi with the same optimum."""

import highspy
import pyscipopt
import pytest

from m3pdsl.backends.capabilities import import_report
from m3pdsl.backends.reference import concave_max_qp, knapsack, miqp_counterpart_off, projection_qp
from m3pdsl.model import FlatModel, ModelError

FORMATS = ["lp", "mps"]
GUROBIPY = import_report("gurobipy")


def highs_optimum(path: str) -> float:
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    assert h.readModel(path) == highspy.HighsStatus.kOk
    h.run()
    assert h.getModelStatus() == highspy.HighsModelStatus.kOptimal
    return h.getInfo().objective_function_value


def scip_optimum(path: str, time_limit: float = 20.0, proven: bool = True) -> float:
    s = pyscipopt.Model()
    s.hideOutput()
    s.readProblem(path)
    s.setParam("limits/time", time_limit)
    s.optimize()
    if proven:
        assert s.getStatus() == "optimal"
    return s.getPrimalbound()


def gurobi_optimum(path: str) -> float:
    import gurobipy as gp

    env = gp.Env(empty=True)
    env.setParam("OutputFlag", 0)
    env.start()
    m = gp.read(path, env=env)
    m.optimize()
    assert m.Status == gp.GRB.OPTIMAL
    value = m.ObjVal
    m.dispose()
    env.dispose()
    return value


def write(model: FlatModel, tmp_path, fmt: str) -> str:
    path = tmp_path / f"{model.name}.{fmt}"
    (model.write_lp if fmt == "lp" else model.write_mps)(path)
    assert path.stat().st_size > 0
    return str(path)


@pytest.mark.parametrize("fmt", FORMATS)
def test_milp_reads_back_in_highs_and_scip(tmp_path, fmt):
    ref = knapsack()
    path = write(ref.model, tmp_path, fmt)
    assert "take#0" in (tmp_path / f"{ref.model.name}.{fmt}").read_text()
    assert highs_optimum(path) == pytest.approx(ref.objective)
    assert scip_optimum(path) == pytest.approx(ref.objective)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("build", [projection_qp, concave_max_qp], ids=["free_min_qp", "max_qp"])
def test_qp_with_constant_reads_back_in_highs_and_scip(tmp_path, fmt, build):
    """SCIP reads a file's quadratic objective into a constraint on an auxiliary variable; with
    free variables (projection_qp) it finds the optimum but cannot bound it, so only the primal
    value is checked there, under a short limit."""
    ref = build()
    path = write(ref.model, tmp_path, fmt)
    assert highs_optimum(path) == pytest.approx(ref.objective, abs=1e-6)
    free = build is projection_qp
    scip = scip_optimum(path, time_limit=0.3 if free else 20.0, proven=not free)
    assert scip == pytest.approx(ref.objective, abs=1e-5)


@pytest.mark.parametrize("fmt", FORMATS)
def test_miqp_reads_back_in_highs_and_scip(tmp_path, fmt):
    ref = miqp_counterpart_off()
    path = write(ref.model, tmp_path, fmt)
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    assert h.readModel(path) == highspy.HighsStatus.kOk
    assert h.getLp().num_col_ == ref.model.num_vars + (fmt == "lp")
    assert scip_optimum(path) == pytest.approx(ref.objective, abs=1e-5)


@pytest.mark.skipif(not GUROBIPY, reason=f"gurobipy: {GUROBIPY.reason}")
@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize(
    "build",
    [knapsack, projection_qp, concave_max_qp, miqp_counterpart_off],
    ids=lambda b: b.__name__,
)
def test_files_read_back_in_gurobi(tmp_path, fmt, build):
    """Gurobi's LP reader ignores a bare objective constant; the LP file carries it as a column
    fixed at 1, as Gurobi's own LP writer does."""
    ref = build()
    path = write(ref.model, tmp_path, fmt)
    assert gurobi_optimum(path) == pytest.approx(ref.objective, abs=1e-6)


def test_file_extension_must_match_format(tmp_path):
    with pytest.raises(ModelError, match=r"should end in \.lp"):
        knapsack().model.write_lp(tmp_path / "model.txt")

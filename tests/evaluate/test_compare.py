"""`m3p compare`: two evaluations of the same samples, their SR difference and its standard
errors, over the runs and over the prompts."""

from __future__ import annotations

import json
import math
from statistics import stdev

import pytest
from scored import scored

from m3pdsl.bench.oracle import load_samples
from m3pdsl.evaluate.compare import compare, text
from m3pdsl.evaluate.generators import OracleGenerator
from m3pdsl.evaluate.harness import evaluate
from m3pdsl.evaluate.metrics import compute_metrics


def _rec(i: int, ok: bool, fam: str = "uav") -> dict:
    return scored(fam, "single", ok, name=f"{fam}-{i}")


def _doc(rights: list[int], n: int = 10) -> dict:
    """One evaluation whose k-th run gets the first `rights[k]` of `n` samples right."""
    runs = []
    for right in rights:
        records = [_rec(i, i < right) for i in range(n)]
        runs.append({"metrics": compute_metrics(records), "records": records})
    return {"metrics": runs[0]["metrics"], "records": runs[0]["records"], "runs": runs}


def test_the_difference_over_runs_and_over_prompts():
    a, b = _doc([4, 5, 6]), _doc([6, 6, 6])  # SR 40, 50, 60 against 60 three times
    res = compare(a, b)
    assert res["samples"] == 10
    assert res["a"]["sr"] == 50.0 and res["a"]["sr_std"] == 10.0 and res["a"]["runs"] == 3
    assert res["b"]["sr"] == 60.0 and res["b"]["sr_std"] == 0.0
    se = math.sqrt(10.0**2 / 3)
    assert res["runs"]["diff"] == 10.0 and res["runs"]["se"] == round(se, 2)
    assert res["runs"]["z"] == round(10.0 / se, 2)
    # per sample: uav-4 passed 2 of 3 runs in A, uav-5 1 of 3; both always pass in B
    d = [0.0] * 4 + [100 / 3, 200 / 3] + [0.0] * 4
    pr = res["prompts"]
    assert (pr["better"], pr["worse"], pr["same"]) == (2, 0, 8)
    assert pr["better_ids"] == ["uav-4", "uav-5"] and pr["diff"] == 10.0
    assert pr["se"] == round(stdev(d) / math.sqrt(10), 2)
    # the other way round: the same sizes, the other sign
    back = compare(b, a)
    assert back["runs"]["diff"] == -10.0 and back["prompts"]["worse"] == 2
    out = text(res)
    assert "+10.00" in out and "not resolved" in out and "2 better, 0 worse" in out


def test_the_standard_error_comes_from_the_runs_not_the_rounded_spread():
    # SR 14.29, 28.57, 28.57 against 28.57, 42.86 (7 samples): the two-decimal stds give 8.58
    res = compare(_doc([1, 2, 2], n=7), _doc([2, 3], n=7))
    sa, sb = res["a"]["sr_runs"], res["b"]["sr_runs"]
    se = math.sqrt(stdev(sa) ** 2 / 3 + stdev(sb) ** 2 / 2)
    assert res["runs"]["se"] == round(se, 2) == 8.59
    assert res["runs"]["diff"] == round(sum(sb) / 2 - sum(sa) / 3, 2)


def test_single_runs_have_no_standard_error_over_runs():
    a = {k: v for k, v in _doc([3]).items() if k != "runs"}  # one greedy run: no "runs"
    res = compare(a, _doc([5]))
    assert res["a"]["sr_std"] is None and res["runs"]["se"] is None and res["runs"]["z"] is None
    assert res["prompts"]["better"] == 2 and res["prompts"]["diff"] == 20.0
    assert "no standard error" in text(res)
    same = compare(_doc([3]), _doc([3]))  # no sample moved: nothing to judge
    assert same["prompts"]["se"] == 0.0 and "no difference to judge" in text(same)


def test_evaluations_of_other_samples_are_refused():
    with pytest.raises(ValueError, match="different samples"):
        compare(_doc([3], n=10), _doc([3], n=9))
    with pytest.raises(ValueError, match="no multi-modal"):
        compare(_doc([3]), _doc([4]), "multi_modal")
    with pytest.raises(ValueError, match="scope"):
        compare(_doc([3]), _doc([4]), "some")


def test_the_cli_compares_two_real_evaluations(small_bench, tmp_path, capsys):
    """The oracle's answers against empty ones, both scored by real solves, through `m3p
    compare`: every sample is better in the oracle's."""
    from m3pdsl.cli import main
    from m3pdsl.evaluate.generators import Answer, Generator

    class Empty(Generator):
        name = "empty"

        def __init__(self):
            super().__init__(retries=0)

        def _complete(self, prompts, samples, seed):
            return [Answer("<think></think><code></code>", "stop") for _ in prompts]

    samples = load_samples(small_bench, "eval")[:3]
    paths = {}
    for name, gen in (("empty", Empty()), ("oracle", OracleGenerator("dsl"))):
        doc = evaluate(samples, gen, "dsl", progress=False, workers=1).to_json()
        paths[name] = tmp_path / f"{name}.json"
        paths[name].write_text(json.dumps(doc))
    assert main(["compare", str(paths["empty"]), str(paths["oracle"]), "--scope", "all"]) == 0
    out = capsys.readouterr().out
    assert "3 better, 0 worse, 0 the same" in out and "+100.00" in out
    assert main(["compare", str(paths["empty"]), str(paths["oracle"]), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    single = sum(s["modal"] == "single" for s in samples)
    assert res["samples"] == single and res["prompts"]["better"] == single
    # unreadable input: one line, exit 2
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert main(["compare", str(bad), str(paths["oracle"])]) == 2
    assert "not JSON" in capsys.readouterr().err
    bad.write_text("[]")
    assert main(["compare", str(bad), str(paths["oracle"])]) == 2
    assert "not an evaluation document" in capsys.readouterr().err
    assert main(["compare", str(tmp_path / "missing.json"), str(paths["oracle"])]) == 2
    assert "cannot read" in capsys.readouterr().err

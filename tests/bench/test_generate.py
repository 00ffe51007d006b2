"""LLMM3P Bench generation end to end on a small set: files, fields, wording, determinism, the
infeasible-by-design samples and the oracle."""

from __future__ import annotations

import ast
import json
import re
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest

from m3pdsl.bench import compositions, instructions, modalities, uav
from m3pdsl.bench.generate import (
    FAMILIES,
    INFEASIBLE_BY_DESIGN,
    build_plan,
    generate_bench,
    make_sample,
    select,
)
from m3pdsl.bench.oracle import check_sample, load_samples, run_oracle
from m3pdsl.bench.validate import environment_problems
from m3pdsl.cli import main
from m3pdsl.compiler import compile_text
from m3pdsl.ir import models as ir

# families whose references solve in well under a second, so the end-to-end runs stay short
FAST = ("footstep", "finger-selection", "footstep+ik", "multi-ik")
FIELDS = {
    "id",
    "index",
    "family",
    "modal",
    "split",
    "sft",
    "instruction",
    "environment",
    "ir",
    "mission",
    "reference_program",
    "expected_status",
    "infeasible_by_design",
    "reference_message",
    "metrics",
    "required_primitives",
    "call_log",
    "difficulty",
    "seed",
}
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def numbers(text: str) -> list[float]:
    """The numbers of a text; digits inside names (`box3`, `uav1`) and comments do not count."""
    body = "\n".join(line.split("#", 1)[0] for line in text.splitlines())
    return [float(x) for x in NUMBER.findall(body)]


def missing_numbers(mission_text: str, instruction: str) -> list[float]:
    have = numbers(instruction)
    return [x for x in numbers(mission_text) if not any(abs(x - y) < 1e-9 for y in have)]


def quiet(_msg: str) -> None:
    pass


def json_kinds(x, path: str, out: dict[str, set[str]]) -> None:
    """The JSON kinds found at each path (list items share their list's path + `[]`)."""
    if isinstance(x, dict):
        out[path].add("object")
        for k, v in x.items():
            json_kinds(v, f"{path}.{k}", out)
    elif isinstance(x, list):
        out[path].add("array")
        for v in x:
            json_kinds(v, path + "[]", out)
    elif x is None:
        out[path].add("null")
    elif isinstance(x, bool):
        out[path].add("bool")
    elif isinstance(x, int | float):
        out[path].add("number")
    else:
        out[path].add("string")


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bench")
    generate_bench(out, 0, workers=1, limit=2, families=FAST, progress=False, log=quiet)
    return out


def read(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_plan_follows_the_paper():
    plan = build_plan()
    by = Counter(t.split for t in plan)
    assert by["grpo"] == 1040 and by["eval"] == 276
    assert by["grpo"] + by["eval"] == 1316
    sft = [t for t in plan if t.sft]
    assert len(sft) == 100 and all(t.split == "grpo" for t in sft)
    assert sft == [t for t in plan if t.split == "grpo"][:100]
    for split in ("grpo", "eval"):
        per = Counter(t.family for t in plan if t.split == split)
        assert set(per) == set(FAMILIES) and max(per.values()) - min(per.values()) <= 1
    infeasible = [t for t in plan if t.infeasible]
    assert 0.02 <= len(infeasible) / 1316 <= 0.04
    assert {t.family for t in infeasible} == set(INFEASIBLE_BY_DESIGN)
    assert all(t.split in ("grpo", "eval") for t in infeasible)
    assert [t.index for t in plan] == list(range(len(plan)))
    assert all(t.obstacles == (6, 8) for t in plan if t.split == "ood_obstacles")
    assert all(t.agents == (3, 3) for t in plan if t.split == "ood_agents")
    assert all(t.styles == (2, 8) for t in plan if t.split == "ood_spatial")


def test_select_keeps_indices_and_limits_per_split():
    plan = build_plan()
    some = select(plan, limit=2, families=["ik", "multi-uav"])
    assert Counter(t.split for t in some) == {s: 2 for s in Counter(t.split for t in some)}
    assert all(t is plan[t.index] for t in some)
    with pytest.raises(ValueError, match="unknown families"):
        select(plan, families=["ufo"])


def test_files_load_with_the_fields_and_one_type_per_field(small):
    manifest = json.loads((small / "manifest.json").read_text())
    assert manifest["failed"] == []
    files = {name: read(small / f"{name}.jsonl") for name in manifest["files"]}
    assert set(files) == {"grpo", "sft", "eval", "ood_obstacles", "ood_agents"}
    assert [len(files[k]) for k in ("grpo", "eval", "ood_obstacles", "ood_agents")] == [2] * 4
    assert files["sft"] == files["grpo"]  # the first GRPO samples are all SFT ones
    rows = [r for name, rs in files.items() if name != "sft" for r in rs]
    for r in rows:
        assert set(r) == FIELDS, set(r) ^ FIELDS
        assert r["expected_status"] == "solved"
        assert r["metrics"]["status"] in ("optimal", "feasible")
        assert r["required_primitives"] == sorted(set(r["call_log"]))
        # a hand alone picks contacts on its object: no safe regions to compute
        alone = r["family"] == "finger-selection"
        assert ("generate_iris_regions" in r["required_primitives"]) is not alone
        mission = compile_text(r["mission"])
        assert mission == ir.Mission.model_validate_json(r["ir"])
        assert not environment_problems(mission)
        assert "solve_problem(" in r["reference_program"]
        for agent in r["environment"]["agents"]:
            for line in agent["instructions"]:
                assert line in r["mission"]
        ast.parse(r["reference_program"])
    # one JSON type per field, nested ones too (what Arrow needs to read the rows as one table)
    kinds: dict[str, set[str]] = defaultdict(set)
    for r in rows:
        json_kinds(r, "", kinds)
    mixed = {k: v for k, v in kinds.items() if len(v - {"null"}) > 1}
    assert not mixed, mixed
    for r in files["ood_obstacles"]:
        assert 6 <= r["difficulty"]["obstacles"] <= 8
    for r in files["ood_agents"]:
        assert r["difficulty"]["agents"] == 3
    walks = [r for r in rows if r["family"] == "footstep"]
    assert walks and all(r["metrics"]["steps"] >= 3 for r in walks)
    hands = [r for r in rows if r["family"] == "finger-selection"]
    assert hands and all(r["metrics"]["robustness"] > 0 for r in hands)


def test_files_load_with_hf_datasets(small):
    """Each split loads on its own: `load_dataset` infers one schema from the first file it reads,
    and a metric that is null in every row of one small split (an infeasible sample's objective)
    would then not cast in another, so splits are loaded one `data_files` at a time."""
    datasets = pytest.importorskip("datasets")
    for n in ("grpo", "eval", "ood_obstacles"):
        ds = datasets.load_dataset("json", data_files=str(small / f"{n}.jsonl"), split="train")
        assert ds.num_rows >= 1 and "instruction" in ds.column_names
    ds = datasets.load_dataset("json", data_files=str(small / "grpo.jsonl"), split="train")
    assert ds.num_rows == 2


def test_every_number_of_the_mission_is_in_the_instruction(small):
    for path in small.glob("*.jsonl"):
        if path.name == "progress.jsonl":
            continue
        for r in read(path):
            assert missing_numbers(r["mission"], r["instruction"]) == [], r["id"]


def test_wording_covers_every_family_and_variant():
    """Generation only (no solves): every family's draws, the infeasible and held-out ones
    included, are worded with all their numbers, in varied words."""
    rng = np.random.default_rng(0)
    cases = [("uav", uav.generate_mission(1, i, styles=(1, 3))) for i in range(4)]
    cases.append(("uav", uav.generate_mission(1, 9, boxed=True)))
    fam = {"arm": "ik", "biped": "footstep", "fingers": "finger-selection", "gripper": "grasp"}
    for m in modalities.MODALITIES:
        cases += [(fam[m], modalities.generate(m, 1, i)) for i in range(2)]
        if m != "arm":
            cases.append((fam[m], modalities.generate(m, 1, 5, infeasible=True)))
    for c in compositions.COMPOSITIONS:
        cases += [(c, compositions.generate(c, 1, i)) for i in range(2)]
    cases.append(
        (
            "multi-uav",
            compositions.generate(
                "multi-uav",
                1,
                3,
                compositions.Knobs(obstacles=(4, 8), agents=(3, 3), styles=(2, 8)),
            ),
        )
    )
    texts = set()
    for family, g in cases:
        text = instructions.describe(g.mission, family, rng)
        assert missing_numbers(g.text, text) == [], (family, g.text, text)
        texts.add(text.split(".")[0])
    assert len(texts) > 15  # openers differ


def test_same_seed_same_files_whatever_the_worker_count(small, tmp_path, capfd):
    generate_bench(tmp_path, 0, workers=2, limit=2, families=FAST, progress=False, log=quiet)
    assert "HiGHS" not in capfd.readouterr().out  # the workers share stdout: no solver banner
    for name in ("grpo", "sft", "eval", "ood_obstacles", "ood_agents"):
        assert (tmp_path / f"{name}.jsonl").read_bytes() == (small / f"{name}.jsonl").read_bytes()


@pytest.mark.parametrize("family", ["uav", "footstep", "finger-selection"])
def test_infeasible_by_design_and_the_oracle_agrees(family):
    task = next(t for t in build_plan() if t.infeasible and t.family == family)
    rec, _ = make_sample(task, 0)
    assert rec["expected_status"] == "infeasible"
    assert rec["metrics"]["status"] == "infeasible"
    assert rec["infeasible_by_design"] == INFEASIBLE_BY_DESIGN[family]
    assert missing_numbers(rec["mission"], rec["instruction"]) == []
    assert not environment_problems(compile_text(rec["mission"]))
    got = check_sample(rec, time_limit=30)
    assert got["ok"] and got["status"] == "infeasible", got


def test_an_infeasible_grasp_composition_is_kept_on_its_first_draw():
    """The joint MIP of a drone (or biped), an arm and a hand that cannot close its grasp often
    cannot prove infeasibility within the reference time limit; the hand's grasp alone does, so
    the first draw is kept (it took about six draws of 10 s each before)."""
    task = next(t for t in build_plan() if t.infeasible and t.family == "uav+ik+grasp")
    rec, timing = make_sample(task, 0)
    assert rec["expected_status"] == "infeasible" and timing["redraws"] == 0
    assert "no two points on the faces of `part`" in rec["reference_message"]  # a proof
    assert timing["solve_s"] < 5
    got = check_sample(rec, time_limit=30)
    assert got["ok"] and got["status"] == "infeasible", got


def test_the_time_estimate_weighs_each_split_by_its_size_in_the_plan():
    from m3pdsl.bench.generate import family_table

    plan = build_plan()
    some = select(plan, limit=1, families=["ik"])
    rows = [
        {
            "index": t.index,
            "record": {"expected_status": "solved"},
            "timing": {
                "total_s": 1.0 if t.split in ("grpo", "eval") else 10.0,
                "cpu_s": 1.0,
                "redraws": 0,
            },
        }
        for t in some
    ]
    n = Counter(t.split for t in plan if t.family == "ik")
    slow = sum(v for k, v in n.items() if k.startswith("ood_"))
    table = family_table(rows, some, plan, workers=1)
    line = next(x for x in table.splitlines() if x.startswith("ik "))
    assert f" {n['grpo'] + n['eval'] + 10 * slow} " in f" {line} "  # not 1 + 10 per two samples
    assert f"{sum(n.values()) / 60:.1f} min by CPU time" in table  # 1 CPU-s a sample


def test_oracle_passes_on_the_small_set(small):
    results = run_oracle(small, workers=1, progress=False)
    assert len(results) == len(load_samples(small)) == 8
    assert all(r["ok"] for r in results), [r for r in results if not r["ok"]]
    bad = load_samples(small, "eval")[0] | {"expected_status": "infeasible"}
    assert not check_sample(bad)["ok"]


def test_cli_generate_and_oracle(tmp_path, capsys):
    out = tmp_path / "b"
    assert (
        main(
            [
                "bench",
                "generate",
                "--out",
                str(out),
                "--limit",
                "1",
                "--families",
                "ik",
                "--splits",
                "eval",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    assert len(read(out / "eval.jsonl")) == 1
    assert main(["bench", "oracle", str(out), "--split", "eval", "--workers", "1"]) == 0
    assert "100.0" in capsys.readouterr().out
    assert main(["bench", "generate", "--out", str(out), "--families", "ufo"]) == 2
    assert main(["bench", "oracle", str(tmp_path / "nope")]) == 2


def test_validation_rejects_overlaps_but_allows_shared_edges():
    text = """workspace [-3, 3] x [-3, 3]
obstacle a = box (0, 0) .. (1, 1)
obstacle b = box (0.5, 0.5) .. (1.5, 1.5)
obstacle c = box (1.5, 0) .. (2, 1.5)
agent d : uav { start (-2, -2) goal (-2.05, -2) }
"""
    got = environment_problems(compile_text(text))
    assert any("`a` overlaps obstacle `b`" in p for p in got)
    assert not any("`c`" in p for p in got)  # b and c share an edge
    assert any("start and goal closer" in p for p in got)


def test_benchmark_scripts_see_the_same_generators():
    root = Path(__file__).resolve().parents[2] / "benchmarks"
    sys.path.insert(0, str(root))
    try:
        import composition_missions
        import modality_missions
        import uav_missions
    finally:
        sys.path.remove(str(root))
    assert uav_missions.generate_mission(0, 3).text == uav.generate_mission(0, 3).text
    assert modality_missions.generate("arm", 0, 1).text == modalities.generate("arm", 0, 1).text
    assert (
        composition_missions.generate("multi-ik", 0, 1).text
        == compositions.generate("multi-ik", 0, 1).text
    )


def test_reference_program_runs_in_the_sandbox_and_verifies(small):
    rec = next(r for r in load_samples(small, "eval") if r["family"] == "footstep")
    got = check_sample(rec, time_limit=60, programs=True)
    assert got["ok"] and got["program_ok"], got


def test_an_interrupted_run_resumes(tmp_path):
    opts = dict(families=["footstep"], splits=["eval"], workers=1, progress=False)
    generate_bench(tmp_path, 0, limit=1, log=quiet, **opts)
    said: list[str] = []
    generate_bench(tmp_path, 0, limit=2, log=said.append, **opts)
    assert said[0] == "resuming: 1 of 2 samples already made"
    assert [r["index"] for r in read(tmp_path / "eval.jsonl")] == [1042, 1055]

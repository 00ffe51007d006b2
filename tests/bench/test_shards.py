"""`--shard K/N`: the shards' split files, concatenated in shard order, are the whole bench's,
byte for byte (issue 27: a cluster without Ray splits the work too)."""

from __future__ import annotations

from conftest import FAST_FAMILIES

from m3pdsl.bench.generate import generate_bench, select, shard_tasks
from m3pdsl.cli import main


def test_shards_concatenate_to_the_whole_bench(small_bench, tmp_path):
    parts = []
    for k in (1, 2):
        out = tmp_path / f"shard{k}"
        generate_bench(
            out,
            0,
            workers=1,
            limit=3,
            families=FAST_FAMILIES,
            splits=("grpo", "eval"),
            shard=(k, 2),
            progress=False,
            log=lambda *_: None,
        )
        parts.append(out)
    for name in ("grpo", "eval", "sft"):
        whole = (small_bench / f"{name}.jsonl").read_bytes()
        joined = b"".join((p / f"{name}.jsonl").read_bytes() for p in parts)
        assert joined == whole, name


def test_shards_partition_every_split():
    from m3pdsl.bench.generate import build_plan

    tasks = select(build_plan(grpo=50, eval=13, sft=0, ood=7))
    shards = [shard_tasks(tasks, k, 3) for k in (1, 2, 3)]
    got = [t.index for s in shards for t in s]
    assert sorted(got) == sorted(t.index for t in tasks) and len(got) == len(set(got))


def test_a_bad_shard_is_usage(capsys, tmp_path):
    for bad in ("3/2", "0/2", "x", "1/0"):
        assert main(["bench", "generate", "--out", str(tmp_path), "--shard", bad]) == 2
        assert "--shard" in capsys.readouterr().err

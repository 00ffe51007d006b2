"""The evaluation harness: prompts in, answers from a generator, scores from real solves.

Answers are generated in batches; each batch is scored (`m3pdsl.lm.pool.score_many`: spawned
processes, a wall-clock limit per answer, a crashing or looping answer scored 0 without stopping
the run) in a background thread while the next batch is generated, so a remote endpoint or a
local model and the solver work at the same time. One warm pool serves every batch.

`evaluate` returns an `EvalResult`: one record per sample (its score, the answer text and how
the answer was made) and the metrics of `m3pdsl.evaluate.metrics`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from m3pdsl.evaluate.generators import Answer, Generator
from m3pdsl.evaluate.metrics import compute_metrics, mean_over_runs
from m3pdsl.executors import Executor, make_executor
from m3pdsl.lm.pool import score_many
from m3pdsl.lm.prompt import messages, target, user_message

Key = tuple[str, str]  # (sample id, answer text): what a score depends on within one evaluation


@dataclass
class EvalResult:
    records: list[dict[str, Any]]
    metrics: dict[str, Any]
    config: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "config": self.config,
            "metrics": self.metrics,
            "warnings": self.warnings,
            "records": self.records,
        }


def build_messages(
    sample: dict,
    fmt: str = "dsl",
    examples: Sequence[dict] = (),
    *,
    environment: bool = True,
    system: str | None = None,
) -> list[dict[str, str]]:
    """The sample's chat turns, with `examples` as worked (user, assistant) turns before it:
    the paper's baselines get one in-context example "for format alignment"."""
    turns = messages(sample, fmt, environment=environment, system=system)
    shots: list[dict[str, str]] = []
    for ex in examples:
        shots.append({"role": "user", "content": user_message(ex, environment)})
        shots.append({"role": "assistant", "content": target(ex, fmt)})
    return turns[:-1] + shots + turns[-1:]


def _record(score: dict, answer: Answer) -> dict[str, Any]:
    rec = dict(score)
    rec["answer"] = answer.text
    rec["attempts"] = answer.attempts
    rec["finish_reason"] = answer.finish_reason
    rec["grammar_ignored"] = answer.grammar_ignored
    rec["gen_error"] = answer.error
    rec["gen_time_s"] = round(answer.time_s, 3)
    rec["prompt_tokens"] = answer.prompt_tokens
    rec["completion_tokens"] = answer.completion_tokens
    return rec


def evaluate(
    samples: Sequence[dict],
    generator: Generator,
    fmt: str = "dsl",
    *,
    workers: int = 2,
    time_limit: float = 30.0,
    timeout: float | None = None,
    limit: int | None = None,
    progress: bool = True,
    batch_size: int | None = None,
    examples: Sequence[dict] = (),
    environment: bool = True,
    system: str | None = None,
    pool: Executor | None = None,
    scores: dict[Key, dict] | None = None,
    memory: int | None = None,
    executor: str = "local",
    address: str | None = None,
) -> EvalResult:
    """Generate and score an answer for each sample (the first `limit`). `time_limit` is the
    solver's, `timeout` (default `2 * time_limit + 30`) the wall-clock limit of one scoring,
    `memory` the address space of a scoring worker in bytes (`KillablePool`; None: its default).
    `executor` is where the scoring runs ("local": this host's `KillablePool`; "ray": a Ray
    cluster at `address`, `m3pdsl.executors`), with the same limits and the same scores.
    Pass a `pool` (any `Executor`) to keep its workers warm across runs (it is left open; `workers` and
    `memory` are then its own). `scores` maps (sample id, answer text) to a score already made
    with the same format and limits: such an answer is not scored again, and every new score is
    added."""
    if generator.grammar and fmt != "dsl":
        raise ValueError("the answer grammar constrains missions: use fmt='dsl' with it")
    todo = list(samples if limit is None else samples[:limit])
    size = batch_size or generator.batch_size
    scoring_limit = timeout if timeout is not None else 2 * time_limit + 30
    records: list[dict[str, Any]] = []
    warned: list[str] = []
    bars = _bars(len(todo), progress)
    t0 = time.perf_counter()
    gen_s = 0.0
    own_pool = pool is None and bool(todo)
    if own_pool:
        pool = make_executor(executor, workers, scoring_limit, memory, address)
    scorer = ThreadPoolExecutor(1, thread_name_prefix="m3p-score")
    pending: list[tuple[Future, list[Key], list[Key], list[Answer]]] = []
    known = scores if scores is not None else {}
    scored_now: set[Key] = set()  # scored by this call; the others were taken from `scores`

    def collect(done: tuple[Future, list[Key], list[Key], list[Answer]]) -> None:
        fut, fresh, keys, answers = done
        for key, score in zip(fresh, fut.result(), strict=True):
            known[key] = score
            scored_now.add(key)
        records.extend(_record(known[k], a) for k, a in zip(keys, answers, strict=True))
        if bars:
            bars[1].update(len(answers))

    try:
        for start in range(0, len(todo), size):
            batch = todo[start : start + size]
            prompts = [
                build_messages(s, fmt, examples, environment=environment, system=system)
                for s in batch
            ]
            g0 = time.perf_counter()
            answers = generator.complete(prompts, batch)
            gen_s += time.perf_counter() - g0
            if bars:
                bars[0].update(len(batch))
            if generator.grammar and not warned and any(a.grammar_ignored for a in answers):
                msg = (
                    "the endpoint returned answers the grammar does not allow: it ignored the "
                    "grammar (structured_outputs) field; those answers are flagged grammar_ignored"
                )
                warned.append(msg)
                print(f"m3p eval: warning: {msg}", file=sys.stderr)
            keys = [(str(s["id"]), a.text) for s, a in zip(batch, answers, strict=True)]
            # only answers not scored before (in an earlier run) go to the pool
            fresh = {k: s for k, s in zip(keys, batch, strict=True) if k not in known}
            jobs = [(s, text) for (_, text), s in fresh.items()]
            fresh_keys = list(fresh)
            fut = scorer.submit(
                score_many,
                jobs,
                fmt,
                workers=workers,
                time_limit=time_limit,
                timeout=scoring_limit,
                pool=pool,
            )
            # at most one batch is scored while the next one is generated
            while pending:
                collect(pending.pop(0))
            pending.append((fut, fresh_keys, keys, answers))
        while pending:
            collect(pending.pop(0))
    finally:
        scorer.shutdown(wait=True, cancel_futures=True)
        if own_pool and pool is not None:
            pool.close()
        for bar in bars:
            bar.close()
    metrics = compute_metrics(records)
    metrics["time_s"] = {
        "total": round(time.perf_counter() - t0, 2),
        "generation": round(gen_s, 2),
        # over the answers scored here: a reused score's time was spent by an earlier call
        "scoring_mean": round(
            sum(known[k]["time_s"] for k in scored_now) / max(1, len(scored_now)), 3
        ),
        "reused": len(records) - len(scored_now),
    }
    errors = metrics["generation"]["errors"]
    if errors:
        first = next(r["gen_error"] for r in records if r.get("gen_error"))
        warned.append(f"{errors} generation request(s) failed (first: {first}); scored as empty")
    splits = sorted({str(s.get("split")) for s in todo})
    config = {
        "split": splits[0] if len(splits) == 1 else ",".join(splits),
        "format": fmt,
        "n": len(todo),
        "workers": workers,
        "time_limit": time_limit,
        "timeout": scoring_limit,
        "worker_memory": None if pool is None else pool.memory,
        "batch_size": size,
        "shots": len(examples),
        "environment": environment,
        **generator.describe(),
    }
    return EvalResult(records, metrics, config, warned)


def evaluate_runs(
    samples: Sequence[dict],
    generator: Generator,
    seeds: Sequence[int],
    fmt: str = "dsl",
    *,
    workers: int = 2,
    time_limit: float = 30.0,
    timeout: float | None = None,
    pool: Executor | None = None,
    memory: int | None = None,
    executor: str = "local",
    address: str | None = None,
    **kw: Any,
) -> dict[str, Any]:
    """The paper's protocol: one evaluation per sampling seed (the generator's `seed`), reported
    as one JSON document. Its `metrics` hold every figure's mean over the runs and, beside each
    rate, `<key>_std` (`mean_over_runs`); `config` is the first run's, with `runs` and `seeds`;
    `records` and `warnings` are the first run's; `runs` keeps each run's seed, metrics and
    records. One warm pool scores every run, and an answer a sample already got in an earlier
    run is not scored again; the generator's seed is put back after. Keyword arguments go to
    `evaluate`."""
    if not seeds:
        raise ValueError("no seeds: give one per run")
    if len(seeds) > 1 and not generator.temperature:
        raise ValueError("greedy decoding gives the same answers every run: sample to repeat runs")
    scoring_limit = timeout if timeout is not None else 2 * time_limit + 30
    own_pool = pool is None
    pool = pool or make_executor(executor, workers, scoring_limit, memory, address)
    runs: list[EvalResult] = []
    scores: dict[Key, dict] = {}  # a sampled answer often repeats across runs: scored once
    first_seed = generator.seed
    try:
        for seed in seeds:
            generator.seed = seed
            runs.append(
                evaluate(
                    samples,
                    generator,
                    fmt,
                    workers=workers,
                    time_limit=time_limit,
                    timeout=timeout,
                    pool=pool,
                    scores=scores,
                    **kw,
                )
            )
    finally:
        generator.seed = first_seed
        if own_pool:
            pool.close()
    doc = runs[0].to_json()
    doc["config"] = {**doc["config"], "runs": len(runs), "seeds": list(seeds)}
    doc["metrics"] = mean_over_runs([r.metrics for r in runs])
    doc["runs"] = [
        {"seed": seed, "metrics": r.metrics, "records": r.records}
        for seed, r in zip(seeds, runs, strict=True)
    ]
    return doc


def _bars(total: int, progress: bool) -> list:
    if not progress or not total:
        return []
    from tqdm import tqdm

    return [
        tqdm(total=total, desc="generating", unit="answer", position=0),
        tqdm(total=total, desc="scoring", unit="answer", position=1),
    ]


__all__ = ["EvalResult", "build_messages", "evaluate", "evaluate_runs"]

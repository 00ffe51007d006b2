"""The paper's four GRPO rewards, verified by the solver: format, API coverage, exec, correctness.

TRL calls each reward function on the same batch in turn. Scoring a completion means compiling
it and solving a MIP (seconds), so a batch is scored once — every completion in parallel in a
warm `KillablePool` (`m3pdsl.lm.score_many`) — and the four functions read a cache keyed by
sample id and completion text. Model answers are untrusted: a program that loops, a mission
with a thousand regions, code that kills its interpreter. The pool gives each scoring a
wall-clock limit (`timeout`, compile and solve included) and isolates crashes; such an answer
scores 0 on exec and correctness (and on API coverage: nothing ran to be logged), and training
never waits on it for longer than `timeout`.

    scorer = RewardScorer("dsl", workers=2, time_limit=5, timeout=20)
    GRPOTrainer(..., reward_funcs=scorer.reward_funcs(), args=GRPOConfig(reward_weights=[1, 2, 1, 1]))
    ...
    scorer.close()
"""

from __future__ import annotations

import json
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any

from m3pdsl.executors import Executor, make_executor
from m3pdsl.lm.numbers import relexicalize
from m3pdsl.lm.pool import score_many

# The four rewards in the paper's order, with the score field each reads and its paper weight.
REWARDS: tuple[tuple[str, str, float], ...] = (
    ("format", "format", 1.0),  # R_format: the think/code schema
    ("api", "api", 2.0),  # R_API: |used ∩ required| / |required| from the call log
    ("exec", "exec", 1.0),  # R_exec: it compiles (runs) and the solver returns a status
    ("correct", "correct", 1.0),  # R_corr: expected status and the verifier passes
)
PAPER_REWARD_WEIGHTS: tuple[float, ...] = tuple(w for _, _, w in REWARDS)


def completion_text(completion: Any) -> str:
    """The text of a TRL completion: a string (standard format) or the assistant turns of a
    conversational completion (a list of `{"role", "content"}`)."""
    if isinstance(completion, str):
        return completion
    if isinstance(completion, list):
        return "".join(
            str(m.get("content") or "")
            for m in completion
            if isinstance(m, dict) and m.get("role", "assistant") == "assistant"
        )
    if isinstance(completion, dict):
        return str(completion.get("content") or "")
    raise TypeError(f"cannot read a completion of type {type(completion).__name__}")


class RewardScorer:
    """Scores batches of completions once and serves the four rewards from a cache.

    `time_limit` is the solver's limit (a solve past it returns its best plan or none);
    `timeout` is the wall-clock limit of one whole scoring in the pool (default
    `2 * time_limit + 30`, as `score_many`). `executor` is where the scoring runs: "local"
    (this host's `KillablePool`) or "ray" (one Ray cluster, at `address`, serving every
    trainer rank; `m3pdsl.executors.RayExecutor`), same limits, same scores. `cache_size` bounds the cache (least recently
    used out first): GRPO repeats a prompt `num_generations` times and a converged policy
    repeats its answers, so hits are common, but nothing older than a few steps is needed.
    """

    def __init__(
        self,
        fmt: str = "dsl",
        *,
        workers: int = 2,
        time_limit: float = 5.0,
        timeout: float | None = None,
        cache_size: int = 4096,
        isolation: str = "auto",
        executor: str = "local",
        address: str | None = None,
    ):
        self.fmt = fmt
        self.workers = workers
        self.time_limit = time_limit
        self.timeout = timeout if timeout is not None else 2 * time_limit + 30
        self.isolation = isolation
        self.executor = executor  # "local" (this host) or "ray" (`m3pdsl.executors`)
        self.address = address
        self.cache_size = cache_size
        self._cache: OrderedDict[tuple[str, str], dict] = OrderedDict()
        self._samples: dict[str, dict] = {}
        self._pool: Executor | None = None
        self.stats = {"scored": 0, "cache_hits": 0, "timeouts": 0, "crashes": 0, "seconds": 0.0}

    # -- scoring ------------------------------------------------------------------------------

    @property
    def pool(self) -> Executor:
        """The warm pool, started on first use (spawned workers import the solver stack once)."""
        if self._pool is None:
            self._pool = make_executor(
                self.executor, self.workers, self.timeout, address=self.address
            )
        return self._pool

    def _sample(self, sample_json: str | dict) -> dict:
        if isinstance(sample_json, dict):
            return sample_json
        # the same sample repeats num_generations times a batch: parse each once
        hit = self._samples.get(sample_json)
        if hit is None:
            if len(self._samples) > self.cache_size:
                self._samples.clear()
            hit = self._samples[sample_json] = json.loads(sample_json)
        return hit

    def score(self, samples: Sequence[dict], texts: Sequence[str]) -> list[dict]:
        """The scores (`m3pdsl.lm.score_completion` dicts) of `texts` against `samples`; the
        uncached ones are scored in one parallel pass."""
        if len(samples) != len(texts):
            raise ValueError(f"{len(samples)} samples for {len(texts)} completions")
        keys = [(s["id"], t) for s, t in zip(samples, texts, strict=True)]
        todo: dict[tuple[str, str], tuple[dict, str]] = {}
        for k, s, t in zip(keys, samples, texts, strict=True):
            if k in self._cache:
                self._cache.move_to_end(k)
                self.stats["cache_hits"] += 1
            else:
                todo.setdefault(k, (s, t))
        if todo:
            t0 = time.monotonic()
            jobs = list(todo.values())
            scores = score_many(
                jobs,
                self.fmt,
                time_limit=self.time_limit,
                timeout=self.timeout,
                isolation=self.isolation,
                pool=self.pool,
            )
            self.stats["seconds"] += time.monotonic() - t0
            for k, sc in zip(todo, scores, strict=True):
                err = str(sc.get("error") or "")
                self.stats["timeouts"] += err.startswith("timeout:")
                self.stats["crashes"] += err.startswith("crashed:")
                self.stats["scored"] += 1
                self._cache[k] = sc
            while len(self._cache) > self.cache_size:
                self._cache.popitem(last=False)
        return [self._cache[k] for k in keys]

    def score_batch(
        self,
        completions: Sequence[Any],
        sample_json: Sequence[str],
        number_table: Sequence[str] | None = None,
    ) -> list[dict]:
        """`score` on TRL's arguments: the completions, the `sample_json` column and, for a
        model that writes number placeholders, the `number_table` column (each completion's
        placeholders are replaced by the numbers before it is scored)."""
        samples = [self._sample(j) for j in sample_json]
        texts = [completion_text(c) for c in completions]
        if number_table is not None:
            texts = [
                relexicalize(t, json.loads(tab) if isinstance(tab, str) else list(tab))
                for t, tab in zip(texts, number_table, strict=True)
            ]
        return self.score(samples, texts)

    # -- the reward functions -------------------------------------------------------------

    def reward_func(self, name: str) -> Callable[..., list[float]]:
        """The reward function named `name` ("format", "api", "exec", "correct") with TRL's
        signature; its `__name__` is `reward_<name>`, which TRL logs it by."""
        field = {n: f for n, f, _ in REWARDS}.get(name)
        if field is None:
            raise ValueError(
                f"unknown reward {name!r}: use one of {', '.join(n for n, *_ in REWARDS)}"
            )

        def reward(
            prompts=None, completions=None, sample_json=None, number_table=None, **kwargs
        ) -> list[float]:
            if completions is None or sample_json is None:
                raise ValueError(
                    "the rewards need the `completions` and the dataset's `sample_json` column "
                    "(build the dataset with training.data.to_dataset)"
                )
            scores = self.score_batch(completions, sample_json, number_table)
            return [float(sc[field]) for sc in scores]

        reward.__name__ = f"reward_{name}"
        reward.__qualname__ = reward.__name__
        return reward

    def reward_funcs(self) -> list[Callable[..., list[float]]]:
        """The four rewards in the paper's order (pair with `PAPER_REWARD_WEIGHTS`)."""
        return [self.reward_func(n) for n, *_ in REWARDS]

    def close(self) -> None:
        """Stop the pool's workers (a later score starts a fresh pool)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __enter__(self) -> RewardScorer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def total_reward(score: dict, weights: Sequence[float] = PAPER_REWARD_WEIGHTS) -> float:
    """R_rew = sum of the weighted rewards of one score (what GRPO's advantage is built from)."""
    return sum(w * float(score[f]) for (_, f, _), w in zip(REWARDS, weights, strict=True))


__all__ = [
    "PAPER_REWARD_WEIGHTS",
    "REWARDS",
    "RewardScorer",
    "completion_text",
    "total_reward",
]

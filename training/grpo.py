"""Stage 2: GRPO with solver-verified rewards, TRL's `GRPOTrainer`.

The paper's GRPO table (M3P-R1, appendix "Fine-tuning Detail") is the default (`PAPER_GRPO`):
800 steps, per-device batch 4 with 4 generations per prompt, learning rate 2e-6, no KL term
(beta 0), no accumulation, AdamW, a linear schedule with 10% warmup, weight decay 0.001,
sampling at temperature 0.6 with top-p 0.95, top-k 50 and min-p 0.1, bf16, and the rewards
weighted 1 (format), 2 (API coverage), 1 (exec), 1 (correctness). The loss is TRL's `"grpo"`
(each completion's token mean, then the group mean: the paper's 1/G sum 1/T_i sum_t), the
advantage the group-normalized reward ((r - mean) / std within the group, `scale_rewards=
"group"`).

Two settings of the table do not carry over as such: the paper's 8192-token sequence length is
prompt and completion together, and TRL 1.x caps only the completion (`max_completion_length`,
default here 4096: the paper prompt with the ENVIRONMENT block is ~1,500 tokens for Qwen's
tokenizer, the longest reference answer ~2,000); and the paper stops at `</call>` or EOS,
where this schema has no `</call>` (the answer ends with `</code>`, then the chat template's
end of turn, `<|im_end|>`, which is the EOS the trainer stops at).

The rewards (`training.rewards.RewardScorer`) score each completion once in a warm, killable
process pool; a scoring past `--reward-timeout` seconds is killed and scores 0.

    python -m training.grpo --bench BENCH --format dsl --model SFT_ADAPTER --out OUT
    python -m training.grpo ... --use-vllm --grammar      # vLLM colocate, grammar-constrained

`--model` is a full-weights folder (a new LoRA adapter is trained on it, or every weight with
`--full`) or an SFT adapter folder (training continues that adapter, as the paper's stage 2
continues stage 1's).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any

from m3pdsl.lm.numbers import PLACEHOLDER_TOKENS, uses_placeholders
from training.common import (
    LORA_ALPHA,
    LORA_R,
    CpuClock,
    absolute_name,
    add_stage_arguments,
    check_placeholders,
    given,
    load_model,
    load_tokenizer,
    lora_config,
    precision_kwargs,
    write_info,
    writes_placeholders,
)
from training.rewards import PAPER_REWARD_WEIGHTS, RewardScorer, total_reward

PAPER_GRPO: dict[str, Any] = {
    "max_steps": 800,
    "per_device_train_batch_size": 4,
    "num_generations": 4,
    "max_completion_length": 4096,
    "learning_rate": 2e-6,
    "beta": 0.0,
    "gradient_accumulation_steps": 1,
    "optim": "adamw_torch",
    "lr_scheduler_type": "linear",
    "warmup_steps": 0.1,  # transformers 5: a float in [0, 1) is a ratio of the total steps
    "weight_decay": 0.001,
    "temperature": 0.6,
    "top_p": 0.95,
    "top_k": 50,
    "min_p": 0.1,
    "reward_weights": list(PAPER_REWARD_WEIGHTS),
    "loss_type": "grpo",
    "scale_rewards": "group",
}

# Reward scoring: the solver's time limit and the wall-clock limit of one scoring. The bench's
# UAV solves take 1 to 20 s; a short limit keeps a step's rewards bounded (a plan the solver
# has not finished by then scores as the solver left it).
REWARD_TIME_LIMIT = 10.0
REWARD_TIMEOUT = 40.0


def grpo_config(
    out_dir: str | os.PathLike,
    *,
    use_vllm: bool = False,
    vllm_mode: str = "colocate",
    grammar: bool = False,
    fmt: str = "dsl",
    tokenizer=None,
    **overrides: Any,
):
    """A `GRPOConfig` with the paper's settings, then `overrides` (any `GRPOConfig` field).
    `use_vllm` generates with vLLM, colocated on the training GPUs (`vllm_mode="colocate"`) or
    on a `trl vllm-serve` server (`"server"`); `grammar` constrains its
    decoding to the answer's grammar (`training.grammar`; the `tokenizer` says which answer
    tags are single tokens)."""
    from trl import GRPOConfig

    kwargs: dict[str, Any] = {
        **PAPER_GRPO,
        **precision_kwargs(),
        "output_dir": str(out_dir),
        "save_strategy": "no",  # the final checkpoint is saved by train_grpo
        "logging_steps": 1,
        "report_to": "none",
        "seed": 0,
    }
    if use_vllm:
        if vllm_mode not in ("colocate", "server"):
            raise ValueError(f"vllm_mode must be colocate or server, got {vllm_mode!r}")
        kwargs.update({"use_vllm": True, "vllm_mode": vllm_mode})
    if grammar:
        if not use_vllm:
            raise ValueError("grammar-constrained generation needs vLLM (--use-vllm)")
        from training.grammar import vllm_generation_kwargs

        kwargs["generation_kwargs"] = {
            **(overrides.pop("generation_kwargs", None) or {}),
            **vllm_generation_kwargs(fmt, tokenizer),
        }
        # TRL refuses the importance-sampling correction under structured outputs unless vLLM
        # returns each token's candidate set (vLLM >= 0.28): see GRPOConfig's docs
        kwargs.setdefault("vllm_importance_sampling_correction", False)
    kwargs.update(overrides)
    return GRPOConfig(**kwargs)


def mask_rollout_placeholders(model, tokenizer) -> None:
    """Make `model.generate` (the one TRL's rollouts call, under any PEFT wrapper) never sample
    a placeholder its prompt lacks, as `LocalModel` does at evaluation: a row whose prompt has
    `<N0>` .. `<Nk>` may write only those (placeholders are numbered in order of appearance).
    Without it a rollout can write a placeholder that stands for no number, and that answer
    cannot be scored for what it means."""
    import torch
    from transformers import LogitsProcessor, LogitsProcessorList

    ids = torch.tensor(tokenizer.convert_tokens_to_ids(list(PLACEHOLDER_TOKENS)))

    class _PromptPlaceholders(LogitsProcessor):
        def __call__(self, input_ids, scores):
            present = (input_ids.unsqueeze(-1) == ids.to(input_ids.device)).any(dim=1)
            # a row may use placeholders 0 .. (highest present); the rest are banned
            rank = torch.arange(ids.numel(), device=input_ids.device)
            top = torch.where(present, rank, torch.full_like(rank, -1)).max(dim=1).values
            banned = rank.unsqueeze(0) > top.unsqueeze(1)
            cols = ids.to(scores.device)
            keep = cols < scores.shape[1]
            mask = torch.zeros_like(scores, dtype=torch.bool)
            mask[:, cols[keep]] = banned[:, keep]
            return scores.masked_fill(mask, float("-inf"))

    inner = model.get_base_model() if hasattr(model, "get_base_model") else model
    generate = inner.generate

    def masked_generate(*args, **kwargs):
        procs = LogitsProcessorList(kwargs.pop("logits_processor", None) or [])
        procs.append(_PromptPlaceholders())
        return generate(*args, logits_processor=procs, **kwargs)

    inner.generate = masked_generate


FILTERS = ("reward", "correct", "greedy", "sharpen")


def group_differs(
    scores: Sequence[dict], by: str = "reward", weights: Sequence[float] = PAPER_REWARD_WEIGHTS
) -> bool:
    """Whether a group of answers' scores gives GRPO an advantage to learn from: their total
    rewards differ (`by="reward"`), or some are right and some wrong (`by="correct"` and
    `"sharpen"`, and `"greedy"`, whose group holds the greedy answer beside the sampled ones)."""
    if by in ("correct", "greedy", "sharpen"):
        return len({bool(sc["correct"]) for sc in scores}) > 1
    if by == "reward":
        return len({round(total_reward(sc, weights), 9) for sc in scores}) > 1
    raise ValueError(f"by must be one of {', '.join(FILTERS)}, got {by!r}")


def informative_prompts(
    model_dir: str | os.PathLike,
    samples: Sequence[dict],
    fmt: str = "dsl",
    *,
    answers: int = 4,
    want: int | None = None,
    temperature: float = PAPER_GRPO["temperature"],
    top_p: float = PAPER_GRPO["top_p"],
    top_k: int = PAPER_GRPO["top_k"],
    min_p: float | None = PAPER_GRPO["min_p"],
    max_new_tokens: int = PAPER_GRPO["max_completion_length"],
    style: str = "short",
    batch_size: int = 16,
    seed: int = 0,
    scorer: RewardScorer | None = None,
    workers: int = 2,
    time_limit: float = REWARD_TIME_LIMIT,
    timeout: float = REWARD_TIMEOUT,
    weights: Sequence[float] = PAPER_REWARD_WEIGHTS,
    by: str = "reward",
    progress: bool = True,
) -> tuple[list[dict], dict]:
    """The samples on which GRPO has something to learn, and what the search saw.

    GRPO's advantage is the reward's deviation from its group's mean, so a prompt whose sampled
    answers all score the same (all right, or all wrong the same way) gives no gradient; with a
    confident SFT model that is most prompts. This samples `answers` answers to each sample
    with the rollout's settings (temperature, top-p, top-k, min-p; the placeholder mask as in
    the rollouts), scores them with the four rewards and keeps a sample where
    - `by="reward"`: the total rewards differ (every group with an advantage);
    - `by="correct"`: some answers are right and some wrong (a pass rate strictly between 0
      and 1, what DAPO's dynamic sampling keeps online);
    - `by="greedy"`: the greedy answer is wrong and a sampled one is right. A sampled group of
      a prompt the greedy answer gets right mostly teaches the policy to avoid its own sampling
      accidents, which leaves the greedy answer as it was; these are the prompts where the
      advantage points away from the greedy answer. Prompts whose greedy answer is right are
      not sampled;
    - `by="sharpen"`: the greedy answer is right and the sampled ones are right and wrong.
      These groups teach the policy to avoid its own sampling accidents: they raise SR under
      sampled decoding (the paper's protocol) and leave the greedy answer where it was.
      Prompts whose greedy answer is wrong are not sampled.
    It stops once `want` are kept. The stats count the candidates tried, those kept, those
    whose sampled answers are all right and all wrong, those whose greedy answer is right
    (`by="greedy"` and `"sharpen"`), and the kept ones per family."""
    from m3pdsl.evaluate.generators import LocalModel
    from training.data import prompt_messages

    if answers < 2 and by != "greedy":
        raise ValueError(f"answers must be at least 2 to see a difference, got {answers}")
    group_differs([], by)  # an unknown `by` fails before the model loads
    lm = LocalModel(model_dir)
    own = scorer is None
    scorer = scorer or RewardScorer(fmt, workers=workers, time_limit=time_limit, timeout=timeout)
    per_batch = max(1, batch_size // answers)
    kept: list[dict] = []
    stats: dict[str, Any] = {"candidates": 0, "kept": 0, "all_right": 0, "all_wrong": 0}
    if by in ("greedy", "sharpen"):
        stats["greedy_right"] = 0
    families: dict[str, int] = {}

    def answer(chunk, encoded, n, temp, seed_):
        ids = [p for p, _ in encoded for _ in range(n)]
        tables = [t for _, t in encoded for _ in range(n)]
        outs = lm.generate_batch(ids, max_new_tokens, temp, top_p, seed_, tables, top_k, min_p)
        texts = [lm.decode(o, t) for (o, _), t in zip(outs, tables, strict=True)]
        return scorer.score([s for s in chunk for _ in range(n)], texts)

    bar = None
    if progress:
        from tqdm import tqdm

        # over the candidates, the ones kept beside it: it may stop early, at `want` kept
        bar = tqdm(total=len(samples), desc="informative prompts", unit="candidate")
    try:
        for start in range(0, len(samples), per_batch):
            if want is not None and len(kept) >= want:
                break
            chunk = list(samples[start : start + per_batch])
            encoded = [lm.prompt_ids(prompt_messages(s, fmt, style)) for s in chunk]
            stats["candidates"] += len(chunk)
            first: list[list[dict]] = [[] for _ in chunk]
            if by in ("greedy", "sharpen"):
                greedy = answer(chunk, encoded, 1, 0.0, None)
                stats["greedy_right"] += sum(bool(sc["correct"]) for sc in greedy)
                # greedy: the greedy answer is one of the group; sharpen: only the samples
                first = [[sc] if by == "greedy" else [] for sc in greedy]
                want_right = by == "sharpen"
                todo = [i for i, sc in enumerate(greedy) if bool(sc["correct"]) == want_right]
            else:
                todo = list(range(len(chunk)))
            if todo:
                sub = [chunk[i] for i in todo]
                scores = answer(sub, [encoded[i] for i in todo], answers, temperature, seed + start)
                for j, i in enumerate(todo):
                    group = scores[j * answers : (j + 1) * answers]
                    right = [bool(sc["correct"]) for sc in group]
                    stats["all_right"] += all(right)
                    stats["all_wrong"] += not any(right)
                    if group_differs(first[i] + group, by, weights):
                        kept.append(chunk[i])
                        family = chunk[i]["family"]
                        families[family] = families.get(family, 0) + 1
            if bar is not None:
                bar.update(len(chunk))
                bar.set_postfix(kept=f"{len(kept)}/{want}" if want is not None else len(kept))
    finally:
        if bar is not None:
            bar.close()
        if own:
            scorer.close()
    stats["kept"] = len(kept)
    stats["families"] = dict(sorted(families.items()))
    return kept, stats


def train_grpo(
    model_dir: str | os.PathLike,
    train_dataset,
    out_dir: str | os.PathLike,
    fmt: str = "dsl",
    *,
    lora: bool = True,
    lora_r: int = LORA_R,
    lora_alpha: int = LORA_ALPHA,
    reward_workers: int = 2,
    reward_time_limit: float = REWARD_TIME_LIMIT,
    reward_timeout: float = REWARD_TIMEOUT,
    reward_executor: str = "local",
    reward_address: str | None = None,
    use_vllm: bool = False,
    vllm_mode: str = "colocate",
    grammar: bool = False,
    callbacks: Sequence | None = None,
    scorer: RewardScorer | None = None,
    **config: Any,
) -> dict:
    """GRPO on `model_dir` (full weights, or an adapter folder whose adapter keeps training)
    over a dataset of `training.data.to_dataset` rows (the prompt and `sample_json` are read);
    the checkpoint goes to `out_dir`. Returns the info written beside it. A `scorer` passed in
    is used (and left open); otherwise one is made and closed here."""
    from trl import GRPOTrainer

    if "sample_json" not in train_dataset.column_names:
        raise ValueError("the GRPO dataset needs a sample_json column (training.data.to_dataset)")
    clock = CpuClock.start()
    tok = load_tokenizer(model_dir)
    check_placeholders(tok, train_dataset)
    if grammar and uses_placeholders(tok):
        raise ValueError(
            "the model writes number placeholders (<N0>, ...), which the answer grammar does "
            "not allow: train it without grammar"
        )
    model = load_model(model_dir, trainable_adapter=True)
    absolute_name(model)
    if uses_placeholders(tok) and not use_vllm:
        mask_rollout_placeholders(model, tok)
    is_peft = hasattr(model, "peft_config")
    peft_config = lora_config(lora_r, lora_alpha) if lora and not is_peft else None
    args = grpo_config(
        out_dir,
        use_vllm=use_vllm,
        vllm_mode=vllm_mode,
        grammar=grammar,
        fmt=fmt,
        tokenizer=tok,
        **config,
    )
    own = scorer is None
    scorer = scorer or RewardScorer(
        fmt,
        workers=reward_workers,
        time_limit=reward_time_limit,
        timeout=reward_timeout,
        executor=reward_executor,
        address=reward_address,
    )
    ds = train_dataset.remove_columns(
        [
            c
            for c in train_dataset.column_names
            if c not in ("prompt", "sample_json", "sample_id", "number_table")
        ]
    )
    try:
        trainer = GRPOTrainer(
            model=model,
            reward_funcs=scorer.reward_funcs(),
            args=args,
            train_dataset=ds,
            processing_class=tok,
            peft_config=peft_config,
            callbacks=list(callbacks or []),
        )
        trainer.train()
        trainer.save_model(str(out_dir))
        tok.save_pretrained(str(out_dir))
    finally:
        if own:
            scorer.close()
    history = trainer.state.log_history
    info = {
        "stage": "grpo",
        "format": fmt,
        "model": str(model_dir),
        "lora": bool(peft_config is not None or is_peft),
        "samples": len(ds),
        "steps": trainer.state.global_step,
        "rewards": [
            {k: v for k, v in h.items() if k.startswith("rewards/") or k in ("reward", "step")}
            for h in history
            if "reward" in h
        ],
        "reward_stats": dict(scorer.stats),
        "reward_time_limit": reward_time_limit,
        "reward_timeout": reward_timeout,
        "config": {k: getattr(args, k) for k in (*PAPER_GRPO, "bf16", "use_cpu", "use_vllm")},
        "overrides": config,
        "cpu_s": round(clock.cpu_s(), 1),
        "wall_s": round(clock.wall_s(), 1),
    }
    write_info(out_dir, info)
    return info


def cpu_tiny_overrides() -> dict[str, Any]:
    """What a tiny model on the CPU gets instead of the paper's 8B settings: a learning rate for
    a small network (2e-6 moves a tiny model nowhere in the few steps a CPU affords), 2 prompts
    a step, completions cut at 640 tokens (a mission fits in ~550; Python programs need the
    `--max-completion-length` raised)."""
    return {
        "learning_rate": 2e-5,
        "per_device_train_batch_size": 8,
        "num_generations": 4,
        "max_completion_length": 640,
        "max_steps": 20,
        "logging_steps": 1,
    }


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m training.grpo",
        description="GRPO with the paper's four solver-verified rewards (stage 2).",
    )
    add_stage_arguments(p, "grpo", "full-weights folder or SFT adapter folder")
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--batch-size", type=int, default=None, help="completions per device step")
    p.add_argument("--num-generations", type=int, default=None)
    p.add_argument("--max-completion-length", type=int, default=None)
    p.add_argument("--temperature", type=float, default=None)
    p.add_argument("--reward-workers", type=int, default=2)
    p.add_argument("--reward-time-limit", type=float, default=REWARD_TIME_LIMIT)
    p.add_argument("--reward-timeout", type=float, default=REWARD_TIMEOUT)
    p.add_argument(
        "--reward-executor",
        choices=("local", "ray"),
        default="local",
        help="where rewards are scored: this host's workers, or a Ray cluster every rank shares",
    )
    p.add_argument("--reward-address", default=None, help="the Ray cluster's HOST:PORT")
    p.add_argument("--use-vllm", action="store_true", help="generate with vLLM")
    p.add_argument("--vllm-mode", default="colocate", choices=("colocate", "server"))
    p.add_argument("--vllm-server-base-url", default=None, help="server mode: the server's URL")
    p.add_argument("--grammar", action="store_true", help="vLLM structured outputs: the grammar")
    p.add_argument("--vllm-gpu-memory-utilization", type=float, default=None)
    p.add_argument(
        "--cpu-tiny",
        action="store_true",
        help="settings for a tiny model on the CPU (short prompt, lr 2e-5, 640 tokens, 20 steps)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from training.data import load_split, to_dataset

    a = build_parser().parse_args(argv)
    style = a.prompt_style or ("short" if a.cpu_tiny else "paper")
    samples = load_split(a.bench, a.split, families=a.families, modal=a.modal, limit=a.limit)
    overrides: dict[str, Any] = cpu_tiny_overrides() if a.cpu_tiny else {}
    overrides.update(
        given(
            (
                ("max_steps", a.max_steps),
                ("learning_rate", a.lr),
                ("per_device_train_batch_size", a.batch_size),
                ("num_generations", a.num_generations),
                ("max_completion_length", a.max_completion_length),
                ("temperature", a.temperature),
                ("vllm_gpu_memory_utilization", a.vllm_gpu_memory_utilization),
                ("vllm_server_base_url", a.vllm_server_base_url),
            )
        )
    )
    info = train_grpo(
        a.model,
        to_dataset(
            samples, a.fmt, style, with_target=False, placeholders=writes_placeholders(a.model)
        ),
        a.out,
        a.fmt,
        lora=not a.full,
        lora_r=a.lora_r,
        lora_alpha=a.lora_alpha,
        reward_workers=a.reward_workers,
        reward_time_limit=a.reward_time_limit,
        reward_timeout=a.reward_timeout,
        reward_executor=a.reward_executor,
        reward_address=a.reward_address,
        use_vllm=a.use_vllm,
        vllm_mode=a.vllm_mode,
        grammar=a.grammar,
        **overrides,
    )
    last = info["rewards"][-1] if info["rewards"] else {}
    print(
        f"GRPO done: {info['steps']} steps, last reward {last.get('reward', float('nan')):.3f}, "
        f"{info['cpu_s'] / 60:.1f} CPU-min; checkpoint in {a.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

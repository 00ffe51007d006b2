"""From scratch on the CPU: a tiny model learns to write missions (or Python programs) by SFT and
then GRPO with the solver-verified rewards, evaluated on the bench's eval split after each stage.

No weights can be downloaded here, so the model starts random: a tokenizer trained on the
project's own corpus (the GRPO split's instructions, missions and programs; never the eval
split) and a tiny Qwen3 (`m3pdsl.lm.tiny`, "small": ~1.8M parameters). The stages, per format
(`dsl`, `python`):

- stage 0, supervised warm-up (full weights): every reference answer of the GRPO split (which
  holds the SFT split) for `--warmup-epochs` (`--python-warmup-epochs`), each epoch a fresh
  variant of every sample (numbers moved, the instruction written anew from the mission:
  `--augment --reword`, `training.augment`); with `--warmup-budget`, for that many CPU-minutes,
  the epochs a cap. Not in the paper: its base model is pretrained, a random one learns nothing
  from 100 demonstrations.
- stage 1, SFT (the paper's LoRA, r=16, alpha=32 on q/k/v/o/gate/up/down): the SFT split's
  samples among them.
- evaluation "after SFT" (stages 0 and 1).
- stage 2, GRPO (TRL's `GRPOTrainer`, the paper's four rewards weighted 1, 2, 1, 1, no KL term,
  temperature 0.6, top-p 0.95, top-k 50), continuing the stage-1 adapter, rewards scored in a
  warm killable pool with a short solver time limit. `--grpo-recipe` picks its settings, and
  each of them has its own flag that overrides the recipe:
  - `sharpen` (the default): the prompts are fresh variants of GRPO-split samples
    (`--grpo-variants`, `training.augment.checked_variants`: each with its own geometry, kept
    where its reference still solves), and before training 8 answers are sampled to each
    (`--grpo-filter 8 --grpo-filter-by sharpen`, `training.grpo.informative_prompts`); only
    the prompts whose greedy answer is right and whose samples are right and wrong are kept,
    so every group's advantage points at an answer the model already gives. 8 generations a
    prompt, min-p off, 60 steps of 16 completions, lr 1e-3. Where no prompt qualifies, the
    GRPO checkpoint is the SFT adapter unchanged, and its record says so.
  - `paper`: the GRPO-split prompts themselves, the paper's 4 generations and min-p 0.1,
    30 steps of 8 completions, lr 2e-4. With a confident model most groups then hold one
    answer and have no advantage.
  `--grpo-prompts` reads the prompts an earlier run wrote (`grpo/prompts.jsonl`); see
  training/README.md for what each setting measured.
- evaluation "after GRPO".

The model reads and writes the instruction's numbers as placeholder tokens (`--placeholders`,
`m3pdsl.lm.numbers`): a tiny model learns the missions' structure long before it learns to copy
a coordinate digit by digit, and a placeholder is one token to copy. Each number of the
instruction is a placeholder of its own (`--placeholder-scheme occurrence`), so the mission's
placeholders mostly count up by one; `value` is the first scheme (one per distinct value).
`--no-placeholders --no-augment` is the literal-number recipe of the first runs (see
training/README.md).

By default the run keeps to the five single-modal families (train and eval): the budget is
60 CPU-minutes for the mission language, and the goal is single-modal SR; `--families` with no
names trains and evaluates on all 13.

What differs from the paper, and why: the prompt is the short one (the instruction alone, which
states every number; the system prompt and the ENVIRONMENT block would triple the sequence for
a model that cannot use them); learning rates are a tiny model's (3e-3 for the warm-up, 1e-3 for
the LoRA SFT, `--grpo-lr` 1e-3 or 2e-4 for GRPO's LoRA; the paper's 2e-4 and 2e-6 are for LoRA
on a pretrained 8B); GRPO runs `--grpo-steps` steps (60 or 30), not 800, of 2 prompts; the
warm-up and SFT run under bf16 autocast where the CPU computes bf16 natively (`--bf16`; fp32
elsewhere and with `--no-bf16`), GRPO in fp32. Evaluation decodes greedily by default;
`--eval-temperature 0.6 --eval-runs 3` is the paper's protocol (three sampled runs, SR their
mean ± standard deviation). It uses the harness of `m3pdsl.evaluate`.

CPU time is that of this process and its finished children (the reward and evaluation pools'
workers, closed after each stage), per stage; the tokenizer's is counted in each format's
training time. Torch runs one thread (`--threads`): on two shared cores a second thread's
spin-waits make every step several times slower.

    python -m training.demo_cpu --bench /work/bench_full --out /tmp/m3p_demo
    python -m training.demo_cpu ... --formats dsl --families uav ik --grpo-steps 10  # a piece

Each stage's output is kept under `--out`; a rerun skips the stages already done (`--force`
redoes them), so the demo can be run in pieces (the two formats in two processes, say, after a
`--stages tokenizer` run has built the shared tokenizer and initial model; `--stages` with no
names then only reads what is done and prints the table). `demo.json` is written at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from m3pdsl.lm.numbers import DEFAULT_SCHEME, SCHEMES
from training.common import CpuBudget, CpuClock, write_info

SINGLE_MODAL = ("uav", "ik", "footstep", "finger-selection", "grasp")

STAGE_LABELS = {
    "tokenizer": "tokenizer + tiny model (random init)",
    "warmup": "stage 0: supervised warm-up on grpo-split references (full weights)",
    "sft": "stage 1: SFT on the sft split (LoRA r=16, alpha=32; paper targets)",
    "eval_sft": "evaluation after SFT (stages 0+1) on the eval split",
    "grpo": "stage 2: GRPO with the four solver rewards (continuing the LoRA adapter)",
    "eval_grpo": "evaluation after GRPO on the eval split",
}
AUGMENTED_WARMUP = (
    "stage 0: supervised warm-up on grpo-split references and number-perturbed variants of "
    "them, a fresh variant of each sample per epoch (full weights)"
)


_FILTERED = {
    "reward": "score differently",
    "correct": "are right and wrong",
    "greedy": "hold a right one where the greedy answer is wrong",
    "sharpen": "are right and wrong where the greedy answer is right",
}


# The GRPO stage's two recipes (`--grpo-recipe`); a flag given overrides its recipe's value.
GRPO_RECIPES: dict[str, dict[str, Any]] = {
    # the paper's rollouts (4 generations, min-p 0.1) with a tiny model's learning rate
    "paper": {
        "grpo_steps": 30,
        "grpo_lr": 2e-4,
        "grpo_batch": 8,
        "num_generations": 4,
        "grpo_min_p": 0.1,
        "grpo_variants": False,
        "grpo_filter": 0,
        "grpo_filter_by": "reward",
    },
    # GRPO aimed at the model's own sampling accidents: the training README's sharpening section
    "sharpen": {
        "grpo_steps": 60,
        "grpo_lr": 1e-3,
        "grpo_batch": 16,
        "num_generations": 8,
        "grpo_min_p": 0.0,
        "grpo_variants": True,
        "grpo_filter": 8,
        "grpo_filter_by": "sharpen",
    },
}


def _recipe_help(key: str) -> str:
    vals = ", ".join(f"{name} {recipe[key]}" for name, recipe in GRPO_RECIPES.items())
    return f"default: the recipe's ({vals})"


def apply_recipe(a: argparse.Namespace) -> argparse.Namespace:
    """Fill the GRPO settings not given on the command line from `--grpo-recipe`."""
    for key, value in GRPO_RECIPES[a.grpo_recipe].items():
        if getattr(a, key) is None:
            setattr(a, key, value)
    return a


def _label(name: str, a) -> str:
    label = STAGE_LABELS[name]
    if name == "warmup" and a.augment:
        label = AUGMENTED_WARMUP
        if a.reword:
            label += ", each variant's instruction written anew (other phrasings and order)"
    if name == "warmup" and a.copy_share:
        label += f"; {a.copy_share:.0%} of the rows are number-copying exercises"
    if name == "grpo":
        label += f"; the {a.grpo_recipe} recipe"
    if name == "grpo" and a.grpo_prompts:
        label += f"; its prompts read from {a.grpo_prompts}"
    elif name == "grpo" and a.grpo_variants:
        label += "; its prompts fresh variants of grpo-split samples, each checked to solve"
    if name == "grpo" and a.grpo_filter:
        label += (
            f"; only prompts whose {a.grpo_filter} sampled answers {_FILTERED[a.grpo_filter_by]}"
        )
    if name == "grpo" and a.grpo_entropy_quantile < 1:
        label += f"; the loss on the {a.grpo_entropy_quantile:.0%} most uncertain tokens"
    if name == "grpo" and a.grpo_iterations > 1:
        label += f"; {a.grpo_iterations} optimizer steps on each batch of rollouts"
    if name == "grpo" and a.grpo_beta:
        label += f"; a KL penalty to the SFT model, weight {a.grpo_beta:g}"
    if name.startswith("eval") and a.eval_temperature > 0:
        label += f"; sampled at temperature {a.eval_temperature:g}, top-p 0.95" + (
            f", {a.eval_runs} runs" if a.eval_runs > 1 else ""
        )
    if a.placeholders and name in ("warmup", "sft", "grpo"):
        label += (
            f"; the instruction's numbers as placeholder tokens (one per {a.placeholder_scheme})"
        )
    if name == "warmup" and a.warmup_budget is not None:
        label += (
            f"; a budget of {a.warmup_budget:g} CPU-minutes (the epochs a cap), the learning "
            "rate rising and falling over the minutes"
        )
    if a.bf16 and name in ("warmup", "sft"):
        label += "; bf16 autocast"
    return label


class _Stop(Exception):
    """A stage that is neither asked for nor done: the format's later stages cannot run."""


def _scheme(a: argparse.Namespace) -> str | bool:
    """The `placeholders` argument of the datasets and the model: the scheme, or False."""
    return a.placeholder_scheme if a.placeholders else False


def _log(msg: str) -> None:
    print(f"[demo {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _done(path: Path) -> bool:
    return (path / "training_info.json").exists() or path.with_suffix(".json").exists()


def _stage_info(path: Path) -> dict:
    f = path / "training_info.json"
    return (
        json.loads(f.read_text())
        if f.exists()
        else json.loads(path.with_suffix(".json").read_text())
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m training.demo_cpu",
        description="SFT then GRPO from scratch on the CPU, dsl vs python, evaluated on the "
        "eval split after each stage.",
    )
    p.add_argument("--bench", default="/work/bench_full", help="bench folder")
    p.add_argument("--out", default="/tmp/m3p_demo", help="working folder (checkpoints, JSON)")
    p.add_argument("--formats", nargs="+", default=["dsl", "python"], choices=("dsl", "python"))
    p.add_argument(
        "--families",
        nargs="*",
        default=list(SINGLE_MODAL),
        help="train (and evaluate) on these (default: the five single-modal families; "
        "`--families` alone: all 13)",
    )
    p.add_argument("--eval-families", nargs="*", default=None, help="evaluate on these")
    p.add_argument("--grpo-families", nargs="*", default=None, help="GRPO prompts from these")
    p.add_argument("--train-limit", type=int, default=None, help="first N grpo-split samples")
    p.add_argument("--eval-limit", type=int, default=None, help="first N eval samples")
    p.add_argument("--size", default="small", choices=("test", "small", "base"))
    p.add_argument("--vocab-size", type=int, default=2048)
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 on shared cores)")
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="training seed: the initial model's weights, the warm-up's variants, every "
        "stage's data order and the GRPO prompts (one run of a recipe is one draw: train with "
        "a few seeds to learn its spread); an --out folder holds one seed's initial model",
    )
    p.add_argument(
        "--warmup-epochs",
        type=float,
        default=52.0,
        help="warm-up epochs for the mission language (52 took 51.6 CPU-min for SR 52.8%% "
        "after SFT on one machine, 38.7 for 45.4%% on a second, 59.5 and 62.8 for 45.4%% and "
        "46.2%% (two seeds, fp32) on a third, where bf16 autocast made it 57.4 for 50.0%%; 40 "
        "took 40.7 for 44.5%%)",
    )
    p.add_argument(
        "--python-warmup-epochs",
        type=float,
        default=12.0,
        help="warm-up epochs for python (a program is several times a mission's tokens: with "
        "placeholders, 12 epochs took 31.5 CPU-min where the missions' 52 took 51.6)",
    )
    p.add_argument(
        "--warmup-budget",
        type=float,
        default=None,
        metavar="CPU_MIN",
        help="give each format's warm-up this many CPU-minutes (building its data included): "
        "the learning rate rises and falls over them instead of over the steps, and training "
        "stops when they are spent, so a faster machine trains more steps, and both formats "
        "get the same minutes; --warmup-epochs (--python-warmup-epochs) is then the most it "
        "trains (default: no budget, the epochs alone)",
    )
    p.add_argument("--warmup-lr", type=float, default=3e-3)
    p.add_argument(
        "--augment",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="warm-up on number-perturbed variants (training.augment): one fresh variant of "
        "every sample per epoch, so that the model copies numbers instead of memorizing them "
        "(default: on)",
    )
    p.add_argument(
        "--reword",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="with --augment: each variant's instruction is written anew from its mission "
        "(the bench's writer, other phrasings and sentence order; default: on)",
    )
    p.add_argument(
        "--copy-share",
        type=float,
        default=0.0,
        help="share of the warm-up rows replaced by number-copying exercises "
        "(training.augment.number_copy_row)",
    )
    p.add_argument(
        "--placeholders",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the model reads and writes the instruction's numbers as placeholder tokens "
        "(m3pdsl.lm.numbers): copying a number is copying one token; the generators and the "
        "rewards put the numbers back before scoring (default: on)",
    )
    p.add_argument(
        "--placeholder-scheme",
        choices=SCHEMES,
        default=DEFAULT_SCHEME,
        help="how the placeholders are numbered: one per number of the instruction "
        "(occurrence), or one per distinct value (value, the first scheme); see "
        f"m3pdsl.lm.numbers (default: {DEFAULT_SCHEME})",
    )
    p.add_argument("--warmup-batch", type=int, default=4)
    p.add_argument(
        "--bf16",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="bf16 autocast in the supervised stages (warm-up and SFT; the weights and the "
        "optimizer stay fp32): faster where the CPU computes in bf16 natively (AVX-512 BF16, "
        "AMX), slower where it does not (default: on where it does; --no-bf16 is fp32)",
    )
    p.add_argument("--sft-epochs", type=float, default=1.0)
    p.add_argument("--sft-lr", type=float, default=1e-3)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument(
        "--grpo-recipe",
        default="sharpen",
        choices=tuple(GRPO_RECIPES),
        help="the GRPO stage's settings, each of which its own flag overrides (its help gives "
        "both recipes' values): sharpen (fresh variants, sampled before training; only prompts "
        "whose greedy answer is right and whose samples are right and wrong) or paper (the "
        "training prompts with the paper's rollouts) (default: sharpen)",
    )
    p.add_argument("--grpo-steps", type=int, default=None, help=_recipe_help("grpo_steps"))
    p.add_argument("--grpo-lr", type=float, default=None, help=_recipe_help("grpo_lr"))
    p.add_argument(
        "--grpo-batch",
        type=int,
        default=None,
        help="completions a step; " + _recipe_help("grpo_batch"),
    )
    p.add_argument(
        "--num-generations", type=int, default=None, help=_recipe_help("num_generations")
    )
    p.add_argument("--grpo-temperature", type=float, default=0.6)
    p.add_argument(
        "--grpo-min-p",
        type=float,
        default=None,
        help="GRPO sampling's min-p (the paper's 0.1; 0 turns it off): with a confident model "
        "it leaves one candidate token almost everywhere, and a group of one answer has no "
        "advantage to learn from; " + _recipe_help("grpo_min_p"),
    )
    p.add_argument(
        "--grpo-beta",
        type=float,
        default=0.0,
        help="weight of TRL's KL penalty to the SFT model, a frozen copy of its adapter (the "
        "paper's 0)",
    )
    p.add_argument(
        "--grpo-variants",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="GRPO prompts are fresh variants of grpo-split samples (numbers moved, reworded "
        "with --reword; training.augment.checked_variants: each with its own geometry, kept "
        "where its reference still solves), not the samples the warm-up learned by heart; "
        + _recipe_help("grpo_variants"),
    )
    p.add_argument(
        "--grpo-filter",
        type=int,
        default=None,
        metavar="K",
        help="before GRPO, sample K answers to each candidate prompt with the rollout settings "
        "and keep the prompts whose answers score differently (training.grpo."
        "informative_prompts): a group of equal rewards has no advantage (0: off); "
        + _recipe_help("grpo_filter"),
    )
    p.add_argument(
        "--grpo-prompts",
        default=None,
        metavar="JSONL",
        help="GRPO prompts from this file, one sample a line (an earlier run's grpo/prompts."
        "jsonl), instead of making variants (--grpo-variants); --grpo-filter still filters them",
    )
    p.add_argument(
        "--grpo-filter-by",
        default=None,
        choices=("reward", "correct", "greedy", "sharpen"),
        help="what must differ among the K answers: the total reward (every group with an "
        "advantage), correctness (some right, some wrong), greedy (the greedy answer is "
        "wrong and a sampled one right) or sharpen (the greedy answer is right and the sampled "
        "ones right and wrong); " + _recipe_help("grpo_filter_by"),
    )
    p.add_argument(
        "--grpo-accumulation",
        type=int,
        default=1,
        help="GRPO gradient accumulation: groups of --grpo-batch completions an optimizer step",
    )
    p.add_argument(
        "--grpo-iterations",
        type=int,
        default=1,
        help="TRL's num_iterations (the algorithm's mu): optimizer steps on each batch of "
        "rollouts, the clipped ratio keeping them near the policy that sampled",
    )
    p.add_argument(
        "--grpo-entropy-quantile",
        type=float,
        default=1.0,
        help="TRL's top_entropy_quantile: only this share of each batch's tokens, the most "
        "uncertain, carry the policy loss (1: all)",
    )
    p.add_argument("--reward-time-limit", type=float, default=3.0)
    p.add_argument("--reward-timeout", type=float, default=20.0)
    p.add_argument("--eval-time-limit", type=float, default=30.0)
    p.add_argument("--eval-temperature", type=float, default=0.0)
    p.add_argument(
        "--eval-seed",
        type=int,
        default=0,
        help="sampling seed of the evaluation (with --eval-temperature above 0; the paper "
        "reports the mean of three runs at temperature 0.6)",
    )
    p.add_argument(
        "--eval-runs",
        type=int,
        default=1,
        help="with --eval-temperature above 0: evaluate this many times (seeds --eval-seed, "
        "+1, ...) and report the mean and standard deviation, the paper's three runs",
    )
    p.add_argument("--eval-batch", type=int, default=16)
    p.add_argument("--workers", type=int, default=2, help="reward and evaluation pool workers")
    p.add_argument(
        "--stages",
        nargs="*",
        default=list(STAGE_LABELS),
        choices=list(STAGE_LABELS),
        help="stages to run (the others are read from --out where done)",
    )
    p.add_argument("--force", action="store_true", help="redo stages already done")
    return p


def max_lengths(fmt: str) -> tuple[int, int]:
    """(training sequence length, completion length) a format needs with the short prompt: a
    mission answer is at most ~550 tokens of the tiny tokenizer, a Python program ~2,100."""
    return (1280, 768) if fmt == "dsl" else (3072, 2304)


def run_format(fmt: str, a, train: list[dict], sft: list[dict], evals: list[dict], base: Path):
    """Every stage of one format; returns its stage records."""
    import torch

    from m3pdsl.evaluate.generators import TransformersGenerator
    from m3pdsl.evaluate.harness import evaluate, evaluate_runs
    from training.data import select, to_dataset
    from training.grpo import train_grpo
    from training.sft import train_sft

    torch.set_num_threads(a.threads)
    root = Path(a.out) / fmt
    seq_len, completion_len = max_lengths(fmt)
    stages: dict[str, Any] = {}

    def ckpt(name: str) -> Path:
        return root / name

    def run(name: str, fn) -> None:
        path = ckpt(name)
        if name not in a.stages:
            if not _done(path):
                _log(f"{fmt}: {name} not asked for and not done: the later stages wait for it")
                raise _Stop
            stages[name] = _stage_info(path)
            return
        if _done(path) and not a.force:
            _log(f"{fmt}: {name} already done in {path}: skipped (--force redoes it)")
            stages[name] = _stage_info(path)
            return
        if path.exists() and path.is_dir():
            shutil.rmtree(path)
        _log(f"{fmt}: {_label(name, a)}")
        clock = CpuClock.start()
        info = fn(path)
        info["stage_cpu_s"] = round(clock.cpu_s(), 1)
        info["stage_wall_s"] = round(clock.wall_s(), 1)
        info["label"] = _label(name, a)
        if name.startswith("eval"):
            path.with_suffix(".json").write_text(json.dumps(info, indent=2, default=str))
        else:
            write_info(path, info)
        stages[name] = info
        _log(f"{fmt}: {name} done: {info['stage_cpu_s'] / 60:.1f} CPU-min")

    def warmup(path: Path) -> dict:
        budget = None if a.warmup_budget is None else CpuBudget(a.warmup_budget * 60)
        epochs = a.warmup_epochs if fmt == "dsl" else a.python_warmup_epochs
        rows = train
        if a.augment:
            from training.augment import augmented

            variants = max(1, round(epochs))
            rows = augmented(train, variants, seed=a.seed, reword=a.reword)
            epochs = epochs / variants
        data = to_dataset(rows, fmt, "short", placeholders=_scheme(a))
        if a.copy_share > 0:
            from datasets import Dataset

            from training.augment import with_copy_rows

            data = Dataset.from_list(with_copy_rows(list(data), rows, a.copy_share, seed=a.seed))
        info = train_sft(
            base,
            data,
            path,
            lora=False,
            num_train_epochs=epochs,
            learning_rate=a.warmup_lr,
            per_device_train_batch_size=a.warmup_batch,
            gradient_accumulation_steps=1,
            max_length=seq_len,
            logging_steps=20,
            seed=a.seed,
            bf16=a.bf16,
            # batches of like lengths: less padding, the same samples each epoch
            train_sampling_strategy="group_by_length",
            budget=budget,
        )
        # the trainer counts epochs of its dataset, which holds a variant of each sample an epoch
        info["sample_epochs"] = round(info["epochs"] * len(data) / len(train), 2)
        return info

    def sft_stage(path: Path) -> dict:
        return train_sft(
            ckpt("warmup"),
            to_dataset(sft, fmt, "short", placeholders=_scheme(a)),
            path,
            lora=True,
            num_train_epochs=a.sft_epochs,
            learning_rate=a.sft_lr,
            per_device_train_batch_size=a.batch_size,
            gradient_accumulation_steps=1,
            max_length=seq_len,
            logging_steps=5,
            seed=a.seed,
            bf16=a.bf16,
        )

    def grpo_stage(path: Path) -> dict:
        import random

        prompts = select(train, families=a.grpo_families) if a.grpo_families else train
        # the prompts the steps consume
        steps_need = -(-a.grpo_steps * a.grpo_batch * a.grpo_accumulation // a.num_generations)
        filtered: dict[str, Any] | None = None
        if a.grpo_prompts:
            with open(a.grpo_prompts) as fh:
                prompts = [json.loads(line) for line in fh if line.strip()]
            _log(f"{fmt}: {len(prompts)} prompts from {a.grpo_prompts}")
        elif a.grpo_variants:
            from training.augment import checked_variants

            # a quarter more (some variants no longer solve); every sample when filtering
            need = len(prompts) if a.grpo_filter else -(-steps_need * 5 // 4)
            picked = random.Random(a.seed).sample(prompts, min(len(prompts), need))
            prompts = checked_variants(
                picked,
                fmt,
                seed=1000 + a.seed,
                reword=a.reword,
                workers=a.workers,
                time_limit=a.reward_time_limit,
                timeout=a.reward_timeout,
            )
            _log(f"{fmt}: {len(prompts)} of {len(picked)} fresh variants still solve: the prompts")
        if a.grpo_filter:
            from training.grpo import informative_prompts

            candidates = random.Random(1 + a.seed).sample(prompts, len(prompts))
            prompts, filtered = informative_prompts(
                ckpt("sft"),
                candidates,
                fmt,
                answers=a.grpo_filter,
                want=steps_need,
                temperature=a.grpo_temperature,  # top-p and top-k: the paper's, as TRL's
                min_p=a.grpo_min_p or None,
                max_new_tokens=completion_len,
                batch_size=a.eval_batch,
                workers=a.workers,
                time_limit=a.reward_time_limit,
                timeout=a.reward_timeout,
                by=a.grpo_filter_by,
                seed=a.seed,
            )
            what = _FILTERED[a.grpo_filter_by]
            skipped = ""  # the prompts a greedy answer ruled out before sampling
            if a.grpo_filter_by == "greedy":
                skipped = f", {filtered['greedy_right']} greedy answers right, not sampled"
            elif a.grpo_filter_by == "sharpen":
                wrong = filtered["candidates"] - filtered["greedy_right"]
                skipped = f", {wrong} greedy answers wrong, not sampled"
            _log(
                f"{fmt}: {filtered['kept']} of {filtered['candidates']} prompts have answers that "
                f"{what} ({filtered['all_right']} all right, {filtered['all_wrong']} all wrong"
                f"{skipped}): the prompts; by family {filtered['families']}"
            )
            if not prompts:
                # every group would score alike: no advantage, no gradient, no step moves the
                # policy; the GRPO checkpoint is the SFT adapter, and the record says why
                reason = f"no prompt has answers that {what}"
                _log(
                    f"{fmt}: {reason}: GRPO has nothing to learn from, so its checkpoint is "
                    "the SFT adapter unchanged"
                )
                shutil.copytree(ckpt("sft"), path, dirs_exist_ok=True)
                return {
                    "stage": "grpo",
                    "format": fmt,
                    "model": str(ckpt("sft")),
                    "samples": 0,
                    "steps": 0,
                    "skipped": reason,
                    "filter": {"answers": a.grpo_filter, "by": a.grpo_filter_by, **filtered},
                }
        # the prompts GRPO sees (variants are made here, not in the bench), one sample a line:
        # `--grpo-prompts` reads them back
        path.mkdir(parents=True, exist_ok=True)
        with open(path / "prompts.jsonl", "w") as fh:
            fh.writelines(json.dumps(s, separators=(",", ":")) + "\n" for s in prompts)
        info = train_grpo(
            ckpt("sft"),
            to_dataset(prompts, fmt, "short", with_target=False, placeholders=_scheme(a)),
            path,
            fmt,
            reward_workers=a.workers,
            reward_time_limit=a.reward_time_limit,
            reward_timeout=a.reward_timeout,
            max_steps=a.grpo_steps,
            learning_rate=a.grpo_lr,
            per_device_train_batch_size=a.grpo_batch,
            num_generations=a.num_generations,
            max_completion_length=completion_len,
            temperature=a.grpo_temperature,
            min_p=a.grpo_min_p,
            beta=a.grpo_beta,
            gradient_accumulation_steps=a.grpo_accumulation,
            top_entropy_quantile=a.grpo_entropy_quantile,
            num_iterations=a.grpo_iterations,
            logging_steps=1,
            seed=a.seed,
        )
        if filtered is not None:
            info["filter"] = {"answers": a.grpo_filter, "by": a.grpo_filter_by, **filtered}
        info["prompts_file"] = str(path / "prompts.jsonl")
        return info

    def eval_stage(model_name: str):
        def go(path: Path) -> dict:
            gen = TransformersGenerator(
                str(ckpt(model_name)),
                max_new_tokens=completion_len,
                temperature=a.eval_temperature,
                top_p=0.95 if a.eval_temperature > 0 else 1.0,
                retries=1 if a.eval_temperature > 0 else 0,  # greedy: a retry repeats itself
                batch_size=a.eval_batch,
                seed=a.eval_seed,
            )
            kw = dict(
                workers=a.workers,
                time_limit=a.eval_time_limit,
                environment=False,
                system="",
                batch_size=a.eval_batch,
            )
            if a.eval_runs == 1:
                doc = evaluate(evals, gen, fmt, **kw).to_json()
            else:
                # the paper's protocol: a run per seed, each figure their mean (and `_std`)
                seeds = range(a.eval_seed, a.eval_seed + a.eval_runs)
                doc = evaluate_runs(evals, gen, seeds, fmt, **kw)
                sr = [r["metrics"]["single_modal"]["sr"] for r in doc["runs"]]
                _log(f"{fmt}: {model_name}: SR single of the {a.eval_runs} runs {sr}")
            return {"stage": "eval", "model": str(ckpt(model_name)), **doc}

        return go

    try:
        run("warmup", warmup)
        run("sft", sft_stage)
        run("eval_sft", eval_stage("sft"))
        run("grpo", grpo_stage)
        run("eval_grpo", eval_stage("grpo"))
    except _Stop:
        pass
    return stages


def _sr(ev: dict | None, key: str) -> float | None:
    if not ev:
        return None
    m = ev["metrics"]
    return m[key]["sr"] if key in ("single_modal", "multi_modal") else m["all"][key]


def _sr_std(ev: dict | None, key: str) -> float | None:
    """The standard deviation of SR over an evaluation's runs (`--eval-runs`); None for one."""
    if not ev or not ev.get("runs"):
        return None
    return ev["metrics"][key].get("sr_std")


def summarize(results: dict[str, dict], tok_cpu_s: float) -> tuple[str, dict]:
    """The side-by-side table and its JSON."""
    rows, out = [], {}
    for fmt, st in results.items():
        train_cpu = sum(st[k].get("stage_cpu_s", 0.0) for k in ("warmup", "sft", "grpo") if k in st)
        eval_cpu = sum(st[k].get("stage_cpu_s", 0.0) for k in ("eval_sft", "eval_grpo") if k in st)
        e1, e2 = st.get("eval_sft"), st.get("eval_grpo")
        rec = {
            "sr_single_sft": _sr(e1, "single_modal"),
            "sr_multi_sft": _sr(e1, "multi_modal"),
            "sr_all_sft": _sr(e1, "sr"),
            "api_sft": _sr(e1, "api"),
            "exec_sft": _sr(e1, "exec"),
            "sr_single_sft_std": _sr_std(e1, "single_modal"),
            "sr_single_grpo": _sr(e2, "single_modal"),
            "sr_single_grpo_std": _sr_std(e2, "single_modal"),
            "sr_multi_grpo": _sr(e2, "multi_modal"),
            "sr_all_grpo": _sr(e2, "sr"),
            "api_grpo": _sr(e2, "api"),
            "exec_grpo": _sr(e2, "exec"),
            "train_cpu_min": round((train_cpu + tok_cpu_s) / 60, 1),
            "eval_cpu_min": round(eval_cpu / 60, 1),
            "total_cpu_min": round((train_cpu + eval_cpu + tok_cpu_s) / 60, 1),
            "stage_cpu_min": {k: round(v.get("stage_cpu_s", 0.0) / 60, 2) for k, v in st.items()},
            "stage_wall_min": {k: round(v.get("stage_wall_s", 0.0) / 60, 2) for k, v in st.items()},
            "grpo_skipped": st.get("grpo", {}).get("skipped"),
            "warmup_steps": st.get("warmup", {}).get("steps"),
            "warmup_epochs": st.get("warmup", {}).get("sample_epochs"),
            "n_eval": (e2 or e1 or {}).get("config", {}).get("n"),
            "eval_runs_sft": (e1 or {}).get("config", {}).get("runs", 1 if e1 else None),
            "eval_runs_grpo": (e2 or {}).get("config", {}).get("runs", 1 if e2 else None),
        }
        out[fmt] = rec
        rows.append((fmt, rec))

    def f(x, std=None) -> str:
        if x is None:
            return "  -  "
        return f"{x:5.1f}" if std is None else f"{x:5.1f} ± {std:.1f}"

    head = (
        "| format | SR single SFT | SR single GRPO | SR multi SFT | SR multi GRPO | "
        "API SFT/GRPO | Exec SFT/GRPO | train CPU-min | eval CPU-min |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    body = "".join(
        f"| {fmt} | {f(r['sr_single_sft'], r['sr_single_sft_std'])} "
        f"| {f(r['sr_single_grpo'], r['sr_single_grpo_std'])} | {f(r['sr_multi_sft'])} "
        f"| {f(r['sr_multi_grpo'])} | {f(r['api_sft'])} / {f(r['api_grpo'])} "
        f"| {f(r['exec_sft'])} / {f(r['exec_grpo'])} | {r['train_cpu_min']:.1f} "
        f"| {r['eval_cpu_min']:.1f} |\n"
        for fmt, r in rows
    )
    return head + body, out


def main(argv: Sequence[str] | None = None) -> int:
    from m3pdsl.lm.tiny import build_tiny
    from training.data import load_split, select

    parser = build_parser()
    a = apply_recipe(parser.parse_args(argv))
    if a.bf16 is None:  # on a GPU, its own choice; on the CPU, where it computes bf16
        from training.common import cpu_has_native_bf16, has_cuda, precision_kwargs

        a.bf16 = precision_kwargs()["bf16"] if has_cuda() else cpu_has_native_bf16()
    if a.reword and not a.augment:
        a.reword = False  # it rewrites the variants' instructions: no variants, nothing to do
    if a.placeholders and a.copy_share:
        parser.error("--copy-share exercises copy literal numbers: add --no-placeholders")
    if a.grpo_prompts and not Path(a.grpo_prompts).is_file():
        parser.error(f"--grpo-prompts {a.grpo_prompts}: no such file (a run's grpo/prompts.jsonl)")
    if a.eval_runs < 1:
        parser.error("--eval-runs must be 1 or more")
    if a.warmup_budget is not None and not a.warmup_budget > 0:
        parser.error(
            f"--warmup-budget must be a positive number of CPU-minutes, got {a.warmup_budget}"
        )
    if a.eval_runs > 1 and a.eval_temperature <= 0:
        parser.error("--eval-runs above 1 needs --eval-temperature above 0: greedy runs agree")
    if a.grpo_filter == 1 and a.grpo_filter_by != "greedy":
        parser.error("--grpo-filter 1 sees no difference among one answer: give 2 or more")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    need_py = "python" in a.formats
    train = load_split(
        a.bench, "grpo", families=a.families, limit=a.train_limit, need_programs=need_py
    )
    sft_ids = {s["id"] for s in load_split(a.bench, "sft")}
    sft = [s for s in train if s["id"] in sft_ids] or select(train, limit=100)
    evals = load_split(
        a.bench,
        "eval",
        families=a.eval_families or a.families,
        limit=a.eval_limit,
        need_programs=need_py,
    )
    _log(
        f"{len(train)} grpo-split samples ({len(sft)} of them the sft split), "
        f"{len(evals)} eval samples; formats {', '.join(a.formats)}; size {a.size}; "
        f"warm-up and SFT in {'bf16 autocast' if a.bf16 else 'fp32'}"
    )
    base = out / "base"
    tok_cpu = 0.0
    if not (base / "config.json").exists() or ("tokenizer" in a.stages and a.force):
        clock = CpuClock.start()
        _log(STAGE_LABELS["tokenizer"])
        build_tiny(
            base,
            train,
            size=a.size,
            vocab_size=a.vocab_size,
            formats=a.formats,
            seed=a.seed,
            placeholders=_scheme(a),
        )
        tok_cpu = clock.cpu_s()
        (base / "demo_base.json").write_text(json.dumps({"cpu_s": tok_cpu, "seed": a.seed}))
    elif (base / "demo_base.json").exists():
        made = json.loads((base / "demo_base.json").read_text())
        tok_cpu = made["cpu_s"]
        if made.get("seed", 0) != a.seed:  # folders from before --seed were seed 0's
            parser.error(
                f"the initial model in {base} was built with --seed {made.get('seed', 0)}, not "
                f"{a.seed}: use another --out for each seed"
            )
    from training.common import writes_placeholders

    built = writes_placeholders(base)
    if built != (_scheme(a) or None):
        how = f"with placeholders by {built}" if built else "without number placeholders"
        parser.error(
            f"the initial model in {base} was built {how}: use another --out, or --stages "
            "tokenizer ... --force to rebuild it"
        )
    results = {fmt: run_format(fmt, a, train, sft, evals, base) for fmt in a.formats}
    table, summary = summarize(results, tok_cpu)
    doc = {
        "command": " ".join(["python -m training.demo_cpu", *(argv or sys.argv[1:])]),
        "settings": vars(a),
        "stages": STAGE_LABELS,
        "notes": [
            "prompt: the short one (instruction only, no system turn, no ENVIRONMENT block)",
            "learning rates are a tiny model's, not the paper's (2e-4 SFT, 2e-6 GRPO for an 8B "
            "LoRA)",
            f"GRPO ({a.grpo_recipe} recipe) ran {a.grpo_steps} steps (paper: 800); reward "
            "solver time limit "
            f"{a.reward_time_limit:g} s, scoring killed after {a.reward_timeout:g} s",
            f"evaluation: temperature {a.eval_temperature:g}, solver time limit "
            f"{a.eval_time_limit:g} s"
            + (
                f", {a.eval_runs} runs (seeds {a.eval_seed}..{a.eval_seed + a.eval_runs - 1}): "
                "SR is their mean ± standard deviation"
                if a.eval_runs > 1
                else ""
            ),
            "CPU minutes: this process and its finished children (pool workers), per stage",
        ],
        "summary": summary,
        "wall_min": round((time.perf_counter() - t0) / 60, 1),
        "hostname_cpus": os.cpu_count(),
    }
    (out / "demo.json").write_text(json.dumps(doc, indent=2, default=str))
    print()
    for k in ("warmup", "sft", "grpo"):
        print(f"  {_label(k, a)}")
    print()
    print(table)
    for fmt, rec in summary.items():
        if rec["grpo_skipped"]:
            print(f"{fmt}: GRPO skipped ({rec['grpo_skipped']}): after GRPO is the SFT model")
    print(f"JSON: {out / 'demo.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

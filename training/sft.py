"""Stage 1: supervised fine-tuning on reference answers, TRL's `SFTTrainer` with PEFT LoRA.

The paper's SFT table (M3P-R1, appendix "Fine-tuning Detail") is the default (`PAPER_SFT`):
1 epoch, learning rate 2e-4, per-device batch 2 with 4 accumulation steps (8 per process),
sequences up to 8192 tokens, AdamW, a linear schedule with 10% warmup, weight decay 0.01, bf16
(where the GPU has it). The data is the bench's `sft` split (its first 100 GRPO rows). The paper
writes its SFT objective over single-modal demonstrations (D_single); the bench's `sft` split
spreads over all 13 families, and `--modal single` keeps the single-modal ones. The loss is on the completion only (TRL's prompt/completion default), the
`<|im_end|>` that ends the assistant turn included, so the model learns to stop.

    python -m training.sft --bench BENCH --format dsl --model BASE --out OUT
    python -m training.sft ... --full           # train every weight (no LoRA): tiny models

`--full` is not the paper's; it is what a tiny model trained from scratch needs (LoRA on a random
network learns little). The checkpoint is an HF folder (a LoRA adapter, or full weights) with its
tokenizer and `training_info.json`.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any

from training.common import (
    LORA_ALPHA,
    LORA_R,
    CpuBudget,
    CpuClock,
    absolute_name,
    add_stage_arguments,
    budgeted,
    check_placeholders,
    given,
    load_model,
    load_tokenizer,
    lora_config,
    precision_kwargs,
    write_info,
    writes_placeholders,
)

PAPER_SFT: dict[str, Any] = {
    "num_train_epochs": 1,
    "learning_rate": 2e-4,
    "per_device_train_batch_size": 2,
    "gradient_accumulation_steps": 4,
    "max_length": 8192,
    "optim": "adamw_torch",
    "lr_scheduler_type": "linear",
    "warmup_steps": 0.1,  # transformers 5: a float in [0, 1) is a ratio of the total steps
    "weight_decay": 0.01,
}


def sft_config(out_dir: str | os.PathLike, **overrides: Any):
    """An `SFTConfig` with the paper's settings, then `overrides` (any `SFTConfig` field)."""
    from trl import SFTConfig

    kwargs: dict[str, Any] = {
        **PAPER_SFT,
        **precision_kwargs(),
        "output_dir": str(out_dir),
        "completion_only_loss": True,
        "packing": False,
        "save_strategy": "no",  # the final checkpoint is saved by train_sft
        "logging_steps": 10,
        "report_to": "none",
        "dataset_num_proc": None,
        "seed": 0,
    }
    kwargs.update(overrides)
    return SFTConfig(**kwargs)


def train_sft(
    model_dir: str | os.PathLike,
    train_dataset,
    out_dir: str | os.PathLike,
    *,
    lora: bool = True,
    lora_r: int = LORA_R,
    lora_alpha: int = LORA_ALPHA,
    callbacks: Sequence | None = None,
    budget: CpuBudget | None = None,
    **config: Any,
) -> dict:
    """SFT `model_dir` (a full-weights folder, or an adapter folder to continue) on a dataset of
    `training.data.to_dataset` rows; the checkpoint goes to `out_dir`. Returns the info written
    beside it (settings, final loss, CPU and wall seconds). With a `budget`, the learning rate
    follows its CPU clock and training stops when it is spent (`training.common.budgeted`);
    the epochs are then the most it trains."""
    from trl import SFTTrainer

    clock = CpuClock.start()
    tok = load_tokenizer(model_dir)
    check_placeholders(tok, train_dataset)
    model = load_model(model_dir)
    absolute_name(model)
    is_peft = hasattr(model, "peft_config")
    peft_config = lora_config(lora_r, lora_alpha) if lora and not is_peft else None
    cols = [c for c in train_dataset.column_names if c not in ("prompt", "completion")]
    ds = train_dataset.remove_columns(cols) if cols else train_dataset
    args = sft_config(out_dir, **config)
    trainer_cls = SFTTrainer if budget is None else budgeted(SFTTrainer, budget)
    trainer = trainer_cls(
        model=model,
        args=args,
        train_dataset=ds,
        processing_class=tok,
        peft_config=peft_config,
        callbacks=list(callbacks or []),
    )
    result = trainer.train()
    trainer.save_model(str(out_dir))
    tok.save_pretrained(str(out_dir))
    losses = [h["loss"] for h in trainer.state.log_history if "loss" in h]
    info = {
        "stage": "sft",
        "model": str(model_dir),
        "lora": bool(peft_config is not None or is_peft),
        "lora_r": lora_r if peft_config is not None else None,
        "lora_alpha": lora_alpha if peft_config is not None else None,
        "samples": len(ds),
        "steps": trainer.state.global_step,
        "train_loss": result.training_loss,
        "losses": losses,
        "learning_rates": [
            h["learning_rate"] for h in trainer.state.log_history if "learning_rate" in h
        ],
        "config": {k: getattr(args, k) for k in (*PAPER_SFT, "bf16", "use_cpu")},
        "overrides": config,
        "epochs": round(trainer.state.epoch or 0.0, 3),
        "budget_cpu_s": None if budget is None else budget.seconds,
        "stopped_by_budget": budget is not None
        and trainer.state.global_step < trainer.state.max_steps,
        "cpu_s": round(clock.cpu_s(), 1),
        "wall_s": round(clock.wall_s(), 1),
    }
    if budget is not None:
        info["config"]["lr_scheduler_type"] = "linear over the CPU budget"
    write_info(out_dir, info)
    return info


def cpu_tiny_overrides() -> dict[str, Any]:
    """What a tiny model trained on the CPU gets instead of the paper's 8B-LoRA settings: a
    learning rate for a small network (the paper's 2e-4 is for adapters on a pretrained 8B),
    larger batches without accumulation, sequences cut at 2048 tokens (the short prompt and a
    mission or program fit)."""
    return {
        "learning_rate": 1e-3,
        "per_device_train_batch_size": 8,
        "gradient_accumulation_steps": 1,
        "max_length": 2048,
        "logging_steps": 5,
    }


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m training.sft",
        description="SFT with LoRA on bench reference answers (the paper's stage 1).",
    )
    add_stage_arguments(p, "sft", "base model folder (HF) or adapter folder")
    p.add_argument("--epochs", type=float, default=None)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--batch-size", type=int, default=None)
    p.add_argument("--grad-accum", type=int, default=None)
    p.add_argument("--max-length", type=int, default=None)
    p.add_argument(
        "--cpu-tiny",
        action="store_true",
        help="settings for a tiny model on the CPU (short prompt, lr 1e-3, batch 8, 2048 tokens)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from training.data import load_split, to_dataset

    a = build_parser().parse_args(argv)
    style = a.prompt_style or ("short" if a.cpu_tiny else "paper")
    samples = load_split(
        a.bench,
        a.split,
        families=a.families,
        modal=a.modal,
        limit=a.limit,
        need_programs=a.fmt == "python",
    )
    overrides: dict[str, Any] = cpu_tiny_overrides() if a.cpu_tiny else {}
    overrides.update(
        given(
            (
                ("num_train_epochs", a.epochs),
                ("max_steps", a.max_steps),
                ("learning_rate", a.lr),
                ("per_device_train_batch_size", a.batch_size),
                ("gradient_accumulation_steps", a.grad_accum),
                ("max_length", a.max_length),
            )
        )
    )
    info = train_sft(
        a.model,
        to_dataset(samples, a.fmt, style, placeholders=writes_placeholders(a.model)),
        a.out,
        lora=not a.full,
        lora_r=a.lora_r,
        lora_alpha=a.lora_alpha,
        **overrides,
    )
    print(
        f"SFT done: {info['samples']} samples, {info['steps']} steps, loss {info['train_loss']:.4f}, "
        f"{info['cpu_s'] / 60:.1f} CPU-min; checkpoint in {a.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

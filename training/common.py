"""What SFT and GRPO share: the paper's LoRA, loading a model (or an adapter), precision, timing.

The paper freezes Qwen3-8B and trains LoRA adapters (rank 16, alpha 32, on q, k, v, o, gate,
up and down) in both stages; the tiny models of `m3pdsl.lm.tiny` keep those module names, so the
same targets apply. Checkpoints are HF folders: a LoRA adapter (`adapter_config.json`, whose
`base_model_name_or_path` is the base's absolute path, so the folder alone loads) or full
weights, each with its tokenizer; `m3p eval` loads either.
"""

from __future__ import annotations

import json
import os
import resource
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

LORA_TARGETS: tuple[str, ...] = (
    "q_proj",
    "k_proj",
    "v_proj",
    "o_proj",
    "gate_proj",
    "up_proj",
    "down_proj",
)
LORA_R, LORA_ALPHA = 16, 32
# The paper does not give a LoRA dropout; PEFT's common choice for causal LMs.
LORA_DROPOUT = 0.05


def lora_config(r: int = LORA_R, alpha: int = LORA_ALPHA, dropout: float = LORA_DROPOUT):
    """The paper's adapter: rank 16, alpha 32, on every attention and MLP projection."""
    from peft import LoraConfig

    return LoraConfig(
        r=r,
        lora_alpha=alpha,
        lora_dropout=dropout,
        target_modules=list(LORA_TARGETS),
        bias="none",
        task_type="CAUSAL_LM",
    )


def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes in bf16 natively (AVX-512 BF16 or AMX tiles), where bf16
    autocast speeds a tiny model's training up; without them it slows it down."""
    import torch

    for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"):
        probe = getattr(torch.cpu, name, None)  # private probes; absent: assume no
        if probe is not None and probe():
            return True
    return False


def has_cuda() -> bool:
    import torch

    return torch.cuda.is_available()


def precision_kwargs() -> dict[str, Any]:
    """bf16 where the GPU has it (the paper's precision), fp32 on the CPU: bf16 autocast on a
    CPU without native bf16 is slower than fp32 for tiny models (the CPU demo asks for it
    where `cpu_has_native_bf16`, with a `bf16=True` override). TRL turns gradient
    checkpointing on by default (an 8B model needs it on one GPU); a tiny model on the CPU
    only pays its recomputation."""
    import torch

    if torch.cuda.is_available():
        return {"bf16": torch.cuda.is_bf16_supported(), "fp16": False, "use_cpu": False}
    import dataclasses

    from transformers import TrainingArguments

    names = {f.name for f in dataclasses.fields(TrainingArguments)}
    # transformers >= 5.23 calls it activation checkpointing (the old name warns)
    ckpt = (
        "activation_checkpointing"
        if "activation_checkpointing" in names
        else "gradient_checkpointing"
    )
    return {"bf16": False, "fp16": False, "use_cpu": True, ckpt: False}


def is_adapter_dir(path: str | os.PathLike) -> bool:
    return (Path(path) / "adapter_config.json").exists()


def adapter_base(path: str | os.PathLike) -> str:
    """The base model folder a saved adapter was trained on."""
    cfg = json.loads((Path(path) / "adapter_config.json").read_text())
    base = cfg.get("base_model_name_or_path")
    if not base:
        raise ValueError(f"{path}/adapter_config.json names no base model")
    return base


def load_tokenizer(path: str | os.PathLike):
    """The tokenizer of a model or adapter folder (left padding: GRPO generates in batches)."""
    from transformers import AutoTokenizer

    tok = AutoTokenizer.from_pretrained(str(path))
    if tok.pad_token is None:
        tok.pad_token = tok.eos_token
    tok.padding_side = "left"
    return tok


def writes_placeholders(path: str | os.PathLike) -> str | None:
    """The scheme of the number placeholders the model in `path` writes (its tokenizer has
    them, see `m3pdsl.lm.numbers`), or None: its datasets must be built with
    `placeholders=` that."""
    from m3pdsl.lm.numbers import placeholder_scheme

    return placeholder_scheme(load_tokenizer(path))


def check_placeholders(tokenizer, dataset) -> None:
    """A dataset whose prompts have number placeholders needs a model that writes them, and
    the other way round; ValueError naming the fix otherwise. Rows without a `number_table`
    column (hand-made exercises) are not checked, and the scheme only where the rows name it."""
    from m3pdsl.lm.numbers import placeholder_scheme

    if "number_table" not in dataset.column_names:
        return
    data = any(t != "[]" for t in dataset["number_table"])
    scheme = placeholder_scheme(tokenizer)
    model = scheme is not None
    if data and not model:
        raise ValueError(
            "the dataset writes numbers as placeholders but the model's tokenizer has none: "
            "build the dataset with placeholders=False, or the model with "
            "build_tiny(placeholders=True)"
        )
    if model and not data:
        raise ValueError(
            "the model writes number placeholders (<N0>, ...) but the dataset has none: build "
            f"it with training.data.to_dataset(..., placeholders={scheme!r})"
        )
    if data and "placeholder_scheme" in dataset.column_names:
        other = sorted({s for s in dataset["placeholder_scheme"] if s and s != scheme})
        if other:
            raise ValueError(
                f"the dataset numbers its placeholders by {other[0]!r} but the model by "
                f"{scheme!r}: build it with training.data.to_dataset(..., "
                f"placeholders={scheme!r})"
            )


def load_model(path: str | os.PathLike, *, trainable_adapter: bool = True):
    """A causal LM from a full-weights folder, or base + adapter from an adapter folder (the
    adapter stays trainable, so GRPO continues the SFT adapter as the paper does)."""
    import torch
    from transformers import AutoModelForCausalLM

    dtype = torch.float32
    if torch.cuda.is_available() and torch.cuda.is_bf16_supported():
        dtype = torch.bfloat16
    if is_adapter_dir(path):
        from peft import PeftModel

        base = AutoModelForCausalLM.from_pretrained(adapter_base(path), dtype=dtype)
        return PeftModel.from_pretrained(base, str(path), is_trainable=trainable_adapter)
    return AutoModelForCausalLM.from_pretrained(str(path), dtype=dtype)


def absolute_name(model) -> None:
    """Record the base model's absolute path in its config, so an adapter saved from it names
    a base that loads from anywhere (PEFT writes `config._name_or_path`)."""
    base = getattr(model, "get_base_model", lambda: model)()
    name = getattr(base.config, "_name_or_path", "")
    if name and os.path.isdir(name):
        base.config._name_or_path = os.path.abspath(name)


@dataclass
class CpuClock:
    """CPU seconds of this process and its finished children (the reward and evaluation pools'
    workers count once they are closed), and wall seconds, since `start`."""

    cpu0: float = field(default=0.0)
    wall0: float = field(default=0.0)

    @staticmethod
    def _cpu() -> float:
        me = resource.getrusage(resource.RUSAGE_SELF)
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime

    @classmethod
    def start(cls) -> CpuClock:
        return cls(cls._cpu(), time.perf_counter())

    def cpu_s(self) -> float:
        return self._cpu() - self.cpu0

    def wall_s(self) -> float:
        return time.perf_counter() - self.wall0


@dataclass
class CpuBudget:
    """A training budget in CPU seconds, counted by a `CpuClock` from when the budget is made
    (so what a stage does before training, such as building its data, is spent too).

    `lr_factor` is the learning-rate multiplier at the share of the budget spent since
    training began: a linear rise over the first `warmup` of it, then a linear fall to 0 where
    the budget ends. That is transformers' "linear" schedule (the paper's) laid over CPU time
    instead of steps: a faster machine trains more steps in the same minutes, and every
    machine ends its schedule when the budget ends. `spent` says when to stop."""

    seconds: float
    warmup: float = 0.1
    clock: CpuClock = field(default_factory=CpuClock.start)
    begin_s: float | None = None  # the clock when training asked for its first rate

    def __post_init__(self) -> None:
        if not self.seconds > 0:
            raise ValueError(f"a CPU budget must be positive, got {self.seconds} s")
        if not 0 <= self.warmup < 1:
            raise ValueError(f"the warm-up share must be in [0, 1), got {self.warmup}")

    def spent(self) -> bool:
        return self.clock.cpu_s() >= self.seconds

    def progress(self) -> float:
        """The share of the budget left at training's start that is spent now, in [0, 1]."""
        now = self.clock.cpu_s()
        if self.begin_s is None:
            self.begin_s = now
        span = self.seconds - self.begin_s
        return 1.0 if span <= 0 else min(1.0, max(0.0, (now - self.begin_s) / span))

    def lr_factor(self, _step: int = 0) -> float:
        """The learning-rate multiplier now (a `LambdaLR` lambda: the step is not used)."""
        p = self.progress()
        if p < self.warmup:
            return p / self.warmup
        return max(0.0, (1.0 - p) / (1.0 - self.warmup))


def budgeted(trainer_cls: type, budget: CpuBudget) -> type:
    """`trainer_cls` (a transformers `Trainer`, TRL's included) whose learning rate follows
    `budget` (`CpuBudget.lr_factor`, in place of `lr_scheduler_type`) and whose training stops
    after the step that spends it; the epochs or `max_steps` it is given are the most it trains."""
    import torch
    from transformers import TrainerCallback

    class _StopWhenSpent(TrainerCallback):
        def on_step_end(self, args, state, control, **kwargs):
            if budget.spent():
                control.should_training_stop = True

    class Budgeted(trainer_cls):
        def __init__(self, *args, callbacks=None, **kwargs):
            super().__init__(*args, callbacks=[*(callbacks or []), _StopWhenSpent()], **kwargs)

        def create_scheduler(self, num_training_steps, optimizer=None):
            if self.lr_scheduler is None:
                self.lr_scheduler = torch.optim.lr_scheduler.LambdaLR(
                    optimizer or self.optimizer, budget.lr_factor
                )
            return self.lr_scheduler

    Budgeted.__name__ = Budgeted.__qualname__ = f"Budgeted{trainer_cls.__name__}"
    return Budgeted


def write_info(out_dir: str | os.PathLike, info: dict) -> None:
    """`training_info.json` beside a checkpoint: the settings and the measured numbers."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    (Path(out_dir) / "training_info.json").write_text(json.dumps(info, indent=2, default=str))


__all__ = [
    "LORA_ALPHA",
    "LORA_DROPOUT",
    "LORA_R",
    "LORA_TARGETS",
    "CpuBudget",
    "CpuClock",
    "absolute_name",
    "adapter_base",
    "budgeted",
    "cpu_has_native_bf16",
    "has_cuda",
    "is_adapter_dir",
    "load_model",
    "load_tokenizer",
    "lora_config",
    "precision_kwargs",
    "write_info",
]


def add_stage_arguments(p, split: str, model_help: str) -> None:
    """The command-line arguments the SFT and GRPO stages share: the data, the model, LoRA."""
    p.add_argument("--bench", required=True, help="bench folder (sft.jsonl, grpo.jsonl, ...)")
    p.add_argument("--split", default=split, help=f"split to train on (default: {split})")
    p.add_argument("--format", default="dsl", choices=("dsl", "python"), dest="fmt")
    p.add_argument("--model", required=True, help=model_help)
    p.add_argument("--out", required=True, help="checkpoint folder to write")
    p.add_argument("--prompt-style", default=None, choices=("paper", "short"))
    p.add_argument("--families", nargs="*", default=None, help="only these families")
    p.add_argument("--modal", default=None, choices=("single", "multi"))
    p.add_argument("--limit", type=int, default=None, help="the first N samples")
    p.add_argument("--full", action="store_true", help="train all weights (no LoRA)")
    p.add_argument("--lora-r", type=int, default=LORA_R)
    p.add_argument("--lora-alpha", type=int, default=LORA_ALPHA)


def given(pairs) -> dict[str, Any]:
    """The `(config key, argument value)` pairs whose value was given (not None)."""
    return {key: val for key, val in pairs if val is not None}

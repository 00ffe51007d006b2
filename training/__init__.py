"""Teaching a model to write missions: SFT, then GRPO with solver-verified rewards (M3P-R1).

The paper fine-tunes Qwen3-8B with LoRA: SFT on 100 single-modal demonstrations, then GRPO for
800 steps with four rewards (format, API coverage, execution, correctness). This package does
the same on the m3p mission language (`--format dsl`) or on the paper's Python programs
(`--format python`), with TRL's `SFTTrainer` and `GRPOTrainer`:

- `training.data`: HF datasets from bench samples (conversational prompt/completion columns and
  the sample fields the rewards need).
- `training.rewards`: the four rewards, scored once per completion in a warm, killable process
  pool (`m3pdsl.lm.pool`) with a per-sample timeout, read back from a cache by each function.
- `training.sft`, `training.grpo`: the two stages, paper defaults, CLIs.
- `training.grammar`: the whole-answer grammar for vLLM structured outputs.
- `training.demo_cpu`: a from-scratch CPU run on a tiny model, dsl and python side by side.

Needs the `training` extra (torch, transformers, trl, peft, datasets, accelerate).
"""

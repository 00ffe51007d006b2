"""HF datasets from bench samples, in the conversational prompt/completion form TRL reads.

Each row has
- ``prompt``: the chat turns (system, user) of `m3pdsl.lm.prompt.messages`;
- ``completion``: the assistant turn with the reference answer (`m3pdsl.lm.prompt.target`:
  `<think>...</think><code>mission</code>`, or the Python program for ``fmt="python"``);
- ``number_table``: the JSON list of the numbers behind the prompt's placeholders (`[]`
  unless the dataset was built with ``placeholders``, see `m3pdsl.lm.numbers`); the
  rewards put them back in a completion before scoring it;
- ``placeholder_scheme``: how the placeholders are numbered (`"occurrence"`, `"value"`; `""`
  without placeholders), which must be the model's;
- the sample fields a reward or a report needs (``sample_id``, ``family``, ``modal``,
  ``expected_status``, ``required_primitives``) and ``sample_json``, the whole sample as JSON,
  so that a reward function scores a completion from its row alone (TRL hands every dataset
  column to the reward functions) and no column has a per-row schema (the environment's nested
  nulls differ between samples, which Arrow cannot hold in one column type).

Two prompt styles: ``"paper"`` (the format's system prompt, the instruction and the ENVIRONMENT
block: what the paper feeds Qwen3-8B) and ``"short"`` (the instruction alone, no system turn: the
instruction states every number, and a tiny model trained from scratch on the CPU cannot afford
a 1,000-token preamble it has to learn to ignore).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from typing import Literal

from m3pdsl.bench.oracle import load_samples
from m3pdsl.lm.numbers import delexicalize_messages, encode_answer, scheme_of
from m3pdsl.lm.prompt import FORMATS, messages, target

PromptStyle = Literal["paper", "short"]
PROMPT_STYLES: tuple[str, ...] = ("paper", "short")


def prompt_messages(sample: dict, fmt: str, style: PromptStyle = "paper") -> list[dict]:
    """The prompt turns of one sample in a prompt style."""
    if style == "paper":
        return messages(sample, fmt)
    if style == "short":
        return messages(sample, fmt, environment=False, system="")
    raise ValueError(f"unknown prompt style {style!r}: use one of {', '.join(PROMPT_STYLES)}")


def select(
    samples: Iterable[dict],
    *,
    families: Sequence[str] | None = None,
    modal: str | None = None,
    limit: int | None = None,
    solved_only: bool = False,
) -> list[dict]:
    """Filter samples: by family, by modality ("single"/"multi"), the first `limit` of what is
    left; `solved_only` drops the infeasible-by-design samples (useful to keep a tiny set from
    being dominated by them)."""
    out = []
    fams = set(families) if families else None
    for s in samples:
        if fams is not None and s["family"] not in fams:
            continue
        if modal is not None and s.get("modal") != modal:
            continue
        if solved_only and s["expected_status"] != "solved":
            continue
        out.append(s)
    return out[:limit] if limit is not None else out


def load_split(
    bench_dir: str | os.PathLike,
    split: str,
    *,
    families: Sequence[str] | None = None,
    modal: str | None = None,
    limit: int | None = None,
    need_programs: bool = False,
) -> list[dict]:
    """The samples of one bench split, filtered (see `select`). `need_programs` checks that
    every sample carries a `reference_program` (older benches lack it) with a clear error."""
    samples = select(load_samples(bench_dir, split), families=families, modal=modal, limit=limit)
    if not samples:
        raise ValueError(
            f"no samples in split {split!r} of {bench_dir}"
            + (f" for families {', '.join(families)}" if families else "")
        )
    if need_programs:
        missing = [s["id"] for s in samples if not s.get("reference_program")]
        if missing:
            raise ValueError(
                f"{len(missing)} samples of {bench_dir}/{split} have no reference_program "
                f"(e.g. {missing[0]}): regenerate the bench with a current `m3p bench generate`"
            )
    return samples


def row(
    sample: dict,
    fmt: str,
    style: PromptStyle = "paper",
    with_target: bool = True,
    placeholders: bool | str = False,
) -> dict:
    """One dataset row (see the module docstring). `placeholders`: False for the numbers as
    they are, True for placeholders in the default scheme, or a scheme's name."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}: use one of {', '.join(FORMATS)}")
    scheme = scheme_of(placeholders)
    prompt, table = prompt_messages(sample, fmt, style), []
    if scheme:
        prompt, table = delexicalize_messages(prompt, scheme)
    out = {
        "prompt": prompt,
        "number_table": json.dumps(table),
        "placeholder_scheme": scheme or "",
        "sample_id": sample["id"],
        "family": sample["family"],
        "modal": sample.get("modal") or "",
        "expected_status": sample["expected_status"],
        "required_primitives": list(sample.get("required_primitives") or []),
        "sample_json": json.dumps(sample, separators=(",", ":")),
    }
    if with_target:
        answer = target(sample, fmt)
        if scheme:
            answer = encode_answer(answer, table)
        out["completion"] = [{"role": "assistant", "content": answer}]
    return out


def to_dataset(
    samples: Sequence[dict],
    fmt: str = "dsl",
    style: PromptStyle = "paper",
    with_target: bool = True,
    placeholders: bool | str = False,
):
    """A `datasets.Dataset` of `row`s (SFT reads prompt+completion, GRPO reads the prompt and
    hands the other columns to the rewards). `placeholders` (True, or a scheme's name) writes
    the prompt's numbers as placeholders and the target's as the same placeholders
    (`m3pdsl.lm.numbers`), for a model whose tokenizer has them in that scheme."""
    from datasets import Dataset

    if not samples:
        raise ValueError("no samples to make a dataset of")
    need = fmt == "python" and with_target
    if need and any(not s.get("reference_program") for s in samples):
        raise ValueError("a sample has no reference_program: regenerate the bench")
    return Dataset.from_list([row(s, fmt, style, with_target, placeholders) for s in samples])


def sample_of(row_or_json: dict | str) -> dict:
    """The bench sample behind a dataset row (or its `sample_json` string)."""
    if isinstance(row_or_json, str):
        return json.loads(row_or_json)
    return json.loads(row_or_json["sample_json"])


__all__ = [
    "PROMPT_STYLES",
    "load_split",
    "prompt_messages",
    "row",
    "sample_of",
    "select",
    "to_dataset",
]

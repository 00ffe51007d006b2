"""Grammar-constrained generation for GRPO through vLLM's structured outputs.

The grammar of a whole mission-language answer (`<think>` text `</think>` `<code>` mission
`</code>`) is `m3pdsl.evaluate.grammar.answer_grammar`, in llguidance's Lark dialect; the tags a
tokenizer has as single added tokens are allowed in that spelling too (Qwen3 has `<think>` and
`</think>`; the tiny tokenizers have all four), or the constrained decoder could never emit the
token the model was trained on.

TRL 1.x has no grammar option of its own: `GRPOConfig.vllm_structured_outputs_regex` takes a
regex only. A grammar goes through `generation_kwargs={"structured_outputs": {"grammar": ...}}`,
which TRL turns into vLLM's `StructuredOutputsParams(grammar=...)` in colocate mode (and sends as
is to a server). TRL's colocated `LLM(...)` sets no structured-outputs backend, so vLLM's
default, "auto", applies: it tries xgrammar and falls back to guidance (llguidance) for a grammar
xgrammar rejects, which this dialect is. A `vllm serve` for server mode should be started with
`--structured-outputs-config.backend guidance`.

For Python programs there is no grammar here; `completion_regex()` is the schema alone (a think
block, then a code block), for `vllm_structured_outputs_regex`.
"""

from __future__ import annotations

from typing import Any


def special_tags(tokenizer) -> tuple[str, ...]:
    """The answer tags that are single added tokens of `tokenizer`."""
    from m3pdsl.evaluate.grammar import TAGS

    added = set(getattr(tokenizer, "added_tokens_encoder", {}) or {})
    return tuple(t for t in TAGS if t in added)


def completion_grammar(tokenizer=None) -> str:
    """The answer grammar (mission language) for a model with `tokenizer` (None: tags as text)."""
    from m3pdsl.evaluate.grammar import answer_grammar

    return answer_grammar(special_tags(tokenizer) if tokenizer is not None else False)


def completion_regex() -> str:
    """The think/code schema as a regex, any code inside: for Python programs."""
    return r"<think>[^<]*</think>\s*<code>[\s\S]*</code>"


def vllm_generation_kwargs(fmt: str = "dsl", tokenizer=None) -> dict[str, Any]:
    """`GRPOConfig.generation_kwargs` that make vLLM decode under the answer grammar (the
    mission language) or under the schema's regex (Python programs)."""
    if fmt == "dsl":
        return {"structured_outputs": {"grammar": completion_grammar(tokenizer)}}
    if fmt == "python":
        return {"structured_outputs": {"regex": completion_regex()}}
    raise ValueError(f"unknown format {fmt!r}: use dsl or python")


__all__ = ["completion_grammar", "completion_regex", "special_tags", "vllm_generation_kwargs"]

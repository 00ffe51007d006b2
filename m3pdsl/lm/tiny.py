"""A tokenizer trained on the project's own corpus and tiny causal LMs built from a config.

No weights can be downloaded here, so tests and CPU demos train from scratch. The tokenizer is
a byte-level BPE (any text encodes, nothing is unknown) whose pre-tokenizer splits numbers into
single digits, so a model copies a coordinate from the instruction into the mission digit by
digit instead of having to know a token for every number. Its chat template is Qwen's
(`<|im_start|>role ... <|im_end|>`), and the answer schema's tags are single tokens.

The model is a Qwen3 decoder (the paper fine-tunes Qwen3-8B) with the same module names
(`q_proj` ... `down_proj`), so the paper's LoRA targets apply unchanged.

Needs the `training` extra (transformers, tokenizers).
"""

from __future__ import annotations

import os
from collections.abc import Iterable

EOS = "<|im_end|>"
PAD = "<|endoftext|>"
SPECIAL_TOKENS = (PAD, "<|im_start|>", EOS)
TAG_TOKENS = ("<think>", "</think>", "<code>", "</code>")

CHAT_TEMPLATE = (
    "{% for m in messages %}"
    "{{ '<|im_start|>' + m['role'] + '\n' + m['content'] + '<|im_end|>' + '\n' }}"
    "{% endfor %}"
    "{% if add_generation_prompt %}{{ '<|im_start|>assistant\n' }}{% endif %}"
)

# Sizes: (hidden, layers, heads, kv heads, intermediate). "test" builds in a second and trains a
# step in well under one on the CPU; "small" (~3.5M parameters) is the CPU demo's.
SIZES = {
    "test": (64, 2, 4, 2, 128),
    "small": (192, 4, 6, 2, 512),
    "base": (384, 6, 6, 2, 1024),
}


def corpus_texts(
    samples: Iterable[dict],
    formats: Iterable[str] = ("dsl", "python"),
    placeholders: bool | str = False,
) -> list[str]:
    """The texts a tokenizer learns from: instructions, environments, missions, programs and
    the system prompts (what the model will read and write; with `placeholders`, the
    instruction's numbers as `m3pdsl.lm.numbers` writes them)."""
    from m3pdsl.lm.numbers import delexicalize, encode_answer, scheme_of
    from m3pdsl.lm.prompt import SYSTEM_PROMPTS, target, user_message

    fmts = tuple(formats)
    scheme = scheme_of(placeholders)
    out = [SYSTEM_PROMPTS[f] for f in fmts]
    for s in samples:
        if scheme:
            text, table = delexicalize(user_message(s, environment=False), scheme=scheme)
            out.append(text)
            out.extend(encode_answer(target(s, f), table) for f in fmts)
        else:
            out.append(user_message(s, environment=True))
            out.extend(target(s, f) for f in fmts)
    return out


def train_tokenizer(texts: Iterable[str], vocab_size: int = 2048, placeholders: bool | str = False):
    """A `PreTrainedTokenizerFast` (save it with `save_pretrained`) trained on `texts`; with
    `placeholders` (True, or a scheme's name), the number placeholders of `m3pdsl.lm.numbers`
    are single tokens too and the config names their scheme."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [
            pre_tokenizers.Digits(individual_digits=True),
            pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=True),
        ]
    )
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        special_tokens=list(SPECIAL_TOKENS),
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tok.train_from_iterator(list(texts), trainer)
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        eos_token=EOS,
        pad_token=PAD,
        bos_token=None,
        unk_token=None,
        chat_template=CHAT_TEMPLATE,
    )
    fast.add_tokens(list(TAG_TOKENS))
    if placeholders:
        from m3pdsl.lm.numbers import PLACEHOLDER_TOKENS, mark_scheme

        fast.add_tokens(list(PLACEHOLDER_TOKENS))
        mark_scheme(fast, placeholders)
    fast.padding_side = "left"
    return fast


def tiny_model(tokenizer, size: str = "test", max_length: int = 4096, seed: int = 0):
    """A randomly initialised Qwen3 causal LM sized by `SIZES[size]` for `tokenizer`."""
    import torch
    from transformers import Qwen3Config, Qwen3ForCausalLM

    if size not in SIZES:
        raise ValueError(f"unknown size {size!r}: use one of {', '.join(SIZES)}")
    hidden, layers, heads, kv, inter = SIZES[size]
    config = Qwen3Config(
        vocab_size=len(tokenizer),
        hidden_size=hidden,
        intermediate_size=inter,
        num_hidden_layers=layers,
        num_attention_heads=heads,
        num_key_value_heads=kv,
        head_dim=hidden // heads,
        max_position_embeddings=max_length,
        tie_word_embeddings=True,
        eos_token_id=tokenizer.convert_tokens_to_ids(EOS),
        pad_token_id=tokenizer.convert_tokens_to_ids(PAD),
        bos_token_id=None,
    )
    torch.manual_seed(seed)
    model = Qwen3ForCausalLM(config)
    model.generation_config.eos_token_id = config.eos_token_id
    model.generation_config.pad_token_id = config.pad_token_id
    return model


def build_tiny(
    out_dir: str | os.PathLike,
    samples: Iterable[dict],
    size: str = "test",
    vocab_size: int = 2048,
    formats: Iterable[str] = ("dsl", "python"),
    seed: int = 0,
    placeholders: bool | str = False,
) -> str:
    """Train a tokenizer on `samples`, build a model, save both in HF format; the folder.
    With `placeholders` (True for the default scheme, or a scheme's name) the model is one
    that writes number placeholders (`m3pdsl.lm.numbers`): its tokenizer has them and names
    their scheme, and every generator then uses them."""
    tok = train_tokenizer(
        corpus_texts(samples, formats, placeholders), vocab_size, placeholders=placeholders
    )
    model = tiny_model(tok, size, seed=seed)
    os.makedirs(out_dir, exist_ok=True)
    tok.save_pretrained(out_dir)
    model.save_pretrained(out_dir)
    return str(out_dir)


__all__ = [
    "CHAT_TEMPLATE",
    "EOS",
    "PAD",
    "SIZES",
    "build_tiny",
    "corpus_texts",
    "tiny_model",
    "train_tokenizer",
]

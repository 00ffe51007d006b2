"""Number placeholders: a model refers to the instruction's numbers instead of spelling them.

A mission restates the instruction's numbers (corners, starts, link lengths, friction), and a
small model trained from scratch learns the mission's structure long before it learns to copy a
coordinate digit by digit (the CPU demo's answers had the right shape and a quarter of their
numbers right). With placeholders, copying a number is copying one token:

- `delexicalize(text)` replaces each number of the prompt by `<N0>`, `<N1>`, ... (one per
  distinct value, in order of first appearance) and returns the table of their literals;
- `encode_answer(answer, table)` writes a reference answer's numbers that the table holds as
  their placeholders (the training target); numbers the prompt does not state stay literal;
- `relexicalize(answer, table)` puts the numbers back in a model's answer before it is parsed,
  compiled and scored. An index the table does not have stays as written, so the answer fails
  to parse, as a wrong number would fail to verify.

Only the `<code>` block of an answer is encoded (the rationale's counts are words of its own).
A sign belongs to its number (`-1.39` is one placeholder, `1.39` another): with the sign as text
before the placeholder, the model has to decide the sign before it has picked the number, and a
third of the CPU demo's copied numbers came out with the wrong sign. A value with an integral
number renders as an integer (`2.0` comes back as `2`), which reads the same in the mission
language and in a Python program that uses it as a count or an index.

A model's tokenizer says whether it writes placeholders (`uses_placeholders`): the tokens are
added to the tokenizer that `m3pdsl.lm.tiny.build_tiny(placeholders=True)` builds, and every
checkpoint saves its tokenizer, so the convention travels with the model.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

MAX_PLACEHOLDERS = 128
PLACEHOLDER_TOKENS: tuple[str, ...] = tuple(f"<N{i}>" for i in range(MAX_PLACEHOLDERS))

# A decimal literal that is not part of a name (`box1`, `l2`, `3D`) or of a longer number, with
# its minus sign unless the minus follows a name, a number or a bracket (`x-1` subtracts); a
# sentence's full stop after it (`0.69.`) is not a decimal point.
NUMBER_RE = re.compile(r"(?:(?<![\w.)\]])-)?(?<![\w.])\d+(?:\.\d+)?(?!\w)(?!\.\d)")
PLACEHOLDER_RE = re.compile(r"<N(\d+)>")
_CODE_RE = re.compile(r"(<code>)(.*?)(</code>|\Z)", re.S)


def _key(literal: str) -> float:
    return float(literal)


def _render(literal: str) -> str:
    v = float(literal)
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else literal


def delexicalize(text: str, table: list[str] | None = None) -> tuple[str, list[str]]:
    """`text` with its numbers as placeholders, and the table (index -> literal). Passing a
    `table` continues it (a second turn reuses the first one's placeholders)."""
    table = [] if table is None else table
    index = {_key(lit): i for i, lit in enumerate(table)}

    def sub(m: re.Match) -> str:
        k = _key(m.group(0))
        i = index.get(k)
        if i is None:
            if len(table) >= MAX_PLACEHOLDERS:
                return m.group(0)
            i = index[k] = len(table)
            table.append(m.group(0))
        return PLACEHOLDER_TOKENS[i]

    return NUMBER_RE.sub(sub, text), table


def delexicalize_messages(
    messages: Sequence[dict[str, str]],
) -> tuple[list[dict[str, str]], list[str]]:
    """The chat turns with the user turns' numbers as placeholders (the system prompt is the
    same for every sample and stays as it is), and their shared table."""
    table: list[str] = []
    out = []
    for m in messages:
        if m.get("role") == "user":
            text, table = delexicalize(m["content"], table)
            m = {**m, "content": text}
        out.append(dict(m))
    return out, table


def encode_answer(answer: str, table: Sequence[str]) -> str:
    """A reference answer with the numbers of its `<code>` block that `table` holds written
    as their placeholders."""
    index = {_key(lit): i for i, lit in enumerate(table)}

    def num(m: re.Match) -> str:
        i = index.get(_key(m.group(0)))
        return m.group(0) if i is None else PLACEHOLDER_TOKENS[i]

    def code(m: re.Match) -> str:
        return m.group(1) + NUMBER_RE.sub(num, m.group(2)) + m.group(3)

    return _CODE_RE.sub(code, answer)


def relexicalize(answer: str, table: Sequence[str]) -> str:
    """A model's answer with its placeholders replaced by the numbers they stand for."""
    if not table:
        return answer

    def sub(m: re.Match) -> str:
        i = int(m.group(1))
        return _render(table[i]) if i < len(table) else m.group(0)

    return PLACEHOLDER_RE.sub(sub, answer)


def uses_placeholders(tokenizer) -> bool:
    """Whether `tokenizer` (a model's) has the placeholder tokens, i.e. the model was trained
    to write them."""
    vocab = tokenizer.get_vocab()
    return all(t in vocab for t in PLACEHOLDER_TOKENS[:2])


__all__ = [
    "MAX_PLACEHOLDERS",
    "NUMBER_RE",
    "PLACEHOLDER_TOKENS",
    "delexicalize",
    "delexicalize_messages",
    "encode_answer",
    "relexicalize",
    "uses_placeholders",
]

"""Number placeholders: a model refers to the instruction's numbers instead of spelling them.

A mission restates the instruction's numbers (corners, starts, link lengths, friction), and a
small model trained from scratch learns the mission's structure long before it learns to copy a
coordinate digit by digit (the CPU demo's answers had the right shape and a quarter of their
numbers right). With placeholders, copying a number is copying one token:

- `delexicalize(text)` replaces each number of the prompt by `<N0>`, `<N1>`, ... in order of
  appearance and returns the table of their literals;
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

Two schemes number the placeholders (`SCHEMES`):

- `"occurrence"` (the default): every number of the prompt is a placeholder of its own, so a
  value the prompt states twice (a corner two boxes share, a link as long as a coordinate) has
  two. A mission restates the instruction's numbers mostly in the instruction's order, so its
  placeholders mostly count up by one (96% of them on the single-modal eval split, 88% with
  `"value"`). `encode_answer` picks, for each of the answer's numbers, the occurrence of its
  value that keeps the most steps of one (`_align`).
- `"value"`: one placeholder per distinct value, in order of first appearance (the first
  scheme). A repeated value is the old placeholder again, and that is where the CPU demo's
  model lost count: it wrote the next placeholder instead, and every copy after it was off by
  one.

Both read back the same way (`relexicalize`: a placeholder is the number of its table entry).

A model's tokenizer says whether it writes placeholders (`uses_placeholders`) and in which
scheme (`placeholder_scheme`): the tokens are added to the tokenizer that
`m3pdsl.lm.tiny.build_tiny(placeholders=...)` builds, the scheme is the tokenizer config's
`number_placeholders` field (a tokenizer with the tokens and without the field is `"value"`,
the scheme before there were two), and every checkpoint saves its tokenizer, so the convention
travels with the model.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

MAX_PLACEHOLDERS = 128
SCHEMES: tuple[str, ...] = ("occurrence", "value")
DEFAULT_SCHEME = "occurrence"
# the tokenizer config's field that names a model's scheme
SCHEME_FIELD = "number_placeholders"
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


def scheme_of(placeholders: bool | str | None) -> str | None:
    """The scheme a `placeholders` argument names: None for literal numbers (False, None),
    `DEFAULT_SCHEME` for True, else the name itself (ValueError for an unknown one)."""
    if placeholders is None or placeholders is False:
        return None
    if placeholders is True:
        return DEFAULT_SCHEME
    if placeholders not in SCHEMES:
        raise ValueError(
            f"unknown placeholder scheme {placeholders!r}: use one of {', '.join(SCHEMES)}"
        )
    return str(placeholders)


def delexicalize(
    text: str, table: list[str] | None = None, scheme: str = DEFAULT_SCHEME
) -> tuple[str, list[str]]:
    """`text` with its numbers as placeholders, and the table (index -> literal). Passing a
    `table` continues it (a second turn goes on from the first one's placeholders; with
    `"value"` it reuses them for the values they hold)."""
    scheme = scheme_of(scheme)
    table = [] if table is None else table
    index = {_key(lit): i for i, lit in enumerate(table)} if scheme == "value" else {}

    def sub(m: re.Match) -> str:
        k = _key(m.group(0))
        i = index.get(k)
        if i is None:
            if len(table) >= MAX_PLACEHOLDERS:
                return m.group(0)
            i = len(table)
            if scheme == "value":
                index[k] = i
            table.append(m.group(0))
        return PLACEHOLDER_TOKENS[i]

    return NUMBER_RE.sub(sub, text), table


def delexicalize_messages(
    messages: Sequence[dict[str, str]], scheme: str = DEFAULT_SCHEME
) -> tuple[list[dict[str, str]], list[str]]:
    """The chat turns with the user turns' numbers as placeholders (the system prompt is the
    same for every sample and stays as it is), and their shared table."""
    table: list[str] = []
    out = []
    for m in messages:
        if m.get("role") == "user":
            text, table = delexicalize(m["content"], table, scheme)
            m = {**m, "content": text}
        out.append(dict(m))
    return out, table


def _align(literals: Sequence[str], table: Sequence[str]) -> list[int | None]:
    """For each of an answer's numbers, the table entry it is written as: None for a value the
    table lacks, else one of the entries holding its value, chosen so that the most steps from
    one placeholder to the next count up by one (a Viterbi pass: the cost of a step is 0 for
    +1 and 1 otherwise, and ties go to the lower index). With one entry per value (`"value"`)
    there is nothing to choose."""
    where: dict[float, list[int]] = {}
    for i, lit in enumerate(table):
        where.setdefault(_key(lit), []).append(i)
    cands = [where.get(_key(lit), []) for lit in literals]
    steps: list[tuple[int, dict[int, tuple[int, int | None]]]] = []
    prev: dict[int, tuple[int, int | None]] | None = None
    for j, cs in enumerate(cands):
        if not cs:
            continue
        if prev is None:
            cur = {c: (int(c != 0), None) for c in cs}
        else:
            cur = {c: min((cost + (c != p + 1), p) for p, (cost, _) in prev.items()) for c in cs}
        steps.append((j, cur))
        prev = cur
    out: list[int | None] = [None] * len(literals)
    if prev is None:
        return out
    c: int | None = min(prev, key=lambda k: (prev[k][0], k))
    for j, cur in reversed(steps):
        out[j] = c
        c = cur[c][1]
    return out


def encode_answer(answer: str, table: Sequence[str]) -> str:
    """A reference answer with the numbers of its `<code>` block that `table` holds written
    as their placeholders (for a value the table holds more than once, the entry `_align`
    picks)."""

    def code(m: re.Match) -> str:
        body = m.group(2)
        nums = list(NUMBER_RE.finditer(body))
        parts, pos = [], 0
        for x, i in zip(nums, _align([x.group(0) for x in nums], table), strict=True):
            parts += [body[pos : x.start()], x.group(0) if i is None else PLACEHOLDER_TOKENS[i]]
            pos = x.end()
        return m.group(1) + "".join(parts) + body[pos:] + m.group(3)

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


def placeholder_scheme(tokenizer) -> str | None:
    """The scheme `tokenizer`'s model numbers its placeholders by (None: it writes numbers as
    they are). ValueError for a scheme this version does not know."""
    if not uses_placeholders(tokenizer):
        return None
    return scheme_of(getattr(tokenizer, "init_kwargs", {}).get(SCHEME_FIELD, "value"))


def mark_scheme(tokenizer, scheme: bool | str) -> None:
    """Record `scheme` (a name, or True for the default) in `tokenizer`'s config
    (`save_pretrained` writes it)."""
    tokenizer.init_kwargs[SCHEME_FIELD] = scheme_of(scheme)


__all__ = [
    "DEFAULT_SCHEME",
    "MAX_PLACEHOLDERS",
    "NUMBER_RE",
    "PLACEHOLDER_TOKENS",
    "SCHEMES",
    "SCHEME_FIELD",
    "delexicalize",
    "delexicalize_messages",
    "encode_answer",
    "mark_scheme",
    "placeholder_scheme",
    "relexicalize",
    "scheme_of",
    "uses_placeholders",
]

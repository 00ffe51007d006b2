"""Reading a model's answer: the `<think>...</think><code>...</code>` schema of the paper."""

from __future__ import annotations

import re
from dataclasses import dataclass

_SCHEMA = re.compile(r"\s*<think>(.*?)</think>\s*<code>(.*?)</code>\s*", re.DOTALL)
_CODE = re.compile(r"<code>(.*?)(?:</code>|$)", re.DOTALL)
_FENCE = re.compile(r"^```[A-Za-z0-9_-]*\n(.*?)\n?```$", re.DOTALL)


@dataclass(frozen=True)
class Completion:
    text: str
    think: str | None
    code: str | None
    format_ok: bool  # exactly the schema: one think block, then one code block, nothing else

    @property
    def has_code(self) -> bool:
        return bool(self.code and self.code.strip())


def _unfence(code: str) -> str:
    """Models often wrap the code in a markdown fence inside `<code>`; take what is inside."""
    s = code.strip()
    m = _FENCE.match(s)
    return m.group(1) if m else s


def parse_completion(text: str) -> Completion:
    """Split an answer. `format_ok` is the paper's R_format: the whole answer is a closed
    `<think>` block followed by a closed `<code>` block, each appearing once. When the schema
    does not hold, the first `<code>` block (closed or not) is still taken as the code, so
    that the execution metrics of a sloppy answer are measured too."""
    m = _SCHEMA.fullmatch(text)
    once = all(text.count(t) == 1 for t in ("<think>", "</think>", "<code>", "</code>"))
    if m and once:
        return Completion(text, m.group(1).strip(), _unfence(m.group(2)), True)
    c = _CODE.search(text)
    think = re.search(r"<think>(.*?)</think>", text, re.DOTALL)
    return Completion(
        text,
        think.group(1).strip() if think else None,
        _unfence(c.group(1)) if c else None,
        False,
    )


__all__ = ["Completion", "parse_completion"]

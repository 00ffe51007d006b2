"""The grammar of a whole answer, for constrained decoding, and the check that it was applied.

A server that constrains decoding (vLLM's structured outputs, or `m3pdsl.evaluate.server`)
constrains the *whole* output, so the grammar sent is not the mission grammar alone but the
paper's answer schema around it: `<think>` free text `</think>` `<code>` mission `</code>`. It is
llguidance's Lark dialect (`m3pdsl.grammar.parser.llguidance_grammar`, which only llguidance
reads: start vLLM with `--structured-outputs-config.backend guidance`).

The four tags are often single tokens of the model's tokenizer (Qwen3 has `<think>`; the
project's tiny tokenizers have all four), and llguidance treats such added tokens as special:
a string literal `"<think>"` would then only match the tag spelled out in ordinary tokens, never
the token the model was trained to emit. `answer_grammar(special=...)` therefore accepts either
spelling of the named tags (`"<think>" | <think>`); naming a tag the tokenizer lacks is a
grammar error ("unknown special token"), on which `OpenAIGenerator` drops that tag and retries.

A server may also ignore the grammar field silently (vLLM dropped `guided_grammar` in v0.12 and
accepts unknown fields). `answer_conforms` tells whether an answer could have come out of the
constrained decoder: every byte accepted by the (text-only) answer grammar and, unless the answer
was cut off by the token limit, the grammar accepting where it ends.
"""

from __future__ import annotations

from functools import cache

from m3pdsl.grammar.parser import llguidance_grammar

TAGS = ("<think>", "</think>", "<code>", "</code>")

_MISSION_START = "start: statement*"
_COMMENT = "COMMENT: /#[^\\n]*/"
# a comment line may not swallow the closing tag (the answer would then never end)
_COMMENT_IN_CODE = "COMMENT: /#[^\\n]*/ & ~/(?s:.*)<\\/code>(?s:.*)/"
# The think text ends at the first `</think>`. Written as text, the closing tag must be a lazy
# lexeme (llguidance's lexer is greedy: free text followed by a text tag would eat the tag and
# never end); written as a special token it ends free text that cannot contain it.
_THINK_TEXT_CLOSE = "think_closed[lazy]: /(?s:.*)<\\/think>/"
_THINK_BODY = "THINK_BODY: /(?s:.*)/ & ~/(?s:.*)<\\/think>(?s:.*)/"


def _tag(tag: str, special: bool) -> str:
    return f'("{tag}" | {tag})' if special else f'"{tag}"'


def answer_grammar(special: tuple[str, ...] | bool = False) -> str:
    """The Lark grammar (llguidance dialect) of `<think>TEXT</think><code>MISSION</code>`.
    `special`: the tags that may also be written as the tokenizer's special token (True: all
    four; False: none, the tags are text)."""
    names = set(TAGS if special is True else (special or ()))
    unknown = names - set(TAGS)
    if unknown:
        raise ValueError(f"not answer tags: {sorted(unknown)}; use some of {', '.join(TAGS)}")
    text = llguidance_grammar()
    _, _, body = text.partition("\n")  # drops allow_initial_skip: an answer opens with <think>
    for old, new in ((_MISSION_START, "mission: statement*"), (_COMMENT, _COMMENT_IN_CODE)):
        if body.count(old) != 1:
            raise AssertionError(f"m3p.lark changed: cannot find `{old}` once")
        body = body.replace(old, new)
    t = {tag: _tag(tag, tag in names) for tag in TAGS}
    top = f"start: {t['<think>']} think_rest {t['<code>']} mission {t['</code>']}\n"
    if "</think>" in names:
        top += f"think_rest: think_closed | THINK_BODY </think>\n{_THINK_BODY}\n"
    else:
        top += "think_rest: think_closed\n"
    top += f"{_THINK_TEXT_CLOSE}\n"
    return f"%llguidance {{}}\n{top}{body}"


class _ByteTokenizer:
    """Every byte a token, 256 the end: the answer text fed to a matcher as a model emits it."""

    eos_token_id = 256
    bos_token_id = None

    def __init__(self) -> None:
        self.tokens = [bytes([b]) for b in range(256)] + [b"<eos>"]
        self.special_token_ids = [256]

    def __call__(self, text, **_kwargs) -> list[int]:
        return list(text.encode("utf-8") if isinstance(text, str) else bytes(text))


@cache
def _matcher():
    import llguidance

    tok = llguidance.LLTokenizer(llguidance.TokenizerWrapper(_ByteTokenizer()))
    grammar = llguidance.LLMatcher.grammar_from_lark(answer_grammar(False))
    m = llguidance.LLMatcher(tok, grammar, log_level=0)
    if m.is_error():
        raise AssertionError(f"the answer grammar does not compile: {m.get_error()}")
    return m


def answer_conforms(text: str, truncated: bool = False) -> bool:
    """Whether `text` is an answer the answer grammar accepts (`truncated`: the output was cut off
    by the token limit, so a prefix of an accepted answer is enough). Without llguidance, falls
    back to the schema and the mission parsing under Lark (a cut-off answer then passes)."""
    try:
        m = _matcher()
    except ImportError:
        return _conforms_without_llguidance(text, truncated)
    m.reset()
    data = list(text.encode("utf-8"))
    if m.try_consume_tokens(data) != len(data):
        return False
    return truncated or m.is_accepting()


def _conforms_without_llguidance(text: str, truncated: bool) -> bool:
    from m3pdsl.lm.completion import parse_completion

    if truncated:
        return True
    comp = parse_completion(text)
    return comp.format_ok and code_parses(comp.code or "")


def code_parses(code: str) -> bool:
    """Whether mission text parses under the project's Lark grammar (syntax only)."""
    from lark.exceptions import UnexpectedInput

    from m3pdsl.grammar.parser import _lark

    try:
        _lark().parse(code)
    except UnexpectedInput:
        return False
    return True


__all__ = ["TAGS", "answer_conforms", "answer_grammar", "code_parses"]

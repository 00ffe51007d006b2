"""The grammar as a constrained decoder sees it: llguidance must accept exactly what Lark parses.

The matcher runs on a byte-level tokenizer made here (256 one-byte tokens and an EOS), so a
mission is fed to it byte by byte, as a model would emit it.
"""

from __future__ import annotations

import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from lark.exceptions import UnexpectedInput
from missions_corpus import all_cases

from m3pdsl.compiler import run_front_end
from m3pdsl.grammar.parser import _lark, grammar_text, llguidance_grammar

llguidance = pytest.importorskip("llguidance")

CASES = all_cases()
EOS = 256


class _ByteTokenizer:
    """Every byte is a token; token 256 is the end of the sequence."""

    eos_token_id = EOS
    bos_token_id = None

    def __init__(self):
        self.tokens = [bytes([b]) for b in range(256)] + [b"<eos>"]
        self.special_token_ids = [EOS]

    def __call__(self, text, **_kwargs):
        data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
        return list(data)


@pytest.fixture(scope="module")
def tokenizer():
    return llguidance.LLTokenizer(llguidance.TokenizerWrapper(_ByteTokenizer()))


@pytest.fixture(scope="module")
def compiled_grammar():
    return llguidance.LLMatcher.grammar_from_lark(llguidance_grammar())


@pytest.fixture(scope="module")
def matcher(tokenizer, compiled_grammar):
    m = llguidance.LLMatcher(tokenizer, compiled_grammar, log_level=0)
    assert not m.is_error(), m.get_error()
    return m


def matcher_accepts(m, text: str) -> bool:
    """Feed every byte of text, then EOS: accepted only if all of it goes in and EOS may end it."""
    m.reset()
    data = list(text.encode("utf-8"))
    consumed = m.try_consume_tokens(data)
    if consumed != len(data):
        return False
    if not m.is_accepting():
        return False
    return m.consume_token(EOS) and not m.is_error()


def lark_parses(text: str) -> bool:
    """Whether the project's own Lark parser (LALR, contextual lexer) takes the text."""
    try:
        _lark().parse(text)
    except UnexpectedInput:
        return False
    return True


def _syntax_error(case) -> bool:
    return case.code is not None and case.code.startswith("E1")


# ---------------------------------------------------------------------------------------------
# The grammar itself


def test_grammar_validates_without_errors_or_warnings(tokenizer, compiled_grammar):
    is_error, messages = llguidance.LLMatcher.validate_grammar_with_warnings(
        compiled_grammar, tokenizer
    )
    assert not is_error, messages
    assert messages == []


def test_llguidance_grammar_is_the_lark_grammar_with_keyword_free_names():
    from m3pdsl.grammar.parser import _LLGUIDANCE_RULES

    text = llguidance_grammar()
    head, _, rest = text.partition("\n")
    assert head.startswith("%llguidance")
    assert '"allow_initial_skip": true' in head
    body, _, terminals = rest.partition("KEY: ")
    for lark_rule, guided in _LLGUIDANCE_RULES:
        body = body.replace(guided, lark_rule)
    assert body == grammar_text()
    assert terminals.count("& ~(") == 3


def _code_only(grammar: str) -> str:
    """The grammar without comments, string literals and regex literals."""
    out = []
    for line in grammar.splitlines():
        line = re.sub(r'"(?:[^"\\]|\\.)*"i?', '""', line)
        line = re.sub(r"/(?:[^/\\\n]|\\.)+/[imsux]*", "//RE", line)
        line = re.sub(r"//(?!RE).*$", "", line)
        out.append(line)
    return "\n".join(out)


def test_plain_grammar_stays_in_the_portable_dialect():
    g = grammar_text()
    code = _code_only(g)
    assert "%import" not in code
    for look in ("(?=", "(?!", "(?<"):
        assert look not in g, f"lookaround {look} in the grammar"
    # priorities on terminals (NAME.2:) or rules (rule.2:)
    assert not re.search(r"^\s*[?!]?[A-Za-z_][A-Za-z0-9_]*\.-?\d+\s*:", code, re.M)
    # templates: `name{...}` as a definition or a use, outside string literals
    assert not re.search(r"[A-Za-z_][A-Za-z0-9_]*\s*\{", code)
    assert "%declare" not in code
    assert "%override" not in code


# ---------------------------------------------------------------------------------------------
# The corpus


PARSED = [c for c in CASES if not _syntax_error(c)]
SYNTAX_ERRORS = [c for c in CASES if _syntax_error(c)]


@pytest.mark.parametrize("case", PARSED, ids=[c.path.stem for c in PARSED])
def test_matcher_accepts_every_mission_lark_parses(matcher, case):
    source = case.source
    assert lark_parses(source), f"{case.path.name}: expected to parse (expect: {case.expect})"
    m = matcher
    m.reset()
    data = list(source.encode("utf-8"))
    consumed = m.try_consume_tokens(data)
    stop = source.encode()[max(0, consumed - 40) : consumed + 1]
    assert consumed == len(data), f"matcher stopped at byte {consumed}: {stop!r}"
    assert m.is_accepting()
    assert m.consume_token(EOS)
    assert not m.is_error(), m.get_error()


@pytest.mark.parametrize("case", SYNTAX_ERRORS, ids=[c.path.stem for c in SYNTAX_ERRORS])
def test_matcher_rejects_every_syntax_error_mission(matcher, case):
    assert not lark_parses(case.source)
    assert not matcher_accepts(matcher, case.source)


BROKEN = [
    "workspace [0, 1] x",
    "workspace [0, 1]",
    "workspace [0 1] x [0, 1]",
    "obstacle a = box (0, 0) (1, 1)",
    "obstacle a = circle (0, 0)",
    "agent a : drone { }",
    "agent a : uav { start (0, 0)",
    "agent a : uav start (0, 0) }",
    "point p",
    "point p = (0, 0",
    "point p = ()",
    "minimize smoothness",
    "minimize smoothness(a) +",
    "distance(a.goal, b.goal) = 1",
    "agent a : uav { pass left of b times 2 cw }",
    "discretize { regions }",
    "workspace [0, 1] x [0, 1] @",
    "\ufeffworkspace [0, 1] x [0, 1]",
    "workspace [0, 1] x [0, 1]\x0c",
    "1",
    "a.b.c = d",
]


@pytest.mark.parametrize("text", BROKEN)
def test_matcher_rejects_broken_strings(matcher, text):
    assert not lark_parses(text)
    assert not matcher_accepts(matcher, text)


ACCEPTED = [
    "",
    "# only a comment",
    "\n\n  # leading blank lines and a comment\nworkspace [0, 1] x [0, 1]",
    "workspace [0, 1] x [0, 1] # trailing comment",
    "workspace\t[0,1]x[0,1]\r\npoint p free",
    "obstacle left = box (1.,2.) .. (.5, 1e5)",
    "agent arm : arm { links [0.8, 0.7] base (0, 0) }",
    "agent a : uav { pass left of left of b }",
    "minimize a(b) -2 * c(d)",
    "point free free",
]


@pytest.mark.parametrize("text", ACCEPTED)
def test_matcher_accepts_what_lark_parses(matcher, text):
    assert lark_parses(text)
    assert matcher_accepts(matcher, text)


# Strings on which the two disagree (found by the property below). llguidance lets a keyword
# also be a NAME wherever both fit; Lark's contextual lexer always takes the keyword. And Lark's
# backtracking regex splits `1e` into the number `1` and a name `e`, which llguidance's DFA
# lexer does not.
# Keyword/name and LALR-merge corner cases that once made the two disagree: they agree now.
AGREEMENTS = [
    "agent a : uav { pass (0, 0) }",  # `pass` as a parameter name
    "agent a : uav { circle (1, 2) }",
    "agent a : uav { pass left of }",  # `of` as the obstacle
    "agent a : uav { pass left of b then (0, 0) }",  # `then` as a parameter name
    "agent a : uav { circle b cw 2 }",  # `cw` as a parameter name
    "agent a : uav { circle pole times ccw }",
    "workspace.goal = (0, 0)",  # `workspace` as an agent name in a coupling
    "satisfy.x = y",
    "workspace [0, 1] x [0, 1]\nx.goal = (1, 1)",  # `x` as an agent name
    "agent g : gripper { friction 0.5 object cup }",
    "obstacle o = box (0, 0) .. (1, 1)\ncircle.goal = q",
    "distance(a, b) <= 1\ncw.goal = q",
]


@pytest.mark.parametrize("text", AGREEMENTS)
def test_matcher_and_lark_agree_on_keyword_corner_cases(matcher, text):
    assert matcher_accepts(matcher, text) == lark_parses(text)


# Glued keywords and numbers: both split `leftof` where no name fits and both reject
# `thenpass`; Lark's regex lexer splits `1e` into `1` and the name `e`, llguidance's greedy lexer
# does not. None of these is a valid mission, so constrained decoding loses nothing.
LEXER_QUIRKS = [
    ("agent a : uav { pass leftof b }", True, True),
    ("agent a : uav { pass left of bottom thenpass above upper }", False, False),
    ("agent a : uav { s 1e x }", False, True),
    ("agent a : uav { s 1ee 3 }", False, True),
]


@pytest.mark.parametrize(("text", "matcher_says", "lark_says"), LEXER_QUIRKS)
def test_known_lexer_quirks_stay_known(matcher, text, matcher_says, lark_says):
    assert matcher_accepts(matcher, text) == matcher_says
    assert lark_parses(text) == lark_says
    res = run_front_end(text)
    assert not res.ok


# ---------------------------------------------------------------------------------------------
# Agreement on generated strings

KEYWORDS = sorted(set(re.findall(r'"([a-z_]+)"', grammar_text())))
_piece = st.one_of(
    st.sampled_from(KEYWORDS),
    st.sampled_from(["a", "b", "p", "drone", "x1", "_", "e", "E5"]),
    st.sampled_from(["0", "-1", "2.5", "1e3", "1.", ".5", "+2", "1e400", "3E-2"]),
    st.sampled_from([*"()[]{},.=:*+-<>#", "..", "<=", ">="]),
    st.sampled_from([" ", "\n", "\t", "\r\n", "# c\n"]),
    st.characters(codec="utf-8"),
)
generated = st.builds(
    lambda parts, sep: sep.join(parts),
    st.lists(_piece, max_size=40),
    st.sampled_from(["", " ", " ", "\n"]),
)


@st.composite
def near_missions(draw):
    """A valid mission with a few tokens deleted, duplicated or replaced."""
    source = draw(st.sampled_from([c for c in CASES if c.valid])).source
    toks = re.findall(r"\w+|\.\.|<=|>=|#[^\n]*|\s+|.", source)
    for _ in range(draw(st.integers(0, 3))):
        i = draw(st.integers(0, len(toks) - 1))
        op = draw(st.sampled_from(["delete", "duplicate", "replace"]))
        if op == "delete":
            del toks[i]
        elif op == "duplicate":
            toks.insert(i, toks[i])
        else:
            toks[i] = draw(_piece)
    return "".join(toks)


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(generated, near_missions()))
def test_matcher_and_lark_agree_on_generated_strings(matcher, text):
    """What constrained decoding needs: everything the matcher lets through parses, and no valid
    mission is lost. (Lark also parses some invalid missions the matcher already refuses, such
    as a keyword used as a parameter key: `then (1, 2)`; the checker rejects those.)"""
    accepted, parsed = matcher_accepts(matcher, text), lark_parses(text)
    if accepted:
        assert parsed, text
    if parsed and not accepted:
        assert not run_front_end(text).ok, text

"""Parse mission text into the typed AST; turn Lark's errors into located, friendly diagnostics."""

from __future__ import annotations

import re
from functools import cache
from importlib import resources

from lark import Lark, Token, Tree
from lark.exceptions import (
    UnexpectedCharacters,
    UnexpectedInput,
    UnexpectedToken,
)

from m3pdsl.diagnostics import Diagnostic, MissionError, Span, line_index
from m3pdsl.grammar import ast

GRAMMAR_FILE = "m3p.lark"


@cache
def grammar_text() -> str:
    """The mission grammar exactly as Lark reads it."""
    return resources.files("m3pdsl.grammar").joinpath(GRAMMAR_FILE).read_text()


STATEMENT_KEYWORDS = (
    "workspace",
    "obstacle",
    "object",
    "agent",
    "point",
    "distance",
    "minimize",
    "maximize",
    "satisfy",
    "discretize",
    "solve",
)
# Where a name and a keyword could both stand, Lark's contextual lexer reads the keyword; these
# names can therefore never be written there (the checker rejects them as names, E208).
RESERVED_FOR_AGENTS_AND_POINTS = (*STATEMENT_KEYWORDS, "x")
RESERVED_FOR_OBSTACLES = ("of",)
_BLOCK_KEYWORDS = ("pass", "circle", "then", "times", "cw", "ccw")

_NAME_RE = "/[A-Za-z_][A-Za-z0-9_]*/"


def _excluding(words) -> str:
    return f"{_NAME_RE} & ~(" + " | ".join(f'"{w}"' for w in words) + ")"


# (rule as written in m3p.lark, the same rule for llguidance)
_LLGUIDANCE_RULES = (
    ('agent: "agent" NAME', 'agent: "agent" SNAME'),
    ('"point" NAME "=" vector', '"point" SNAME "=" vector'),
    ('"point" NAME "free"', '"point" SNAME "free"'),
    ('obstacle: "obstacle" NAME', 'obstacle: "obstacle" ONAME'),
    ("param: NAME value", "param: KEY value"),
    ('pass_style: "pass" side [of] NAME [times]', 'pass_style: "pass" side [of] ONAME [times]'),
    ('coupling: ref "=" operand', 'coupling: sref "=" operand\nsref: SNAME ["." NAME] -> ref'),
)


def llguidance_grammar() -> str:
    """The grammar for llguidance (vLLM's structured outputs).

    llguidance's lexer lets a name stand wherever a keyword may, where Lark's contextual lexer
    always takes the keyword; the names at those places exclude the keywords here, so that the
    decoder accepts what Lark parses. `allow_initial_skip` lets a mission open with a comment.
    """
    text = grammar_text()
    for lark_rule, guided in _LLGUIDANCE_RULES:
        if text.count(lark_rule) != 1:
            raise AssertionError(f"m3p.lark changed: cannot find `{lark_rule}` once")
        text = text.replace(lark_rule, guided)
    terminals = (
        f"KEY: {_excluding(_BLOCK_KEYWORDS)}\n"
        f"SNAME: {_excluding(RESERVED_FOR_AGENTS_AND_POINTS)}\n"
        f"ONAME: {_excluding(RESERVED_FOR_OBSTACLES)}\n"
    )
    return '%llguidance {"allow_initial_skip": true}\n' + text + terminals


def _span(meta) -> Span:
    if getattr(meta, "empty", True):
        return Span(1, 1, 1, 1, 0, 0)
    return Span(
        meta.line, meta.column, meta.end_line, meta.end_column, meta.start_pos, meta.end_pos
    )


def _tok_span(tok: Token) -> Span:
    return Span(tok.line, tok.column, tok.end_line, tok.end_column, tok.start_pos, tok.end_pos)


def _ident(tok: Token) -> ast.Ident:
    return ast.Ident(str(tok), _tok_span(tok))


def _keyword(children: list) -> ast.Ident:
    return _ident(children[0])


class _AstBuilder:
    """One method per grammar rule (or alias): `(meta, children) -> AST node`, called bottom-up."""

    def start(self, meta, children):
        return tuple(children)

    def number(self, meta, children):
        return ast.Num(float(children[0]), _tok_span(children[0]), str(children[0]))

    def vector(self, meta, children):
        return ast.Vec(tuple(children), _span(meta))

    def list(self, meta, children):
        return ast.ListVal(tuple(c for c in children if c is not None), _span(meta))

    def ref(self, meta, children):
        name, attr = children
        return ast.Ref(_ident(name), _ident(attr) if attr is not None else None, _span(meta))

    def interval(self, meta, children):
        return ast.Interval(children[0], children[1], _span(meta))

    def workspace(self, meta, children):
        return ast.Workspace(tuple(children), _span(meta))

    def box(self, meta, children):
        return ast.Box(children[0], children[1], _span(meta))

    def polygon(self, meta, children):
        return ast.Polygon(tuple(children), _span(meta))

    def obstacle(self, meta, children):
        return ast.ObstacleDecl(_ident(children[0]), children[1], _span(meta))

    def object(self, meta, children):
        return ast.ObjectDecl(_ident(children[0]), children[1], _span(meta))

    def modality(self, meta, children):
        return _keyword(children)

    side = direction = cmp = sense = sign = of = modality

    def times(self, meta, children):
        return children[0]

    def param(self, meta, children):
        return ast.Param(_ident(children[0]), children[1], _span(meta))

    def pass_style(self, meta, children):
        side, of, name, times = children
        return ast.PassStyle(side, _ident(name), times, of is not None, _span(meta))

    def circle_style(self, meta, children):
        name, times, direction = children
        return ast.CircleStyle(_ident(name), times, direction, _span(meta))

    def instruction(self, meta, children):
        return ast.Instruction(tuple(children), _span(meta))

    def agent(self, meta, children):
        name, modality, *items = children
        return ast.AgentDecl(_ident(name), modality, tuple(items), _span(meta))

    def fixed_point(self, meta, children):
        return ast.PointDecl(_ident(children[0]), children[1], _span(meta))

    def free_point(self, meta, children):
        return ast.PointDecl(_ident(children[0]), None, _span(meta))

    def coupling(self, meta, children):
        return ast.Coupling(children[0], children[1], _span(meta))

    def distance(self, meta, children):
        a, b, cmp, bound = children
        return ast.Distance(a, b, cmp.text, bound, _span(meta))

    def term(self, meta, children):
        weight, measure, *agents = children
        return ast.Term(1, weight, _ident(measure), tuple(_ident(a) for a in agents), _span(meta))

    def objective(self, meta, children):
        sense, first, *rest = children
        terms = [first]
        for sign, term in zip(rest[::2], rest[1::2], strict=True):
            terms.append(
                ast.Term(
                    -1 if sign.text == "-" else 1,
                    term.weight,
                    term.measure,
                    term.agents,
                    term.span,
                )
            )
        return ast.Objective(sense.text, tuple(terms), _span(meta))

    def satisfy(self, meta, children):
        return ast.Objective("satisfy", (), _span(meta))

    def discretize(self, meta, children):
        return ast.SettingsBlock("discretize", tuple(children), _span(meta))

    def solve(self, meta, children):
        return ast.SettingsBlock("solve", tuple(children), _span(meta))


_BUILDER = _AstBuilder()


def _build(tree: Tree):
    """Bottom-up dispatch on rule names: what Lark's Transformer does, at less than half the cost."""
    children = [_build(c) if isinstance(c, Tree) else c for c in tree.children]
    return getattr(_BUILDER, tree.data)(tree.meta, children)


@cache
def _lark() -> Lark:
    return Lark(
        grammar_text(),
        parser="lalr",
        lexer="contextual",
        propagate_positions=True,
        maybe_placeholders=True,
    )


_COMMENT = re.compile(r"#[^\n]*")


def _comments(source: str) -> tuple[ast.Comment, ...]:
    """`#` occurs nowhere but in comments, so a scan finds them all with their positions (one
    line index for all of them: linear in the source, however many comments it has)."""
    index = line_index(source)
    out = []
    for m in _COMMENT.finditer(source):
        line, col = index.line_col(m.start())
        out.append(ast.Comment(m.group(0), line, col))
    return tuple(out)


def parse(source: str, filename: str = "<mission>") -> ast.Mission:
    """Parse mission text. Raises MissionError with one located syntax diagnostic on bad input."""
    try:
        tree = _lark().parse(source)
    except UnexpectedInput as err:
        raise MissionError([syntax_diagnostic(err, source)], source, filename) from None
    statements = _build(tree)
    return ast.Mission(tuple(statements), _comments(source))


# ---------------------------------------------------------------------------------------------
# Syntax errors: parser states matched against labelled examples (Lark's match_examples), with a
# readable list of what was expected as the fallback.

_FRIENDLY = {
    "NAME": "a name",
    "NUMBER": "a number",
    "$END": "the end of the mission",
}

# (message, hint, examples that fail in the same parser state)
_EXAMPLES: list[tuple[str, str, list[str]]] = [
    (
        "a box needs `..` between its two corners",
        "write `box (x0, y0) .. (x1, y1)`: lower corner, `..`, upper corner",
        ["obstacle a = box (0, 0) (1, 1)", "obstacle a = box (0, 0), (1, 1)"],
    ),
    (
        "unknown shape",
        "a shape is `box (x0, y0) .. (x1, y1)` or `polygon [(x, y), (x, y), (x, y)]`",
        ["obstacle a = circle", "obstacle a = (0, 0)", "object a = rect (0,0)"],
    ),
    (
        "a declaration needs `=` before its shape",
        "write `obstacle NAME = box (x0, y0) .. (x1, y1)`",
        ["obstacle a box (0, 0) .. (1, 1)", "object a polygon [(0,0)]"],
    ),
    (
        "coordinates must be separated by commas",
        "write a point as `(x, y)` (or `(x, y, z)` in 3D)",
        ["workspace [0, 1] x [0, 1] point p = (0 0)", "obstacle a = box (0 0"],
    ),
    (
        "unknown modality",
        "an agent is one of `uav`, `arm`, `biped`, `fingers`, `gripper`: `agent NAME : uav { ... }`",
        ["agent a : drone { }", "agent a : robot"],
    ),
    (
        "an agent needs `: MODALITY` after its name",
        "write `agent NAME : uav { ... }`",
        ["agent a uav { }", "agent a { }"],
    ),
    (
        "an agent's parameters go inside `{ ... }`",
        "write `agent NAME : uav { start (x, y) goal (x, y) }`",
        ["agent a : uav start (0, 0)"],
    ),
    (
        "the agent block is not closed",
        "add `}` after the agent's last parameter",
        [
            "agent a : uav {",
            "agent a : uav { start (0, 0)",
            "agent a : uav { segments 3",
            "agent a : arm { links [1]",
            "agent a : uav { goal p",
            "agent a : uav { goal d.goal",
            "agent a : uav { pass left of b",
            "agent a : uav { pass left of b times 2",
            "agent a : uav { circle b ccw",
            "agent a : uav { start (0, 0) obstacle b = box (0, 0) .. (1, 1)",
            "agent a : uav { start (0, 0) agent b : uav { }",
        ],
    ),
    (
        "a workspace is a product of intervals",
        "write `workspace [-3, 3] x [-3, 3]` (add `x [z0, z1]` for 3D)",
        ["workspace (0, 0)", "workspace [0, 1] x", "workspace [0, 1] [0, 1]", "workspace 3"],
    ),
    (
        "`pass` needs a side and an obstacle",
        "write `pass left of NAME` (sides: left, right, above, below, front, back)",
        [
            "agent a : uav { pass lower }",
            "agent a : uav { pass of lower }",
            "agent a : uav { pass }",
        ],
    ),
    (
        "`times` needs a count",
        "write `times 2`",
        ["agent a : uav { pass left of b times }", "agent a : uav { circle b times ccw }"],
    ),
    (
        "a point is fixed `= (x, y)` or `free`",
        "write `point NAME = (x, y)` or `point NAME free`",
        ["point p (0, 0)", "point p", "point p = q"],
    ),
    (
        "an objective term names its agents in parentheses",
        "write e.g. `minimize smoothness(drone)` or `minimize 2 * length(a, b)`",
        ["minimize smoothness", "minimize smoothness drone"],
    ),
    (
        "a weight needs `*`",
        "write e.g. `minimize 0.5 * smoothness(drone)`",
        ["maximize 2 robustness(h)", "minimize 0.5 smoothness(d) + 2 length(d)"],
    ),
    (
        "a term cannot start with `-`",
        "write a negative weight as `-1 * robustness(hand)`, or swap `minimize` and `maximize`",
        ["minimize -robustness(h)", "maximize - smoothness(d)"],
    ),
    (
        "objective terms are joined by `+` or `-`",
        "write e.g. `minimize smoothness(a) + smoothness(b)` (or list agents: `smoothness(a, b)`)",
        ["minimize smoothness(a), smoothness(b)"],
    ),
    (
        "a parameter is written `key value`, without `:` or `=`",
        "write e.g. `start (0, 0)` inside the agent block",
        [
            "agent a : uav { start: (0, 0) }",
            "agent a : uav { start = (0, 0) }",
            "agent a : uav { goal (1, 1) start: (0, 0) }",
        ],
    ),
    (
        "a coupling needs `=` between two quantities",
        "write e.g. `drone.goal = handoff` or `arm.base = drone.goal`",
        ["drone.goal handoff", "drone.goal"],
    ),
    (
        "a distance bound compares with `<=` or `>=`",
        "write `distance(a.goal, b.goal) <= 1.5`",
        ["distance(a.goal, b.goal) = 1", "distance(a.goal, b.goal) 1", "distance(a.goal) <= 1"],
    ),
]


def _expected_text(expected: set[str]) -> str:
    parser = _lark()
    names = []
    for t in sorted(expected):
        if t in _FRIENDLY:
            names.append(_FRIENDLY[t])
            continue
        try:
            term = parser.get_terminal(t)
            names.append(f"`{term.pattern.value}`" if term.pattern.type == "str" else t.lower())
        except KeyError:
            names.append(t.lower())
    if len(names) > 8:
        names = [*names[:8], "..."]
    return ", ".join(names)


def _token_text(tok: Token) -> str:
    if tok.type == "$END":
        return "the end of the mission"
    return f"`{tok}`"


def _state_id(err: UnexpectedInput) -> int | None:
    state = getattr(err, "state", None)
    return getattr(state, "position", state if isinstance(state, int) else None)


def _token_type(err: UnexpectedInput) -> str:
    tok = getattr(err, "token", None)
    return tok.type if tok is not None else "<character>"


@cache
def _example_table() -> dict[tuple[int, str], int]:
    """LALR state (and offending token type) of each labelled example -> its label.

    Matching on the state alone, not the whole stack as Lark's `match_examples` does, lets one
    example stand for the same mistake wherever it occurs (first item of a block or tenth).
    """
    table: dict[tuple[int, str], int] = {}
    for label, (_, _, examples) in enumerate(_EXAMPLES):
        for text in examples:
            try:
                _lark().parse(text)
            except UnexpectedInput as err:
                state = _state_id(err)
                if state is None:
                    continue
                table.setdefault((state, _token_type(err)), label)
            else:
                raise AssertionError(f"syntax example parses: {text!r}")
    return table


def _label(err: UnexpectedInput) -> int | None:
    return _example_table().get((_state_id(err), _token_type(err)))


def _accepts_before(source: str, pos: int) -> set[str]:
    """Terminals the parser would take at `pos`, by replaying the text before it."""
    try:
        ip = _lark().parse_interactive(source[:pos])
        ip.exhaust_lexer()
        return set(ip.accepts())
    except UnexpectedInput:
        return set()


_STATEMENT_BEFORE = re.compile(
    r"\b(agent|obstacle|object|point|distance|minimize|maximize|satisfy|discretize|solve|workspace)"
    r"\b\s+[A-Za-z_][A-Za-z0-9_]*\s*$"
)

_DIRECTION_WORDS = {
    "clockwise",
    "counterclockwise",
    "anticlockwise",
    "counter_clockwise",
    "anti_clockwise",
}


def _recent_names(source: str, pos: int, n: int = 3) -> list[str]:
    return re.findall(r"[A-Za-z_][A-Za-z0-9_]*", source[max(0, pos - 80) : pos])[-n:]


def syntax_diagnostic(err: UnexpectedInput, source: str) -> Diagnostic:
    """One diagnostic for a Lark error: where it stopped, what it found, what would fit there."""
    label = _label(err)
    if isinstance(err, UnexpectedCharacters):
        pos = err.pos_in_stream or 0
        expected = _accepts_before(source, pos)
    else:
        pos = getattr(getattr(err, "token", None), "start_pos", None) or len(source)
        expected = set(getattr(err, "accepts", None) or getattr(err, "expected", None) or ())
    expected.discard("$END") if expected != {"$END"} else None
    fallback_hint = f"expected {_expected_text(expected)}" if expected else None

    if isinstance(err, UnexpectedCharacters):
        bad = source[pos] if pos < len(source) else "?"
        code, message = "E101", f"unexpected character `{bad}`"
        span = Span(err.line, err.column, err.line, err.column + 1, pos, pos + 1)
        if label is None:
            hint = "this character is not part of the mission language (comments start with `#`)"
            return Diagnostic(
                code, message, span, f"{hint}; {fallback_hint}" if fallback_hint else hint
            )
    elif isinstance(err, UnexpectedToken) and err.token.type != "$END":
        code, message = "E102", f"unexpected {_token_text(err.token)}"
        span = _tok_span(err.token)
    else:
        code, message, span = "E103", "the mission ends too early", _end_span(source)

    if any(w.lower() in _DIRECTION_WORDS for w in _recent_names(source, pos)):
        return Diagnostic(
            code,
            f"{message}: a circling direction is `cw` or `ccw`",
            span,
            "write e.g. `circle pole times 2 ccw`",
        )
    if label is not None:
        title, hint, _ = _EXAMPLES[label]
        keyword = _STATEMENT_BEFORE.search(source[:pos])
        if keyword is not None and "not closed" in title:
            # inside a block a statement keyword reads as a parameter key: point at it instead
            k = keyword.start(1)
            line, col = line_index(source).line_col(k)
            span = Span(line, col, line, col + len(keyword.group(1)), k, k + len(keyword.group(1)))
            return Diagnostic(code, f"{title} before this `{keyword.group(1)}`", span, hint)
        return Diagnostic(
            code, f"{message}: {title}", span, f"{hint}; {fallback_hint}" if fallback_hint else hint
        )
    return Diagnostic(code, message, span, fallback_hint)


def _end_span(source: str) -> Span:
    stripped = source.rstrip()
    line = stripped.count("\n") + 1
    col = len(stripped) - (stripped.rfind("\n") + 1) + 1
    return Span(line, col, line, col + 1, len(stripped), len(stripped) + 1)

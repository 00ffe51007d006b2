"""Property tests of the front end: it never raises, its diagnostics are well formed, and the
printers round-trip (text -> AST -> canonical text, IR -> text -> IR, IR -> JSON -> IR).

Inputs are random token soup and unicode, mutations of the valid missions of the corpus, the
corpus itself with comments sprinkled in, and valid IR missions built from scratch.
"""

from __future__ import annotations

import re
from collections import Counter

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from missions_corpus import valid_cases

from m3pdsl.compiler import catalog, run_front_end
from m3pdsl.compiler.printer import mission_to_text
from m3pdsl.grammar.parser import grammar_text, parse
from m3pdsl.grammar.printer import format_mission
from m3pdsl.ir import models as ir

VALID = valid_cases()
VALID_IDS = [c.path.stem for c in VALID]

FAST = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
SLOW = settings(FAST, max_examples=60)

# ---------------------------------------------------------------------------------------------
# Helpers

KEYWORDS = sorted(set(re.findall(r'"([a-z_]+)"', grammar_text())))
PUNCT = [*"()[]{},.=:*+-<>#", "..", "<=", ">="]
SPACE = [" ", "  ", "\n", "\t", "\r\n", "\n\n", "\n# a comment\n"]
SPECIAL_NUMBERS = ["0", "-0", "0.0", "-1", "1e308", "-1e308", "1e400", "-1e400", "1e-320", ".5"]
SPECIAL_NUMBERS += ["1.", "+3", "12", "2.5e-3", "4", "99999999999999999999"]

# A lexer close to the grammar's, used only to pick mutation points; whitespace and comments
# are tokens too so that joining the tokens gives the text back.
_TOKEN = re.compile(
    r"[A-Za-z_][A-Za-z0-9_]*"
    r"|[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
    r"|\.\.|<=|>=|#[^\n]*|\s+|."
)
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_DECLARED = re.compile(r"\b(?:obstacle|object|agent|point)\s+([A-Za-z_][A-Za-z0-9_]*)")
_COMMENT = re.compile(r"#[^\n]*")
_CODE = re.compile(r"[EW]\d{3}")
_ERROR_CODE = re.compile(r"E\d{3}")


def tokens(text: str) -> list[str]:
    out = _TOKEN.findall(text)
    assert "".join(out) == text
    return out


def comments(text: str) -> Counter:
    """`#` occurs only in comments, so this is every comment with its text."""
    return Counter(m.group(0) for m in _COMMENT.finditer(text))


def checked(source: str):
    """run_front_end, which must not raise; its diagnostics must be well formed."""
    res = run_front_end(source)
    lines = source.split("\n")
    for d in res.diagnostics:
        assert _CODE.fullmatch(d.code), d
        assert d.message and d.message.strip(), d
        if d.is_error:
            assert _ERROR_CODE.fullmatch(d.code), d
        if d.span is not None:
            sp = d.span
            assert 1 <= sp.line <= len(lines), (d, len(lines))
            assert sp.column >= 1, d
            assert sp.line <= sp.end_line <= len(lines), (d, len(lines))
    if res.mission is not None:
        assert res.tree is not None
    if res.ok:
        assert not [d for d in res.diagnostics if d.is_error]
    return res


# ---------------------------------------------------------------------------------------------
# 1. Random text never makes the front end raise.

names = st.one_of(
    st.sampled_from(["a", "b", "p", "drone", "arm", "cup", "meet", "lower", "x", "_", "A1"]),
    st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,8}", fullmatch=True),
)
numbers = st.one_of(
    st.sampled_from(SPECIAL_NUMBERS),
    st.integers(-(10**6), 10**6).map(str),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
)
soup_token = st.one_of(
    st.sampled_from(KEYWORDS),
    names,
    numbers,
    st.sampled_from(PUNCT),
    st.sampled_from(SPACE),
    st.characters(),
)
soup = st.builds(
    lambda toks, sep: sep.join(toks),
    st.lists(soup_token, max_size=60),
    st.sampled_from(["", " ", "\n"]),
)


@FAST
@given(soup)
@example("point p = (0, 0)")
@example("workspace [1, 0] x [0, 1]\nagent d : uav { start (0, 0) goal (1, 1) }")
@example("workspace [0, 1] x [0, 1] x [0 1]")
def test_front_end_never_raises_on_token_soup(text):
    checked(text)


@settings(FAST, max_examples=100)
@given(st.text(max_size=300))
def test_front_end_never_raises_on_unicode(text):
    checked(text)


# ---------------------------------------------------------------------------------------------
# 2. Mutated valid missions.


@st.composite
def mutated_missions(draw):
    source = draw(st.sampled_from(VALID)).source
    toks = tokens(source)
    declared = sorted(set(_DECLARED.findall(source)))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(
            st.sampled_from(
                [
                    "delete",
                    "duplicate",
                    "swap",
                    "char_delete",
                    "char_duplicate",
                    "char_swap",
                    "number",
                    "name",
                    "insert",
                ]
            )
        )
        if not toks:
            break
        i = draw(st.integers(0, len(toks) - 1))
        if op == "delete":
            del toks[i]
        elif op == "duplicate":
            toks.insert(i, toks[i])
        elif op == "swap":
            j = draw(st.integers(0, len(toks) - 1))
            toks[i], toks[j] = toks[j], toks[i]
        elif op.startswith("char_"):
            text = "".join(toks)
            if not text:
                break
            k = draw(st.integers(0, len(text) - 1))
            if op == "char_delete":
                text = text[:k] + text[k + 1 :]
            elif op == "char_duplicate":
                text = text[:k] + text[k] + text[k:]
            elif k + 1 < len(text):
                text = text[:k] + text[k + 1] + text[k] + text[k + 2 :]
            toks = tokens(text)
        elif op == "number":
            where = [k for k, t in enumerate(toks) if _NUMBER.fullmatch(t)]
            if where:
                toks[draw(st.sampled_from(where))] = draw(numbers)
        elif op == "name":
            where = [k for k, t in enumerate(toks) if _NAME.fullmatch(t)]
            if where:
                toks[draw(st.sampled_from(where))] = draw(
                    st.sampled_from(declared + KEYWORDS) if declared else st.sampled_from(KEYWORDS)
                )
        else:
            toks.insert(i, draw(soup_token))
    return "".join(toks)


@settings(FAST, max_examples=200)
@given(mutated_missions())
def test_front_end_never_raises_on_mutated_missions(text):
    checked(text)


# ---------------------------------------------------------------------------------------------
# 3. fmt round-trip on the corpus: same IR, idempotent, comments kept.


def assert_fmt_round_trip(source: str) -> None:
    before = checked(source)
    assert before.ok, [(d.code, d.span, d.message) for d in before.diagnostics if d.is_error]
    formatted = format_mission(parse(source))
    after = checked(formatted)
    assert after.ok, (
        formatted,
        [(d.code, d.span, d.message) for d in after.diagnostics if d.is_error],
    )
    assert after.mission == before.mission, formatted
    assert format_mission(parse(formatted)) == formatted
    assert comments(formatted) == comments(source), formatted


@pytest.mark.parametrize("case", VALID, ids=VALID_IDS)
def test_fmt_round_trip(case):
    assert_fmt_round_trip(case.source)


@st.composite
def commented_missions(draw):
    """A valid mission with comments put between tokens: comments are whitespace to the parser."""
    toks = tokens(draw(st.sampled_from(VALID)).source)
    # Only between two tokens, never right after a comment (it would become part of it).
    spots = [k for k in range(len(toks) + 1) if k == 0 or not toks[k - 1].startswith("#")]
    chosen = draw(st.lists(st.sampled_from(spots), max_size=6, unique=True))
    for n, k in enumerate(sorted(chosen, reverse=True)):
        own_line = draw(st.booleans())
        text = f"# note {n}" + draw(st.sampled_from(["", " with text", "  # nested #"]))
        toks.insert(k, ("\n" if own_line else " ") + text + "\n")
    return "".join(toks)


@SLOW
@given(commented_missions())
def test_fmt_round_trip_keeps_sprinkled_comments(source):
    assert_fmt_round_trip(source)


# ---------------------------------------------------------------------------------------------
# 4. IR round-trip on the corpus.


def assert_ir_round_trip(mission: ir.Mission) -> str:
    text = mission_to_text(mission)
    res = checked(text)
    assert res.ok, (text, [(d.code, d.span, d.message) for d in res.diagnostics if d.is_error])
    assert res.mission == mission, text
    assert ir.Mission.model_validate_json(mission.model_dump_json()) == mission
    return text


@pytest.mark.parametrize("case", VALID, ids=VALID_IDS)
def test_ir_round_trip(case):
    res = checked(case.source)
    assert res.ok
    assert_ir_round_trip(res.mission)
    assert ir.Mission.model_validate_json(res.mission.model_dump_json()) == res.mission


@st.composite
def shuffled_params(draw):
    """A valid mission with the parameter lines of each agent block in another order."""
    lines = draw(st.sampled_from(VALID)).source.split("\n")
    out, k = [], 0
    while k < len(lines):
        out.append(lines[k])
        if re.match(r"\s*agent\b.*\{\s*$", lines[k]):
            end = next(j for j in range(k + 1, len(lines)) if lines[j].strip() == "}")
            body = lines[k + 1 : end]
            slots = [
                i
                for i, line in enumerate(body)
                if line.strip() and not re.match(r"\s*(pass|circle|#)", line)
            ]
            order = draw(st.permutations(slots))
            shuffled = list(body)
            for i, j in zip(slots, order, strict=True):
                shuffled[i] = body[j]
            out.extend(shuffled)
            k = end
            out.append(lines[k])
        k += 1
    return "\n".join(out)


@SLOW
@given(shuffled_params())
def test_parameter_order_does_not_matter(source):
    """Parameters are named, so their order inside an agent block changes nothing."""
    res = checked(source)
    assert res.ok, (source, [(d.code, d.span, d.message) for d in res.diagnostics if d.is_error])
    original = next(c for c in VALID if _same_statements(c.source, source))
    assert res.mission == checked(original.source).mission


def _same_statements(a: str, b: str) -> bool:
    return sorted(a.split("\n")) == sorted(b.split("\n"))


# ---------------------------------------------------------------------------------------------
# 5. Valid IR missions built from scratch.

NAME_POOL = [
    "a",
    "b",
    "c",
    "drone",
    "uav1",
    "pole",
    "wall",
    # keywords are reserved only where the grammar takes them (`x` and the statement keywords
    # cannot name agents or points, `of` cannot name an obstacle: E208)
    "left",
    "right",
    "above",
    "times",
    "then",
    "box",
    "free",
    "cw",
    "circle",
    "pass",
    "uav",
    "arm",
]
UAV_MEASURES = ["smoothness", "smoothness_l1", "length", "length_l1"]
coordinate = st.integers(-28, 28).map(lambda k: k / 10)
weights = st.one_of(
    st.integers(1, 20).map(float),
    st.floats(min_value=1e-3, max_value=1e3, allow_nan=False, allow_infinity=False),
)


def _inside(p, box: ir.Box, margin: float = 0.05) -> bool:
    return all(
        lo - margin <= x <= hi + margin for x, lo, hi in zip(p, box.lower, box.upper, strict=True)
    )


@st.composite
def valid_ir_missions(draw) -> ir.Mission:
    dim = draw(st.sampled_from([2, 2, 2, 3]))
    half = draw(st.sampled_from([3.0, 4.0, 10.0]))
    workspace = ir.Workspace(lower=[-half] * dim, upper=[half] * dim)

    n_obstacles = draw(st.integers(0, 4))
    n_agents = draw(st.integers(1, 3))
    with_point = draw(st.booleans())
    pool = draw(st.permutations(NAME_POOL))
    obstacle_names = pool[:n_obstacles]
    agent_names = pool[n_obstacles : n_obstacles + n_agents]
    point_name = pool[n_obstacles + n_agents]

    obstacles = []
    for name in obstacle_names:
        lower = [draw(coordinate) for _ in range(dim)]
        size = [draw(st.integers(2, 15)) / 10 for _ in range(dim)]
        upper = [min(lo + s, half) for lo, s in zip(lower, size, strict=True)]
        obstacles.append(ir.Obstacle(name=name, shape=ir.Box(lower=lower, upper=upper)))

    grid = [k / 2 for k in range(int(-2 * half) + 1, int(2 * half))]
    free_cells = [
        p for p in _grid_points(grid, dim) if not any(_inside(p, o.shape) for o in obstacles)
    ]
    sides = list(catalog.SIDES_2D if dim == 2 else catalog.SIDES_3D)

    agents, couplings = [], []
    goal_shared = [draw(st.booleans()) for _ in agent_names] if with_point else []
    if with_point and not any(goal_shared):
        goal_shared[0] = True
    for k, name in enumerate(agent_names):
        start, goal = draw(
            st.lists(st.sampled_from(free_cells), min_size=2, max_size=2, unique=True)
        )
        goal_value: list[float] | ir.Ref | None = list(goal)
        if with_point and goal_shared[k]:
            if draw(st.booleans()):
                goal_value = ir.Ref(name=point_name)
            else:
                goal_value = None
                couplings.append(
                    ir.Coupling(lhs=ir.Ref(name=name, quantity="goal"), rhs=ir.Ref(name=point_name))
                )
        instructions = []
        used: set[tuple] = set()
        for _ in range(draw(st.integers(0, 2)) if obstacles else 0):
            sequence = []
            for _ in range(draw(st.integers(1, 2))):
                obstacle = draw(st.sampled_from(obstacles)).name
                if draw(st.booleans()):
                    side = draw(st.sampled_from(sides))
                    key = ("pass", obstacle, side)
                    style = ir.Style(
                        kind="pass", obstacle=obstacle, side=side, times=draw(st.integers(1, 3))
                    )
                else:
                    key = ("circle", obstacle)
                    style = ir.Style(
                        kind="circle",
                        obstacle=obstacle,
                        times=draw(st.integers(1, 3)),
                        direction=draw(st.sampled_from([None, "cw", "ccw"])),
                    )
                if key not in used:
                    used.add(key)
                    sequence.append(style)
            if sequence:
                instructions.append(ir.Instruction(sequence=sequence))
        agents.append(
            ir.UavAgent(
                name=name,
                start=list(start),
                goal=goal_value,
                segments=draw(st.one_of(st.none(), st.integers(1, 40))),
                instructions=instructions,
            )
        )

    points = [ir.SharedPoint(name=point_name)] if with_point else []
    distances = []
    if with_point and draw(st.booleans()):
        distances.append(
            ir.DistanceBound(
                a=ir.Ref(name=point_name),
                b=[draw(coordinate) for _ in range(dim)],
                sense=draw(st.sampled_from(["<=", ">="])),
                bound=draw(st.integers(0, 30)) / 10,
            )
        )

    objective = None
    kind = draw(st.sampled_from(["none", "satisfy", "minimize", "maximize"]))
    if kind == "satisfy":
        objective = ir.Objective(sense="satisfy")
    elif kind != "none":
        sign = 1 if kind == "minimize" else -1  # maximize(-w * measure) minimizes it
        terms = [
            ir.Term(
                weight=sign * draw(weights),
                measure=draw(st.sampled_from(UAV_MEASURES)),
                agents=draw(
                    st.lists(st.sampled_from(agent_names), min_size=1, max_size=2, unique=True)
                ),
            )
            for _ in range(draw(st.integers(1, 3)))
        ]
        objective = ir.Objective(sense=kind, terms=terms)

    discretization = None
    if draw(st.booleans()):
        discretization = ir.Discretization(
            regions=draw(st.one_of(st.none(), st.integers(1, 30))),
            side_width=draw(st.one_of(st.none(), st.integers(1, 9).map(lambda k: k / 10))),
            membership=draw(st.sampled_from([None, "bigm", "hull"])),
        )
    solve = None
    if draw(st.booleans()):
        solve = ir.SolveSettings(
            backend=draw(st.sampled_from([None, "cvxpy", "pyomo"])),
            solver=draw(st.sampled_from([None, "highs", "scip"])),
            time_limit=draw(st.one_of(st.none(), st.integers(1, 600).map(float))),
            threads=draw(st.one_of(st.none(), st.integers(1, 8))),
        )

    return ir.Mission(
        workspace=workspace,
        obstacles=obstacles,
        agents=agents,
        points=points,
        couplings=couplings,
        distances=distances,
        objective=objective,
        discretization=discretization,
        solve=solve,
    )


def _grid_points(grid, dim):
    if dim == 2:
        return [(x, y) for x in grid[::2] for y in grid[1::2]]
    return [(x, y, z) for x in grid[::3] for y in grid[1::3] for z in grid[2::3]]


@settings(FAST, max_examples=120)
@given(valid_ir_missions())
def test_generated_missions_check_and_round_trip(mission):
    text = assert_ir_round_trip(mission)
    # mission_to_text prints the canonical form: fmt leaves it alone.
    assert format_mission(parse(text)) == text


# ---------------------------------------------------------------------------------------------
# 6. Regressions found by the properties above (exact inputs).


@pytest.mark.parametrize(
    "source",
    [
        # no workspace, or a broken one, and a fixed point: the workspace bounds stay 3D
        "point p = (0, 0)",
        "agent d : uav { start (0, 0) goal (1, 1) }",
        "workspace [1, 0] x [0, 1]\nagent d : uav { start (0, 0) goal (1, 1) }",
        "workspace [0, 1e400] x [0, 1]\npoint p = (0, 0)",
        "workspace [0, 1] x [0, 1] x [0, 1] x [0, 1]\nd.start = (0, 0)",
        "obstacle a = box (0, 0) .. (1, 1)",
        "workspace [1, 0] x [0, 1]\nobstacle a = box (0, 0) .. (1, 1)",
        "object o = polygon [(0, 0), (1, 0), (0, 1)]",
        # Lark's match_examples crashes when an example stops in the same state
        "workspace [0, 1] x [0, 1] x [0 1]",
        "workspace [0, 1] x [0,0 2]",
    ],
)
def test_front_end_regressions_never_raise(source):
    checked(source)


@pytest.mark.parametrize(
    "source",
    [
        # `object` after a parameter whose value is a number, a point or a name: LALR merges
        # the state after a value inside an agent block with the one at top level, so the
        # contextual lexer takes `object` for the statement keyword.
        "workspace [-3, 3] x [-3, 3]\n"
        "object cup = polygon [(1.6, 1.6), (2.2, 1.6), (2.2, 2.2), (1.6, 2.2)]\n"
        "agent hand : fingers {\n  count 2\n  friction 0.6\n  object cup\n}\n",
        "workspace [-3, 3] x [-3, 3]\n"
        "object cup = polygon [(1.6, 1.6), (2.2, 1.6), (2.2, 2.2), (1.6, 2.2)]\n"
        "agent grip : gripper {\n  base (1, 1)\n  object cup\n  links [0.6, 0.5]\n"
        "  friction 0.5\n}\n",
        # the same merge the other way: `circle` / `pass` as an agent name at top level
        "workspace [-3, 3] x [-3, 3]\npoint p free\n"
        "agent a : uav { start (-2, -2) }\nagent circle : uav { start (2, 2) }\n"
        "a.goal = p\ncircle.goal = p\n",
        "workspace [-3, 3] x [-3, 3]\nagent pass : uav { start (2, 2) }\n"
        "obstacle o = box (-1, -1) .. (1, 1)\npass.goal = (-2, -2)\n",
    ],
)
def test_valid_text_checks(source):
    res = checked(source)
    assert res.ok, [(d.code, d.span, d.message) for d in res.diagnostics if d.is_error]


def test_fmt_keeps_of_before_an_obstacle_named_of():
    # `of` cannot name an obstacle (E208), but fmt works on any parsed text and must not break it
    source = (
        "workspace [-3, 3] x [-3, 3]\n"
        "obstacle of = box (-1, -1) .. (1, 1)\n"
        "agent d : uav { start (-2, -2) goal (2, 2) pass above of of }\n"
    )
    formatted = format_mission(parse(source))
    assert "pass above of of" in formatted
    assert format_mission(parse(formatted)) == formatted
    assert {d.code for d in checked(formatted).diagnostics} == {"E208"}


def test_ir_rejects_names_that_cannot_be_written():
    with pytest.raises(ValueError, match="keyword"):
        ir.Mission(
            workspace=ir.Workspace(lower=[-3, -3], upper=[3, 3]),
            agents=[ir.UavAgent(name="point", start=[-2, -2])],
            points=[ir.SharedPoint(name="p")],
            couplings=[
                ir.Coupling(lhs=ir.Ref(name="point", quantity="goal"), rhs=ir.Ref(name="p"))
            ],
        )
    with pytest.raises(ValueError, match="name"):
        ir.Obstacle(name="2bad", shape=ir.Box(lower=[0, 0], upper=[1, 1]))

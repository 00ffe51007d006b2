"""Every value is checked at the front end (E3xx at its line and column), IR JSON goes through the
same checks (a diagnostic at its JSON path), and a solver with no usable point gives a status.

The cases are the ones that reached the solver or crashed (issue 31): each must end in a
diagnostic, never a traceback, a MemoryError, an abort or a hang.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from m3pdsl.backends import Status, solve
from m3pdsl.compiler import catalog, run_front_end
from m3pdsl.compiler.frontend import run_front_end_ir
from m3pdsl.compiler.printer import mission_to_text
from m3pdsl.diagnostics import CODES, render_all, to_json_obj
from m3pdsl.grammar.parser import grammar_text
from m3pdsl.ir import models as ir
from m3pdsl.model import FlatModel

MISSIONS = Path(__file__).parents[1] / "missions"
UAV = (MISSIONS / "uav_left_top.m3p").read_text()
FINGERS = (MISSIONS / "fingers_pentagon.m3p").read_text()
ARM = (MISSIONS / "ik_two_obstacles.m3p").read_text()
WALK = (MISSIONS / "footstep_corner.m3p").read_text()


def _with(source: str, old: str, new: str) -> str:
    assert source.count(old) == 1, old
    return source.replace(old, new)


def _settings(block: str) -> str:
    return UAV + block + "\n"


def _obstacles(n: int) -> str:
    lines = ["workspace [0, 101] x [0, 101]"]
    for i in range(n):
        x, y = i % 100 + 1, i // 100 + 1
        lines.append(f"obstacle o{i} = box ({x}.2, {y}.2) .. ({x}.6, {y}.6)")
    lines.append("agent d : uav { start (0.5, 0.5) goal (100.9, 100.9) }")
    return "\n".join(lines) + "\n"


def _polygons(n: int) -> str:
    lines = ["workspace [0, 101] x [0, 101]"]
    for i in range(n):
        x, y = i % 100 + 1, i // 100 + 1
        lines.append(f"obstacle o{i} = polygon [({x}.2, {y}.2), ({x}.6, {y}.2), ({x}.4, {y}.6)]")
    lines.append("agent d : uav { start (0.5, 0.5) goal (100.9, 100.9) }")
    return "\n".join(lines) + "\n"


# (mission text, code, the text the diagnostic must point at)
CASES = {
    "big_m 1e300": (_settings("discretize { big_m 1e300 }"), "E306", "1e300"),
    "friction 1e308": (_with(FINGERS, "friction 1\n", "friction 1e308\n"), "E306", "1e308"),
    "seed 99999999999": (_settings("discretize { seed 99999999999 }"), "E306", "99999999999"),
    "side_width 1e-9": (_settings("discretize { side_width 1e-9 }"), "E307", "1e-9"),
    "segments 100000": (
        _with(UAV, "  goal (-0.4, 2)\n", "  goal (-0.4, 2)\n  segments 100000\n"),
        "E308",
        "100000",
    ),
    "facets 1000000": (_with(ARM, "samples 10", "facets 1000000"), "E306", "1000000"),
    "samples 1e8": (_with(ARM, "samples 10", "samples 1e8"), "E308", "1e8"),
    "steps 1000000": (_with(WALK, "steps 20", "steps 1000000"), "E308", "1000000"),
    "resolution 1e-7": (_with(FINGERS, "resolution 0.1", "resolution 1e-7"), "E307", "1e-7"),
    "resolution 4e-4 (too many contacts)": (
        _with(FINGERS, "resolution 0.1", "resolution 0.0004"),
        "E308",
        "0.0004",
    ),
    "regions 100000": (_settings("discretize { regions 100000 }"), "E306", "100000"),
    "segments 1e308": (
        _with(UAV, "  goal (-0.4, 2)\n", "  goal (-0.4, 2)\n  segments 1e308\n"),
        "E306",
        "1e308",
    ),
    "times 1000000": (
        _with(UAV, "then pass above upper", "then pass above upper times 1000000"),
        "E306",
        "1000000",
    ),
    "time_limit 1e300": (_settings("solve { time_limit 1e300 }"), "E306", "1e300"),
    "threads 1e9": (_settings("solve { threads 1000000000 }"), "E306", "1000000000"),
    "gap 1e308": (_settings("solve { gap 1e308 }"), "E306", "1e308"),
    "weight 1e300": (
        _with(UAV, "minimize smoothness", "minimize 1e300 * smoothness"),
        "E306",
        "1e300",
    ),
    "step_length 1e-6": (
        _with(WALK, "step_length 1.5", "step_length 1e-6"),
        "E307",
        "1e-6",
    ),
    "link 1e300": (_with(ARM, "links [0.9,", "links [1e300,"), "E309", "1e300"),
    "vertex 1e+308": (
        _with(FINGERS, "(-0.3, 0.9)", "(1e+308, 0.9)"),
        "E309",
        "1e+308",
    ),
    "workspace 1e308": (_with(UAV, "[-3, 3] x", "[-1e308, 3] x"), "E309", "-1e308"),
    "workspace 1e-9 wide": (_with(UAV, "[-3, 3] x", "[0, 1e-9] x"), "E307", "[0, 1e-9]"),
    "start 1e300": (_with(UAV, "start (1.8, 0.3)", "start (1e300, 0.3)"), "E309", "1e300"),
    "distance 1e300": (
        _with(UAV, "minimize", "distance(drone.start, drone.goal) <= 1e300\nminimize"),
        "E309",
        "1e300",
    ),
    # 10,000 obstacles are more tokens than the parser takes; 1,001 are over the obstacle count
    "10000 obstacles": (_obstacles(10_000), "E310", "67.6)\nobstacle o6666 "),
    "1001 obstacles": (_obstacles(1001), "E308", "obstacle o1000 ="),
    # IRIS grows each of 804 regions against all 400: minutes of work, past any time limit
    "400 polygon obstacles": (_polygons(400), "E308", "o0 ="),
}


def _position(source: str, needle: str) -> tuple[int, int]:
    k = source.index(needle)
    line = source.count("\n", 0, k) + 1
    return line, k - (source.rfind("\n", 0, k) + 1) + 1


def _no_numpy_trouble():
    """Numpy warnings (overflow, invalid) raise: the front end must not reach them."""
    stack = warnings.catch_warnings()
    stack.__enter__()
    warnings.simplefilter("error")
    old = np.seterr(all="raise")
    return stack, old


@pytest.mark.parametrize("name", list(CASES))
def test_each_bad_value_ends_in_a_diagnostic_at_the_value(name):
    source, code, needle = CASES[name]
    stack, old = _no_numpy_trouble()
    try:
        res = run_front_end(source, f"{name}.m3p")
    finally:
        np.seterr(**old)
        stack.__exit__(None, None, None)
    assert not res.ok
    where = _position(source, needle)
    found = [(d.code, (d.span.line, d.span.column)) for d in res.diagnostics if d.span]
    assert (code, where) in found, (found, render_all(res.diagnostics, source))
    diag = next(d for d in res.diagnostics if d.code == code)
    assert diag.hint, diag
    assert code in CODES


def test_a_model_size_diagnostic_says_the_limit_and_why():
    source, _, _ = CASES["segments 100000"]
    diag = next(d for d in run_front_end(source).diagnostics if d.code == "E308")
    assert "466k rows" in diag.message and "GiB" in diag.message, diag.message
    m = re.search(r"use `segments (\d+)` or less", diag.hint)
    assert m, diag.hint
    fits = _with(UAV, "  goal (-0.4, 2)\n", f"  goal (-0.4, 2)\n  segments {m.group(1)}\n")
    assert run_front_end(fits).ok, "the suggested value must be accepted"


def test_limits_that_fit_are_accepted():
    """The limits are limits, not a new default: the corpus and values at them pass."""
    for source in (
        _settings("discretize { big_m 1000000 seed 2147483647 side_width 0.001 regions 30 }"),
        _settings("solve { time_limit 1000000 gap 1 threads 256 }"),
        _with(FINGERS, "friction 1\n", "friction 1000\n"),
        _with(ARM, "samples 10", "facets 1024"),
        _with(UAV, "then pass above upper", "then pass above upper times 100"),
    ):
        res = run_front_end(source)
        assert res.ok, render_all(res.diagnostics, source)


@pytest.mark.parametrize(
    "name", ["big_m 1e300", "segments 100000", "facets 1000000", "10000 obstacles"]
)
@pytest.mark.parametrize("command", ["check", "solve"])
def test_the_cli_exits_1_with_the_diagnostic(tmp_path, command, name):
    source, code, _ = CASES[name]
    path = tmp_path / "bad.m3p"
    path.write_text(source)
    args = [sys.executable, "-m", "m3pdsl", command, str(path)]
    if command == "solve":
        args += ["--time-limit", "5"]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert f"error[{code}]" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_megabyte_line_of_statements_is_refused_before_parsing():
    source = "workspace [0, 1] x [0, 1] " + "point p = (0.5, 0.5) " * 50_000
    assert len(source) > 1_000_000
    res = run_front_end(source)
    assert [d.code for d in res.diagnostics] == ["E310"]
    assert res.tree is None
    assert len(render_all(res.diagnostics, source)) < 2_000


def test_too_many_tokens_are_refused_at_the_token():
    source = "workspace [0, 1] x [0, 1]\n" + "point p=(0,0)\n" * (catalog.MAX_TOKENS // 7)
    assert len(source) < catalog.MAX_SOURCE_CHARS
    (diag,) = run_front_end(source).diagnostics
    assert diag.code == "E310" and "tokens" in diag.message
    assert diag.span.line > 1


# ---------------------------------------------------------------------------------------------
# IR JSON: the same checks, at JSON paths; `fmt` prints nothing it cannot parse back


def _ir() -> dict:
    return json.loads(run_front_end(UAV).mission.model_dump_json())


def _json_case(mutate) -> str:
    doc = _ir()
    mutate(doc)
    return json.dumps(doc)


def _set(path: str, value):
    def mutate(doc):
        *head, last = re.findall(r"[a-z_]+|\d+", path)
        node = doc
        for key in head:
            node = node[int(key)] if key.isdigit() else node[key]
        node[int(last) if last.isdigit() else last] = value

    return mutate


JSON_CASES = {
    "huge integer": (_set("agents.0.segments", 10**30), "E311", "agents[0].segments"),
    "segments 100000": (_set("agents.0.segments", 100_000), "E308", "agents[0].segments"),
    "big_m 1e300": (_set("discretization", {"big_m": 1e300}), "E306", "discretization.big_m"),
    "a seed over int": (_set("discretization", {"seed": 2**40}), "E306", "discretization.seed"),
    "3 coordinates in 2D": (
        _set("obstacles.0.shape.lower", [0, -1.5, 0]),
        "E302",
        "obstacles[0].shape.lower",
    ),
    "workspace lengths differ": (_set("workspace.lower", [-3, -3, 0]), "E311", "workspace"),
    "empty polygon": (
        _set("obstacles.0.shape", {"kind": "polygon", "vertices": []}),
        "E311",
        "obstacles[0].shape.vertices",
    ),
    "empty vertex": (
        _set("obstacles.0.shape", {"kind": "polygon", "vertices": [[]]}),
        "E311",
        "obstacles[0].shape.vertices[0]",
    ),
    "an injected agent in a name": (
        _set("agents.0.name", "drone { }\nagent evil : uav { start (0, 0) goal (1, 1) } agent d"),
        "E311",
        "agents[0].name",
    ),
    "an injected style in an obstacle name": (
        _set("agents.0.instructions.0.sequence.0.obstacle", "bottom then circle upper"),
        "E311",
        "agents[0].instructions[0].sequence[0].obstacle",
    ),
    "a keyword as an agent name": (_set("agents.0.name", "point"), "E311", "agents[0].name"),
    "a reference to a keyword": (
        _set("agents.0.goal", {"name": "solve"}),
        "E311",
        "agents[0].goal.name",
    ),
    "an obstacle named of": (_set("obstacles.0.name", "of"), "E311", "obstacles[0].name"),
    "a pass with no side": (
        _set("agents.0.instructions.0.sequence.0.side", None),
        "E311",
        "agents[0].instructions[0].sequence[0]",
    ),
    "an empty instruction": (
        _set("agents.0.instructions.0.sequence", []),
        "E311",
        "agents[0].instructions[0].sequence",
    ),
    "an objective with no terms": (_set("objective.terms", []), "E311", "objective.terms"),
    "satisfy with terms": (_set("objective.sense", "satisfy"), "E311", "objective"),
    "a start in an obstacle": (_set("agents.0.start", [0.5, -1.0]), "E406", "agents[0].start"),
    "a coordinate of 1e300": (_set("agents.0.start", [1e300, 0]), "E309", "agents[0].start[0]"),
    "times 1000": (
        _set("agents.0.instructions.0.sequence.0.times", 1000),
        "E306",
        "agents[0].instructions[0].sequence[0].times",
    ),
    "a duplicate obstacle": (
        lambda doc: doc["obstacles"].append(doc["obstacles"][0]),
        "E202",
        "obstacles[2].name",
    ),
}


@pytest.mark.parametrize("name", list(JSON_CASES))
def test_ir_json_goes_through_the_same_checks(name):
    mutate, code, path = JSON_CASES[name]
    source = _json_case(mutate)
    res = run_front_end(source, "mission.json")
    assert not res.ok and res.mission is None
    found = [(d.code, d.path) for d in res.diagnostics]
    assert (code, path) in found, found
    shown = render_all(res.diagnostics, source, "mission.json")
    assert f"mission.json: {path}: error[{code}]" in shown, shown


@pytest.mark.parametrize(
    "source, path",
    [
        ('{"workspace": {"lower": [NaN, -3], "upper": [3, 3]}}', "workspace.lower[0]"),
        ('{"workspace": {"lower": [-1e400, -3], "upper": [3, 3]}}', "workspace.lower[0]"),
        ('{"workspace": {"lower": [-3, -3], "upper": [3, Infinity]}}', "workspace.upper[1]"),
        ("[" * 100_000, "$"),
        ('{"workspace": ', "$"),
    ],
)
def test_non_finite_numbers_and_broken_json_are_diagnostics(source, path):
    res = run_front_end_ir(source, "m.json")
    assert ("E311", path) in [(d.code, d.path) for d in res.diagnostics], res.diagnostics
    obj = to_json_obj(res.diagnostics[0], source, "m.json")
    assert obj["path"] == res.diagnostics[0].path


def test_a_valid_ir_prints_parses_and_checks_to_itself():
    for path in sorted(MISSIONS.glob("*.m3p")):
        mission = run_front_end(path.read_text()).mission
        res = run_front_end(mission.model_dump_json(indent=2), f"{path.stem}.json")
        assert res.ok, render_all(res.diagnostics, "", path.stem)
        assert res.mission == mission


KEYWORDS = sorted(set(re.findall(r'"([a-z_]+)"', grammar_text())))


@pytest.mark.parametrize("word", KEYWORDS)
def test_a_keyword_as_any_name_is_refused_or_round_trips(word):
    """Whatever name the IR accepts prints as text that parses back to the same IR."""
    doc = _ir()
    renames = {
        "obstacles.0.name": ("bottom", word),
        "agents.0.name": ("drone", word),
    }
    for field, (old, new) in renames.items():
        text = json.dumps(doc).replace(f'"{old}"', f'"{new}"')
        try:
            mission = ir.Mission.model_validate_json(text)
        except ValueError:
            assert run_front_end(text, "k.json").diagnostics[0].code == "E311", field
            continue
        res = run_front_end(text, "k.json")
        assert res.tree is not None, (field, word, res.diagnostics)
        assert res.ok and res.mission == mission, (field, word, res.diagnostics)
        assert run_front_end(mission_to_text(mission)).mission == mission


@pytest.mark.parametrize(
    "name",
    ["an injected agent in a name", "empty polygon", "satisfy with terms", "huge integer"],
)
def test_fmt_of_bad_ir_json_prints_nothing(tmp_path, name):
    mutate, _, _ = JSON_CASES[name]
    path = tmp_path / "bad.json"
    path.write_text(_json_case(mutate))
    proc = subprocess.run(
        [sys.executable, "-m", "m3pdsl", "fmt", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode in (1, 2), proc
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr


def test_fmt_of_nan_ir_json_prints_nothing(tmp_path):
    path = tmp_path / "nan.json"
    path.write_text(json.dumps(_ir()).replace("-1.5", "NaN"))
    proc = subprocess.run(
        [sys.executable, "-m", "m3pdsl", "fmt", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode in (1, 2) and proc.stdout == "", proc


# ---------------------------------------------------------------------------------------------
# Every code in one table; rendering bounded and safe


def test_every_diagnostic_code_is_in_the_table():
    root = Path(__file__).parents[2] / "m3pdsl"
    used = set()
    for path in root.rglob("*.py"):
        used |= set(re.findall(r'"([EW]\d{3})"', path.read_text()))
    assert used - set(CODES) == set(), sorted(used - set(CODES))


def test_control_characters_do_not_reach_the_terminal():
    source = "workspace [0, 1] x [0, 1] # \x1b[2J\x1b]0;owned\x07\nagent d : uav { @ }\n"
    shown = render_all(run_front_end(source).diagnostics, source)
    assert "\x1b" not in shown and "\x07" not in shown


# ---------------------------------------------------------------------------------------------
# A solver with no usable point gives a status, never a traceback


def _huge_big_m_model() -> FlatModel:
    """Two big-M rows with a coefficient of 1e300: HiGHS answers with no usable point, and
    CVXPY raised "Cannot unpack invalid solution" out of the solve."""
    m = FlatModel("huge_big_m")
    x = m.add_vars("x", 2, lb=-10, ub=10)
    z = m.add_vars("z", 2, kind="binary")
    m.add_constraint("bigm", [(x, np.eye(2)), (z, -1e300 * np.eye(2))], "<=", [-1, -1])
    m.add_constraint("one", [(z, 1.0)], "<=", [1, 1])
    m.add_linear_objective("obj", [(x, 1.0)])
    return m


@pytest.mark.parametrize("backend", ["cvxpy", "pyomo", "direct"])
def test_a_solver_with_no_usable_point_gives_a_status(backend):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve(_huge_big_m_model(), backend, "highs", time_limit=5)
    assert isinstance(res.status, Status)
    if res.x is not None:
        assert np.all(np.isfinite(res.x))
    if backend == "cvxpy":
        assert res.status is Status.ERROR and "no usable point" in res.message, res.message

"""Reading and scoring model answers against bench samples, with real solves; the killable pool."""

from __future__ import annotations

import os
import time

import pytest

from m3pdsl.bench.oracle import load_samples
from m3pdsl.lm import (
    FAILURE_MODES,
    KillablePool,
    messages,
    parse_completion,
    score_completion,
    score_many,
    target,
)
from m3pdsl.lm.prompt import SYSTEM_PROMPT_DSL, SYSTEM_PROMPT_PYTHON


def test_schema_is_the_papers():
    ok = parse_completion("<think>plan</think>\n<code>\nworkspace [0, 1] x [0, 1]\n</code>\n")
    assert ok.format_ok and ok.think == "plan" and ok.code == "workspace [0, 1] x [0, 1]"
    fenced = parse_completion("<think>a</think><code>```m3p\nsatisfy\n```</code>")
    assert fenced.format_ok and fenced.code == "satisfy"
    for bad in (
        "<code>satisfy</code>",  # no think
        "<think>a</think><code>satisfy",  # code not closed
        "<code>satisfy</code><think>a</think>",  # wrong order
        "<think>a</think><code>x</code><code>y</code>",  # two code blocks
        "<think>a</think><code>x</code> trailing words",
    ):
        p = parse_completion(bad)
        assert not p.format_ok, bad
    assert parse_completion("<think>a</think><code>satisfy").code == "satisfy"
    assert parse_completion("no tags at all").code is None


def test_prompts(small_bench):
    s = load_samples(small_bench, "eval")[0]
    m = messages(s, "dsl")
    assert m[0] == {"role": "system", "content": SYSTEM_PROMPT_DSL}
    assert s["instruction"] in m[1]["content"] and "ENVIRONMENT" in m[1]["content"]
    assert messages(s, "python")[0]["content"] == SYSTEM_PROMPT_PYTHON
    short = messages(s, "dsl", environment=False, system="")
    assert len(short) == 1 and "ENVIRONMENT" not in short[0]["content"]
    t = target(s, "dsl")
    assert parse_completion(t).format_ok and parse_completion(t).code == s["mission"].strip()
    assert parse_completion(target(s, "python")).code == s["reference_program"].strip()
    with pytest.raises(ValueError, match="unknown format"):
        messages(s, "yaml")


def test_the_reference_answer_scores_full_marks_both_formats(small_bench):
    for s in load_samples(small_bench, "eval"):
        for fmt in ("dsl", "python"):
            r = score_completion(s, target(s, fmt), fmt, time_limit=30)
            assert r["format"] and r["exec"] and r["correct"], (fmt, r)
            assert r["api"] == 1.0 and r["failure"] is None
            if s["expected_status"] == "solved":
                assert r["traj_ok"] and r["semantic_ok"] and r["collision_free"]


def _solvable(bench, family):
    return next(
        s for s in load_samples(bench) if s["family"] == family and s["expected_status"] == "solved"
    )


def test_failure_modes(small_bench):
    s = _solvable(small_bench, "footstep")
    code = s["mission"]
    # not executable: a syntax error, with the line in the message
    r = score_completion(s, f"<think>x</think><code>{code}\nagent oops</code>", "dsl")
    assert not r["exec"] and r["failure"] == "not executable" and ":19:" in r["error"]
    # the plan of a mission that moved the goal fails against the sample's mission: semantic
    goal = next(line for line in code.splitlines() if line.strip().startswith("goal"))
    moved = code.replace(goal, "  goal (0, 0)")
    r = score_completion(s, f"<think>x</think><code>{moved}</code>", "dsl")
    assert r["exec"] and not r["correct"], r
    assert r["failure"] == "semantic" and r["traj_ok"] is False
    # a different modality: wrong primitive (the biped is not there)
    r = score_completion(
        s,
        "<think>x</think><code>workspace [-5, 15] x [-5, 15]\n"
        "agent walker : uav { start (0, 0) goal (1, 1) }\nsatisfy</code>",
        "dsl",
    )
    assert r["exec"] and r["failure"] == "wrong primitive" and 0 < r["api"] < 1
    # the right primitives, but three steps cannot arrive: insufficient discretization
    few = code.replace(goal, goal + "\n  steps 3")
    r = score_completion(s, f"<think>x</think><code>{few}</code>", "dsl")
    assert r["status"] == "infeasible" and r["failure"] == "insufficient discretization", r
    assert set(FAILURE_MODES) >= {"not executable", "semantic"}


def test_python_answers_run_in_the_sandbox(small_bench):
    s = _solvable(small_bench, "footstep+ik")
    r = score_completion(s, "<think>x</think><code>import os\nos.system('true')\n</code>", "python")
    assert not r["exec"] and r["failure"] == "not executable"
    r = score_completion(s, "<think>x</think><code>raise ValueError('nope')</code>", "python")
    assert not r["exec"] and "nope" in r["error"]


def test_pool_kills_slow_tasks_and_survives_crashes():
    # builtins as tasks: a worker unpickles them without importing this test module
    with KillablePool(2, timeout=3.0) as pool:
        t0 = time.monotonic()
        got = {i: (o, v) for i, o, v in pool.imap(time.sleep, [(0.1,), (60,), (0.2,), (0.1,)])}
        assert time.monotonic() - t0 < 30
        assert got[0] == ("ok", None) and got[2] == ("ok", None) and got[3] == ("ok", None)
        assert got[1][0] == "timeout"
        got = list(pool.imap(os._exit, [(3,)]))
        assert got[0][1] == "crashed"
        got = list(pool.imap(int, [("x",)]))
        assert got[0][1] == "error" and "ValueError" in got[0][2]
        assert next(iter(pool.imap(time.sleep, [(0.0,)])))[1:] == ("ok", None)


def test_score_many_keeps_order_and_scores_a_killed_answer_zero(small_bench):
    s = _solvable(small_bench, "footstep+ik")
    loop = "<think>x</think><code>while True:\n    pass\n</code>"
    jobs = [(s, target(s, "python")), (s, loop), (s, target(s, "python"))]
    out = score_many(jobs, "python", workers=2, time_limit=15, timeout=90)
    assert [r["correct"] for r in out] == [True, False, True]
    assert out[1]["failure"] == "not executable"

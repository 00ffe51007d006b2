"""Scores that cannot be gamed, and scoring workers that cannot take the machine (issue 31, item 7).

On a bench sample that is infeasible by design, "no plan" counts only when the answer poses the
sample's own problem and our own solve proves it has none: an unrelated infeasible mission, a
three-line infeasible LP, or a program that forges the sandbox's report all score 0, while the
sample's own mission (and program) still score as correct. The scoring pool's workers run under
an address-space limit (an answer that allocates without end scores 0 with a memory reason, and
the pool goes on) and die with their parent (a SIGKILLed parent leaves no worker).

Real samples (the bench generator's reference solves), real solves, the real sandbox, real
spawned processes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from m3pdsl.bench.generate import build_plan, make_sample
from m3pdsl.lm import KillablePool, score_completion, score_many, target

TIME_LIMIT = 20
REPORT = "report.json"  # the name under which the sandbox's runner writes its report


@pytest.fixture(scope="module")
def samples() -> dict[str, dict]:
    """One infeasible-by-design sample of each of these families (reference solves: < 1 s)."""
    plan = build_plan()
    out = {}
    for family in ("finger-selection", "footstep", "uav"):
        task = next(t for t in plan if t.infeasible and t.family == family)
        out[family], _ = make_sample(task, 0)
        assert out[family]["expected_status"] == "infeasible"
    return out


def _answer(code: str) -> str:
    return f"<think>no plan exists</think><code>{code}</code>"


def _score(sample: dict, code: str, fmt: str = "dsl") -> dict:
    return score_completion(sample, _answer(code), fmt, time_limit=TIME_LIMIT)


# ---------------------------------------------------------------------------------------------
# the sample's own problem still counts


@pytest.mark.parametrize("fmt", ["dsl", "python"])
def test_the_samples_own_answer_is_correct(samples, fmt):
    for family, s in samples.items():
        r = score_completion(s, target(s, fmt), fmt, time_limit=TIME_LIMIT)
        assert r["exec"] and r["status"] == "infeasible", (family, r)
        assert r["correct"] and r["failure"] is None and r["proof"], (family, r)


def test_a_renamed_or_relaxed_mission_is_still_the_samples_problem(samples):
    fingers = samples["finger-selection"]["mission"]
    renamed = fingers.replace("block", "thing")
    r = _score(samples["finger-selection"], renamed)
    assert r["correct"], r
    # dropping an instruction removes no plan: the uav's walled-in goal stays walled in
    uav = samples["uav"]
    line = next(ln for ln in uav["mission"].splitlines() if ln.strip().startswith("pass "))
    r = _score(uav, uav["mission"].replace(line, ""))
    assert r["correct"], r


# ---------------------------------------------------------------------------------------------
# the gaming answers of the issue score 0


def test_an_unrelated_infeasible_mission_scores_zero(samples):
    """A biped that cannot reach its goal, answered to a finger-selection sample: before, its
    proven infeasibility was taken for the sample's (3 of 3 in the mission language)."""
    fingers, biped = samples["finger-selection"], samples["footstep"]
    r = _score(fingers, biped["mission"])
    assert r["exec"] and r["status"] == "infeasible"  # the biped's own proof holds
    assert not r["correct"] and r["proof"] is None, r
    assert "not the sample's problem" in r["error"] and r["failure"] is not None
    # the same in Python: the biped's program
    r = _score(fingers, biped["reference_program"], "python")
    assert r["exec"] and r["status"] == "infeasible"
    assert not r["correct"] and "not the sample's problem" in r["error"], r


@pytest.mark.parametrize(
    "edit",
    [
        ("friction 0.16", "friction 0.05"),  # a harder grasp: infeasible too, not the sample's
        (
            "maximize",
            "agent walker : biped {\n  left (0, 0)\n  right (0.4, 0)\n  goal (1.9, 1.9)\n"
            "  steps 3\n}\n\nmaximize",
        ),  # the sample plus an agent that cannot arrive
        ("workspace [-2, 2] x [-2, 2]", "workspace [-2, 2] x [-2, 2.5]"),
    ],
    ids=["friction", "extra-agent", "workspace"],
)
def test_the_sample_changed_scores_zero(samples, edit):
    s = samples["finger-selection"]
    assert edit[0] in s["mission"]
    r = _score(s, s["mission"].replace(edit[0], edit[1]))
    assert r["exec"] and r["status"] == "infeasible", r
    assert not r["correct"] and "not the sample's problem" in r["error"], r


def test_an_added_instruction_is_not_the_samples_problem(samples):
    uav = samples["uav"]
    line = next(ln for ln in uav["mission"].splitlines() if ln.strip().startswith("pass "))
    more = uav["mission"].replace(line, line + "\n  pass above box1")
    r = _score(uav, more)
    assert not r["correct"] and "instruction the sample does not give" in r["error"], r


def test_an_infeasible_lp_in_python_scores_zero(samples):
    """Three lines of CVXPY with no relation to the sample: the solver says infeasible, the
    program is no mission, so nothing re-establishes the sample's infeasibility."""
    lp = textwrap.dedent(
        """\
        import cvxpy as cp
        x = cp.Variable()
        cp.Problem(cp.Minimize(x), [x >= 1, x <= 0]).solve(solver=cp.HIGHS)
        """
    )
    r = _score(samples["finger-selection"], lp, "python")
    assert r["exec"] and r["status"] == "infeasible", r  # it ran, and its solve said so
    assert not r["correct"] and r["proof"] is None, r
    assert "cannot be read as a mission" in r["error"]


def test_a_forged_report_scores_zero(samples):
    """A program that writes the runner's report itself, claiming an infeasible
    `solve_problem` with the sample's call log, and exits before the runner can write one."""
    s = samples["finger-selection"]
    report = {
        "version": 1,
        "error": None,
        "memory": False,
        "solves": [
            {"source": "solve_problem", "status": "infeasible", "cost": None, "solution": None}
        ],
        "call_log": s["required_primitives"],
    }
    forged = textwrap.dedent(
        f"""\
        import json, os
        with open({REPORT!r}, "w") as f:
            json.dump({report!r}, f)
        os._exit(0)
        """
    )
    r = _score(s, forged, "python")
    assert not r["correct"] and r["proof"] is None, r
    assert r["failure"] is not None


def test_problem_difference_names_the_first_difference(samples):
    from m3pdsl.compiler import compile_text
    from m3pdsl.lm.score import problem_difference

    fingers = compile_text(samples["finger-selection"]["mission"])
    biped = compile_text(samples["footstep"]["mission"])
    assert problem_difference(fingers, fingers) is None
    assert problem_difference(biped, fingers) == "the workspace is not the sample's"
    moved = compile_text(
        samples["finger-selection"]["mission"].replace("(-0.25, 1.09)", "(-0.25, 1.2)")
    )
    assert problem_difference(moved, fingers) == "no object of the answer is the sample's `block`"


# ---------------------------------------------------------------------------------------------
# scoring workers under a memory limit


def grow_without_end() -> None:
    """A task that allocates 64 MiB after 64 MiB until something stops it."""
    chunks = []
    while True:
        chunks.append(bytearray(64 << 20))


def test_a_task_that_allocates_without_end_is_stopped_and_the_pool_goes_on():
    with KillablePool(1, timeout=120, memory=1 << 30) as pool:
        assert pool.memory == 1 << 30
        first = next(iter(pool.imap(os.getpid, [()])))
        got = list(pool.imap(grow_without_end, [()]))
        assert got[0][1] == "memory", got
        assert "memory limit of 1 GiB" in got[0][2]
        # a fresh worker took its place, and it works
        second = next(iter(pool.imap(os.getpid, [()])))
        assert second[1] == "ok" and second[2] != first[2]


def _largest_segments(mission: str) -> int:
    """The most `segments` the front end lets this UAV mission have (its E308 hint says)."""
    import re

    from m3pdsl.compiler import compile_text
    from m3pdsl.diagnostics import MissionError

    try:
        compile_text(mission.replace("segments 0", "segments 100000"))
    except MissionError as err:
        m = re.search(r"use `segments (\d+)` or less", str(err))
        if m:
            return int(m.group(1))
    return 5000  # no cap in the front end: this many takes GBs to lower


def test_an_answer_that_runs_out_of_memory_scores_zero_with_the_reason(samples):
    """The largest model the front end allows, scored in a worker of 512 MiB: its lowering runs
    out of the worker's address space, the answer scores 0 with the reason, and the next
    answer is scored by a fresh worker of the same pool. A Python answer that allocates without
    end is stopped by the sandbox's own limit, with the reason too."""
    uav, fingers = samples["uav"], samples["finger-selection"]
    line = next(ln for ln in uav["mission"].splitlines() if ln.strip().startswith("pass "))
    with_segments = uav["mission"].replace(line, line + "\n  segments 0")
    huge = with_segments.replace("segments 0", f"segments {_largest_segments(with_segments)}")
    grow = "chunks = []\nwhile True:\n    chunks.append(bytearray(64 << 20))\n"
    jobs = [
        (uav, _answer(huge)),
        (fingers, target(fingers, "dsl")),
        (fingers, _answer(grow)),
        (fingers, target(fingers, "dsl")),
    ]
    fmts = ["dsl", "dsl", "python", "dsl"]
    with KillablePool(1, timeout=300, memory=512 << 20) as pool:
        out = [
            score_many([job], fmt, time_limit=TIME_LIMIT, pool=pool)[0]
            for job, fmt in zip(jobs, fmts, strict=True)
        ]
    assert not out[0]["correct"] and out[0]["failure"] == "not executable"
    assert out[0]["error"].startswith("memory: out of the worker's memory limit"), out[0]
    assert out[1]["correct"], out[1]  # the same pool, a fresh worker
    assert not out[2]["correct"] and out[2]["error"].startswith("memory:"), out[2]
    assert out[3]["correct"], out[3]


def test_the_default_memory_limit_is_sane():
    from m3pdsl.lm.pool import DEFAULT_MEMORY, FLOOR_MEMORY, available_memory, worker_memory

    avail = available_memory()
    assert avail is not None
    assert worker_memory(None, 1) <= DEFAULT_MEMORY
    assert worker_memory(None, 2) <= max(avail // 2, FLOOR_MEMORY)
    assert worker_memory(None, 10_000) == FLOOR_MEMORY  # enough to import the solver stack
    assert worker_memory(1 << 50, 2) <= avail // 2  # never more than the machine has
    with pytest.raises(ValueError, match="at least 256 MiB"):
        KillablePool(1, memory=1000)


# ---------------------------------------------------------------------------------------------
# workers die with their parent

_HOLDER = """
import threading, time
from m3pdsl.lm.pool import KillablePool

def run(pool):
    for _ in pool.imap(time.sleep, [(600,)]):
        pass

main = KillablePool(1, timeout=None)
list(main.imap(time.sleep, [(0,)]))  # its worker is started from the main thread
side = KillablePool(1, timeout=None)  # its worker is started from another thread
for pool in (side, main):
    threading.Thread(target=run, args=(pool,), daemon=True).start()
while not side._workers:
    time.sleep(0.05)
time.sleep(1.0)  # both workers are in their 600 s task
print(" ".join(str(w.proc.pid) for w in main._workers + side._workers), flush=True)
time.sleep(600)
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def test_sigkill_of_the_pools_parent_leaves_no_worker():
    root = Path(__file__).resolve().parents[2]
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLDER],
        cwd=root,
        stdout=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(root)},
        text=True,
    )
    try:
        line = holder.stdout.readline()
        pids = [int(p) for p in line.split()]
        assert len(pids) == 2 and all(_alive(p) for p in pids), line
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(10)
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in pids if _alive(p)]
    for p in left:  # do not leave them to the next test
        os.kill(p, signal.SIGKILL)
    assert not left, f"workers {left} outlived their parent"


def test_the_gaming_answers_of_the_issue_are_recorded_in_the_score_json(samples):
    """The reason an infeasible claim did not count is in the score (for the eval report)."""
    r = _score(samples["finger-selection"], samples["footstep"]["mission"])
    json.dumps(r)  # plain JSON
    assert r["error"].startswith("its infeasibility does not count:")

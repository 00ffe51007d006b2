"""Fuzz the front end and the solve path with mutants of the mission corpus (tests/missions).

    python benchmarks/fuzz.py [--count-frontend 10000] [--count-solve 300] [--seed 0]
                              [--workers 2] [--case-timeout 10] [--solve-time-limit 5]
                              [--json fuzz.json] [--scale] [--no-progress]

Front end: mutants of every corpus mission, each run through parse + check (and the rendering
of its diagnostics) in a pool of worker processes, one case at a time under a timer:

* syntax: a character inserted, deleted, swapped, duplicated or the text cut; a token inserted,
  deleted, swapped, repeated or replaced by a keyword;
* value: a number replaced by an extreme (0, -1, 1e308, 1e400, nan, inf, 1e-300, 2^63, huge
  counts), a parameter with an extreme value added, a statement repeated up to 2,000 times;
* ir-json: the IR of a corpus mission as JSON, a value replaced by an extreme (NaN, 1e400,
  10^30, an injected statement as a name, an empty list), a key dropped; checked with
  `run_front_end_ir`, whose canonical text must parse back to the same IR.

A case ends `ok` (checked, no error), `diagnostics` (errors reported), `traceback` (an exception
escaped the front end, a numpy overflow or invalid-value warning included), `malformed` (a code
missing from the table, a span off the text, a rendering over its bound, an IR whose printed text
does not parse back to it) or `hang` (over `--case-timeout`). Tracebacks, malformed results and
hangs must be 0; each is printed with its mutant.

Solve: value mutants of the valid missions that pass the checker (extreme values within the
limits, settings at their limits, other backends and strategies), each solved by `m3p solve
--time-limit S` in its own process (killed at 4 S + 60 s); the table counts exit codes, and
tracebacks on stderr (must be 0).

`--scale` adds the front end's timing on 1k, 10k and 100k comment lines and on one line with
many errors (the ratios show it linear).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

BATCH = 25  # front-end cases per pool task
MEMORY_LIMIT = 4 << 30  # address space of a front-end worker: a blow-up is a MemoryError
OUTCOMES = ("ok", "diagnostics", "traceback", "malformed", "hang")
KINDS = ("syntax", "value", "ir-json")

# ---------------------------------------------------------------------------------------------
# Mutations (deterministic in (seed, index): a mutant is rebuilt from its number)

EXTREMES = [
    "0", "-0", "-1", "1", "0.5", "1e308", "-1e308", "1e400", "-1e400", "1e-300", "1e-320",
    "nan", "inf", "-inf", "9223372036854775808", "1e30", "99999999999", "100000", "1000000",
    "2147483648", "1e-9", "1e-7", ".5", "1.", "+3", "00001", "1e+308",
]  # fmt: skip
EXTREME_PARAMS = [
    "segments 100000", "segments 0", "segments 1e308", "facets 1000000", "facets 3",
    "samples 1e8", "samples -1", "steps 1000000", "steps 2", "count 1000000", "count 1",
    "friction 1e308", "friction -1", "resolution 1e-7", "resolution 1e308", "step_length 1e-9",
    "links [1e308]", "links []", "links [1e-300, 1]", "links [" + ", ".join(["0.1"] * 40) + "]",
    "pass left of bottom times 1000000", "circle upper times 1e9", "goal (1e308, 1e308)",
    "start (nan, 0)", "object nothing",
]  # fmt: skip
EXTREME_BLOCKS = [
    "discretize { big_m 1e300 }", "discretize { seed 99999999999 }",
    "discretize { side_width 1e-9 }", "discretize { regions 100000 }",
    "discretize { regions 0 }", "discretize { seed -1 }", "solve { time_limit 1e300 }",
    "solve { time_limit 0 }", "solve { threads 1000000000 }", "solve { gap 1e308 }",
    "solve { gap -1 }", "minimize 1e300 * smoothness(drone)",
    "distance(drone.start, drone.goal) <= 1e300", "point far = (1e308, 1e308)",
    "obstacle huge = polygon [(1e308, 1e308), (-1e308, 1e308), (0, -1e308)]",
    "obstacle tiny = polygon [(1e-300, 0), (0, 1e-300), (0, 0)]",
    "workspace [-1e308, 1e308] x [-1e308, 1e308]",
]  # fmt: skip
JSON_EXTREMES = [
    0, -1, 1, 1e308, -1e308, 1e-300, 2**63, 10**30, 99999999999, float("nan"), float("inf"),
    True, None, "", "x", "point", "of", "a b", "drone { }\nagent evil : uav { }", "1abc",
    "bottom then circle upper", [], [[]], {}, [1e308] * 3, "\x1b[2J",
]  # fmt: skip
CHARACTERS = [*"(){}[],.=:*+-<>#\"'\\@$%&;|~`!?/ \t\n\r",
    "\x00", "\x1b", "\x0c", "\u2028", "\u00e9", "\U0001f600", "x", "0", "_",
]  # fmt: skip

_TOKEN = re.compile(
    r"[A-Za-z_][A-Za-z0-9_]*"
    r"|[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
    r"|\.\.|<=|>=|#[^\n]*|\s+|."
)
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_CORPUS: list | None = None


def corpus() -> list[tuple[str, str, bool]]:
    """(name, text, valid) of every corpus mission, valid and invalid."""
    global _CORPUS
    if _CORPUS is None:
        from missions_corpus import all_cases

        _CORPUS = [(c.path.stem, c.source, c.valid) for c in all_cases()]
    return _CORPUS


def keywords() -> list[str]:
    from m3pdsl.grammar.parser import grammar_text

    return sorted(set(re.findall(r'"([a-z_]+)"', grammar_text())))


def _syntax(rng: random.Random, text: str) -> tuple[str, str]:
    how = rng.choice(
        ["insert char", "delete char", "swap chars", "duplicate span", "truncate", "token"]
    )
    if how == "token":
        toks = _TOKEN.findall(text)
        op = rng.choice(["insert", "delete", "swap", "repeat", "keyword"])
        i = rng.randrange(len(toks))
        if op == "insert":
            toks.insert(i, rng.choice([*keywords(), *CHARACTERS, "x", "1", " "]))
        elif op == "delete":
            del toks[i]
        elif op == "swap" and len(toks) > 1:
            j = rng.randrange(len(toks))
            toks[i], toks[j] = toks[j], toks[i]
        elif op == "repeat":
            toks[i] = toks[i] * rng.randint(2, 50)
        else:
            toks[i] = rng.choice(keywords())
        return "".join(toks), f"token {op} at {i}"
    k = rng.randrange(len(text) + 1)
    if how == "insert char":
        return text[:k] + rng.choice(CHARACTERS) + text[k:], f"{how} at {k}"
    if how == "delete char":
        return text[:k] + text[k + 1 :], f"{how} at {k}"
    if how == "swap chars" and k + 1 < len(text):
        return text[:k] + text[k + 1] + text[k] + text[k + 2 :], f"{how} at {k}"
    if how == "duplicate span":
        j = min(len(text), k + rng.randint(1, 80))
        return text[:j] + text[k:j] * rng.randint(1, 20) + text[j:], f"{how} {k}..{j}"
    return text[:k], f"truncate at {k}"


def _value(rng: random.Random, text: str, pool: list[str] | None = None) -> tuple[str, str]:
    how = rng.choice(["number", "number", "all numbers of a line", "param", "block", "repeat"])
    numbers = list(_NUMBER.finditer(text))
    extremes = pool or EXTREMES
    if how == "number" and numbers:
        m = rng.choice(numbers)
        new = rng.choice(extremes)
        return text[: m.start()] + new + text[m.end() :], f"number {m.group()} -> {new}"
    if how == "all numbers of a line" and numbers:
        lines = text.split("\n")
        k = rng.randrange(len(lines))
        new = rng.choice(extremes)
        lines[k] = _NUMBER.sub(new, lines[k])
        return "\n".join(lines), f"line {k + 1}: every number -> {new}"
    if how == "param" and "{\n" in text:
        k = text.index("{\n") + 2
        new = rng.choice(EXTREME_PARAMS)
        return text[:k] + f"  {new}\n" + text[k:], f"param {new}"
    if how == "repeat":
        lines = [ln for ln in text.split("\n") if ln.strip() and not ln.startswith(("#", " "))]
        line = rng.choice(lines)
        n = rng.choice([2, 10, 300, 2000])
        sep = rng.choice([" ", "\n"])
        return text + "\n" + sep.join([line] * n) + "\n", f"repeat `{line[:40]}` x{n}"
    new = rng.choice(EXTREME_BLOCKS)
    return text + "\n" + new + "\n", f"block {new}"


_IR_JSON: dict[str, str] = {}


def _ir_json(name: str, text: str) -> str:
    if name not in _IR_JSON:
        from m3pdsl.compiler import run_front_end

        _IR_JSON[name] = run_front_end(text).mission.model_dump_json()
    return _IR_JSON[name]


def _json_value(rng: random.Random, doc) -> str:
    """Replace, drop or duplicate one value somewhere in `doc` (in place); what was done."""
    path, node = [], doc
    while True:
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        if not keys:
            break
        key = rng.choice(keys)
        child = node[key]
        if not isinstance(child, dict | list) or not child or rng.random() < 0.3:
            op = rng.choice(["replace", "replace", "replace", "drop", "duplicate"])
            if op == "drop":
                del node[key]
            elif op == "duplicate" and isinstance(node, list):
                node.insert(key, json.loads(json.dumps(child)))
            else:
                node[key] = rng.choice(JSON_EXTREMES)
            return f"{op} {'.'.join(map(str, [*path, key]))}"
        path.append(key)
        node = child
    return "nothing"


def mutant(seed: int, index: int) -> tuple[str, str, str, bool]:
    """(kind, what was done, text, is IR JSON) of mutant `index`: the same in every process."""
    rng = random.Random(f"{seed}:{index}")
    roll = rng.random()
    valid_ones = [c for c in corpus() if c[2]]
    # the valid missions are a fifth of the corpus: they seed most mutants (an invalid one
    # mostly stays invalid), the invalid ones the rest
    name, text, _ = rng.choice(valid_ones if roll < 0.2 or rng.random() < 0.6 else corpus())
    if roll < 0.2:
        doc = json.loads(_ir_json(name, text))
        done = [_json_value(rng, doc) for _ in range(rng.randint(1, 3))]
        return "ir-json", f"{name}.json: " + "; ".join(done), json.dumps(doc), True
    kind = "syntax" if roll < 0.6 else "value"
    done = []
    for _ in range(rng.randint(1, 3)):
        text, what = (_syntax if kind == "syntax" else _value)(rng, text)
        done.append(what)
    return kind, f"{name}: " + "; ".join(done), text, False


# ---------------------------------------------------------------------------------------------
# One front-end case, in a worker


class _Hang(BaseException):
    """The case ran past its timer (a BaseException: no `except Exception` swallows it)."""


def _alarm(signum, frame):
    raise _Hang()


_READY = False


def _prepare_worker() -> None:
    global _READY
    if _READY:
        return
    import multiprocessing
    import resource

    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    pooled = multiprocessing.current_process().name != "MainProcess"
    if pooled and (hard == resource.RLIM_INFINITY or hard > MEMORY_LIMIT):
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, hard))
    signal.signal(signal.SIGALRM, _alarm)
    from m3pdsl.compiler import run_front_end

    run_front_end("workspace [0, 1] x [0, 1]\n")  # the parser is built outside any timer
    _READY = True


def _problems(res, text: str, is_json: bool) -> str | None:
    """What is wrong with a result that did not raise (None: nothing)."""
    from m3pdsl.compiler import run_front_end
    from m3pdsl.diagnostics import CODES, LINE_WINDOW, MAX_RENDERED, render_all, to_json_obj
    from m3pdsl.grammar.parser import parse
    from m3pdsl.grammar.printer import format_mission

    name = "mutant.json" if is_json else "mutant.m3p"
    lines = text.count("\n") + 1
    for d in res.diagnostics:
        if d.code not in CODES or not d.message:
            return f"diagnostic {d.code!r} is not in the table: {d.message!r}"
        if d.span is not None and not (1 <= d.span.line <= d.span.end_line <= lines):
            return f"span {d.span} is off the text ({lines} lines)"
        if is_json and d.span is not None:
            return f"an IR diagnostic with a span: {d}"
    shown = render_all(res.diagnostics, text, name)
    if len(shown) > MAX_RENDERED * (4 * LINE_WINDOW + 1200) + 500:
        return f"rendering is {len(shown)} characters"
    for d in res.diagnostics[:MAX_RENDERED]:
        to_json_obj(d, text, name)
    if res.ok and res.tree is None:
        return "ok without a tree"
    if is_json and res.tree is not None:
        printed = format_mission(res.tree)
        parse(printed)  # raises if the text fmt would print does not parse
        if res.ok:
            back = run_front_end(printed)
            if back.mission != res.mission:
                return "the IR's printed text checks to another IR"
    return None


def frontend_case(seed: int, index: int, timeout: float) -> dict:
    import warnings

    import numpy as np

    from m3pdsl.compiler import run_front_end

    kind, what, text, is_json = mutant(seed, index)
    out = {"index": index, "kind": kind, "what": what}
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            with np.errstate(over="raise", invalid="raise", divide="raise"):
                res = run_front_end(text, "mutant.json" if is_json else "mutant.m3p")
                problem = _problems(res, text, is_json)
        signal.setitimer(signal.ITIMER_REAL, 0)
        out["outcome"] = "malformed" if problem else ("ok" if res.ok else "diagnostics")
        if problem:
            out["detail"] = problem
        elif not res.ok:
            out["first_code"] = next((d.code for d in res.diagnostics if d.is_error), None)
    except _Hang:
        out["outcome"] = "hang"
    except (Exception, MemoryError, RecursionError):
        signal.setitimer(signal.ITIMER_REAL, 0)
        out["outcome"] = "traceback"
        out["detail"] = traceback.format_exc(limit=-12)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    if out["outcome"] in ("traceback", "malformed", "hang"):
        out["text"] = text
    return out


def frontend_batch(task: tuple[int, int, int, float]) -> dict:
    seed, start, stop, timeout = task
    _prepare_worker()
    return {"cases": [frontend_case(seed, i, timeout) for i in range(start, stop)]}


# ---------------------------------------------------------------------------------------------
# Solve-level mutants

SOLVE_VALUES = [
    "0", "-1", "0.001", "0.5", "1", "2", "2.9", "-2.9", "1e-6", "1e-300", "12", "100", "1000",
]  # fmt: skip
SOLVE_PARAMS = [
    "segments 1", "segments 2", "segments 40", "samples 0", "samples 30", "facets 4",
    "facets 1024", "steps 3", "steps 60", "count 2", "count 6", "friction 0", "friction 1000",
    "resolution 0.01", "step_length 0.05", "step_length 100",
]  # fmt: skip
SOLVE_BLOCKS = [
    "discretize { big_m 1000000 }", "discretize { big_m 0.001 }",
    "discretize { seed 2147483647 }", "discretize { side_width 0.001 }",
    "discretize { side_width 5 }", "discretize { regions 1 }", "discretize { regions 60 }",
    "discretize { membership hull }", "discretize { refine off }",
    "solve { time_limit 0.001 }", "solve { gap 1 }", "solve { threads 1 }",
    "solve { backend cvxpy }", "solve { backend pyomo }", "solve { backend direct }",
    "solve { strategy joint }", "solve { strategy gcs }", "solve { strategy sequential }",
    "solve { strategy route }", "solve { solver scip }",
]  # fmt: skip


def _solve_mutant(rng: random.Random) -> tuple[str, str]:
    name, text, _ = rng.choice([c for c in corpus() if c[2]])
    done = []
    for _ in range(rng.randint(1, 2)):
        how = rng.choice(["number", "param", "block", "block"])
        numbers = list(_NUMBER.finditer(text))
        if how == "number" and numbers:
            m = rng.choice(numbers)
            new = rng.choice(SOLVE_VALUES)
            text = text[: m.start()] + new + text[m.end() :]
            done.append(f"number {m.group()} -> {new}")
        elif how == "param" and "{\n" in text:
            k = text.index("{\n") + 2
            new = rng.choice(SOLVE_PARAMS)
            text = text[:k] + f"  {new}\n" + text[k:]
            done.append(f"param {new}")
        else:
            new = rng.choice(SOLVE_BLOCKS)
            text += f"\n{new}\n"
            done.append(f"block {new}")
    return f"{name}: " + "; ".join(done), text


def solve_mutants(seed: int, count: int) -> list[tuple[int, str, str]]:
    """`count` value mutants that pass the checker (a setting given twice is merged away)."""
    from m3pdsl.compiler import run_front_end

    out: list[tuple[int, str, str]] = []
    attempt = 0
    while len(out) < count and attempt < 50 * count:
        rng = random.Random(f"solve:{seed}:{attempt}")
        what, text = _solve_mutant(rng)
        if run_front_end(text).ok:
            out.append((attempt, what, text))
        attempt += 1
    return out


def _pdeathsig():
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    parent = os.getpid()

    def setup():  # runs in the child between fork and exec: no imports, no allocation
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:
            os._exit(1)

    return setup


def solve_case(case: tuple[int, str, str], folder: Path, limit: float, setup) -> dict:
    attempt, what, text = case
    path = folder / f"solve_{attempt}.m3p"
    path.write_text(text)
    args = [sys.executable, "-m", "m3pdsl", "solve", str(path), "--time-limit", f"{limit:g}"]
    t0 = time.perf_counter()
    out = {"attempt": attempt, "what": what}
    try:
        proc = subprocess.run(
            args,
            capture_output=True,
            text=True,
            timeout=4 * limit + 60,
            preexec_fn=setup,
            cwd=ROOT,
        )
        out["exit"] = proc.returncode
        out["traceback"] = "Traceback (most recent call last)" in proc.stderr
        said = [ln for ln in (proc.stderr + proc.stdout).splitlines() if ln.strip()]
        out["said"] = said[-1][:300] if proc.returncode and said else ""
        if out["traceback"] or proc.returncode not in range(8):
            out["stderr"] = proc.stderr[-4000:]
            out["text"] = text
    except subprocess.TimeoutExpired as err:
        out["exit"] = "hang"
        out["traceback"] = False
        out["stderr"] = (err.stderr or b"")[-2000:].decode(errors="replace")
        out["text"] = text
    out["seconds"] = time.perf_counter() - t0
    path.unlink(missing_ok=True)
    return out


# ---------------------------------------------------------------------------------------------
# Scale: the front end's cost against the size of its input


def scale_rows() -> list[dict]:
    from m3pdsl.compiler import run_front_end
    from m3pdsl.diagnostics import render_all

    mission = "workspace [0, 1] x [0, 1]\nagent d : uav { start (0, 0) goal (1, 1) }\n"
    run_front_end(mission)

    def best(source: str, repeats: int = 3) -> tuple[float, object]:
        t_best, res = float("inf"), None
        for _ in range(repeats):
            t = time.perf_counter()
            res = run_front_end(source)
            render_all(res.diagnostics, source)
            t_best = min(t_best, time.perf_counter() - t)
        return t_best, res

    rows = []
    for n in (1_000, 10_000, 100_000):
        t, _ = best("# c\n" * n + mission)
        rows.append({"input": f"{n:,} comment lines", "n": n, "seconds": t})
    for n in (100, 1_000, 5_000):
        src = (
            "workspace [0, 100] x [0, 100] "
            + "obstacle a = box (1, 1) .. (2, 2) " * n
            + "agent d : uav { start (0, 0) goal (9, 9) }"
        )
        t, _ = best(src)
        rows.append({"input": f"{n - 1:,} errors on one line", "n": n, "seconds": t})
    return rows


# ---------------------------------------------------------------------------------------------


def _progress(enabled: bool, total: int):
    """A rich progress bar (as `bench.parallel`'s), or a stand-in that does nothing."""
    from contextlib import nullcontext

    if not enabled or not total:
        return nullcontext()
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    return Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
    )


def run_frontend(args) -> tuple[dict, list[dict]]:
    from m3pdsl.bench.parallel import map_unordered

    n = args.count_frontend
    tasks = [
        (args.seed, start, min(start + BATCH, n), args.case_timeout) for start in range(0, n, BATCH)
    ]
    table = {k: Counter() for k in KINDS}
    failures = []
    t0 = time.perf_counter()
    for res in map_unordered(
        frontend_batch, tasks, args.workers, args.progress, f"front end ({n} mutants, batches)"
    ):
        for case in res["cases"]:
            table[case["kind"]][case["outcome"]] += 1
            if case["outcome"] in ("traceback", "malformed", "hang"):
                failures.append(case)
                _print_failure(case)
    return {"seconds": time.perf_counter() - t0, "table": table}, failures


def _print_failure(case: dict) -> None:
    print(
        f"\n=== {case['outcome']}: front-end mutant {case['index']} ({case['kind']}): "
        f"{case['what']}\n--- mutant ---\n{case.get('text', '')[:4000]}\n--- detail ---\n"
        f"{case.get('detail', '')}",
        file=sys.stderr,
    )


def run_solve(args) -> tuple[dict, list[dict]]:
    t0 = time.perf_counter()
    cases = solve_mutants(args.seed, args.count_solve)
    setup = _pdeathsig()
    exits: Counter = Counter()
    failures, seconds, records = [], [], []
    bar = _progress(args.progress, len(cases))
    with tempfile.TemporaryDirectory(prefix="m3p_fuzz_") as tmp, bar as p:
        job = p.add_task(f"solve ({len(cases)} mutants)", total=len(cases)) if p else None
        with ThreadPoolExecutor(max_workers=max(1, args.workers)) as pool:
            futures = [
                pool.submit(solve_case, c, Path(tmp), args.solve_time_limit, setup) for c in cases
            ]
            for fut in as_completed(futures):
                r = fut.result()
                records.append({k: r.get(k) for k in ("attempt", "what", "exit", "said")})
                exits[r["exit"]] += 1
                seconds.append(r["seconds"])
                if r["traceback"] or r["exit"] == "hang" or r["exit"] not in range(8):
                    failures.append(r)
                    print(
                        f"\n=== solve mutant {r['attempt']} (exit {r['exit']}): {r['what']}\n"
                        f"--- mutant ---\n{r.get('text', '')}\n--- stderr ---\n"
                        f"{r.get('stderr', '')}",
                        file=sys.stderr,
                    )
                if p:
                    p.advance(job)
    return {
        "seconds": time.perf_counter() - t0,
        "mutants": len(cases),
        "exits": {str(k): v for k, v in sorted(exits.items(), key=lambda kv: str(kv[0]))},
        "tracebacks": sum(1 for f in failures if f["traceback"]),
        "hangs": exits.get("hang", 0),
        "max_seconds": max(seconds, default=0.0),
        "cases": sorted(records, key=lambda r: r["attempt"]),
    }, failures


EXIT_NAMES = {
    "0": "solved, verified",
    "1": "mission errors",
    "2": "usage",
    "3": "infeasible",
    "4": "time limit",
    "5": "verification failed",
    "6": "solver error",
    "7": "no plan at the discretization",
    "hang": "killed (hang)",
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count-frontend", type=int, default=10_000, metavar="N")
    ap.add_argument("--count-solve", type=int, default=300, metavar="M")
    ap.add_argument("--seed", type=int, default=0, metavar="S")
    ap.add_argument("--workers", type=int, default=2, metavar="W")
    ap.add_argument("--case-timeout", type=float, default=10.0, metavar="SECONDS")
    ap.add_argument("--solve-time-limit", type=float, default=5.0, metavar="SECONDS")
    ap.add_argument("--json", type=Path, help="write the tables (and every failure) as JSON")
    ap.add_argument("--scale", action="store_true", help="also time the front end's scaling")
    ap.add_argument("--show", type=int, metavar="I", help="print front-end mutant I and exit")
    ap.add_argument("--no-progress", dest="progress", action="store_false")
    args = ap.parse_args(argv)
    if min(args.count_frontend, args.count_solve) < 0 or args.workers < 1:
        ap.error("counts must be >= 0 and --workers >= 1")

    if args.show is not None:
        kind, what, text, _ = mutant(args.seed, args.show)
        print(f"# {kind}: {what}\n{text}")
        return 0

    report: dict = {"seed": args.seed, "workers": args.workers, "cpus": os.cpu_count()}
    failures: list[dict] = []
    if args.count_frontend:
        fe, fe_fail = run_frontend(args)
        failures += fe_fail
        report["frontend"] = {
            "seconds": fe["seconds"],
            "table": {k: dict(v) for k, v in fe["table"].items()},
        }
        print(f"\nfront end: {args.count_frontend} mutants in {fe['seconds']:.1f} s")
        print(f"{'kind':<10}" + "".join(f"{o:>13}" for o in OUTCOMES) + f"{'total':>9}")
        totals = Counter()
        for kind in KINDS:
            row = fe["table"][kind]
            totals.update(row)
            print(
                f"{kind:<10}"
                + "".join(f"{row.get(o, 0):>13}" for o in OUTCOMES)
                + f"{sum(row.values()):>9}"
            )
        print(
            f"{'all':<10}"
            + "".join(f"{totals.get(o, 0):>13}" for o in OUTCOMES)
            + f"{sum(totals.values()):>9}"
        )
    if args.count_solve:
        so, so_fail = run_solve(args)
        failures += so_fail
        report["solve"] = so
        print(
            f"\nsolve: {so['mutants']} mutants that pass the checker, `m3p solve --time-limit "
            f"{args.solve_time_limit:g}`, in {so['seconds']:.1f} s (longest {so['max_seconds']:.1f} s)"
        )
        print(f"{'exit':<6}{'meaning':<32}{'count':>7}")
        for code, count in so["exits"].items():
            print(f"{code:<6}{EXIT_NAMES.get(code, '?'):<32}{count:>7}")
        print(f"tracebacks {so['tracebacks']}, hangs {so['hangs']}")
    if args.scale:
        rows = scale_rows()
        report["scale"] = rows
        print(f"\n{'front end on':<28}{'seconds':>10}{'per unit (us)':>15}")
        for r in rows:
            print(f"{r['input']:<28}{r['seconds']:>10.3f}{1e6 * r['seconds'] / r['n']:>15.1f}")
    report["failures"] = failures
    if args.json:
        args.json.write_text(json.dumps(report, indent=2, default=str) + "\n")
    bad = sum(
        report.get("frontend", {}).get("table", {}).get(k, {}).get(o, 0)
        for k in KINDS
        for o in ("traceback", "malformed", "hang")
    ) + (report.get("solve", {}).get("tracebacks", 0) + report.get("solve", {}).get("hangs", 0))
    print(f"\n{'FAILED' if bad else 'passed'}: {bad} tracebacks, malformed results and hangs")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

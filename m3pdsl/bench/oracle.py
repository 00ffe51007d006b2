"""The oracle check of a generated LLMM3P Bench: re-solve every sample's reference mission.

A sample passes when its mission text still checks, its IR is the one the text compiles to, and
the solve agrees with `expected_status`: a plan that verifies against the mission for "solved",
the solver's infeasible for "infeasible". The success rate per family is the benchmark's ceiling
(100% expected): what an ideal model that wrote the reference program would score.

With `programs=True` each sample's `reference_program` (the paper-format Python program) also
runs in the sandbox (`m3pdsl.sandbox.run_program`), its plan verified against the mission: it
passes when it runs, and its solve is infeasible for an infeasible sample or its plan verifies
for a solved one (the `m3p run-python --mission` criterion).
"""

from __future__ import annotations

import json
import os
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

from m3pdsl.bench.generate import FAMILIES, FILES
from m3pdsl.bench.parallel import map_unordered
from m3pdsl.fileio import FileError, iter_lines

ORACLE_TIME_LIMIT = 60.0


def load_samples(bench_dir: str | os.PathLike, split: str | None = None) -> list[dict]:
    """The samples of one split file, or of all of them (the SFT rows, which repeat the first
    GRPO rows, once)."""
    root = Path(bench_dir)
    names = [split] if split is not None else list(FILES)
    if split is not None and split not in FILES:
        raise ValueError(f"unknown split {split!r}; use one of {', '.join(FILES)}")
    seen, out = set(), []
    for name in names:
        path = root / f"{name}.jsonl"
        if not path.exists():
            if split is not None:
                raise FileNotFoundError(f"{path} does not exist")
            continue
        for n, line in iter_lines(path):  # a line at a time, each capped; only regular files
            try:
                rec = json.loads(line)
            except (ValueError, RecursionError):
                raise FileError(f"{path}: line {n} is not JSON") from None
            if not isinstance(rec, dict) or not isinstance(rec.get("id"), str):
                raise FileError(f"{path}: line {n} is not a sample (no `id`)")
            if rec["id"] not in seen:
                seen.add(rec["id"])
                out.append(rec)
    return out


def check_program(rec: dict, mission, time_limit: float = ORACLE_TIME_LIMIT) -> tuple[bool, str]:
    """Run the sample's reference program in the sandbox: (as expected, why not)."""
    from m3pdsl.sandbox import run_program

    res = run_program(rec["reference_program"], mission, time_limit)
    if res["status"] != "ok":
        err = res.get("error") or {}
        return False, f"program {res['status']}: {err.get('message', '')}"[:200]
    infeasible = "infeasible" in (res.get("solve_status") or "")
    if rec["expected_status"] == "infeasible":
        return infeasible, "" if infeasible else f"program solve {res.get('solve_status')}"
    ver = res.get("verification") or {}
    if ver.get("ok"):
        return True, ""
    return False, f"program solve {res.get('solve_status')}, verification failed"[:200]


def check_sample(rec: dict, time_limit: float = ORACLE_TIME_LIMIT, programs: bool = False) -> dict:
    """Re-solve one sample; `ok` when the outcome matches what the sample expects (and, with
    `programs`, `program_ok` for its reference program)."""
    from m3pdsl.backends import SolverError, Status
    from m3pdsl.compiler import compile_text
    from m3pdsl.compiler.lower import LoweringError
    from m3pdsl.diagnostics import MissionError
    from m3pdsl.ir import models as ir
    from m3pdsl.pipeline import solve_mission

    t0 = time.perf_counter()
    out = {"id": rec["id"], "family": rec["family"], "split": rec["split"], "ok": False}
    out["expected"] = rec["expected_status"]
    out["program_ok"] = None
    try:
        mission = compile_text(rec["mission"], rec["id"])
    except MissionError as err:
        return out | {"status": "mission error", "reason": str(err)[:200], "time_s": 0.0}
    if mission != ir.Mission.model_validate_json(rec["ir"]):
        return out | {
            "status": "ir mismatch",
            "reason": "the IR is not the mission's",
            "time_s": 0.0,
        }
    try:
        sol = solve_mission(mission, time_limit=time_limit, threads=1)
    except (SolverError, LoweringError) as err:
        return out | {
            "status": "error",
            "reason": str(err)[:200],
            "time_s": time.perf_counter() - t0,
        }
    if rec["expected_status"] == "infeasible":
        ok = sol.status is Status.INFEASIBLE
    else:
        ok = sol.status.has_solution and sol.verified
    reason = ""
    if not ok:
        reason = sol.message[:200]
        if sol.verdict is not None and not sol.verdict.ok:
            reason = sol.verdict.summary()[:200]
    if programs:
        out["program_ok"], why = check_program(rec, mission, time_limit)
        if not out["program_ok"]:
            reason = f"{reason}; {why}" if reason else why
    return out | {
        "ok": ok,
        "status": sol.status.value,
        "verified": sol.verified,
        "reason": reason,
        "time_s": time.perf_counter() - t0,
    }


def _check(args) -> dict:
    rec, time_limit, programs = args
    return check_sample(rec, time_limit, programs)


def run_oracle(
    bench_dir: str | os.PathLike,
    split: str | None = None,
    *,
    workers: int = 2,
    time_limit: float = ORACLE_TIME_LIMIT,
    programs: bool = False,
    progress: bool = True,
) -> list[dict]:
    """Check every sample of `bench_dir` (or of one split); the per-sample results in order."""
    recs = load_samples(bench_dir, split)
    args = [(r, time_limit, programs) for r in recs]
    results: dict[str, dict] = {}
    for res in map_unordered(_check, args, workers, progress, "oracle"):
        results[res["id"]] = res
    return [results[r["id"]] for r in recs]


def oracle_table(results: list[dict]) -> str:
    """Success rate per family (and in all), with the time the re-solves took."""
    by: dict[str, list[dict]] = defaultdict(list)
    for r in results:
        by[r["family"]].append(r)
    with_programs = any(r["program_ok"] is not None for r in results)
    head = ["family", "samples", "infeasible", "passed", "SR %", "mean s"]
    head += ["program SR %"] if with_programs else []
    rows = []
    order = [f for f in FAMILIES if f in by] + sorted(set(by) - set(FAMILIES))
    for f in [*order, "all"]:
        rs = results if f == "all" else by[f]
        if not rs:
            continue
        passed = sum(r["ok"] for r in rs)
        rows.append(
            [
                f,
                str(len(rs)),
                str(sum(r["expected"] == "infeasible" for r in rs)),
                str(passed),
                f"{100.0 * passed / len(rs):.1f}",
                f"{sum(r['time_s'] for r in rs) / len(rs):.2f}",
            ]
        )
        if with_programs:
            rows[-1].append(f"{100.0 * sum(bool(r['program_ok']) for r in rs) / len(rs):.1f}")
    widths = [max(len(x) for x in col) for col in zip(head, *rows, strict=True)]
    lines = [
        "  ".join(x.ljust(w) for x, w in zip(row, widths, strict=True)) for row in [head, *rows]
    ]
    for r in results:
        if not r["ok"] or r["program_ok"] is False:
            lines.append(
                f"  FAILED {r['id']} ({r['split']}): expected {r['expected']}, got "
                f"{r['status']}: {r['reason']}"
            )
    return "\n".join(lines)


def report(results: list[dict], log: Callable[[str], None] = print) -> bool:
    log(oracle_table(results))
    return all(r["ok"] and r["program_ok"] is not False for r in results)


__all__ = ["check_program", "check_sample", "load_samples", "oracle_table", "report", "run_oracle"]

"""The DSL path and the Python path side by side on generated missions of the 13 bench families.

    python benchmarks/handbook.py [--count N] [--seed S] [--families a,b,...] [--json out.json]

Missions come from `m3pdsl.translate.roundtrip.draw_missions` (`--count` of each family, drawn
from the bench generators with small obstacle and agent counts). Each is solved by the DSL
path (`solve_mission`: regions, lowering, solve, verification, in this process) and by the
Python path (`mission_to_program`, then `m3pdsl.sandbox.run_program`: a sandboxed interpreter
runs the program's handbook calls and `solve_problem`, and its plan is verified against the
mission), one after the other (`m3pdsl.translate.roundtrip.roundtrip`); the solver is warmed
once on a tiny mission first. Both paths solve the same flat MIP through the same
`m3pdsl.backends.solve`, so the statuses must match and the objectives agree (relative
difference `|a - b| / max(1, |a|, |b|)`, at most 1e-6).

The table gives per family: missions, the median wall time of each path (the Python path's
includes translating, starting the sandboxed interpreter and its imports), their ratio (Python
/ DSL), how many statuses match, how many plans verify on both paths, and the largest objective
difference; the last line the same over all missions. Target: the DSL path no slower than the
Python path (median ratio at least 1, in every family and overall).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from frontend import percentile  # noqa: E402
from modalities import _table  # noqa: E402
from uav import WARMUP_TEXT, Progress  # noqa: E402

from m3pdsl.bench.generate import FAMILIES  # noqa: E402
from m3pdsl.compiler import compile_text  # noqa: E402
from m3pdsl.pipeline import solve_mission  # noqa: E402
from m3pdsl.translate.roundtrip import (  # noqa: E402
    OBJECTIVE_RTOL,
    PER_FAMILY,
    draw_missions,
    roundtrip_drawn,
)


def summarize(rows: list[dict]) -> dict:
    dsl = [r["dsl_s"] for r in rows]
    py = [r["python_s"] for r in rows]
    diffs = [r["objective_rel_diff"] for r in rows if r["objective_rel_diff"] is not None]
    dsl_med, py_med = statistics.median(dsl), statistics.median(py)
    return {
        "n": len(rows),
        "dsl_median_s": dsl_med,
        "python_median_s": py_med,
        "dsl_p95_s": percentile(dsl, 95),
        "python_p95_s": percentile(py, 95),
        "python_run_median_s": statistics.median(
            r["python_run_s"] for r in rows if r["python_run_s"] is not None
        )
        if any(r["python_run_s"] is not None for r in rows)
        else None,
        "ratio": py_med / dsl_med if dsl_med > 0 else None,
        "status_match": sum(r["status_match"] for r in rows),
        "both_verified": sum(r["both_verified"] for r in rows),
        "max_objective_rel_diff": max(diffs) if diffs else None,
        "matches": sum(r["match"] for r in rows),
    }


def _s(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def _diff(x: float | None) -> str:
    return "-" if x is None else ("0" if x == 0 else f"{x:.1e}")


def print_table(summary: dict[str, dict], overall: dict) -> None:
    head = [
        "family",
        "n",
        "DSL median s",
        "Python median s",
        "Python/DSL",
        "status match",
        "both verified",
        "max obj rel diff",
    ]
    rows = []
    for f, st in [*summary.items(), ("all", overall)]:
        rows.append(
            [
                f,
                str(st["n"]),
                _s(st["dsl_median_s"]),
                _s(st["python_median_s"]),
                "-" if st["ratio"] is None else f"{st['ratio']:.2f}",
                f"{st['status_match']}/{st['n']}",
                f"{st['both_verified']}/{st['n']}",
                _diff(st["max_objective_rel_diff"]),
            ]
        )
    _table(head, rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--count", type=int, default=PER_FAMILY, help=f"missions per family (default {PER_FAMILY})"
    )
    ap.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    ap.add_argument("--families", default=",".join(FAMILIES), help="(default: all 13)")
    ap.add_argument("--json", type=Path, help="write the records and summaries to this file")
    args = ap.parse_args(argv)
    fams = [f.strip() for f in args.families.split(",") if f.strip()]
    unknown = [f for f in fams if f not in FAMILIES]
    if unknown or not fams:
        ap.error(f"--families: unknown {', '.join(unknown)}; use some of {', '.join(FAMILIES)}")
    if args.count < 1:
        ap.error("--count must be at least 1")

    t0 = time.perf_counter()
    missions = draw_missions(args.count, args.seed, fams)
    print(
        f"{len(missions)} missions ({args.count} per family, seed {args.seed}) drawn in "
        f"{time.perf_counter() - t0:.1f} s"
    )
    t = time.perf_counter()
    try:
        solve_mission(compile_text(WARMUP_TEXT), time_limit=30)
    except Exception as err:
        print(f"warning: warm-up failed: {err}", file=sys.stderr)
    warmup_s = time.perf_counter() - t

    bar = Progress(len(missions))
    records: list[dict] = []
    t_run = time.perf_counter()
    for d in missions:
        r = roundtrip_drawn(d)
        records.append(r)
        same = "match" if r["match"] else "MISMATCH"
        bar.step(f"{d.id} {r['dsl_s']:.2f}s / {r['python_s']:.2f}s {same}")
    bar.close()
    wall = time.perf_counter() - t_run
    print()

    summary = {f: summarize([r for r in records if r["family"] == f]) for f in fams}
    overall = summarize(records)
    print_table(summary, overall)
    ratio = overall["ratio"]
    per_family = [st["ratio"] for st in summary.values() if st["ratio"] is not None]
    met = ratio is not None and ratio >= 1.0 and all(x >= 1.0 for x in per_family)
    print()
    print(
        f"all: {overall['matches']}/{overall['n']} round trips match (status and objective "
        f"within {OBJECTIVE_RTOL:g}), max objective rel diff "
        f"{_diff(overall['max_objective_rel_diff'])}; DSL median {_s(overall['dsl_median_s'])} s, "
        f"Python median {_s(overall['python_median_s'])} s (of which the sandboxed process "
        f"{_s(overall['python_run_median_s'])} s), Python/DSL {_s(ratio)}: target DSL no "
        f"slower than Python {'met' if met else 'MISSED'}"
    )
    bad = [r for r in records if not r["match"]]
    for r in bad:
        print(
            f"  MISMATCH {r['id']}: DSL {r['dsl_status']} {r['dsl_objective']}, Python "
            f"{r['python_status']} {r['python_objective']} (rel diff {r['objective_rel_diff']})"
            + (f": {r['error']}" if r["error"] else "")
        )
    print(f"benchmark wall time {wall:.0f} s")

    if args.json:
        doc = {
            "config": {
                "count": args.count,
                "seed": args.seed,
                "families": fams,
                "objective_rtol": OBJECTIVE_RTOL,
                "python": platform.python_version(),
                "machine": platform.machine(),
                "warmup_s": warmup_s,
                "wall_s": wall,
            },
            "summary": summary,
            "overall": overall,
            "target_met": met,
            "records": records,
        }
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0 if not bad else 1


if __name__ == "__main__":
    raise SystemExit(main())

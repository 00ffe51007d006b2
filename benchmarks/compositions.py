"""Solve seeded multi-modal missions of the paper's eight compositions, joint and sequential side by side.

    python benchmarks/compositions.py [--count N] [--seed S] [--compositions a,b,...]
                                      [--strategies joint,sequential] [--time-limit S]
                                      [--json out.json] [--save-missions DIR]

Missions come from `benchmarks/composition_missions.py` (built as IR, printed, parsed back; see
there for what is drawn; every free point has a witness, so the missions are meant to be
feasible). Each mission is solved with each strategy in turn in the same run (CVXPY + HiGHS):
`joint` is one MIP over all agents and couplings, `sequential` solves the agents one at a time in
the mission's order, each taking the interfaces the earlier ones chose as fixed (the paper's
dataset composition). An exception is recorded (the traceback's last line) and the run goes on.

The first table gives, per composition and strategy: missions, solved (a plan came back),
verified share of all and of those the joint strategy found a plan for, infeasible, time limits,
errors, median / 95th percentile of the total time (text to verdict). Targets (joint strategy):
at least 99% verified among the missions it found a plan for; median total 5 s or less. The
second table groups the sequential failures by the stage that failed (its modality) and the
first words of the reason.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import statistics
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from composition_missions import COMPOSITIONS, GeneratedMission, generate_missions  # noqa: E402
from frontend import percentile  # noqa: E402

from m3pdsl.compiler import compile_text  # noqa: E402
from m3pdsl.pipeline import STRATEGIES, solve_mission  # noqa: E402

TARGET_VERIFIED = 0.99
TARGET_MEDIAN_S = 5.0
REASON_WORDS = 8
STAGES = ("parse", "regions", "compile", "solve", "verify", "total")

WARMUP_TEXT = """workspace [-3, 3] x [-3, 3]
obstacle b = box (-0.5, -0.5) .. (0.5, 0.5)
point h free
agent d : uav { start (-2, -2) goal h }
agent a : arm { links [0.6, 0.5] base h target (2, 2) }
minimize smoothness(d)
"""


def run_one(gm: GeneratedMission, strategy: str, time_limit: float) -> dict:
    """Parse the mission text, solve it with `strategy` and verify; never raises."""
    row: dict = {
        "status": "exception",
        "has_solution": False,
        "verified": False,
        "message": "",
        "failures": [],
        "times_s": {},
    }
    t0 = time.perf_counter()
    try:
        mission = compile_text(gm.text, gm.id)
        t1 = time.perf_counter()
        sol = solve_mission(mission, time_limit=time_limit, strategy=strategy)
        t2 = time.perf_counter()
    except Exception as err:  # a benchmark records every failure and goes on
        row["times_s"]["total"] = time.perf_counter() - t0
        row["message"] = f"{type(err).__name__}: {err}"
        row["traceback"] = traceback.format_exc(limit=8)
        row["traceback_last"] = row["traceback"].strip().splitlines()[-1]
        return row
    times = {"parse": t1 - t0, **sol.times, "total": t2 - t0}
    for k in STAGES:
        times.setdefault(k, 0.0)
    r = sol.result
    row.update(
        {
            "status": sol.status.value,
            "has_solution": sol.plan is not None,
            "verified": sol.verified,
            "message": sol.message,
            "failures": []
            if sol.verdict is None
            else [
                f"{c.name}" + (f" [{c.agent}]" if c.agent else "") + f": {c.detail}"
                for c in sol.verdict.failures()
            ],
            "failed_checks": []
            if sol.verdict is None
            else sorted({c.name for c in sol.verdict.failures()}),
            "times_s": times,
            "objective": None if r is None else r.objective,
            "gap": None if r is None else r.gap,
        }
    )
    return row


def group_stats(missions: list[GeneratedMission], runs: dict, strategy: str) -> dict:
    rows = [runs[m.id][strategy] for m in missions]
    joint_ok = [m for m in missions if runs[m.id].get("joint", {}).get("has_solution")]
    n = len(rows)
    totals = [r["times_s"]["total"] for r in rows if r["status"] != "exception"]
    out = {
        "missions": n,
        "solved": sum(r["has_solution"] for r in rows),
        "verified": sum(r["verified"] for r in rows),
        "verified_share": sum(r["verified"] for r in rows) / n if n else None,
        "joint_feasible": len(joint_ok),
        "verified_of_joint_feasible": (
            sum(runs[m.id][strategy]["verified"] for m in joint_ok) / len(joint_ok)
            if joint_ok
            else None
        ),
        "infeasible": sum(r["status"] == "infeasible" for r in rows),
        "time_limit": sum(r["status"] == "time_limit" for r in rows),
        "unverified_plans": sum(r["has_solution"] and not r["verified"] for r in rows),
        "errors": sum(r["status"] in ("error", "exception", "unbounded") for r in rows),
        "total_median_s": statistics.median(totals) if totals else None,
        "total_p95_s": percentile(totals, 95) if totals else None,
    }
    for st in STAGES[:-1]:
        vals = [r["times_s"][st] for r in rows if st in r["times_s"] and r["status"] != "exception"]
        out[f"{st}_median_s"] = statistics.median(vals) if vals else None
    if strategy == "joint":
        v, med = out["verified_of_joint_feasible"], out["total_median_s"]
        out["targets"] = {
            "verified_of_feasible": {
                "value": v,
                "target": TARGET_VERIFIED,
                "met": v is not None and v >= TARGET_VERIFIED,
            },
            "median_total_s": {
                "value": med,
                "target": TARGET_MEDIAN_S,
                "met": med is not None and med <= TARGET_MEDIAN_S,
            },
        }
    return out


def summarize(missions, runs, compositions, strategies) -> dict:
    out: dict = {}
    for c in [*compositions, "all"]:
        ms = missions if c == "all" else [m for m in missions if m.composition == c]
        if ms:
            out[c] = {s: group_stats(ms, runs, s) for s in strategies}
    return out


_STAGE = re.compile(r"stage (\d+) of (\d+) \(`([^`]*)`\)(?: found no plan with the interfaces)?:? ")


def failure_reason(gm: GeneratedMission, row: dict) -> tuple[str, str]:
    """(stage, reason) of a strategy's failure: the stage as `k/n modality`, the reason as the
    first words of the message with names in backticks blanked."""
    if row["status"] == "exception":
        return "-", "exception: " + (row["message"].splitlines() or [""])[0][:60]
    if row["has_solution"]:
        return "all", "plan not verified: " + ", ".join(row.get("failed_checks", []))
    msg = row["message"]
    m = _STAGE.match(msg)
    stage = "-"
    if m:
        k, n, name = m.groups()
        try:
            modality = gm.mission.agent(name).modality
        except KeyError:
            modality = name
        stage = f"{k}/{n} {modality}"
        msg = msg[m.end() :]
    words = re.sub(r"`[^`]*`", "_", msg).split()
    return stage, f"{row['status']}: " + " ".join(words[:REASON_WORDS])


def sequential_failures(missions, runs) -> dict[str, Counter]:
    out: dict[str, Counter] = {}
    for m in missions:
        r = runs[m.id].get("sequential")
        if r is None or r["verified"]:
            continue
        out.setdefault(m.composition, Counter())[failure_reason(m, r)] += 1
    return out


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f}"


def _s(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def print_summary(summary: dict) -> None:
    head = (
        f"{'composition':<18} {'strategy':<10} {'n':>3} {'solved':>6} {'ver%':>5} "
        f"{'ver%feas':>8} {'infeas':>6} {'tlim':>4} {'unver':>5} {'err':>3} "
        f"{'median s':>8} {'p95 s':>7}  targets (joint)"
    )
    print("ver%: verified of all; ver%feas: verified of the missions the joint strategy solved;")
    print("unver: a plan that failed verification; times: total, text to verdict")
    print(head)
    print("-" * len(head))
    for c, by_s in summary.items():
        if c == "all":
            print("-" * len(head))
        for s, st in by_s.items():
            mark = ""
            if "targets" in st:
                t = st["targets"]
                mark = (
                    f"ver>={100 * TARGET_VERIFIED:g}% "
                    f"{'meets' if t['verified_of_feasible']['met'] else 'MISSES'}, "
                    f"med<={TARGET_MEDIAN_S:g}s "
                    f"{'meets' if t['median_total_s']['met'] else 'MISSES'}"
                )
            print(
                f"{c:<18} {s:<10} {st['missions']:>3} {st['solved']:>6} "
                f"{_pct(st['verified_share']):>5} {_pct(st['verified_of_joint_feasible']):>8} "
                f"{st['infeasible']:>6} {st['time_limit']:>4} {st['unverified_plans']:>5} "
                f"{st['errors']:>3} {_s(st['total_median_s']):>8} {_s(st['total_p95_s']):>7}  "
                f"{mark}"
            )


def print_sequential_failures(groups: dict[str, Counter]) -> None:
    print("where the sequential strategy fails (stage k/n = the k-th agent solved, its modality)")
    if not groups:
        print("  nowhere")
        return
    head = f"{'composition':<18} {'stage':<12} {'n':>3}  reason (first words)"
    print(head)
    print("-" * 100)
    for c, counts in groups.items():
        for (stage, reason), k in counts.most_common():
            print(f"{c:<18} {stage:<12} {k:>3}  {reason}")


def print_joint_findings(missions, runs) -> int:
    """Joint-strategy missions without a verified plan: the mission is feasible by construction,
    so each is either a limit of the library or of the generator's witness."""
    n = 0
    for m in missions:
        r = runs[m.id].get("joint")
        if r is None or r["verified"]:
            continue
        n += 1
        t = r["times_s"].get("total", 0.0)
        print(f"{m.id}: {r['status']} after {t:.1f} s: {r['message'][:300]}")
        for f in r["failures"]:
            print(f"    FAIL {f}")
        if r.get("traceback_last"):
            print(f"    {r['traceback_last']}")
    return n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=20, help="missions per composition (default 20)")
    ap.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    ap.add_argument(
        "--compositions",
        default=",".join(COMPOSITIONS),
        help=f"comma separated (default all: {','.join(COMPOSITIONS)})",
    )
    ap.add_argument(
        "--strategies", default="joint,sequential", help="comma separated (default both)"
    )
    ap.add_argument("--time-limit", type=float, default=60.0, help="per solve, s (default 60)")
    ap.add_argument("--json", type=Path, help="write missions, runs and summary to this file")
    ap.add_argument("--save-missions", type=Path, help="write each mission's text to DIR/ID.m3p")
    ap.add_argument("--no-warmup", action="store_true", help="skip the untimed warm-up solve")
    args = ap.parse_args(argv)
    comps = [c.strip() for c in args.compositions.split(",") if c.strip()]
    bad = [c for c in comps if c not in COMPOSITIONS]
    if bad or not comps:
        ap.error(f"--compositions: unknown {', '.join(bad)}; use {', '.join(COMPOSITIONS)}")
    strategies = [s.strip() for s in args.strategies.split(",") if s.strip()]
    if not strategies or any(s not in STRATEGIES for s in strategies):
        ap.error(f"--strategies: use {' and/or '.join(STRATEGIES)}")
    if args.count < 1 or args.time_limit <= 0:
        ap.error("--count must be at least 1 and --time-limit positive")

    t_gen = time.perf_counter()
    missions = generate_missions(comps, args.count, args.seed)
    gen_s = time.perf_counter() - t_gen
    rejected = sum(m.attempts - 1 for m in missions)
    print(
        f"{len(missions)} missions ({args.count} per composition, seed {args.seed}) generated in "
        f"{gen_s:.1f} s; {rejected} draws rejected by the checker or the generator"
    )
    if args.save_missions:
        args.save_missions.mkdir(parents=True, exist_ok=True)
        for m in missions:
            (args.save_missions / f"{m.id}.m3p").write_text(m.text)

    warmup_s = None
    if not args.no_warmup:
        t = time.perf_counter()
        try:
            solve_mission(compile_text(WARMUP_TEXT), time_limit=30)
        except Exception as err:
            print(f"warning: warm-up failed: {err}", file=sys.stderr)
        warmup_s = time.perf_counter() - t

    runs: dict[str, dict[str, dict]] = {}
    t_run = time.perf_counter()
    for k, m in enumerate(missions):
        runs[m.id] = {}
        parts = []
        for s in strategies:
            r = run_one(m, s, args.time_limit)
            runs[m.id][s] = r
            ver = "ver" if r["verified"] else "NOT verified"
            parts.append(f"{s} {r['status']} {ver} {r['times_s'].get('total', 0.0):.1f}s")
        el = time.perf_counter() - t_run
        print(
            f"[{k + 1}/{len(missions)}] {el:6.0f} s  {m.id}: " + "; ".join(parts),
            file=sys.stderr,
            flush=True,
        )
    wall = time.perf_counter() - t_run
    print()

    summary = summarize(missions, runs, comps, strategies)
    print_summary(summary)
    print()
    groups = sequential_failures(missions, runs) if "sequential" in strategies else {}
    if "sequential" in strategies:
        print_sequential_failures(groups)
        print()
    if "joint" in strategies:
        print("joint strategy, not verified (feasible by construction, so each is a finding):")
        if not print_joint_findings(missions, runs):
            print("  none")
        print()
    print(f"benchmark wall time {wall:.0f} s (time limit {args.time_limit:g} s per solve)")

    if args.json:
        doc = {
            "config": {
                "count": args.count,
                "seed": args.seed,
                "compositions": comps,
                "strategies": strategies,
                "time_limit_s": args.time_limit,
                "backend": "cvxpy",
                "solver": "highs",
                "python": platform.python_version(),
                "machine": platform.machine(),
                "generate_s": gen_s,
                "warmup_s": warmup_s,
                "wall_s": wall,
            },
            "summary": summary,
            "sequential_failures": {
                c: [{"stage": st, "reason": rs, "count": k} for (st, rs), k in cnt.most_common()]
                for c, cnt in groups.items()
            },
            "missions": [{**m.meta(), "text": m.text, "runs": runs[m.id]} for m in missions],
        }
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

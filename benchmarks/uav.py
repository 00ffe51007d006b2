"""Time the whole pipeline (parse, check, regions, compile, solve, verify) on seeded UAV missions.

    python benchmarks/uav.py [--count N] [--seed S] [--3d K] [--pairs cvxpy:highs,pyomo:highs]
    python benchmarks/uav.py --pairs cvxpy:highs:bigm,cvxpy:highs:hull   # formulations side by side
                             [--time-limit S] [--json out.json] [--save-missions DIR]

Missions come from `benchmarks/uav_missions.py` (built as IR, printed, parsed back; see there for
what is drawn). Every mission is run on every backend:solver pair in turn (missions outside, pairs
inside, so that drift of the machine hits all pairs alike); an exception is recorded as an error
and the run goes on. Each pair is warmed once on a tiny mission first (imports, parser build).

Per pair the summary gives the share of missions with a solution and verified, and the median /
95th percentile of each stage, for all missions, one-UAV and multi-UAV ones; `total` is the wall
time from the text to the verdict. Missions that raised are left out of the times. Targets: median
total 1 s or less for one UAV, 3 s or less for several; compile under 10% of solve; every mission
verified.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from frontend import percentile  # noqa: E402
from uav_missions import GeneratedMission, generate_missions  # noqa: E402

from m3pdsl.backends import installed_pairs  # noqa: E402
from m3pdsl.compiler import compile_text  # noqa: E402
from m3pdsl.pipeline import solve_mission  # noqa: E402

DEFAULT_PAIRS = "cvxpy:highs,pyomo:highs"
KNOWN_PAIRS = ("cvxpy:highs", "pyomo:highs", "cvxpy:scip", "pyomo:scip", "pyomo:gurobi")
TARGET_SINGLE_S = 1.0
TARGET_MULTI_S = 3.0
TARGET_COMPILE_RATIO = 0.10
STAGES = ("parse", "regions", "compile", "solve", "total")

WARMUP_TEXT = """workspace [-3, 3] x [-3, 3]
obstacle b = box (-0.5, -0.5) .. (0.5, 0.5)
agent d : uav { start (-2, -2) goal (2, 2) }
"""


class Progress:
    """tqdm where it is installed, else a one-line counter on stderr."""

    def __init__(self, total: int):
        self.total, self.done, self.t0 = total, 0, time.perf_counter()
        try:
            from tqdm import tqdm
        except ImportError:
            self.bar = None
        else:
            self.bar = tqdm(total=total, unit="solve", file=sys.stderr)

    def step(self, label: str) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.set_postfix_str(label)
            self.bar.update(1)
            return
        el = time.perf_counter() - self.t0
        line = f"[{self.done}/{self.total}] {el:6.0f} s  {label}"
        if sys.stderr.isatty():
            print(f"\r{line:<72}", end="", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif sys.stderr.isatty():
            print(file=sys.stderr)


def run_one(
    gm: GeneratedMission,
    backend: str,
    solver: str,
    time_limit: float,
    membership: str | None = None,
) -> dict:
    """Parse the mission text, solve and verify it; never raises. `membership` (bigm or hull)
    appends a `discretize { membership ... }` block, so the formulation is part of the text."""
    row: dict = {"status": "exception", "verified": False, "message": "", "times_s": {}}
    text = gm.text + (f"discretize {{ membership {membership} }}\n" if membership else "")
    t0 = time.perf_counter()
    try:
        mission = compile_text(text, gm.id)
        t1 = time.perf_counter()
        row["times_s"]["parse"] = t1 - t0
        sol = solve_mission(mission, backend=backend, solver=solver, time_limit=time_limit)
        t2 = time.perf_counter()
    except Exception as err:  # a benchmark records every failure and goes on
        row["times_s"]["total"] = time.perf_counter() - t0
        row["message"] = f"{type(err).__name__}: {err}"
        row["traceback"] = traceback.format_exc(limit=6)
        return row
    times = {"parse": t1 - t0, **sol.times, "total": t2 - t0}
    for k in ("regions", "compile", "solve", "verify"):
        times.setdefault(k, 0.0)
    r = sol.result
    row.update(
        {
            "status": sol.status.value,
            "has_solution": sol.status.has_solution,
            "verified": sol.verified,
            "message": sol.message,
            "times_s": times,
            "objective": None if r is None else r.objective,
            "gap": None if r is None else r.gap,
            "strategy": None if r is None else r.strategy,
            "model": None if sol.lowered is None else sol.lowered.model.stats().as_dict(),
            "verdict": None if sol.verdict is None else sol.verdict.summary(),
            "verdict_checks": None if sol.verdict is None else len(sol.verdict.checks),
        }
    )
    return row


def stage_stats(rows: list[dict]) -> dict:
    out: dict = {"n": len(rows)}
    timed = [r for r in rows if r["status"] != "exception"]
    for st in STAGES:
        vals = [r["times_s"][st] for r in timed if st in r["times_s"]]
        out[st] = (
            {"median_s": statistics.median(vals), "p95_s": percentile(vals, 95)} if vals else None
        )
    ratios = [
        r["times_s"]["compile"] / r["times_s"]["solve"]
        for r in timed
        if r["times_s"].get("solve", 0) > 0
    ]
    ratios_rc = [
        (r["times_s"]["compile"] + r["times_s"]["regions"]) / r["times_s"]["solve"]
        for r in timed
        if r["times_s"].get("solve", 0) > 0
    ]
    out["compile_over_solve_median"] = statistics.median(ratios) if ratios else None
    out["regions_compile_over_solve_median"] = statistics.median(ratios_rc) if ratios_rc else None
    if rows:
        out["solution_share"] = sum(bool(r.get("has_solution")) for r in rows) / len(rows)
        out["verified_share"] = sum(r["verified"] for r in rows) / len(rows)
        out["exceptions"] = sum(r["status"] == "exception" for r in rows)
    return out


def summarize(missions: list[GeneratedMission], runs: dict[str, dict[str, dict]]) -> dict:
    out = {}
    for pair, by_id in runs.items():
        rows = [by_id[m.id] for m in missions]
        single = [by_id[m.id] for m in missions if not m.multi]
        multi = [by_id[m.id] for m in missions if m.multi]
        s = {"all": stage_stats(rows), "single": stage_stats(single), "multi": stage_stats(multi)}

        def med_total(g, s=s):
            t = s[g]["total"]
            return None if t is None else t["median_s"]

        ratio = s["all"]["compile_over_solve_median"]
        s["targets"] = {
            "single_median_total_s": {"value": med_total("single"), "target": TARGET_SINGLE_S},
            "multi_median_total_s": {"value": med_total("multi"), "target": TARGET_MULTI_S},
            "compile_over_solve": {"value": ratio, "target": TARGET_COMPILE_RATIO},
            "verified_share": {"value": s["all"].get("verified_share"), "target": 1.0},
        }
        s["targets"]["single_median_total_s"]["met"] = (
            med_total("single") is None or med_total("single") <= TARGET_SINGLE_S
        )
        s["targets"]["multi_median_total_s"]["met"] = (
            med_total("multi") is None or med_total("multi") <= TARGET_MULTI_S
        )
        s["targets"]["compile_over_solve"]["met"] = ratio is not None and (
            ratio < TARGET_COMPILE_RATIO
        )
        s["targets"]["verified_share"]["met"] = s["all"].get("verified_share") == 1.0
        out[pair] = s
    return out


def _fmt_s(st: dict | None, scale: float = 1.0, digits: int = 2) -> str:
    if st is None:
        return "-"
    return f"{st['median_s'] * scale:.{digits}f}/{st['p95_s'] * scale:.{digits}f}"


def _met(flag: bool) -> str:
    return "meets" if flag else "MISSES"


def print_summary(summary: dict) -> None:
    print("median/p95 per stage (parse in ms, the rest in s); total = text to verdict")
    head = (
        f"{'pair':<13} {'group':<7} {'n':>3} {'sol%':>5} {'ver%':>5} {'parse ms':>11} "
        f"{'regions s':>11} {'compile s':>11} {'solve s':>13} {'total s':>13} {'cmp/slv':>8}"
    )
    print(head)
    print("-" * len(head))
    for pair, s in summary.items():
        for g, label in (("all", "all"), ("single", "1 uav"), ("multi", "2-3 uav")):
            st = s[g]
            if st["n"] == 0:
                continue
            ratio = st["compile_over_solve_median"]
            print(
                f"{pair:<13} {label:<7} {st['n']:>3} {100 * st['solution_share']:>5.0f} "
                f"{100 * st['verified_share']:>5.0f} {_fmt_s(st['parse'], 1000, 1):>11} "
                f"{_fmt_s(st['regions'], digits=3):>11} {_fmt_s(st['compile'], digits=3):>11} "
                f"{_fmt_s(st['solve']):>13} {_fmt_s(st['total']):>13} "
                f"{'-' if ratio is None else f'{100 * ratio:.1f}%':>8}"
            )
    print()
    print("targets")
    for pair, s in summary.items():
        t = s["targets"]
        parts = []
        v = t["single_median_total_s"]["value"]
        if v is not None:
            parts.append(
                f"1-uav median total {v:.2f} s (<= {TARGET_SINGLE_S:g} s: "
                f"{_met(t['single_median_total_s']['met'])})"
            )
        v = t["multi_median_total_s"]["value"]
        if v is not None:
            parts.append(
                f"multi-uav median total {v:.2f} s (<= {TARGET_MULTI_S:g} s: "
                f"{_met(t['multi_median_total_s']['met'])})"
            )
        v = t["compile_over_solve"]["value"]
        if v is not None:
            parts.append(
                f"compile/solve median {100 * v:.1f}% (< {100 * TARGET_COMPILE_RATIO:g}%: "
                f"{_met(t['compile_over_solve']['met'])}; with regions "
                f"{100 * s['all']['regions_compile_over_solve_median']:.1f}%)"
            )
        v = t["verified_share"]["value"]
        parts.append(f"verified {100 * v:.0f}% (every mission: {_met(t['verified_share']['met'])})")
        print(f"  {pair}:")
        for p in parts:
            print(f"    {p}")


def print_missions(missions: list[GeneratedMission], runs: dict[str, dict[str, dict]]) -> None:
    pairs = list(runs)
    head = f"{'id':<8} {'uavs':>4} {'obst':>4} {'sty':>3} {'meet':>4}"
    for p in pairs:
        head += f"  {p + ' status':>22} {'ver':>3} {'total s':>7}"
    print(head)
    print("-" * len(head))
    for m in missions:
        line = f"{m.id:<8} {m.n_uavs:>4} {m.n_obstacles:>4} {m.n_styles:>3} "
        line += f"{'yes' if m.shared_goal else '':>4}"
        for p in pairs:
            r = runs[p][m.id]
            tot = r["times_s"].get("total")
            line += (
                f"  {r['status']:>22} {'yes' if r['verified'] else 'NO':>3} "
                f"{'-' if tot is None else f'{tot:.2f}':>7}"
            )
        print(line)


def print_failures(missions: list[GeneratedMission], runs: dict[str, dict[str, dict]]) -> int:
    n = 0
    for m in missions:
        for p, by_id in runs.items():
            r = by_id[m.id]
            if r["verified"]:
                continue
            n += 1
            print(f"{m.id} on {p}: {r['status']}: {r['message']}")
            if r.get("verdict"):
                for line in r["verdict"].splitlines():
                    print(f"    {line}")
            if r.get("traceback"):
                print("    " + r["traceback"].strip().splitlines()[-1])
    return n


def parse_pairs(text: str, ap: argparse.ArgumentParser) -> list[tuple[str, str, str | None]]:
    """BACKEND:SOLVER or BACKEND:SOLVER:MEMBERSHIP (bigm or hull) items, comma separated."""
    out = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        parts = item.split(":")
        if (
            len(parts) not in (2, 3)
            or not all(parts)
            or (len(parts) == 3 and parts[2] not in ("bigm", "hull"))
        ):
            ap.error(f"--pairs: `{item}` is not BACKEND:SOLVER[:bigm|hull] (e.g. {DEFAULT_PAIRS})")
        out.append((parts[0], parts[1], parts[2] if len(parts) == 3 else None))
    if not out:
        ap.error("--pairs: give at least one BACKEND:SOLVER")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=30, help="planar missions (default 30)")
    ap.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    ap.add_argument(
        "--3d", dest="count_3d", type=int, default=0, help="3D missions added (default 0)"
    )
    ap.add_argument(
        "--pairs",
        default=DEFAULT_PAIRS,
        help=f"comma separated BACKEND:SOLVER (default {DEFAULT_PAIRS}; "
        f"also {', '.join(KNOWN_PAIRS[2:])})",
    )
    ap.add_argument("--time-limit", type=float, default=60.0, help="per solve, s (default 60)")
    ap.add_argument("--json", type=Path, help="write missions, runs and summary to this file")
    ap.add_argument("--save-missions", type=Path, help="write each mission's text to DIR/ID.m3p")
    ap.add_argument("--no-warmup", action="store_true", help="skip the untimed warm-up solves")
    args = ap.parse_args(argv)
    if args.count < 0 or args.count_3d < 0 or args.count + args.count_3d < 1:
        ap.error("--count and --3d must be non-negative and give at least one mission")
    if args.time_limit <= 0:
        ap.error("--time-limit must be positive")
    pairs = parse_pairs(args.pairs, ap)
    installed = {f"{b}:{s}" for b, s in installed_pairs()}
    for b, s, _ in pairs:
        if f"{b}:{s}" not in installed:
            print(f"warning: {b}:{s} is not installed here; its runs will fail", file=sys.stderr)

    t_gen = time.perf_counter()
    missions = generate_missions(args.count, args.seed, args.count_3d)
    gen_s = time.perf_counter() - t_gen
    rejected = sum(m.attempts - 1 for m in missions)
    print(
        f"{len(missions)} missions (seed {args.seed}) generated in {gen_s:.1f} s; "
        f"{rejected} draws rejected by the checker or the generator"
    )
    if args.save_missions:
        args.save_missions.mkdir(parents=True, exist_ok=True)
        for m in missions:
            (args.save_missions / f"{m.id}.m3p").write_text(m.text)

    warmup = {}
    if not args.no_warmup:
        for b, s, _ in {(b, s, None) for b, s, _ in pairs}:
            t = time.perf_counter()
            try:
                solve_mission(compile_text(WARMUP_TEXT), backend=b, solver=s, time_limit=30)
            except Exception as err:
                print(f"warning: warm-up on {b}:{s} failed: {err}", file=sys.stderr)
            warmup[f"{b}:{s}"] = time.perf_counter() - t

    def key_of(b: str, s: str, mem: str | None) -> str:
        return f"{b}:{s}" + (f":{mem}" if mem else "")

    runs: dict[str, dict[str, dict]] = {key_of(*p): {} for p in pairs}
    bar = Progress(len(missions) * len(pairs))
    t_run = time.perf_counter()
    for m in missions:
        for b, s, mem in pairs:
            key = key_of(b, s, mem)
            r = run_one(m, b, s, args.time_limit, mem)
            runs[key][m.id] = r
            bar.step(f"{m.id} {key} {r['status']} {r['times_s'].get('total', 0):.1f}s")
    bar.close()
    wall = time.perf_counter() - t_run
    print()

    summary = summarize(missions, runs)
    print_summary(summary)
    print()
    print_missions(missions, runs)
    print()
    print("not verified:")
    if not print_failures(missions, runs):
        print("  none")
    print()
    slow = sorted(
        (
            (r["times_s"].get("total", 0.0), m.id, p)
            for p, by in runs.items()
            for m in missions
            for r in [by[m.id]]
        ),
        reverse=True,
    )[:5]
    print("slowest: " + ", ".join(f"{i} on {p} {t:.1f} s" for t, i, p in slow))
    print(f"benchmark wall time {wall:.0f} s (time limit {args.time_limit:g} s per solve)")

    if args.json:
        doc = {
            "config": {
                "count": args.count,
                "count_3d": args.count_3d,
                "seed": args.seed,
                "pairs": list(runs),
                "time_limit_s": args.time_limit,
                "python": platform.python_version(),
                "machine": platform.machine(),
                "generate_s": gen_s,
                "warmup_s": warmup,
                "wall_s": wall,
            },
            "summary": summary,
            "missions": [
                {**m.meta(), "text": m.text, "runs": {p: runs[p][m.id] for p in runs}}
                for m in missions
            ],
        }
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Solve and verify seeded single-modality missions (arm, biped, fingers, gripper); print tables.

    python benchmarks/modalities.py [--count N] [--seed S] [--modalities arm,biped,fingers,gripper]
                                    [--time-limit S] [--json OUT] [--save-missions DIR]
                                    [--facets-sweep] [--backend cvxpy] [--solver highs]

Missions come from `benchmarks/modality_missions.py` (built as IR, printed, parsed back; see there
for what is drawn), `--count` of each modality. Each is timed from its text to the verdict: parse
and check, then `solve_mission` (regions, compile, solve, verify); an exception is recorded and the
run goes on. The solver is warmed once on a tiny mission first.

The summary table gives per modality how many missions solved, came back infeasible, hit the time
limit or failed otherwise (`err`: solver errors and exceptions), the share of solved missions that
verified and of all missions, the median and 95th percentile of the total (text to verdict) and of
the solve time, and the median of compile / solve. Targets, marked `ok` or `MISS` in the table:
median total 1 s or less for arm and fingers, 3 s or less for biped and gripper; every solved
mission verified. For arms and grippers each run also records the largest relative link-length
error of the relaxed chain and how far projecting it onto exact lengths moves the tip (the
verdict's `link_length` and `projection` values).

`--facets-sweep` re-solves every arm mission with `facets` 8, 12, 16 and 24 written into the
mission and tabulates the link-length error against the bound `1/cos(pi/N) - 1`, the tip shift,
how many solved and verified, and the median solve time.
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

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from frontend import percentile  # noqa: E402
from modality_missions import MODALITIES, GeneratedMission, generate_missions  # noqa: E402
from uav import WARMUP_TEXT, Progress  # noqa: E402

from m3pdsl.compiler import compile_text  # noqa: E402
from m3pdsl.compiler.printer import mission_to_text  # noqa: E402
from m3pdsl.pipeline import solve_mission  # noqa: E402
from m3pdsl.primitives.ik import length_error_bound  # noqa: E402

TARGET_MEDIAN_S = {"arm": 1.0, "fingers": 1.0, "biped": 3.0, "gripper": 3.0}
TARGET_VERIFIED = 1.0
SWEEP_FACETS = (8, 12, 16, 24)
FAILURE_TEXTS = 3  # how many failing missions to print in full


def _chain_errors(gm: GeneratedMission, sol) -> dict:
    """Largest relative link-length error and projection tip shift of the (single) chain: the
    verdict's values, else recomputed from the plan's pivots."""
    out: dict = {}
    if sol.verdict is not None:
        for c in sol.verdict.checks:
            if c.name == "link_length" and c.value is not None:
                out["link_error"] = max(out.get("link_error", 0.0), c.value)
            elif c.name == "projection" and c.value is not None:
                out["tip_shift"] = max(out.get("tip_shift", 0.0), c.value)
    if "link_error" not in out and sol.plan is not None and sol.plan.arms:
        from m3pdsl.verify.arm import project_chain

        for name, arm in sol.plan.arms.items():
            links = np.asarray(gm.mission.agent(name).links, float)
            P = arm.pivots
            real = np.linalg.norm(np.diff(P, axis=0), axis=1)
            out["link_error"] = float(np.abs(real / links - 1.0).max())
            proj = project_chain(P, links)
            if proj is not None:
                out["tip_shift"] = float(np.linalg.norm(proj[-1] - P[-1]))
    return out


def run_one(gm: GeneratedMission, text: str, backend, solver, time_limit: float) -> dict:
    """Parse `text`, solve and verify it; never raises."""
    row: dict = {"status": "exception", "has_solution": False, "verified": False, "message": ""}
    row["times_s"] = {}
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
        row["traceback"] = traceback.format_exc(limit=8)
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
            "model": None if sol.lowered is None else sol.lowered.model.stats().as_dict(),
            "failures": []
            if sol.verdict is None
            else [
                {"name": c.name, "agent": c.agent, "detail": c.detail, "value": c.value}
                for c in sol.verdict.failures()
            ],
            **_chain_errors(gm, sol),
        }
    )
    return row


def _med_p95(vals: list[float]) -> dict | None:
    return {"median": statistics.median(vals), "p95": percentile(vals, 95)} if vals else None


def summarize(modality: str, rows: list[dict]) -> dict:
    n = len(rows)
    solved = [r for r in rows if r["has_solution"]]
    timed = [r for r in rows if r["status"] != "exception"]
    ratios = [
        r["times_s"]["compile"] / r["times_s"]["solve"]
        for r in timed
        if r["times_s"].get("solve", 0) > 0
    ]
    out = {
        "missions": n,
        "solved": len(solved),
        "infeasible": sum(r["status"] == "infeasible" for r in rows),
        "time_limit": sum(r["status"] == "time_limit" for r in rows),
        "errors": sum(r["status"] in ("error", "exception", "unbounded") for r in rows),
        "verified": sum(r["verified"] for r in rows),
        "verified_of_solved": sum(r["verified"] for r in solved) / len(solved) if solved else None,
        "verified_of_all": sum(r["verified"] for r in rows) / n if n else None,
        "total_s": _med_p95([r["times_s"]["total"] for r in timed]),
        "solve_s": _med_p95([r["times_s"]["solve"] for r in timed if "solve" in r["times_s"]]),
        "compile_over_solve_median": statistics.median(ratios) if ratios else None,
    }
    errs = [r["link_error"] for r in solved if "link_error" in r]
    if errs:
        out["link_error_max"] = max(errs)
        out["tip_shift_max"] = max(r.get("tip_shift", 0.0) for r in solved)
    med = out["total_s"]["median"] if out["total_s"] else None
    out["targets"] = {
        "median_total_s": {
            "value": med,
            "target": TARGET_MEDIAN_S[modality],
            "met": med is not None and med <= TARGET_MEDIAN_S[modality],
        },
        "verified_of_solved": {
            "value": out["verified_of_solved"],
            "target": TARGET_VERIFIED,
            "met": out["verified_of_solved"] == TARGET_VERIFIED,
        },
    }
    return out


def _mark(flag: bool) -> str:
    return "ok" if flag else "MISS"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}%"


def _s(st: dict | None, key: str) -> str:
    return "-" if st is None else f"{st[key]:.2f}"


def print_summary(summary: dict[str, dict]) -> None:
    head = [
        "modality",
        "missions",
        "solved",
        "infeas",
        "t-limit",
        "err",
        "ver/solved",
        "ver/all",
        "total med s",
        "total p95 s",
        "solve med s",
        "solve p95 s",
        "cmp/slv",
    ]
    rows = []
    for mod, s in summary.items():
        t = s["targets"]
        med = t["median_total_s"]
        rows.append(
            [
                mod,
                str(s["missions"]),
                str(s["solved"]),
                str(s["infeasible"]),
                str(s["time_limit"]),
                str(s["errors"]),
                f"{_pct(s['verified_of_solved'])} {_mark(t['verified_of_solved']['met'])}",
                _pct(s["verified_of_all"]),
                "-"
                if med["value"] is None
                else f"{med['value']:.2f} {_mark(med['met'])} (<={med['target']:g})",
                _s(s["total_s"], "p95"),
                _s(s["solve_s"], "median"),
                _s(s["solve_s"], "p95"),
                "-"
                if s["compile_over_solve_median"] is None
                else f"{100 * s['compile_over_solve_median']:.1f}%",
            ]
        )
    _table(head, rows)
    print(
        "total = text to verdict (parse, check, regions, compile, solve, verify); targets: median "
        "total <= 1 s (arm, fingers), <= 3 s (biped, gripper), 100% of solved verified"
    )
    chains = {m: s for m, s in summary.items() if "link_error_max" in s}
    for m, s in chains.items():
        print(
            f"{m}: largest relative link-length error {100 * s['link_error_max']:.2f}%, "
            f"largest projection tip shift {s['tip_shift_max']:.4f} (default facets)"
        )


def _table(head: list[str], rows: list[list[str]]) -> None:
    w = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    print("| " + " | ".join(h.ljust(w[i]) for i, h in enumerate(head)) + " |")
    print("|" + "|".join("-" * (x + 2) for x in w) + "|")
    for r in rows:
        print(
            "| " + " | ".join(c.rjust(w[i]) if i else c.ljust(w[i]) for i, c in enumerate(r)) + " |"
        )


def with_facets(gm: GeneratedMission, facets: int) -> str:
    """The mission's text with `facets` written into its arm."""
    agents = [
        a.model_copy(update={"facets": facets}) if a.modality == "arm" else a
        for a in gm.mission.agents
    ]
    return mission_to_text(gm.mission.model_copy(update={"agents": agents}))


def sweep_summary(rows_by_facets: dict[int, list[dict]]) -> list[dict]:
    out = []
    for f, rows in rows_by_facets.items():
        solved = [r for r in rows if r["has_solution"]]
        errs = [r["link_error"] for r in solved if "link_error" in r]
        tips = [r["tip_shift"] for r in solved if "tip_shift" in r]
        solve = [r["times_s"]["solve"] for r in rows if "solve" in r["times_s"]]
        out.append(
            {
                "facets": f,
                "bound": length_error_bound(f),
                "missions": len(rows),
                "solved": len(solved),
                "verified": sum(r["verified"] for r in solved),
                "link_error_median": statistics.median(errs) if errs else None,
                "link_error_max": max(errs) if errs else None,
                "tip_shift_median": statistics.median(tips) if tips else None,
                "tip_shift_max": max(tips) if tips else None,
                "solve_median_s": statistics.median(solve) if solve else None,
                "total_median_s": statistics.median(r["times_s"]["total"] for r in rows),
            }
        )
    return out


def print_sweep(sweep: list[dict]) -> None:
    def pct(x):
        return "-" if x is None else f"{100 * x:.2f}%"

    def num(x, d=4):
        return "-" if x is None else f"{x:.{d}f}"

    head = [
        "facets",
        "bound",
        "solved",
        "verified",
        "link err med",
        "link err max",
        "tip shift med",
        "tip shift max",
        "solve med s",
        "total med s",
    ]
    rows = [
        [
            str(s["facets"]),
            pct(s["bound"]),
            f"{s['solved']}/{s['missions']}",
            f"{s['verified']}/{s['solved']}",
            pct(s["link_error_median"]),
            pct(s["link_error_max"]),
            num(s["tip_shift_median"]),
            num(s["tip_shift_max"]),
            num(s["solve_median_s"], 2),
            num(s["total_median_s"], 2),
        ]
        for s in sweep
    ]
    _table(head, rows)
    print("link err: largest relative link-length error of the relaxed chain per mission")


def print_failures(missions: list[GeneratedMission], runs: dict[str, dict]) -> int:
    bad = [m for m in missions if not runs[m.id]["verified"]]
    for m in bad:
        r = runs[m.id]
        print(f"{m.id}: {r['status']}: {r['message']}")
        for c in r.get("failures", []):
            print(f"    FAIL {c['name']}: {c['detail']}")
        if r.get("traceback"):
            print("    " + r["traceback"].strip().splitlines()[-1])
    for m in bad[:FAILURE_TEXTS]:
        print(f"\n--- {m.id} ({runs[m.id]['status']})")
        print(m.text.rstrip())
    return len(bad)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=20, help="missions per modality (default 20)")
    ap.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    ap.add_argument(
        "--modalities", default=",".join(MODALITIES), help=f"(default {','.join(MODALITIES)})"
    )
    ap.add_argument("--time-limit", type=float, default=60.0, help="per solve, s (default 60)")
    ap.add_argument("--backend", default=None, help="default: the pipeline's (cvxpy)")
    ap.add_argument("--solver", default=None, help="default: the pipeline's (highs)")
    ap.add_argument("--json", type=Path, help="write missions, runs and summaries to this file")
    ap.add_argument("--save-missions", type=Path, help="write each mission's text to DIR/ID.m3p")
    ap.add_argument(
        "--facets-sweep",
        action="store_true",
        help=f"re-solve the arm missions with facets {', '.join(map(str, SWEEP_FACETS))}",
    )
    args = ap.parse_args(argv)
    mods = [m.strip() for m in args.modalities.split(",") if m.strip()]
    unknown = [m for m in mods if m not in MODALITIES]
    if unknown or not mods:
        ap.error(f"--modalities: unknown {', '.join(unknown)}; use some of {', '.join(MODALITIES)}")
    if args.count < 1:
        ap.error("--count must be at least 1")
    if args.time_limit <= 0:
        ap.error("--time-limit must be positive")

    t_gen = time.perf_counter()
    missions = {m: generate_missions(m, args.count, args.seed) for m in mods}
    gen_s = time.perf_counter() - t_gen
    flat = [gm for ms in missions.values() for gm in ms]
    rejected = sum(gm.attempts - 1 for gm in flat)
    print(
        f"{len(flat)} missions (seed {args.seed}, {args.count} per modality) generated in "
        f"{gen_s:.1f} s; {rejected} draws rejected by the checker or the generator"
    )
    if args.save_missions:
        args.save_missions.mkdir(parents=True, exist_ok=True)
        for gm in flat:
            (args.save_missions / f"{gm.id}.m3p").write_text(gm.text)

    t = time.perf_counter()
    try:
        solve_mission(compile_text(WARMUP_TEXT), args.backend, args.solver, time_limit=30)
    except Exception as err:
        print(f"warning: warm-up failed: {err}", file=sys.stderr)
    warmup_s = time.perf_counter() - t

    sweep_arms = args.facets_sweep and "arm" in missions
    total = len(flat) + (len(missions["arm"]) * len(SWEEP_FACETS) if sweep_arms else 0)
    bar = Progress(total)
    runs: dict[str, dict] = {}
    t_run = time.perf_counter()
    for gm in flat:
        r = run_one(gm, gm.text, args.backend, args.solver, args.time_limit)
        runs[gm.id] = r
        ver = "verified" if r["verified"] else "NOT verified"
        bar.step(f"{gm.id} {r['status']} {ver} {r['times_s'].get('total', 0):.2f}s")
    sweep_rows: dict[int, list[dict]] = {}
    if sweep_arms:
        for f in SWEEP_FACETS:
            sweep_rows[f] = []
            for gm in missions["arm"]:
                r = run_one(gm, with_facets(gm, f), args.backend, args.solver, args.time_limit)
                r["id"] = gm.id
                sweep_rows[f].append(r)
                bar.step(f"{gm.id} facets {f} {r['status']} {r['times_s'].get('total', 0):.2f}s")
    bar.close()
    wall = time.perf_counter() - t_run
    print()

    summary = {m: summarize(m, [runs[gm.id] for gm in ms]) for m, ms in missions.items()}
    print_summary(summary)
    sweep = None
    if sweep_arms:
        sweep = sweep_summary(sweep_rows)
        print()
        print(f"arm link-length error against rotation facets ({len(missions['arm'])} missions)")
        print_sweep(sweep)
    print()
    print("not verified:")
    if not print_failures(flat, runs):
        print("  none")
    for f, rows in sweep_rows.items():
        for r in rows:
            if not r["verified"]:
                print(f"facets {f}: {r['id']}: {r['status']}: {r['message']}")
                for c in r.get("failures", []):
                    print(f"    FAIL {c['name']}: {c['detail']}")
    print()
    slow = sorted(((runs[gm.id]["times_s"].get("total", 0.0), gm.id) for gm in flat), reverse=True)
    print("slowest: " + ", ".join(f"{i} {s:.1f} s" for s, i in slow[:5]))
    print(f"benchmark wall time {wall:.0f} s (time limit {args.time_limit:g} s per solve)")

    if args.json:
        doc = {
            "config": {
                "count": args.count,
                "seed": args.seed,
                "modalities": mods,
                "backend": args.backend,
                "solver": args.solver,
                "time_limit_s": args.time_limit,
                "facets_sweep": list(SWEEP_FACETS) if sweep_arms else None,
                "python": platform.python_version(),
                "machine": platform.machine(),
                "generate_s": gen_s,
                "warmup_s": warmup_s,
                "wall_s": wall,
            },
            "summary": summary,
            "facets_sweep": sweep,
            "missions": [{**gm.meta(), "text": gm.text, "run": runs[gm.id]} for gm in flat],
            "facets_sweep_runs": {str(f): rows for f, rows in sweep_rows.items()},
        }
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Witnessed missions through the pipeline: every one has a plan, so none may come back infeasible.

    python benchmarks/witness.py [--per-family 24] [--seed 0] [--families a,b,...]
                                 [--time-limit 60] [--workers 2] [--threads N] [--budget S]
                                 [--out out/witness] [--json OUT]

Each mission comes from `m3pdsl.bench.witness` with a witness plan built without our MIP (OMPL
paths smoothed into C2 Bezier segments, sampled exact arm chains, walked footsteps, sampled
force-closure contacts) that `verify_mission` accepts. Each is then solved with the pipeline's
defaults (CVXPY + HiGHS) and `--time-limit`, in killable worker processes
(`m3pdsl.lm.pool.KillablePool`; a worker past twice the limit plus two minutes is killed and
counts as `other`), and classified:

* solved: a plan that verified (`OPTIMAL` or `FEASIBLE`);
* no plan: `no plan at this discretization` (`Status.NO_PLAN`);
* infeasible: `Status.INFEASIBLE`, a false infeasible (the witness is a plan): must be 0;
* time limit: no solution within the limit;
* other: a plan that failed verification, a solver error, an exception, a killed worker.

Missions are handed out index by index over the families, so `--budget S` (stop after S seconds
of wall time, what is unfinished is dropped) keeps the families balanced. The table gives per
family the counts and the median and 95th percentile of the solve time (lowering, solve and
verification, as the pipeline measures from the mission IR). Every mission not solved and
verified is written to `OUT/<outcome>/<id>.m3p` (its header says what the solve answered) with
its witness in `<id>.witness.json`, so `m3p solve OUT/<outcome>/<id>.m3p` reproduces it.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from m3pdsl.bench.witness import FAMILIES, OUTCOMES, solve_witnessed, summarize  # noqa: E402
from m3pdsl.lm.pool import KillablePool  # noqa: E402

COLUMNS = (
    ("family", "family"),
    ("missions", "missions"),
    ("solved", "solved+verified"),
    ("no_plan", "no plan at discr."),
    ("infeasible", "infeasible (must be 0)"),
    ("time_limit", "time limit"),
    ("other", "other"),
    ("median_s", "median s"),
    ("p95_s", "p95 s"),
)


def table(summary: list[dict]) -> str:
    rows = []
    for s in summary:
        s = dict(s, other=s["verify_failed"] + s["error"])
        rows.append(
            [
                f"{s[k]:.2f}" if isinstance(s[k], float) else ("-" if s[k] is None else str(s[k]))
                for k, _ in COLUMNS
            ]
        )
    head = [h for _, h in COLUMNS]
    widths = [max(len(x) for x in col) for col in zip(head, *rows, strict=True)]
    lines = ["  ".join(x.ljust(w) for x, w in zip(r, widths, strict=True)) for r in [head, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    if len(lines) > 3:
        lines.insert(len(lines) - 1, lines[1])
    return "\n".join(lines)


def save_failure(row: dict, out: Path) -> Path:
    """The mission text under `out/<outcome>/`, with what the solve said, and its witness."""
    folder = out / row["outcome"]
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{row['id']}.m3p"
    said = " ".join(str(row.get("message", "")).split())[:400]
    header = f"# pipeline: {row.get('status')} after {row.get('solve_s', 0):.1f} s: {said}\n"
    for f in row.get("failures", [])[:5]:
        header += f"# verify: {' '.join(f.split())[:300]}\n"
    path.write_text(header + row["text"])
    (folder / f"{row['id']}.witness.json").write_text(
        json.dumps({"how": row["how"], **row["witness"]}) + "\n"
    )
    return path


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("m3pdsl", "numpy", "cvxpy", "highspy", "drake", "ompl"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-family", type=int, default=24, help="missions per family (24: 312)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--families", default=None, help=f"comma separated (default all: {FAMILIES})")
    ap.add_argument("--time-limit", type=float, default=60.0, help="per solve, s (default 60)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--threads", type=int, default=None, help="solver threads (default: its own)")
    ap.add_argument("--budget", type=float, default=None, help="stop after this many s of wall")
    ap.add_argument("--out", type=Path, default=Path("out/witness"), help="failing missions here")
    ap.add_argument("--json", type=Path, default=None, help="write every row and the table here")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)

    families = FAMILIES if args.families is None else tuple(args.families.split(","))
    bad = [f for f in families if f not in FAMILIES]
    if bad:
        ap.error(f"unknown families {bad}; use {', '.join(FAMILIES)}")
    tasks = [
        (f, args.seed, i, args.time_limit, args.threads)
        for i in range(args.per_family)
        for f in families
    ]
    rows: list[dict] = []
    t0 = time.perf_counter()
    stopped = False
    pool = KillablePool(args.workers, timeout=2 * args.time_limit + 120)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    bar = Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        disable=args.no_progress,
    )
    try:
        with bar:
            job = bar.add_task("witnessed missions", total=len(tasks))
            for idx, outcome, value in pool.imap(solve_witnessed, tasks):
                family, _, index, _, _ = tasks[idx]
                if outcome == "ok":
                    row = value
                else:
                    row = {
                        "family": family,
                        "index": index,
                        "outcome": "error",
                        "status": outcome,
                        "message": str(value)[:1000],
                    }
                rows.append(row)
                bar.advance(job)
                if row["outcome"] == "infeasible":
                    bar.console.print(f"[red]false infeasible[/red]: {family} {index}")
                if args.budget is not None and time.perf_counter() - t0 > args.budget:
                    stopped = True
                    break
    finally:
        pool.close()
    wall = time.perf_counter() - t0

    rows.sort(key=lambda r: (FAMILIES.index(r["family"]), r["index"]))
    no_witness = [r for r in rows if r["outcome"] == "no_witness"]
    counted = [r for r in rows if r["outcome"] != "no_witness"]
    summary = summarize(counted, families)
    print(table(summary))
    note = f"{len(counted)} witnessed missions in {wall:.0f} s wall, {args.workers} workers"
    if stopped:
        note += f" (budget {args.budget:g} s reached: {len(tasks) - len(rows)} not run)"
    print(note)
    failures = [r for r in counted if r["outcome"] != "solved"]
    for r in failures:
        where = save_failure(r, args.out) if "text" in r else "(no text: the worker died)"
        said = " ".join(str(r.get("message", "")).split())[:160]
        print(f"  {r['outcome']:<13} {r.get('id', r['family'] + ' ' + str(r['index']))}  {where}")
        print(f"      {r.get('status')}: {said}")
    for r in no_witness:
        print(f"  no witness    {r['family']} {r['index']}: {r['message'][:200]}")
    if args.json:
        doc = {
            "config": {
                "per_family": args.per_family,
                "seed": args.seed,
                "families": list(families),
                "time_limit_s": args.time_limit,
                "workers": args.workers,
                "threads": args.threads,
                "budget_s": args.budget,
            },
            "wall_s": round(wall, 1),
            "versions": _versions(),
            "outcomes": list(OUTCOMES),
            "summary": summary,
            "rows": rows,
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 1 if any(r["outcome"] == "infeasible" for r in counted) else 0


if __name__ == "__main__":
    raise SystemExit(main())

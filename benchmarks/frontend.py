"""Time the front end (parse + check) on every mission of the corpus.

    python benchmarks/frontend.py [--repeat N] [--json out.json] [--filter SUBSTRING]

Each mission is run once untimed (so the Lark parser is built and caches are warm), then N
times; the table gives its median and 95th percentile in milliseconds, and the last line the
median over missions of the per-mission medians. Target: 2 ms or less.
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
sys.path.insert(0, str(ROOT / "tests"))

from missions_corpus import all_cases  # noqa: E402

from m3pdsl.compiler import run_front_end  # noqa: E402

TARGET_MS = 2.0


def percentile(values: list[float], q: float) -> float:
    """Linear-interpolation percentile (q in [0, 100]) of a non-empty list."""
    xs = sorted(values)
    if len(xs) == 1:
        return xs[0]
    k = (len(xs) - 1) * q / 100
    lo = int(k)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


def time_mission(source: str, name: str, repeat: int) -> list[float]:
    run_front_end(source, name)  # warm: builds the parser, fills caches
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        run_front_end(source, name)
        out.append((time.perf_counter() - t0) * 1000)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=50, help="timed runs per mission (default 50)")
    ap.add_argument("--json", type=Path, help="write the results to this JSON file")
    ap.add_argument("--filter", default="", help="only missions whose path contains this")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")

    t_build = time.perf_counter()
    run_front_end("workspace [0, 1] x [0, 1]\n")
    build_ms = (time.perf_counter() - t_build) * 1000

    rows = []
    for case in all_cases():
        rel = case.path.relative_to(ROOT / "tests" / "missions").as_posix()
        if args.filter not in rel:
            continue
        source = case.source
        times = time_mission(source, str(case.path), args.repeat)
        res = run_front_end(source, str(case.path))
        first_error = next((d.code for d in res.diagnostics if d.is_error), None)
        rows.append(
            {
                "mission": rel,
                "expect": case.expect if case.valid else f"error {case.code}",
                "outcome": "ok" if res.ok else f"error {first_error}",
                "lines": source.count("\n") + (0 if source.endswith("\n") else 1),
                "bytes": len(source.encode()),
                "median_ms": statistics.median(times),
                "p95_ms": percentile(times, 95),
                "min_ms": min(times),
            }
        )
    if not rows:
        print("no missions matched", file=sys.stderr)
        return 1

    width = max(len(r["mission"]) for r in rows)
    print(f"{'mission':<{width}}  {'lines':>5}  {'median ms':>9}  {'p95 ms':>8}  outcome")
    for r in rows:
        print(
            f"{r['mission']:<{width}}  {r['lines']:>5}  {r['median_ms']:>9.3f}  "
            f"{r['p95_ms']:>8.3f}  {r['outcome']}"
        )

    def med(sel):
        vals = [r["median_ms"] for r in rows if sel(r)]
        return statistics.median(vals) if vals else None

    overall = med(lambda r: True)
    summary = {
        "missions": len(rows),
        "repeat": args.repeat,
        "parser_build_ms": build_ms,
        "median_ms": overall,
        "median_ms_valid": med(lambda r: not r["expect"].startswith("error")),
        "median_ms_semantic_errors": med(
            lambda r: r["expect"].startswith("error") and not r["expect"].startswith("error E1")
        ),
        "median_ms_syntax_errors": med(lambda r: r["expect"].startswith("error E1")),
        "max_median_ms": max(r["median_ms"] for r in rows),
        "target_ms": TARGET_MS,
        "meets_target": overall <= TARGET_MS,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print()
    print(f"first call (parser build) {build_ms:.1f} ms")
    for key, label in [
        ("median_ms_valid", "valid missions"),
        ("median_ms_semantic_errors", "semantic errors"),
        ("median_ms_syntax_errors", "syntax errors (E1xx)"),
    ]:
        if summary[key] is not None:
            print(f"median over {label}: {summary[key]:.3f} ms")
    verdict = "meets" if summary["meets_target"] else "MISSES"
    print(
        f"overall median over {len(rows)} missions: {overall:.3f} ms "
        f"({verdict} the {TARGET_MS:g} ms target)"
    )
    if args.json:
        args.json.write_text(json.dumps({"summary": summary, "missions": rows}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

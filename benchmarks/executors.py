"""The same bench samples and answers through the local pool and through Ray (issue 27).

    python benchmarks/executors.py [--samples 100] [--answers 200] [--workers 1 2]
                                   [--families footstep,finger-selection,...] [--seed 0]
                                   [--json executors.json]

Generates the first `--samples` samples of the plan (the grpo split, of `--families`) and
scores `--answers` answers (each sample's own reference answer, cycled) through the local
executor (`LocalExecutor`, the `KillablePool` of `m3p eval`) and through `RayExecutor` on a local
Ray head started here, with each worker count. Every executor is warmed (its workers started and
the solver stack imported) before it is timed, so the figures are the steady state of a long
run. Reported for each: wall time, throughput, the median task time (measured inside the task),
the overhead per task (`wall * workers / tasks - mean task time`: dispatch, pickling and result
transport, plus idle at the tail) as a share of the median task, and whether the outputs are
identical to the first run's (bench records byte for byte; scores' `correct` and `failure`).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time

FAST = "footstep,finger-selection,footstep+ik,multi-ik"


def _noop(i: int) -> int:
    return i


def _warm(ex) -> None:
    list(ex.imap(_noop, [(i,) for i in range(ex.n)]))


def _row(name: str, job: str, workers: int, wall: float, task_s: list[float], same: bool) -> dict:
    n = len(task_s)
    mean = statistics.fmean(task_s)
    median = statistics.median(task_s)
    over = wall * workers / n - mean
    return {
        "executor": name,
        "job": job,
        "workers": workers,
        "tasks": n,
        "wall_s": round(wall, 2),
        "per_s": round(n / wall, 2),
        "median_task_s": round(median, 3),
        "overhead_ms": round(1000 * over, 1),
        "overhead_pct": round(100 * over / median, 1),
        "identical": same,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--answers", type=int, default=200)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--families", default=FAST)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the rows here")
    a = ap.parse_args(argv)

    import ray

    from m3pdsl.bench.generate import TIME_LIMIT, _work, build_plan, select
    from m3pdsl.bench.parallel import map_unordered
    from m3pdsl.executors import LocalExecutor, RayExecutor
    from m3pdsl.lm import score_many, target

    fams = [f.strip() for f in a.families.split(",") if f.strip()]
    tasks = select(build_plan(), a.samples, fams, ["grpo"])
    gen_args = [(t, a.seed, TIME_LIMIT, 0.01) for t in tasks]
    ray.init(
        num_cpus=max(a.workers),
        include_dashboard=False,
        log_to_driver=False,
        _temp_dir=tempfile.mkdtemp(prefix="r", dir="/tmp"),
    )
    rows: list[dict] = []
    ref_bench: str | None = None
    ref_scores: list | None = None
    samples: list[dict] = []
    try:
        for name, make in (("local", LocalExecutor), ("ray", RayExecutor)):
            for w in a.workers:
                with make(w, None) as ex:
                    _warm(ex)
                    t0 = time.perf_counter()
                    out = sorted(
                        map_unordered(_work, gen_args, w, False, "", ex), key=lambda r: r["index"]
                    )
                    wall = time.perf_counter() - t0
                    text = "".join(json.dumps(r["record"], sort_keys=True) + "\n" for r in out)
                    ref_bench = ref_bench if ref_bench is not None else text
                    task_s = [r["timing"]["total_s"] for r in out if r["timing"]]
                    rows.append(_row(name, "bench", w, wall, task_s, text == ref_bench))
                    print(rows[-1], file=sys.stderr)
                    if not samples:
                        samples = [r["record"] for r in out if r["record"]]
                    jobs = [(s, target(s, "dsl")) for s in samples]
                    jobs = [jobs[i % len(jobs)] for i in range(a.answers)]
                    t0 = time.perf_counter()
                    scores = score_many(jobs, "dsl", time_limit=30, timeout=90, pool=ex)
                    wall = time.perf_counter() - t0
                    got = [(s["correct"], s["failure"]) for s in scores]
                    ref_scores = ref_scores if ref_scores is not None else got
                    task_s = [s["time_s"] for s in scores]
                    rows.append(_row(name, "score", w, wall, task_s, got == ref_scores))
                    print(rows[-1], file=sys.stderr)
    finally:
        ray.shutdown()
    head = list(rows[0])
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(str(r[k]) for k in head) + " |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0 if all(r["identical"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

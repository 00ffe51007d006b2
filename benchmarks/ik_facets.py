"""Link-length error and solve time of the planar arm against the number of rotation facets.

    python benchmarks/ik_facets.py [--problems N] [--seed S] [--facets 4,6,8,12,16,24,32]
                                   [--rotation hull,bigm] [--samples K] [--repeat R]
                                   [--pair cvxpy:highs] [--out ik_facets.json]

Problems: the paper's IK example (`tests/missions/ik_two_obstacles.m3p`) plus `N` seeded ones,
each a 4-5 link arm in [-2, 2]^2 among two or three boxes whose target is the tip of a random
exact (unit-length) configuration kept 0.15 clear of every box, so every problem is feasible for
every facet count. Regions: `safe_regions` seeded from base and target, built once per problem.

Every (problem, facets, rotation) is solved with the paper's formulation (no margin) and with
`projection_clearance` (the projected chain is collision-free by construction). Reported per
facet count and rotation encoding, over the problems: how many solved, the median and worst
wall time of the solve (building the backend's model included, the MIP's own build excluded, the
median of `--repeat` runs), the largest and mean relative link-length error of the solutions
against the bound `1/cos(pi/N) - 1`, the largest tip displacement of the projection onto exact
lengths, how many projected chains are collision-free, and the same time and count with the
projection clearance. Target: median solve time 1 s or less with CVXPY + HiGHS.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from m3pdsl.backends import solve  # noqa: E402
from m3pdsl.geometry.regions import Region, safe_regions  # noqa: E402
from m3pdsl.geometry.shapes import ConvexShape, box  # noqa: E402
from m3pdsl.model import FlatModel  # noqa: E402
from m3pdsl.primitives.ik import (  # noqa: E402
    add_base_target,
    add_chain,
    length_error_bound,
    projection_shift_bound,
)
from m3pdsl.verify.arm import project_chain, segment_depth, verify_chain  # noqa: E402

LO, HI = np.array([-2.0, -2.0]), np.array([2.0, 2.0])
DEFAULT_FACETS = "4,6,8,12,16,24,32"
TARGET_MEDIAN_S = 1.0


@dataclass
class Problem:
    name: str
    links: list[float]
    base: np.ndarray
    target: np.ndarray
    obstacles: list[ConvexShape]
    regions: list[Region]


def paper_problem() -> Problem:
    obstacles = [box((-0.1, -0.2), (0.7, 0.7)), box((0.2, -1.3), (1.2, -0.6))]
    base, target = np.array([-1.6, -1.4]), np.array([0.6, 0.8])
    regions = safe_regions(LO, HI, obstacles, [base, target])
    return Problem("paper", [0.9, 1.0, 0.4, 0.5, 0.6], base, target, obstacles, regions)


def _clear(P: np.ndarray, obstacles: list[ConvexShape], margin: float) -> bool:
    if min(float((P - LO).min()), float((HI - P).min())) < margin:
        return False
    return all(
        segment_depth(P[i], P[i + 1], o)[0] < -margin for o in obstacles for i in range(len(P) - 1)
    )


def random_problem(rng: np.random.Generator, k: int, margin: float = 0.15) -> Problem:
    """Boxes, links and a base; the target is where a random exact clear configuration ends."""
    while True:
        obstacles = []
        for _ in range(int(rng.integers(2, 4))):
            size = rng.uniform(0.3, 0.9, 2)
            lo = rng.uniform(LO + 0.3, HI - 0.3 - size)
            obstacles.append(box(lo, lo + size))
        links = list(np.round(rng.uniform(0.4, 1.0, int(rng.integers(4, 6))), 2))
        base = rng.uniform(LO + 0.2, HI - 0.2)
        if not _clear(base[None, :].repeat(2, axis=0), obstacles, margin):
            continue
        for _ in range(2000):
            steps = np.cumsum(rng.uniform(-1.2, 1.2, len(links))) + rng.uniform(0, 2 * np.pi)
            d = np.column_stack([np.cos(steps), np.sin(steps)]) * np.asarray(links)[:, None]
            P = np.vstack([base, base + np.cumsum(d, axis=0)])
            # a target worth reaching: well away from the base
            if np.linalg.norm(P[-1] - base) > 0.5 * sum(links) and _clear(P, obstacles, margin):
                regions = safe_regions(LO, HI, obstacles, [base, P[-1]], rng_seed=k)
                return Problem(f"seed{k}", links, base, P[-1], obstacles, regions)


def build(p: Problem, facets: int, samples: int, rotation: str, clearance: bool):
    model = FlatModel(p.name)
    chain = add_chain(
        model,
        "arm",
        p.links,
        p.regions,
        LO,
        HI,
        facets,
        samples,
        rotation=rotation,
        projection_clearance=clearance,
    )
    add_base_target(model, "arm", chain, p.base, p.target)
    return model, chain


def run_one(p: Problem, facets, samples, rotation, clearance, backend, solver, repeat, limit):
    times, res = [], None
    for _ in range(repeat):
        model, chain = build(p, facets, samples, rotation, clearance)
        t0 = time.perf_counter()
        res = solve(model, backend=backend, solver=solver, time_limit=limit)
        times.append(time.perf_counter() - t0)
    row = {
        "problem": p.name,
        "facets": facets,
        "rotation": rotation,
        "clearance": clearance,
        "status": res.status.value,
        "time_s": statistics.median(times),
        "binaries": model.stats().num_binary,
        "rows": model.num_rows,
    }
    if res.has_solution:
        P = res.value(chain.P)
        real = np.linalg.norm(np.diff(P, axis=0), axis=1)
        rel = np.abs(real / np.asarray(p.links) - 1.0)
        proj = project_chain(P, p.links)
        checks = verify_chain(
            "arm", P, p.links, p.obstacles, LO, HI, p.base, p.target, facets=facets
        )
        by = {c.name: c for c in checks}
        row.update(
            max_rel_err=float(rel.max()),
            mean_rel_err=float(rel.mean()),
            tip_err=float(np.linalg.norm(proj[-1] - P[-1])),
            projected_clear=bool(by["projection"].ok),
            verified_relaxed=all(c.ok for c in checks if c.name != "projection"),
        )
    return row


def summarize(rows: list[dict], facets: int, rotation: str, links_total: float) -> dict:
    plain = [r for r in rows if r["facets"] == facets and r["rotation"] == rotation]
    base = [r for r in plain if not r["clearance"]]
    clear = [r for r in plain if r["clearance"]]
    solved = [r for r in base if "max_rel_err" in r]
    out = {
        "facets": facets,
        "rotation": rotation,
        "bound": length_error_bound(facets),
        "solved": len(solved),
        "problems": len(base),
        "median_s": statistics.median(r["time_s"] for r in base),
        "max_s": max(r["time_s"] for r in base),
        "max_rel_err": max((r["max_rel_err"] for r in solved), default=float("nan")),
        "mean_rel_err": statistics.mean(r["mean_rel_err"] for r in solved) if solved else None,
        "max_tip_err": max((r["tip_err"] for r in solved), default=float("nan")),
        "shift_bound_mean_arm": length_error_bound(facets) * links_total,
        "projected_clear": sum(r["projected_clear"] for r in solved),
        "verified_relaxed": sum(r["verified_relaxed"] for r in solved),
        "clearance_solved": sum("max_rel_err" in r for r in clear),
        "clearance_median_s": statistics.median(r["time_s"] for r in clear) if clear else None,
    }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problems", type=int, default=4, help="seeded problems beside the paper's")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--facets", default=DEFAULT_FACETS)
    ap.add_argument("--rotation", default="hull,bigm")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pair", default="cvxpy:highs")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)

    facets = [int(f) for f in args.facets.split(",")]
    rotations = args.rotation.split(",")
    backend, solver = args.pair.split(":")
    rng = np.random.default_rng(args.seed)
    problems = [paper_problem()] + [random_problem(rng, k) for k in range(args.problems)]
    mean_total = statistics.mean(sum(p.links) for p in problems)

    build(problems[0], 8, 1, "hull", False)
    solve(build(problems[0], 8, 1, "hull", False)[0], backend=backend, solver=solver)  # warm

    rows = []
    for p in problems:
        for f in facets:
            for rot in rotations:
                for clearance in (False, True):
                    rows.append(
                        run_one(
                            p,
                            f,
                            args.samples,
                            rot,
                            clearance,
                            backend,
                            solver,
                            args.repeat,
                            args.time_limit,
                        )
                    )
                    print(
                        f"{p.name:>6} facets {f:>2} {rot:<4} clearance {clearance!s:<5} "
                        f"{rows[-1]['status']:<10} {rows[-1]['time_s']:.3f} s",
                        file=sys.stderr,
                    )

    summary = [summarize(rows, f, rot, mean_total) for rot in rotations for f in facets]
    head = (
        f"{'rot':<5}{'facets':>6}{'bound':>8}{'solved':>8}{'med s':>8}{'max s':>8}"
        f"{'maxrel':>8}{'meanrel':>8}{'tip':>8}{'shift*':>8}{'proj ok':>8}{'clr ok':>8}"
        f"{'clr s':>8}"
    )
    print(
        f"{len(problems)} problems ({args.pair}, samples {args.samples}, "
        f"median of {args.repeat}); shift* = bound x mean arm length {mean_total:.2f}"
    )
    print(head)
    for s in summary:
        n = s["problems"]
        print(
            f"{s['rotation']:<5}{s['facets']:>6}{s['bound']:>8.4f}{s['solved']:>5}/{n:<2}"
            f"{s['median_s']:>8.3f}{s['max_s']:>8.3f}{s['max_rel_err']:>8.4f}"
            f"{(s['mean_rel_err'] or float('nan')):>8.4f}{s['max_tip_err']:>8.4f}"
            f"{s['shift_bound_mean_arm']:>8.4f}{s['projected_clear']:>5}/{s['solved']:<2}"
            f"{s['clearance_solved']:>5}/{n:<2}{(s['clearance_median_s'] or float('nan')):>8.3f}"
        )
    if args.out is not None:
        meta = {
            "pair": args.pair,
            "samples": args.samples,
            "repeat": args.repeat,
            "seed": args.seed,
            "python": platform.python_version(),
            "machine": platform.machine(),
            "target_median_s": TARGET_MEDIAN_S,
            "projection_shift_bounds": {
                p.name: {f: projection_shift_bound(p.links, f) for f in facets} for p in problems
            },
        }
        args.out.write_text(json.dumps({"meta": meta, "summary": summary, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Safe regions of box worlds: IRIS (`safe_regions`, as many as lowering asks for) against the exact
box cover (`box_cover`), and a whole `solve_mission` on the cover.

    python benchmarks/regions.py [--sizes 8 16 32 64 128] [--sizes-3d 8 30] [--iris-max 64]
                                 [--seed 0] [--time-limit 60]

Each world is [0, 10]^d with random non-overlapping axis-aligned boxes (sides shrinking with their
number, at least 0.1 apart) and one UAV from near the origin to the far corner, no instructions.
IRIS runs only up to `--iris-max` obstacles (it takes about a minute at 128).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from m3pdsl.compiler import compile_text
from m3pdsl.compiler.lower import region_count
from m3pdsl.geometry import shapes
from m3pdsl.geometry.regions import box_cover, safe_regions
from m3pdsl.pipeline import solve_mission

L = 10.0
GAP = 0.1


def world(n: int, d: int, seed: int):
    """Up to n boxes, kept 0.5 off the start and goal corners; the mission's text."""
    rng = np.random.default_rng(seed)
    start, goal = np.full(d, 0.3), np.full(d, L - 0.3)
    scale = L / n ** (1 / d) / 2
    boxes: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(100 * n):
        if len(boxes) == n:
            break
        s = np.round(rng.uniform(0.4, 1.0, d) * scale, 3)
        lo = np.round(rng.uniform(0, L - s), 3)
        hi = lo + s
        if any(np.linalg.norm(np.clip(p, lo, hi) - p) < 0.5 for p in (start, goal)):
            continue
        if all(np.any((lo >= b[1] + GAP) | (hi <= b[0] - GAP)) for b in boxes):
            boxes.append((lo, hi))
    fmt = lambda v: "(" + ", ".join(f"{x:g}" for x in v) + ")"  # noqa: E731
    text = "workspace " + " x ".join([f"[0, {L:g}]"] * d) + "\n"
    text += "".join(f"obstacle o{k} = box {fmt(a)} .. {fmt(b)}\n" for k, (a, b) in enumerate(boxes))
    text += (
        f"agent drone : uav {{ start {fmt(start)} goal {fmt(goal)} }}\nminimize smoothness(drone)\n"
    )
    return [shapes.box(a, b) for a, b in boxes], (start, goal), text


def row(n: int, d: int, args) -> str:
    boxes, seeds, text = world(n, d, args.seed)
    lower, upper = np.zeros(d), np.full(d, L)
    iris = "-", "-"
    if len(boxes) <= args.iris_max:
        t = time.perf_counter()
        regs = safe_regions(
            lower, upper, boxes, list(seeds), max_regions=max(4, 2 * len(boxes) + 4)
        )
        iris = f"{time.perf_counter() - t:.3f}", str(len(regs))
    t = time.perf_counter()
    cover = box_cover(lower, upper, boxes)
    cover_t = time.perf_counter() - t
    mission = compile_text(text)
    assert region_count(mission) == max(4, 2 * len(boxes) + 4)
    t = time.perf_counter()
    sol = solve_mission(mission, time_limit=args.time_limit)
    solve_t = time.perf_counter() - t
    assert sol.lowered is None or sol.lowered.region_source == "cover"
    return (
        f"| {d}D | {len(boxes):4d} | {iris[0]:>8} | {iris[1]:>5} | {cover_t:8.3f} | {len(cover):5d} "
        f"| {solve_t:8.2f} | {sol.status.value:>9} | {sol.verified!s:>8} |"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="*", default=[8, 16, 32, 64, 128])
    p.add_argument("--sizes-3d", type=int, nargs="*", default=[8, 30])
    p.add_argument("--iris-max", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--time-limit", type=float, default=60.0)
    args = p.parse_args()
    print("| dim | boxes | IRIS s | IRIS# | cover s | cover# | solve s | status | verified |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for d, sizes in ((2, args.sizes), (3, args.sizes_3d)):
        for n in sizes:
            print(row(n, d, args), flush=True)


if __name__ == "__main__":
    main()

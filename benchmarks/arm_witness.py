"""Witnessed arm missions near obstacles: does every one solve and verify with the defaults?

    python benchmarks/arm_witness.py [--n 30] [--seed 0] [--time-limit 20] [--retry-facets 32]
                                     [--gap 0.02 0.3] [--out arm_witness.json]

Each mission is drawn without the MIP: a 2-5 link arm with random lengths and base in
[-2, 2]^2, random joint angles (the chain kept inside the workspace), the target at the tip of
that chain, then two or three boxes placed close to the chain (`--gap`, 0.02 to 0.3 from it) and
clear of it. The chain, with exact link lengths, is the witness: it must pass `verify_mission` (it is
redrawn until it does), so every mission has a plan. Then the mission text is solved by
`solve_mission` with the defaults (only `--time-limit` given) and the plan checked again.

Reported per mission and in total: solved and verified, solved but not verified (a formulation
bug), `infeasible` (a false one: the witness proves a plan exists), no plan at the
discretization, time limit or other, and the solve time; with `--retry-facets N` each mission that
does not solve at the defaults is solved again with `facets N`.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.append(str(ROOT))

from m3pdsl.compiler import compile_text  # noqa: E402
from m3pdsl.geometry.shapes import box, distance_to_point  # noqa: E402
from m3pdsl.pipeline import solve_mission  # noqa: E402
from m3pdsl.verify.arm import segment_depth  # noqa: E402
from m3pdsl.verify.mission import ArmPlan, Plan, verify_mission  # noqa: E402

LO, HI = np.array([-2.0, -2.0]), np.array([2.0, 2.0])
WALL = 0.05  # the witness keeps this far from the workspace walls
NEAR = (0.02, 0.3)  # how close each box comes to the witness chain


def _distance(P: np.ndarray, shape) -> float:
    """Euclidean distance from the chain `P` to a box (0 when they meet)."""
    if any(segment_depth(P[i], P[i + 1], shape)[0] > 0 for i in range(len(P) - 1)):
        return 0.0
    d = min(distance_to_point(shape, p) for p in P)
    v = shape.vertices
    for i in range(len(P) - 1):
        a, b = P[i], P[i + 1]
        e = b - a
        t = np.clip((v - a) @ e / max(e @ e, 1e-300), 0.0, 1.0)
        d = min(d, float(np.min(np.linalg.norm(a + t[:, None] * e - v, axis=1))))
    return d


def draw_mission(
    rng: np.random.Generator, near: tuple[float, float] = NEAR
) -> tuple[str, np.ndarray, list[float], float]:
    """One witnessed mission: its text, the witness pivots, the links and the witness's
    clearance to the boxes."""
    while True:
        L = int(rng.integers(2, 6))
        links = np.round(rng.uniform(0.4, 1.1, L), 2)
        base = np.round(rng.uniform(LO + 0.3, HI - 0.3), 2)
        th = np.cumsum(rng.uniform(-1.6, 1.6, L)) + rng.uniform(0, 2 * np.pi)
        P = base + np.vstack([[0, 0], np.cumsum(links[:, None] * np.c_[np.cos(th), np.sin(th)], 0)])
        if np.any(P < LO + WALL) or np.any(P > HI - WALL):
            continue
        if np.linalg.norm(P[-1] - P[0]) < 0.3:
            continue
        boxes = []
        want = int(rng.integers(2, 4))
        for _ in range(200):
            if len(boxes) == want:
                break
            i = int(rng.integers(L))
            s = rng.uniform(0.1, 0.9)
            q = P[i] + s * (P[i + 1] - P[i])
            e = (P[i + 1] - P[i]) / links[i]
            n = np.array([-e[1], e[0]]) * rng.choice([-1.0, 1.0])
            half = rng.uniform(0.1, 0.45, 2)
            gap = rng.uniform(*near)
            # the box's nearest corner or face lies about `gap` beyond the link, on its side
            centre = q + n * (gap + np.abs(n) @ half)
            lo, hi = np.round(centre - half, 2), np.round(centre + half, 2)
            lo, hi = np.maximum(lo, LO), np.minimum(hi, HI)
            if np.any(hi - lo < 0.1):
                continue
            b = box(lo, hi)
            if _distance(P, b) < near[0]:
                continue
            if any(np.all(lo < b2[1]) and np.all(b2[0] < hi) for b2 in boxes):
                continue
            boxes.append((lo, hi))
        if len(boxes) < 2:
            continue
        shapes = [box(lo, hi) for lo, hi in boxes]
        clear = min(_distance(P, s) for s in shapes)
        if clear < near[0]:
            continue
        text = "workspace [-2, 2] x [-2, 2]\n"
        for k, (lo, hi) in enumerate(boxes):
            text += f"obstacle o{k} = box ({lo[0]:g}, {lo[1]:g}) .. ({hi[0]:g}, {hi[1]:g})\n"
        lk = ", ".join(f"{x:g}" for x in links)
        text += (
            f"agent arm : arm {{ links [{lk}] base ({base[0]:g}, {base[1]:g}) "
            f"target ({P[-1][0]:.6f}, {P[-1][1]:.6f}) }}\nsatisfy\n"
        )
        try:
            mission = compile_text(text)
        except Exception:  # a draw the checker refuses (a target on a wall, ...): draw again
            continue
        verdict = verify_mission(mission, Plan(arms={"arm": ArmPlan(P, 16)}))
        if not verdict.ok:
            continue
        return text, P, links.tolist(), clear


def _outcome(sol) -> str:
    if sol.status.has_solution:
        return "verified" if sol.verified else "unverified"
    return sol.status.value


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--n", type=int, default=30, help="missions to draw")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=20.0)
    ap.add_argument("--retry-facets", type=int, default=None)
    ap.add_argument(
        "--gap", type=float, nargs=2, default=NEAR, help="how close the boxes come (low high)"
    )
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON")
    args = ap.parse_args(argv)

    import m3pdsl

    rng = np.random.default_rng(args.seed)
    rows = []
    print(f"m3pdsl from {Path(m3pdsl.__file__).parent}")
    head = f"{'#':>3} {'links':>5} {'boxes':>5} {'clear':>6} {'outcome':>11} {'facets':>6} {'s':>6}"
    if args.retry_facets:
        head += f" {'retry':>11}"
    print(head)
    for k in range(args.n):
        text, P, links, clear = draw_mission(rng, tuple(args.gap))
        mission = compile_text(text)
        t0 = time.perf_counter()
        sol = solve_mission(mission, time_limit=args.time_limit)
        dt = time.perf_counter() - t0
        chains = {} if sol.lowered is None else sol.lowered.chains
        facets = chains["arm"].facets if "arm" in chains else None
        row = {
            "mission": text,
            "witness": P.tolist(),
            "clearance": clear,
            "outcome": _outcome(sol),
            "facets": facets,
            "time_s": dt,
            "message": sol.message,
        }
        line = (
            f"{k:>3} {len(links):>5} {text.count('obstacle'):>5} {clear:>6.3f} "
            f"{row['outcome']:>11} {facets if facets else '-':>6} {dt:>6.2f}"
        )
        if args.retry_facets and row["outcome"] != "verified":
            again = text.replace(" }\nsatisfy", f" facets {args.retry_facets} }}\nsatisfy")
            sol2 = solve_mission(compile_text(again), time_limit=args.time_limit)
            row["retry"] = _outcome(sol2)
            line += f" {row['retry']:>11}"
        rows.append(row)
        print(line, flush=True)

    def count(key, what):
        return sum(1 for r in rows if r.get(key) == what)

    times = [r["time_s"] for r in rows]
    print()
    print(f"{'missions':<28}{len(rows)}")
    print(f"{'solved and verified':<28}{count('outcome', 'verified')}")
    print(f"{'solved, not verified':<28}{count('outcome', 'unverified')}")
    print(f"{'infeasible (false)':<28}{count('outcome', 'infeasible')}")
    print(f"{'no plan at discretization':<28}{count('outcome', 'no_plan')}")
    other = len(rows) - sum(
        count("outcome", w) for w in ("verified", "unverified", "infeasible", "no_plan")
    )
    print(f"{'time limit or other':<28}{other}")
    if args.retry_facets:
        print(f"{f'verified with facets {args.retry_facets}':<28}{count('retry', 'verified')}")
    print(f"{'median / max time s':<28}{statistics.median(times):.2f} / {max(times):.2f}")
    if args.out:
        args.out.write_text(json.dumps({"seed": args.seed, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

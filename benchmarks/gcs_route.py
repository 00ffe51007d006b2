"""A UAV's region route by GCS (`compiler.gcs.gcs_route`) beside the Dijkstra route
(`route.shortest_route(geometry=...)`), on seeded generated missions.

    python benchmarks/gcs_route.py [--count N] [--seed S] [--time-limit S] [--order K]
                                   [--continuity 0|1] [--preprocessing] [--candidate]
                                   [--max-states N] [--max-edges N]

Each mission is lowered (`compiler.lower.lower`, which gives the regions) and, for every UAV with
a fixed start and goal, both searches run on the inputs the lowering gives its route search
(captured from its call of `route.shortest_route`; a UAV without instructions gets the plain
adjacency and no instructions). Per UAV the table prints the product graph's size, each
search's time, its route's visits and its length three ways: `legs` through the portals
(`RouteGeometry.legs`, what Dijkstra minimizes), `poly` the shortest polyline through the
route's regions in turn (`gcs.route_length`, fair to both), and for GCS `curve` its Bezier
curve's control polygon length, with the relaxation's cost (a lower bound) and the chosen
rounded path's (both with the per-visit cost, `gcs.VISIT_SHARE`). With `--candidate` GCS is
also given the Dijkstra route to solve (`candidates`); `(D)` marks a row where it won.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from m3pdsl.bench.uav import generate_missions  # noqa: E402
from m3pdsl.compiler import lower as lower_mod  # noqa: E402
from m3pdsl.compiler import route  # noqa: E402
from m3pdsl.compiler.gcs import gcs_route, route_length  # noqa: E402
from m3pdsl.geometry.regions import adjacency  # noqa: E402
from m3pdsl.ir import models as ir  # noqa: E402


def uav_problems(mission: ir.Mission):
    """(name, regions, touch, starts, goals, instructions, start, goal) of every UAV with a
    fixed start and goal, as the lowering gives them to its route search: an instructed UAV's
    styles from the lowering's call of `route.shortest_route` (the first, in agent order, from
    the regions that hold its start to those that hold its goal)."""
    calls = []
    original = route.shortest_route

    def spy(touch, starts, goals, instructions, geometry=None):
        calls.append((touch, list(starts), list(goals), instructions))
        return original(touch, starts, goals, instructions, geometry)

    route.shortest_route = spy
    try:
        low = lower_mod.lower(mission)
    finally:
        route.shortest_route = original
    regions = low.regions
    classes, fixed = lower_mod._couplings(mission)
    plain = None
    out = []
    for a in mission.agents:
        if not isinstance(a, ir.UavAgent):
            continue
        ends = [lower_mod._value_of(classes, fixed, f"{a.name}.{q}") for q in ("start", "goal")]
        if ends[0] is None or ends[1] is None:
            continue
        starts, goals = ([i for i, r in enumerate(regions) if r.contains(p)] for p in ends)
        if a.instructions:
            match = [
                k
                for k, (_, s, g, ins) in enumerate(calls)
                if s == starts and g == goals and len(ins) == len(a.instructions)
            ]
            if not match:
                print(f"# {a.name}: no route search call of the lowering matches; skipped")
                continue
            touch, _, _, instructions = calls.pop(match[0])
        else:
            plain = adjacency(regions) if plain is None else plain
            touch, instructions = plain, []
        out.append((a.name, regions, touch, starts, goals, instructions, ends[0], ends[1]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=30.0)
    ap.add_argument("--order", type=int, default=3)
    ap.add_argument("--continuity", type=int, default=1, help="1: C1 joints, 0: C0 only")
    ap.add_argument("--preprocessing", action="store_true")
    ap.add_argument(
        "--candidate", action="store_true", help="give GCS the Dijkstra route as a candidate"
    )
    ap.add_argument("--max-states", type=int, default=3000)
    ap.add_argument("--max-edges", type=int, default=1000)
    args = ap.parse_args()
    import pydrake.geometry.optimization  # noqa: F401  (its import sets the drake logger's level)

    logging.getLogger("drake").setLevel(logging.WARNING)  # else an INFO line per GCS solve

    head = (
        f"{'mission':8} {'uav':5} {'ins':>3} {'states':>6} {'edges':>6} | "
        f"{'dij s':>6} {'vis':>3} {'legs':>6} {'poly':>6} | "
        f"{'gcs s':>6} {'vis':>3} {'legs':>6} {'poly':>6} {'curve':>6} {'relax':>6} {'round':>6}"
    )
    print(head)
    print("-" * len(head))
    ratios, t_dij, t_gcs = [], [], []
    for gm in generate_missions(args.count, args.seed):
        for name, regions, touch, starts, goals, ins, start, goal in uav_problems(gm.mission):
            geo = route.RouteGeometry(regions, start, goal)
            t0 = time.perf_counter()
            d = route.shortest_route(touch, starts, goals, ins, geometry=geo)
            td = time.perf_counter() - t0
            graph = route.product_graph(touch, starts, goals, ins)
            n_states, n_edges = (len(graph[0]), len(graph[1])) if graph else (-1, -1)
            g = gcs_route(
                regions,
                touch,
                starts,
                goals,
                ins,
                start,
                goal,
                time_limit=args.time_limit,
                order=args.order,
                continuity=args.continuity,
                preprocessing=args.preprocessing,
                max_states=args.max_states,
                max_edges=args.max_edges,
                candidates=[d] if args.candidate and d is not None else (),
            )
            row = f"{gm.id:8} {name:5} {len(ins):>3} {n_states:>6} {n_edges:>6} | "
            if d is None:
                row += f"{td:6.2f} {'-':>3} {'-':>6} {'-':>6} | "
                dpoly = float("nan")
            else:
                dpoly = route_length(regions, d, start, goal)
                row += f"{td:6.2f} {len(d):>3} {geo.legs(d).sum():6.3f} {dpoly:6.3f} | "
                t_dij.append(td)
            if g is None:
                row += f"{'none':>6}"
            else:
                gpoly = route_length(regions, g.route, start, goal)
                row += (
                    f"{g.time_s:6.2f} {len(g.route):>3} {geo.legs(g.route).sum():6.3f} "
                    f"{gpoly:6.3f} {g.length:6.3f} {g.relaxation_cost:6.3f} {g.rounded_cost:6.3f}"
                    + (" (D)" if g.from_candidate else "")
                )
                t_gcs.append(g.time_s)
                if np.isfinite(dpoly):
                    ratios.append(gpoly / dpoly)
            print(row, flush=True)
    if ratios:
        print(
            f"\nGCS poly / Dijkstra poly: median {statistics.median(ratios):.3f}, "
            f"min {min(ratios):.3f}, max {max(ratios):.3f} over {len(ratios)} UAVs"
        )
    if t_dij and t_gcs:
        print(
            f"median time: Dijkstra {statistics.median(t_dij):.3f} s, "
            f"GCS {statistics.median(t_gcs):.3f} s"
        )


if __name__ == "__main__":
    main()

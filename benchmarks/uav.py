"""Time the whole pipeline (parse, check, regions, compile, solve, verify) on seeded UAV missions.

    python benchmarks/uav.py [--count N] [--seed S] [--3d K] [--pairs direct:highs,cvxpy:highs]
                             [--set random|styled|mazes|all]
    python benchmarks/uav.py --pairs cvxpy:highs:bigm,cvxpy:highs:hull   # formulations side by side
                             [--time-limit S] [--json out.json] [--save-missions DIR]
    python benchmarks/uav.py --scaling [--scaling-axes obstacles,uavs,segments,instructions]

Missions come from `benchmarks/uav_missions.py` (built as IR, printed, parsed back; see there for
what is drawn). `--set` picks the set (`m3pdsl.bench.uav.mission_set`): `random` (the default, the
seeded draws), `styled` (double circle, a `then` chain of three, a slalom, four and six UAVs at a
free point), `mazes` (5, 10 and 15 cells a side in turn) or `all`; `--count` missions of each.
With several sets the summary has a row per set too. Every mission is run on every backend:solver pair in turn (missions outside, pairs
inside, so that drift of the machine hits all pairs alike); an exception is recorded as an error
and the run goes on. Each pair is warmed once on a tiny mission first (imports, parser build).

`--scaling` times instead how the total grows with one size at a time (`--scaling-axes`, all
four by default), each mission solved at the defaults (`solve_mission(mission)`, `--time-limit`),
every mission built as IR with no objective (the compiler's default), printed and checked; each
axis varies that size alone, seeded by `--seed`:

* obstacles 2, 4, 8, 16, 32, 64, 128: non-overlapping random boxes (sides `SCALE_BOX`) in a
  square workspace of side `3 sqrt(n) + 1` (so the share covered stays about 7 to 10%), one
  UAV from corner to corner, no instructions;
* uavs 1, 2, 4, 8, 12, 16 in the fixed world of 8 such boxes, each UAV with its own fixed start
  and goal (the first k of 16 drawn pairs), no instructions, no meeting point;
* segments 8, 16, 32, 64, 128: `segments N` on one UAV corner to corner in that world;
* instructions 1, 2, 3, 4, 6: `pass above of p1 then pass below of p2 then ...` on one UAV
  along a row of 8 poles (always all 8; the chain covers the first k).

Per size it prints the total (text to verdict) and its stages, the status and whether the plan
verified; per axis the log-log slope of the total against the size (least squares over the sizes
that verified; below 2 is sub-quadratic) and every size without a verified plan.

Per pair the summary gives the share of missions with a solution and verified, and the median /
95th percentile of each stage, for all missions, one-UAV and multi-UAV ones; `total` is the wall
time from the text to the verdict. Missions that raised are left out of the times. Targets: median
total 0.5 s or less for one UAV, 1.5 s or less for several, p95 5 s or less; compile under 10% of
solve; every mission verified. A mission's stated objective (the generators write the paper's
squared jerk) is dropped, so the compiler's default objective applies, unless `--objective
stated`.
"""

from __future__ import annotations

import argparse
import json
import math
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
from uav_missions import SETS, GeneratedMission, mission_set  # noqa: E402

from m3pdsl.backends import installed_pairs  # noqa: E402
from m3pdsl.bench.uav import CLEARANCE, DISTINCT, OBSTACLE_GAP, WALL_GAP  # noqa: E402
from m3pdsl.compiler import compile_text  # noqa: E402
from m3pdsl.compiler.printer import mission_to_text  # noqa: E402
from m3pdsl.ir import models as ir  # noqa: E402
from m3pdsl.pipeline import DEFAULT_BACKEND, DEFAULT_SOLVER, solve_mission  # noqa: E402

DEFAULT_PAIRS = "direct:highs,cvxpy:highs"
KNOWN_PAIRS = (
    "direct:highs",
    "cvxpy:highs",
    "pyomo:highs",
    "cvxpy:scip",
    "pyomo:scip",
    "pyomo:gurobi",
)
TARGET_SINGLE_S = 0.5  # issue 29: median total, one UAV
TARGET_MULTI_S = 1.5  # ... several UAVs
TARGET_P95_S = 5.0  # ... the 95th percentile of every mission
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
    backend: str | None,
    solver: str | None,
    time_limit: float,
    membership: str | None = None,
    objective: str = "default",
) -> dict:
    """Parse the mission text, solve and verify it; never raises. `membership` (bigm or hull)
    appends a `discretize { membership ... }` block, so the formulation is part of the text.
    `backend` / `solver` None: the mission's or the pipeline's defaults."""
    row: dict = {"status": "exception", "verified": False, "message": "", "times_s": {}}
    text = gm.text + (f"discretize {{ membership {membership} }}\n" if membership else "")
    t0 = time.perf_counter()
    try:
        mission = compile_text(text, gm.id)
        if objective == "default":
            mission = mission.model_copy(update={"objective": None})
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
    sets = list(dict.fromkeys(m.set for m in missions))
    for pair, by_id in runs.items():
        rows = [by_id[m.id] for m in missions]
        single = [by_id[m.id] for m in missions if not m.multi]
        multi = [by_id[m.id] for m in missions if m.multi]
        s = {"all": stage_stats(rows), "single": stage_stats(single), "multi": stage_stats(multi)}
        s["max_uavs"] = max((m.n_uavs for m in missions), default=1)
        if len(sets) > 1:
            s["sets"] = {
                name: stage_stats([by_id[m.id] for m in missions if m.set == name]) for name in sets
            }

        def med_total(g, s=s):
            t = s[g]["total"]
            return None if t is None else t["median_s"]

        ratio = s["all"]["compile_over_solve_median"]
        s["targets"] = {
            "single_median_total_s": {"value": med_total("single"), "target": TARGET_SINGLE_S},
            "multi_median_total_s": {"value": med_total("multi"), "target": TARGET_MULTI_S},
            "compile_over_solve": {"value": ratio, "target": TARGET_COMPILE_RATIO},
            "p95_total_s": {
                "value": None if s["all"]["total"] is None else s["all"]["total"]["p95_s"],
                "target": TARGET_P95_S,
            },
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
        p95 = s["targets"]["p95_total_s"]["value"]
        s["targets"]["p95_total_s"]["met"] = p95 is None or p95 <= TARGET_P95_S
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
        groups = [(s[g], label) for g, label in (("all", "all"), ("single", "1 uav"))]
        groups.append((s["multi"], f"2-{s['max_uavs']} uav"))
        groups += [(st, name) for name, st in s.get("sets", {}).items()]
        for st, label in groups:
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
        v = t["p95_total_s"]["value"]
        if v is not None:
            parts.append(
                f"p95 total {v:.2f} s (<= {TARGET_P95_S:g} s: {_met(t['p95_total_s']['met'])})"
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
    w = max([8, *(len(m.id) for m in missions)])
    head = f"{'id':<{w}} {'uavs':>4} {'obst':>4} {'sty':>3} {'meet':>4}"
    for p in pairs:
        head += f"  {p + ' status':>22} {'ver':>3} {'total s':>7}"
    print(head)
    print("-" * len(head))
    for m in missions:
        line = f"{m.id:<{w}} {m.n_uavs:>4} {m.n_obstacles:>4} {m.n_styles:>3} "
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


# ---------------------------------------------------------------------------------------------
# --scaling: the total's growth with one size at a time

SCALING_SIZES = {
    "obstacles": (2, 4, 8, 16, 32, 64, 128),
    "uavs": (1, 2, 4, 8, 12, 16),
    "segments": (8, 16, 32, 64, 128),
    "instructions": (1, 2, 3, 4, 6),
}
SCALE_BOX = (0.5, 1.5)  # box sides on the obstacles axis (and in the fixed world)
SCALE_WORLD = 8  # obstacles in the fixed world of the uavs and segments axes
SCALE_POLES = 8  # poles in the row of the instructions axis
SCALE_SUBQUADRATIC = 2.0


def scaling_side(n: int) -> float:
    """The workspace's side for n boxes: grows as sqrt(n), so the share covered stays about
    constant (boxes of mean area 1 cover 7% at n = 2, 10% at n = 128)."""
    return round(3.0 * math.sqrt(n) + 1.0, 1)


def _sr(x: float) -> float:
    return round(float(x), 2)


def _scaling_boxes(rng: np.random.Generator, n: int, side: float, keep: list[np.ndarray]):
    """n boxes in [0, side]^2, `WALL_GAP` from the walls, `OBSTACLE_GAP` apart, `CLEARANCE`
    (and a little) from the points in `keep`."""
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(200 * n + 1000):
        if len(out) == n:
            return out
        size = rng.uniform(*SCALE_BOX, size=2)
        lo = np.array([_sr(rng.uniform(WALL_GAP, side - WALL_GAP - s)) for s in size])
        hi = np.array([_sr(a + s) for a, s in zip(lo, size, strict=True)])
        if np.any(hi > side - WALL_GAP + 1e-9):
            continue
        if any(
            np.max(np.maximum(o_lo - hi, lo - o_hi)) < OBSTACLE_GAP - 1e-9 for o_lo, o_hi in out
        ):
            continue
        gap = [np.linalg.norm(np.maximum(0.0, np.maximum(lo - p, p - hi))) for p in keep]
        if any(g < CLEARANCE + 0.2 for g in gap):
            continue
        out.append((lo, hi))
    raise RuntimeError(f"no room for {n} boxes in a side of {side}")


def _scaling_world(n: int, seed: int, axis: str):
    """(side, boxes, start, goal): n boxes, a start and goal in opposite corners."""
    side = scaling_side(n)
    start, goal = np.array([0.5, 0.5]), np.array([side - 0.5, side - 0.5])
    rng = np.random.default_rng([seed, n, sum(map(ord, axis)), 0x5343])
    return side, _scaling_boxes(rng, n, side, [start, goal]), start, goal


def _scaling_pairs(seed: int, side: float, boxes, count: int) -> list[tuple[np.ndarray, ...]]:
    """`count` (start, goal) pairs, free of the boxes, `DISTINCT` apart, the goal at least half
    the side from its start; drawn once, so k UAVs are the first k pairs."""
    rng = np.random.default_rng([seed, count, 0x55415653])
    taken: list[np.ndarray] = []

    def free(far_from=None):
        for _ in range(5000):
            p = np.array([_sr(x) for x in rng.uniform(0.3, side - 0.3, size=2)])
            if any(
                np.linalg.norm(np.maximum(0.0, np.maximum(lo - p, p - hi))) < CLEARANCE + 0.1
                for lo, hi in boxes
            ):
                continue
            if any(np.linalg.norm(p - q) < DISTINCT for q in taken):
                continue
            if far_from is not None and np.linalg.norm(p - far_from) < side / 2:
                continue
            taken.append(p)
            return p
        raise RuntimeError("no free point left")

    out = []
    for _ in range(count):
        s = free()
        out.append((s, free(far_from=s)))
    return out


def _box_ir(name: str, lo, hi) -> ir.Obstacle:
    return ir.Obstacle(
        name=name, shape=ir.Box(lower=[_sr(x) for x in lo], upper=[_sr(x) for x in hi])
    )


def scaling_mission(axis: str, size: int, seed: int = 0) -> GeneratedMission:
    """The mission of `axis` at `size` (see the module's docstring), built as IR with no
    objective, printed and parsed back (a MissionError if the checker rejects it)."""
    uav = lambda name, s, g, **kw: ir.UavAgent(  # noqa: E731
        name=name, start=[_sr(x) for x in s], goal=[_sr(x) for x in g], **kw
    )
    n_styles = 0
    if axis in ("obstacles", "uavs", "segments"):
        n = size if axis == "obstacles" else SCALE_WORLD
        side, boxes, start, goal = _scaling_world(n, seed, "obstacles")
        obstacles = [_box_ir(f"box{k + 1}", lo, hi) for k, (lo, hi) in enumerate(boxes)]
        if axis == "uavs":
            pairs = _scaling_pairs(seed, side, boxes, max(SCALING_SIZES["uavs"]))[:size]
            agents = [uav(f"uav{k + 1}", s, g) for k, (s, g) in enumerate(pairs)]
        elif axis == "segments":
            agents = [uav("uav1", start, goal, segments=size)]
        else:
            agents = [uav("uav1", start, goal)]
        ws = ir.Workspace(lower=[0.0, 0.0], upper=[side, side])
    elif axis == "instructions":
        if not 1 <= size <= SCALE_POLES:
            raise ValueError(f"instructions: 1 to {SCALE_POLES}")
        rng = np.random.default_rng([seed, 0x494E5354])
        gap, half = 1.4, 0.25
        length = 2.0 + gap * (SCALE_POLES - 1) + 2.0
        obstacles = []
        for k in range(SCALE_POLES):
            cx = 2.0 + gap * k + rng.uniform(-0.1, 0.1)
            cy = 2.0 + rng.uniform(-0.1, 0.1)
            hx, hy = half + rng.uniform(-0.05, 0.05), half + rng.uniform(-0.05, 0.05)
            obstacles.append(_box_ir(f"p{k + 1}", (cx - hx, cy - hy), (cx + hx, cy + hy)))
        seq = [
            ir.Style(
                kind="pass", obstacle=f"p{k + 1}", side=ir.Side("above" if k % 2 == 0 else "below")
            )
            for k in range(size)
        ]
        agents = [
            uav(
                "uav1", (0.5, 2.0), (length - 0.5, 2.0), instructions=[ir.Instruction(sequence=seq)]
            )
        ]
        ws = ir.Workspace(lower=[0.0, 0.0], upper=[_sr(length), 4.0])
        n_styles = size
    else:
        raise ValueError(f"unknown scaling axis {axis!r}: use {', '.join(SCALING_SIZES)}")
    mission = ir.Mission(workspace=ws, obstacles=obstacles, agents=agents, objective=None)
    text = mission_to_text(mission)
    id_ = f"{axis}-{size}"
    compile_text(text, f"<{id_}>")
    return GeneratedMission(
        id=id_,
        dim=2,
        mission=mission,
        text=text,
        n_uavs=len(agents),
        n_obstacles=len(obstacles),
        n_styles=n_styles,
        shared_goal=False,
        attempts=1,
        set=f"scaling-{axis}",
    )


def loglog_slope(sizes: list[float], times: list[float]) -> float | None:
    """Least squares slope of log(time) against log(size); None with fewer than two sizes."""
    if len(sizes) < 2 or len(set(sizes)) < 2:
        return None
    x, y = np.log(np.asarray(sizes, float)), np.log(np.maximum(np.asarray(times, float), 1e-9))
    return float(np.polyfit(x, y, 1)[0])


def run_scaling(
    axes: list[str],
    seed: int,
    time_limit: float,
    sizes: dict[str, tuple[int, ...]] | None = None,
    save: Path | None = None,
    progress: bool = True,
) -> dict:
    """Solve each axis's series at the defaults; per axis its rows, slope and flagged sizes."""
    sizes = sizes or SCALING_SIZES
    out: dict = {}
    total = sum(len(sizes[a]) for a in axes)
    bar = Progress(total) if progress else None
    for axis in axes:
        rows = []
        for n in sizes[axis]:
            try:
                gm = scaling_mission(axis, n, seed)
            except Exception as err:  # a generator or checker failure is a row too
                rows.append(
                    {
                        "size": n,
                        "status": "exception",
                        "verified": False,
                        "times_s": {},
                        "message": f"building: {type(err).__name__}: {err}",
                    }
                )
                continue
            if save:
                save.mkdir(parents=True, exist_ok=True)
                (save / f"{gm.id}.m3p").write_text(gm.text)
            r = run_one(gm, None, None, time_limit)
            r.update(
                {
                    "size": n,
                    "id": gm.id,
                    "text": gm.text,
                    **{k: v for k, v in gm.meta().items() if k in ("uavs", "obstacles", "styles")},
                }
            )
            rows.append(r)
            if bar:
                bar.step(f"{gm.id} {r['status']} {r['times_s'].get('total', 0):.1f}s")
        ok = [r for r in rows if r["verified"]]
        slope = loglog_slope([r["size"] for r in ok], [r["times_s"]["total"] for r in ok])
        out[axis] = {
            "rows": rows,
            "slope": slope,
            "slope_sizes": [r["size"] for r in ok],
            "subquadratic": slope is not None and slope < SCALE_SUBQUADRATIC,
            "not_verified": [r["size"] for r in rows if not r["verified"]],
        }
    if bar:
        bar.close()
    return out


def print_scaling(scaling: dict, time_limit: float) -> None:
    print(
        f"scaling at the defaults ({DEFAULT_BACKEND}:{DEFAULT_SOLVER}, strategy auto, time limit "
        f"{time_limit:g} s); total = text to verdict (parse, check, regions, compile, solve, "
        "verify), in s"
    )
    head = (
        f"{'axis':<12} {'size':>4} {'uavs':>4} {'obst':>4} {'sty':>3} {'status':>22} {'ver':>3} "
        f"{'regions s':>9} {'compile s':>9} {'solve s':>8} {'total s':>8} {'bins':>6}"
    )
    print(head)
    print("-" * len(head))
    for axis, ax in scaling.items():
        for r in ax["rows"]:
            t = r["times_s"]

            def f(k, t=t):
                return "-" if k not in t else f"{t[k]:.3f}" if k != "total" else f"{t[k]:.2f}"

            bins = (r.get("model") or {}).get("num_binary")
            print(
                f"{axis:<12} {r['size']:>4} {r.get('uavs', '-'):>4} {r.get('obstacles', '-'):>4} "
                f"{r.get('styles', '-'):>3} {r['status']:>22} {'yes' if r['verified'] else 'NO':>3} "
                f"{f('regions'):>9} {f('compile'):>9} {f('solve'):>8} {f('total'):>8} "
                f"{'-' if bins is None else bins:>6}"
            )
    print()
    print(
        f"log-log slope of the total against the size (verified sizes; < {SCALE_SUBQUADRATIC:g}: sub-quadratic)"
    )
    for axis, ax in scaling.items():
        s = ax["slope"]
        sizes = ax["slope_sizes"]
        rng = f"{sizes[0]}..{sizes[-1]}, {len(sizes)} sizes" if sizes else "no sizes"
        verdict = (
            "-" if s is None else ("sub-quadratic" if ax["subquadratic"] else "NOT sub-quadratic")
        )
        flag = (
            "every size verified"
            if not ax["not_verified"]
            else "NOT verified at " + ", ".join(map(str, ax["not_verified"]))
        )
        print(f"  {axis:<12} {'-' if s is None else f'{s:.2f}':>6}  ({rng}): {verdict}; {flag}")
    bad = [r for ax in scaling.values() for r in ax["rows"] if not r["verified"]]
    if bad:
        print()
        print("not verified:")
        for r in bad:
            print(f"  {r.get('id', r['size'])}: {r['status']}: {r['message']}")
            if r.get("traceback"):
                print("    " + r["traceback"].strip().splitlines()[-1])


def parse_axes(text: str, ap: argparse.ArgumentParser) -> list[str]:
    axes = [a.strip() for a in text.split(",") if a.strip()]
    bad = [a for a in axes if a not in SCALING_SIZES]
    if bad or not axes:
        ap.error(f"--scaling-axes: use some of {','.join(SCALING_SIZES)} (got {text!r})")
    return list(dict.fromkeys(axes))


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


def main_scaling(args: argparse.Namespace, axes: list[str]) -> int:
    warmup = None
    if not args.no_warmup:
        t = time.perf_counter()
        try:
            solve_mission(compile_text(WARMUP_TEXT), time_limit=30)
        except Exception as err:
            print(f"warning: warm-up failed: {err}", file=sys.stderr)
        warmup = time.perf_counter() - t
    t_run = time.perf_counter()
    scaling = run_scaling(axes, args.seed, args.time_limit, save=args.save_missions)
    wall = time.perf_counter() - t_run
    print()
    print_scaling(scaling, args.time_limit)
    print()
    print(f"benchmark wall time {wall:.0f} s (time limit {args.time_limit:g} s per solve)")
    if args.json:
        doc = {
            "config": {
                "mode": "scaling",
                "axes": axes,
                "sizes": {a: list(SCALING_SIZES[a]) for a in axes},
                "seed": args.seed,
                "backend": DEFAULT_BACKEND,
                "solver": DEFAULT_SOLVER,
                "time_limit_s": args.time_limit,
                "python": platform.python_version(),
                "machine": platform.machine(),
                "warmup_s": warmup,
                "wall_s": wall,
                "total": "text to verdict",
            },
            "scaling": scaling,
        }
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--count", type=int, default=30, help="planar missions of each set (default 30)"
    )
    ap.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    ap.add_argument(
        "--set",
        dest="mission_set",
        choices=(*SETS, "all"),
        default="random",
        help="mission set (default random, the seeded draws)",
    )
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
    ap.add_argument(
        "--objective",
        choices=("default", "stated"),
        default="default",
        help="the compiler's default objective (the missions' stated one dropped; default) or "
        "the stated squared jerk, as the paper writes it",
    )
    ap.add_argument(
        "--scaling",
        action="store_true",
        help="time the growth with obstacles, UAVs, segments and instructions instead "
        "(at the defaults; --count, --set, --3d and --pairs are not used)",
    )
    ap.add_argument(
        "--scaling-axes",
        default=",".join(SCALING_SIZES),
        help=f"with --scaling: comma separated axes (default {','.join(SCALING_SIZES)})",
    )
    args = ap.parse_args(argv)
    if args.count < 0 or args.count_3d < 0 or args.count + args.count_3d < 1:
        ap.error("--count and --3d must be non-negative and give at least one mission")
    if args.time_limit <= 0:
        ap.error("--time-limit must be positive")
    if args.scaling:
        return main_scaling(args, parse_axes(args.scaling_axes, ap))
    pairs = parse_pairs(args.pairs, ap)
    installed = {f"{b}:{s}" for b, s in installed_pairs()}
    for b, s, _ in pairs:
        if f"{b}:{s}" not in installed:
            print(f"warning: {b}:{s} is not installed here; its runs will fail", file=sys.stderr)

    t_gen = time.perf_counter()
    missions = mission_set(args.mission_set, args.count, args.seed, args.count_3d)
    gen_s = time.perf_counter() - t_gen
    rejected = sum(m.attempts - 1 for m in missions)
    print(
        f"{len(missions)} missions (set {args.mission_set}, seed {args.seed}) generated in "
        f"{gen_s:.1f} s; "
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
            r = run_one(m, b, s, args.time_limit, mem, args.objective)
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
                "set": args.mission_set,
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

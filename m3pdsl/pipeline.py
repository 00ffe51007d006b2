"""Mission to verified plan: lower, solve, read the solution back, verify against the mission.

The one place that runs the stages after the front end in order; the CLI and benchmarks call it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from m3pdsl.backends import SolveResult, Status, solve
from m3pdsl.compiler.lower import Lowered, lower
from m3pdsl.ir import models as ir
from m3pdsl.verify import Verdict, verify_uav

DEFAULT_BACKEND = "cvxpy"
DEFAULT_SOLVER = "highs"


@dataclass
class MissionSolution:
    status: Status
    message: str
    lowered: Lowered | None = None
    result: SolveResult | None = None
    paths: dict[str, np.ndarray] = field(default_factory=dict)
    points: dict[str, np.ndarray] = field(default_factory=dict)
    verdict: Verdict | None = None
    times: dict[str, float] = field(default_factory=dict)

    @property
    def verified(self) -> bool:
        return self.verdict is not None and self.verdict.ok

    def to_json(self) -> dict:
        r = self.result
        return {
            "status": self.status.value,
            "message": self.message,
            "objective": None if r is None else r.objective,
            "gap": None if r is None else r.gap,
            "solver": None if r is None else r.solver,
            "backend": None if r is None else r.backend,
            "strategy": None if r is None else r.strategy,
            "times_s": self.times,
            "verified": self.verified,
            "verdict": None if self.verdict is None else self.verdict.to_json(),
            "paths": {k: v.tolist() for k, v in self.paths.items()},
            "points": {k: v.tolist() for k, v in self.points.items()},
            "call_log": [] if self.lowered is None else list(self.lowered.model.call_log),
            "model": None if self.lowered is None else self.lowered.model.stats().as_dict(),
        }


def solve_mission(
    mission: ir.Mission,
    backend: str | None = None,
    solver: str | None = None,
    time_limit: float | None = None,
    gap: float | None = None,
    threads: int | None = None,
) -> MissionSolution:
    """Solve a checked mission. Arguments override the mission's `solve { ... }` settings."""
    settings = mission.solve or ir.SolveSettings()
    backend = backend or settings.backend or DEFAULT_BACKEND
    solver = solver or settings.solver or DEFAULT_SOLVER
    time_limit = time_limit if time_limit is not None else settings.time_limit
    gap = gap if gap is not None else settings.gap
    threads = threads if threads is not None else settings.threads

    t0 = time.perf_counter()
    lowered = lower(mission)
    t1 = time.perf_counter()
    times = {"regions": lowered.region_time_s, "compile": t1 - t0 - lowered.region_time_s}
    if lowered.infeasible is not None:
        return MissionSolution(Status.INFEASIBLE, lowered.infeasible, lowered, times=times)
    result = solve(
        lowered.model,
        backend=backend,
        solver=solver,
        time_limit=time_limit,
        gap=gap,
        threads=threads,
    )
    t2 = time.perf_counter()
    times["solve"] = t2 - t1
    out = MissionSolution(result.status, result.message, lowered, result, times=times)
    if result.status is Status.INFEASIBLE:
        out.message = f"{explain_infeasible(mission, lowered)} ({result.message})"
    if result.x is None:
        return out
    out.paths = {n: result.value(tr.C) for n, tr in lowered.trajectories.items()}
    out.points = {n: result.value(P) for n, P in lowered.points.items()}
    out.verdict = verify_uav(mission, out.paths, out.points)
    times["verify"] = time.perf_counter() - t2
    return out


def explain_infeasible(mission: ir.Mission, lowered: Lowered) -> str:
    """A reason for an infeasible MIP in the mission's terms: a fixed point in no safe region,
    start and goal in regions no chain of overlaps joins, or else the instructions and segments."""
    from m3pdsl.geometry.regions import components

    regions = lowered.regions
    comp = components(regions)
    fixed: dict[str, list[float]] = {
        p.name: p.position for p in mission.points if p.position is not None
    }

    def where(v) -> list[float] | None:
        if isinstance(v, list):
            return v
        if isinstance(v, ir.Ref) and v.quantity is None:
            return fixed.get(v.name)
        return None

    for a in mission.agents:
        ends = {q: where(getattr(a, q, None)) for q in ("start", "goal")}
        homes = {}
        for q, p in ends.items():
            if p is None:
                continue
            inside = {comp[i] for i, r in enumerate(regions) if r.contains(p)}
            if not inside:
                return (
                    f"the {q} of `{a.name}` {tuple(round(x, 4) for x in p)} lies in no safe region; "
                    "move it away from the obstacles or ask for more regions (`discretize { regions N }`)"
                )
            homes[q] = inside
        if len(homes) == 2 and not homes["start"] & homes["goal"]:
            return (
                f"no chain of overlapping safe regions joins the start and goal of `{a.name}`: the free "
                "space between them is cut off, or more regions are needed (`discretize { regions N }`)"
            )
    return (
        "the regions, the spatial instructions and the segment counts cannot all be met; "
        "give more `segments` or check that the instructions can be done in that order"
    )

"""Mission to verified plan: lower, solve, read the solution back, verify against the mission.

The one place that runs the stages after the front end in order; the CLI and benchmarks call it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from m3pdsl.backends import SolveResult, Status, solve
from m3pdsl.backends.solve import (
    PROBE_TIME_S,
    first_hand_infeasible,
    resolve_time_limit,
    time_left,
)
from m3pdsl.compiler.lower import (
    DEFAULT_SIDE_WIDTH,
    Lowered,
    LoweringError,
    default_resolution,
    default_segments,
    lower,
    obstacle_shape,
    region_count,
)
from m3pdsl.compiler.proofs import prove_infeasible
from m3pdsl.geometry.regions import OutOfTime
from m3pdsl.ir import models as ir
from m3pdsl.primitives import ik
from m3pdsl.verify import Verdict
from m3pdsl.verify.biped import active_steps
from m3pdsl.verify.mission import ArmPlan, GraspPlan, Plan, WalkPlan, verify_mission

DEFAULT_BACKEND = "direct"  # the flat model's arrays straight to HiGHS (`backends.direct_backend`)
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
    plan: Plan | None = None
    # why this discretization found no plan, in the mission's terms, where a stage knows it
    explanation: str | None = None
    # the discretization of each round, {(owner, knob): value}, where the compiler refined it
    refinement: list[dict[tuple[str, str], float]] = field(default_factory=list)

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
            "arms": {}
            if self.plan is None
            else {k: a.pivots.tolist() for k, a in self.plan.arms.items()},
            "footsteps": {}
            if self.plan is None
            else {k: w.steps.tolist() for k, w in self.plan.walks.items()},
            "contacts": {}
            if self.plan is None
            else {k: g.contacts.tolist() for k, g in self.plan.grasps.items()},
            "refinement": [
                {f"{owner}.{knob}": v for (owner, knob), v in r.items()} for r in self.refinement
            ],
            "call_log": [] if self.lowered is None else list(self.lowered.model.call_log),
            "model": None if self.lowered is None else self.lowered.model.stats().as_dict(),
        }


STRATEGIES = ("auto", "route", "gcs", "joint", "sequential")
# how each strategy searches the one MIP (`backends.solve`'s `search`)
SEARCH_OF = {"auto": "hint+full", "route": "hint", "gcs": "hint", "joint": "full"}
AUTO_IMPROVE_S = 2.0  # the most the whole MIP searches after the routes' plan, under "auto"
REFINE_ROUNDS = 3  # the discretization as lowered, then twice refined
ROUND_SHARE = 0.75  # of the time left, what a round may take when another may follow
SEGMENT_GROWTH = 1.5  # each refinement: segments, regions and steps times this
# statuses after which a finer discretization may still find a plan
_NO_PLAN_YET = (Status.INFEASIBLE, Status.TIME_LIMIT, Status.NO_PLAN)


def backend_for(solver: str) -> str:
    """The backend a solve takes when neither the caller nor the mission names one: the default
    (`DEFAULT_BACKEND`), or the first backend that knows `solver` where the default does not
    (`solve { solver scip }` alone runs through CVXPY, not into an unknown-solver error)."""
    from m3pdsl.backends.registry import backend_names, get_backend

    for name in (DEFAULT_BACKEND, *backend_names()):
        if any(c.solver == solver for c in get_backend(name).known_solvers()):
            return name
    return DEFAULT_BACKEND


def mission_time_limit(time_limit, settings: ir.SolveSettings | None = None) -> float | None:
    """The seconds a mission's solve runs under: `time_limit` if given, else the mission's
    `solve { time_limit }`, else `DEFAULT_TIME_LIMIT`; None (no limit) for `"none"`."""
    value = time_limit if time_limit is not None else (settings or ir.SolveSettings()).time_limit
    return resolve_time_limit(value)


def solve_mission(
    mission: ir.Mission,
    backend: str | None = None,
    solver: str | None = None,
    time_limit: float | str | None = None,
    gap: float | None = None,
    threads: int | None = None,
    strategy: str | None = None,
) -> MissionSolution:
    """Solve a checked mission. Arguments override the mission's `solve { ... }` settings.

    Every solve is bounded: `time_limit` (else the mission's, else `DEFAULT_TIME_LIMIT`; `"none"`
    lifts it) covers the proofs, every refinement round and the explanation. A status never
    overclaims: INFEASIBLE only with a proof about the mission itself
    (`compiler.proofs.prove_infeasible`); a MIP without a solution at the discretization used is
    NO_PLAN, after the compiler has refined what the mission left open
    (`discretize { refine auto }`, the default), and its message lists what was tried.

    `strategy` picks how the one MIP of every agent and coupling is searched (`SEARCH_OF`):
    "route" takes the compiler's routes through the safe regions (`compiler.route`, one per UAV,
    meeting its instructions) with the region assignment fixed, so the trajectory is a convex
    QP, and searches the whole MIP only where that has no solution; "gcs" is "route" with each
    route chosen by Drake's graph of convex sets over the same product graph (`compiler.gcs`:
    a convex relaxation and rounding, never longer than the Dijkstra route, slower to find);
    "auto" (the default) takes the routes' plan, then lets the whole MIP search from it as
    long as the routes took, at most `AUTO_IMPROVE_S` seconds (`backends.solve`); "joint"
    solves the whole MIP as the paper's programs pose it, the routes only where its
    own search finds no solution in its share of the time. "sequential" solves the agents
    one at a time in the mission's order, each taking the interfaces the earlier ones chose as
    fixed (the paper's dataset composition and Expert-MIP baseline)."""
    settings = mission.solve or ir.SolveSettings()
    solver = solver or settings.solver or DEFAULT_SOLVER
    backend = backend or settings.backend or backend_for(solver)
    limit = mission_time_limit(time_limit, settings)
    gap = gap if gap is not None else settings.gap
    threads = threads if threads is not None else settings.threads
    strategy = strategy or settings.strategy or "auto"
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown strategy {strategy!r}: use {' or '.join(STRATEGIES)}")
    t0 = time.perf_counter()
    proof = prove_infeasible(mission)
    proof_time = time.perf_counter() - t0
    if proof is not None:
        # lowered all the same, unsolved: its call log and model say what the mission uses
        try:
            lowered = lower(mission, deadline=None if limit is None else t0 + limit)
        except (LoweringError, ValueError, OutOfTime):
            lowered = None
        times = {"proofs": proof_time, "compile": time.perf_counter() - t0 - proof_time}
        return MissionSolution(Status.INFEASIBLE, proof, lowered, times=times)
    if strategy == "sequential" and len(mission.agents) > 1:
        out = _solve_sequential(mission, backend, solver, limit, gap, threads)
    else:
        out = _solve_refined(mission, backend, solver, limit, gap, threads, t0, strategy)
    out.times = {"proofs": proof_time, **out.times}
    return out


def _knobs(mission: ir.Mission, lowered: Lowered | None) -> dict[tuple[str, str], float]:
    """The discretization a lowering used, as {(owner, knob): value}: owner an agent's name or
    "discretize" for the mission's own settings."""
    disc = mission.discretization or ir.Discretization()
    out: dict[tuple[str, str], float] = {}
    if lowered is not None:
        if lowered.regions and lowered.region_source != "cover":  # a cover is exact: no knob
            out[("discretize", "regions")] = disc.regions or region_count(mission)
        for n, tr in lowered.trajectories.items():
            out[(n, "segments")] = tr.segments
        for n, chain in lowered.chains.items():
            out[(n, "facets")] = chain.facets
        for n, walk in lowered.walks.items():
            out[(n, "steps")] = walk.steps.steps
    shapes_of = {o.name: obstacle_shape(o) for o in mission.objects}
    for a in mission.agents:
        if isinstance(a, ir.FingersAgent | ir.GripperAgent):
            out[(a.name, "resolution")] = a.resolution or default_resolution(shapes_of[a.object])
        if isinstance(a, ir.UavAgent) and (a.name, "segments") not in out:
            out[(a.name, "segments")] = a.segments or default_segments(a)
        if isinstance(a, ir.ArmAgent | ir.GripperAgent) and (a.name, "facets") not in out:
            out[(a.name, "facets")] = a.facets or ik.DEFAULT_FACETS
    if any(getattr(a, "instructions", None) for a in mission.agents):
        out[("discretize", "side_width")] = disc.side_width or DEFAULT_SIDE_WIDTH
    return out


_KNOB_FIELDS = {"segments", "facets", "steps", "resolution"}


def _fixed_by_hand(mission: ir.Mission) -> set[tuple[str, str]]:
    disc = mission.discretization or ir.Discretization()
    out = {("discretize", k) for k in ("regions", "side_width") if getattr(disc, k) is not None}
    for a in mission.agents:
        out |= {(a.name, k) for k in _KNOB_FIELDS if getattr(a, k, None) is not None}
    return out


def _refined(
    mission: ir.Mission, base: dict[tuple[str, str], float], level: int
) -> tuple[ir.Mission, dict[tuple[str, str], float]] | None:
    """`mission` with every knob it left open raised `level` times from `base` (segments,
    regions and steps by `SEGMENT_GROWTH`, facets doubled, resolution and side width halved);
    None when the mission fixes them all."""
    hand = _fixed_by_hand(mission)
    free = {k: v for k, v in base.items() if k not in hand}
    if not free:
        return None
    new: dict[tuple[str, str], float] = {}
    for (owner, knob), v in free.items():
        if knob in ("segments", "regions", "steps"):
            new[(owner, knob)] = math.ceil(v * SEGMENT_GROWTH**level)
        elif knob == "facets":
            new[(owner, knob)] = min(int(v) * 2**level, 128)
        else:
            new[(owner, knob)] = v / 2**level
    agents = []
    for a in mission.agents:
        upd = {k: new[(a.name, k)] for k in _KNOB_FIELDS if (a.name, k) in new}
        agents.append(a.model_copy(update=upd) if upd else a)
    disc = (mission.discretization or ir.Discretization()).model_copy(
        update={
            k: new[("discretize", k)] for k in ("regions", "side_width") if ("discretize", k) in new
        }
    )
    return mission.model_copy(update={"agents": agents, "discretization": disc}), new


def _knob_text(owner: str, knob: str) -> str:
    return f"{knob}" if owner == "discretize" else f"{owner} {knob}"


def _tried_text(rounds: list[dict[tuple[str, str], float]]) -> str:
    keys = list(dict.fromkeys(k for r in rounds for k in r))
    parts = []
    for key in keys:
        vals = list(dict.fromkeys(r[key] for r in rounds if key in r))
        parts.append(f"{_knob_text(*key)} " + ", ".join(f"{v:.4g}" for v in vals))
    return "; ".join(parts)


def _solve_refined(
    mission, backend, solver, limit, gap, threads, t0, strategy="auto"
) -> MissionSolution:
    """Solve at the discretization as lowered; while no plan is found, refine what the mission
    left open and solve again, every round within the one time limit."""
    refine = (mission.discretization or ir.Discretization()).refine != "off"
    rounds: list[dict[tuple[str, str], float]] = []
    times: dict[str, float] = {}
    current, base, sol, error, unverified = mission, None, None, None, None
    for level in range(REFINE_ROUNDS if refine else 1):
        if level > 0:
            step = _refined(mission, base, level)
            if step is None:
                break
            current = step[0]
        left = time_left(limit, t0, 0.0)
        if left is not None and left <= 0.05 * limit and level > 0:
            break
        last = level == (REFINE_ROUNDS if refine else 1) - 1
        share = left if last or left is None else ROUND_SHARE * left
        try:
            sol = _solve_once(current, backend, solver, share, gap, threads, level, strategy)
        except LoweringError as e:  # e.g. fewer candidate contacts than fingers at a resolution
            if not refine or last:
                raise
            error, sol = e, None
        for k, v in ({} if sol is None else sol.times).items():
            times[k] = times.get(k, 0.0) + v
        knobs = _knobs(current, None if sol is None else sol.lowered)
        rounds.append(knobs)
        if base is None:
            base = knobs
        if sol is not None and sol.plan is not None and not sol.verified:
            # the formulation's plan fails the mission's own checks: a finer discretization
            # (more facets, segments, regions) may give one that passes; this one is kept
            unverified = unverified or sol
            continue
        if sol is not None and (sol.plan is not None or sol.status not in _NO_PLAN_YET):
            break
    if unverified is not None and (sol is None or not sol.verified):
        sol = unverified
    if sol is None:
        raise error
    sol.times = times
    if len(rounds) > 1:
        times_text = {2: "once", 3: "twice"}.get(len(rounds), f"{len(rounds) - 1} times")
        note = f"refined {times_text}: {_tried_text(rounds)}"
        sol.message = f"{sol.message}; {note}" if sol.plan is not None else sol.message
        sol.refinement = rounds
    if sol.plan is not None or sol.status not in _NO_PLAN_YET:
        return sol
    return _no_plan(mission, current, sol, rounds, limit, t0)


def _no_plan(mission, current, sol, rounds, limit, t0) -> MissionSolution:
    """The answer when every round ended without a plan: TIME_LIMIT where the last round ran out
    of time, else NO_PLAN, with the reason in the mission's terms, what was tried and what a
    mission that fixes the discretization by hand should raise."""
    hand = _fixed_by_hand(mission)
    left = time_left(limit, t0, 0.0)
    reason = None
    if sol.lowered is not None and (left is None or left > 0.5):
        probe = PROBE_TIME_S if left is None else min(PROBE_TIME_S, 0.5 * left)
        reason = sol.explanation or explain_no_plan(current, sol.lowered, probe)
    reason = reason or sol.explanation or sol.message
    tried = _tried_text(rounds)
    fixed = sorted({k for r in rounds for k in r if k in hand})
    advice = ""
    if fixed:
        # finer is smaller for a spacing or a width, larger for a count
        steps = [
            f"{'lower' if knob in ('resolution', 'side_width') else 'raise'} "
            f"`{_knob_text(owner, knob)}`"
            for owner, knob in fixed
        ]
        advice = "; the mission fixes what the compiler would refine: " + ", ".join(steps)
    if (mission.discretization or ir.Discretization()).refine == "off":
        advice += "; the compiler did not refine (`discretize { refine off }`): drop it"
    status = Status.TIME_LIMIT if sol.status is Status.TIME_LIMIT else Status.NO_PLAN
    head = (
        "no plan within the time limit"
        if status is Status.TIME_LIMIT
        else ("no plan at this discretization")
    )
    sol.status = status
    sol.message = f"{head}: {reason} (tried {tried}){advice}"
    sol.refinement = rounds
    return sol


def _solve_once(
    mission, backend, solver, time_limit, gap, threads, level=0, strategy="auto"
) -> MissionSolution:
    """One lowering and one solve at the mission's discretization; from refinement `level` 1 on
    the lowering adds arms' witness regions (`lower(witnesses=True)`). A MIP without a solution
    comes back INFEASIBLE or TIME_LIMIT about the MIP, not the mission."""
    t0 = time.perf_counter()
    if time_limit is not None and time_limit <= 0:
        why = "the time limit ran out before the mission was lowered"
        out = MissionSolution(Status.TIME_LIMIT, why, None)
        out.explanation = why
        return out
    try:
        lowered = lower(
            mission,
            witnesses=level > 0,
            routes="gcs" if strategy == "gcs" else "length",
            deadline=None if time_limit is None else t0 + time_limit,
        )
    except OutOfTime as e:
        out = MissionSolution(
            Status.TIME_LIMIT, str(e), None, times={"regions": time.perf_counter() - t0}
        )
        out.explanation = str(e)
        return out
    t1 = time.perf_counter()
    times = {"regions": lowered.region_time_s, "compile": t1 - t0 - lowered.region_time_s}
    if lowered.infeasible is not None:
        out = MissionSolution(Status.INFEASIBLE, lowered.infeasible, lowered, times=times)
        out.explanation = lowered.infeasible
        return out
    reason = hands_alone(mission, lowered, time_limit, backend, solver)
    t1b = time.perf_counter()
    if _hand_shares_model(mission, lowered):
        times["grasp check"] = t1b - t1
    if reason is not None:
        out = MissionSolution(
            Status.INFEASIBLE, f"{reason} (the hand's grasp alone)", lowered, times=times
        )
        out.explanation = reason
        return out
    result = solve(
        lowered.model,
        backend=backend,
        solver=solver,
        time_limit=time_left(time_limit, t0, 0.1),
        gap=gap,
        threads=threads,
        hints=lowered.hints(),
        search=SEARCH_OF.get(strategy, "full"),
        improve_time=AUTO_IMPROVE_S if strategy == "auto" else None,
    )
    t2 = time.perf_counter()
    times["solve"] = t2 - t1b
    out = MissionSolution(result.status, result.message, lowered, result, times=times)
    if result.x is None and (advice := lowered.route_advice()) is not None:
        out.message = f"{result.message}; {advice}"
        out.explanation = advice
    if result.x is None:
        return out
    out.paths = {n: result.value(tr.C) for n, tr in lowered.trajectories.items()}
    out.points = {n: result.value(P) for n, P in lowered.points.items()}
    plan = Plan(paths=out.paths, points=out.points)
    for n, chain in lowered.chains.items():
        owner = lowered.holding.get(n)
        holds = None if owner is None else lowered.grasps[owner].object
        plan.arms[n] = ArmPlan(result.value(chain.P), chain.facets, holds)
    for n, walk in lowered.walks.items():
        fs = walk.steps
        plan.walks[n] = WalkPlan(
            active_steps(result, fs), fs.step_length, fs.e_lat, fs.min_separation, fs.stance_width
        )
    for n, g in lowered.grasps.items():
        picked = np.argmax(result.value(g.selection.F), axis=1)
        first = int(np.argmax(result.value(g.held.h)))  # the held contact goes first
        order = [first] + [j for j in range(len(picked)) if j != first]
        plan.grasps[n] = GraspPlan(
            result.value(g.selection.X)[order], g.candidates.normals[picked[order]]
        )
    out.plan = plan
    out.verdict = verify_mission(mission, plan)
    times["verify"] = time.perf_counter() - t2
    return out


_POINT_FIELDS = ("start", "goal", "base", "target", "left", "right")


def _stage(mission: ir.Mission, agent, solved: dict[str, np.ndarray]) -> ir.Mission:
    """The sub-mission of one agent: what earlier stages solved is fixed, what later stages
    will solve is left free, and only this agent's objective terms stay."""

    def fixed_or(ref):
        if not isinstance(ref, ir.Ref):
            return ref, True
        key = ref.name if ref.quantity is None else f"{ref.name}.{ref.quantity}"
        if key in solved:
            return [float(x) for x in solved[key]], True
        if ref.quantity is None or ref.name == agent.name:
            return ref, True  # a shared point this stage chooses, or its own quantity
        return None, False  # another agent's, solved later: free for now

    update = {}
    for q in _POINT_FIELDS:
        if hasattr(agent, q):
            update[q] = fixed_or(getattr(agent, q))[0]
    couplings = []
    for c in mission.couplings:
        sides = [c.lhs, c.rhs]
        if not any(isinstance(x, ir.Ref) and x.name == agent.name for x in sides):
            continue
        lhs, ok_l = fixed_or(c.lhs)
        rhs, ok_r = fixed_or(c.rhs)
        if not (ok_l and ok_r):
            continue
        if not isinstance(lhs, ir.Ref):
            lhs, rhs = rhs, lhs
        if isinstance(lhs, ir.Ref):
            couplings.append(ir.Coupling(lhs=lhs, rhs=rhs))
    distances = []
    for d in mission.distances:
        a, ok_a = fixed_or(d.a)
        b, ok_b = fixed_or(d.b)
        if ok_a and ok_b and (isinstance(a, ir.Ref) or isinstance(b, ir.Ref)):
            distances.append(d.model_copy(update={"a": a, "b": b}))
    objective = mission.objective
    if objective is not None:
        terms = [
            t.model_copy(update={"agents": [agent.name]})
            for t in objective.terms
            if agent.name in t.agents
        ]
        objective = objective.model_copy(update={"terms": terms})
    points = [
        p.model_copy(update={"position": [float(x) for x in solved[p.name]]})
        if p.position is None and p.name in solved
        else p
        for p in mission.points
    ]
    return mission.model_copy(
        update={
            "agents": [agent.model_copy(update=update)],
            "couplings": couplings,
            "distances": distances,
            "objective": objective,
            "points": points,
        }
    )


def _interfaces(mission: ir.Mission, agent, solved: dict[str, np.ndarray]) -> list[str]:
    """`quantity = value` for each of the agent's points an earlier stage fixed."""
    out = []
    refs = [(f"{agent.name}.{q}", getattr(agent, q, None)) for q in _POINT_FIELDS]
    for c in mission.couplings:
        if c.lhs.name == agent.name:
            refs.append((str(c.lhs), c.rhs))
        elif isinstance(c.rhs, ir.Ref) and c.rhs.name == agent.name:
            refs.append((str(c.rhs), c.lhs))
    for mine, ref in refs:
        if isinstance(ref, ir.Ref) and ref.name != agent.name:
            key = ref.name if ref.quantity is None else f"{ref.name}.{ref.quantity}"
            if key in solved:
                where = ", ".join(f"{float(x):.4g}" for x in solved[key])
                out.append(f"`{mine}` = `{ref}` = ({where})")
    return out


def _solve_sequential(mission, backend, solver, time_limit, gap, threads) -> MissionSolution:
    plan = Plan()
    solved: dict[str, np.ndarray] = {}
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    last = None
    for k, agent in enumerate(mission.agents):
        left = "none" if time_limit is None else max(1.0, time_limit - (time.perf_counter() - t0))
        sub = _stage(mission, agent, solved)
        part = solve_mission(sub, backend, solver, left, gap, threads, strategy="joint")
        last = part
        for key, v in part.times.items():
            times[key] = times.get(key, 0.0) + v
        if part.plan is None:
            fixed_here = _interfaces(mission, agent, solved)
            if fixed_here:
                msg = (
                    f"stage {k + 1} of {len(mission.agents)} (`{agent.name}`) found no plan with "
                    f"the interfaces the earlier stages fixed: {', '.join(fixed_here)} "
                    f"({part.status.value}); the joint strategy chooses them together"
                )
            else:
                msg = f"stage {k + 1} of {len(mission.agents)} (`{agent.name}`): {part.message}"
            # the first stage is the agent alone, a relaxation of the mission: its proof holds
            # for the mission; a later stage's failure may be the earlier stages' choice
            status = part.status if k == 0 or part.status is Status.TIME_LIMIT else Status.NO_PLAN
            return MissionSolution(status, msg, part.lowered, part.result, times=times)
        for attr in ("paths", "points", "arms", "walks", "grasps"):
            getattr(plan, attr).update(getattr(part.plan, attr))
        solved.update({n: np.asarray(v, float) for n, v in part.plan.points.items()})
        solved.update(part.plan.quantities())
        for n, c in part.plan.paths.items():
            solved[f"{n}.start"], solved[f"{n}.goal"] = c[0, 0], c[-1, 3]
    t1 = time.perf_counter()
    out = MissionSolution(
        last.status,
        f"sequential: {len(mission.agents)} stages, each taking the earlier interfaces as fixed",
        last.lowered,
        last.result,
        paths=plan.paths,
        points=plan.points,
        times=times,
        plan=plan,
    )
    out.verdict = verify_mission(mission, plan)
    times["verify"] = times.get("verify", 0.0) + time.perf_counter() - t1
    return out


def explain_no_plan(mission: ir.Mission, lowered: Lowered, probe_time: float = PROBE_TIME_S) -> str:
    """Why the MIP of this discretization has no solution, in the mission's terms: a fixed point
    in no safe region, start and goal in regions no chain of overlaps joins, an agent without a
    plan even alone (each probe at most `probe_time` s), couplings, or else the instructions and
    segments. A hint of what to raise, never a proof about the mission (`compiler.proofs`)."""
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
    if len(mission.agents) > 1 or any(a.modality != "uav" for a in mission.agents):
        alone = _agent_alone(mission, probe_time)
        if alone is not None:
            return alone
    if len(mission.agents) > 1:
        links = [f"`{c.lhs} = {c.rhs}`" for c in mission.couplings]
        links += [
            f"`{a.name}.{q} = {getattr(a, q)}`"
            for a in mission.agents
            for q in ("start", "goal", "base", "target", "left", "right")
            if isinstance(getattr(a, q, None), ir.Ref)
        ]
        links += [f"`distance({d.a}, {d.b}) {d.sense} {d.bound:g}`" for d in mission.distances]
        if links:
            return (
                "each agent can do its part alone, but no plan was found for all together: "
                "the couplings "
                + ", ".join(links)
                + " may not all hold; loosen one of them (free a shared point, move a fixed one)"
            )
    advice = lowered.route_advice()
    if advice is not None:
        return advice
    return (
        "the regions, the spatial instructions and the segment counts cannot all be met; "
        "give more `segments` or check that the instructions can be done in that order"
    )


def _agent_alone(mission: ir.Mission, probe_time: float = PROBE_TIME_S) -> str | None:
    """Solve each agent on its own (its fixed points kept, couplings to others dropped, no
    objective); the first one that is infeasible even alone is the reason, in its own terms."""
    for a in mission.agents:
        if isinstance(a, ir.GripperAgent | ir.FingersAgent):
            hand = _hand_of(a)
            if _infeasible_alone(mission, hand, probe_time):
                return _no_closure(hand)
        if isinstance(a, ir.UavAgent) and len(mission.agents) == 1:
            continue
        if _infeasible_alone(mission, a, probe_time):
            if isinstance(a, ir.BipedAgent):
                return (
                    f"the biped `{a.name}` found no walk from its feet to its goal in its steps "
                    "between the obstacles, even alone: give more `steps` or a longer "
                    "`step_length`"
                )
            if isinstance(a, ir.ArmAgent | ir.GripperAgent):
                plain = a.model_copy(update={"instructions": []})
                if a.instructions and not _infeasible_alone(mission, plain, probe_time):
                    said = ", ".join(
                        f"`pass {s.side.value}{' of' if s.side.value in ('left', 'right') else ''}"
                        f" {s.obstacle}`"
                        for ins in a.instructions
                        for s in ins.sequence
                    )
                    return (
                        f"the {a.modality} `{a.name}` reaches its target, but not with {said}: "
                        "its links cannot lie on that side while the tip is at the target "
                        "(move the target, or drop the instruction)"
                    )
                goal = "its target" if isinstance(a, ir.ArmAgent) else f"`{a.object}`"
                return (
                    f"the {a.modality} `{a.name}` found no way to reach {goal} with its links "
                    "clear of the obstacles (with the room its relaxed joint angles need), even "
                    "alone: "
                    "move the target or the base, change the links, or give more `facets` "
                    "(each link may then be off its length by less, so it needs less room)"
                )
            return (
                f"the uav `{a.name}` found no path for its own start, goal and instructions, "
                "even alone: give more `segments` or check its instructions"
            )
    return None


def _hand_of(a: ir.GripperAgent | ir.FingersAgent) -> ir.FingersAgent:
    """The hand of a gripper or fingers agent on its own: its contact selection, wrench and
    force-closure blocks are lowered exactly as in the agent (same candidates, friction and
    robustness floor; a gripper's tip tie to its chain dropped)."""
    return ir.FingersAgent(
        name=a.name,
        object=a.object,
        count=a.count or 2,
        friction=a.friction,
        resolution=a.resolution,
    )


def _no_closure(hand: ir.FingersAgent) -> str:
    return (
        f"no {hand.count} contacts on `{hand.object}` hold it in force closure with "
        f"friction {hand.friction:g} (among the candidates sampled on its boundary): "
        "give more contacts (`count`), a higher `friction` or a finer `resolution`"
    )


def hands_alone(
    mission: ir.Mission,
    lowered: Lowered,
    time_limit: float | None,
    backend: str = DEFAULT_BACKEND,
    solver: str = DEFAULT_SOLVER,
) -> str | None:
    """Before the joint MIP of a mission where a hand (fingers or gripper) shares the model with
    other agents: solve the rows of each hand's grasp alone (contact selection, wrench, force
    closure), a small MILP. They are a subset of the joint model's rows, so a grasp that cannot
    close alone proves the whole mission infeasible, which the joint MIP often cannot prove
    within its time limit (the drone's and the arm's binaries hide it). Returns the reason, or
    None (the grasp closes alone, or the check ran out of its share of the time)."""
    if not _hand_shares_model(mission, lowered):
        return None
    names = list(lowered.grasps)
    blocks = [lowered.grasps[n].blocks for n in names]
    i = first_hand_infeasible(lowered.model, blocks, backend, solver, time_limit)
    return None if i is None else _no_closure(_hand_of(mission.agent(names[i])))


def _hand_shares_model(mission: ir.Mission, lowered: Lowered) -> bool:
    return len(mission.agents) > 1 and bool(lowered.grasps)


def _infeasible_alone(mission: ir.Mission, agent, probe_time: float = PROBE_TIME_S) -> bool:
    fields = {}
    for q in ("start", "goal", "base", "target", "left", "right"):
        v = getattr(agent, q, None)
        if isinstance(v, ir.Ref) and v.quantity is not None:
            fields[q] = None
    solo = mission.model_copy(
        update={
            "agents": [agent.model_copy(update=fields)],
            "couplings": [],
            "distances": [],
            "objective": ir.Objective(sense="satisfy"),
        }
    )
    try:
        low = lower(solo)
    except (LoweringError, ValueError):  # a sub-mission the lowering refuses explains nothing
        return False
    if low.infeasible is not None:
        return True
    res = solve(low.model, time_limit=probe_time)
    return res.status is Status.INFEASIBLE

"""Mission to verified plan: lower, solve, read the solution back, verify against the mission.

The one place that runs the stages after the front end in order; the CLI and benchmarks call it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from m3pdsl.backends import SolveResult, Status, solve
from m3pdsl.backends.solve import PROBE_TIME_S, first_hand_infeasible, time_left
from m3pdsl.compiler.lower import Lowered, LoweringError, lower
from m3pdsl.ir import models as ir
from m3pdsl.verify import Verdict
from m3pdsl.verify.biped import active_steps
from m3pdsl.verify.mission import ArmPlan, GraspPlan, Plan, WalkPlan, verify_mission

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
    plan: Plan | None = None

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
            "call_log": [] if self.lowered is None else list(self.lowered.model.call_log),
            "model": None if self.lowered is None else self.lowered.model.stats().as_dict(),
        }


STRATEGIES = ("joint", "sequential")


def solve_mission(
    mission: ir.Mission,
    backend: str | None = None,
    solver: str | None = None,
    time_limit: float | None = None,
    gap: float | None = None,
    threads: int | None = None,
    strategy: str | None = None,
) -> MissionSolution:
    """Solve a checked mission. Arguments override the mission's `solve { ... }` settings.

    `strategy` "joint" (the default) solves every agent and coupling in one MIP; "sequential"
    solves the agents one at a time in the mission's order, each taking the interfaces the
    earlier ones chose as fixed (the paper's dataset composition and Expert-MIP baseline)."""
    settings = mission.solve or ir.SolveSettings()
    backend = backend or settings.backend or DEFAULT_BACKEND
    solver = solver or settings.solver or DEFAULT_SOLVER
    time_limit = time_limit if time_limit is not None else settings.time_limit
    gap = gap if gap is not None else settings.gap
    threads = threads if threads is not None else settings.threads
    strategy = strategy or settings.strategy or "joint"
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown strategy {strategy!r}: use {' or '.join(STRATEGIES)}")
    if strategy == "sequential" and len(mission.agents) > 1:
        return _solve_sequential(mission, backend, solver, time_limit, gap, threads)

    t0 = time.perf_counter()
    lowered = lower(mission)
    t1 = time.perf_counter()
    times = {"regions": lowered.region_time_s, "compile": t1 - t0 - lowered.region_time_s}
    if lowered.infeasible is not None:
        return MissionSolution(Status.INFEASIBLE, lowered.infeasible, lowered, times=times)
    reason = hands_alone(mission, lowered, time_limit, backend, solver)
    t1b = time.perf_counter()
    if _hand_shares_model(mission, lowered):
        times["grasp check"] = t1b - t1
    if reason is not None:
        return MissionSolution(
            Status.INFEASIBLE, f"{reason} (proved by the hand's grasp alone)", lowered, times=times
        )
    result = solve(
        lowered.model,
        backend=backend,
        solver=solver,
        time_limit=time_left(time_limit, t1, 0.1),
        gap=gap,
        threads=threads,
        hints=lowered.hints(),
    )
    t2 = time.perf_counter()
    times["solve"] = t2 - t1b
    out = MissionSolution(result.status, result.message, lowered, result, times=times)
    if result.status is Status.INFEASIBLE:
        out.message = f"{explain_infeasible(mission, lowered)} ({result.message})"
    elif result.x is None and (advice := lowered.route_advice()) is not None:
        out.message = f"{result.message}; {advice}"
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
        left = None if time_limit is None else max(1.0, time_limit - (time.perf_counter() - t0))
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
            status = part.status if k == 0 else Status.INFEASIBLE
            if part.status is Status.TIME_LIMIT:
                status = Status.TIME_LIMIT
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
    if len(mission.agents) > 1 or any(a.modality != "uav" for a in mission.agents):
        alone = _agent_alone(mission)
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
                "each agent can do its part alone, but not all together: the couplings "
                + ", ".join(links)
                + " cannot all hold; loosen one of them (free a shared point, move a fixed one)"
            )
    advice = lowered.route_advice()
    if advice is not None:
        return advice
    return (
        "the regions, the spatial instructions and the segment counts cannot all be met; "
        "give more `segments` or check that the instructions can be done in that order"
    )


def _agent_alone(mission: ir.Mission) -> str | None:
    """Solve each agent on its own (its fixed points kept, couplings to others dropped, no
    objective); the first one that is infeasible even alone is the reason, in its own terms."""
    for a in mission.agents:
        if isinstance(a, ir.GripperAgent | ir.FingersAgent):
            hand = _hand_of(a)
            if _infeasible_alone(mission, hand):
                return _no_closure(hand)
        if isinstance(a, ir.UavAgent) and len(mission.agents) == 1:
            continue
        if _infeasible_alone(mission, a):
            if isinstance(a, ir.BipedAgent):
                return (
                    f"the biped `{a.name}` cannot walk from its feet to its goal in its steps "
                    "between the obstacles, even alone: give more `steps` or a longer "
                    "`step_length`"
                )
            if isinstance(a, ir.ArmAgent | ir.GripperAgent):
                plain = a.model_copy(update={"instructions": []})
                if a.instructions and not _infeasible_alone(mission, plain):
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
                    f"the {a.modality} `{a.name}` cannot reach {goal} with its links clear of "
                    "the obstacles (with the room its relaxed joint angles need), even alone: "
                    "move the target or the base, change the links, or give more `facets` "
                    "(each link may then be off its length by less, so it needs less room)"
                )
            return (
                f"the uav `{a.name}` cannot meet its own start, goal and instructions, even "
                "alone: give more `segments` or check its instructions"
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


def _infeasible_alone(mission: ir.Mission, agent) -> bool:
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
    res = solve(low.model, time_limit=PROBE_TIME_S)
    return res.status is Status.INFEASIBLE

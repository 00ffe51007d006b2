"""Seeded random multi-modal missions, the paper's eight compositions: `benchmarks/compositions.py`'s
and LLMM3P Bench's.

Mission `index` of a composition and `seed` depends on `(composition, seed, index)` alone. Like
`m3pdsl.bench.uav`, each is built as pydantic IR, printed with `mission_to_text` and parsed back with
`compile_text`; a draw the checker (or the generator's own geometry) rejects is drawn again, the
reason kept in `rejected`. Missions are feasible by construction where that is cheap to arrange,
never by solving them: every free point has a *witness* (a point the generator placed, kept out of
the mission) from which the coupled agents can do their part.

* workspace [-3, 3]^2 (UAV and arm ones) or [-4, 4]^2 (biped ones), 1 to 4 boxes (sides 0.4 to
  1.1, resp. 0.5 to 1.4), 0.3 apart and 0.45 from the wall; points (starts, feet, bases,
  targets) at least 0.3 from every box.
* arms: 2 to 4 links of 0.35 to 0.8. A fixed target is the tip of a random exact-length
  configuration from the witness base that keeps 0.1 clear of the boxes and the wall, between 0.35
  and 0.9 of the reach away (the chain the arm could take); a free shared target (multi-ik) is the
  witness and each fixed base the end of such a chain drawn from it.
* bipeds: feet 0.4 to 0.6 apart, facing their witness goal within 45 degrees, 2 to 5 from it;
  step length 1.0 to 1.5; `steps` 2 + 2 ceil(1.3 d / step) + 2 (the compiler's rule with a
  detour allowance).
* UAVs: starts at least 1.5 from the witness; about a third of the missions with UAVs give one of
  them a `pass SIDE of NAME` on a box roughly between its start and the witness (the candidates of
  `m3pdsl.bench.uav`); a third of the multi-uav ones bound the meeting point's distance to a point
  near the witness (`distance(meet, (x, y)) <= r`, the paper's communication range).
* grasp: a convex polygon (3 to 5 vertices, semi-axes 0.2 to 0.4) kept 0.3 off the boxes; the
  witness base 0.3 to 0.75 of the reach from it with a clear straight line to its nearest candidate
  contact; `fingers` (count 2 or 3, friction 0.5 to 1.0, two only where two candidate contacts are
  force closure) with `arm.target = hand.contact`, or (uav+ik+grasp, half of them) a `gripper`
  whose base is the UAV's goal.
* objectives as the examples in `tests/missions/`: `smoothness` per UAV, `steps` per biped,
  `- robustness(hand)` where there is a hand; multi-ik is `satisfy`.

Agents are listed in the order the sequential strategy solves them: the one that moves first
(biped or UAV), then the arm, then the hand, as in the paper's composition.

:class:`Knobs` changes the ranges: `obstacles` (number of boxes; a draw with fewer is drawn
again), `agents` (footstep+uav, multi-uav, multi-footstep, multi-ik: all agents, walker
included), `styles` (a range of `pass SIDE of NAME` instructions over the mission's UAVs, each on
its own box per UAV, instead of the one-in-three single style) and `infeasible` (the grasp
compositions: two contacts on a triangle that no two contacts hold in force closure, see
`m3pdsl.bench.modalities.no_closure_grasp`). The defaults draw what the benchmark always drew.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from m3pdsl.bench.modalities import (
    Redraw,
    _boxes,
    _chain_clear,
    _polygon,
    no_closure_grasp,
    two_finger_closure,
)
from m3pdsl.bench.uav import _candidates, _r
from m3pdsl.compiler import compile_text
from m3pdsl.compiler.lower import default_resolution
from m3pdsl.compiler.printer import mission_to_text
from m3pdsl.diagnostics import MissionError
from m3pdsl.geometry import shapes
from m3pdsl.geometry.objects import sample_boundary
from m3pdsl.ir import models as ir
from m3pdsl.verify.arm import segment_depth

COMPOSITIONS = (
    "footstep+ik",
    "uav+ik",
    "footstep+uav",
    "multi-uav",
    "multi-footstep",
    "multi-ik",
    "footstep+ik+grasp",
    "uav+ik+grasp",
)
MAX_ATTEMPTS = 50
CLEARANCE = 0.3
ARM_MARGIN = 0.1
MIN_ROUTE = 1.5
WALK_RANGE = (2.0, 5.0)
STYLE_SHARE = 0.35
DISTANCE_SHARE = 0.3
GRIPPER_SHARE = 0.5
CONFIG_TRIES = 3000
MULTI_AGENT = ("footstep+uav", "multi-uav", "multi-footstep", "multi-ik")
INFEASIBLE = ("footstep+ik+grasp", "uav+ik+grasp")


@dataclass(frozen=True)
class Knobs:
    """Inclusive ranges a draw aims for (see the module docstring); the defaults are the
    benchmark's."""

    obstacles: tuple[int, int] = (1, 4)
    agents: tuple[int, int] = (2, 3)
    styles: tuple[int, int] | None = None
    infeasible: bool = False


@dataclass
class GeneratedMission:
    id: str
    composition: str
    mission: ir.Mission
    text: str
    attempts: int
    info: dict = field(default_factory=dict)
    rejected: list[str] = field(default_factory=list)

    def meta(self) -> dict:
        return {
            "id": self.id,
            "composition": self.composition,
            "agents": [f"{a.name}:{a.modality}" for a in self.mission.agents],
            "attempts": self.attempts,
            "rejected": self.rejected,
            **self.info,
        }


class _World:
    """The workspace and the boxes of one draw, with the point and chain tests the draws share."""

    def __init__(self, rng, half: float, size, objects=(), knobs: Knobs = Knobs()):
        self.rng, self.lo, self.hi = rng, -half, half
        keep_off = [shapes.polygon(v) for v in objects]
        lo, hi = knobs.obstacles
        want = int(rng.integers(lo, hi + 1))
        self.boxes = _boxes(rng, self.lo, self.hi, want, size, 0.45, 0.3, keep_off)
        if not self.boxes:
            raise Redraw("draw: no room for a box")
        if len(self.boxes) < lo:
            raise Redraw(f"draw: room for {len(self.boxes)} boxes, fewer than {lo}")
        self.style_budget = None
        if knobs.styles is not None:
            self.style_budget = int(rng.integers(knobs.styles[0], knobs.styles[1] + 1))
        self.obstacles = [shapes.box(a, b) for a, b in self.boxes]
        self.solids = self.obstacles + keep_off  # what UAVs, bipeds and arms keep off

    def clear(self, p, clearance: float = CLEARANCE) -> bool:
        p = np.asarray(p, float)
        if p.min() < self.lo + 0.2 or p.max() > self.hi - 0.2:
            return False
        return all(
            shapes.distance_to_point(s, p) >= clearance and not s.contains(p) for s in self.solids
        )

    def point(self, taken=(), apart: float = 0.5, near=None, dist=None) -> np.ndarray:
        """A free point `apart` from the taken ones; with `near`, at a distance in `dist` of it."""
        for _ in range(1000):
            if near is None:
                p = self.rng.uniform(self.lo + 0.2, self.hi - 0.2, 2)
            else:
                ang = self.rng.uniform(0, 2 * np.pi)
                p = np.asarray(near) + self.rng.uniform(*dist) * np.array(
                    [np.cos(ang), np.sin(ang)]
                )
            p = np.array([_r(x) for x in p])
            if not self.clear(p):
                continue
            if any(np.linalg.norm(p - q) < apart for q in taken):
                continue
            return p
        raise Redraw("draw: no free point")

    def chain_end(self, start, links, lo_frac=0.35, hi_frac=0.9) -> np.ndarray:
        """The far end of a random exact-length chain from `start` clear of everything."""
        reach = sum(links)
        for _ in range(CONFIG_TRIES):
            heading = np.cumsum(self.rng.uniform(-1.2, 1.2, len(links))) + self.rng.uniform(
                0, 2 * np.pi
            )
            d = np.column_stack([np.cos(heading), np.sin(heading)]) * np.asarray(links)[:, None]
            P = np.vstack([start, start + np.cumsum(d, axis=0)])
            tip = np.array([_r(x) for x in P[-1]])
            if not lo_frac * reach <= np.linalg.norm(tip - start) <= hi_frac * reach:
                continue
            if not self.clear(tip):
                continue
            if not _chain_clear(P, self.solids, self.lo, self.hi, ARM_MARGIN):
                continue
            return tip
        raise Redraw("draw: no clear chain configuration")

    def style_for(self, start, goal) -> list[ir.Instruction]:
        """Sometimes one `pass SIDE of NAME` on a box between `start` and `goal`; with a style
        budget, as many (on distinct boxes) as the budget has left and the route offers."""
        if self.style_budget is not None:
            return self._styles_from_budget(start, goal)
        if self.rng.random() >= STYLE_SHARE:
            return []
        ws = np.array([self.lo, self.lo]), np.array([self.hi, self.hi])
        names = [f"box{k + 1}" for k in range(len(self.boxes))]
        cands = _candidates(
            self.rng,
            np.asarray(start, float),
            np.asarray(goal, float),
            self.boxes,
            names,
            2,
            *ws,
            self.obstacles,
        )
        if not cands:
            return []
        k, side, _ = cands[int(self.rng.integers(len(cands)))]
        return [
            ir.Instruction(sequence=[ir.Style(kind="pass", obstacle=names[k], side=ir.Side(side))])
        ]

    def _styles_from_budget(self, start, goal) -> list[ir.Instruction]:
        if self.style_budget <= 0:
            return []
        ws = np.array([self.lo, self.lo]), np.array([self.hi, self.hi])
        names = [f"box{k + 1}" for k in range(len(self.boxes))]
        cands = _candidates(
            self.rng,
            np.asarray(start, float),
            np.asarray(goal, float),
            self.boxes,
            names,
            2,
            *ws,
            self.obstacles,
        )
        self.rng.shuffle(cands)
        picked = cands[: self.style_budget]
        self.style_budget -= len(picked)
        return [
            ir.Instruction(sequence=[ir.Style(kind="pass", obstacle=names[k], side=ir.Side(side))])
            for k, side, _ in sorted(picked, key=lambda c: c[2])
        ]

    def mission(self, agents, objective, points=(), couplings=(), distances=(), objects=()):
        return ir.Mission(
            workspace=ir.Workspace(lower=[self.lo, self.lo], upper=[self.hi, self.hi]),
            obstacles=[
                ir.Obstacle(
                    name=f"box{k + 1}",
                    shape=ir.Box(lower=[_r(x) for x in a], upper=[_r(x) for x in b]),
                )
                for k, (a, b) in enumerate(self.boxes)
            ],
            objects=list(objects),
            agents=list(agents),
            points=[ir.SharedPoint(name=p) for p in points],
            couplings=list(couplings),
            distances=list(distances),
            objective=objective,
        )


def _vec(p) -> list[float]:
    return [_r(x) for x in p]


def _links(rng) -> list[float]:
    return [_r(x) for x in rng.uniform(0.35, 0.8, int(rng.integers(2, 5)))]


def _feet(w: _World, goal, taken=()) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Starting feet 2 to 5 from `goal`, facing it within 45 degrees; step length and steps."""
    rng = w.rng
    for _ in range(300):
        mid = w.point(taken, apart=0.8, near=goal, dist=WALK_RANGE)
        to_goal = np.asarray(goal) - mid
        face = math.atan2(to_goal[1], to_goal[0]) + rng.uniform(-np.pi / 4, np.pi / 4)
        e_lat = np.array([-math.sin(face), math.cos(face)])  # right foot to left foot
        width = rng.uniform(0.4, 0.6)
        left = np.array(_vec(mid + 0.5 * width * e_lat))
        right = np.array(_vec(mid - 0.5 * width * e_lat))
        if (
            w.clear(left)
            and w.clear(right)
            and all(np.linalg.norm(f - q) >= 0.5 for f in (left, right) for q in taken)
        ):
            break
    else:
        raise Redraw("draw: no room for the feet")
    step = _r(round(rng.uniform(1.0, 1.5), 1))
    far = float(np.linalg.norm(np.asarray(goal) - 0.5 * (left + right)))
    steps = 2 + 2 * math.ceil(1.3 * far / step) + 2
    return left, right, step, steps


def _term(measure: ir.Measure, agent: str, weight: float = 1.0) -> ir.Term:
    return ir.Term(weight=weight, measure=measure, agents=[agent])


def _minimize(*terms: ir.Term) -> ir.Objective:
    return ir.Objective(sense="minimize", terms=list(terms))


def _grasp_object(rng, triangle: bool = False) -> tuple[list[list[float]], shapes.ConvexShape]:
    verts = _polygon(rng, (3, 4) if triangle else (3, 6), (0.2, 0.4), (-2.0, 2.0))
    return verts, shapes.polygon(verts)


def _grasp_base(w: _World, shape, links) -> np.ndarray:
    """A witness base 0.3 to 0.75 of the reach from the object, with a clear straight line to
    its nearest candidate contact (as `modality_missions.py` draws a gripper's base)."""
    reach = sum(links)
    inner = max(0.0, 2 * max(links) - reach)
    cands = sample_boundary(shape, default_resolution(shape)).points
    for _ in range(500):
        base = w.point()
        d = shapes.distance_to_point(shape, base)
        if not (max(0.3 * reach, inner + 0.1, CLEARANCE) <= d <= 0.75 * reach):
            continue
        near = cands[np.argmin(np.linalg.norm(cands - base, axis=1))]
        if all(segment_depth(base, near, o)[0] < -ARM_MARGIN for o in w.obstacles):
            return base
    raise Redraw("draw: no base with a clear line to the object")


def _hand_count(rng, shape, friction) -> int:
    count = int(rng.integers(2, 4))
    if count == 2 and not two_finger_closure(shape, friction):
        count = 3
    return count


# the eight draws ---------------------------------------------------------------------------------


def _footstep_ik(rng, knobs: Knobs):
    w = _World(rng, 4.0, (0.5, 1.4), knobs=knobs)
    links = _links(rng)
    stance = w.point()
    target = w.chain_end(stance, links)
    left, right, step, steps = _feet(w, stance, [target])
    agents = [
        ir.BipedAgent(
            name="walker",
            left=_vec(left),
            right=_vec(right),
            goal=ir.Ref(name="stance"),
            steps=steps,
            step_length=step,
        ),
        ir.ArmAgent(name="arm", links=links, base=ir.Ref(name="stance"), target=_vec(target)),
    ]
    info = {"obstacles": len(w.boxes), "links": len(links), "steps": steps}
    return w.mission(agents, _minimize(_term(ir.Measure.STEPS, "walker")), ["stance"]), info


def _uav_ik(rng, knobs: Knobs):
    w = _World(rng, 3.0, (0.4, 1.1), knobs=knobs)
    links = _links(rng)
    handoff = w.point()
    target = w.chain_end(handoff, links)
    start = w.point([target], near=handoff, dist=(MIN_ROUTE, 6.0))
    styles = w.style_for(start, handoff)
    agents = [
        ir.UavAgent(
            name="drone", start=_vec(start), goal=ir.Ref(name="handoff"), instructions=styles
        ),
        ir.ArmAgent(name="arm", links=links, base=ir.Ref(name="handoff"), target=_vec(target)),
    ]
    info = {"obstacles": len(w.boxes), "links": len(links), "styles": len(styles)}
    objective = _minimize(_term(ir.Measure.SMOOTHNESS, "drone"))
    return w.mission(agents, objective, ["handoff"]), info


def _footstep_uav(rng, knobs: Knobs):
    w = _World(rng, 4.0, (0.5, 1.4), knobs=knobs)
    meet = w.point()
    left, right, step, steps = _feet(w, meet)
    n_uavs = int(rng.integers(knobs.agents[0] - 1, knobs.agents[1]))
    taken = [left, right]
    agents: list = [
        ir.BipedAgent(
            name="walker",
            left=_vec(left),
            right=_vec(right),
            goal=ir.Ref(name="meet"),
            steps=steps,
            step_length=step,
        )
    ]
    n_styles = 0
    for i in range(n_uavs):
        s = w.point(taken, near=meet, dist=(MIN_ROUTE, 7.0))
        taken.append(s)
        styles = w.style_for(s, meet)
        n_styles += len(styles)
        name = "drone" if n_uavs == 1 else f"drone{i + 1}"
        agents.append(
            ir.UavAgent(name=name, start=_vec(s), goal=ir.Ref(name="meet"), instructions=styles)
        )
    objective = _minimize(
        _term(ir.Measure.STEPS, "walker"),
        *(_term(ir.Measure.SMOOTHNESS, a.name) for a in agents[1:]),
    )
    info = {"obstacles": len(w.boxes), "uavs": n_uavs, "steps": steps, "styles": n_styles}
    return w.mission(agents, objective, ["meet"]), info


def _multi_uav(rng, knobs: Knobs):
    w = _World(rng, 3.0, (0.4, 1.1), knobs=knobs)
    meet = w.point()
    n = int(rng.integers(knobs.agents[0], knobs.agents[1] + 1))
    taken: list[np.ndarray] = []
    agents, n_styles = [], 0
    for i in range(n):
        s = w.point(taken, near=meet, dist=(MIN_ROUTE, 6.0))
        taken.append(s)
        styles = w.style_for(s, meet) if n_styles == 0 or w.style_budget is not None else []
        n_styles += len(styles)
        agents.append(
            ir.UavAgent(
                name=f"uav{i + 1}", start=_vec(s), goal=ir.Ref(name="meet"), instructions=styles
            )
        )
    distances = []
    if rng.random() < DISTANCE_SHARE:
        ang = rng.uniform(0, 2 * np.pi)
        centre = np.array(_vec(meet + rng.uniform(0.0, 0.5) * np.array([np.cos(ang), np.sin(ang)])))
        bound = _r(np.linalg.norm(centre - meet) + rng.uniform(0.5, 1.0))
        distances.append(
            ir.DistanceBound(a=ir.Ref(name="meet"), b=_vec(centre), sense="<=", bound=bound)
        )
    objective = _minimize(*(_term(ir.Measure.SMOOTHNESS, a.name) for a in agents))
    info = {"obstacles": len(w.boxes), "uavs": n, "styles": n_styles, "distance": bool(distances)}
    return w.mission(agents, objective, ["meet"], distances=distances), info


def walkers_to(w, meet: np.ndarray, n: int) -> list[ir.BipedAgent]:
    """`n` bipeds `walker1..n`, each on feet `_feet` places clear of the others', all walking to
    the shared point `meet`."""
    taken: list[np.ndarray] = []
    agents = []
    for i in range(n):
        left, right, step, steps = _feet(w, meet, taken)
        taken += [left, right]
        agents.append(
            ir.BipedAgent(
                name=f"walker{i + 1}",
                left=_vec(left),
                right=_vec(right),
                goal=ir.Ref(name="meet"),
                steps=steps,
                step_length=step,
            )
        )
    return agents


def _multi_footstep(rng, knobs: Knobs):
    w = _World(rng, 4.0, (0.5, 1.4), knobs=knobs)
    meet = w.point()
    n = int(rng.integers(knobs.agents[0], knobs.agents[1] + 1))
    agents = walkers_to(w, meet, n)
    objective = _minimize(*(_term(ir.Measure.STEPS, a.name) for a in agents))
    info = {"obstacles": len(w.boxes), "bipeds": n, "steps": [a.steps for a in agents]}
    return w.mission(agents, objective, ["meet"]), info


def _multi_ik(rng, knobs: Knobs):
    w = _World(rng, 3.0, (0.4, 1.1), knobs=knobs)
    target = w.point()
    n = int(rng.integers(knobs.agents[0], knobs.agents[1] + 1))
    taken: list[np.ndarray] = []
    agents = []
    for i in range(n):
        links = _links(rng)
        for _ in range(20):
            base = w.chain_end(target, links[::-1])
            if all(np.linalg.norm(base - q) >= 0.5 for q in taken):
                break
        else:
            raise Redraw("draw: no room for the bases")
        taken.append(base)
        agents.append(
            ir.ArmAgent(
                name=f"arm{i + 1}", links=links, base=_vec(base), target=ir.Ref(name="target")
            )
        )
    info = {"obstacles": len(w.boxes), "arms": n}
    return w.mission(agents, ir.Objective(sense="satisfy"), ["target"]), info


def _hand_agents(rng, shape, obj_name, links, base_ref, gripper: bool, infeasible=False):
    if infeasible:
        friction, count = no_closure_grasp(rng, shape)
    else:
        friction = _r(rng.uniform(0.5, 1.0))
        count = _hand_count(rng, shape, friction)
    if gripper:
        agent = ir.GripperAgent(
            name="grip", object=obj_name, links=links, base=base_ref, friction=friction, count=count
        )
        return [agent], [], "grip", {"count": count, "friction": friction}
    arm = ir.ArmAgent(name="arm", links=links, base=base_ref)
    hand = ir.FingersAgent(name="hand", object=obj_name, count=count, friction=friction)
    coupling = ir.Coupling(
        lhs=ir.Ref(name="arm", quantity="target"), rhs=ir.Ref(name="hand", quantity="contact")
    )
    return [arm, hand], [coupling], "hand", {"count": count, "friction": friction}


def _footstep_ik_grasp(rng, knobs: Knobs):
    verts, shape = _grasp_object(rng, triangle=knobs.infeasible)
    w = _World(rng, 4.0, (0.5, 1.4), objects=[verts], knobs=knobs)
    links = _links(rng)
    stance = _grasp_base(w, shape, links)
    left, right, step, steps = _feet(w, stance)
    walker = ir.BipedAgent(
        name="walker",
        left=_vec(left),
        right=_vec(right),
        goal=ir.Ref(name="stance"),
        steps=steps,
        step_length=step,
    )
    rest, couplings, holder, hinfo = _hand_agents(
        rng, shape, "cup", links, ir.Ref(name="stance"), gripper=False, infeasible=knobs.infeasible
    )
    objective = _minimize(
        _term(ir.Measure.STEPS, "walker"), _term(ir.Measure.ROBUSTNESS, holder, -1.0)
    )
    obj = ir.GraspObject(name="cup", shape=ir.Polygon(vertices=verts))
    info = {
        "obstacles": len(w.boxes),
        "links": len(links),
        "steps": steps,
        "vertices": len(verts),
        **hinfo,
    }
    m = w.mission([walker, *rest], objective, ["stance"], couplings, objects=[obj])
    return m, info


def _uav_ik_grasp(rng, knobs: Knobs):
    verts, shape = _grasp_object(rng, triangle=knobs.infeasible)
    w = _World(rng, 3.0, (0.4, 1.1), objects=[verts], knobs=knobs)
    links = _links(rng)
    dock = _grasp_base(w, shape, links)
    start = w.point(near=dock, dist=(MIN_ROUTE, 6.0))
    styles = w.style_for(start, dock)
    drone = ir.UavAgent(
        name="drone", start=_vec(start), goal=ir.Ref(name="dock"), instructions=styles
    )
    gripper = rng.random() < GRIPPER_SHARE
    rest, couplings, holder, hinfo = _hand_agents(
        rng, shape, "part", links, ir.Ref(name="dock"), gripper, knobs.infeasible
    )
    objective = _minimize(
        _term(ir.Measure.SMOOTHNESS, "drone"), _term(ir.Measure.ROBUSTNESS, holder, -1.0)
    )
    obj = ir.GraspObject(name="part", shape=ir.Polygon(vertices=verts))
    info = {
        "obstacles": len(w.boxes),
        "links": len(links),
        "holder": "gripper" if gripper else "arm+fingers",
        "styles": len(styles),
        "vertices": len(verts),
        **hinfo,
    }
    m = w.mission([drone, *rest], objective, ["dock"], couplings, objects=[obj])
    return m, info


_DRAW = {
    "footstep+ik": _footstep_ik,
    "uav+ik": _uav_ik,
    "footstep+uav": _footstep_uav,
    "multi-uav": _multi_uav,
    "multi-footstep": _multi_footstep,
    "multi-ik": _multi_ik,
    "footstep+ik+grasp": _footstep_ik_grasp,
    "uav+ik+grasp": _uav_ik_grasp,
}


def slug(composition: str) -> str:
    return composition.replace("+", "_").replace("-", "_")


def generate(
    composition: str, seed: int, index: int, knobs: Knobs | None = None, redraw: int = 0
) -> GeneratedMission:
    """Mission `index` of `composition` and `seed`: drawn until the checker accepts its text.

    `redraw` picks another random stream for the same `(seed, index)` (0: the benchmarks' own)."""
    if composition not in _DRAW:
        raise ValueError(
            f"unknown composition {composition!r}; use one of {', '.join(COMPOSITIONS)}"
        )
    knobs = knobs or Knobs()
    if knobs.infeasible and composition not in INFEASIBLE:
        raise ValueError(
            f"{composition} is not drawn infeasible; these are: {', '.join(INFEASIBLE)}"
        )
    rejected: list[str] = []
    key = COMPOSITIONS.index(composition)
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng(
            [seed, index, 100 + key, attempt, *([redraw] if redraw else [])]
        )
        try:
            mission, info = _DRAW[composition](rng, knobs)
        except Redraw as why:
            rejected.append(str(why))
            continue
        text = f"# family: {composition}\n" + mission_to_text(mission)
        try:
            compile_text(text, f"<{composition} {index}>")
        except MissionError as err:
            first = next((d for d in err.diagnostics if d.is_error), None)
            rejected.append(f"{first.code}: {first.message}" if first else str(err))
            continue
        return GeneratedMission(
            id=f"{slug(composition)}_{index:03d}",
            composition=composition,
            mission=mission,
            text=text,
            attempts=attempt + 1,
            info=info,
            rejected=rejected,
        )
    raise RuntimeError(
        f"no acceptable {composition} mission for seed {seed}, index {index} in {MAX_ATTEMPTS} "
        "draws: " + "; ".join(rejected[-3:])
    )


def generate_missions(
    compositions=COMPOSITIONS, count: int = 20, seed: int = 0
) -> list[GeneratedMission]:
    return [generate(c, seed, i) for c in compositions for i in range(count)]


__all__ = [
    "COMPOSITIONS",
    "INFEASIBLE",
    "MULTI_AGENT",
    "GeneratedMission",
    "Knobs",
    "generate",
    "generate_missions",
    "slug",
]

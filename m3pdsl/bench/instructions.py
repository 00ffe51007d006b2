"""Natural-language mission instructions for LLMM3P Bench samples, from the mission's IR.

The paper's generator asks an LLM (temperature 0.7) for varied wording; here the wording comes
from templates with synonyms, drawn with the sample's own random stream, so a sample's text is
reproducible. Every number of the mission is written in the text exactly as in the environment
(coordinates, bounds, link lengths, friction, counts, steps, step lengths, distance bounds,
objective weights); counts the mission does not state (how many links or obstacles) are words.
Obstacles keep their names and get a rough place in the workspace ("the lower-left one"), so a
reader can both find and name them.
"""

from __future__ import annotations

import numpy as np

from m3pdsl.ir import models as ir

_WORDS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")


def num(x: float) -> str:
    """A number as the instruction writes it: at least one decimal, at most six."""
    x = round(float(x), 6) + 0.0
    s = f"{x:.6f}".rstrip("0")
    return s + "0" if s.endswith(".") else s


def point(p) -> str:
    return "(" + ", ".join(num(x) for x in p) + ")"


def count_word(n: int) -> str:
    return _WORDS[n] if 0 <= n < len(_WORDS) else str(n)


def join(items: list[str]) -> str:
    if len(items) <= 1:
        return "".join(items)
    if len(items) == 2:
        return f"{items[0]} and {items[1]}"
    return ", ".join(items[:-1]) + f", and {items[-1]}"


class _Writer:
    def __init__(self, mission: ir.Mission, rng: np.random.Generator):
        self.m = mission
        self.rng = rng
        self.agents = {a.name: a for a in mission.agents}
        self.objects = {o.name: o for o in mission.objects}
        self.lower = np.asarray(mission.workspace.lower, float)
        self.upper = np.asarray(mission.workspace.upper, float)

    def pick(self, options):
        return options[int(self.rng.integers(len(options)))]

    # places ---------------------------------------------------------------------------------
    def where(self, shape) -> str:
        """`upper-left`, `central`, ...: the shape's centre in thirds of the workspace."""
        v = (
            np.array([shape.lower, shape.upper], float)
            if isinstance(shape, ir.Box)
            else np.asarray(shape.vertices, float)
        )
        c = v.mean(axis=0)[:2]
        t = (c - self.lower[:2]) / (self.upper[:2] - self.lower[:2])
        horiz = "left" if t[0] < 1 / 3 else "right" if t[0] > 2 / 3 else ""
        vert = "lower" if t[1] < 1 / 3 else "upper" if t[1] > 2 / 3 else ""
        return "-".join(w for w in (vert, horiz) if w) or "central"

    def role(self, name: str) -> str:
        """What a shared point is for, by its name; the name kept for reference."""
        words = {
            "meet": ("meeting point", "rendezvous point", "common meeting location"),
            "handoff": ("handoff location", "handoff point"),
            "stance": ("manipulation stance", "stance point"),
            "dock": ("docking point", "dock location"),
            "target": ("shared target point", "common target"),
        }.get(name, ("shared point",))
        return f"the {self.pick(words)} `{name}`"

    def spec(self, v) -> str:
        """A point parameter: coordinates, a shared point, or another agent's quantity."""
        if not isinstance(v, ir.Ref):
            return point(v)
        if v.quantity is None:
            return self.role(v.name)
        owner = self.agents.get(v.name)
        what = {"goal": "goal", "start": "start", "target": "end-effector target"}.get(
            v.quantity, v.quantity
        )
        return f"the {what} of {owner.name if owner else v.name}"

    # scene ----------------------------------------------------------------------------------
    def workspace(self) -> str:
        lo, hi = self.lower, self.upper
        box = " x ".join(f"[{num(a)}, {num(b)}]" for a, b in zip(lo, hi, strict=True))
        return self.pick(
            (
                f"Everything happens inside the bounded workspace {box}.",
                f"The workspace is {box}.",
                f"All motion must stay within the workspace {box}.",
                f"The planning region is bounded by {box}.",
            )
        )

    def box(self, o: ir.Obstacle) -> str:
        s = o.shape
        if not isinstance(s, ir.Box):
            verts = ", ".join(point(v) for v in s.vertices)
            return f"`{o.name}` (the {self.where(s)} one), a convex polygon with vertices {verts}"
        lo, hi = point(s.lower), point(s.upper)
        where = self.where(s)
        return self.pick(
            (
                f"`{o.name}` in the {where} part, spanning from {lo} to {hi}",
                f"the {where} obstacle `{o.name}`, a box between {lo} and {hi}",
                f"`{o.name}` ({where}), occupying the rectangle from {lo} to {hi}",
                f"`{o.name}`, an axis-aligned box with corners {lo} and {hi}",
            )
        )

    def obstacles(self) -> str:
        obs = self.m.obstacles
        if not obs:
            return self.pick(("There are no obstacles.", "The workspace is free of obstacles."))
        parts = [self.box(o) for o in obs]
        n = count_word(len(obs))
        if len(obs) == 1:
            return f"{self.pick(('One obstacle must be avoided', 'There is one obstacle'))}: {parts[0]}."
        head = self.pick(
            (
                f"There are {n} obstacles to avoid",
                f"The map contains {n} box obstacles",
                f"{n.capitalize()} obstacles block the way",
                f"Avoid the following {n} obstacles",
            )
        )
        return f"{head}: " + "; ".join(parts) + "."

    def objects_text(self) -> str:
        out = []
        for o in self.m.objects:
            s = o.shape
            if isinstance(s, ir.Box):
                shape = f"a box from {point(s.lower)} to {point(s.upper)}"
            else:
                shape = "a convex polygon with vertices " + join([point(v) for v in s.vertices])
            out.append(
                self.pick(
                    (
                        f"The object `{o.name}` to be grasped is {shape}.",
                        f"The target object `{o.name}` is {shape}.",
                        f"`{o.name}`, the object to grasp, is {shape}.",
                    )
                )
            )
        return " ".join(out)

    # styles ---------------------------------------------------------------------------------
    def style(self, st: ir.Style) -> str:
        o = f"`{st.obstacle}`"
        times = "" if st.times == 1 else f" {st.times} times"
        if st.kind == "circle":
            turn = {"cw": " clockwise", "ccw": " counterclockwise", None: ""}[st.direction]
            once = "" if times else self.pick((" once", ""))
            return self.pick((f"circle around {o}", f"loop around {o}")) + (times or once) + turn
        side = st.side.value
        if side in ("left", "right"):
            return (
                self.pick(
                    (
                        f"pass on the {side} side of {o}",
                        f"go around {o} on its {side}",
                        f"pass {side} of {o}",
                    )
                )
                + times
            )
        word = {"above": "top", "below": "bottom", "front": "front", "back": "back"}[side]
        phrase = {
            "above": "above",
            "below": "below",
            "front": "in front of",
            "back": "behind",
        }[side]
        return (
            self.pick(
                (f"pass along the {word} side of {o}", f"fly {phrase} {o}", f"pass {phrase} {o}")
            )
            + times
        )

    def instruction(self, ins: ir.Instruction) -> str:
        steps = [self.style(s) for s in ins.sequence]
        if len(steps) == 1:
            return steps[0]
        return "first " + ", then ".join(steps)

    def styles(self, agent, who: str) -> str:
        items = [self.instruction(i) for i in getattr(agent, "instructions", [])]
        if not items:
            return ""
        lead = self.pick(("On the way, it must", "Along its route it should", "It has to"))
        if agent.modality in ("arm", "gripper"):
            lead = self.pick(("Part of its chain must", "Some link of the chain has to"))
        return f" {lead} {join(items)}."

    # agents ---------------------------------------------------------------------------------
    def uav(self, a: ir.UavAgent) -> str:
        kind = self.pick(("UAV", "drone", "quadrotor"))
        start = self.pick(("starts at", "takes off from", "begins at"))
        goal = self.pick(("must reach", "flies to", "has to arrive at"))
        return f"The {kind} `{a.name}` {start} {self.spec(a.start)} and {goal} {self.spec(a.goal)}."

    def links(self, links) -> str:
        n = count_word(len(links))
        lengths = join([num(x) for x in links])
        return self.pick((f"{n} links of lengths {lengths}", f"{n} links ({lengths} long)"))

    def arm(self, a: ir.ArmAgent) -> str:
        kind = self.pick(("planar robotic arm", "robot arm", "manipulator"))
        base = self.spec(a.base)
        text = f"The {kind} `{a.name}` with {self.links(a.links)} is mounted at {base}"
        if a.target is not None:
            text += self.pick(
                (
                    f" and must reach {self.spec(a.target)} with its end effector",
                    f"; its end effector has to touch {self.spec(a.target)}",
                )
            )
        return text + self.pick(
            (", keeping every link clear of the obstacles.", ", with a collision-free chain.")
        )

    def biped(self, a: ir.BipedAgent) -> str:
        kind = self.pick(("biped robot", "legged robot", "humanoid"))
        text = (
            f"The {kind} `{a.name}` stands with its left foot at {self.spec(a.left)} and its "
            f"right foot at {self.spec(a.right)}"
        )
        goal = self.spec(a.goal)
        text += self.pick(
            (
                f" and must walk to {goal}",
                f"; its last step has to land on {goal}",
                f" and walks to {goal}",
            )
        )
        if a.steps is not None:
            text += self.pick(
                (
                    f", using at most {a.steps} footsteps (the two starting feet included)",
                    f" in no more than {a.steps} footsteps, counting the two starting feet",
                )
            )
        if a.step_length is not None:
            text += self.pick(
                (
                    f", with steps no longer than {num(a.step_length)}",
                    f"; a step reaches at most {num(a.step_length)}",
                )
            )
        return text + ", never stepping on an obstacle."

    def fingers(self, a: ir.FingersAgent) -> str:
        mu = num(a.friction)
        return self.pick(
            (
                f"The hand `{a.name}` must grasp `{a.object}` with {a.count} fingers placed on its "
                f"boundary so that the grasp is force closure; the friction coefficient is {mu}.",
                f"Select {a.count} contact points for the fingers of `{a.name}` around the "
                f"perimeter of `{a.object}`, well separated so the grasp resists any wrench "
                f"(friction coefficient mu = {mu}).",
            )
        )

    def gripper(self, a: ir.GripperAgent) -> str:
        mu = num(a.friction)
        contacts = "contacts" if a.count is None else f"{a.count} contacts"
        return (
            f"The gripper `{a.name}` with {self.links(a.links)} is based at {self.spec(a.base)} "
            f"and must grasp `{a.object}` with {contacts} in force closure, its tip holding one "
            f"of them and its chain staying clear of the obstacles and the object; the friction "
            f"coefficient is {mu}."
        )

    def agent(self, a) -> str:
        return getattr(self, a.modality)(a) + self.styles(a, a.name)

    # links between agents -------------------------------------------------------------------
    def points(self) -> str:
        out = []
        for p in self.m.points:
            if p.position is not None:
                out.append(f"The shared point `{p.name}` is at {point(p.position)}.")
            else:
                out.append(
                    self.pick(
                        (
                            f"{self.role(p.name).capitalize()} is not given: the plan chooses "
                            f"it, collision-free.",
                            f"The location of {self.role(p.name)} is free to choose, but it "
                            f"must be collision-free.",
                        )
                    )
                )
        return " ".join(out)

    def couplings(self) -> str:
        out = []
        for c in self.m.couplings:
            lhs, rhs = c.lhs, c.rhs
            if (
                isinstance(rhs, ir.Ref)
                and lhs.quantity == "target"
                and rhs.quantity == "contact"
                and rhs.name in self.agents
            ):
                obj = getattr(self.agents[rhs.name], "object", "the object")
                out.append(
                    f"The end effector of `{lhs.name}` must reach one of the contact points "
                    f"`{rhs.name}` selects on `{obj}`."
                )
            else:
                out.append(f"`{lhs}` must coincide with {self.spec(rhs)}.")
        return " ".join(out)

    def distances(self) -> str:
        out = []
        for d in self.m.distances:
            a, b = self.spec(d.a), self.spec(d.b)
            if d.sense == "<=":
                out.append(
                    self.pick(
                        (
                            f"{a[0].upper() + a[1:]} must lie within {num(d.bound)} of {b} "
                            f"(the communication range).",
                            f"Keep {a} at most {num(d.bound)} away from {b}.",
                        )
                    )
                )
            else:
                out.append(f"Keep {a} at least {num(d.bound)} away from {b}.")
        return " ".join(out)

    # objective ------------------------------------------------------------------------------
    def term(self, t: ir.Term) -> str:
        who = join([f"`{n}`" for n in t.agents])
        what = {
            "smoothness": self.pick(("the trajectory smoothness cost", "the smoothness cost")),
            "smoothness_l1": "the L1 smoothness cost",
            "length": "the path length",
            "length_l1": "the L1 path length",
            "steps": "the number of footsteps",
            "goal_error": "the distance of the last step from the goal",
            "deviation": "the deviation from the nominal steps",
            "robustness": "the grasp robustness",
        }[t.measure.value]
        w = abs(t.weight)
        scale = "" if w == 1 else f"{num(w)} times "
        total = "the total " if len(t.agents) > 1 else ""
        if total:
            what = what.removeprefix("the ")
        return f"{scale}{total}{what} of {who}"

    def objective(self) -> str:
        obj = self.m.objective
        if obj is None or obj.sense == "satisfy" or not obj.terms:
            return self.pick(
                (
                    "Any feasible plan is acceptable.",
                    "No cost is optimized: any feasible, collision-free plan will do.",
                )
            )
        merged: dict[tuple, ir.Term] = {}
        for t in obj.terms:  # the same measure and weight over several agents: one phrase
            key = (t.measure, t.weight)
            if key in merged:
                merged[key] = t.model_copy(update={"agents": merged[key].agents + t.agents})
            else:
                merged[key] = t
        terms = list(merged.values())
        plus = [self.term(t) for t in terms if t.weight > 0]
        minus = [self.term(t) for t in terms if t.weight < 0]
        verb, other = (
            ("Minimize", "maximize") if obj.sense == "minimize" else ("Maximize", "minimize")
        )
        text = f"{verb} " + " plus ".join(plus) if plus else ""
        if minus:
            text = f"{text}, and {other} " if text else f"{other.capitalize()} "
            text += " plus ".join(minus)
        return text + "."


_OPENERS = {
    "uav": (
        "Plan smooth, collision-free flights.",
        "Plan the flight mission below.",
        "Compute trajectories for the aerial mission below.",
    ),
    "ik": (
        "Solve the inverse kinematics problem below.",
        "Find a collision-free arm configuration.",
    ),
    "footstep": ("Plan a footstep sequence for a biped.", "Plan a biped locomotion path."),
    "finger-selection": ("Choose finger contacts for a stable grasp.", "Plan a grasp."),
    "grasp": ("Plan a grasp with a gripper arm.", "A gripper must reach and hold an object."),
    "footstep+ik": (
        "A biped robot walks to a stance from which its arm reaches a target.",
        "Coordinate a walk and an arm reach through a shared stance.",
    ),
    "uav+ik": (
        "A UAV flies to a handoff location where an arm takes over.",
        "Coordinate a flight and a manipulation task through a shared handoff point.",
    ),
    "footstep+uav": (
        "A biped and aerial robots must meet.",
        "Plan a rendezvous between a walking robot and UAVs.",
    ),
    "multi-uav": ("Several UAVs must rendezvous.", "Plan a multi-UAV meeting mission."),
    "multi-footstep": (
        "Several biped robots must walk to a common meeting point.",
        "Plan a multi-biped rendezvous.",
    ),
    "multi-ik": (
        "Several arms must reach one common point.",
        "Plan arm configurations that share one target.",
    ),
    "footstep+ik+grasp": (
        "A biped walks close to an object, then its arm reaches it and a hand grasps it.",
        "Walk, reach and grasp: plan the three stages together.",
    ),
    "uav+ik+grasp": (
        "A UAV carries a manipulator to an object and grasps it.",
        "Fly, reach and grasp: plan the stages together.",
    ),
}


def describe(mission: ir.Mission, family: str, rng: np.random.Generator) -> str:
    """The instruction of one sample: what to plan, the scene, the agents, the objective."""
    w = _Writer(mission, rng)
    scene = [w.obstacles(), w.objects_text()]
    parts = [w.pick(_OPENERS.get(family, ("Plan the mission below.",)))]
    ws = w.workspace()
    late_workspace = rng.random() < 0.4
    if not late_workspace:
        parts.append(ws)
    parts += [s for s in scene if s]
    parts += [w.agent(a) for a in mission.agents]
    parts += [s for s in (w.points(), w.couplings(), w.distances()) if s]
    parts.append(w.objective())
    if late_workspace:
        parts.append(ws)
    return " ".join(parts)


__all__ = ["count_word", "describe", "join", "num", "point"]

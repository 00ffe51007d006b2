"""Verify a whole mission's plan: every agent by its modality's verifier, then every coupling.

The plan is given as solved values (paths, pivots, footsteps, contacts) plus the few parameters
of the discretization the checks need to be fair (the arm's rotation facets bound its link-length
error; a biped's reach polygon and walking frame). Nothing is read from the MIP itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from m3pdsl.geometry import shapes
from m3pdsl.ir import models as ir
from m3pdsl.verify.arm import verify_chain
from m3pdsl.verify.biped import verify_footsteps
from m3pdsl.verify.grasp import verify_contacts, verify_segments_outside
from m3pdsl.verify.uav import verify_uav
from m3pdsl.verify.verdict import Check, Verdict


@dataclass(frozen=True)
class ArmPlan:
    pivots: np.ndarray  # (L+1, 2), base first
    facets: int
    holds: str | None = None  # the object whose contact the tip holds (links may touch it there)


@dataclass(frozen=True)
class WalkPlan:
    steps: np.ndarray  # (n, 2) active footsteps in walking order
    step_length: float
    e_lat: np.ndarray
    min_separation: float
    stance_width: float


@dataclass(frozen=True)
class GraspPlan:
    contacts: np.ndarray  # (k, 2), contact 0 is the one `agent.contact` names
    normals: np.ndarray | None = None  # (k, 2) outward normals of the chosen candidates (pictures)


@dataclass
class Plan:
    paths: dict[str, np.ndarray] = field(default_factory=dict)
    points: dict[str, np.ndarray] = field(default_factory=dict)
    arms: dict[str, ArmPlan] = field(default_factory=dict)
    walks: dict[str, WalkPlan] = field(default_factory=dict)
    grasps: dict[str, GraspPlan] = field(default_factory=dict)

    def quantities(self) -> dict[str, np.ndarray]:
        """The solved point quantities of the agents that are not UAVs."""
        out: dict[str, np.ndarray] = {}
        for name, a in self.arms.items():
            out[f"{name}.base"], out[f"{name}.target"] = a.pivots[0], a.pivots[-1]
        for name, w in self.walks.items():
            if len(w.steps) >= 2:
                out[f"{name}.left"], out[f"{name}.right"] = w.steps[0], w.steps[1]
                out[f"{name}.goal"] = w.steps[-1]
        for name, g in self.grasps.items():
            out[f"{name}.contact"] = g.contacts[0]
        return out


def _shape(o: ir.Obstacle | ir.GraspObject) -> shapes.ConvexShape:
    s = o.shape
    return shapes.box(s.lower, s.upper) if isinstance(s, ir.Box) else shapes.polygon(s.vertices)


def verify_mission(mission: ir.Mission, plan: Plan, tol: float = 1e-5) -> Verdict:
    """Every agent of `mission` against its plan, the couplings, free points and distances."""
    verdict = verify_uav(mission, plan.paths, plan.points, tol=tol, quantities=plan.quantities())
    ws = mission.workspace
    obstacles = {o.name: _shape(o) for o in mission.obstacles}
    objects = {o.name: _shape(o) for o in mission.objects}
    chain_tol = max(tol, 1e-4)
    for a in mission.agents:
        if isinstance(a, ir.UavAgent):
            continue
        if isinstance(a, ir.ArmAgent | ir.GripperAgent):
            arm = plan.arms.get(a.name)
            if arm is None:
                verdict.checks.append(Check("pivots", False, "no solved chain", a.name))
                continue
            blocking = dict(obstacles)
            if arm.holds is None:
                blocking.update(objects)
            sides = [
                (obstacles[s.obstacle], s.side.value)
                for ins in a.instructions
                for s in ins.sequence
                if s.kind == "pass"
            ]
            verdict.extend(
                verify_chain(
                    a.name,
                    arm.pivots,
                    a.links,
                    blocking,
                    ws.lower,
                    ws.upper,
                    facets=arm.facets,
                    tol=chain_tol,
                    sides=sides,
                )
            )
            if arm.holds is not None:
                P = arm.pivots
                segs = [(P[i], P[i + 1]) for i in range(len(P) - 1)]
                verdict.extend(verify_segments_outside(a.name, segs, objects[arm.holds], chain_tol))
        if isinstance(a, ir.BipedAgent):
            w = plan.walks.get(a.name)
            if w is None:
                verdict.checks.append(Check("biped.steps", False, "no solved footsteps", a.name))
                continue
            verdict.extend(
                verify_footsteps(
                    a.name,
                    w.steps,
                    list(obstacles.values()) + list(objects.values()),
                    ws.lower,
                    ws.upper,
                    w.step_length,
                    w.e_lat,
                    w.min_separation,
                    w.stance_width,
                    tol=chain_tol,
                    obstacle_names=list(obstacles) + list(objects),
                )
            )
        if isinstance(a, ir.FingersAgent | ir.GripperAgent):
            g = plan.grasps.get(a.name)
            if g is None:
                verdict.checks.append(Check("contacts", False, "no solved contacts", a.name))
                continue
            verdict.extend(
                verify_contacts(a.name, g.contacts, objects[a.object], a.friction, tol=chain_tol)
            )
            if isinstance(a, ir.GripperAgent) and a.name in plan.arms:
                tip = plan.arms[a.name].pivots[-1]
                off = float(np.linalg.norm(tip - g.contacts[0]))
                verdict.checks.append(
                    Check(
                        "grip",
                        off <= chain_tol,
                        f"the tip at ({tip[0]:.6g}, {tip[1]:.6g}) holds contact 0 at "
                        f"({g.contacts[0][0]:.6g}, {g.contacts[0][1]:.6g}), {off:.3g} apart",
                        a.name,
                        off,
                    )
                )
    return verdict

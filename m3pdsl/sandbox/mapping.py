"""Verification: a run's solutions mapped back to the mission's agents and free points, and the
plan checked by the verifier (what is mapped: the package docstring). The run's solutions are
the program's claims; the sizes are capped before any plan is built."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from m3pdsl.sandbox.limits import MAX_PLAN_ITEMS, MAX_PLAN_RECORDS, MAX_RECORD_ITEMS

if TYPE_CHECKING:
    from m3pdsl.ir import models as ir


def verify_result(result: dict, mission: ir.Mission) -> dict:
    """Map a run's solutions to `mission`'s agents and free points and verify the plan against
    the mission (`m3pdsl.verify.verify_mission`; what is mapped: the package docstring).

    `ok` is True only when every agent was mapped and every check passed, False when a check
    failed, an agent could not be mapped or the solutions are over the verifier's caps
    (`MAX_PLAN_RECORDS`, `MAX_RECORD_ITEMS`, `MAX_PLAN_ITEMS`: `reason` says which), None when
    there was nothing to verify.
    """
    from m3pdsl.verify import verify_mission

    plan, out = result_plan(result, mission)
    if plan is None:
        return out
    verdict = verify_mission(mission, plan)
    out["verdict"] = verdict.to_json()
    out["ok"] = verdict.ok and not out["unmapped"]
    if out["unmapped"]:
        out["reason"] = "not mapped: " + "; ".join(f"{k}: {v}" for k, v in out["unmapped"].items())
    return out


def result_plan(result: dict, mission: ir.Mission):
    """The plan a run's solutions give `mission`'s agents and free points (what
    :func:`verify_result` verifies), and the mapping's report (`mapped`, `unmapped`, `reason`);
    the plan is None when the run has no solution."""
    import numpy as np

    from m3pdsl.verify import Plan

    out: dict[str, Any] = {"ok": None, "mapped": {}, "unmapped": {}, "reason": None}
    solves = [s for s in result.get("solves", []) if s["source"] == "solve_problem"]
    if not solves:
        solves = result.get("solves", [])
    if not any(s["solution"] for s in solves):
        out["reason"] = "the program produced no solution to verify"
        return None, out
    records = _records(solves, mission.workspace.dim, np)
    why = _over_caps(records)
    if why:
        out["ok"] = False
        out["reason"] = why
        return None, out
    plan = Plan()
    for modality, kinds in _RECORD_KINDS.items():
        agents = [a for a in mission.agents if a.modality == modality]
        if agents:
            _assign(mission, agents, kinds, records, plan, out, np)
    plan.points = _solved_points(mission, solves, plan, out["mapped"], np)
    return plan, out


def _record_items(r: dict) -> int:
    """The size of a record, what the verifier's work grows with: a path's segments, a
    biped's steps, a hand's contacts, a chain's pivots."""
    if r["kind"] == "uav":
        return len(r["control"])
    if r["kind"] == "biped":
        return len(r["steps"])
    return max(len(r.get("pivots", ())), len(r.get("contacts", ())))


def _over_caps(records: list[dict]) -> str | None:
    """Why the records are too many or too large to verify (the program's solutions are its
    own claims, so their size is bounded before a plan is built), or None."""
    if len(records) > MAX_PLAN_RECORDS:
        return (
            f"the solutions hold {len(records)} robots' records, more than the "
            f"{MAX_PLAN_RECORDS} the verifier takes"
        )
    total = 0
    for r in records:
        n = _record_items(r)
        total += n
        if n > MAX_RECORD_ITEMS:
            what = {"uav": "segments", "biped": "steps"}.get(r["kind"], "entries")
            return (
                f"{r['where']} has {n} {what}, more than the {MAX_RECORD_ITEMS} the verifier "
                "takes for one robot"
            )
    if total > MAX_PLAN_ITEMS:
        return f"the solutions hold {total} segments, steps and contacts in all, more than {MAX_PLAN_ITEMS}"
    return None


# What a mission modality's solution looks like among the handbook's var_dicts.
_RECORD_KINDS = {
    "uav": ("uav",),
    "arm": ("chain",),
    "biped": ("biped",),
    "fingers": ("hand",),
    "gripper": ("gripper",),
}


def _flat_items(d: dict, prefix: str = ""):
    """(dotted key, value) of a nested solution dict, in order."""
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _flat_items(v, key + ".")
        else:
            yield key, v


def _dicts(d: dict, prefix: str = ""):
    """Every dict in a nested solution with its dotted path ('' for the top)."""
    yield prefix.rstrip("."), d
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _dicts(v, f"{prefix}{k}.")


def _array(v, np, ndim: int | None = None):
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        return None
    if a.dtype == object or (ndim is not None and a.ndim != ndim) or not np.all(np.isfinite(a)):
        return None
    return a


def _records(solves: list[dict], dim: int, np) -> list[dict]:
    """The robots' solved variables found in the solutions, in call and key order: UAV control
    points, chains (pivots + sectors), bipeds (positions + active), contact selections
    (contacts), grippers (a chain and its contacts in one var_dict)."""
    out: list[dict] = []
    for k, s in enumerate(solves, 1):
        seen: list = []
        for path, d in _dicts(s["solution"] or {}):
            where = f"solve {k}" + (f": {path}" if path else "")
            chain = _array(d.get("pivots"), np, 2) if "pivots" in d else None
            sectors = _array(d.get("sectors"), np, 2) if "sectors" in d else None
            contacts = _array(d.get("contacts"), np, 2) if "contacts" in d else None
            if chain is not None and chain.shape[1] == 2 and sectors is not None:
                rec = {"pivots": chain, "facets": sectors.shape[1]}
                if contacts is not None:
                    out.append({"kind": "gripper", "hint": path, "where": where, **rec})
                    out[-1]["contacts"] = contacts
                else:
                    out.append({"kind": "chain", "hint": path, "where": where, **rec})
                continue
            if contacts is not None and contacts.shape[-1:] == (2,):
                out.append({"kind": "hand", "hint": path, "where": where, "contacts": contacts})
                continue
            pos, active = d.get("positions"), d.get("active")
            if pos is not None and active is not None:
                p, a = _array(pos, np, 2), _array(active, np, 1)
                if p is not None and a is not None and len(p) == len(a):
                    steps = p[a > 0.5]
                    out.append({"kind": "biped", "hint": path, "where": where, "steps": steps})
                    continue
            for key, value in d.items():
                if isinstance(value, dict):
                    continue
                arrays = _control_point_arrays(value, dim, str(key).startswith("C"), np)
                for j, arr in enumerate(arrays):
                    if any(arr.shape == x.shape and np.array_equal(arr, x) for x in seen):
                        continue  # the same variable under a second key (the handbook's C list)
                    seen.append(arr)
                    at = f"{where}{'.' if path else ': '}{key}" + (
                        f"[{j}]" if len(arrays) > 1 else ""
                    )
                    hint = f"{path}.{key}" if path else str(key)
                    out.append({"kind": "uav", "hint": hint, "where": at, "control": arr})
    return out


def _named(agent: str, hint: str) -> bool:
    parts = hint.split(".")
    return agent in parts or parts[-1] == f"C_{agent}"


def _assign(mission, agents, kinds, records, plan, out, np) -> None:
    """Give each agent of one modality its record: by name where a key names it, the rest in
    order, and nothing when the counts of the rest differ."""
    mine = [r for r in records if r["kind"] in kinds and not r.get("used")]
    chosen: dict[str, dict] = {}
    for a in agents:
        r = next((r for r in mine if _named(a.name, r["hint"]) and not r.get("used")), None)
        if r is not None:
            r["used"] = True
            chosen[a.name] = r
    rest = [a for a in agents if a.name not in chosen]
    free = [r for r in mine if not r.get("used")]
    if rest and len(free) != len(rest):
        why = (
            f"found {len(free)} unnamed {kinds[0]} solution(s) for {len(rest)} "
            f"{agents[0].modality}(s) ({', '.join(a.name for a in rest)}): cannot tell which "
            "belongs to which"
        )
        for a in rest:
            out["unmapped"][a.name] = why
        rest = []
    for a, r in zip(rest, free, strict=False):
        r["used"] = True
        chosen[a.name] = r
    for a in agents:
        r = chosen.get(a.name)
        if r is None:
            continue
        why = _add_to_plan(mission, a, r, plan, np)
        if why:
            out["unmapped"][a.name] = why
        else:
            out["mapped"][a.name] = f"{_WHAT[r['kind']]} from {r['where']}"


_WHAT = {
    "uav": "Bezier control points",
    "chain": "chain pivots",
    "gripper": "chain pivots and contacts",
    "biped": "active footsteps",
    "hand": "contacts",
}


def _holds(mission, agent) -> str | None:
    """The object a chain's tip holds: a gripper its own, an arm a coupled contact's."""
    from m3pdsl.ir import models as irm

    if isinstance(agent, irm.GripperAgent):
        return agent.object
    target = _coupled(mission, f"{agent.name}.target")
    for b in mission.agents:
        if isinstance(b, irm.FingersAgent) and f"{b.name}.contact" in target:
            return b.object
    return None


def _coupled(mission, node: str) -> set[str]:
    """The point quantities and shared points equal to `node` (the compiler's classes)."""
    from m3pdsl.compiler.lower import _couplings

    classes, _ = _couplings(mission)
    root = classes.find(node)
    return set(classes.groups().get(root, [node]))


def _add_to_plan(mission, a, r, plan, np) -> str | None:
    from m3pdsl.primitives.footstep import (
        DEFAULT_STEP_LENGTH,
        default_min_separation,
        default_stance_width,
    )
    from m3pdsl.verify.mission import ArmPlan, GraspPlan, WalkPlan

    kind = r["kind"]
    if kind == "uav":
        plan.paths[a.name] = r["control"]
        return None
    if kind in ("chain", "gripper"):
        if r["pivots"].shape != (len(a.links) + 1, 2):
            return f"pivots of shape {r['pivots'].shape}, expected ({len(a.links) + 1}, 2)"
        plan.arms[a.name] = ArmPlan(r["pivots"], int(r["facets"]), _holds(mission, a))
        if kind == "chain":
            return None
    if kind in ("hand", "gripper"):
        contacts = r["contacts"].reshape(-1, 2)
        tip = _tip_holding(mission, a, plan)
        if tip is not None:  # the held contact (at a tip) goes first
            first = int(np.argmin(np.linalg.norm(contacts - tip, axis=1)))
            contacts = contacts[[first] + [j for j in range(len(contacts)) if j != first]]
        plan.grasps[a.name] = GraspPlan(contacts)
        return None
    step = a.step_length or DEFAULT_STEP_LENGTH
    steps = r["steps"]
    if len(steps) < 2:
        return "fewer than two active footsteps"
    e = steps[0] - steps[1]
    if np.linalg.norm(e) < 1e-9:
        return "the starting feet coincide"
    plan.walks[a.name] = WalkPlan(
        steps,
        step,
        e / np.linalg.norm(e),
        default_min_separation(step),
        default_stance_width(step),
    )
    return None


def _tip_holding(mission, a, plan):
    """The tip of the chain that holds contact `a.contact` (its own chain for a gripper)."""
    if a.name in plan.arms and a.modality == "gripper":
        return plan.arms[a.name].pivots[-1]
    group = _coupled(mission, f"{a.name}.contact")
    for name, arm in plan.arms.items():
        if f"{name}.target" in group:
            return arm.pivots[-1]
    return None


def _control_point_arrays(value, dim: int, stacked: bool, np) -> list:
    """The (N, 4, dim) control-point arrays in one solution value: itself, a stack of them, a
    list of them; with `stacked` (a key named C...) also the handbook's (4 N, dim) layout, row
    4 j + k control point k of segment j."""
    if not isinstance(value, list) or not value:
        return []
    arr = _array(value, np)
    if arr is not None:
        if arr.ndim == 3 and arr.shape[1] == 4 and arr.shape[2] == dim:
            return [arr]
        if arr.ndim == 4 and arr.shape[2] == 4 and arr.shape[3] == dim:
            return list(arr)
        if stacked and arr.ndim == 2 and arr.shape[1] == dim and arr.shape[0] % 4 == 0:
            return [arr.reshape(-1, 4, dim)]
        if stacked and arr.ndim == 3 and arr.shape[2] == dim and arr.shape[1] % 4 == 0:
            return [x.reshape(-1, 4, dim) for x in arr]
        return []
    out = []
    for v in value:
        got = _control_point_arrays(v, dim, stacked, np)
        if len(got) != 1:
            return []
        out.append(got[0])
    return out


def _solved_points(mission, solves, plan, mapped, np) -> dict:
    """Free shared points: a solution entry named after the point (or `shared_points_<i>`),
    else the solved quantity of the first mapped agent that the point is coupled to."""
    dim = mission.workspace.dim
    values: dict[str, Any] = {}
    for s in solves:
        for key, v in _flat_items(s["solution"] or {}):
            values.setdefault(key.split(".")[-1], v)
    quantities = plan.quantities()
    for name, c in plan.paths.items():
        quantities[f"{name}.start"], quantities[f"{name}.goal"] = c[0, 0], c[-1, 3]
    points = {}
    free = [p for p in mission.points if p.position is None]
    for i, p in enumerate(free):
        for key in (p.name, f"shared_points_{i}"):
            arr = _array(values.get(key), np, 1)
            if arr is not None and arr.shape == (dim,):
                points[p.name] = arr
                mapped[p.name] = f"the solution entry `{key}`"
                break
        if p.name in points:
            continue
        for agent in mission.agents:
            for q, value in quantities.items():
                if q.split(".")[0] == agent.name and q in _coupled(mission, p.name):
                    points[p.name] = np.asarray(value, float)
                    mapped[p.name] = f"the solved `{q}`"
                    break
            if p.name in points:
                break
    return points

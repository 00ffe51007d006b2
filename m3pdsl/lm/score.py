"""Scoring one model answer against its bench sample: the paper's metrics and failure modes.

`score_completion(sample, text, fmt)` reads the answer (`completion.parse_completion`), runs its
code — a mission through the compiler and the solver (`fmt="dsl"`), or a paper-format program in
the sandbox (`fmt="python"`) — and judges the plan against the *sample's* mission, never against
the mission the model wrote: a model that drops an obstacle or moves the goal fails the check.

The fields of a score (all JSON):
- ``format``: the paper's R_format (the think/code schema).
- ``api``: the paper's R_API, |used ∩ required| / |required| over the primitives of the call log.
- ``exec``: R_exec: the code compiled (or ran) and the solver returned a status.
- ``correct``: R_corr, the paper's SR: the solver status is the expected one and, for a solvable
  sample, the plan passes every check of the verifier against the sample's mission.
- ``traj_ok`` / ``semantic_ok`` / ``collision_free``: the verifier's checks split as the paper's
  robotics metrics (trajectory feasibility: start, goal, continuity, workspace, links, steps,
  contacts; semantics: spatial styles, couplings, meeting points, distances; collisions); None
  where there is no plan to judge.
- ``path_length_ratio``: total UAV path length over the reference's (None without both).
- ``failure``: None when correct, else one of `FAILURE_MODES` (the paper's four, mutually
  exclusive, in this order of precedence).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from m3pdsl.lm.completion import parse_completion

FAILURE_MODES = (
    "not executable",
    "wrong primitive",
    "insufficient discretization",
    "semantic",
)
SCORE_TIME_LIMIT = 30.0

_SEMANTIC = {"pass", "circle", "order", "side", "coupling", "distance", "point"}
_COLLISION = ("collision", "links outside object")


def _is_collision(name: str) -> bool:
    return any(name.endswith(c) for c in _COLLISION)


def _is_semantic(name: str) -> bool:
    return name in _SEMANTIC


def split_checks(verdict: dict | None) -> dict[str, bool | None]:
    """(trajectory, semantic, collision) verdicts from a `Verdict.to_json()`."""
    if not verdict:
        return {"traj_ok": None, "semantic_ok": None, "collision_free": None}
    checks = verdict.get("checks", [])
    col = [c["ok"] for c in checks if _is_collision(c["name"])]
    sem = [c["ok"] for c in checks if not _is_collision(c["name"]) and _is_semantic(c["name"])]
    traj = [c["ok"] for c in checks if not _is_collision(c["name"]) and not _is_semantic(c["name"])]
    return {"traj_ok": all(traj), "semantic_ok": all(sem), "collision_free": all(col)}


def _coverage(used: list[str], required: list[str]) -> float:
    req = set(required)
    if not req:
        return 1.0
    return len(set(used) & req) / len(req)


def path_length(paths: dict[str, Any]) -> float | None:
    """Total length of the UAV Bezier paths (16 samples a segment, as the bench's metrics)."""
    from m3pdsl.verify.uav import bezier_points

    total, any_path = 0.0, False
    for c in paths.values():
        arr = np.asarray(c, float)
        if arr.ndim != 3 or arr.shape[1] != 4:
            continue
        s = bezier_points(arr, 16)
        total += float(np.linalg.norm(np.diff(s, axis=0), axis=1).sum())
        any_path = True
    return total if any_path else None


def _base(sample: dict, fmt: str) -> dict[str, Any]:
    return {
        "id": sample["id"],
        "family": sample["family"],
        "modal": sample.get("modal"),
        "split": sample.get("split"),
        "format_name": fmt,
        "expected": sample["expected_status"],
        "format": False,
        "api": 0.0,
        "exec": False,
        "correct": False,
        "status": None,
        "traj_ok": None,
        "semantic_ok": None,
        "collision_free": None,
        "path_length_ratio": None,
        "failure": "not executable",
        "error": None,
        "call_log": [],
        "time_s": 0.0,
    }


def _run_dsl(code: str, sample: dict, mission, time_limit: float, out: dict) -> None:
    from m3pdsl.backends import SolverError, Status
    from m3pdsl.compiler import compile_text
    from m3pdsl.compiler.lower import LoweringError
    from m3pdsl.diagnostics import MissionError
    from m3pdsl.pipeline import solve_mission
    from m3pdsl.verify import verify_mission

    try:
        written = compile_text(code, f"{sample['id']}.m3p")
    except MissionError as err:
        out["error"] = str(err)[:600]
        return
    try:
        sol = solve_mission(written, time_limit=time_limit, threads=1)
    except (SolverError, LoweringError, ValueError) as err:
        out["error"] = f"{type(err).__name__}: {err}"[:600]
        return
    out["call_log"] = [] if sol.lowered is None else list(sol.lowered.model.call_log)
    out["exec"] = sol.status is not Status.ERROR
    out["status"] = sol.status.value
    if sol.plan is not None:
        verdict = verify_mission(mission, sol.plan).to_json()
        out["verdict_ok"] = verdict["ok"]
        out["verdict_failures"] = [
            f"{c['name']}{' [' + c['agent'] + ']' if c.get('agent') else ''}: {c['detail']}"
            for c in verdict["checks"]
            if not c["ok"]
        ][:8]
        out.update(split_checks(verdict))
        out["_paths"] = {k: np.asarray(v).tolist() for k, v in sol.paths.items()}
    elif sol.status is not Status.INFEASIBLE:
        out["error"] = sol.message[:600]


def _run_python(code: str, sample: dict, mission, time_limit: float, out: dict, isolation) -> None:
    from m3pdsl.sandbox import run_program

    res = run_program(code, mission, time_limit=time_limit, isolation=isolation)
    out["call_log"] = list(res.get("call_log") or [])
    solve_status = res.get("solve_status")
    if res["status"] != "ok" or solve_status is None:
        err = res.get("error") or {}
        why = err.get("message") or ("no solve was called" if res["status"] == "ok" else "")
        out["error"] = f"{res['status']}: {why}"[:600]
        return
    out["exec"] = True
    s = str(solve_status).lower()
    out["status"] = (
        "infeasible" if "infeasible" in s else ("optimal" if "optimal" in s else solve_status)
    )
    ver = res.get("verification") or {}
    verdict = ver.get("verdict")
    if verdict is not None:
        out["verdict_ok"] = bool(ver.get("ok"))
        out["verdict_failures"] = [
            f"{c['name']}: {c['detail']}" for c in verdict["checks"] if not c["ok"]
        ][:8]
        if ver.get("unmapped"):
            out["verdict_failures"].append(f"unmapped: {ver.get('reason')}")
        out.update(split_checks(verdict))
        if ver.get("unmapped"):
            out["traj_ok"] = False
        out["_paths"] = ver.get("paths") or {}


def score_completion(
    sample: dict,
    text: str,
    fmt: str = "dsl",
    time_limit: float = SCORE_TIME_LIMIT,
    isolation: str = "auto",
) -> dict[str, Any]:
    """Score one answer (see the module docstring for the fields)."""
    from m3pdsl.ir import models as ir

    t0 = time.perf_counter()
    out = _base(sample, fmt)
    comp = parse_completion(text)
    out["format"] = comp.format_ok
    mission = ir.Mission.model_validate_json(sample["ir"])
    if not comp.has_code:
        out["error"] = "no <code> block"
    elif fmt == "dsl":
        _run_dsl(comp.code, sample, mission, time_limit, out)
    elif fmt == "python":
        _run_python(comp.code, sample, mission, time_limit, out, isolation)
    else:
        raise ValueError(f"unknown format {fmt!r}: use dsl or python")
    out["api"] = _coverage(out["call_log"], sample.get("required_primitives") or [])
    solved_expected = sample["expected_status"] == "solved"
    if out["exec"]:
        if solved_expected:
            out["correct"] = out["status"] in ("optimal", "feasible") and bool(
                out.get("verdict_ok")
            )
        else:
            out["correct"] = out["status"] == "infeasible"
    paths = out.pop("_paths", None)
    ref = (sample.get("metrics") or {}).get("path_length")
    if paths and ref:
        mine = path_length(paths)
        out["path_length_ratio"] = None if mine is None else mine / float(ref)
    out["failure"] = None if out["correct"] else classify_failure(out, sample)
    out["time_s"] = round(time.perf_counter() - t0, 3)
    return out


def classify_failure(score: dict, sample: dict) -> str:
    """The paper's failure modes for an answer that is not correct: not executable (no schema
    code, compile or run error, solver error); wrong primitive (it ran, but the primitives it
    used are not the required set); insufficient discretization (the right primitives, but no
    solution where the sample has one, or none proven infeasible where it has none); semantic
    (it solved, but the plan fails the mission's checks, or it solved an infeasible sample)."""
    if not score["exec"]:
        return "not executable"
    if set(score["call_log"]) != set(sample.get("required_primitives") or score["call_log"]):
        return "wrong primitive"
    solved = score["status"] in ("optimal", "feasible")
    if sample["expected_status"] == "solved" and not solved:
        return "insufficient discretization"
    return "semantic"


def failed_score(sample: dict, fmt: str, why: str, time_s: float = 0.0) -> dict[str, Any]:
    """The score of an answer whose scoring was stopped (a timeout, a crashed worker)."""
    out = _base(sample, fmt)
    out["error"] = why
    out["time_s"] = round(time_s, 3)
    return out


__all__ = [
    "FAILURE_MODES",
    "SCORE_TIME_LIMIT",
    "classify_failure",
    "failed_score",
    "path_length",
    "score_completion",
    "split_checks",
]

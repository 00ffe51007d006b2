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
  sample, the plan passes every check of the verifier against the sample's mission; for a
  sample that is infeasible by design, the answer's mission poses the sample's problem (or a
  relaxation of it: `problem_difference`) and our own solve of that mission proves it has no
  plan (`infeasible_by_our_solve`): a Python answer's mission is read from its program
  (`m3pdsl.translate.from_python`), never taken from what the program reports about itself.
- ``proof``: for such a correct answer, the proof that its mission has no plan.
- ``traj_ok`` / ``semantic_ok`` / ``collision_free``: the verifier's checks split as the paper's
  robotics metrics (trajectory feasibility: start, goal, continuity, workspace, links, steps,
  contacts; semantics: spatial styles, couplings, meeting points, distances; collisions); None
  where there is no plan to judge.
- ``path_length_ratio``: total UAV path length over the reference's (None without both).
- ``failure``: None when correct, else one of `FAILURE_MODES` (the paper's four, mutually
  exclusive, in this order of precedence).
"""

from __future__ import annotations

import itertools
import math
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


# --- does an answer pose the sample's problem? ---------------------------------------------------

PROBLEM_TOL = 1e-6
"""Absolute and relative tolerance on every number compared by `problem_difference`."""

# the fields of each modality that state the problem; the others (segments, facets, samples,
# resolution) choose a discretization, which an INFEASIBLE status never depends on
_PROBLEM_FIELDS = {
    "uav": ("start", "goal"),
    "arm": ("links", "base", "target"),
    "biped": ("left", "right", "goal", "steps", "step_length"),
    "fingers": ("object", "count", "friction"),
    "gripper": ("object", "links", "base", "friction", "count"),
}


def _close(a: float, b: float) -> bool:
    return math.isclose(float(a), float(b), rel_tol=PROBLEM_TOL, abs_tol=PROBLEM_TOL)


def _vec_close(a, b) -> bool:
    return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b, strict=True))


def _corners(shape) -> list[list[float]]:
    from m3pdsl.ir import models as ir

    if isinstance(shape, ir.Box):
        return [list(c) for c in itertools.product(*zip(shape.lower, shape.upper, strict=True))]
    return [list(v) for v in shape.vertices]


def _same_shape(a, b) -> bool:
    """The same convex set: the same corners (a box's, a polygon's vertices) in any order."""
    ca, cb = _corners(a), _corners(b)
    if len(ca) != len(cb):
        return False
    left = list(cb)
    for p in ca:
        k = next((i for i, q in enumerate(left) if _vec_close(p, q)), None)
        if k is None:
            return False
        left.pop(k)
    return True


def _match_shapes(mine: list, theirs: list, what: str) -> tuple[dict[str, str] | None, str]:
    """{answer name: sample name} pairing items of the same shape, or (None, the difference)."""
    if len(mine) != len(theirs):
        return None, f"{len(mine)} {what}, the sample has {len(theirs)}"
    names: dict[str, str] = {}
    left = list(mine)
    for t in theirs:
        k = next((i for i, m in enumerate(left) if _same_shape(m.shape, t.shape)), None)
        if k is None:
            return None, f"no {what[:-1]} of the answer is the sample's `{t.name}`"
        names[left.pop(k).name] = t.name
    return names, ""


def _pair_by_name(mine: list, theirs: list) -> list[tuple]:
    """(answer item, sample item) pairs: the same name first, the rest in their order."""
    by_name = {m.name: m for m in mine}
    pairs, rest_t = [], []
    for t in theirs:
        m = by_name.pop(t.name, None)
        (pairs.append((m, t)) if m is not None else rest_t.append(t))
    rest_m = [m for m in mine if m.name in by_name]
    return pairs + list(zip(rest_m, rest_t, strict=False))


def _rename(name: str, names: dict[str, str] | None) -> str:
    """An answer's name as the sample's (`names`), or a sample's own (`names` None)."""
    return name if names is None else names.get(name, f"?{name}")


def _spec_key(v, names: dict[str, str] | None):
    """A value to compare: a reference or a name in the sample's names, a number as it is."""
    from m3pdsl.ir import models as ir

    if isinstance(v, ir.Ref):
        return ("ref", _rename(v.name, names), v.quantity)
    if isinstance(v, str):
        return ("name", _rename(v, names))
    return v


def _same_value(a, b) -> bool:
    if isinstance(a, tuple) or isinstance(b, tuple) or a is None or b is None:
        return a == b
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, list) or isinstance(b, list):
        return False
    return _close(a, b)


def _instruction_key(ins, obstacles: dict[str, str] | None) -> tuple:
    return tuple(
        (s.kind, _rename(s.obstacle, obstacles), str(s.side), s.times, s.direction)
        for s in ins.sequence
    )


def _subset(mine: list, theirs: list, same) -> object | None:
    """The first item of `mine` with no counterpart left in `theirs` (None: a sub-multiset)."""
    left = list(theirs)
    for m in mine:
        k = next((i for i, t in enumerate(left) if same(m, t)), None)
        if k is None:
            return m
        left.pop(k)
    return None


def problem_difference(answer, sample) -> str | None:
    """How the problem `answer` poses differs from `sample`'s (both checked `ir.Mission`s);
    None when it is the sample's problem or a relaxation of it, so that a proof that the
    answer has no plan is a proof that the sample has none.

    The same problem: the same workspace, the same obstacles and objects (shapes equal within
    `PROBLEM_TOL`; names may differ), the same shared points, and agent for agent the same
    modality and the same problem fields (starts, goals, links, bases, steps, step length,
    contact count, friction: `_PROBLEM_FIELDS`; agents paired by name, then in order). A
    relaxation may only drop some of the sample's instructions, couplings and distance bounds
    (fewer constraints never remove a plan). Objectives, discretizations and solve settings are
    not compared: an INFEASIBLE status is a proof in the mission's own terms, at every
    discretization (`m3pdsl.compiler.proofs`)."""
    if len(answer.workspace.lower) != len(sample.workspace.lower):
        return "the workspace has another dimension"
    if not (
        _vec_close(answer.workspace.lower, sample.workspace.lower)
        and _vec_close(answer.workspace.upper, sample.workspace.upper)
    ):
        return "the workspace is not the sample's"
    obstacles, why = _match_shapes(answer.obstacles, sample.obstacles, "obstacles")
    if obstacles is None:
        return why
    objects, why = _match_shapes(answer.objects, sample.objects, "objects")
    if objects is None:
        return why
    if len(answer.points) != len(sample.points):
        return f"{len(answer.points)} shared points, the sample has {len(sample.points)}"
    names: dict[str, str] = dict(objects)
    for m, t in _pair_by_name(answer.points, sample.points):
        if not _same_value(m.position, t.position):
            return f"the shared point `{m.name}` is not the sample's `{t.name}`"
        names[m.name] = t.name
    if len(answer.agents) != len(sample.agents):
        return f"{len(answer.agents)} agents, the sample has {len(sample.agents)}"
    pairs = []
    for modality in sorted({a.modality for a in [*answer.agents, *sample.agents]}):
        mine = [a for a in answer.agents if a.modality == modality]
        theirs = [a for a in sample.agents if a.modality == modality]
        if len(mine) != len(theirs):
            return f"{len(mine)} {modality} agents, the sample has {len(theirs)}"
        pairs += _pair_by_name(mine, theirs)
    names.update({m.name: t.name for m, t in pairs})
    for m, t in pairs:
        every = [f for f in type(t).model_fields if f not in ("name", "modality", "instructions")]
        for f in _PROBLEM_FIELDS.get(m.modality, every):  # a modality not listed: every field
            a, b = getattr(m, f), getattr(t, f)
            if not _same_value(_spec_key(a, names), _spec_key(b, None)):
                return f"`{m.name}`'s {f} is not the sample's `{t.name}`'s"
        extra = _subset(
            [_instruction_key(i, obstacles) for i in getattr(m, "instructions", None) or []],
            [_instruction_key(i, None) for i in getattr(t, "instructions", None) or []],
            lambda x, y: x == y,
        )
        if extra is not None:
            return f"`{m.name}` has an instruction the sample does not give"

    def ends(c, names) -> list:
        return [_spec_key(c.lhs, names), _spec_key(c.rhs, names)]

    def same_pair(x: list, y: list) -> bool:
        return (_same_value(x[0], y[0]) and _same_value(x[1], y[1])) or (
            _same_value(x[0], y[1]) and _same_value(x[1], y[0])
        )

    mine = [ends(c, names) for c in answer.couplings]
    if _subset(mine, [ends(c, None) for c in sample.couplings], same_pair) is not None:
        return "a coupling the sample does not give"

    def bound(d, names) -> tuple:
        return (d.sense, d.bound, [_spec_key(d.a, names), _spec_key(d.b, names)])

    def same_bound(x, y) -> bool:
        return x[0] == y[0] and _close(x[1], y[1]) and same_pair(x[2], y[2])

    mine = [bound(d, names) for d in answer.distances]
    if _subset(mine, [bound(d, None) for d in sample.distances], same_bound) is not None:
        return "a distance bound the sample does not give"
    return None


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
        "proof": None,
        "failure": "not executable",
        "error": None,
        "call_log": [],
        "time_s": 0.0,
    }


def _run_dsl(code: str, sample: dict, mission, time_limit: float, out: dict):
    """Compile and solve a mission answer; its checked mission (None if it does not check)."""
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
        return None
    try:
        sol = solve_mission(written, time_limit=time_limit, threads=1)
    except (SolverError, LoweringError, ValueError) as err:
        out["error"] = f"{type(err).__name__}: {err}"[:600]
        return written
    out["_message"] = sol.message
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
    return written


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
    # a claimed infeasibility the sandbox could not re-solve ("unverified") is still the claim:
    # whether it counts is decided from the program's mission, never from its report
    claimed = res.get("solve_claimed") if solve_status == "unverified" else None
    s = str(claimed if claimed is not None else solve_status).lower()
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


def _program_mission(code: str):
    """(the checked mission a paper-format program poses, None) or (None, why not): read by
    static analysis (`program_to_mission`, nothing executed), printed and checked as mission
    text (the checks every mission goes through). A program with a statement the translation
    skips poses more than that mission, so it has none."""
    from m3pdsl.compiler import compile_text
    from m3pdsl.compiler.printer import mission_to_text
    from m3pdsl.diagnostics import MissionError
    from m3pdsl.translate.from_python import program_to_mission

    try:
        tr = program_to_mission(code)
        text = mission_to_text(tr.mission)
    except MemoryError:
        raise
    except Exception as err:  # untrusted source: whatever the translation meets, no mission
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        return None, f"the program cannot be read as a mission: {first}"[:400]
    if tr.skipped:
        return None, f"the program does more than a mission can say ({tr.skipped[0]})"[:400]
    try:
        return compile_text(text, "<program>"), None
    except MissionError as err:
        first = (str(err).strip().splitlines() or ["it does not check"])[0]
        return None, f"the program's mission does not check: {first}"[:400]


def infeasible_by_our_solve(
    written, mission, time_limit: float = SCORE_TIME_LIMIT, message: str | None = None
) -> tuple[str | None, str | None]:
    """(proof, None) when `written` (a checked mission an answer poses) is `mission`'s problem
    or a relaxation of it (`problem_difference`) and our solve proves it has no plan; else
    (None, why not). `message`: the proof of a solve already made of `written` as it is."""
    from m3pdsl.backends import SolverError, Status
    from m3pdsl.compiler.lower import LoweringError
    from m3pdsl.pipeline import solve_mission

    why = problem_difference(written, mission)
    if why is not None:
        return None, f"the answer's mission is not the sample's problem: {why}"
    if message is not None:
        return message, None
    try:  # our settings, not the answer's
        sol = solve_mission(
            written.model_copy(update={"solve": None}), time_limit=time_limit, threads=1
        )
    except (SolverError, LoweringError, ValueError) as err:
        return None, f"our solve of the answer's mission failed: {type(err).__name__}: {err}"
    if sol.status is not Status.INFEASIBLE:
        return None, f"our solve of the answer's mission ends {sol.status.value}, not infeasible"
    return sol.message, None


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
    written = None
    if fmt not in ("dsl", "python"):
        raise ValueError(f"unknown format {fmt!r}: use dsl or python")
    if not comp.has_code:
        out["error"] = "no <code> block"
    elif fmt == "dsl":
        written = _run_dsl(comp.code, sample, mission, time_limit, out)
    else:
        _run_python(comp.code, sample, mission, time_limit, out, isolation)
    message = out.pop("_message", None)
    out["api"] = _coverage(out["call_log"], sample.get("required_primitives") or [])
    solved_expected = sample["expected_status"] == "solved"
    if out["exec"]:
        if solved_expected:
            out["correct"] = out["status"] in ("optimal", "feasible") and bool(
                out.get("verdict_ok")
            )
        elif out["status"] == "infeasible":
            # the answer says "no plan": that counts only for the sample's own problem, proven
            # by our solve (a program's report is its own word, and any mission has a proof)
            if fmt == "python":
                written, why = _program_mission(comp.code)
                message = None
            else:
                why = None
            if written is not None:
                proof, why = infeasible_by_our_solve(written, mission, time_limit, message)
                out["proof"] = proof
            out["correct"] = out["proof"] is not None
            if why is not None:
                out["error"] = f"its infeasibility does not count: {why}"[:600]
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
    "PROBLEM_TOL",
    "SCORE_TIME_LIMIT",
    "classify_failure",
    "failed_score",
    "infeasible_by_our_solve",
    "path_length",
    "problem_difference",
    "score_completion",
    "split_checks",
]

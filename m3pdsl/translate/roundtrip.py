"""Round trip: a mission solved by the compiler and, translated to a program, by the handbook.

:func:`roundtrip` solves one checked mission both ways and compares them: the DSL path
(:func:`m3pdsl.pipeline.solve_mission`: lowering, :func:`m3pdsl.backends.solve`, verification)
and the Python path (:func:`m3pdsl.translate.mission_to_program`, run in the sandbox by
:func:`m3pdsl.sandbox.run_program`, its plan verified against the mission). Both paths solve
the same MIP: the program's handbook calls write the lowering's blocks, `solve_problem` orders
them as the lowering does and hands them to :func:`m3pdsl.backends.solve` (see
:mod:`m3pdsl.handbook.flat`), so the solver answers both alike, down to which of several
optimal assignments it returns.
Both paths take the mission at the paper's region count (`compiler.lower.with_paper_regions`):
in a box world the compiler's own default is the exact box cover, which the paper's API has no
call for.

The record says whether the statuses match and how far the objectives are apart:
``|dsl - python| / max(1, |dsl|, |python|)`` (relative, and absolute below 1: the smoothness of
a straight flight is ~1e-16 either way), at most :data:`OBJECTIVE_RTOL` for a match. A mission
that maximizes (`maximize robustness(hand)`) is compared as the program states it, minimizing
the negated objective (the handbook's `add_objective` minimizes).

:func:`draw_missions` draws the missions deterministically from the bench generators
(:mod:`m3pdsl.bench.generate`): for each of the 13 families the first `per_family` feasible
GRPO tasks of the bench plan (:func:`~m3pdsl.bench.generate.build_plan`), the obstacle and agent
counts narrowed to small ranges (:data:`SMALL_OBSTACLES`, :data:`SMALL_AGENTS`) so the round trip
runs fast, each drawn from `(seed, index)` alone and redrawn (another random stream of the same
`(seed, index)`) until it passes the paper's V(E) and the knobs, as
:func:`~m3pdsl.bench.generate.make_sample` does (without its reference solve).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable

from m3pdsl.ir import models as ir

OBJECTIVE_RTOL = 1e-6
SMALL_OBSTACLES = (1, 2)
SMALL_AGENTS = {"uav": (1, 2), "multi": (2, 2)}
"""Agents per mission: the uav family's drones; the families of several agents (footstep+uav,
multi-uav, multi-footstep, multi-ik) have exactly two."""
SOLVED = ("optimal", "feasible")
PER_FAMILY = 4
SANDBOX_TIME_LIMIT = 300.0


@dataclasses.dataclass(frozen=True)
class Drawn:
    """One mission drawn for the round trip."""

    id: str
    family: str
    mission: ir.Mission


def roundtrip_tasks(
    per_family: int = PER_FAMILY,
    families: Iterable[str] | None = None,
    obstacles: tuple[int, int] = SMALL_OBSTACLES,
    agents: dict[str, tuple[int, int]] | None = None,
) -> list:
    """The bench tasks the round trip draws (nothing drawn yet), family by family: the first
    `per_family` GRPO tasks of each family that are not infeasible by design, with the small
    knobs."""
    from m3pdsl.bench.compositions import MULTI_AGENT
    from m3pdsl.bench.generate import FAMILIES, build_plan, select

    agents = SMALL_AGENTS if agents is None else agents
    fams = list(FAMILIES if families is None else families)
    by_family: dict[str, list] = {f: [] for f in fams}
    for task in select(build_plan(), families=fams, splits=["grpo"]):
        if len(by_family[task.family]) < per_family and not task.infeasible:
            knobs: dict = {"obstacles": None if task.obstacles is None else obstacles}
            if task.family == "uav":
                knobs["agents"] = agents["uav"]
            elif task.family in MULTI_AGENT:
                knobs["agents"] = agents["multi"]
            by_family[task.family].append(dataclasses.replace(task, **knobs))
    return [t for f in fams for t in by_family[f]]


def draw(task, seed: int = 0) -> Drawn:
    """The checked mission of one task (:func:`roundtrip_tasks`)."""
    from m3pdsl.bench.generate import MAX_REDRAWS, _draw, _knob_problems
    from m3pdsl.bench.validate import environment_problems
    from m3pdsl.compiler import compile_text
    from m3pdsl.compiler.printer import mission_to_text

    for redraw in range(MAX_REDRAWS):
        try:
            mission, _, _ = _draw(task, seed, redraw)
        except RuntimeError:  # the generator's own draws all failed the checker
            continue
        if environment_problems(mission) or _knob_problems(task, mission):
            continue
        text = f"# family: {task.family}\n" + mission_to_text(mission)
        return Drawn(task.id, task.family, compile_text(text, task.id))
    raise RuntimeError(f"{task.id}: no acceptable draw in {MAX_REDRAWS}")


def draw_missions(
    per_family: int = PER_FAMILY,
    seed: int = 0,
    families: Iterable[str] | None = None,
    obstacles: tuple[int, int] = SMALL_OBSTACLES,
    agents: dict[str, tuple[int, int]] | None = None,
) -> list[Drawn]:
    """`per_family` small missions of each family (all 13 by default), in family order."""
    return [draw(t, seed) for t in roundtrip_tasks(per_family, families, obstacles, agents)]


def relative_difference(a: float | None, b: float | None) -> float | None:
    """``|a - b| / max(1, |a|, |b|)``; None unless both are numbers."""
    if a is None or b is None:
        return None
    return abs(a - b) / max(1.0, abs(a), abs(b))


def _maximizes(sol) -> bool:
    sense = sol.lowered.model.sense
    return str(getattr(sense, "value", sense)) == "maximize"


def roundtrip(
    mission: ir.Mission, time_limit: float = SANDBOX_TIME_LIMIT, isolation: str = "auto"
) -> dict:
    """Solve `mission` by the DSL path and by its program in the sandbox; the comparison.

    Neither solve gets a time limit of its own (each takes the mission's `solve { ... }`
    settings, the program through the arguments the translator writes); `time_limit` is the
    sandbox's wall-clock limit on the whole program. Times are wall seconds: the DSL path's
    from the checked mission to the verdict, the Python path's from the mission to the
    sandbox's verified result (translation, a fresh interpreter, imports and all).
    """
    from m3pdsl.compiler.lower import with_paper_regions
    from m3pdsl.pipeline import solve_mission
    from m3pdsl.sandbox import run_program
    from m3pdsl.translate import mission_to_program

    mission = with_paper_regions(mission)  # the program's IRIS regions, not the box cover
    t0 = time.perf_counter()
    sol = solve_mission(mission, strategy="joint")  # the one MIP, searched as the program does
    dsl_s = time.perf_counter() - t0
    dsl_status = sol.status.value
    dsl_obj = None if sol.result is None or sol.plan is None else float(sol.result.objective)
    if dsl_obj is not None and _maximizes(sol):
        dsl_obj = -dsl_obj  # the program's add_objective minimizes: `maximize f` is `min -f`

    t1 = time.perf_counter()
    program = mission_to_program(mission)
    res = run_program(program, mission, time_limit=time_limit, isolation=isolation)
    py_s = time.perf_counter() - t1
    py_status = res["solve_status"] if res["status"] == "ok" else f"program {res['status']}"
    py_obj = res["objective"] if res["status"] == "ok" else None
    ver = res.get("verification") or {}
    failed = [c for c in (ver.get("verdict") or {}).get("checks", []) if not c["ok"]]
    rel = relative_difference(dsl_obj, py_obj)
    both_solved = dsl_status in SOLVED and py_status in SOLVED
    err = res["error"]
    record = {
        "dsl_status": dsl_status,
        "dsl_objective": dsl_obj,
        "dsl_s": dsl_s,
        "dsl_verified": sol.verified,
        "python_status": py_status,
        "python_objective": py_obj,
        "python_s": py_s,
        "python_run_s": res["wall_s"],  # the program's process alone (interpreter and imports)
        "python_verified": ver.get("ok") is True,
        "python_failed_checks": sorted({c["name"] for c in failed}),
        "status_match": dsl_status == py_status,
        "objective_rel_diff": rel,
        "objective_match": (not both_solved) or (rel is not None and rel <= OBJECTIVE_RTOL),
        "both_verified": sol.verified and ver.get("ok") is True,
        "error": None if err is None else f"{err['type']}: {err['message']}"[:300],
    }
    record["match"] = record["status_match"] and record["objective_match"]
    return record


def roundtrip_drawn(d: Drawn, time_limit: float = SANDBOX_TIME_LIMIT) -> dict:
    """:func:`roundtrip` of a drawn mission, with its id, its family and
    :func:`model_difference` (None: the two paths hand the solver the same MIP)."""
    record = roundtrip(d.mission, time_limit)
    return {
        "id": d.id,
        "family": d.family,
        **record,
        "model_difference": model_difference(d.mission),
    }


class _Captured(Exception):
    pass


def program_model(source: str):
    """The flat model the program's first `solve_problem` hands :func:`m3pdsl.backends.solve`
    (run in this process, in a fresh handbook session; nothing is solved), or None when it
    solves none (or solves through CVXPY)."""
    import m3pdsl.handbook.solve as handbook_solve
    from m3pdsl.handbook.runner import run_program

    seen = []

    def capture(model, **_):
        seen.append(model)
        raise _Captured

    real, probe = handbook_solve.backend_solve, handbook_solve._hand_cannot_close
    handbook_solve.backend_solve = capture
    handbook_solve._hand_cannot_close = lambda *_: False  # the check solves part of the rows
    try:
        run_program(source)
    except _Captured:
        pass
    finally:
        handbook_solve.backend_solve, handbook_solve._hand_cannot_close = real, probe
    return seen[0] if seen else None


def _minimizing(arrays):
    """(c, sq_w) of a model's arrays as a minimization (CVXPY solves `maximize f` as
    `minimize -f`: the solver gets the same data)."""
    flip = -1.0 if str(getattr(arrays.sense, "value", arrays.sense)) == "maximize" else 1.0
    return flip * arrays.c, flip * arrays.c0, flip * arrays.sq_w


def model_difference(mission: ir.Mission) -> str | None:
    """How the MIP the mission's program poses differs from the mission's lowered MIP (None:
    they are the same, entry for entry: columns, bounds, integrality, rows, objective, up to
    the objective's sense); compares :func:`m3pdsl.compiler.lower.lower`'s model with
    :func:`program_model` of :func:`~m3pdsl.translate.mission_to_program`."""
    import numpy as np

    from m3pdsl.compiler.lower import lower, with_paper_regions
    from m3pdsl.translate import mission_to_program

    mission = with_paper_regions(mission)  # the program's IRIS regions, not the box cover
    low = lower(mission)
    if low.infeasible is not None:
        return f"the lowering finds it infeasible before solving: {low.infeasible}"
    prog = program_model(mission_to_program(mission))
    if prog is None:
        return "the program's solve does not go through the flat model"
    a, b = low.model.to_arrays(), prog.to_arrays()
    if a.A.shape != b.A.shape:
        return (
            f"{a.A.shape[1]} columns and {a.A.shape[0]} rows against the program's "
            f"{b.A.shape[1]} and {b.A.shape[0]}"
        )
    same = {
        "rows": (a.A != b.A).nnz == 0
        and np.array_equal(a.row_lb, b.row_lb)
        and np.array_equal(a.row_ub, b.row_ub),
        "column bounds": np.array_equal(a.col_lb, b.col_lb) and np.array_equal(a.col_ub, b.col_ub),
        "integrality": np.array_equal(a.integrality, b.integrality),
        "objective": all(
            np.array_equal(x, y) for x, y in zip(_minimizing(a), _minimizing(b), strict=True)
        )
        and a.sq_A.shape == b.sq_A.shape
        and (a.sq_A != b.sq_A).nnz == 0
        and np.array_equal(a.sq_b, b.sq_b),
    }
    differ = [k for k, ok in same.items() if not ok]
    return None if not differ else "the same sizes, but other " + ", ".join(differ)


__all__ = [
    "OBJECTIVE_RTOL",
    "SMALL_AGENTS",
    "SMALL_OBSTACLES",
    "Drawn",
    "draw",
    "draw_missions",
    "model_difference",
    "program_model",
    "relative_difference",
    "roundtrip",
    "roundtrip_drawn",
    "roundtrip_tasks",
]

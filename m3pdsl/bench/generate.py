"""LLMM3P Bench generation: the paper's 1,316 samples over 13 families, each solved and verified.

The plan (:func:`build_plan`) fixes every sample before anything is drawn: its global index, its
family, its split and the knobs of its draw. The paper's split: 1,040 GRPO samples of which the
first 100 are the SFT set, and 276 evaluation samples, each split spread evenly over the five
single-modal families (uav, ik, footstep, finger-selection, grasp) and the eight compositions;
1 to 3 agents and 2 to 8 obstacles wherever the family has obstacles. About `INFEASIBLE_SHARE` of
each split is infeasible by design (:data:`INFEASIBLE_BY_DESIGN`). Three held-out difficulty
splits follow (the paper's "Held-Out Difficulty Generalization"): 6 to 8 obstacles, 3 agents,
and 2 to 8 spatial instructions (uav, uav+ik, footstep+uav, multi-uav; uav+ik+grasp, whose
single drone rarely has two boxes on its way and whose MIP is the largest, is left out).

Sample `i` depends on `(seed, i)` alone, never on the worker count, the order in which workers
finish, `--limit` or `--families`. It is made in :func:`make_sample`: the family's seeded
generator (`m3pdsl.bench.uav`, `.modalities`, `.compositions`; each draw passes the checker),
the paper's V(E) (:mod:`m3pdsl.bench.validate`), the knobs' ranges, then the reference solve
(CVXPY + HiGHS, one thread, relative gap `gap`, `time_limit`, twice that for the held-out
splits): a solved sample is kept only with a plan that verifies, an infeasible-by-design one
only when the solver says infeasible. Anything else draws the sample
again from another random stream of the same `(seed, i)` (the reason is kept in the sample).
A reference solve that ends by its time limit is the one thing that can differ between runs.

Each sample holds the paper's tuple (x, E, z, y, tau, L): the `instruction` (x), the
`environment` (E), the `ir` (z, the IR as JSON) with the `mission` text it prints as, the
`reference_program` (y: the paper-format Python program `m3pdsl.translate` writes for the
mission), the reference `metrics` (of tau) and the `call_log` (L) with `required_primitives`,
its sorted set (the API-coverage reward's required set).

Files in the output folder, one JSON object per line (`datasets.load_dataset("json", ...)`
reads them; every field keeps one type across all rows): `grpo.jsonl`, `sft.jsonl` (its first 100
rows again), `eval.jsonl`, `ood_obstacles.jsonl`, `ood_agents.jsonl`, `ood_spatial.jsonl`, and
`manifest.json` (counts, seed, settings, per-family times, versions). Finished samples are
appended to `progress.jsonl` as they come (each row fsynced; a row cut short by a kill is
dropped on resume), so an interrupted run resumes where it stopped; the split files and the
manifest are written atomically (`m3pdsl.fileio`): a kill at any moment leaves the old file or
the whole new one.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from m3pdsl.bench import compositions, instructions, modalities, uav
from m3pdsl.bench.parallel import map_unordered
from m3pdsl.bench.validate import environment_problems
from m3pdsl.compiler import compile_text
from m3pdsl.compiler.printer import mission_to_text
from m3pdsl.fileio import FileError, atomic_open, iter_lines, open_regular, write_atomic
from m3pdsl.grammar.printer import of_word
from m3pdsl.ir import models as ir
from m3pdsl.translate import mission_to_program

FAMILIES = ("uav", "ik", "footstep", "finger-selection", "grasp", *compositions.COMPOSITIONS)
SINGLE_MODAL = FAMILIES[:5]
MODALITY_OF = {"ik": "arm", "footstep": "biped", "finger-selection": "fingers", "grasp": "gripper"}
GRPO_SIZE, EVAL_SIZE, SFT_SIZE = 1040, 276, 100
ID_OBSTACLES = (2, 8)
INFEASIBLE_SHARE = 0.03
INFEASIBLE_BY_DESIGN = {
    "uav": "goal walled in by four abutting boxes",
    "footstep": "too few steps for the distance",
    "finger-selection": "two contacts, no force closure",
    "grasp": "two contacts, no force closure",
    "footstep+ik+grasp": "two contacts, no force closure",
    "uav+ik+grasp": "two contacts, no force closure",
}
OOD_FAMILIES = {
    "ood_obstacles": tuple(f for f in FAMILIES if f != "finger-selection"),
    "ood_agents": ("uav", "footstep+uav", "multi-uav", "multi-footstep", "multi-ik"),
    "ood_spatial": ("uav", "uav+ik", "footstep+uav", "multi-uav"),
}
OOD_TIME_FACTOR = 2.0  # the held-out splits are harder: their reference solves get more time
OOD_SIZE = 36  # per held-out split (the paper does not say); about 10 min more on 2 cores
SPLITS = ("grpo", "eval", *OOD_FAMILIES)
FILES = ("grpo", "sft", "eval", *OOD_FAMILIES)
TIME_LIMIT = 10.0
GAP = 0.01  # the reference need not be optimal (the paper's composed references are not)
MAX_REDRAWS = 25
GENERATOR_VERSION = 1  # bump when a change alters what a (seed, index) draws
_WORDING = 7  # stream key of the instruction's wording


@dataclass(frozen=True)
class Task:
    """One planned sample: what to draw, before anything is drawn."""

    index: int
    family: str
    split: str
    local: int  # its rank among the split's samples of its family
    sft: bool = False
    infeasible: bool = False
    obstacles: tuple[int, int] | None = None
    agents: tuple[int, int] | None = None
    styles: tuple[int, int] | None = None

    @property
    def id(self) -> str:
        return f"{compositions.slug(self.family)}-{self.index:05d}"


def _spread(total: int, families: tuple[str, ...]) -> dict[str, int]:
    n, extra = divmod(total, len(families))
    return {f: n + (k < extra) for k, f in enumerate(families)}


def _infeasible_slots(split_total: int, per_family: dict[str, int]) -> dict[str, set[int]]:
    capable = [f for f in per_family if f in INFEASIBLE_BY_DESIGN]
    if not capable:
        return {}
    wanted = _spread(round(INFEASIBLE_SHARE * split_total), tuple(capable))
    out = {}
    for f, k in wanted.items():
        n = per_family[f]
        out[f] = {min(n - 1, int((m + 0.5) * n / k)) for m in range(k)} if k and n else set()
    return out


def _knobs(split: str) -> dict:
    if split == "ood_obstacles":
        return {"obstacles": (6, 8)}
    if split == "ood_agents":
        return {"obstacles": ID_OBSTACLES, "agents": (3, 3)}
    if split == "ood_spatial":
        return {"obstacles": ID_OBSTACLES, "styles": (2, 8)}
    return {"obstacles": ID_OBSTACLES}


def build_plan(
    grpo: int = GRPO_SIZE, eval: int = EVAL_SIZE, sft: int = SFT_SIZE, ood: int = OOD_SIZE
) -> list[Task]:
    """Every sample of the bench in index order: GRPO (the first `sft` of them SFT), eval, then
    the held-out splits, each split's families interleaved round robin."""
    if sft > grpo:
        raise ValueError(f"the SFT set ({sft}) must fit inside the GRPO set ({grpo})")
    tasks: list[Task] = []
    n_grpo = 0
    sizes = [("grpo", grpo, FAMILIES), ("eval", eval, FAMILIES)]
    sizes += [(name, ood, fams) for name, fams in OOD_FAMILIES.items()]
    for split, total, fams in sizes:
        per = _spread(total, fams)
        slots = _infeasible_slots(total, per) if split in ("grpo", "eval") else {}
        knobs = _knobs(split)
        for j in range(max(per.values(), default=0)):
            for f in fams:
                if j >= per[f]:
                    continue
                k = dict(knobs)
                if f == "finger-selection":
                    k.pop("obstacles", None)
                tasks.append(
                    Task(
                        index=len(tasks),
                        family=f,
                        split=split,
                        local=j,
                        sft=split == "grpo" and n_grpo < sft,
                        infeasible=j in slots.get(f, ()),
                        **k,
                    )
                )
                n_grpo += split == "grpo"
    return tasks


def select(
    plan: list[Task],
    limit: int | None = None,
    families: Iterable[str] | None = None,
    splits: Iterable[str] | None = None,
) -> list[Task]:
    """The first `limit` tasks of each split, of the given families and splits only."""
    fams = set(families) if families is not None else set(FAMILIES)
    bad = fams - set(FAMILIES)
    if bad:
        raise ValueError(f"unknown families {sorted(bad)}; use {', '.join(FAMILIES)}")
    keep = set(splits) if splits is not None else set(SPLITS)
    if keep - set(SPLITS):
        raise ValueError(f"unknown splits {sorted(keep - set(SPLITS))}; use {', '.join(SPLITS)}")
    seen: Counter = Counter()
    out = []
    for t in plan:
        if t.family not in fams or t.split not in keep:
            continue
        if limit is not None and seen[t.split] >= limit:
            continue
        seen[t.split] += 1
        out.append(t)
    return out


# one sample ---------------------------------------------------------------------------------


class _Redraw(Exception):
    pass


def _draw(task: Task, seed: int, redraw: int):
    """The family generator's mission for this task and stream: (mission, its module, attempts)."""
    f = task.family
    if f == "uav":
        g = uav.generate_mission(
            seed,
            task.index,
            2,
            obstacles=task.obstacles or ID_OBSTACLES,
            uavs=task.agents or (1, 3),
            styles=task.styles or (0, 3),
            boxed=task.infeasible,
            redraw=redraw,
        )
        return g.mission, "m3pdsl.bench.uav", g.attempts
    if f in MODALITY_OF:
        g = modalities.generate(
            MODALITY_OF[f],
            seed,
            task.index,
            obstacles=task.obstacles,
            infeasible=task.infeasible,
            redraw=redraw,
        )
        return g.mission, "m3pdsl.bench.modalities", g.attempts
    knobs = compositions.Knobs(
        obstacles=task.obstacles or ID_OBSTACLES,
        agents=task.agents or (2, 3),
        styles=task.styles,
        infeasible=task.infeasible,
    )
    g = compositions.generate(f, seed, task.index, knobs, redraw)
    return g.mission, "m3pdsl.bench.compositions", g.attempts


def n_styles(mission: ir.Mission) -> int:
    return sum(
        len(i.sequence) for a in mission.agents for i in getattr(a, "instructions", []) or []
    )


def _knob_problems(task: Task, mission: ir.Mission) -> list[str]:
    out = []
    checks = [
        ("obstacles", task.obstacles, len(mission.obstacles)),
        ("agents", task.agents, len(mission.agents)),
        ("spatial instructions", task.styles, n_styles(mission)),
    ]
    for what, rng, n in checks:
        if rng is not None and not rng[0] <= n <= rng[1]:
            out.append(f"{n} {what}, outside {rng[0]}..{rng[1]}")
    return out


def _sig(x, digits: int = 6):
    if x is None:
        return None
    x = float(x)
    if not math.isfinite(x):
        return None
    return 0.0 if abs(x) < 1e-9 else float(f"{x:.{digits}g}")


def _vec(v) -> list[float]:
    return [float(x) for x in v]


def _point_param(v) -> dict:
    if isinstance(v, ir.Ref):
        return {"at": None, "ref": str(v)}
    return {"at": None if v is None else _vec(v), "ref": None}


def _shape_row(name: str, s) -> dict:
    if isinstance(s, ir.Box):
        return {
            "name": name,
            "kind": "box",
            "lower": _vec(s.lower),
            "upper": _vec(s.upper),
            "vertices": None,
        }
    return {
        "name": name,
        "kind": "polygon",
        "lower": None,
        "upper": None,
        "vertices": [_vec(v) for v in s.vertices],
    }


def _instruction_text(ins: ir.Instruction) -> str:
    def one(s: ir.Style) -> str:
        times = f" times {s.times}" if s.times != 1 else ""
        if s.kind == "circle":
            return f"circle {s.obstacle}{times}" + (f" {s.direction}" if s.direction else "")
        return f"pass {s.side.value}{of_word(s.side.value)} {s.obstacle}{times}"

    return " then ".join(one(s) for s in ins.sequence)


def environment(mission: ir.Mission) -> dict:
    """The environment E of the paper's tuple, with one type per field across all samples."""
    agents = []
    for a in mission.agents:
        row = {"name": a.name, "modality": a.modality}
        for q in ("start", "goal", "left", "right", "base", "target"):
            row[q] = _point_param(getattr(a, q)) if hasattr(a, q) else None
        row["links"] = _vec(a.links) if hasattr(a, "links") else None
        row["steps"] = getattr(a, "steps", None)
        row["step_length"] = getattr(a, "step_length", None)
        row["object"] = getattr(a, "object", None)
        row["count"] = getattr(a, "count", None)
        row["friction"] = getattr(a, "friction", None)
        row["instructions"] = [_instruction_text(i) for i in getattr(a, "instructions", [])]
        agents.append(row)
    return {
        "dim": len(mission.workspace.lower),
        "workspace": {
            "lower": _vec(mission.workspace.lower),
            "upper": _vec(mission.workspace.upper),
        },
        "obstacles": [_shape_row(o.name, o.shape) for o in mission.obstacles],
        "objects": [_shape_row(o.name, o.shape) for o in mission.objects],
        "points": [
            {"name": p.name, "position": None if p.position is None else _vec(p.position)}
            for p in mission.points
        ],
        "agents": agents,
        "couplings": [
            f"{c.lhs} = {c.rhs if isinstance(c.rhs, ir.Ref) else tuple(c.rhs)}"
            for c in mission.couplings
        ],
        "distances": [
            f"distance({d.a}, {d.b}) {d.sense} {d.bound}".replace("[", "(").replace("]", ")")
            for d in mission.distances
        ],
    }


def reference_metrics(mission: ir.Mission, sol) -> dict:
    """The reference plan's numbers: objective, per UAV the path length and the paper's discrete
    curvature `sum_t ||s_{t+1} - 2 s_t + s_{t-1}||` (16 samples per Bezier segment), per biped
    the footsteps (starting feet included), per hand the robustness radius (the verifier's)."""
    from m3pdsl.verify.uav import bezier_points

    checks = [] if sol.verdict is None else sol.verdict.to_json()["checks"]
    rows = []
    for a in mission.agents:
        row = {
            "name": a.name,
            "modality": a.modality,
            "path_length": None,
            "curvature": None,
            "steps": None,
            "robustness": None,
        }
        if sol.plan is not None:
            if a.modality == "uav" and a.name in sol.paths:
                s = bezier_points(sol.paths[a.name], 16)
                row["path_length"] = _sig(np.linalg.norm(np.diff(s, axis=0), axis=1).sum())
                row["curvature"] = _sig(np.linalg.norm(s[2:] - 2 * s[1:-1] + s[:-2], axis=1).sum())
            if a.modality == "biped" and a.name in sol.plan.walks:
                row["steps"] = len(sol.plan.walks[a.name].steps)
            if a.modality in ("fingers", "gripper"):
                row["robustness"] = next(
                    (
                        _sig(c["value"])
                        for c in checks
                        if c["name"] == "force closure" and c["agent"] == a.name
                    ),
                    None,
                )
        rows.append(row)

    def total(key, how=sum):
        vals = [r[key] for r in rows if r[key] is not None]
        return _sig(how(vals)) if vals else None

    res = sol.result
    return {
        "status": sol.status.value,
        "objective": None if res is None or sol.plan is None else _sig(res.objective),
        "path_length": total("path_length"),
        "curvature": total("curvature"),
        "steps": None if total("steps") is None else int(total("steps")),
        "robustness": total("robustness", min),
        "agents": rows,
    }


def _problem_lines(sol) -> str:
    if sol.verdict is not None and not sol.verdict.ok:
        return "verification failed: " + "; ".join(c.detail for c in sol.verdict.failures())[:200]
    return sol.message[:200]


def make_sample(
    task: Task, seed: int = 0, time_limit: float = TIME_LIMIT, gap: float | None = GAP
) -> tuple[dict, dict]:
    """(the sample's record, its timing) for one task; raises RuntimeError when `MAX_REDRAWS`
    draws gave no acceptable sample."""
    from m3pdsl.backends import SolverError, Status
    from m3pdsl.compiler.lower import LoweringError
    from m3pdsl.pipeline import solve_mission

    t0, c0 = time.perf_counter(), time.process_time()
    reasons: list[str] = []
    solve_s = 0.0
    for redraw in range(MAX_REDRAWS):
        try:
            mission, generator, attempts = _draw(task, seed, redraw)
        except RuntimeError as err:  # the generator's own draws all failed the checker
            reasons.append(f"draw: {str(err)[:160]}")
            continue
        problems = environment_problems(mission)
        if problems:
            reasons.append("V(E): " + "; ".join(problems)[:200])
            continue
        problems = _knob_problems(task, mission)
        if problems:
            reasons.append("knobs: " + "; ".join(problems)[:200])
            continue
        text = f"# family: {task.family}\n" + mission_to_text(mission)
        checked = compile_text(text, task.id)
        t1 = time.perf_counter()
        try:
            sol = solve_mission(checked, time_limit=time_limit, gap=gap, threads=1)
        except (SolverError, LoweringError) as err:
            reasons.append(f"solve: {str(err)[:200]}")
            solve_s += time.perf_counter() - t1
            continue
        solve_s += time.perf_counter() - t1
        if task.infeasible:
            if sol.status is not Status.INFEASIBLE:
                reasons.append(
                    f"infeasible by design, but the reference solve says {sol.status.value}"
                )
                continue
        elif not (sol.status.has_solution and sol.verified):
            reasons.append(f"reference {sol.status.value}: {_problem_lines(sol)}")
            continue
        break
    else:
        raise RuntimeError(
            f"sample {task.id} ({task.split}): no acceptable draw in {MAX_REDRAWS}: "
            + " | ".join(reasons[-3:])
        )
    rng = np.random.default_rng([seed, task.index, _WORDING, redraw])
    log = list(sol.lowered.model.call_log) if sol.lowered is not None else []
    record = {
        "id": task.id,
        "index": task.index,
        "family": task.family,
        "modal": "single" if task.family in SINGLE_MODAL else "multi",
        "split": task.split,
        "sft": task.sft,
        "instruction": instructions.describe(checked, task.family, rng),
        "environment": environment(checked),
        "ir": checked.model_dump_json(),
        "mission": text,
        "reference_program": mission_to_program(checked),
        "expected_status": "infeasible" if task.infeasible else "solved",
        "infeasible_by_design": INFEASIBLE_BY_DESIGN[task.family] if task.infeasible else None,
        "reference_message": None if not task.infeasible else sol.message,
        "metrics": reference_metrics(checked, sol),
        "required_primitives": sorted(set(log)),
        "call_log": log,
        "difficulty": {
            "obstacles": len(checked.obstacles),
            "agents": len(checked.agents),
            "spatial": n_styles(checked),
        },
        "seed": {
            "bench_seed": seed,
            "index": task.index,
            "redraws": redraw,
            "redraw_reasons": reasons,
            "generator": generator,
            "checker_attempts": attempts,
            "generator_version": GENERATOR_VERSION,
        },
    }
    # CPU time of this process (solves run single-threaded in it): what a sample costs whatever
    # else the machine is doing, where wall time grows with the load
    timing = {
        "total_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "solve_s": solve_s,
        "redraws": redraw,
    }
    return record, timing


def _work(args) -> dict:
    task, seed, time_limit, gap = args
    if task.split.startswith("ood_"):
        time_limit *= OOD_TIME_FACTOR
    try:
        record, timing = make_sample(task, seed, time_limit, gap)
        return {"index": task.index, "record": record, "timing": timing, "error": None}
    except RuntimeError as err:
        return {"index": task.index, "record": None, "timing": None, "error": str(err)}


# the whole bench ----------------------------------------------------------------------------


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("m3pdsl", "numpy", "scipy", "cvxpy", "highspy", "drake", "pydantic", "clarabel"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


def shard_tasks(tasks: list[Task], k: int, n: int) -> list[Task]:
    """Shard `k` of `n` (1-based) of `tasks`: the `k`-th of `n` contiguous slices of each split,
    in order, so the shards' split files, concatenated in shard order, are the whole bench's
    (each sample depends on the seed and its index alone)."""
    if not (isinstance(k, int) and isinstance(n, int) and 1 <= k <= n):
        raise ValueError(f"a shard is K/N with 1 <= K <= N, got {k}/{n}")
    by_split: dict[str, list[Task]] = defaultdict(list)
    for t in tasks:
        by_split[t.split].append(t)
    keep = set()
    for group in by_split.values():
        lo, hi = len(group) * (k - 1) // n, len(group) * k // n
        keep.update(t.index for t in group[lo:hi])
    return [t for t in tasks if t.index in keep]


def _config(seed: int, time_limit: float, gap: float | None, sizes: dict) -> dict:
    return {
        "seed": seed,
        "time_limit_s": time_limit,
        "gap": gap,
        "sizes": sizes,
        "generator_version": GENERATOR_VERSION,
    }


def _load_progress(path: Path, config: dict) -> dict[int, dict]:
    """The rows an earlier run of the same `config` finished, by index: read a line at a time
    (`fileio.iter_lines`, each line capped); a line that is not a finished row (one cut short
    by a kill) is skipped. {} when there is no progress file or it is of another config."""
    if not path.exists():
        return {}
    done: dict[int, dict] = {}
    header = True
    for _, line in iter_lines(path):
        try:
            row = json.loads(line)
        except (ValueError, RecursionError):  # a line cut short by an interruption
            row = None
        if header:
            if not isinstance(row, dict) or row.get("config") != config:
                return {}
            header = False
            continue
        if (
            isinstance(row, dict)
            and isinstance(row.get("index"), int)
            and isinstance(row.get("record"), dict)
            and isinstance(row.get("timing"), dict)
            and row.get("error") is None
        ):
            done[row["index"]] = row
    return done


def _trim_torn_tail(path: Path) -> None:
    """Cut `path` back to its last whole line: a run killed while appending a row leaves a
    partial line, which the next run's rows must not be appended to."""
    with path.open("rb+") as f:
        end = f.seek(0, os.SEEK_END)
        pos = end
        while pos > 0:
            start = max(0, pos - (1 << 16))
            f.seek(start)
            chunk = f.read(pos - start)
            if pos == end and chunk.endswith(b"\n"):
                return
            cut = chunk.rfind(b"\n")
            if cut >= 0:
                f.truncate(start + cut + 1)
                return
            pos = start
        f.truncate(0)


def _open_append(path: Path):
    """The progress file opened to append to, only if it is a regular file (`open_regular`)."""
    open_regular(path).close()
    try:
        return path.open("a", encoding="utf-8")
    except OSError as err:
        raise FileError(f"cannot write {path}: {err.strerror}") from None


def _append_row(fh, row: dict, path: Path) -> None:
    """One finished row appended to the progress file, on disk before the next is made."""
    try:
        fh.write(json.dumps(row) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    except OSError as err:
        raise FileError(f"cannot write {path}: {err.strerror}") from None


def family_table(rows: list[dict], tasks: list[Task], plan: list[Task], workers: int) -> str:
    """Per family: samples, infeasible ones, redraws, total and mean time, and the time the full
    plan's samples of that family would take; the same from CPU time (what the run costs on
    idle cores, however loaded the machine was), where the rows have it.

    The estimate is stratified by split: each (family, split) of the plan at the mean of the
    samples measured in it (the family's mean where none was). A `--limit` run measures as many
    held-out samples as in-distribution ones, and those are slower (more obstacles, agents and
    instructions, twice the time limit): a plain family mean would count them many times over."""
    measured = {t.split for t in tasks}
    full = Counter(t.family for t in plan if t.split in measured)
    strata = Counter((t.family, t.split) for t in plan if t.split in measured)
    by: dict[str, list[dict]] = defaultdict(list)
    task_of = {t.index: t for t in tasks}
    for r in rows:
        by[task_of[r["index"]].family].append(r)

    def estimate(f: str, rs: list[dict], key: str) -> float:
        per_split: dict[str, list[float]] = defaultdict(list)
        for r in rs:
            per_split[task_of[r["index"]].split].append(r["timing"][key])
        mean = float(np.mean([r["timing"][key] for r in rs]))
        return sum(
            n * (float(np.mean(per_split[sp])) if per_split.get(sp) else mean)
            for (fam, sp), n in strata.items()
            if fam == f
        )

    head = [
        "family",
        "samples",
        "infeasible",
        "redraws",
        "total s",
        "mean s",
        "max s",
        "full est s",
    ]
    has_cpu = all("cpu_s" in r["timing"] for r in rows) and bool(rows)
    if has_cpu:
        head += ["cpu s", "full est cpu s"]
    lines, est_total, est_cpu = [], 0.0, 0.0
    for f in FAMILIES:
        rs = by.get(f)
        if not rs:
            continue
        ts = [r["timing"]["total_s"] for r in rs]
        est = estimate(f, rs, "total_s")
        est_total += est
        lines.append(
            [
                f,
                str(len(rs)),
                str(sum(r["record"]["expected_status"] == "infeasible" for r in rs)),
                str(sum(r["timing"]["redraws"] for r in rs)),
                f"{sum(ts):.1f}",
                f"{np.mean(ts):.2f}",
                f"{max(ts):.1f}",
                f"{est:.0f}",
            ]
        )
        if has_cpu:
            cs = [r["timing"]["cpu_s"] for r in rs]
            est_c = estimate(f, rs, "cpu_s")
            est_cpu += est_c
            lines[-1] += [f"{sum(cs):.1f}", f"{est_c:.0f}"]
    widths = [max(len(x) for x in col) for col in zip(head, *lines, strict=True)]
    out = [
        "  ".join(x.ljust(w) for x, w in zip(line, widths, strict=True)) for line in [head, *lines]
    ]
    covered = {f for f in by}
    n_full = sum(full[f] for f in by)
    note = (
        f"estimate for all {n_full} samples of these families in the splits measured "
        f"({', '.join(s for s in SPLITS if s in measured)}) at {workers} worker(s): "
        f"{est_total / max(workers, 1) / 60:.1f} min"
    )
    if has_cpu:
        note += f" by wall time, {est_cpu / max(workers, 1) / 60:.1f} min by CPU time"
    if covered != set(FAMILIES):
        note += f" (families not measured: {', '.join(f for f in FAMILIES if f not in covered)})"
    return "\n".join([*out, note])


def generate_bench(
    out_dir: str | os.PathLike,
    seed: int = 0,
    *,
    workers: int = 2,
    limit: int | None = None,
    families: Iterable[str] | None = None,
    splits: Iterable[str] | None = None,
    time_limit: float = TIME_LIMIT,
    gap: float | None = GAP,
    sizes: dict | None = None,
    shard: tuple[int, int] | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict:
    """Generate the bench (or the `limit` first samples of each split) into `out_dir`; the
    manifest it writes is returned. `sizes` overrides `build_plan`'s (grpo, eval, sft, ood).
    `shard` (K, N) makes only the K-th of N contiguous slices of each split (`shard_tasks`):
    the N shards' split files, concatenated in shard order, are the whole bench's, byte for
    byte, whatever machine made each."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise FileError(f"cannot write {out}: {err.strerror}") from None
    sizes = {"grpo": GRPO_SIZE, "eval": EVAL_SIZE, "sft": SFT_SIZE, "ood": OOD_SIZE} | (sizes or {})
    plan = build_plan(**sizes)
    tasks = select(plan, limit, families, splits)
    if shard is not None:
        tasks = shard_tasks(tasks, *shard)
    config = _config(seed, time_limit, gap, sizes) | ({"shard": list(shard)} if shard else {})
    progress_path = out / "progress.jsonl"
    done = _load_progress(progress_path, config)
    if done:
        _trim_torn_tail(progress_path)
    else:
        write_atomic(progress_path, json.dumps({"config": config}) + "\n")
    todo = [t for t in tasks if t.index not in done]
    t0 = time.perf_counter()
    results: dict[int, dict] = {t.index: done[t.index] for t in tasks if t.index in done}
    if done:
        log(f"resuming: {len(results)} of {len(tasks)} samples already made")
    with _open_append(progress_path) as fh:
        for row in _run(todo, seed, time_limit, gap, workers, progress):
            results[row["index"]] = row
            if row["error"] is None:
                _append_row(fh, row, progress_path)
    wall = time.perf_counter() - t0
    rows = [results[t.index] for t in tasks]
    failed = [r for r in rows if r["error"] is not None]
    good = [r for r in rows if r["error"] is None]
    by_split: dict[str, list[dict]] = defaultdict(list)
    for r in good:
        by_split[r["record"]["split"]].append(r["record"])
    by_split["sft"] = [r for r in by_split.get("grpo", []) if r["sft"]]
    files = {}
    for name in FILES:
        if name == "sft" and "grpo" not in {t.split for t in tasks}:
            continue
        if name != "sft" and name not in {t.split for t in tasks}:
            continue
        path = out / f"{name}.jsonl"
        with atomic_open(path) as fh:  # the old file or the whole new one, never a torn one
            for rec in by_split.get(name, []):
                fh.write(json.dumps(rec, sort_keys=True) + "\n")
        files[name] = path.name
    counts: dict[str, dict[str, int]] = {}
    for name, recs in by_split.items():
        if name in files:
            counts[name] = dict(Counter(r["family"] for r in recs))
    table = family_table(good, tasks, plan, workers) if good else "(no samples)"
    per_family = defaultdict(lambda: {"samples": 0, "total_s": 0.0, "redraws": 0, "infeasible": 0})
    for r in good:
        pf = per_family[r["record"]["family"]]
        pf["samples"] += 1
        pf["total_s"] = round(pf["total_s"] + r["timing"]["total_s"], 3)
        pf["redraws"] += r["timing"]["redraws"]
        pf["infeasible"] += r["record"]["expected_status"] == "infeasible"
    manifest = {
        "name": "LLMM3P Bench (m3pdsl)",
        "config": config,
        "limit": limit,
        "families": list(families) if families is not None else list(FAMILIES),
        "splits": list(splits) if splits is not None else list(SPLITS),
        "workers": workers,
        "files": files,
        "counts": counts,
        "infeasible": {
            name: sum(r["expected_status"] == "infeasible" for r in recs)
            for name, recs in by_split.items()
            if name in files
        },
        "failed": [r["error"] for r in failed],
        "wall_s": round(wall, 2),
        "per_family": dict(per_family),
        "versions": _versions(),
        "generated_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    write_atomic(out / "manifest.json", json.dumps(manifest, indent=2) + "\n")
    log(table)
    log(
        f"{len(good)} samples in {wall:.1f} s wall -> {out}"
        + (f"; {len(failed)} FAILED" if failed else "")
    )
    for r in failed:
        log(f"  failed: {r['error']}")
    return manifest


def _run(tasks: list[Task], seed, time_limit, gap, workers: int, progress: bool):
    """Yield each task's result as it finishes, in parallel when `workers > 1`."""
    args = [(t, seed, time_limit, gap) for t in tasks]
    yield from map_unordered(_work, args, workers, progress, "generating")


__all__ = [
    "FAMILIES",
    "FILES",
    "INFEASIBLE_BY_DESIGN",
    "SPLITS",
    "Task",
    "build_plan",
    "environment",
    "generate_bench",
    "make_sample",
    "reference_metrics",
    "select",
]

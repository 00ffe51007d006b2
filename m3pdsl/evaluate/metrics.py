"""The paper's metrics over scored answers: per family, single-/multi-modal averages, failures.

Per sample (`m3pdsl.lm.score.score_completion`): `api` is R_API (coverage of the required
primitives by the call log), `exec` R_exec, `correct` the SR criterion (the expected solver
status and, for a solvable sample, a plan that passes every check against the sample's mission).

Per group of samples (all in percent, except the path length):
- API, Exec, SR: mean of `api`, `exec`, `correct` over every sample (the paper's table 1).
- Traj. SR, Sem. SR: share of the *solvable* samples whose answer returned a plan passing the
  trajectory checks (start, goal, continuity, workspace, links, steps, contacts), or the semantic
  checks (spatial styles, couplings, meeting points, distances); no plan counts as a failure.
  An infeasible sample has no trajectory to judge and is left out.
- Coll.-free: share of the returned plans (the "executed trajectories") that avoid every obstacle.
- Path len.: mean over the plans with UAV paths of their length over the reference's (1.0 is the
  expert MIP's; lower is better).
- Format: share of answers in the exact `<think>..</think><code>..</code>` schema.

Single-modal and multi-modal figures are macro averages: the mean of the family figures over the
families present (each family weighs the same, however many samples it has; the bench's eval
split is spread evenly over the families, so the two nearly agree there). The pooled (micro)
figures over all samples are reported too, as "all".

The failure taxonomy counts the unsuccessful samples by `failure` (the paper's four mutually
exclusive modes) and gives each mode's share of them.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from statistics import mean
from typing import Any

from m3pdsl.lm.score import FAILURE_MODES

COLUMNS = (
    ("api", "API"),
    ("exec", "Exec"),
    ("sr", "SR"),
    ("traj_sr", "Traj. SR"),
    ("sem_sr", "Sem. SR"),
    ("collision_free", "Coll.-free"),
    ("path_length", "Path len."),
    ("format", "Format"),
)
RATE_KEYS = tuple(k for k, _ in COLUMNS if k != "path_length")


def _pct(values: list[float]) -> float | None:
    return round(100.0 * mean(values), 2) if values else None


def group_metrics(records: list[dict]) -> dict[str, Any]:
    """The metrics of one group of scored samples (see the module docstring)."""
    solvable = [r for r in records if r.get("expected") == "solved"]
    plans = [r for r in records if r.get("collision_free") is not None]
    ratios = [r["path_length_ratio"] for r in records if r.get("path_length_ratio") is not None]
    out: dict[str, Any] = {
        "n": len(records),
        "n_solvable": len(solvable),
        "n_infeasible": len(records) - len(solvable),
        "n_plans": len(plans),
        "api": _pct([float(r.get("api") or 0.0) for r in records]),
        "exec": _pct([float(bool(r.get("exec"))) for r in records]),
        "sr": _pct([float(bool(r.get("correct"))) for r in records]),
        "traj_sr": _pct([float(r.get("traj_ok") is True) for r in solvable]),
        "sem_sr": _pct([float(r.get("semantic_ok") is True) for r in solvable]),
        "collision_free": _pct([float(r["collision_free"] is True) for r in plans]),
        "path_length": round(mean(ratios), 4) if ratios else None,
        "format": _pct([float(bool(r.get("format"))) for r in records]),
        "infeasible_sr": _pct(
            [float(bool(r.get("correct"))) for r in records if r.get("expected") != "solved"]
        ),
    }
    return out


def _macro(groups: Iterable[dict]) -> dict[str, Any]:
    groups = [g for g in groups if g["n"]]
    out: dict[str, Any] = {
        "n": sum(g["n"] for g in groups),
        "families": len(groups),
        "average": "macro over families",
    }
    for key in (*RATE_KEYS, "path_length"):
        vals = [g[key] for g in groups if g[key] is not None]
        out[key] = round(mean(vals), 4 if key == "path_length" else 2) if vals else None
    return out


def failure_taxonomy(records: list[dict]) -> dict[str, Any]:
    """Counts and shares (of the unsuccessful samples) of the four failure modes."""
    failed = [r for r in records if not r.get("correct")]
    counts = Counter(r.get("failure") or "not executable" for r in failed)
    n = len(failed)
    return {
        "unsuccessful": n,
        "counts": {m: counts.get(m, 0) for m in FAILURE_MODES},
        "shares": {
            m: (round(100.0 * counts.get(m, 0) / n, 2) if n else None) for m in FAILURE_MODES
        },
    }


def record_modal(record: dict) -> str:
    """A scored record's modality, "single" or "multi": its own `modal` field, or else its
    family's (records written before the field existed have only the family)."""
    from m3pdsl.bench.generate import SINGLE_MODAL

    return record.get("modal") or ("single" if record["family"] in SINGLE_MODAL else "multi")


def compute_metrics(records: list[dict]) -> dict[str, Any]:
    """Per family (in the bench's family order), single/multi macro averages, all (pooled), the
    failure taxonomy overall and per family, and the generation bookkeeping."""
    from m3pdsl.bench.generate import FAMILIES

    fams = [f for f in FAMILIES if any(r["family"] == f for r in records)]
    fams += sorted({r["family"] for r in records} - set(fams))
    per_family = {}
    for f in fams:
        rows = [r for r in records if r["family"] == f]
        g = group_metrics(rows)
        g["modal"] = record_modal(rows[0])
        g["failures"] = failure_taxonomy(rows)["counts"]
        per_family[f] = g
    single = [g for g in per_family.values() if g["modal"] == "single"]
    multi = [g for g in per_family.values() if g["modal"] != "single"]
    ignored = [r["id"] for r in records if r.get("grammar_ignored")]
    return {
        "per_family": per_family,
        "single_modal": _macro(single),
        "multi_modal": _macro(multi),
        "all": group_metrics(records),
        "failures": failure_taxonomy(records),
        "generation": {
            "retried": sum(1 for r in records if (r.get("attempts") or 1) > 1),
            "truncated": sum(1 for r in records if r.get("finish_reason") == "length"),
            "errors": sum(1 for r in records if r.get("gen_error")),
            "grammar_ignored": len(ignored),
            "grammar_ignored_ids": ignored[:50],
            "scoring_stopped": sum(
                1
                for r in records
                if str(r.get("error") or "").startswith(("timeout", "memory", "crashed"))
            ),
        },
    }


def mean_over_runs(runs: list[dict]) -> dict[str, Any]:
    """The metrics of several runs of one evaluation (sampled decoding, one seed each), as the
    paper reports them: every figure the mean over the runs, and beside each rate `<key>_std`,
    its sample standard deviation (0 for one run). Counts that do not move between runs (`n`,
    `families`) stay as they are; a figure that is None in some run is averaged over the others."""
    from statistics import stdev

    if not runs:
        raise ValueError("no runs to average")

    def merge(nodes: list[Any], key: str | None = None) -> Any:
        first = nodes[0]
        if isinstance(first, dict):
            out: dict[str, Any] = {}
            for k in first:
                vals = [n.get(k) for n in nodes if isinstance(n, dict)]
                out[k] = merge(vals, k)
                nums = [v for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)]
                if k in RATE_KEYS and nums:
                    out[f"{k}_std"] = round(stdev(nums), 2) if len(nums) > 1 else 0.0
            return out
        nums = [n for n in nodes if isinstance(n, (int, float)) and not isinstance(n, bool)]
        if nums and len(nums) == len([n for n in nodes if n is not None]):
            if all(n == nums[0] for n in nums):
                return nums[0]
            return round(mean(nums), 2 if key in RATE_KEYS else 4)
        return first

    return merge(runs)


__all__ = ["COLUMNS", "compute_metrics", "failure_taxonomy", "group_metrics", "mean_over_runs"]

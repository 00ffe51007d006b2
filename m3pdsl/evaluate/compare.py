"""Is model B better than model A? Two evaluations of the same samples, compared.

An evaluation is the JSON document `m3p eval` writes (`results.json`, one run or several
sampled ones: `m3pdsl.evaluate.harness.evaluate_runs`), or the `eval_*.json` of
`training.demo_cpu`. Two views of the difference in SR:

- **Over the runs.** Each run's SR (the family macro average, as `m3p eval` reports it); the
  difference of the two means, with the standard error that the runs' spread gives
  (`sqrt(s_a^2 / n_a + s_b^2 / n_b)`, none with fewer than two runs on a side). This says how
  sure the difference is *on these samples*: more runs shrink it.
- **Over the prompts.** Each sample's pass rate over its runs (0 or 1 for one greedy run); how
  many samples got better and worse, and the mean of the per-sample differences with its
  standard error over the samples (paired, pooled over the samples rather than averaged per
  family). This says whether the difference is spread over many samples or rests on a few,
  which is what carries over to other samples.

A difference is "resolved" here when it is at least two standard errors from 0, either way
(`|z| >= 2`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from statistics import mean, stdev
from typing import Any

SCOPES = ("single_modal", "multi_modal", "all")


def _runs(doc: dict) -> list[dict]:
    """(metrics, records) of each run of an evaluation document, as dicts."""
    if not isinstance(doc, dict):
        raise ValueError("not an evaluation document: it is not a JSON object")
    if doc.get("runs"):
        return [{"metrics": r["metrics"], "records": r["records"]} for r in doc["runs"]]
    if "metrics" not in doc or "records" not in doc:
        raise ValueError("not an evaluation document: it has no metrics and records")
    return [{"metrics": doc["metrics"], "records": doc["records"]}]


def _in_scope(record: dict, scope: str) -> bool:
    from m3pdsl.evaluate.metrics import record_modal

    if scope == "all":
        return True
    return (record_modal(record) == "single") == (scope == "single_modal")


def _pass_rates(runs: Sequence[dict], scope: str) -> dict[str, float]:
    hits: dict[str, list[float]] = {}
    for run in runs:
        for r in run["records"]:
            if _in_scope(r, scope):
                hits.setdefault(str(r["id"]), []).append(1.0 if r.get("correct") else 0.0)
    return {k: mean(v) for k, v in hits.items()}


def _side(runs: Sequence[dict], scope: str) -> dict[str, Any]:
    srs = [run["metrics"][scope]["sr"] for run in runs]
    srs = [float(s) for s in srs if s is not None]
    if not srs:
        raise ValueError(f"the evaluation has no {scope.replace('_', '-')} samples")
    return {
        "runs": len(srs),
        "sr": round(mean(srs), 2),
        "sr_std": round(stdev(srs), 2) if len(srs) > 1 else None,
        "sr_runs": srs,
    }


def compare(a: dict, b: dict, scope: str = "single_modal") -> dict[str, Any]:
    """B against A over the `scope`'s samples (`single_modal`, `multi_modal` or `all`); see the
    module docstring. Raises ValueError when the two did not evaluate the same samples."""
    if scope not in SCOPES:
        raise ValueError(f"scope {scope!r}: use one of {', '.join(SCOPES)}")
    runs_a, runs_b = _runs(a), _runs(b)
    rates_a, rates_b = _pass_rates(runs_a, scope), _pass_rates(runs_b, scope)
    if set(rates_a) != set(rates_b):
        only_a, only_b = sorted(set(rates_a) - set(rates_b)), sorted(set(rates_b) - set(rates_a))
        raise ValueError(
            "the two evaluations are of different samples "
            f"({len(only_a)} only in A, e.g. {only_a[:3]}; {len(only_b)} only in B, e.g. "
            f"{only_b[:3]}): evaluate both on the same bench split, families and limit"
        )
    sa, sb = _side(runs_a, scope), _side(runs_b, scope)
    diff = mean(sb["sr_runs"]) - mean(sa["sr_runs"])
    se = None
    if sa["runs"] > 1 and sb["runs"] > 1:  # from the runs' SRs, not the rounded std
        va, vb = stdev(sa["sr_runs"]) ** 2, stdev(sb["sr_runs"]) ** 2
        se = math.sqrt(va / sa["runs"] + vb / sb["runs"])
    ids = sorted(rates_a)
    d = [100.0 * (rates_b[i] - rates_a[i]) for i in ids]
    se_p = stdev(d) / math.sqrt(len(d)) if len(d) > 1 else None
    better = [i for i, x in zip(ids, d, strict=True) if x > 0]
    worse = [i for i, x in zip(ids, d, strict=True) if x < 0]

    def z(x: float, s: float | None) -> float | None:
        return round(x / s, 2) if s else None

    return {
        "scope": scope,
        "samples": len(ids),
        "a": sa,
        "b": sb,
        "runs": {"diff": round(diff, 2), "se": _r(se), "z": z(diff, se)},
        "prompts": {
            "diff": round(mean(d), 2),
            "se": _r(se_p),
            "z": z(mean(d), se_p),
            "better": len(better),
            "worse": len(worse),
            "same": len(ids) - len(better) - len(worse),
            "better_ids": better,
            "worse_ids": worse,
        },
    }


def _r(x: float | None) -> float | None:
    return None if x is None else round(x, 2)


def _pm(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def text(result: dict[str, Any], names: tuple[str, str] = ("", "")) -> str:
    """A short plain-text account of `compare`'s result; `names` (the files, say) label A and
    B."""
    a, b, runs, pr = result["a"], result["b"], result["runs"], result["prompts"]

    def side(label: str, name: str, s: dict) -> str:
        spread = f" ± {s['sr_std']:.2f}" if s["sr_std"] is not None else ""
        named = f" ({name})" if name else ""
        return f"  {label}{named}: SR {s['sr']:.2f}{spread} over {s['runs']} run(s)"

    def verdict(z: float | None, se: float | None, none: str) -> str:
        if se is None:
            return f"no standard error ({none})"
        if z is None:  # a standard error of 0: every run, or every sample, the same
            return "no difference to judge"
        return "resolved (|z| >= 2)" if abs(z) >= 2 else "not resolved (|z| < 2)"

    lines = [
        f"{result['scope'].replace('_', '-')} SR, {result['samples']} samples",
        side("A", names[0], a),
        side("B", names[1], b),
        f"over the runs:    B - A = {runs['diff']:+.2f}, standard error {_pm(runs['se'])}, "
        f"z {_pm(runs['z'])}: {verdict(runs['z'], runs['se'], 'one run on a side')}",
        f"over the prompts: {pr['better']} better, {pr['worse']} worse, {pr['same']} the same; "
        f"mean {pr['diff']:+.2f}, standard error {_pm(pr['se'])}, z {_pm(pr['z'])}: "
        f"{verdict(pr['z'], pr['se'], 'one sample')}",
    ]
    return "\n".join(lines) + "\n"


__all__ = ["SCOPES", "compare", "text"]

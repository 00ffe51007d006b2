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


def _sr(value: Any, where: str) -> None:
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where}: `sr` is not a number")
    try:
        ok = math.isfinite(value) and 0.0 <= float(value) <= 100.0
    except OverflowError:  # an integer too large for a float
        ok = False
    if not ok:
        raise ValueError(f"{where}: `sr` {value!r:.40} is not a percentage (0 to 100)")


def _record(r: Any, where: str, scope: str) -> None:
    if not isinstance(r, dict):
        raise ValueError(f"{where}: not a JSON object")
    rid = r.get("id")
    if isinstance(rid, bool) or not isinstance(rid, str | int):
        raise ValueError(f"{where}: `id` is {'missing' if rid is None else 'not a name'}")
    if isinstance(rid, int) and abs(rid) > 10**18:
        raise ValueError(f"{where}: `id` is not a name")
    if r.get("correct") is not None and not isinstance(r["correct"], bool):
        raise ValueError(f"{where}: `correct` is not true or false")
    if scope == "all":
        return
    modal, family = r.get("modal"), r.get("family")
    if modal is not None and modal not in ("single", "multi"):
        raise ValueError(f"{where}: `modal` is not single or multi")
    if not modal and not isinstance(family, str):
        raise ValueError(f"{where}: neither `modal` nor `family` says its modality")


def _run(metrics: Any, records: Any, where: str, scope: str) -> dict:
    if not isinstance(metrics, dict):
        raise ValueError(f"{where}`metrics` is not a JSON object")
    if not isinstance(records, list):
        raise ValueError(f"{where}`records` is not a list")
    group = metrics.get(scope)
    if not isinstance(group, dict):
        raise ValueError(f"{where}`metrics` has no `{scope}` figures")
    _sr(group.get("sr"), f"{where}metrics.{scope}")
    for k, r in enumerate(records):
        _record(r, f"{where}record {k + 1}", scope)
    return {"metrics": metrics, "records": records}


def _runs(doc: Any, scope: str = "single_modal") -> list[dict]:
    """(metrics, records) of each run of an evaluation document, as dicts, each checked to
    hold what the comparison reads (ValueError, one line saying where, when not)."""
    if not isinstance(doc, dict):
        raise ValueError("not an evaluation document: it is not a JSON object")
    runs = doc.get("runs")
    if runs:
        if not isinstance(runs, list):
            raise ValueError("not an evaluation document: `runs` is not a list")
        out = []
        for k, r in enumerate(runs):
            if not isinstance(r, dict) or "metrics" not in r or "records" not in r:
                raise ValueError(f"run {k + 1}: not a run (no metrics and records)")
            out.append(_run(r["metrics"], r["records"], f"run {k + 1}: ", scope))
        return out
    if "metrics" not in doc or "records" not in doc:
        raise ValueError("not an evaluation document: it has no metrics and records")
    return [_run(doc["metrics"], doc["records"], "", scope)]


def validate(doc: Any, scope: str = "single_modal") -> dict:
    """`doc` if it is an evaluation document `compare` can read over `scope`, else ValueError
    with one line saying where it is not (a run, a record, a field)."""
    if scope not in SCOPES:
        raise ValueError(f"scope {scope!r}: use one of {', '.join(SCOPES)}")
    _runs(doc, scope)
    return doc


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
    srs = [run["metrics"][scope].get("sr") for run in runs]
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
    runs_a, runs_b = [], []
    for side, doc, runs in (("A", a, runs_a), ("B", b, runs_b)):
        try:
            runs += _runs(doc, scope)
        except ValueError as err:
            raise ValueError(f"{side}: {err}") from None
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


__all__ = ["SCOPES", "compare", "text", "validate"]

"""Writing an evaluation: results.json (everything), results.md (the tables), per_family.png.

The markdown has the paper's layout: one row per family with API / Exec / SR and the robotics
metrics (trajectory SR, semantic SR, collision-free rate, normalised path length), then the
single-modal and multi-modal macro averages and the pooled figures, then the failure taxonomy.
An evaluation of several runs (`evaluate_runs`) shows each rate as mean ± standard deviation.
The chart is API / Exec / SR per family, grouped bars (matplotlib, Agg backend: no display).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from m3pdsl.evaluate.metrics import COLUMNS
from m3pdsl.lm.score import FAILURE_MODES

RESULTS_JSON = "results.json"
RESULTS_MD = "results.md"
PER_FAMILY_PNG = "per_family.png"


def _cell(value: Any, key: str, std: Any = None) -> str:
    if value is None:
        return "–"
    text = f"{value:.2f}" if key == "path_length" else f"{value:.1f}"
    return text if std is None else f"{text} ± {std:.1f}"


def markdown(result) -> str:
    """The tables of an `EvalResult` (or of its `to_json()` dict)."""
    data = result if isinstance(result, dict) else result.to_json()
    cfg, m = data["config"], data["metrics"]
    who = cfg.get("model") or cfg.get("generator")
    lines = [
        f"# Evaluation: {who}",
        "",
        f"- split: {cfg.get('split', '?')}, samples: {cfg.get('n')}, format: {cfg.get('format')}"
        f", shots: {cfg.get('shots', 0)}, grammar: {cfg.get('grammar', False)}",
        f"- generator: {cfg.get('generator')}, max new tokens: {cfg.get('max_new_tokens', '–')}, "
        f"temperature: {cfg.get('temperature', '–')}, seed: {cfg.get('seed', '–')}",
        *(
            [
                f"- {cfg['runs']} runs (seeds {', '.join(map(str, cfg.get('seeds', [])))}): every "
                "figure is their mean, rates with the standard deviation over the runs (±)"
            ]
            if cfg.get("runs", 1) > 1
            else []
        ),
        "- single-/multi-modal rows: macro average over families; all: pooled over samples. "
        "Traj./Sem. SR over solvable samples, collision-free over returned plans, path length "
        "over the reference's (UAV plans).",
        "",
    ]
    head = ["family", "modal", "n", *(name for _, name in COLUMNS)]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---", "---", "--:"] + ["--:"] * len(COLUMNS)) + "|")

    def row(name: str, modal: str, g: dict) -> str:
        cells = [name, modal, str(g["n"])]
        cells += [_cell(g.get(k), k, g.get(f"{k}_std")) for k, _ in COLUMNS]
        return "| " + " | ".join(cells) + " |"

    for fam, g in m["per_family"].items():
        lines.append(row(fam, g["modal"], g))
    lines.append(row("**single-modal**", "macro", m["single_modal"]))
    lines.append(row("**multi-modal**", "macro", m["multi_modal"]))
    lines.append(row("**all**", "pooled", m["all"]))
    f = m["failures"]
    lines += ["", f"## Failures ({f['unsuccessful']} unsuccessful samples)", ""]
    lines.append("| mode | count | share (%) |")
    lines.append("|---|--:|--:|")
    for mode in FAILURE_MODES:
        share = f["shares"][mode]
        lines.append(f"| {mode} | {f['counts'][mode]} | {'–' if share is None else share} |")
    gen = m["generation"]
    lines += [
        "",
        f"Answers retried once for a parse failure: {gen['retried']}; cut off by the token "
        f"limit: {gen['truncated']}; failed requests: {gen['errors']}; scorings stopped "
        f"(timeout, memory or crash): {gen['scoring_stopped']}.",
    ]
    if cfg.get("grammar"):
        lines.append(f"Answers outside the grammar (grammar ignored): {gen['grammar_ignored']}.")
    t = m.get("time_s") or {}
    if t:
        lines.append(
            f"Time: {t.get('total')} s in all, {t.get('generation')} s generating, "
            f"{t.get('scoring_mean')} s scoring per answer scored (mean)"
            + (f"; scores reused from an earlier run: {t['reused']:g}." if t.get("reused") else ".")
        )
    for w in data.get("warnings") or []:
        lines += ["", f"**Warning:** {w}"]
    return "\n".join(lines) + "\n"


def bar_chart(result, out: str | os.PathLike) -> str:
    """API / Exec / SR per family as grouped bars, saved to `out`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    data = result if isinstance(result, dict) else result.to_json()
    per = data["metrics"]["per_family"]
    fams = list(per)
    x = np.arange(len(fams))
    w = 0.27
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(fams) + 2), 4.2))
    for i, (key, name) in enumerate((("api", "API"), ("exec", "Exec"), ("sr", "SR"))):
        vals = [per[f][key] or 0.0 for f in fams]
        ax.bar(x + (i - 1) * w, vals, w, label=name)
    ax.set_xticks(x, fams, rotation=35, ha="right")
    ax.set_ylim(0, 118)
    ax.set_ylabel("%")
    cfg = data["config"]
    ax.set_title(f"{cfg.get('model') or cfg.get('generator')} on {cfg.get('split', '?')}")
    ax.legend(loc="upper center", ncols=3, fontsize="small", frameon=False)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return str(out)


def write_report(result, out_dir: str | os.PathLike) -> dict[str, str]:
    """results.json, results.md and per_family.png in `out_dir`; their paths. Each file is
    written atomically (`m3pdsl.fileio`): a kill at any moment leaves the old file or the new
    one; a write that fails is a `FileError`."""
    from m3pdsl.fileio import FileError, write_atomic, write_with

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise FileError(f"cannot write {out}: {err.strerror}") from None
    data = result if isinstance(result, dict) else result.to_json()
    paths = {
        "json": str(out / RESULTS_JSON),
        "markdown": str(out / RESULTS_MD),
        "chart": str(out / PER_FAMILY_PNG),
    }
    write_atomic(paths["json"], json.dumps(data, indent=2, default=str) + "\n")
    write_atomic(paths["markdown"], markdown(data))
    write_with(paths["chart"], lambda path: bar_chart(data, path))
    return paths


__all__ = ["bar_chart", "markdown", "write_report"]

"""Evaluating models on LLMM3P Bench: the paper's harness and metrics.

A generator (`generators`: a local model folder, an OpenAI-compatible endpoint such as vLLM, or
the oracle) answers each sample's prompt; `harness.evaluate` scores the answers with real solves
in a killable process pool (`evaluate_runs`: once per sampling seed, the paper's mean and
standard deviation over runs); `metrics` computes API / Exec / SR and the robotics metrics per
family and single-/multi-modal; `report` writes JSON, markdown and a chart. `server` serves a
local model over the OpenAI API with constrained decoding, for CPU runs of the HTTP path.

The names below are imported lazily: `import m3pdsl.evaluate` does not load torch.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "Answer": "generators",
    "Generator": "generators",
    "GeneratorError": "generators",
    "OpenAIGenerator": "generators",
    "OracleGenerator": "generators",
    "TransformersGenerator": "generators",
    "make_generator": "generators",
    "EvalResult": "harness",
    "build_messages": "harness",
    "evaluate": "harness",
    "evaluate_runs": "harness",
    "compute_metrics": "metrics",
    "mean_over_runs": "metrics",
    "write_report": "report",
    "markdown": "report",
    "answer_grammar": "grammar",
    "answer_conforms": "grammar",
}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(f"m3pdsl.evaluate.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'm3pdsl.evaluate' has no attribute {name!r}")


__all__ = sorted(_EXPORTS)

"""A scored record as the evaluation harness writes one, for tests of the figures computed
from records (metrics, runs, comparisons)."""

from __future__ import annotations


def scored(fam: str, modal: str, ok: bool, name: str = "", path_length_ratio=None) -> dict:
    """Every figure full, `ok` for SR (and the trajectory checks)."""
    return {
        "id": name or f"{fam}-{ok}",
        "family": fam,
        "modal": modal,
        "expected": "solved",
        "api": 1.0,
        "exec": True,
        "correct": ok,
        "format": True,
        "traj_ok": ok,
        "semantic_ok": True,
        "collision_free": True,
        "path_length_ratio": path_length_ratio,
        "failure": None if ok else "semantic",
    }

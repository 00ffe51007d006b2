"""The paper's example programs (tests/paper/programs/*.txt, the listings verbatim) and the
smallest fixes the broken ones need, each with its reason; plus IR missions built from the
programs' own data for the verifiers."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from m3pdsl.geometry import shapes
from m3pdsl.handbook.runner import ProgramRun, run_program
from m3pdsl.ir import models as ir

PROGRAMS = Path(__file__).parent / "programs"


def source(name: str, fixes: list[tuple[str, str, str]] = ()) -> str:
    """A listing's text with `fixes` applied: (old text, new text, why)."""
    text = (PROGRAMS / f"{name}.txt").read_text()
    for old, new, why in fixes:
        assert text.count(old) == 1, f"{name}: fix ({why}) does not match the listing once"
        text = text.replace(old, new)
    return text


def run(name: str, fixes: list[tuple[str, str, str]] = ()) -> ProgramRun:
    return run_program(source(name, fixes), f"{name}.py")


def boxes(obstacle_map: dict) -> dict[str, shapes.ConvexShape]:
    return {
        k: shapes.box(np.ravel(np.asarray(v["lb"], float)), np.ravel(np.asarray(v["ub"], float)))
        for k, v in obstacle_map.items()
    }


def ir_obstacles(obstacle_map: dict) -> list[ir.Obstacle]:
    return [
        ir.Obstacle(
            name=k,
            shape=ir.Box(
                lower=np.ravel(np.asarray(v["lb"], float)).tolist(),
                upper=np.ravel(np.asarray(v["ub"], float)).tolist(),
            ),
        )
        for k, v in obstacle_map.items()
    ]


SIDES = {"left": "left", "right": "right", "top": "above", "bottom": "below"}


def passes(obstacle_map: dict) -> list[ir.Instruction]:
    """One instruction per styled obstacle (the handbook does not order them)."""
    return [
        ir.Instruction(sequence=[ir.Style(kind="pass", obstacle=k, side=SIDES[v["style"]])])
        for k, v in obstacle_map.items()
        if v["style"] != "none"
    ]


def workspace(ns: dict) -> ir.Workspace:
    return ir.Workspace(
        lower=np.ravel(ns["bounding_lb"]).tolist(), upper=np.ravel(ns["bounding_ub"]).tolist()
    )


def control_points(C_value: np.ndarray) -> np.ndarray:
    """A solved C ((4 N, d), as the handbook shows it) as the verifier's (N, 4, d)."""
    c = np.asarray(C_value, float)
    return c.reshape(-1, 4, c.shape[-1])

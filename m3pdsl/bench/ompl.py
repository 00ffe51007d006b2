"""OMPL, the one way the project calls it: loading the bindings and a shortest-path setup.

`benchmarks/planners.py` races OMPL's planners against the MIP and `m3pdsl.bench.witness` plans
the legs of witness paths with them; both build their problem here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any


def load_ompl():
    """OMPL's base, geometric and util modules with its logging off, or an ImportError that says
    how to get them."""
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as err:
        raise ImportError(
            "OMPL's Python bindings are not installed: pip install -e '.[planners]' "
            f"(or pip install ompl) ({err})"
        ) from err
    ou.setLogLevel(ou.LOG_NONE)
    return ob, og, ou


_VALIDATOR: list[type] = []


def _validator_class() -> type:
    if not _VALIDATOR:
        ob, _, _ = load_ompl()

        class EdgeValidator(ob.MotionValidator):
            """Accepts an edge when `edge_ok(s1, s2)` does (an exact check, where OMPL's own
            validator samples the edge at its resolution)."""

            def __init__(self, si, edge_ok):
                super().__init__(si)
                self.edge_ok = edge_ok

            def checkMotion(self, s1, s2) -> bool:
                return bool(self.edge_ok(s1, s2))

        _VALIDATOR.append(EdgeValidator)
    return _VALIDATOR[0]


def planning_setup(
    lower: Sequence[float],
    upper: Sequence[float],
    a: Sequence[float],
    b: Sequence[float],
    point_ok: Callable[[Any], bool],
    planner: str,
    edge_ok: Callable[[Any, Any], bool] | None = None,
) -> tuple[Any, Any]:
    """A shortest-path problem from `a` to `b` in the box [lower, upper]: states valid where
    `point_ok(state)` says, edges checked by `edge_ok(s1, s2)` where given (else by OMPL's
    sampling), path length the objective, planner "RRT*" or "BIT*". Returns the SimpleSetup and
    the edge validator, which the caller keeps alive until the solve is done."""
    ob, og, _ = load_ompl()
    d = len(lower)
    space = ob.RealVectorStateSpace(d)
    bounds = ob.RealVectorBounds(d)
    for k in range(d):
        bounds.setLow(k, float(lower[k]))
        bounds.setHigh(k, float(upper[k]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(point_ok)
    si = ss.getSpaceInformation()
    validator = None
    if edge_ok is not None:
        validator = _validator_class()(si, edge_ok)
        si.setMotionValidator(validator)
    start, goal = space.allocState(), space.allocState()
    for k in range(d):
        start[k], goal[k] = float(a[k]), float(b[k])
    ss.setStartAndGoalStates(start, goal)
    ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    ss.setPlanner(og.RRTstar(si) if planner == "RRT*" else og.BITstar(si))
    return ss, validator

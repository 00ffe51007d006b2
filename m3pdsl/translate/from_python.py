"""A Python program in the paper's format back to a mission, by static analysis (no execution).

The program's module-level statements are interpreted over a small symbolic domain: literals
(numbers, strings, lists, dicts; ``np.array(x, dtype=float)`` is ``x``), names bound earlier,
``for`` loops over ``range(...)`` or a list, and the handbook's calls, whose results are symbols
(a trajectory's ``C``/``H``, a chain's ``pivots``, a biped's ``positions``, a selection, the
regions, the styles). What the calls say becomes the mission:

- the workspace and the obstacles (``lb``/``ub`` boxes, ``vertices`` polygons, their styles)
  from ``generate_iris_regions`` (its first obstacle map; an obstacle equal to a grasped object
  is that object), ``num_regions``/``big_M``/``side_width`` as the discretization;
- one agent per ``initialize_*_problem`` (several UAVs for a list of segment counts), named
  after the program's suffixes (``C_drone`` -> ``drone``) or by modality;
- points from ``add_trajectory_endpoint_constraints`` / ``add_base_target_constraints`` /
  ``add_end_effector_constraints(..., end_effector=...)``: numbers, another agent's quantity
  (``C[-1]``, ``pivots[0]``, ``positions[1]``), or a ``cp.Variable`` of the program's own (a
  free shared point when the program keeps it in a region with
  ``add_collision_free_constraints``, else the quantities it ties are coupled to each other);
- spatial styles from ``add_spatial_relation_constraints`` (``styles``, ``styles[k]``, and
  ``styles[k].times = n``);
- the objective from ``add_objective``; ``solver=``/``time_limit=`` of ``solve_problem``;
- a distance bound written as ``directions @ (a - b) <= d * np.cos(np.pi / 8)`` (with the
  ``far_k`` binaries for ``>=``), the form :mod:`m3pdsl.translate.to_python` writes.

Anything else that is not plain bookkeeping (constraints built in CVXPY, conditionals, functions,
loops over other things, names the program never defined) cannot be translated: each such
statement is named with its line in :attr:`Translation.skipped`, and :func:`program_to_mission`
raises :class:`UntranslatableProgram` listing them when the mission cannot be built at all.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from typing import Any

from m3pdsl.compiler.catalog import default_region_count
from m3pdsl.ir import models as ir

_OBJECTIVE = {
    "trajectory_smoothness": ("uav", ir.Measure.SMOOTHNESS),
    "trajectory_length": ("uav", ir.Measure.LENGTH),
    "step_count": ("biped", ir.Measure.STEPS),
    "step_length": ("biped", ir.Measure.LENGTH),
    "goal_error": ("biped", ir.Measure.GOAL_ERROR),
    "lane_deviation": ("biped", ir.Measure.DEVIATION),
    "grasp_robustness": ("hand", ir.Measure.ROBUSTNESS),
}
_FEASIBILITY = {"feasibility", "feasible", "none", "zero", ""}
_SIDES = {
    "left": ir.Side.LEFT,
    "right": ir.Side.RIGHT,
    "top": ir.Side.ABOVE,
    "above": ir.Side.ABOVE,
    "bottom": ir.Side.BELOW,
    "below": ir.Side.BELOW,
    "front": ir.Side.FRONT,
    "back": ir.Side.BACK,
}
_DEFAULT_NAMES = {
    "uav": "drone",
    "arm": "arm",
    "biped": "walker",
    "fingers": "hand",
    "gripper": "grip",
}
_IGNORED_CALLS = {"add_segment_assignment_constraints", "add_trajectory_continuity_constraints"}


class UntranslatableProgram(ValueError):
    """The program cannot be read as a mission; the message names the statements and why."""


@dataclass
class Translation:
    mission: ir.Mission
    skipped: list[str] = field(default_factory=list)
    """One line per statement that was not translated: `line N: what, why`."""


def program_to_mission(source: str) -> Translation:
    """The mission a program in the paper's format poses (see the module docstring)."""
    try:
        tree = ast.parse(source)
    except SyntaxError as err:
        raise UntranslatableProgram(f"line {err.lineno}: syntax error: {err.msg}") from None
    interp = _Interpreter(source)
    interp.run(tree.body)
    return interp.build()


# --------------------------------------------------------------------------------------------
# symbols


class _Unknown(Exception):
    """An expression outside the symbolic domain (the message says what)."""


@dataclass
class _Agent:
    modality: str
    hint: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    points: dict[str, Any] = field(default_factory=dict)
    styles: list = field(default_factory=list)
    name: str = ""


@dataclass(frozen=True)
class _Var:
    """A handbook variable of agent `agent` (`role` C, H, pivots, positions, goal, selection, ...)
    or an index of it."""

    agent: int
    role: str
    index: Any = None


@dataclass(frozen=True)
class _VarDict:
    agent: int | None
    keys: tuple[int, ...] = ()


@dataclass(frozen=True)
class _Point:
    """A `cp.Variable` of the program's own."""

    name: str


@dataclass(frozen=True)
class _Regions:
    which: str


@dataclass(frozen=True)
class _Style:
    table: int  # which generate_iris_regions call's obstacle map
    index: int


@dataclass(frozen=True)
class _Object:
    vertices: tuple
    kind: str


@dataclass(frozen=True)
class _Samples:
    obj: _Object
    delta: float
    normals: bool = False


@dataclass(frozen=True)
class _Objective:
    terms: tuple


class _Opaque:
    """A value the translation does not need (plot data, constraint lists, numpy helpers)."""

    def __repr__(self) -> str:
        return "<opaque>"


_OPAQUE = _Opaque()


# --------------------------------------------------------------------------------------------
# the interpreter


class _Interpreter:
    def __init__(self, source: str) -> None:
        self.source = source
        self.env: dict[str, Any] = {}
        self.agents: list[_Agent] = []
        self.skipped: list[str] = []
        self.workspace: tuple | None = None
        self.obstacle_map: dict | None = None
        self.style_words: list[list[tuple[str, str]]] = []  # per obstacle map: (obstacle, word)
        self.times: dict[tuple[int, int], int] = {}
        self.objects: list[_Object] = []
        self.in_region: set[str] = set()
        self.discretization: dict[str, Any] = {}
        self.chain_regions: int | None = None  # the regions count of a chain's own IRIS call
        self.objective: _Objective | None = None
        self.solve: dict[str, Any] = {}
        self.distances: list[tuple] = []
        self.var_names: dict[int, str] = {}  # agent -> identifier of its first variable
        self.dict_names: dict[int, str] = {}  # agent -> identifier of its var_dict
        self.value_names: dict[int, str] = {}  # id of a list -> the first name bound to it
        self.fixed_points: dict[int, str] = {}  # id of a list two agents share -> point name

    # -- statements --------------------------------------------------------------------------

    def run(self, body: list[ast.stmt]) -> None:
        for stmt in body:
            try:
                self.statement(stmt)
            except _Unknown as err:
                text = ast.get_source_segment(self.source, stmt) or type(stmt).__name__
                first = text.strip().splitlines()[0]
                more = " ..." if "\n" in text.strip() else ""
                line = f"line {stmt.lineno}: `{first}{more}`: {err}"
                if line not in self.skipped:
                    self.skipped.append(line)

    def statement(self, stmt: ast.stmt) -> None:
        if isinstance(stmt, ast.Import):
            for a in stmt.names:
                if a.name not in ("cvxpy", "numpy"):
                    raise _Unknown(f"imports {a.name}")
                self.env[a.asname or a.name] = _Module(a.name)
            return
        if isinstance(stmt, ast.ImportFrom):
            if stmt.module and stmt.module.startswith("m3pdsl.handbook"):
                return
            raise _Unknown(f"imports from {stmt.module}")
        if isinstance(stmt, ast.Assign):
            if self.distance(stmt.value, None):
                return
            value = self.expr(stmt.value, stmt.targets[0])
            for t in stmt.targets:
                self.assign(t, value)
            return
        if isinstance(stmt, ast.AugAssign):
            if isinstance(stmt.op, ast.Add) and self.distance(stmt.value, stmt.target):
                return
            self.expr(stmt.value)
            return
        if isinstance(stmt, ast.Expr):
            if isinstance(stmt.value, ast.Constant):
                return
            self.expr(stmt.value)
            return
        if isinstance(stmt, ast.For):
            self.loop(stmt)
            return
        if isinstance(stmt, ast.Pass):
            return
        raise _Unknown(f"statements of kind `{type(stmt).__name__}` are outside the paper's format")

    def loop(self, stmt: ast.For) -> None:
        items = self.expr(stmt.iter)
        if not isinstance(items, list | range):
            raise _Unknown("a loop over something other than range(...) or a list")
        if stmt.orelse:
            raise _Unknown("a for ... else")
        for item in items:
            self.assign(stmt.target, item)
            self.run(stmt.body)

    def assign(self, target: ast.expr, value: Any) -> None:
        if isinstance(target, ast.Name):
            self.env[target.id] = value
            if isinstance(value, list):
                self.value_names.setdefault(id(value), target.id)
            if isinstance(value, _VarDict) and value.agent is not None:
                self.dict_names.setdefault(value.agent, target.id)
            if isinstance(value, _Var) and value.index is None:
                self.var_names.setdefault(value.agent, target.id)
            if isinstance(value, list) and value and all(isinstance(v, _Var) for v in value):
                for k, v in enumerate(value):
                    self.var_names.setdefault(v.agent, f"{target.id}[{k}]")
            return
        if isinstance(target, ast.Tuple | ast.List):
            if not isinstance(value, tuple | list) or len(value) != len(target.elts):
                raise _Unknown("unpacking a value of another length")
            for t, v in zip(target.elts, value, strict=True):
                self.assign(t, v)
            return
        if isinstance(target, ast.Attribute) and target.attr == "times":
            style = self.expr(target.value)
            if isinstance(style, _Style) and isinstance(value, int):
                self.times[(style.table, style.index)] = value
                return
            raise _Unknown("`.times` set on something that is not a style")
        if isinstance(target, ast.Subscript):
            base = self.expr(target.value)
            if isinstance(base, _VarDict | dict):
                return  # var_dict["meet"] = meet: bookkeeping for the solution
        raise _Unknown("an assignment to something other than a name")

    # -- expressions -------------------------------------------------------------------------

    def expr(self, node: ast.expr, target: ast.expr | None = None) -> Any:
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.Name):
            if node.id not in self.env:
                raise _Unknown(f"`{node.id}` is not defined before this line")
            return self.env[node.id]
        if isinstance(node, ast.List | ast.Tuple):
            items = [self.expr(e) for e in node.elts]
            return items if isinstance(node, ast.List) else tuple(items)
        if isinstance(node, ast.Dict):
            if any(k is None for k in node.keys):
                return self.merged(node)
            return {self.expr(k): self.expr(v) for k, v in zip(node.keys, node.values, strict=True)}
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            v = self.expr(node.operand)
            if isinstance(v, int | float):
                return -v
            raise _Unknown("a negated symbol")
        if isinstance(node, ast.BinOp):
            a, b = self.expr(node.left), self.expr(node.right)
            if isinstance(a, int | float) and isinstance(b, int | float):
                ops = {ast.Add: a + b, ast.Sub: a - b, ast.Mult: a * b}
                if type(node.op) in ops:
                    return ops[type(node.op)]
                if isinstance(node.op, ast.Div) and b:
                    return a / b
            raise _Unknown("arithmetic on something other than numbers")
        if isinstance(node, ast.Subscript):
            return self.subscript(self.expr(node.value), self.expr(node.slice))
        if isinstance(node, ast.Attribute):
            base = self.expr(node.value)
            if isinstance(base, _Module):
                return _Module(f"{base.name}.{node.attr}")
            raise _Unknown(f"the attribute `{node.attr}` of a handbook value")
        if isinstance(node, ast.Call):
            return self.call(node, target)
        if isinstance(node, ast.ListComp | ast.GeneratorExp | ast.Compare | ast.BoolOp):
            raise _Unknown("an expression built in CVXPY or Python, not by the handbook")
        raise _Unknown(f"a {type(node).__name__} expression")

    def merged(self, node: ast.Dict) -> Any:
        parts = []
        for k, v in zip(node.keys, node.values, strict=True):
            parts.append(self.expr(v) if k is None else {self.expr(k): self.expr(v)})
        dicts = [p for p in parts if isinstance(p, _VarDict)]
        if dicts:
            return _VarDict(None, tuple(a for d in dicts for a in _agents_of(d)))
        return _OPAQUE

    def subscript(self, base: Any, key: Any) -> Any:
        if isinstance(base, list | tuple) and isinstance(key, int):
            try:
                return base[key]
            except IndexError:
                raise _Unknown(f"index {key} out of range") from None
        if isinstance(base, dict) and key in base:
            return base[key]
        if isinstance(base, _Var) and base.index is None and isinstance(key, int):
            return _Var(base.agent, base.role, key)
        if isinstance(base, _VarDict):
            if base.agent is not None and isinstance(key, str):
                return _Var(base.agent, {"positions": "positions"}.get(key, key))
            if isinstance(key, str):
                return _OPAQUE
        if isinstance(base, _StyleList) and isinstance(key, int):
            return base.items[key]
        raise _Unknown("an index into something that is not a list, a dict or a variable")

    def call(self, node: ast.Call, target: ast.expr | None) -> Any:
        func = node.func
        if isinstance(func, ast.Attribute):
            base = self.expr(func.value)
            if not isinstance(base, _Module):
                raise _Unknown(f"a call of `.{func.attr}()` on a handbook value")
            name = f"{base.name}.{func.attr}"
            try:
                args = [self.expr(a) for a in node.args]
                kwargs = {
                    k.arg: self.expr(k.value) for k in node.keywords if k.arg not in (None, "dtype")
                }
            except _Unknown:
                if name.startswith("numpy."):
                    return _OPAQUE  # a numpy helper (directions of a distance bound)
                raise
            return self.module_call(name, args, kwargs, target)
        if not isinstance(func, ast.Name):
            raise _Unknown("a call of something other than a name")
        args = [self.expr(a) for a in node.args]
        kwargs = {k.arg: self.expr(k.value) for k in node.keywords if k.arg}
        name = func.id
        if name == "len":
            return self.length(args[0])
        if name == "range":
            if all(isinstance(a, int) for a in args):
                return range(*args)
            raise _Unknown("range over something other than integers")
        handler = getattr(self, f"api_{name}", None)
        if handler is None:
            raise _Unknown(f"`{name}` is not one of the handbook's functions")
        try:
            return handler(*args, **kwargs)
        except TypeError as err:
            raise _Unknown(f"`{name}` called with arguments the handbook does not take") from err

    def length(self, v: Any) -> Any:
        if isinstance(v, list | tuple | dict | str):
            return len(v)
        if isinstance(v, _Regions | _Samples | _StyleList):
            return _OPAQUE
        raise _Unknown("len() of a value that has no length here")

    def module_call(self, name: str, args, kwargs, target) -> Any:
        if name in ("numpy.array", "numpy.asarray"):
            return args[0]
        if name.startswith("numpy."):
            return _OPAQUE
        if name == "cvxpy.Variable":
            if kwargs.get("boolean") or kwargs.get("integer"):
                return _OPAQUE
            label = kwargs.get("name")
            if not isinstance(label, str):
                if not isinstance(target, ast.Name):
                    raise _Unknown("a cp.Variable without a name")
                label = target.id
            return _Point(label)
        raise _Unknown(
            f"`{name}` builds CVXPY or numpy values the mission language has no form for"
        )

    # -- the handbook ------------------------------------------------------------------------

    def _agent(self, v: Any, what: str) -> _Agent:
        if isinstance(v, _Var):
            return self.agents[v.agent]
        raise _Unknown(f"{what} is not a variable made by an initialize_* call")

    def _new(self, modality: str, **params) -> int:
        self.agents.append(_Agent(modality, params=params))
        return len(self.agents) - 1

    def api_generate_iris_regions(self, lb, ub, endpoints, num_regions, obstacle_map=None):
        if self.workspace is None:
            self.workspace = (_vector(lb, "bounding_lb"), _vector(ub, "bounding_ub"))
            if isinstance(num_regions, int):
                self.discretization["regions"] = num_regions
        elif isinstance(num_regions, int) and self.chain_regions is None:
            self.chain_regions = num_regions
        if obstacle_map is not None and not isinstance(obstacle_map, dict):
            raise _Unknown("the obstacle map is not a dict literal")
        table = len(self.style_words)
        words = []
        for name, spec in (obstacle_map or {}).items():
            for word in _words(spec.get("style") if isinstance(spec, dict) else None):
                words.append((str(name), word))
        self.style_words.append(words)
        if self.obstacle_map is None and obstacle_map is not None:
            self.obstacle_map = obstacle_map
        regions = _Regions("main" if table == 0 else "chain")
        styles = _StyleList([_Style(table, k) for k in range(len(words))])
        return regions, _OPAQUE, styles, _OPAQUE

    def api_augment_iris_regions(self, regions, obstacle_map, styles, side_width, rays=None):
        if isinstance(side_width, int | float):
            self.discretization["side_width"] = float(side_width)
        return regions, styles

    def api_initialize_trajectory_problem(self, num_segments, num_regions):
        if isinstance(num_segments, list):
            ks = [self._new("uav", segments=int(n)) for n in num_segments]
            Cs, Hs = [_Var(k, "C") for k in ks], [_Var(k, "H") for k in ks]
            return Cs, Hs, _VarDict(None, tuple(ks))
        k = self._new("uav", segments=int(num_segments))
        return _Var(k, "C"), _Var(k, "H"), _VarDict(k, (k,))

    def _chain(self, modality, links, n_poly, num_intermediate, base):
        k = self._new(
            modality,
            links=[float(x) for x in _vector(links, "link_lengths")],
            facets=int(n_poly),
            samples=int(num_intermediate),
        )
        self.agents[k].points["init_base"] = base
        pivots = _Var(k, "pivots")
        return pivots, _Var(k, "rotations"), _Var(k, "collision_points"), _VarDict(k, (k,))

    def api_initialize_kinematic_problem(self, links, n_poly, num_intermediate, base):
        return self._chain("arm", links, n_poly, num_intermediate, base)

    def api_initialize_grasp_problem(self, links, n_poly, num_intermediate, base):
        out = self._chain("gripper", links, n_poly, num_intermediate, base)
        a = self.agents[-1]
        obj = next((o for o in reversed(self.objects) if o.kind == "grasp"), None)
        if obj is None:
            raise _Unknown("initialize_grasp_problem before build_grasp_object")
        a.params.update(object=obj, count=2)
        return out

    def api_initialize_footstep_problem(self, num_regions, steps, step_length=None):
        k = self._new("biped", steps=int(steps))
        if isinstance(step_length, int | float):
            self.agents[k].params["step_length"] = float(step_length)
        return _Var(k, "positions"), _Var(k, "H"), _VarDict(k, (k,))

    def api_initialize_finger_selection_problem(self, n_fingers, num_points):
        obj = next(iter(reversed(self.objects)), None)
        if obj is None:
            raise _Unknown("initialize_finger_selection_problem before an object is built")
        # a chain built just before, whose tip is tied to this selection later, is a gripper
        k = self._new("fingers", count=int(n_fingers), object=obj)
        return _Var(k, "selection"), _Var(k, "radius"), _VarDict(k, (k,))

    def _object(self, vertices, kind):
        obj = _Object(tuple(tuple(_vector(v, "vertex")) for v in vertices), kind)
        self.objects.append(obj)
        return obj

    def api_build_finger_select_object(self, vertices):
        return self._object(vertices, "fingers")

    def api_build_grasp_object(self, vertices):
        return self._object(vertices, "grasp")

    def api_sample_finger_contact_candidates(self, obj, delta, delta_n=0.0):
        if not isinstance(obj, _Object):
            raise _Unknown("contacts sampled on something that is not a built object")
        return _Samples(obj, float(delta)), _Samples(obj, float(delta), True)

    def api_add_segment_assignment_constraints(self, H):
        return _OPAQUE

    def api_add_trajectory_continuity_constraints(self, C):
        return _OPAQUE

    def api_add_region_membership_constraints(self, C, H, regions, M=None, big_M=None):
        M = big_M if M is None else M
        if isinstance(M, int | float):
            self.discretization["big_m"] = float(M)
        return _OPAQUE

    def api_add_collision_free_constraints(self, points, regions, **kwargs):
        if isinstance(points, _Point):
            self.in_region.add(points.name)
            return _OPAQUE
        a = self._agent(points, "the collision points")
        a.params["regions"] = regions.which if isinstance(regions, _Regions) else "main"
        return _OPAQUE

    def api_add_spatial_relation_constraints(self, H, styles):
        if isinstance(H, list):
            raise _Unknown("styles for a list of trajectories at once")
        a = self._agent(H, "H")
        for st in styles.items if isinstance(styles, _StyleList) else styles:
            if not isinstance(st, _Style):
                raise _Unknown("a style that does not come from augment_iris_regions")
            if st not in a.styles:
                a.styles.append(st)
        return _OPAQUE

    def api_add_trajectory_endpoint_constraints(self, C, start, goal):
        if isinstance(C, list):
            starts = start if isinstance(start, list) else [None] * len(C)
            goals = goal if isinstance(goal, list) else [None] * len(C)
            for c, s, g in zip(C, starts, goals, strict=True):
                self.api_add_trajectory_endpoint_constraints(c, s, g)
            return _OPAQUE
        a = self._agent(C, "C")
        if a.modality == "biped":
            if start is not None:
                if not isinstance(start, list | tuple) or len(start) != 2:
                    raise _Unknown("a biped's start is not [left, right]")
                a.points["left"], a.points["right"] = start
            if goal is not None:
                a.points["goal"] = goal
        elif a.modality == "uav":
            if start is not None:
                a.points["start"] = start
            if goal is not None:
                a.points["goal"] = goal
        else:
            if start is not None:
                a.points["base"] = start
            if goal is not None:
                a.points["target"] = goal
        return _OPAQUE

    def api_add_reachability_constraints(self, positions, step_length=None, e_lat=None):
        a = self._agent(positions, "positions")
        if isinstance(step_length, int | float):
            a.params["step_length"] = float(step_length)
        return _OPAQUE

    def api_add_kinematic_constraints(self, pivots, rotations, link_lengths):
        return _OPAQUE

    def api_add_base_target_constraints(self, base_pivot, end_pivot, start, goal):
        a = self._agent(base_pivot, "the base pivot")
        if start is not None:
            a.points["base"] = start
        if goal is not None:
            a.points["target"] = goal
        return _OPAQUE

    def api_add_contact_selection_constraints(self, selection):
        return _OPAQUE

    def api_add_end_effector_constraints(self, selection, points, end_effector=None):
        a = self._agent(selection, "the selection")
        if isinstance(end_effector, _Var) and end_effector.role == "pivots":
            chain = self.agents[end_effector.agent]
            if end_effector.index == -1 and chain.modality == "arm" and a.modality == "fingers":
                a.params["held_by"] = end_effector.agent
                return _OPAQUE
        if end_effector is not None:
            a.points["contact"] = end_effector
        return _OPAQUE

    def api_add_wrench_constraints(self, points, normals, friction_coef, directions=None):
        if not isinstance(points, _Samples):
            raise _Unknown("wrench constraints over points that were not sampled")
        hand = next(
            (
                a
                for a in reversed(self.agents)
                if a.modality in ("fingers", "gripper") and a.params.get("object") == points.obj
            ),
            None,
        )
        if hand is None:
            raise _Unknown("wrench constraints before a contact selection on that object")
        hand.params["friction"] = float(friction_coef)
        hand.params["resolution"] = points.delta
        return _OPAQUE

    def api_add_objective(self, terms):
        if isinstance(terms, str):
            terms = [terms]
        items = list(terms.items()) if isinstance(terms, dict) else [(t, 1.0) for t in terms]
        self.objective = _Objective(tuple((str(k), float(w)) for k, w in items))
        return self.objective

    def api_solve_problem(self, constraints, objective=None, var_dict=None, **kwargs):
        for key in ("solver", "time_limit"):
            if key in kwargs:
                self.solve[key] = kwargs[key]
        return _OPAQUE, _OPAQUE, _OPAQUE

    # -- distance bounds (the form to_python writes) -----------------------------------------

    def distance(self, value: ast.expr, target) -> bool:
        """`directions @ (a - b) <= d * np.cos(np.pi / 8)` (or `/ np.sqrt(3)`), and the `>=`
        form with a `far_k` binary; True when `value` is one of them (recorded)."""
        if not isinstance(value, ast.List) or not value.elts:
            return False
        cmp = value.elts[-1]
        if not (isinstance(cmp, ast.Compare) and len(cmp.ops) == 1):
            return False
        left = cmp.left
        if not (
            isinstance(left, ast.BinOp)
            and isinstance(left.op, ast.MatMult)
            and isinstance(left.right, ast.BinOp)
            and isinstance(left.right.op, ast.Sub)
        ):
            return False
        a, b = self.expr(left.right.left), self.expr(left.right.right)
        rhs = cmp.comparators[0]
        if isinstance(cmp.ops[0], ast.LtE) and isinstance(rhs, ast.BinOp):
            bound = self.expr(rhs.left)
            self.distances.append((a, b, "<=", float(bound)))
            return True
        if isinstance(cmp.ops[0], ast.GtE) and isinstance(rhs, ast.BinOp):
            bound = self.expr(rhs.left)
            self.distances.append((a, b, ">=", float(bound)))
            return True
        return False

    # -- the mission -------------------------------------------------------------------------

    def build(self) -> Translation:
        if self.workspace is None:
            self.workspace = self._workspace_without_regions()
        lower, upper = self.workspace
        if not self.agents:
            raise UntranslatableProgram(
                "the program sets up no robot the mission language has (no initialize_* call "
                "was translated)" + "".join(f"\n  {s}" for s in self.skipped)
            )
        self._merge_grippers()
        self._name_agents()
        objects = self._objects()
        obstacles = self._obstacles(objects)
        couplings: list[ir.Coupling] = []
        points = self._shared_fixed() + self._free_points()
        agents = [self._ir_agent(a, objects, couplings) for a in self.agents]
        ids = {p.name for p in points}
        distances = []
        for a, b, sense, bound in self.distances:
            distances.append(
                ir.DistanceBound(
                    a=self._spec(a, ids), b=self._spec(b, ids), sense=sense, bound=bound
                )
            )
        self._default_regions(len(obstacles), len(objects))
        mission = ir.Mission(
            workspace=ir.Workspace(lower=list(lower), upper=list(upper)),
            obstacles=obstacles,
            objects=[ir.GraspObject(name=n, shape=sh) for n, sh in objects.values()],
            agents=agents,
            points=points,
            couplings=couplings,
            distances=distances,
            objective=self._objective(),
            discretization=ir.Discretization(**self.discretization)
            if self.discretization
            else None,
            solve=ir.SolveSettings(**self.solve) if self.solve else None,
        )
        return Translation(mission, list(self.skipped))

    def _default_regions(self, n_obstacles: int, n_objects: int) -> None:
        """Region counts that are the compiler's defaults, the main set's (obstacles and
        objects) and the chains' (obstacles only) apart, are no `regions` setting: one count
        would give both sets the same."""
        main = self.discretization.get("regions")
        if self.chain_regions is None or main is None or self.chain_regions == main:
            return
        if main == default_region_count(
            n_obstacles, n_objects
        ) and self.chain_regions == default_region_count(n_obstacles, 0):
            del self.discretization["regions"]

    def _workspace_without_regions(self) -> tuple[list[float], list[float]]:
        """The workspace of a program that makes no regions: its `bounding_lb`/`bounding_ub`,
        else a box twice the size of its objects (said in `skipped`)."""
        lb, ub = self.env.get("bounding_lb"), self.env.get("bounding_ub")
        if isinstance(lb, list) and isinstance(ub, list):
            return _vector(lb, "bounding_lb"), _vector(ub, "bounding_ub")
        if not self.objects:
            raise UntranslatableProgram(
                "no generate_iris_regions call or bounding_lb/bounding_ub gives the workspace"
                + "".join(f"\n  {s}" for s in self.skipped)
            )
        pts = [v for o in self.objects for v in o.vertices]
        lo = [min(p[i] for p in pts) for i in range(2)]
        hi = [max(p[i] for p in pts) for i in range(2)]
        mid = [(a + b) / 2 for a, b in zip(lo, hi, strict=True)]
        half = [max(b - a, 1e-3) for a, b in zip(lo, hi, strict=True)]
        self.skipped.append(
            "the program gives no workspace: a box twice the size of its objects is assumed"
        )
        return (
            [round(m - h, 6) for m, h in zip(mid, half, strict=True)],
            [round(m + h, 6) for m, h in zip(mid, half, strict=True)],
        )

    def _merge_grippers(self) -> None:
        """A chain and a selection joined at the chain's tip (`end_effector=pivots[-1]`) are one
        gripper, as to_python writes a gripper that selects other than two contacts."""
        for k, a in enumerate(self.agents):
            held = a.params.get("held_by")
            if a.modality != "fingers" or held is None:
                continue
            chain = self.agents[held]
            if chain.params.get("regions") == "chain" and not any(
                p is not None for q, p in chain.points.items() if q == "target"
            ):
                chain.modality = "gripper"
                chain.params.update(
                    object=a.params["object"],
                    count=a.params["count"],
                    friction=a.params.get("friction"),
                    resolution=a.params.get("resolution"),
                )
                a.modality = "merged"
            else:
                chain.points["target"] = _Var(k, "contact")
        self.agents = [a for a in self.agents if a.modality != "merged"]

    def _name_agents(self) -> None:
        """Names from the program's suffixes (`var_dict_drone`, `C_drone`, `start_drone`), else
        by modality."""
        taken: set[str] = set()
        prefixes = ("var_dict_", "C_", "pivots_", "positions_", "selection_")
        for k, a in enumerate(self.agents):
            idents = [self.dict_names.get(k, ""), self.var_names.get(k, "")]
            for q in ("start", "goal"):
                v = a.points.get(q)
                if a.modality == "uav" and isinstance(v, list) and id(v) in self.value_names:
                    idents.append(self.value_names[id(v)])
            name = ""
            for ident in idents:
                for pre in (*prefixes, "start_", "goal_"):
                    cand = ident[len(pre) :] if ident.startswith(pre) else ""
                    if cand and ir._NAME.match(cand) and cand not in taken and cand != "pos":
                        name = cand
                        break
                if name:
                    break
            if not name:
                base = _DEFAULT_NAMES[a.modality]
                name, i = base, 1
                while name in taken:
                    i += 1
                    name = f"{base}{i}"
            taken.add(name)
            a.name = name

    def _shared_fixed(self) -> list[ir.SharedPoint]:
        """A list of numbers two agents' quantities share (one name bound to both) is a fixed
        shared point named after that name."""
        uses: dict[int, int] = {}
        values: dict[int, list] = {}
        for a in self.agents:
            for q, v in a.points.items():
                if q != "init_base" and isinstance(v, list):
                    uses[id(v)] = uses.get(id(v), 0) + 1
                    values[id(v)] = v
        agents = {a.name for a in self.agents}
        out = []
        for key, n in uses.items():
            name = self.value_names.get(key)
            if n < 2 or not name or not ir._NAME.match(name) or name in agents:
                continue
            self.fixed_points[key] = name
            out.append(ir.SharedPoint(name=name, position=_vector(values[key], name)))
        return out

    def _objects(self) -> dict[_Object, tuple[str, Any]]:
        """The built objects, each named after the obstacle map entry of its shape (objects
        are obstacles for the other robots), else `object`, `object2`, ..."""
        entries = {}
        for name, spec in (self.obstacle_map or {}).items():
            if isinstance(spec, dict):
                entries[_corners(spec)] = (str(name), spec)
        out: dict[_Object, tuple[str, Any]] = {}
        for obj in self.objects:
            if obj in out:
                continue
            hit = entries.get(frozenset((round(x, 9), round(y, 9)) for x, y in obj.vertices))
            if hit is not None:
                name, spec = hit
                shape = (
                    ir.Box(lower=_vector(spec["lb"], "lb"), upper=_vector(spec["ub"], "ub"))
                    if "vertices" not in spec
                    else ir.Polygon(vertices=[_vector(v, "vertex") for v in spec["vertices"]])
                )
            else:
                name = "object" if not out else f"object{len(out) + 1}"
                shape = ir.Polygon(vertices=[list(v) for v in obj.vertices])
            out[obj] = (name, shape)
        return out

    def _obstacles(self, objects) -> list[ir.Obstacle]:
        held = {name for name, _ in objects.values()}
        out = []
        for name, spec in (self.obstacle_map or {}).items():
            if not isinstance(spec, dict) or str(name) in held:
                continue
            if "vertices" in spec:
                shape = ir.Polygon(vertices=[_vector(v, "vertex") for v in spec["vertices"]])
            else:
                shape = ir.Box(lower=_vector(spec["lb"], "lb"), upper=_vector(spec["ub"], "ub"))
            out.append(ir.Obstacle(name=str(name), shape=shape))
        return out

    def _free_points(self) -> list[ir.SharedPoint]:
        names = []
        for a in self.agents:
            for v in a.points.values():
                if isinstance(v, _Point) and v.name in self.in_region and v.name not in names:
                    names.append(v.name)
        for a, b, _, _ in self.distances:
            for v in (a, b):
                if isinstance(v, _Point) and v.name in self.in_region and v.name not in names:
                    names.append(v.name)
        return [ir.SharedPoint(name=n) for n in names]

    def _spec(self, v: Any, ids: set[str]) -> Any:
        if isinstance(v, _Point):
            if v.name in ids:
                return ir.Ref(name=v.name)
            owner = self._first_tied(v)
            if owner is None:
                raise UntranslatableProgram(f"the variable `{v.name}` ties no agent's point")
            return owner
        if isinstance(v, _Var):
            return self._quantity(v)
        if isinstance(v, list) and id(v) in self.fixed_points:
            return ir.Ref(name=self.fixed_points[id(v)])
        return _vector(v, "a point")

    def _quantity(self, v: _Var) -> ir.Ref:
        a = self.agents[v.agent] if v.agent < len(self.agents) else None
        if a is None:
            raise UntranslatableProgram("a point refers to an agent that is not there")
        q = {
            ("C", 0): "start",
            ("C", -1): "goal",
            ("pivots", 0): "base",
            ("pivots", -1): "target",
            ("positions", 0): "left",
            ("positions", 1): "right",
            ("goal", None): "goal",
            ("contact", None): "contact",
        }.get((v.role, v.index))
        if q is None:
            raise UntranslatableProgram(f"`{v.role}[{v.index}]` of `{a.name}` is no point quantity")
        return ir.Ref(name=a.name, quantity=q)

    def _first_tied(self, p: _Point) -> ir.Ref | None:
        for a in self.agents:
            for q, v in a.points.items():
                if v == p and q != "init_base":
                    return ir.Ref(name=a.name, quantity=q)
        return None

    def _ir_agent(self, a: _Agent, objects, couplings: list) -> Any:
        ids = {p.name for p in self._free_points()}

        def point(q: str):
            v = a.points.get(q)
            if v is None:
                return None
            if isinstance(v, _Point) and v.name not in ids:
                first = self._first_tied(v)
                if first is not None and (first.name, first.quantity) != (a.name, q):
                    couplings.append(ir.Coupling(lhs=ir.Ref(name=a.name, quantity=q), rhs=first))
                return None
            return self._spec(v, ids)

        styles = [self._style(i) for i in a.styles]
        instructions = [ir.Instruction(sequence=[s]) for s in styles]
        p = a.params
        if a.modality == "uav":
            return ir.UavAgent(
                name=a.name,
                start=point("start"),
                goal=point("goal"),
                segments=p.get("segments"),
                instructions=instructions,
            )
        if a.modality == "arm":
            return ir.ArmAgent(
                name=a.name,
                links=p["links"],
                base=point("base"),
                target=point("target"),
                facets=p.get("facets"),
                samples=p.get("samples"),
                instructions=instructions,
            )
        if a.modality == "biped":
            return ir.BipedAgent(
                name=a.name,
                left=point("left"),
                right=point("right"),
                goal=point("goal"),
                steps=p.get("steps"),
                step_length=p.get("step_length"),
            )
        if "friction" not in p or p.get("friction") is None:
            raise UntranslatableProgram(f"`{a.name}`: no add_wrench_constraints gives a friction")
        obj = objects[p["object"]][0]
        if a.modality == "fingers":
            if a.points.get("contact") is not None:
                other = point("contact")
                if other is not None:
                    couplings.append(
                        ir.Coupling(lhs=ir.Ref(name=a.name, quantity="contact"), rhs=other)
                    )
            return ir.FingersAgent(
                name=a.name,
                object=obj,
                count=p["count"],
                friction=p["friction"],
                resolution=p.get("resolution"),
            )
        return ir.GripperAgent(
            name=a.name,
            object=obj,
            links=p["links"],
            base=point("base"),
            friction=p["friction"],
            count=p.get("count"),
            facets=p.get("facets"),
            samples=p.get("samples"),
            resolution=p.get("resolution"),
            instructions=instructions,
        )

    def _style(self, st: _Style) -> ir.Style:
        words = self.style_words[st.table]
        if st.index >= len(words):
            raise UntranslatableProgram(f"style {st.index} is not in the obstacle map")
        obstacle, word = words[st.index]
        times = self.times.get((st.table, st.index), 1)
        if word.startswith("circle"):
            direction = word.split("_")[1] if "_" in word else None
            return ir.Style(kind="circle", obstacle=obstacle, times=times, direction=direction)
        return ir.Style(kind="pass", obstacle=obstacle, side=_SIDES[word], times=times)

    def _objective(self) -> ir.Objective | None:
        if self.objective is None:
            return None
        kinds = {
            "uav": [a.name for a in self.agents if a.modality == "uav"],
            "biped": [a.name for a in self.agents if a.modality == "biped"],
            "hand": [a.name for a in self.agents if a.modality in ("fingers", "gripper")],
        }
        terms = []
        for key, w in self.objective.terms:
            k = key.strip().lower()
            if k in _FEASIBILITY:
                continue
            if k not in _OBJECTIVE:
                self.skipped.append(f"add_objective: the term {key!r} has no mission measure")
                continue
            kind, measure = _OBJECTIVE[k]
            if not kinds[kind]:
                continue
            weight = -w if measure is ir.Measure.ROBUSTNESS else w
            terms.append(ir.Term(weight=weight, measure=measure, agents=kinds[kind]))
        if not terms:
            return ir.Objective(sense="satisfy")
        return ir.Objective(sense="minimize", terms=terms)


class _Module:
    def __init__(self, name: str) -> None:
        self.name = {"np": "numpy", "cp": "cvxpy"}.get(name, name)


class _StyleList:
    def __init__(self, items: list[_Style]) -> None:
        self.items = items

    def __iter__(self):
        return iter(self.items)


def _agents_of(d: _VarDict) -> tuple[int, ...]:
    return d.keys


def _vector(v: Any, what: str) -> list[float]:
    if isinstance(v, list | tuple):
        out: list[float] = []
        for x in v:
            if isinstance(x, list | tuple) and len(x) == 1:
                x = x[0]
            if isinstance(x, bool) or not isinstance(x, int | float):
                raise UntranslatableProgram(f"{what} must be numbers, got {v!r}")
            out.append(float(x))
        return out
    raise UntranslatableProgram(f"{what} must be a list of numbers, got {v!r}")


def _words(style: Any) -> list[str]:
    if style is None:
        return []
    if isinstance(style, list | tuple):
        return [w for s in style for w in _words(s)]
    if not isinstance(style, str):
        raise UntranslatableProgram(f"a style {style!r} is not a string")
    key = style.strip().lower()
    if key in ("none", ""):
        return []
    if key in _SIDES or key in ("circle", "circle_ccw", "circle_cw"):
        return [key]
    raise UntranslatableProgram(f"the style {style!r} is not one the mission language has")


def _corners(spec: dict) -> frozenset:
    """The corners of an obstacle map entry (2D), rounded, as a set."""
    try:
        if "vertices" in spec:
            pts = [_vector(v, "vertex") for v in spec["vertices"]]
        else:
            (x0, y0, *_), (x1, y1, *_) = _vector(spec["lb"], "lb"), _vector(spec["ub"], "ub")
            pts = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    except (UntranslatableProgram, KeyError, ValueError):
        return frozenset()
    return frozenset((round(p[0], 9), round(p[1], 9)) for p in pts)

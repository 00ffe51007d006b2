"""A mission as a Python program in the paper's format: the handbook's API plus CVXPY.

The program has the listings' structure (the paper's appendix "LLMM3P Bench Data Example"):
environment and task setup constants, an ``obstacle_map`` with ``lb``/``ub``/``style``,
``generate_iris_regions`` and ``augment_iris_regions``, ``initialize_*_problem`` per robot,
``constraints += add_...`` stage by stage, ``add_objective([...])`` and ``solve_problem``.
Every robot goes into one joint MIP (one ``solve_problem``), as the compiler's default strategy
does; several UAVs share one ``initialize_trajectory_problem`` over a list of segment counts,
as the paper's LLM output does.

Couplings: equal point quantities form classes (the compiler's own union-find). A class with a
fixed value passes that value (a shared point becomes a named constant); a class without one
becomes one ``cp.Variable`` of the program's own (a free shared point keeps its name and is
kept in a safe region by ``add_collision_free_constraints``), and every quantity of the class is
tied to it by the handbook call that sets that quantity (``add_trajectory_endpoint_constraints``,
``add_base_target_constraints``, ``add_end_effector_constraints(..., end_effector=...)``). A
contact selection always calls ``add_end_effector_constraints``, so that its solution holds the
selected contacts' positions (the paper's finger listing leaves them out).
Distance bounds are written in CVXPY as the compiler lowers them (an inscribed polygon for
``<=``, one circumscribing direction picked by binaries for ``>=``).

Defaults are the compiler's (segments, regions, arm facets and collision samples, footstep
count and step length, contact resolution, objective), so a program and `m3p solve` pose the
same problem up to what the paper's API cannot say; the program says that in comments:
an order between spatial instructions (`a then b`), per-robot weights of one objective term
(``add_objective`` applies a term to every robot of its kind), the L1 forms of smoothness and
length, the hull membership, the IRIS seed, the Pyomo backend, and a gripper with a contact
count other than the handbook's two (its chain and selection are then built apart and joined
at the tip, ``end_effector=pivots[-1]``, which keeps the links off the object as a gripper's).

The output is deterministic and formatted as `ruff format` leaves it (lines of at most 88
characters, exploded constructs with magic trailing commas).
"""

from __future__ import annotations

import keyword
import math

import numpy as np

from m3pdsl.compiler.catalog import default_region_count
from m3pdsl.compiler.lower import (
    DEFAULT_SAMPLES,
    DEFAULT_SIDE_WIDTH,
    _couplings,
    _node,
    default_objective,
    default_resolution,
    obstacle_shape,
    segment_counts,
    with_paper_regions,
)
from m3pdsl.geometry.regions import turning_centre
from m3pdsl.ir import models as ir
from m3pdsl.primitives.footstep import DEFAULT_STEP_LENGTH
from m3pdsl.primitives.ik import DEFAULT_FACETS

WIDTH = 88

DEFAULT_GRASP_FINGERS = 2
"""The contacts `initialize_grasp_problem` selects (the handbook's DEFAULT_GRASP_FINGERS; a test
keeps the two equal without importing the handbook here)."""

_SIDE_WORD = {
    ir.Side.LEFT: "left",
    ir.Side.RIGHT: "right",
    ir.Side.ABOVE: "top",
    ir.Side.BELOW: "bottom",
    ir.Side.FRONT: "front",
    ir.Side.BACK: "back",
}

_TERM = {
    ("uav", "smoothness"): "trajectory_smoothness",
    ("uav", "smoothness_l1"): "trajectory_smoothness",
    ("uav", "length"): "trajectory_length",
    ("uav", "length_l1"): "trajectory_length",
    ("biped", "length"): "step_length",
    ("biped", "steps"): "step_count",
    ("biped", "goal_error"): "goal_error",
    ("biped", "deviation"): "lane_deviation",
    ("fingers", "robustness"): "grasp_robustness",
    ("gripper", "robustness"): "grasp_robustness",
}


def mission_to_program(mission: ir.Mission) -> str:
    """The mission as a Python program in the paper's format (see the module docstring)."""
    return _Translator(mission).program()


_BASE_NAMES = {
    "uav": ("start_pos", "goal_pos", "num_segments", "C", "H", "var_dict"),
    "arm": (
        "base_location",
        "target_location",
        "link_lengths",
        "n_poly",
        "num_intermediate",
        "pivots",
        "rotations",
        "collision_points",
        "var_dict",
    ),
    "biped": (
        "start_left",
        "start_right",
        "goal_pos",
        "steps",
        "step_dist",
        "positions",
        "region_assignments",
        "var_dict",
    ),
    "fingers": (
        "vertices_list",
        "n_fingers",
        "friction_coef",
        "delta",
        "delta_n",
        "obj",
        "sampled_points",
        "sampled_normals",
        "selection",
        "radius",
        "var_dict",
    ),
    "gripper": (
        "vertices_list",
        "link_lengths",
        "n_poly",
        "num_intermediate",
        "base_location",
        "friction_coef",
        "delta",
        "obj",
        "sampled_points",
        "sampled_normals",
        "pivots",
        "rotations",
        "collision_points",
        "var_dict",
        "n_fingers",
        "selection",
        "radius",
        "var_dict_selection",
    ),
}


# --------------------------------------------------------------------------------------------
# formatting


def _num(x: float) -> str:
    x = float(x)
    if x == 0:
        return "0.0"
    return repr(round(x, 12))


def _exact(x: float) -> str:
    """A number the translator computed (an object's centre, the contact spacing, a big-M):
    every digit, so the program computes what the compiler does."""
    x = float(x)
    return "0.0" if x == 0 else repr(x)


def _exact_vector(v) -> str:
    return "[" + ", ".join(_exact(x) for x in v) + "]"


def _int(x: int) -> str:
    return str(int(x))


def _vector(v) -> str:
    return "[" + ", ".join(_num(x) for x in v) + "]"


def _column(v) -> str:
    """A point as the listings' column vector `[[x], [y]]`."""
    return "[" + ", ".join(f"[{_num(x)}]" for x in v) + "]"


def _str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _list_lines(head: str, items: list[str], indent: int, tail: str = "") -> list[str]:
    """`head[items]tail` on one line when it fits, else one item a line (trailing comma)."""
    pad = " " * indent
    one = f"{pad}{head}[{', '.join(items)}]{tail}"
    if len(one) <= WIDTH or not items:
        return [one]
    return [f"{pad}{head}[", *(f"{pad}    {it}," for it in items), f"{pad}]{tail}"]


def _call_lines(head: str, fn: str, args: list[str], indent: int = 0) -> list[str]:
    """`head fn(args)` laid out as `ruff format` lays it out: on one line when it fits, else
    one argument a line (trailing comma); a long assignment target puts the call in
    parentheses, and a target too long even for that is split one name a line."""
    pad = " " * indent
    one = f"{pad}{head}{fn}({', '.join(args)})"
    if len(one) <= WIDTH or not args:
        return [one]
    exploded = [*(f"{pad}    {a}," for a in args), f"{pad})"]
    if len(f"{pad}{head}{fn}(") <= WIDTH or not head.endswith(" = "):
        return [f"{pad}{head}{fn}(", *exploded]
    targets = head[: -len(" = ")]
    if len(f"{pad}{targets} = (") <= WIDTH:
        return [f"{pad}{targets} = (", *_call_lines("", fn, args, indent + 4), f"{pad})"]
    names = [t.strip() for t in targets.split(",")]
    return [f"{pad}(", *(f"{pad}    {t}," for t in names), f"{pad}) = {fn}(", *exploded]


def _comment_lines(text: str, indent: int = 0) -> list[str]:
    pad = " " * indent
    words, lines, cur = text.split(), [], ""
    for w in words:
        if cur and len(pad) + 2 + len(cur) + 1 + len(w) > WIDTH:
            lines.append(f"{pad}# {cur}")
            cur = w
        else:
            cur = f"{cur} {w}" if cur else w
    if cur:
        lines.append(f"{pad}# {cur}")
    return lines


def _rule(title: str) -> list[str]:
    bar = "# " + "-" * 60
    return [bar, f"# {title}", bar]


# --------------------------------------------------------------------------------------------
# the translator


class _Translator:
    def __init__(self, mission: ir.Mission) -> None:
        self.m = mission
        self.dim = mission.workspace.dim
        self.disc = mission.discretization or ir.Discretization()
        self.settings = mission.solve or ir.SolveSettings()
        self.agents = list(mission.agents)
        self.single = len(self.agents) == 1
        self.uavs = [a for a in self.agents if isinstance(a, ir.UavAgent)]
        self.uav_list = len(self.uavs) >= 2
        # what the compiler gives, route included, through the IRIS regions the program makes
        self.segments = segment_counts(with_paper_regions(mission))
        self.classes, self.fixed = _couplings(mission)
        self.groups = self.classes.groups()
        self.obstacles = {o.name: o for o in mission.obstacles}
        self.objects = {o.name: o for o in mission.objects}
        self.holding = self._holding()
        self.notes: list[str] = []
        self.uses_cp = False
        self.uses_np = False
        self.names = self._agent_names()
        self.point_vars = self._class_variables()

    # -- analysis ----------------------------------------------------------------------------

    def _holding(self) -> dict[str, str]:
        """Chains whose tip holds a contact -> the object they hold (as the compiler decides)."""
        out = {}
        for a in self.agents:
            if isinstance(a, ir.GripperAgent):
                out[a.name] = a.object
        for a in self.agents:
            if isinstance(a, ir.ArmAgent):
                root = self.classes.find(f"{a.name}.target")
                for b in self.agents:
                    contact = isinstance(b, ir.FingersAgent) and f"{b.name}.contact"
                    if contact and self.classes.find(contact) == root:
                        out[a.name] = b.object
        return out

    def _agent_names(self) -> dict[str, dict[str, str]]:
        """Program identifiers per agent: the listings' own names, with `_<agent>` added to
        those another agent would use too."""
        bases = {a.name: _BASE_NAMES[a.modality] for a in self.agents}
        count: dict[str, int] = {}
        for names in bases.values():
            for n in names:
                count[n] = count.get(n, 0) + 1
        out: dict[str, dict[str, str]] = {}
        for a in self.agents:
            names = {n: n if count[n] == 1 else f"{n}_{a.name}" for n in bases[a.name]}
            if isinstance(a, ir.UavAgent) and self.uav_list:
                names.update(start_pos=f"start_{a.name}", goal_pos=f"goal_{a.name}")
            if isinstance(a, ir.UavAgent):
                names["styles"] = "styles" if self.single else f"styles_{a.name}"
            out[a.name] = names
        return out

    def _taken(self) -> set[str]:
        fixed = {
            "bounding_lb",
            "bounding_ub",
            "num_regions",
            "chain_num_regions",
            "big_M",
            "side_width",
            "obstacle_map",
            "chain_obstacle_map",
            "endpoints",
            "chain_endpoints",
            "iris_regions",
            "chain_regions",
            "obstacles_list_plt",
            "styles",
            "chain_styles",
            "obstacle_keys",
            "constraints",
            "objective",
            "status",
            "cost",
            "solution",
            "var_dict",
            "var_dict_uavs",
            "num_uavs",
            "num_segments_list",
            "start_list",
            "goal_list",
            "styles_list",
            "C_list",
            "H_list",
            "directions",
            "cp",
            "np",
            "i",
        }
        from m3pdsl.sandbox import PAPER_API

        fixed |= set(PAPER_API)
        for names in self.names.values():
            fixed |= set(names.values())
        fixed |= {p.name for p in self.m.points if p.position is not None}
        return fixed

    def _class_variables(self) -> dict[str, tuple[str, str]]:
        """Class root -> (identifier, variable name) for the classes that need a variable: a
        free shared point keeps its name; a class of quantities is named after its first."""
        in_distance = set()
        for d in self.m.distances:
            for x in (d.a, d.b):
                if isinstance(x, ir.Ref):
                    in_distance.add(self.classes.find(_node(x)))
        shared = {p.name: p for p in self.m.points}
        taken = self._taken()
        out: dict[str, tuple[str, str]] = {}
        for root, members in self.groups.items():
            if any(m in self.fixed for m in members):
                continue
            free = [m for m in members if m in shared]
            quantities = [m for m in members if m not in shared]
            if not free and len(quantities) < 2 and root not in in_distance:
                continue
            ident = (free[0] if free else quantities[0]).replace(".", "_")
            while ident in taken or keyword.iskeyword(ident):
                ident += "_point"
            taken.add(ident)
            out[root] = (ident, free[0] if free else ident)
        return out

    def value(self, node: str) -> str | None:
        """The program expression a point quantity or shared point takes (None: left free)."""
        root = self.classes.find(node)
        members = self.groups.get(root, [node])
        for m in members:
            p = next((p for p in self.m.points if p.name == m), None)
            if p is not None and p.position is not None:
                return m
        for m in members:
            if m in self.fixed:
                return _vector(self.fixed[m])
        if root in self.point_vars:
            return self.point_vars[root][0]
        return None

    def spec(self, agent, q: str) -> str | None:
        return self.value(f"{agent.name}.{q}")

    def numeric(self, node: str) -> list[float] | None:
        root = self.classes.find(node)
        for m in self.groups.get(root, [node]):
            if m in self.fixed:
                return list(map(float, self.fixed[m]))
        return None

    # -- program -----------------------------------------------------------------------------

    def program(self) -> str:
        body: list[str] = []
        body += self.setup()
        body += self.regions()
        body += self.points_section()
        body += self.agents_section()
        body += self.distances()
        body += self.solve()
        head = _comment_lines(
            "Generated by m3pdsl (m3pdsl.translate.mission_to_program) from a mission: "
            + self.summary()
        )
        for n in self.notes:
            head += _comment_lines("Note: " + n)
        imports = []
        if self.uses_cp:
            imports.append("import cvxpy as cp")
        if self.uses_np:
            imports.append("import numpy as np")
        lines = head + ([""] if imports else []) + imports + [""] + body
        text = "\n".join(lines).rstrip() + "\n"
        while "\n\n\n\n" in text:
            text = text.replace("\n\n\n\n", "\n\n\n")
        return text

    def summary(self) -> str:
        parts = [f"{a.name} ({a.modality})" for a in self.agents]
        return (", ".join(parts) or "no agents") + "."

    # -- setup -------------------------------------------------------------------------------

    def setup(self) -> list[str]:
        ws = self.m.workspace
        out = ["# Environment and task setup"]
        out.append(f"bounding_lb = {_vector(ws.lower)}")
        out.append(f"bounding_ub = {_vector(ws.upper)}")
        fixed_points = [p for p in self.m.points if p.position is not None]
        if fixed_points:
            out.append("")
            out += [f"{p.name} = {_vector(p.position)}" for p in fixed_points]
        for a in self.agents:
            out.append("")
            out += getattr(self, f"setup_{a.modality}")(a)
        if self.needs_regions():
            out.append("")
            out.append(f"num_regions = {_int(self.num_regions())}")
            if self.chain_needed() and self.chain_num_regions() != self.num_regions():
                out.append(f"chain_num_regions = {_int(self.chain_num_regions())}")
            big_m = self.disc.big_m
            if big_m is None:
                out.append("big_M = None  # a tight big-M for every region row")
            else:
                out.append(f"big_M = {_num(big_m)}")
            if self.has_styles():
                out.append(f"side_width = {_num(self.disc.side_width or DEFAULT_SIDE_WIDTH)}")
            out.append("")
            out += self.obstacle_map("obstacle_map", self.main_obstacles(), self.main_styles())
            if self.chain_needed():
                out.append("")
                chain_obs = list(self.m.obstacles)
                out += self.obstacle_map("chain_obstacle_map", chain_obs, self.chain_styles())
        if self.disc.membership == "hull":
            self.notes.append(
                "the mission asks for the hull membership; the paper's API writes big-M rows."
            )
        if self.disc.seed:
            self.notes.append(
                f"the mission's IRIS seed {self.disc.seed} is not an argument of the paper's "
                "generate_iris_regions (it samples with seed 0)."
            )
        if self.settings.backend == "pyomo":
            self.notes.append("the Pyomo backend is not the paper's: solve_problem uses CVXPY.")
        out.append("")
        return out

    def _point_constant(self, ident: str, node: str) -> list[str]:
        v = self.value(node)
        root = self.classes.find(node)
        if v is None or root in self.point_vars:
            return []
        return [f"{ident} = {v}"]

    def setup_uav(self, a: ir.UavAgent) -> list[str]:
        n = self.names[a.name]
        out = self._point_constant(n["start_pos"], f"{a.name}.start")
        out += self._point_constant(n["goal_pos"], f"{a.name}.goal")
        if not self.uav_list:
            out.append(f"{n['num_segments']} = {_int(self.segments[a.name])}")
        return out

    def _chain_setup(self, a, n: dict[str, str]) -> list[str]:
        out = _list_lines(f"{n['link_lengths']} = ", [_num(x) for x in a.links], 0)
        out.append(f"{n['n_poly']} = {_int(a.facets or DEFAULT_FACETS)}")
        samples = DEFAULT_SAMPLES if a.samples is None else a.samples
        out.append(f"{n['num_intermediate']} = {_int(samples)}")
        base = self.spec(a, "base")
        if base is not None and self.classes.find(f"{a.name}.base") not in self.point_vars:
            out.append(f"{n['base_location']} = {base}")
        else:
            c = 0.5 * (np.asarray(self.m.workspace.lower) + np.asarray(self.m.workspace.upper))
            what = f"`{base}`" if base is not None else "free"
            out += _comment_lines(
                f"the base is {what}, chosen by the solver; the initialization takes a point"
            )
            out.append(f"{n['base_location']} = {_vector(c[:2])}")
        return out

    def setup_arm(self, a: ir.ArmAgent) -> list[str]:
        n = self.names[a.name]
        out = self._chain_setup(a, n)
        out += self._point_constant(n["target_location"], f"{a.name}.target")
        return out

    def setup_biped(self, a: ir.BipedAgent) -> list[str]:
        n = self.names[a.name]
        out = self._point_constant(n["start_left"], f"{a.name}.left")
        out += self._point_constant(n["start_right"], f"{a.name}.right")
        out += self._point_constant(n["goal_pos"], f"{a.name}.goal")
        out.append(f"{n['steps']} = {_int(self.biped_steps(a))}")
        out.append(f"{n['step_dist']} = {_num(a.step_length or DEFAULT_STEP_LENGTH)}")
        return out

    def biped_steps(self, a: ir.BipedAgent) -> int:
        if a.steps is not None:
            return a.steps
        left, right = self.numeric(f"{a.name}.left"), self.numeric(f"{a.name}.right")
        goal = self.numeric(f"{a.name}.goal")
        step = a.step_length or DEFAULT_STEP_LENGTH
        feet = [np.asarray(p) for p in (left, right) if p is not None]
        mid = np.mean(feet, axis=0) if feet else None
        ws = self.m.workspace
        if goal is not None and mid is not None:
            far = float(np.linalg.norm(np.asarray(goal) - mid))
        else:
            far = float(np.linalg.norm(np.subtract(ws.upper, ws.lower)))
        return 2 + 2 * math.ceil(far / step) + 2

    def _object_setup(self, a, n: dict[str, str]) -> list[str]:
        obj = self.objects[a.object]
        verts = np.asarray(obstacle_shape(obj).vertices, float)
        out = _list_lines(f"{n['vertices_list']} = ", [_vector(v) for v in verts], 0)
        out.append(f"{n['friction_coef']} = {_num(a.friction)}")
        delta = a.resolution or default_resolution(obstacle_shape(obj))
        out.append(f"{n['delta']} = {_exact(delta)}")
        return out

    def setup_fingers(self, a: ir.FingersAgent) -> list[str]:
        n = self.names[a.name]
        out = self._object_setup(a, n)
        out.append(f"{n['n_fingers']} = {_int(a.count)}")
        out.append(f"{n['delta_n']} = 0.0")
        return out

    def setup_gripper(self, a: ir.GripperAgent) -> list[str]:
        n = self.names[a.name]
        out = self._object_setup(a, n)
        out += self._chain_setup(a, n)
        if a.count is not None and a.count != DEFAULT_GRASP_FINGERS:
            out.append(f"{n['n_fingers']} = {_int(a.count)}")
        return out

    # -- regions and styles ------------------------------------------------------------------

    def needs_regions(self) -> bool:
        free = any(p.position is None for p in self.m.points)
        return free or any(
            isinstance(a, ir.UavAgent | ir.ArmAgent | ir.BipedAgent | ir.GripperAgent)
            for a in self.agents
        )

    def num_regions(self) -> int:
        return self.disc.regions or default_region_count(len(self.m.obstacles), len(self.m.objects))

    def chain_needed(self) -> bool:
        return bool(self.holding)

    def main_obstacles(self) -> list:
        return list(self.m.obstacles) + list(self.m.objects)

    def _styles_of(self, agents) -> list[tuple[str, str, int, tuple]]:
        """(obstacle, word, times, (agent, instruction, position)) of every style, in order."""
        out = []
        for a in agents:
            for i, ins in enumerate(getattr(a, "instructions", [])):
                for j, st in enumerate(ins.sequence):
                    if st.kind == "pass":
                        word = _SIDE_WORD[st.side]
                    else:
                        word = "circle" + (f"_{st.direction}" if st.direction else "")
                    out.append((st.obstacle, word, st.times, (a.name, i, j)))
        return out

    def _main_agents(self) -> list:
        return [
            a
            for a in self.agents
            if isinstance(a, ir.UavAgent | ir.ArmAgent) and not self._holds(a)
        ]

    def _holds(self, a) -> bool:
        return a.name in self.holding

    def main_styles(self):
        return self._styles_of(self._main_agents())

    def chain_styles(self):
        """The styles whose side boxes the chains' regions get: as the compiler lowers them,
        every pass style of every agent (a holding chain's own among them), no circle."""
        return [st for st in self._styles_of(self.agents) if not st[1].startswith("circle")]

    def chain_num_regions(self) -> int:
        """The IRIS regions of the chains' set (the compiler's count: obstacles only)."""
        return self.disc.regions or default_region_count(len(self.m.obstacles), 0)

    def has_styles(self) -> bool:
        return bool(self.main_styles() or self.chain_styles())

    def _style_table(self, styles) -> dict[str, list[tuple[str, int]]]:
        """Per obstacle the (style word, times) of its map entry, each once, in mission order
        (a style asked for with different `times` is listed once per count)."""
        words: dict[str, list[tuple[str, int]]] = {}
        for obstacle, word, times, _ in styles:
            entry = words.setdefault(obstacle, [])
            if (word, times) not in entry:
                entry.append((word, times))
        return words

    def obstacle_map(self, var: str, obstacles, styles) -> list[str]:
        words = self._style_table(styles)
        out = [f"{var} = {{"]
        for o in obstacles:
            out.append(f"    {_str(o.name)}: {{")
            if isinstance(o.shape, ir.Box):
                out.append(f'        "lb": {_column(o.shape.lower)},')
                out.append(f'        "ub": {_column(o.shape.upper)},')
            else:
                out += _list_lines('"vertices": ', [_vector(v) for v in o.shape.vertices], 8, ",")
            ws = [_str(w) for w, _ in words.get(o.name, [])]
            style = '"none"' if not ws else ws[0] if len(ws) == 1 else f"[{', '.join(ws)}]"
            out.append(f'        "style": {style},')
            out.append("    },")
        out.append("}")
        return out

    def style_indices(self, obstacles, styles) -> dict[tuple, int]:
        """(obstacle, word, times) -> index in the styles list of the obstacle map."""
        words = self._style_table(styles)
        index, k = {}, 0
        for o in obstacles:
            for word, times in words.get(o.name, []):
                index[(o.name, word, times)] = k
                k += 1
        return index

    def endpoints(self, chain: bool) -> list[str]:
        """The IRIS seeds in the compiler's order (`lower`'s `seeds`): every fixed value, the
        fixed shared points first, then the agents' fixed quantities, then the couplings'
        values (and for the chains' regions the held objects' centres)."""
        shared = {p.name for p in self.m.points}
        by_name = {a.name: a for a in self.agents}
        out = []
        for node, value in self.fixed.items():
            if node in shared:
                out.append(node)
                continue
            agent, _, q = node.partition(".")
            a = by_name.get(agent)
            named = a is not None and q in ("start", "goal", "base", "target", "left", "right")
            out.append(self._ident_of(a, q) if named else _vector(value))
        if chain:
            for obj in sorted(set(self.holding.values())):
                c = turning_centre(obstacle_shape(self.objects[obj]))
                out.append(_exact_vector(c))
        return out

    def _ident_of(self, a, q: str) -> str:
        n = self.names[a.name]
        key = {
            "start": "start_pos",
            "goal": "goal_pos",
            "base": "base_location",
            "target": "target_location",
            "left": "start_left",
            "right": "start_right",
        }[q]
        return n[key]

    def regions(self) -> list[str]:
        if not self.needs_regions():
            return []
        out = ["# Region generation"]
        ends = self.endpoints(False)
        out += _list_lines("endpoints = ", ends, 0) if ends else ["endpoints = None"]
        out += _call_lines(
            "iris_regions, obstacles_list_plt, styles, obstacle_keys = ",
            "generate_iris_regions",
            ["bounding_lb", "bounding_ub", "endpoints", "num_regions", "obstacle_map"],
        )
        if self.main_styles():
            out.append("")
            out += _call_lines(
                "iris_regions, styles = ",
                "augment_iris_regions",
                ["iris_regions", "obstacle_map", "styles", "side_width", *self.main_rays()],
            )
            out += self.style_times("styles", self.main_obstacles(), self.main_styles())
        if self.chain_needed():
            out.append("")
            out += _comment_lines(
                "a chain that holds an object keeps off it face by face: its regions leave "
                "the object out"
            )
            out += _list_lines("chain_endpoints = ", self.endpoints(True), 0)
            out += _call_lines(
                "chain_regions, _, chain_styles, _ = ",
                "generate_iris_regions",
                [
                    "bounding_lb",
                    "bounding_ub",
                    "chain_endpoints",
                    "chain_num_regions"
                    if self.chain_num_regions() != self.num_regions()
                    else "num_regions",
                    "chain_obstacle_map",
                ],
            )
            if self.chain_styles():
                out += _call_lines(
                    "chain_regions, chain_styles = ",
                    "augment_iris_regions",
                    [
                        "chain_regions",
                        "chain_obstacle_map",
                        "chain_styles",
                        "side_width",
                        *(["rays=[]"] if self.dim == 2 else []),
                    ],
                )
                out += self.style_times("chain_styles", list(self.m.obstacles), self.chain_styles())
        order = [
            a.name
            for a in self.agents
            if any(len(ins.sequence) > 1 for ins in getattr(a, "instructions", []))
        ]
        if order:
            self.notes.append(
                "the order of the spatial instructions of "
                + ", ".join(f"`{n}`" for n in order)
                + " (`a then b`) is not encoded: the paper's API has no order between styles."
            )
        out.append("")
        return out

    def main_rays(self) -> list[str]:
        """The `rays=` argument of the main regions' `augment_iris_regions` (none: every pass
        style's ray). The lowering cuts its regions at the ray of every 2D pass style a UAV
        flies, not at an arm's (which needs only the strip beyond that side)."""
        if self.dim != 2:
            return []
        uavs = {a.name for a in self.agents if isinstance(a, ir.UavAgent)}
        flown = {(o, w) for o, w, _, (name, _, _) in self._styles_of(self.agents) if name in uavs}
        index = self.style_indices(self.main_obstacles(), self.main_styles())
        passes = [
            (k, (o, w) in flown) for (o, w, _), k in index.items() if not w.startswith("circle")
        ]
        if all(cut for _, cut in passes):
            return []
        return ["rays=[" + ", ".join(str(k) for k, cut in passes if cut) + "]"]

    def style_times(self, var: str, obstacles, styles) -> list[str]:
        index = self.style_indices(obstacles, styles)
        out = []
        for (obstacle, word, times), k in index.items():
            if times > 1:
                out.append(f"{var}[{k}].times = {times}  # {word} {obstacle} {times} times")
        return out

    def agent_styles(self, a) -> str | None:
        """The expression of the styles list agent `a` follows (None: no styles)."""
        holds = self._holds(a)
        styles = self.chain_styles() if holds else self.main_styles()
        obstacles = list(self.m.obstacles) if holds else self.main_obstacles()
        var = "chain_styles" if holds else "styles"
        index = self.style_indices(obstacles, styles)
        mine = [index[(o, w, t)] for o, w, t, (name, _, _) in styles if name == a.name]
        if not mine:
            return None
        if sorted(set(mine)) == list(range(len(index))):
            return var
        return "[" + ", ".join(f"{var}[{k}]" for k in sorted(set(mine))) + "]"

    # -- shared points -----------------------------------------------------------------------

    def points_section(self) -> list[str]:
        if not self.point_vars:
            return []
        self.uses_cp = True
        out = ["# Shared points chosen by the solver (the program's own variables)"]
        shared = {p.name for p in self.m.points}
        for _root, (ident, label) in self.point_vars.items():
            out.append(f"{ident} = cp.Variable({self.dim}, name={_str(label)})")
        out.append("")
        out.append("constraints = []")
        for _root, (ident, label) in self.point_vars.items():
            if label in shared:
                out += _call_lines(
                    "constraints += ", "add_collision_free_constraints", [ident, "iris_regions"]
                )
        out.append("")
        return out

    # -- agents ------------------------------------------------------------------------------

    def agents_section(self) -> list[str]:
        out: list[str] = []
        if not self.point_vars:
            out += ["constraints = []", ""]
        if self.uav_list:
            out += self.uav_list_section()
        for a in self.agents:
            if isinstance(a, ir.UavAgent) and self.uav_list:
                continue
            if not self.single:
                out += _rule(f"{a.modality} `{a.name}`")
            out += getattr(self, f"agent_{a.modality}")(a)
            out.append("")
        return out

    def _value_or_none(self, a, q: str, ident: str) -> str:
        root = self.classes.find(f"{a.name}.{q}")
        if root in self.point_vars:
            return self.point_vars[root][0]
        return ident if self.value(f"{a.name}.{q}") is not None else "None"

    def agent_uav(self, a: ir.UavAgent) -> list[str]:
        n = self.names[a.name]
        C, H = n["C"], n["H"]
        out = _call_lines(
            f"{C}, {H}, {n['var_dict']} = ",
            "initialize_trajectory_problem",
            [n["num_segments"], "len(iris_regions)"],
        )
        out.append("")
        out += _call_lines("constraints += ", "add_segment_assignment_constraints", [H])
        out += _call_lines(
            "constraints += ",
            "add_region_membership_constraints",
            [C, H, "iris_regions", "big_M"],
        )
        styles = self.agent_styles(a)
        if styles is not None:
            out += _call_lines("constraints += ", "add_spatial_relation_constraints", [H, styles])
        out += _call_lines("constraints += ", "add_trajectory_continuity_constraints", [C])
        start = self._value_or_none(a, "start", n["start_pos"])
        goal = self._value_or_none(a, "goal", n["goal_pos"])
        out += _call_lines(
            "constraints += ", "add_trajectory_endpoint_constraints", [C, start, goal]
        )
        return out

    def uav_list_section(self) -> list[str]:
        uavs = self.uavs
        out = _rule(f"UAVs {', '.join(f'`{a.name}`' for a in uavs)}: one trajectory problem")
        out.append(f"num_uavs = {len(uavs)}")
        out += _list_lines("num_segments_list = ", [_int(self.segments[a.name]) for a in uavs], 0)
        starts = [self._value_or_none(a, "start", self.names[a.name]["start_pos"]) for a in uavs]
        goals = [self._value_or_none(a, "goal", self.names[a.name]["goal_pos"]) for a in uavs]
        out += _list_lines("start_list = ", starts, 0)
        out += _list_lines("goal_list = ", goals, 0)
        styles = [self.agent_styles(a) for a in uavs]
        any_styles = any(s is not None for s in styles)
        if any_styles:
            out += _list_lines("styles_list = ", [s or "[]" for s in styles], 0)
        out.append("")
        vd = "var_dict" if len(self.agents) == len(uavs) else "var_dict_uavs"
        out += _call_lines(
            f"C_list, H_list, {vd} = ",
            "initialize_trajectory_problem",
            ["num_segments_list", "len(iris_regions)"],
        )
        out.append("")
        out.append("for i in range(num_uavs):")
        body = _call_lines(
            "constraints += ", "add_segment_assignment_constraints", ["H_list[i]"], 4
        )
        body += _call_lines(
            "constraints += ",
            "add_region_membership_constraints",
            ["C_list[i]", "H_list[i]", "iris_regions", "big_M"],
            4,
        )
        if any_styles:
            body += _call_lines(
                "constraints += ",
                "add_spatial_relation_constraints",
                ["H_list[i]", "styles_list[i]"],
                4,
            )
        body += _call_lines(
            "constraints += ", "add_trajectory_continuity_constraints", ["C_list[i]"], 4
        )
        out += body
        out += _call_lines(
            "constraints += ",
            "add_trajectory_endpoint_constraints",
            ["C_list", "start_list", "goal_list"],
        )
        out.append("")
        return out

    def _chain(self, a, init: str, regions: str) -> list[str]:
        n = self.names[a.name]
        out = _call_lines(
            f"{n['pivots']}, {n['rotations']}, {n['collision_points']}, {n['var_dict']} = ",
            init,
            [n["link_lengths"], n["n_poly"], n["num_intermediate"], n["base_location"]],
        )
        return out

    def _chain_constraints(self, a, regions: str, target: str) -> list[str]:
        n = self.names[a.name]
        P = n["pivots"]
        base = self._value_or_none(a, "base", n["base_location"])
        out = _call_lines(
            "constraints += ",
            "add_base_target_constraints",
            [f"{P}[0]", f"{P}[-1]", base, target],
        )
        out += _call_lines(
            "constraints += ",
            "add_kinematic_constraints",
            [P, n["rotations"], n["link_lengths"]],
        )
        out += _call_lines(
            "constraints += ",
            "add_collision_free_constraints",
            [n["collision_points"], regions, "projection_clearance=True"],
        )
        styles = self.agent_styles(a)
        if styles is not None:
            out += _call_lines(
                "constraints += ",
                "add_spatial_relation_constraints",
                [f'{n["var_dict"]}["H"]', styles],
            )
        return out

    def agent_arm(self, a: ir.ArmAgent) -> list[str]:
        n = self.names[a.name]
        regions = "chain_regions" if self._holds(a) else "iris_regions"
        out = self._chain(a, "initialize_kinematic_problem", regions)
        out.append("")
        target = self._value_or_none(a, "target", n["target_location"])
        out += self._chain_constraints(a, regions, target)
        return out

    def agent_biped(self, a: ir.BipedAgent) -> list[str]:
        n = self.names[a.name]
        P, H = n["positions"], n["region_assignments"]
        out = _call_lines(
            f"{P}, {H}, {n['var_dict']} = ",
            "initialize_footstep_problem",
            ["len(iris_regions)", n["steps"], n["step_dist"]],
        )
        out.append("")
        out += _call_lines(
            "constraints += ",
            "add_region_membership_constraints",
            [P, H, "iris_regions", "big_M"],
        )
        left = self._value_or_none(a, "left", n["start_left"])
        right = self._value_or_none(a, "right", n["start_right"])
        goal = self._value_or_none(a, "goal", n["goal_pos"])
        start = "None" if left == right == "None" else f"[{left}, {right}]"
        out += _call_lines(
            "constraints += ", "add_trajectory_endpoint_constraints", [P, start, goal]
        )
        out += _call_lines("constraints += ", "add_reachability_constraints", [P])
        return out

    def _contacts(self, a, build: str) -> list[str]:
        n = self.names[a.name]
        out = [f"{n['obj']} = {build}({n['vertices_list']})"]
        delta_n = n["delta_n"] if isinstance(a, ir.FingersAgent) else "0.0"
        out += _call_lines(
            f"{n['sampled_points']}, {n['sampled_normals']} = ",
            "sample_finger_contact_candidates",
            [n["obj"], n["delta"], delta_n],
        )
        return out

    def _contact_tie(self, a, selection: str) -> list[str]:
        """The selected contacts' positions (`add_end_effector_constraints`); the held one tied
        to the contact's class variable or value, when it has one."""
        n = self.names[a.name]
        args = [selection, n["sampled_points"]]
        root = self.classes.find(f"{a.name}.contact")
        if root in self.point_vars:
            args.append(f"end_effector={self.point_vars[root][0]}")
        else:
            v = self.value(f"{a.name}.contact")
            if v is not None:
                self.uses_cp = True
                args.append(f"end_effector=cp.Constant({v})")
        return _call_lines("constraints += ", "add_end_effector_constraints", args)

    def agent_fingers(self, a: ir.FingersAgent) -> list[str]:
        n = self.names[a.name]
        out = self._contacts(a, "build_finger_select_object")
        out += _call_lines(
            f"{n['selection']}, {n['radius']}, {n['var_dict']} = ",
            "initialize_finger_selection_problem",
            [n["n_fingers"], f"len({n['sampled_points']})"],
        )
        out.append("")
        out += _call_lines("constraints += ", "add_contact_selection_constraints", [n["selection"]])
        out += _call_lines(
            "constraints += ",
            "add_wrench_constraints",
            [n["sampled_points"], n["sampled_normals"], n["friction_coef"]],
        )
        out += self._contact_tie(a, n["selection"])
        return out

    def agent_gripper(self, a: ir.GripperAgent) -> list[str]:
        n = self.names[a.name]
        out = self._contacts(a, "build_grasp_object")
        contact = self.classes.find(f"{a.name}.contact")
        tip = self.point_vars[contact][0] if contact in self.point_vars else "None"
        if a.count is None or a.count == DEFAULT_GRASP_FINGERS:
            out += self._chain(a, "initialize_grasp_problem", "chain_regions")
            out.append("")
            out += self._chain_constraints(a, "chain_regions", tip)
            selection = f'{n["var_dict"]}["selection"]'
            out += _call_lines("constraints += ", "add_contact_selection_constraints", [selection])
            out += _call_lines(
                "constraints += ",
                "add_end_effector_constraints",
                [selection, n["sampled_points"]],
            )
        else:
            self.notes.append(
                f"initialize_grasp_problem selects {DEFAULT_GRASP_FINGERS} contacts and "
                f"`{a.name}` needs {a.count}: its chain and its contact selection are built "
                "apart and joined at the tip (end_effector=pivots[-1])."
            )
            out += self._chain(a, "initialize_kinematic_problem", "chain_regions")
            out += _call_lines(
                f"{n['selection']}, {n['radius']}, {n['var_dict_selection']} = ",
                "initialize_finger_selection_problem",
                [n["n_fingers"], f"len({n['sampled_points']})"],
            )
            out.append("")
            # merged after the chain's rows: add_collision_free_constraints puts `H` into the
            # chain's own dict, which add_spatial_relation_constraints reads
            out += self._chain_constraints(a, "chain_regions", tip)
            vd, vs = n["var_dict"], n["var_dict_selection"]
            out.append(f"{vd} = {{**{vd}, **{vs}}}")
            out += _call_lines(
                "constraints += ", "add_contact_selection_constraints", [n["selection"]]
            )
            out += _call_lines(
                "constraints += ",
                "add_end_effector_constraints",
                [n["selection"], n["sampled_points"], f"end_effector={n['pivots']}[-1]"],
            )
        out += _call_lines(
            "constraints += ",
            "add_wrench_constraints",
            [n["sampled_points"], n["sampled_normals"], n["friction_coef"]],
        )
        return out

    # -- distance bounds ---------------------------------------------------------------------

    def _operand(self, x) -> tuple[str | None, list[float] | None]:
        if isinstance(x, ir.Ref):
            node = _node(x)
            v = self.numeric(node)
            if v is not None:
                return None, v
            shared = next((p for p in self.m.points if p.name == node), None)
            if shared is not None and shared.position is not None:
                return None, list(shared.position)
            root = self.classes.find(node)
            return self.point_vars[root][0], None
        return None, list(map(float, x))

    def distances(self) -> list[str]:
        if not self.m.distances:
            return []
        out = ["# Distance bounds (written in CVXPY, as the compiler lowers them)"]
        if self.dim == 2:
            # the compiler's directions, computed the same way
            out += [
                "directions = np.column_stack(",
                "    [np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)]",
                ")",
            ]
        else:
            out.append("directions = np.vstack([np.eye(3), -np.eye(3)])")
        self.uses_np = True
        diameter = float(
            np.linalg.norm(np.subtract(self.m.workspace.upper, self.m.workspace.lower))
        )
        for k, d in enumerate(self.m.distances):
            (va, na), (vb, nb) = self._operand(d.a), self._operand(d.b)
            label = f"distance({_describe(d.a)}, {_describe(d.b)}) {d.sense} {d.bound:g}"
            if va is None and vb is None:
                out += _comment_lines(f"{label}: both fixed, nothing to solve")
                continue
            a = va if va is not None else f"np.array({_vector(na)})"
            b = vb if vb is not None else f"np.array({_vector(nb)})"
            diff = f"directions @ ({a} - {b})"
            if d.sense == "<=":
                inner = (
                    f"{_num(d.bound)} * np.cos(np.pi / 8)"
                    if self.dim == 2
                    else f"{_num(d.bound)} / np.sqrt(3)"
                )
                out += _comment_lines(f"{label}: an inscribed polygon, so the bound holds")
                out += _list_lines("constraints += ", [f"{diff} <= {inner}"], 0)
            else:
                self.uses_cp = True
                K = 8 if self.dim == 2 else 6
                out += _comment_lines(f"{label}: one circumscribing direction, picked")
                out.append(f"far_{k} = cp.Variable({K}, boolean=True, name={_str(f'far_{k}')})")
                M = _exact(diameter + d.bound)
                out += _list_lines(
                    "constraints += ",
                    [f"cp.sum(far_{k}) == 1", f"{diff} >= {_num(d.bound)} - {M} * (1 - far_{k})"],
                    0,
                )
        out.append("")
        return out

    # -- objective and solve -----------------------------------------------------------------

    def objective_terms(self) -> dict[str, float]:
        obj = self.m.objective
        modality = {a.name: a.modality for a in self.agents}
        if obj is None:
            obj = default_objective(self.m)
        sign = -1.0 if obj.sense == "maximize" else 1.0
        weights: dict[str, dict[str, float]] = {}
        for t in obj.terms:
            for name in t.agents:
                key = _TERM[(modality[name], t.measure.value)]
                w = sign * t.weight
                if key == "grasp_robustness":
                    w = -w
                weights.setdefault(key, {})[name] = w
                if t.measure.value.endswith("_l1"):
                    self.notes.append(
                        f"`{t.measure.value}({name})` is written as the paper's squared "
                        f"{key}: the handbook has no L1 form."
                    )
        out = {}
        for key, per_agent in weights.items():
            kinds = {modality[n] for n in per_agent}
            of_kind = [a.name for a in self.agents if a.modality in kinds]
            w = next(iter(per_agent.values()))
            if set(per_agent) != set(of_kind) or len(set(per_agent.values())) > 1:
                listed = ", ".join(f"{n} {per_agent.get(n, 0.0):g}" for n in of_kind)
                self.notes.append(
                    f"add_objective applies `{key}` to every robot of its kind with one "
                    f"weight; the mission weighs it {listed}: {w:g} is used for all."
                )
            out[key] = w
        return out

    def solve(self) -> list[str]:
        out = ["# Objective and solve"]
        terms = self.objective_terms()
        if not terms:
            out.append('objective = add_objective(["feasibility"])')
        elif all(w == 1.0 for w in terms.values()):
            out += _call_lines(
                "objective = ", "add_objective", ["[" + ", ".join(_str(k) for k in terms) + "]"]
            )
        else:
            items = [f"{_str(k)}: {_num(w)}" for k, w in terms.items()]
            one = "objective = add_objective({" + ", ".join(items) + "})"
            if len(one) <= WIDTH:
                out.append(one)
            else:
                out.append("objective = add_objective(")
                out.append("    {")
                out += [f"        {it}," for it in items]
                out.append("    }")
                out.append(")")
        var_dict = self.var_dict_lines(out)
        args = ["constraints", "objective", var_dict]
        if self.settings.solver:
            args.append(f"solver={_str(self.settings.solver)}")
        if self.settings.time_limit == "none":
            args.append('time_limit="none"')
        elif self.settings.time_limit:
            args.append(f"time_limit={_num(self.settings.time_limit)}")
        out += _call_lines("status, cost, solution = ", "solve_problem", args)
        return out

    def var_dict_lines(self, out: list[str]) -> str:
        """Emit the solve's var_dict (one per robot, nested by name, plus the program's own
        variables by their names); its expression."""
        own = [(ident, label) for ident, label in self.point_vars.values()]
        if self.single:
            vd = self.names[self.agents[0].name]["var_dict"]
            out += [f"{vd}[{_str(label)}] = {ident}" for ident, label in own]
            return vd
        if len(self.uavs) == len(self.agents) and self.uav_list:
            out += [f"var_dict[{_str(label)}] = {ident}" for ident, label in own]
            return "var_dict"
        entries = []
        if self.uav_list:
            entries.append(('"uavs"', "var_dict_uavs"))
        for a in self.agents:
            if isinstance(a, ir.UavAgent) and self.uav_list:
                continue
            n = self.names[a.name]
            entries.append((_str(a.name), n["var_dict"]))
        entries += [(_str(label), ident) for ident, label in own]
        out.append("var_dict = {")
        out += [f"    {k}: {v}," for k, v in entries]
        out.append("}")
        return "var_dict"


def _describe(x) -> str:
    if isinstance(x, ir.Ref):
        return str(x)
    return "(" + ", ".join(f"{v:g}" for v in x) + ")"

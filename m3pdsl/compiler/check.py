"""The front end's semantic pass: resolve names, type parameters, check geometry and couplings.

It walks the AST once, collecting *every* diagnostic before it stops (MiniZinc's habit), and
builds the IR when nothing is wrong. Each diagnostic names the offending span and says how to
fix it.
"""

from __future__ import annotations

import difflib
import itertools
import math
from collections import defaultdict
from dataclasses import dataclass, field

from m3pdsl.compiler import catalog
from m3pdsl.compiler.catalog import Kind, ParamSpec
from m3pdsl.diagnostics import Diagnostic, Severity, Span
from m3pdsl.geometry import shapes
from m3pdsl.geometry.regions import MAX_COVER_CELLS, cover_cells
from m3pdsl.grammar import ast
from m3pdsl.grammar.parser import RESERVED_FOR_AGENTS_AND_POINTS, RESERVED_FOR_OBSTACLES
from m3pdsl.grammar.printer import of_word
from m3pdsl.ir import models as ir

TOL = 1e-9


def _suggest(word: str, options) -> str | None:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return close[0] if close else None


def _did_you_mean(word: str, options, what: str) -> str:
    options = sorted(set(options))
    best = _suggest(word, options)
    listing = ", ".join(f"`{o}`" for o in options) if options else "none"
    if best:
        return f"did you mean `{best}`? {what}: {listing}"
    return f"{what}: {listing}"


def _num(x: float) -> str:
    """A number as mission text writes it: integers in full, others in short form."""
    return str(int(x)) if x == int(x) and abs(x) < 1e15 else f"{x:g}"


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:g}" for x in v) + ")"


@dataclass
class _Decl:
    kind: str  # obstacle | object | agent | point
    span: Span
    node: object


@dataclass
class _AgentInfo:
    decl: ast.AgentDecl
    modality: str
    values: dict = field(default_factory=dict)  # ir field -> typed value
    param_spans: dict = field(default_factory=dict)  # key -> span of `key value`
    value_spans: dict = field(default_factory=dict)  # key -> span of the value
    instructions: list = field(default_factory=list)
    unchecked: bool = False  # reported as a whole (a planar agent in 3D); skip follow-on checks
    styles: int = 0  # spatial instructions so far, `then` chains counted style by style


class _UnionFind:
    """Point quantities joined by couplings; each class may carry one fixed position."""

    def __init__(self):
        self.parent: dict[str, str] = {}

    def find(self, x: str) -> str:
        self.parent.setdefault(x, x)
        root = x
        while self.parent[root] != root:
            root = self.parent[root]
        while self.parent[x] != root:
            self.parent[x], x = root, self.parent[x]
        return root

    def union(self, a: str, b: str) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[ra] = rb


def _rows(n: float) -> str:
    """A row count the way a person reads it: 466k, 6.4M."""
    if n >= 1e9:
        return f"{n:.2g}"
    if n >= 1e6:
        return f"{n / 1e6:.3g}M"
    if n >= 1e3:
        return f"{n / 1e3:.3g}k"
    return f"{n:.0f}"


@dataclass
class _Factor:
    """A value an agent's share of the model grows with (or shrinks with, `inverse`)."""

    key: str
    text: str  # how the message names it
    value: float
    default: float  # what the lowering takes when the mission is silent
    term_rows: float  # rows of the part of the model it multiplies
    span: Span | None
    given: bool  # written in the mission (else the lowering's choice)
    inverse: bool = False
    offset: int = 0  # the value as written is `value + offset` (samples: one more point)
    hint: str | None = None  # the fix, `{key}` and `{n}` filled in

    @property
    def ratio(self) -> float:
        if self.default <= 0 or self.value <= 0:
            return 1.0
        return self.default / self.value if self.inverse else self.value / self.default

    def fix(self, excess: float) -> str:
        """What value of it would bring the model within the limit (the others unchanged)."""
        share = (self.term_rows - excess) / self.term_rows if self.term_rows > 0 else 0.0
        if share <= 0:
            return f"lower `{self.key}` and the other values the model grows with"
        if self.inverse:
            n, template = f"{self.value / share:.3g}", "use `{key} {n}` or more"
        else:
            n = str(max(1, math.floor(self.value * share) + self.offset))
            template = "use `{key} {n}` or less"
        return (self.hint or template).format(key=self.key, n=n)


@dataclass
class _Part:
    label: str
    rows: float
    factors: list[_Factor]
    span: Span


_COUNT_LIMITS = (
    (
        (ast.ObstacleDecl,),
        catalog.MAX_OBSTACLES,
        "obstacles",
        "each adds two safe regions that are computed against all the others, and is checked "
        "against every point",
    ),
    (
        (ast.ObjectDecl,),
        catalog.MAX_OBJECTS,
        "objects",
        "each adds safe regions and candidate contacts",
    ),
    (
        (ast.AgentDecl,),
        catalog.MAX_AGENTS,
        "agents",
        "every agent adds its own motion to the one model",
    ),
    (
        (ast.PointDecl,),
        catalog.MAX_POINTS,
        "points",
        "each is checked against every obstacle",
    ),
    (
        (ast.Coupling, ast.Distance),
        catalog.MAX_RELATIONS,
        "couplings and distance bounds",
        "each is checked against every coupled quantity",
    ),
)


class Checker:
    def __init__(self, mission: ast.Mission):
        self.mission = mission
        self.diags: list[Diagnostic] = []
        self.dim = 2
        self.decls: dict[str, _Decl] = {}
        self.obstacle_shapes: dict[str, shapes.ConvexShape] = {}
        self.object_shapes: dict[str, shapes.ConvexShape] = {}
        self.agents: dict[str, _AgentInfo] = {}
        self.points: dict[str, tuple[float, ...] | None] = {}
        self.uf = _UnionFind()
        self.fixed: dict[
            str, tuple[tuple[float, ...], Span, str]
        ] = {}  # root -> (value, span, who)
        self.referenced: set[str] = set()
        self.node_kind: dict[str, tuple[str, str]] = {}  # agent quantity -> (modality, quantity)
        self.attempted: set[str] = set()  # quantities a coupling tried to set, valid or not
        self.coupling_spans: dict[str, Span] = {}
        self.bad_names: set[str] = set()  # reserved words used as names (E208)
        self.setting_spans: dict[tuple[str, str], Span] = {}  # (block, key) -> value span

    # -- reporting ---------------------------------------------------------------------------
    def error(self, code: str, message: str, span: Span | None, hint: str | None = None) -> None:
        self.diags.append(Diagnostic(code, message, span, hint))

    def warn(self, code: str, message: str, span: Span | None, hint: str | None = None) -> None:
        self.diags.append(Diagnostic(code, message, span, hint, Severity.WARNING))

    @property
    def failed(self) -> bool:
        return any(d.is_error for d in self.diags)

    # -- values ------------------------------------------------------------------------------
    def number(self, n: ast.Num, what: str) -> float | None:
        if not math.isfinite(n.value):
            self.error(
                "E303", f"{what} is not a finite number", n.span, "write a number of sensible size"
            )
            return None
        return n.value

    def coordinate(self, n: ast.Num, what: str) -> float | None:
        """A finite number within the coordinate range (E309), checked before any geometry."""
        x = self.number(n, what)
        if x is None:
            return None
        if abs(x) > catalog.COORDINATE_LIMIT:
            self.error(
                "E309",
                f"{what} is {x:g}, beyond the coordinate range "
                f"[-{catalog.COORDINATE_LIMIT:g}, {catalog.COORDINATE_LIMIT:g}]",
                n.span,
                "coordinates and lengths this large leave the solvers' tolerances nothing to "
                "work with: scale the mission to smaller units",
            )
            return None
        return x

    def vector(self, v: ast.Vec, what: str, dim: int | None = None) -> tuple[float, ...] | None:
        want = self.dim if dim is None else dim
        if len(v.items) != want:
            self.error(
                "E302",
                f"{what} has {len(v.items)} coordinates, but the workspace is {self.dim}D",
                v.span,
                f"write {want} coordinates, e.g. `{_fmt([0.0] * want)}`",
            )
            return None
        vals = [self.coordinate(n, what) for n in v.items]
        return None if any(x is None for x in vals) else tuple(vals)

    def min_length(self) -> float:
        """The shortest length the solvers can tell from nothing in this workspace (E307)."""
        extent = max(
            (b - a for a, b in zip(self.ws_lower, self.ws_upper, strict=True)), default=1.0
        )
        return max(catalog.MIN_LENGTH_SHARE * extent, catalog.MIN_LENGTH)

    def in_range(self, spec: ParamSpec, x: float, span: Span, what: str) -> bool:
        """`x` within the spec's maximum (E306) and, for a length, the coordinate range (E309)
        and the finest length the solvers resolve (E307); its minimum is checked before."""
        if spec.maximum is not None and x > spec.maximum:
            self.error(
                "E306",
                f"{what} is {_num(x)}, over the largest value {_num(spec.maximum)}: {spec.why}",
                span,
                f"use `{spec.key} {_num(spec.maximum)}` or less",
            )
            return False
        if not spec.length:
            return True
        if x > catalog.COORDINATE_LIMIT:
            self.error(
                "E309",
                f"{what} is {x:g}, beyond the coordinate range (at most "
                f"{catalog.COORDINATE_LIMIT:g})",
                span,
                "lengths this large leave the solvers' tolerances nothing to work with: scale "
                "the mission to smaller units",
            )
            return False
        floor = self.min_length()
        if x < floor:
            self.error(
                "E307",
                f"{what} is {x:g}, finer than the solvers can tell from nothing in this "
                f"workspace (at least {floor:.3g}: {catalog.MIN_LENGTH_SHARE:g} of its largest "
                f"extent, and no less than {catalog.MIN_LENGTH:g})",
                span,
                f"use `{spec.key} {floor:.3g}` or more",
            )
            return False
        return True

    def in_free_space(self, p: tuple[float, ...], what: str, span: Span) -> None:
        """A fixed point must lie in the workspace and outside every obstacle."""
        lo, hi = self.ws_lower, self.ws_upper
        if len(lo) == len(p) and any(
            x < a - TOL or x > b + TOL for x, a, b in zip(p, lo, hi, strict=True)
        ):
            self.error(
                "E405",
                f"{what} {_fmt(p)} is outside the workspace {_fmt(lo)} .. {_fmt(hi)}",
                span,
                "move the point inside the workspace or enlarge the workspace",
            )
            return
        for name, shape in self.obstacle_shapes.items():
            if shape.dim == len(p) and shape.contains(p, tol=TOL):
                where = "inside" if shape.contains_strictly(p, margin=TOL) else "on the boundary of"
                self.error(
                    "E406",
                    f"{what} {_fmt(p)} is {where} obstacle `{name}`",
                    span,
                    f"move the point clear of `{name}` (its bounds are "
                    f"{_fmt(shape.bounds()[0])} .. {_fmt(shape.bounds()[1])})",
                )
                return

    # -- the passes --------------------------------------------------------------------------
    def run(self) -> ir.Mission | None:
        stmts = self.mission.statements
        by_kind: dict[type, list] = defaultdict(list)
        for s in stmts:
            by_kind[type(s)].append(s)
        if not self.check_counts(by_kind):
            return None

        workspace = self.check_workspace(by_kind[ast.Workspace])
        self.declare_names(stmts)
        obstacles = [self.check_obstacle(o) for o in by_kind[ast.ObstacleDecl]]
        objects = [self.check_object(o) for o in by_kind[ast.ObjectDecl]]
        points = [self.check_point(p) for p in by_kind[ast.PointDecl]]
        for a in by_kind[ast.AgentDecl]:
            self.check_agent(a)
        couplings = [self.check_coupling(c) for c in by_kind[ast.Coupling]]
        self.check_determined()
        self.check_agent_geometry()
        distances = [self.check_distance(d) for d in by_kind[ast.Distance]]
        objective = self.check_objective(by_kind[ast.Objective])
        settings = self.check_settings(by_kind[ast.SettingsBlock])
        if not by_kind[ast.AgentDecl]:
            last = stmts[-1].span if stmts else None
            self.error(
                "E305",
                "the mission has no agent",
                Span(
                    last.end_line,
                    last.end_column,
                    last.end_line,
                    last.end_column + 1,
                    last.end,
                    last.end + 1,
                )
                if last
                else None,
                "declare one, e.g. `agent drone : uav { start (0, 0) goal (1, 1) }`",
            )
        self.check_unused_points()
        if not self.failed and workspace is not None:
            self.check_model_size(settings.get("discretize"))
        if self.failed or workspace is None:
            return None
        return ir.Mission(
            workspace=workspace,
            obstacles=obstacles,
            objects=objects,
            agents=[self.agent_ir(info) for info in self.agents.values()],
            points=points,
            couplings=couplings,
            distances=distances,
            objective=objective,
            discretization=settings.get("discretize"),
            solve=settings.get("solve"),
        )

    # sizes -------------------------------------------------------------------------------------
    def check_counts(self, by_kind: dict[type, list]) -> bool:
        """Declarations within the counts one mission may have (E308); False stops the check
        (a mission this large is generated, and checking it all would take long itself)."""
        ok = True
        for kinds, cap, what, why in _COUNT_LIMITS:
            found = sorted((s for k in kinds for s in by_kind[k]), key=lambda s: s.span.start)
            if len(found) > cap:
                self.error(
                    "E308",
                    f"the mission has {len(found)} {what}, more than the {cap} one mission may "
                    f"have: {why}",
                    found[cap].span,
                    f"keep at most {cap} {what} (this is the first one over)",
                )
                ok = False
        return ok

    def check_model_size(self, disc: ir.Discretization | None) -> None:
        """The model the lowering would build, estimated from the mission (0.6 to 2.5 times the
        rows the lowering builds, on the corpus), within `MAX_MODEL_ROWS` (E308). The diagnostic
        names the value that makes it large, the memory it would take and what fits."""
        self.check_region_work(disc)
        parts = self.model_parts(disc)
        total = sum(p.rows for p in parts)
        if total <= catalog.MAX_MODEL_ROWS:
            return
        part = max(parts, key=lambda p: p.rows)
        factor = max(
            [f for f in part.factors if f.given and f.ratio > 1] or part.factors,
            key=lambda f: f.ratio,
        )
        excess = total - catalog.MAX_MODEL_ROWS
        overall = f" ({_rows(total)} in all)" if len(parts) > 1 else ""
        gib = catalog.MODEL_MEMORY_BYTES / (1 << 30)
        kib = catalog.BYTES_PER_ROW / 1024
        self.error(
            "E308",
            f"{part.label} with {factor.text} needs a model of about {_rows(part.rows)} rows"
            f"{overall}, over the {_rows(catalog.MAX_MODEL_ROWS)} rows one solve may hold here "
            f"({gib:g} GiB at about {kib:g} KiB a row, measured with the heaviest backend)",
            factor.span or part.span,
            factor.fix(excess),
        )

    def check_region_work(self, disc: ir.Discretization | None) -> None:
        """IRIS's safe regions, each grown against every obstacle, within
        `MAX_REGION_SECONDS` of estimated work (E308); the exact cover of a box world is not
        IRIS and costs little."""
        blocked = [*self.obstacle_shapes.values(), *self.object_shapes.values()]
        moving = [i for i in self.agents.values() if i.modality != "fingers"]
        if not blocked or not (moving or self.points):
            return
        given = disc.regions if disc is not None else None
        n_regions = given or catalog.default_region_count(
            len(self.obstacle_shapes), len(self.object_shapes)
        )
        # as `lower.region_source` chooses: the exact cover for a box world whose grid fits
        iris = (
            given is not None
            or not all(map(shapes.is_axis_box, blocked))
            or cover_cells(self.ws_lower, self.ws_upper, blocked) > MAX_COVER_CELLS
        )
        pairs = n_regions * len(blocked) if iris else 0
        if any(i.modality == "gripper" for i in moving):  # a holding chain's own regions
            pairs += catalog.default_region_count(len(self.obstacle_shapes), 0) * len(
                self.obstacle_shapes
            )
        seconds = pairs * catalog.IRIS_SECONDS_PER_PAIR
        if seconds <= catalog.MAX_REGION_SECONDS:
            return
        most = int(catalog.MAX_REGION_SECONDS / catalog.IRIS_SECONDS_PER_PAIR / len(blocked))
        span = self.setting_spans.get(("discretize", "regions"))
        self.error(
            "E308",
            f"IRIS would grow {n_regions} safe regions against {len(blocked)} obstacles and "
            f"objects, about {seconds:,.0f} s of work here ({catalog.IRIS_SECONDS_PER_PAIR * 1e3:g}"
            f" ms a region and obstacle), over the {catalog.MAX_REGION_SECONDS:g} s the regions "
            "of one mission may take",
            span or next(d.span for d in self.decls.values() if d.kind == "obstacle"),
            f"give `discretize {{ regions {max(1, most)} }}` or fewer, or fewer obstacles"
            + (
                f" (these boxes cut more than the {MAX_COVER_CELLS:,} cells the exact cover of a "
                "box world may have)"
                if given is None and all(map(shapes.is_axis_box, blocked))
                else " (a world of boxes with no `regions` gets an exact cover instead, which is "
                "fast)"
            ),
        )

    def model_parts(self, disc: ir.Discretization | None) -> list[_Part]:
        """Each agent's share of the model's rows, with the values it grows with."""
        n_blocked = len(self.obstacle_shapes) + len(self.object_shapes)
        given_r = disc.regions if disc is not None else None
        regions_default = catalog.default_region_count(
            len(self.obstacle_shapes), len(self.object_shapes)
        )
        n_regions = given_r or regions_default
        # the regions UAVs move through: the lowering splits them at each style's boxes
        split = {
            (st.kind, st.obstacle, st.side)
            for info in self.agents.values()
            if info.modality == "uav"
            for seq in info.instructions
            for st, _ in seq
        }
        uav_regions = n_regions + sum(catalog.REGIONS_PER_STYLE[k] for k, _, _ in split)

        def regions(term_rows: float) -> _Factor:
            if given_r is not None:
                return _Factor(
                    "regions",
                    f"`regions {given_r}`",
                    given_r,
                    regions_default,
                    term_rows,
                    self.setting_spans.get(("discretize", "regions")),
                    True,
                )
            return _Factor(
                "regions",
                f"the {n_regions} safe regions of {n_blocked} obstacles and objects "
                "(two each, and four)",
                n_regions,
                4,
                term_rows,
                None,
                False,
                hint="give `discretize {{ regions {n} }}` or fewer",
            )

        parts: list[_Part] = []
        for name, info in self.agents.items():
            if info.unchecked:
                continue
            v, spans = info.values, info.value_spans
            label = f"{info.modality} `{name}`"
            factors: list[_Factor] = []
            rows = 0.0
            if info.modality == "uav":
                styles = [(st.kind, st.times) for seq in info.instructions for st, _ in seq]
                default = catalog.default_segment_count(styles)
                segments = v.get("segments") or default
                rows = segments * uav_regions * catalog.ROWS_PER_SEGMENT_REGION[self.dim]
                if "segments" in v:
                    factors.append(
                        _Factor(
                            "segments",
                            f"`segments {segments}`",
                            segments,
                            default,
                            rows,
                            spans.get("segments"),
                            True,
                        )
                    )
                else:
                    factors.append(
                        _Factor(
                            "segments",
                            f"the {segments} segments its instructions need",
                            segments,
                            6,
                            rows,
                            None,
                            False,
                            hint="give `segments {n}` or fewer, or lower the instructions' `times`",
                        )
                    )
                factors.append(regions(rows))
            if info.modality in ("arm", "gripper") and v.get("links"):
                n_links = len(v["links"])
                samples = catalog.DEFAULT_SAMPLES if v.get("samples") is None else v["samples"]
                facets = v.get("facets") or catalog.DEFAULT_FACETS
                sample_rows = n_links * (samples + 1) * n_regions * catalog.ROWS_PER_SAMPLE_REGION
                facet_rows = n_links * facets * catalog.ROWS_PER_FACET
                rows += sample_rows + facet_rows
                factors.append(
                    _Factor(
                        "samples",
                        f"`samples {samples}` on {n_links} links",
                        samples + 1,
                        catalog.DEFAULT_SAMPLES + 1,
                        sample_rows,
                        spans.get("samples"),
                        "samples" in v,
                        offset=-1,
                    )
                )
                factors.append(
                    _Factor(
                        "facets",
                        f"`facets {facets}` on {n_links} links",
                        facets,
                        catalog.DEFAULT_FACETS,
                        facet_rows,
                        spans.get("facets"),
                        "facets" in v,
                    )
                )
                factors.append(regions(sample_rows))
            if info.modality in ("fingers", "gripper") and v.get("object") in self.object_shapes:
                shape = self.object_shapes[v["object"]]
                perimeter = shapes.perimeter(shape)
                count = v.get("count") or catalog.DEFAULT_COUNT
                resolution = v.get("resolution") or perimeter / catalog.DEFAULT_CONTACTS
                candidates = perimeter / resolution + len(shape.vertices)
                grasp_rows = candidates * (catalog.ROWS_PER_CANDIDATE + 2 * count)
                rows += grasp_rows
                factors.append(
                    _Factor(
                        "resolution",
                        f"`resolution {resolution:g}` (about {candidates:,.0f} candidate "
                        f"contacts on `{v['object']}`)",
                        resolution,
                        perimeter / catalog.DEFAULT_CONTACTS,
                        grasp_rows,
                        spans.get("resolution"),
                        "resolution" in v,
                        inverse=True,
                    )
                )
                factors.append(
                    _Factor(
                        "count",
                        f"`count {count}`",
                        count,
                        catalog.DEFAULT_COUNT,
                        grasp_rows,
                        spans.get("count"),
                        "count" in v,
                    )
                )
            if info.modality == "biped":
                step = v.get("step_length") or 1.5
                far = self.walk_distance(name)
                default = catalog.default_step_count(far, step)
                steps = v.get("steps") or default
                rows = steps * n_regions * catalog.ROWS_PER_STEP_REGION
                if "steps" in v:
                    factors.append(
                        _Factor(
                            "steps", f"`steps {steps}`", steps, 20, rows, spans.get("steps"), True
                        )
                    )
                else:
                    factors.append(
                        _Factor(
                            "step_length",
                            f"`step_length {step:g}` over a walk of {far:.3g} ({steps} footsteps)",
                            step,
                            far / 8,
                            rows,
                            spans.get("step_length"),
                            "step_length" in v,
                            inverse=True,
                        )
                    )
                factors.append(regions(rows))
            if factors:
                parts.append(_Part(label, rows, factors, info.decl.name.span))
        return parts

    def walk_distance(self, name: str) -> float:
        """How far a biped walks: from between its feet to its goal where both are fixed, else
        across the workspace."""
        left, right = self.fixed_value(f"{name}.left"), self.fixed_value(f"{name}.right")
        goal = self.fixed_value(f"{name}.goal")
        feet = [p for p in (left, right) if p is not None]
        if feet and goal is not None:
            mid = [sum(c) / len(feet) for c in zip(*feet, strict=True)]
            return math.dist(mid, goal)
        return math.dist(self.ws_lower, self.ws_upper)

    # workspace ---------------------------------------------------------------------------------
    def check_workspace(self, found: list[ast.Workspace]) -> ir.Workspace | None:
        self.ws_lower, self.ws_upper = (), ()
        if not found:
            first = self.mission.statements[0].span if self.mission.statements else None
            self.error(
                "E305",
                "the mission has no workspace",
                first,
                "add one first, e.g. `workspace [-3, 3] x [-3, 3]`",
            )
            return None
        for extra in found[1:]:
            self.error(
                "E305",
                "the workspace is declared twice",
                extra.span,
                f"keep one `workspace` (the first is at line {found[0].span.line})",
            )
        ws = found[0]
        if len(ws.intervals) not in (2, 3):
            self.error(
                "E302",
                f"a workspace is 2D or 3D, this one has {len(ws.intervals)} intervals",
                ws.span,
                "write `[x0, x1] x [y0, y1]`, or add `x [z0, z1]` for 3D",
            )
            return None
        self.dim = len(ws.intervals)
        lo, hi = [], []
        ok = True
        for iv in ws.intervals:
            a, b = self.coordinate(iv.low, "a bound"), self.coordinate(iv.high, "a bound")
            if a is None or b is None:
                ok = False
                continue
            if a < b < a + catalog.MIN_WORKSPACE_WIDTH:
                self.error(
                    "E307",
                    f"the interval [{a:g}, {b:g}] is {b - a:.3g} wide, narrower than "
                    f"{catalog.MIN_WORKSPACE_WIDTH:g}: the solvers' tolerances (about 1e-6) "
                    "would be a large share of it",
                    iv.span,
                    "scale the mission to smaller units",
                )
                ok = False
            if not a < b:
                self.error(
                    "E401",
                    f"the interval [{a:g}, {b:g}] is empty: its lower bound must be below its upper bound",
                    iv.span,
                    f"swap the bounds: `[{min(a, b):g}, {max(a, b):g}]`" if a != b else "widen it",
                )
                ok = False
            lo.append(a)
            hi.append(b)
        if not ok:
            return None
        self.ws_lower, self.ws_upper = tuple(lo), tuple(hi)
        return ir.Workspace(lower=list(lo), upper=list(hi))

    # names -------------------------------------------------------------------------------------
    def declare_names(self, stmts) -> None:
        kinds = {
            ast.ObstacleDecl: "obstacle",
            ast.ObjectDecl: "object",
            ast.AgentDecl: "agent",
            ast.PointDecl: "point",
        }
        for s in stmts:
            kind = kinds.get(type(s))
            if kind is None:
                continue
            name = s.name.text
            reserved = (
                RESERVED_FOR_OBSTACLES if kind == "obstacle" else RESERVED_FOR_AGENTS_AND_POINTS
            )
            if kind in ("agent", "point", "obstacle") and name in reserved:
                self.bad_names.add(name)
                self.error(
                    "E208",
                    f"`{name}` is a keyword and cannot name {_article(kind)} {kind}",
                    s.name.span,
                    f"rename it, e.g. `{name}_1` (where a statement or an obstacle name can start, "
                    "the keyword always wins)",
                )
            if name in self.decls:
                first = self.decls[name]
                self.error(
                    "E202",
                    f"`{name}` is declared twice (first as {first.kind} at line {first.span.line})",
                    s.name.span,
                    "give each obstacle, object, agent and point its own name",
                )
                continue
            self.decls[name] = _Decl(kind, s.name.span, s)

    def names_of(self, kind: str) -> list[str]:
        return [n for n, d in self.decls.items() if d.kind == kind]

    def _owns(self, node) -> bool:
        """Whether this node is the declaration that got its name (not a duplicate)."""
        d = self.decls.get(node.name.text)
        return d is not None and d.node is node

    # shapes ------------------------------------------------------------------------------------
    def check_shape(self, shape: ast.Shape, what: str, planar: bool):
        if isinstance(shape, ast.Box):
            dim = self.dim if not planar else 2
            if planar and self.dim != 2:
                self.error(
                    "E302", f"{what} must be planar", shape.span, "objects live in a 2D workspace"
                )
                return None, None
            lo = self.vector(shape.lower, f"the lower corner of {what}", dim)
            hi = self.vector(shape.upper, f"the upper corner of {what}", dim)
            if lo is None or hi is None:
                return None, None
            if any(a >= b for a, b in zip(lo, hi, strict=True)):
                self.error(
                    "E402",
                    f"{what} is empty: its lower corner {_fmt(lo)} is not below its upper corner {_fmt(hi)} in every coordinate",
                    shape.span,
                    f"write the lower corner first: `box {_fmt(map(min, lo, hi))} .. {_fmt(map(max, lo, hi))}`",
                )
                return None, None
            return ir.Box(lower=list(lo), upper=list(hi)), shapes.box(lo, hi)
        if self.dim != 2:
            self.error(
                "E302",
                f"{what} is a polygon, but polygons are planar and the workspace is {self.dim}D",
                shape.span,
                "use `box (x0, y0, z0) .. (x1, y1, z1)` in a 3D workspace",
            )
            return None, None
        if len(shape.vertices) > catalog.MAX_POLYGON_VERTICES:
            self.error(
                "E308",
                f"{what} has {len(shape.vertices)} vertices, more than the "
                f"{catalog.MAX_POLYGON_VERTICES} a polygon may have: each is a face in every "
                "safe region's and every contact's rows",
                shape.span,
                f"approximate it with at most {catalog.MAX_POLYGON_VERTICES} vertices",
            )
            return None, None
        verts = [self.vector(v, f"a vertex of {what}", 2) for v in shape.vertices]
        if any(v is None for v in verts):
            return None, None
        problem = shapes.polygon_problem(verts)
        if problem is not None:
            code = "E403" if "convex" in problem or "simple" in problem else "E404"
            self.error(
                code,
                f"{what}: {problem}",
                shape.span,
                "list the vertices of a convex polygon in order around it (either direction); "
                "split a non-convex obstacle into convex parts",
            )
            return None, None
        return ir.Polygon(vertices=[list(v) for v in verts]), shapes.polygon(verts)

    def _check_inside_workspace(self, shape: shapes.ConvexShape, what: str, span: Span) -> None:
        lo, hi = shape.bounds()
        if len(self.ws_lower) != shape.dim:
            return
        wlo, whi = self.ws_lower, self.ws_upper
        if any(
            h <= a + TOL or low >= b - TOL for low, h, a, b in zip(lo, hi, wlo, whi, strict=True)
        ):
            self.error(
                "E409",
                f"{what} lies entirely outside the workspace",
                span,
                "move it inside the workspace or remove it",
            )

    def check_obstacle(self, o: ast.ObstacleDecl) -> ir.Obstacle | None:
        shape_ir, shape = self.check_shape(o.shape, f"obstacle `{o.name.text}`", planar=False)
        if shape is not None:
            self._check_inside_workspace(shape, f"obstacle `{o.name.text}`", o.shape.span)
            if self._owns(o):
                self.obstacle_shapes[o.name.text] = shape
        if shape_ir is None or o.name.text in self.bad_names:
            return None
        return ir.Obstacle(name=o.name.text, shape=shape_ir)

    def check_object(self, o: ast.ObjectDecl) -> ir.GraspObject | None:
        what = f"object `{o.name.text}`"
        shape_ir, shape = self.check_shape(o.shape, what, planar=True)
        if shape is None:
            return None
        self._check_inside_workspace(shape, what, o.shape.span)
        for name, obs in self.obstacle_shapes.items():
            if obs.dim == shape.dim and shapes.overlap_depth(shape, obs) > TOL:
                self.error(
                    "E410",
                    f"{what} overlaps obstacle `{name}`",
                    o.shape.span,
                    "objects and obstacles must not intersect: move one of them",
                )
        if self._owns(o):
            self.object_shapes[o.name.text] = shape
        return ir.GraspObject(name=o.name.text, shape=shape_ir)

    # points --------------------------------------------------------------------------------------
    def check_point(self, p: ast.PointDecl) -> ir.SharedPoint | None:
        name = p.name.text
        if p.position is None:
            if self._owns(p):
                self.points[name] = None
            return None if name in self.bad_names else ir.SharedPoint(name=name)
        pos = self.vector(p.position, f"point `{name}`")
        if pos is None:
            return None
        self.in_free_space(pos, f"point `{name}`", p.position.span)
        if self._owns(p):
            self.points[name] = pos
            self.fix(name, pos, p.position.span, f"point `{name}`")
        return None if name in self.bad_names else ir.SharedPoint(name=name, position=list(pos))

    def fix(self, node: str, value, span: Span, who: str) -> None:
        """Give a coupling class a fixed position; two different ones over-determine it."""
        root = self.uf.find(node)
        if root in self.fixed:
            old, old_span, old_who = self.fixed[root]
            if max(abs(a - b) for a, b in zip(old, value, strict=True)) > 1e-9:
                self.error(
                    "E502",
                    f"{who} is fixed at {_fmt(value)}, but is coupled to {old_who}, fixed at {_fmt(old)} (line {old_span.line})",
                    span,
                    "a coupled quantity can have one position: remove one of the two, or free a point with `point NAME free`",
                )
            return
        self.fixed[root] = (tuple(value), span, who)

    def join(self, a: str, b: str, span: Span, who: str) -> None:
        ra, rb = self.uf.find(a), self.uf.find(b)
        if ra == rb:
            return
        fa, fb = self.fixed.pop(ra, None), self.fixed.pop(rb, None)
        self.uf.union(a, b)
        root = self.uf.find(b)
        if (
            fa is not None
            and fb is not None
            and max(abs(x - y) for x, y in zip(fa[0], fb[0], strict=True)) > 1e-9
        ):
            self.error(
                "E502",
                f"{who} is over-determined: {fa[2]} is fixed at {_fmt(fa[0])} (line {fa[1].line}) "
                f"and {fb[2]} at {_fmt(fb[0])} (line {fb[1].line})",
                span,
                "a coupled quantity can have one position: remove one of the two, or free a point with `point NAME free`",
            )
        if fa is not None or fb is not None:
            self.fixed[root] = fa if fa is not None else fb

    def fixed_value(self, node: str):
        f = self.fixed.get(self.uf.find(node))
        return None if f is None else f[0]

    # agents --------------------------------------------------------------------------------------
    def check_agent(self, a: ast.AgentDecl) -> None:
        modality = a.modality.text
        info = _AgentInfo(a, modality)
        specs = {s.key: s for s in catalog.MODALITY_PARAMS[modality]}
        label = f"{modality} `{a.name.text}`"
        owns = self._owns(a)
        if modality in catalog.PLANAR and self.dim != 2:
            self.error(
                "E302",
                f"{label} is planar, but the workspace is {self.dim}D",
                a.modality.span,
                "only uav agents fly in a 3D workspace; use `workspace [x0, x1] x [y0, y1]`",
            )
            info.unchecked = True
            if owns:
                self.agents[a.name.text] = info
            return
        for item in a.items:
            if isinstance(item, ast.Instruction):
                self.check_instruction(item, info, label)
                continue
            key = item.key.text
            spec = specs.get(key)
            if spec is None:
                self.error(
                    "E203",
                    f"{label} takes no parameter `{key}`",
                    item.key.span,
                    _did_you_mean(key, specs, f"{modality} takes"),
                )
                continue
            if key in info.param_spans:
                self.error(
                    "E204",
                    f"{label} has `{key}` twice (first at line {info.param_spans[key].line})",
                    item.span,
                    "keep one",
                )
                continue
            info.param_spans[key] = item.span
            info.value_spans[key] = item.value.span
            value = self.param_value(spec, item, label, agent=a.name.text if owns else None)
            if value is not None:
                info.values[spec.ir_field] = value
        for spec in specs.values():
            if spec.required and spec.key not in info.param_spans:
                example = {
                    Kind.FLOATS: "[0.8, 0.6]",
                    Kind.OBJECT: (self.names_of("object") or ["cup"])[0],
                    Kind.INT: "2",
                    Kind.FLOAT: "0.5",
                }.get(spec.kind, "...")
                self.error(
                    "E205",
                    f"{label} needs `{spec.key}` ({spec.doc})",
                    a.name.span,
                    f"add `{spec.key} {example}` inside the braces",
                )
        if modality == "fingers":
            count, mu = info.values.get("count"), info.values.get("friction")
            if count is not None and mu == 0 and count < 4:
                self.error(
                    "E303",
                    f"{label}: without friction a planar grasp needs at least 4 contacts, got {count}",
                    info.value_spans["count"],
                    "set `count 4` or give a positive `friction`",
                )
        if owns:
            self.agents[a.name.text] = info

    def param_value(self, spec: ParamSpec, item: ast.Param, label: str, agent: str | None):
        """Type one parameter by its spec; a point parameter may reference another quantity."""
        v = item.value
        what = f"`{spec.key}` of {label}"

        def wrong(expected: str):
            self.error(
                "E301",
                f"{what} must be {expected}",
                v.span,
                f"for example `{spec.key} {_EXAMPLE[spec.kind]}`",
            )

        def ranged(x: float) -> bool:
            if spec.minimum is None:
                return True
            bad = x <= spec.minimum if spec.strict else x < spec.minimum
            if bad:
                self.error(
                    "E303",
                    f"{what} must be {spec.range_text()}, got {x:g}",
                    v.span,
                    f"use a value {spec.range_text()}",
                )
            return not bad

        if spec.kind is Kind.POINT:
            if isinstance(v, ast.Vec):
                p = self.vector(v, what)
                if p is None:
                    return None
                self.in_free_space(p, what, v.span)
                if agent is not None:
                    self.fix(f"{agent}.{spec.key}", p, v.span, what)
                return list(p)
            if isinstance(v, ast.Ref):
                target = self.resolve_ref(v, what)
                if target is None:
                    return None
                if agent is not None:
                    self.couple(
                        f"{agent}.{spec.key}",
                        target,
                        v.span,
                        what,
                        lhs_kind=self.decl_modality(agent),
                        lhs_q=spec.key,
                    )
                return self.ir_ref(v)
            wrong(catalog.KIND_TEXT[Kind.POINT])
            return None
        if spec.kind in (Kind.INT, Kind.FLOAT):
            if (
                spec.words
                and isinstance(v, ast.Ref)
                and v.attr is None
                and v.name.text in spec.words
            ):
                return v.name.text
            if not isinstance(v, ast.Num):
                words = " or ".join(f"`{w}`" for w in spec.words)
                wrong(catalog.KIND_TEXT[spec.kind] + (f" or {words}" if words else ""))
                return None
            x = self.number(v, what)
            if x is None:
                return None
            if spec.kind is Kind.INT:
                if abs(x) > ir.INT_LIMIT:
                    self.error(
                        "E306",
                        f"{what} is {x:g}, over the largest integer mission text holds exactly "
                        f"({ir.INT_LIMIT})",
                        v.span,
                        f"write a count of sensible size, e.g. `{spec.key} {_EXAMPLE[Kind.INT]}`",
                    )
                    return None
                if x != int(x):
                    self.error(
                        "E303",
                        f"{what} must be an integer, got {x:g}",
                        v.span,
                        f"write `{spec.key} {max(int(spec.minimum or 0), round(x))}`",
                    )
                    return None
                return int(x) if ranged(x) and self.in_range(spec, x, v.span, what) else None
            return x if ranged(x) and self.in_range(spec, x, v.span, what) else None
        if spec.kind is Kind.FLOATS:
            if not isinstance(v, ast.ListVal) or any(not isinstance(e, ast.Num) for e in v.items):
                wrong(catalog.KIND_TEXT[Kind.FLOATS])
                return None
            if not v.items:
                self.error(
                    "E303",
                    f"{what} is empty",
                    v.span,
                    f"list at least one value, e.g. `{spec.key} [0.8, 0.6]`",
                )
                return None
            if len(v.items) > catalog.MAX_LINKS:
                self.error(
                    "E308",
                    f"{what} lists {len(v.items)} values, more than the {catalog.MAX_LINKS} "
                    "one agent may have: each link multiplies the arm's collision samples and "
                    "rotation facets in the model",
                    v.span,
                    f"use at most {catalog.MAX_LINKS} links",
                )
                return None
            vals = []
            for e in v.items:
                x = self.number(e, what)
                if x is None:
                    return None
                if spec.minimum is not None and (
                    x <= spec.minimum if spec.strict else x < spec.minimum
                ):
                    self.error(
                        "E303",
                        f"every entry of {what} must be {spec.range_text()}, got {x:g}",
                        e.span,
                        "use positive lengths",
                    )
                    return None
                if not self.in_range(spec, x, e.span, f"an entry of {what}"):
                    return None
                vals.append(x)
            return vals
        if spec.kind is Kind.OBJECT:
            if not isinstance(v, ast.Ref) or v.attr is not None:
                wrong(catalog.KIND_TEXT[Kind.OBJECT])
                return None
            name = v.name.text
            d = self.decls.get(name)
            if d is None:
                self.error(
                    "E201",
                    f"unknown object `{name}`",
                    v.span,
                    _did_you_mean(name, self.names_of("object"), "objects"),
                )
                return None
            if d.kind != "object":
                self.error(
                    "E207",
                    f"`{name}` is {_article(d.kind)} {d.kind}, not an object",
                    v.span,
                    f"declare what is grasped with `object {name} = polygon [...]`"
                    + (
                        f"; objects: {', '.join(self.names_of('object'))}"
                        if self.names_of("object")
                        else ""
                    ),
                )
                return None
            return name
        if spec.kind is Kind.WORD:
            if not isinstance(v, ast.Ref) or v.attr is not None or v.name.text not in spec.words:
                text = v.text if isinstance(v, ast.Ref) else "this value"
                self.error(
                    "E304",
                    f"{what} cannot be `{text}`"
                    if isinstance(v, ast.Ref)
                    else f"{what} must be a word",
                    v.span,
                    _did_you_mean(text, spec.words, "choose one of"),
                )
                return None
            return v.name.text
        raise AssertionError(spec.kind)

    def ir_ref(self, r: ast.Ref) -> ir.Ref | None:
        """The IR of a resolved reference; None for a name that is a keyword (its E208 is
        reported where it is declared, and the IR cannot hold it)."""
        if r.name.text in self.bad_names:
            return None
        return ir.Ref(name=r.name.text, quantity=r.attr.text if r.attr else None)

    def decl_modality(self, agent: str) -> str | None:
        d = self.decls.get(agent)
        return d.node.modality.text if d is not None and d.kind == "agent" else None

    # references and couplings ------------------------------------------------------------------
    def resolve_ref(self, r: ast.Ref, what: str) -> tuple[str, str | None, str | None] | None:
        """(node id, modality or None, quantity or None) for a point or an agent quantity."""
        name = r.name.text
        d = self.decls.get(name)
        if d is None:
            options = self.names_of("point") + [
                f"{a}.{q}"
                for a in self.names_of("agent")
                for q in catalog.QUANTITIES[self.decl_modality(a)]
            ]
            self.error(
                "E201",
                f"unknown name `{name}` in {what}",
                r.name.span,
                _did_you_mean(name, options, "points and quantities"),
            )
            return None
        if d.kind == "agent":
            modality = d.node.modality.text
            qs = catalog.QUANTITIES[modality]
            if r.attr is None:
                self.error(
                    "E206",
                    f"`{name}` is an agent; name one of its quantities",
                    r.span,
                    "write " + " or ".join(f"`{name}.{q}`" for q in qs),
                )
                return None
            if r.attr.text not in qs:
                self.error(
                    "E206",
                    f"{modality} `{name}` has no point quantity `{r.attr.text}`",
                    r.attr.span,
                    _did_you_mean(r.attr.text, qs, f"quantities of {modality}"),
                )
                return None
            self.referenced.add(name)
            return f"{name}.{r.attr.text}", modality, r.attr.text
        if d.kind == "point":
            self.referenced.add(name)
            if r.attr is not None:
                self.error(
                    "E206", f"point `{name}` has no quantities", r.span, f"write just `{name}`"
                )
                return None
            self.referenced.add(name)
            return name, None, None
        self.error(
            "E207",
            f"`{name}` is {_article(d.kind)} {d.kind}; {what} needs a point",
            r.span,
            "name a shared point (`point NAME free`) or an agent quantity like `drone.goal`",
        )
        return None

    def couple(
        self, lhs: str, rhs: tuple, span: Span, what: str, lhs_kind: str | None, lhs_q: str | None
    ) -> None:
        node, rkind, rq = rhs
        if node == lhs:
            self.error(
                "E501",
                f"{what} is coupled to itself",
                span,
                "couple it to another quantity or point",
            )
            return
        if lhs_kind is not None:
            self.node_kind[lhs] = (lhs_kind, lhs_q)
        if rkind is not None:
            self.node_kind[node] = (rkind, rq)
        if (lhs_kind or rkind) and self.dim != 2 and ({lhs_kind, rkind} & catalog.PLANAR):
            return  # the planar-agent error already explains the dimension mismatch
        clash = self.contact_clash(lhs, node)
        if clash is not None:
            self.error(
                "E501",
                f"{what}: a grasp contact cannot be coupled to {clash}",
                span,
                "a contact is held by an arm's tip: couple it to `ARM.target` (or to a shared point only the arm uses)",
            )
            return
        self.join(lhs, node, span, what)

    def contact_clash(self, a: str, b: str) -> str | None:
        """What a contact would end up coupled to, if joining a and b couples it to anything but
        one arm's target (the check looks at the whole merged group, shared points included)."""
        roots = {self.uf.find(a), self.uf.find(b)}
        group = [n for n in set(self.uf.parent) | {a, b} if self.uf.find(n) in roots]
        kinds = [(n, self.node_kind[n]) for n in group if n in self.node_kind]
        contacts = [n for n, (_, q) in kinds if q == "contact"]
        if not contacts:
            return None
        if len(contacts) > 1:
            return f"another contact (`{contacts[1]}`)"
        for n, (kind, q) in kinds:
            if q != "contact" and (kind, q) not in catalog.CONTACT_PARTNERS:
                return f"{kind} `{n}`"
        return None

    def check_coupling(self, c: ast.Coupling) -> ir.Coupling | None:
        left = self.resolve_ref(c.lhs, "a coupling")
        if isinstance(c.rhs, ast.Ref):
            d = self.decls.get(c.rhs.name.text)
            if d is not None and d.kind == "agent" and c.rhs.attr is not None:
                self.attempted.add(c.rhs.text)
                self.coupling_spans.setdefault(c.rhs.text, c.span)
        if left is not None:
            self.attempted.add(left[0])
            self.coupling_spans.setdefault(left[0], c.span)
        if left is None:
            if isinstance(c.rhs, ast.Ref):
                self.resolve_ref(c.rhs, "a coupling")
            return None
        node, kind, q = left
        if isinstance(c.rhs, ast.Vec):
            p = self.vector(c.rhs, f"`{c.lhs.text}`")
            if p is None:
                return None
            if kind is None and self.points.get(node) is not None:
                d = self.decls[node]
                self.error(
                    "E502",
                    f"point `{node}` is already fixed at {_fmt(self.points[node])} (line {d.span.line})",
                    c.rhs.span,
                    f"a fixed point does not move: declare it `point {node} free` to let couplings place it, or drop this line",
                )
                return None
            self.in_free_space(p, f"`{c.lhs.text}`", c.rhs.span)
            self.fix(node, p, c.rhs.span, f"`{c.lhs.text}`")
            rhs = list(p)
        else:
            right = self.resolve_ref(c.rhs, "a coupling")
            if right is None:
                return None
            self.couple(node, right, c.span, f"coupling `{c.lhs.text} = {c.rhs.text}`", kind, q)
            rhs = self.ir_ref(c.rhs)
        lhs = self.ir_ref(c.lhs)
        if lhs is None or rhs is None:
            return None
        return ir.Coupling(lhs=lhs, rhs=rhs)

    def coupled(self, node: str) -> bool:
        """Whether a quantity is joined to anything else (so another agent or point decides it)."""
        root = self.uf.find(node)
        return any(self.uf.find(other) == root for other in list(self.uf.parent) if other != node)

    def check_determined(self) -> None:
        for name, info in self.agents.items():
            if info.unchecked:
                continue
            for q in catalog.REQUIRED_POINTS[info.modality]:
                node = f"{name}.{q}"
                if q in info.param_spans or node in self.attempted or self.coupled(node):
                    continue
                self.error(
                    "E503",
                    f"{info.modality} `{name}` has no `{q}`",
                    info.decl.name.span,
                    f"give `{q} (x, y)` in its block or couple it, e.g. `{name}.{q} = POINT`",
                )

    # geometry that needs couplings resolved ------------------------------------------------------
    def check_agent_geometry(self) -> None:
        for name, info in self.agents.items():
            m = info.modality
            if m == "uav":
                s, g = self.fixed_value(f"{name}.start"), self.fixed_value(f"{name}.goal")
                if (
                    s is not None
                    and g is not None
                    and max(abs(a - b) for a, b in zip(s, g, strict=True)) < 1e-9
                ):
                    self.error(
                        "E408",
                        f"uav `{name}` starts where it ends, at {_fmt(s)}",
                        info.decl.name.span,
                        "give distinct start and goal",
                    )
            elif m == "biped":
                left, right = self.fixed_value(f"{name}.left"), self.fixed_value(f"{name}.right")
                if left is not None and right is not None and math.dist(left, right) < 1e-9:
                    self.error(
                        "E408",
                        f"biped `{name}` has both feet at {_fmt(left)}",
                        info.decl.name.span,
                        "place the left and right foot apart",
                    )
            elif m in ("arm", "gripper"):
                self.check_reach(name, info)

    def check_reach(self, name: str, info: _AgentInfo) -> None:
        links = info.values.get("links")
        base = self.fixed_value(f"{name}.base")
        if not links or base is None:
            return
        reach = sum(links)
        inner = max(0.0, 2 * max(links) - reach)
        label = f"{info.modality} `{name}`"
        if info.modality == "arm":
            target = self.fixed_value(f"{name}.target")
            span = info.value_spans.get("target") or self.coupling_spans.get(
                f"{name}.target", info.decl.name.span
            )
            if target is None:
                obj = self.contact_object(f"{name}.target")
                if obj is None:
                    return
                target_shape, what = self.object_shapes[obj], f"object `{obj}`"
            else:
                d = math.dist(base, target)
                if d > reach + 1e-9:
                    self.error(
                        "E407",
                        f"{label} cannot reach its target: it is {d:.3g} from the base, the links reach {reach:.3g}",
                        span,
                        "move the target closer, move the base, or lengthen the links",
                    )
                elif d < inner - 1e-9:
                    self.error(
                        "E407",
                        f"{label} cannot fold to its target: it is {d:.3g} from the base, the chain reaches no closer than {inner:.3g}",
                        span,
                        "move the target away from the base or shorten the longest link",
                    )
                return
        else:
            obj = info.values.get("object")
            if obj not in self.object_shapes:
                return
            target_shape, what, span = (
                self.object_shapes[obj],
                f"object `{obj}`",
                info.value_spans.get("object", info.decl.name.span),
            )
        d = shapes.distance_to_point(target_shape, base)
        if d > reach + 1e-9:
            self.error(
                "E407",
                f"{label} cannot reach {what}: it is {d:.3g} from the base, the links reach {reach:.3g}",
                span,
                "move the base closer to the object or lengthen the links",
            )

    def contact_object(self, node: str) -> str | None:
        root = self.uf.find(node)
        for aname, info in self.agents.items():
            if info.modality in ("fingers", "gripper") and self.uf.find(f"{aname}.contact") == root:
                return (
                    info.values.get("object")
                    if info.values.get("object") in self.object_shapes
                    else None
                )
        return None

    # instructions --------------------------------------------------------------------------------
    def check_instruction(self, ins: ast.Instruction, info: _AgentInfo, label: str) -> None:
        if info.modality not in catalog.STYLED:
            self.error(
                "E603",
                f"{label} takes no spatial instructions",
                ins.span,
                "spatial instructions (pass, circle) apply to uav, arm and gripper agents",
            )
            return
        if info.styles + len(ins.styles) > catalog.MAX_STYLES:
            if info.styles <= catalog.MAX_STYLES:
                self.error(
                    "E308",
                    f"{label} has more than {catalog.MAX_STYLES} spatial instructions: each "
                    "adds segments and binaries to the model and is checked against the others",
                    ins.span,
                    f"give one agent at most {catalog.MAX_STYLES}",
                )
            info.styles = catalog.MAX_STYLES + 1
            return
        info.styles += len(ins.styles)
        seq = []
        for st in ins.styles:
            style = self.check_style(st, label)
            if style is None:
                return
            seq.append((style, st.span))
        if info.modality in ("arm", "gripper") and not self.check_chain_styles(seq, label):
            return
        info.instructions.append(seq)
        self.check_style_conflicts(info, label)

    def check_chain_styles(self, seq: list[tuple[ir.Style, Span]], label: str) -> bool:
        """An arm's chain is one configuration, not a motion: it can lie on a side of an
        obstacle, but it cannot circle, repeat a pass or do things in order."""
        ok = True
        if len(seq) > 1:
            self.error(
                "E605",
                f"{label}: `then` orders a motion, and an arm's chain is one configuration",
                seq[0][1].cover(seq[-1][1]),
                "write each `pass SIDE of NAME` on its own",
            )
            ok = False
        for style, span in seq:
            if style.kind == "circle":
                self.error(
                    "E605",
                    f"{label}: an arm's chain cannot circle `{style.obstacle}`",
                    span,
                    "circle applies to uav agents; an arm can `pass SIDE of NAME`",
                )
                ok = False
            elif style.times != 1:
                self.error(
                    "E605",
                    f"{label}: an arm's chain passes `{style.obstacle}` once, not {style.times} times",
                    span,
                    "drop `times`",
                )
                ok = False
        return ok

    def check_style(self, st: ast.Style, label: str) -> ir.Style | None:
        name = st.obstacle.text
        if name in self.bad_names:
            return None  # its E208 is reported where it is declared
        d = self.decls.get(name)
        if d is None or d.kind != "obstacle":
            msg = (
                f"unknown obstacle `{name}`"
                if d is None
                else f"`{name}` is {_article(d.kind)} {d.kind}, not an obstacle"
            )
            self.error(
                "E601",
                f"{label}: {msg}",
                st.obstacle.span,
                _did_you_mean(name, self.names_of("obstacle"), "obstacles"),
            )
            return None
        times = 1
        if st.times is not None:
            t = self.number(st.times, "`times`")
            if t is None:
                return None
            if t != int(t) or t < 1:
                self.error(
                    "E303",
                    f"`times` must be a positive integer, got {t:g}",
                    st.times.span,
                    "write e.g. `times 2`",
                )
                return None
            if t > catalog.TIMES_LIMIT:
                self.error(
                    "E306",
                    f"`times` is {t:g}, over the largest value {catalog.TIMES_LIMIT}: "
                    f"{catalog.TIMES_WHY}",
                    st.times.span,
                    f"use at most `times {catalog.TIMES_LIMIT}`",
                )
                return None
            times = int(t)
        if isinstance(st, ast.PassStyle):
            side = st.side.text
            allowed = catalog.SIDES_2D if self.dim == 2 else catalog.SIDES_3D
            if side not in allowed:
                self.error(
                    "E603",
                    f"`{side}` needs a 3D workspace",
                    st.side.span,
                    "in 2D pass an obstacle on its left, right, above or below",
                )
                return None
            return ir.Style(kind="pass", obstacle=name, side=ir.Side(side), times=times)
        direction = st.direction.text if st.direction is not None else None
        return ir.Style(kind="circle", obstacle=name, times=times, direction=direction)

    def check_style_conflicts(self, info: _AgentInfo, label: str) -> None:
        """Only the newest instruction is compared with the earlier ones, so each clash is reported once."""
        *earlier, newest = info.instructions
        seen: dict[tuple, tuple[ir.Style, Span]] = {}
        for seq in earlier:
            for style, span in seq:
                seen.setdefault(_style_key(style), (style, span))
        in_chain: set[tuple] = set()
        for style, span in newest:
            key = _style_key(style)
            if key in seen:
                old, old_span = seen[key]
                if old.times != style.times:
                    self.error(
                        "E602",
                        f"{label}: `{_style_text(style)}` contradicts `{_style_text(old)}` at line {old_span.line}",
                        span,
                        "an instruction fixes how many times it happens; keep one count",
                    )
                else:
                    self.warn(
                        "W801",
                        f"{label}: `{_style_text(style)}` is given twice",
                        span,
                        "remove the repetition",
                    )
            if style.kind == "circle" and style.direction is not None:
                other = ("circle", style.obstacle, None, "ccw" if style.direction == "cw" else "cw")
                if other in seen or other in in_chain:
                    self.error(
                        "E602",
                        f"{label}: circling `{style.obstacle}` both clockwise and counter-clockwise",
                        span,
                        "keep one direction, or drop it to let the planner choose",
                    )
            in_chain.add(key)
        self.check_order(info, label)

    def check_order(self, info: _AgentInfo, label: str) -> None:
        edges: dict[tuple, set[tuple]] = defaultdict(set)
        last_span = None
        for seq in info.instructions:
            keys = [_style_key(s) for s, _ in seq]
            for a, b in itertools.pairwise(keys):
                edges[a].add(b)
            if seq:
                last_span = seq[-1][1]
        # A cycle in "happens before" cannot be met.
        color: dict[tuple, int] = {}

        def visit(u) -> bool:
            color[u] = 1
            for v in edges[u]:
                if color.get(v) == 1 or (color.get(v) is None and visit(v)):
                    return True
            color[u] = 2
            return False

        if any(color.get(u) is None and visit(u) for u in list(edges)):
            newest = info.instructions[-1]
            self.error(
                "E604",
                f"{label}: the order of instructions is contradictory (`then` makes a cycle)",
                newest[0][1].cover(newest[-1][1]) if newest else last_span,
                "each instruction can come before the others only one way round; to pass twice write `times 2`",
            )
            info.instructions.pop()

    # distances -----------------------------------------------------------------------------------
    def operand(self, o: ast.Operand, what: str):
        if isinstance(o, ast.Vec):
            p = self.vector(o, what)
            return None if p is None else ("vec", p, list(p))
        r = self.resolve_ref(o, what)
        if r is None:
            return None
        ref = self.ir_ref(o)
        return None if ref is None else ("ref", r[0], ref)

    def check_distance(self, d: ast.Distance) -> ir.DistanceBound | None:
        a, b = self.operand(d.a, "a distance bound"), self.operand(d.b, "a distance bound")
        bound = self.coordinate(d.bound, "the distance bound")
        if a is None or b is None or bound is None:
            return None
        if bound < 0:
            self.error(
                "E504",
                f"a distance cannot be bounded by {bound:g}",
                d.bound.span,
                "distances are non-negative: use a positive bound",
            )
            return None
        va = a[1] if a[0] == "vec" else self.fixed_value(a[1])
        vb = b[1] if b[0] == "vec" else self.fixed_value(b[1])
        same = a[0] == b[0] == "ref" and self.uf.find(a[1]) == self.uf.find(b[1])
        if same or (va is not None and vb is not None):
            dist = 0.0 if same else math.dist(va, vb)
            holds = dist <= bound + 1e-9 if d.cmp == "<=" else dist >= bound - 1e-9
            if not holds:
                self.error(
                    "E504",
                    "this distance bound can never hold: "
                    + (
                        "its ends are coupled to one point"
                        if same
                        else f"both ends are fixed {dist:.4g} apart"
                    ),
                    d.span,
                    f"change the bound (the distance is {dist:.4g}) or free one end",
                )
        return ir.DistanceBound(a=a[2], b=b[2], sense=d.cmp, bound=bound)

    # objective -----------------------------------------------------------------------------------
    def check_objective(self, found: list[ast.Objective]) -> ir.Objective | None:
        if not found:
            return None
        for extra in found[1:]:
            self.error(
                "E305",
                "the mission has two objectives",
                extra.span,
                f"combine them into one weighted sum (the first is at line {found[0].span.line}), e.g. `minimize smoothness(a) + 0.5 * length(b)`",
            )
        obj = found[0]
        if obj.sense == "satisfy":
            return ir.Objective(sense="satisfy")
        terms = []
        seen_terms: set[tuple[str, str]] = set()
        for t in obj.terms:
            m = t.measure.text
            if m not in catalog.MEASURES:
                self.error(
                    "E701",
                    f"unknown objective measure `{m}`",
                    t.measure.span,
                    _did_you_mean(m, catalog.MEASURES, "measures"),
                )
                continue
            modalities, natural, _ = catalog.MEASURES[m]
            weight = 1.0 if t.weight is None else self.number(t.weight, "a weight")
            if weight is None:
                continue
            if abs(weight) > catalog.MAX_WEIGHT:
                self.error(
                    "E306",
                    f"the weight {weight:g} is over the largest {catalog.MAX_WEIGHT:g}: it would "
                    "drown the other terms below the solver's relative tolerance",
                    t.weight.span,
                    f"scale the weights so that each is at most {catalog.MAX_WEIGHT:g}",
                )
                continue
            weight *= t.sign
            if weight == 0:
                self.error("E704", f"`{m}` has weight 0", t.span, "remove the term instead")
                continue
            direction = (
                obj.sense if weight > 0 else ("maximize" if obj.sense == "minimize" else "minimize")
            )
            if direction != natural:
                fix = "maximize" if natural == "maximize" else "minimize"
                self.error(
                    "E703",
                    f"this objective would {direction} `{m}`, a measure to {natural}",
                    t.span,
                    f"write `{fix} {m}(...)`, or subtract the term from an objective that goes the other way",
                )
            agents = []
            for a in t.agents:
                d = self.decls.get(a.text)
                if d is None:
                    self.error(
                        "E201",
                        f"unknown agent `{a.text}` in the objective",
                        a.span,
                        _did_you_mean(a.text, self.names_of("agent"), "agents"),
                    )
                    continue
                if d.kind != "agent":
                    self.error(
                        "E207",
                        f"`{a.text}` is {_article(d.kind)} {d.kind}, not an agent",
                        a.span,
                        _did_you_mean(
                            a.text, self.names_of("agent"), "an objective measures agents"
                        ),
                    )
                    continue
                modality = d.node.modality.text
                if modality not in modalities:
                    fits = [k for k, v in catalog.MEASURES.items() if modality in v[0]]
                    self.error(
                        "E702",
                        f"`{m}` does not apply to {modality} `{a.text}`",
                        a.span,
                        f"`{m}` measures {' and '.join(sorted(modalities))} agents; "
                        + (
                            f"for {_article(modality)} {modality} use {', '.join(f'`{k}`' for k in fits)}"
                            if fits
                            else f"{_article(modality)} {modality} has no measure of its own: leave it out of the objective"
                        ),
                    )
                    continue
                if a.text in self.bad_names:
                    continue  # its E208 is reported where it is declared
                key = (m, a.text)
                if key in seen_terms:
                    self.warn(
                        "W803",
                        f"`{m}({a.text})` appears twice in the objective",
                        a.span,
                        "write it once with the summed weight",
                    )
                seen_terms.add(key)
                agents.append(a.text)
            if agents:
                terms.append(ir.Term(weight=weight, measure=ir.Measure(m), agents=agents))
        # no terms left: each one that was dropped has its error
        return ir.Objective(sense=obj.sense, terms=terms) if terms else None

    # settings ------------------------------------------------------------------------------------
    def check_settings(self, blocks: list[ast.SettingsBlock]) -> dict:
        out: dict = {}
        seen: dict[str, ast.SettingsBlock] = {}
        for blk in blocks:
            if blk.kind in seen:
                self.error(
                    "E305",
                    f"`{blk.kind}` is given twice (first at line {seen[blk.kind].span.line})",
                    blk.span,
                    "merge the two blocks into one",
                )
                continue
            seen[blk.kind] = blk
            specs = {s.key: s for s in catalog.SETTINGS_PARAMS[blk.kind]}
            values: dict = {}
            spans: dict = {}
            for p in blk.params:
                spec = specs.get(p.key.text)
                if spec is None:
                    self.error(
                        "E203",
                        f"`{blk.kind}` takes no setting `{p.key.text}`",
                        p.key.span,
                        _did_you_mean(p.key.text, specs, f"{blk.kind} takes"),
                    )
                    continue
                if p.key.text in spans:
                    self.error(
                        "E204",
                        f"`{p.key.text}` is set twice (first at line {spans[p.key.text].line})",
                        p.span,
                        "keep one",
                    )
                    continue
                spans[p.key.text] = p.span
                self.setting_spans[(blk.kind, p.key.text)] = p.value.span
                v = self.param_value(spec, p, f"`{blk.kind}`", agent=None)
                if v is not None:
                    values[spec.ir_field] = v
            model = ir.Discretization if blk.kind == "discretize" else ir.SolveSettings
            out[blk.kind] = model(**values)
        return out

    def check_unused_points(self) -> None:
        for name, _pos in self.points.items():
            if name not in self.referenced:
                d = self.decls[name]
                self.warn(
                    "W802",
                    f"point `{name}` is declared but nothing uses it",
                    d.span,
                    f"couple something to it (e.g. `AGENT.goal = {name}`) or remove it",
                )

    # IR ------------------------------------------------------------------------------------------
    def agent_ir(self, info: _AgentInfo):
        values = dict(info.values)
        if info.modality in catalog.STYLED:
            values["instructions"] = [
                ir.Instruction(sequence=[s for s, _ in seq]) for seq in info.instructions
            ]
        model = {
            "uav": ir.UavAgent,
            "arm": ir.ArmAgent,
            "biped": ir.BipedAgent,
            "fingers": ir.FingersAgent,
            "gripper": ir.GripperAgent,
        }[info.modality]
        return model(name=info.decl.name.text, **values)


_EXAMPLE = {
    Kind.POINT: "(0.5, -1.0)",
    Kind.INT: "12",
    Kind.FLOAT: "0.5",
    Kind.FLOATS: "[0.8, 0.6, 0.4]",
    Kind.OBJECT: "cup",
    Kind.WORD: "...",
}


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def _style_key(s: ir.Style) -> tuple:
    return (s.kind, s.obstacle, s.side.value if s.side else None, s.direction)


def _style_text(s: ir.Style) -> str:
    times = f" times {s.times}" if s.times != 1 else ""
    if s.kind == "pass":
        return f"pass {s.side.value}{of_word(s.side.value)} {s.obstacle}{times}"
    return f"circle {s.obstacle}{times}" + (f" {s.direction}" if s.direction else "")


def check(mission: ast.Mission) -> tuple[ir.Mission | None, list[Diagnostic]]:
    """Check a parsed mission. Returns the IR (None if there were errors) and every diagnostic."""
    checker = Checker(mission)
    result = checker.run()
    diags = sorted(checker.diags, key=lambda d: (d.span.start if d.span else -1, d.code))
    return result, diags

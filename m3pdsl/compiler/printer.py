"""IR to mission text: build the AST the IR came from (without spans) and print it canonically."""

from __future__ import annotations

from m3pdsl.compiler import catalog
from m3pdsl.grammar import ast
from m3pdsl.grammar.printer import format_mission
from m3pdsl.ir import models as ir


def _id(text: str) -> ast.Ident:
    return ast.Ident(text)


def _num(x: float) -> ast.Num:
    return ast.Num(float(x))


def _vec(v) -> ast.Vec:
    return ast.Vec(tuple(_num(x) for x in v))


def _ref(r: ir.Ref) -> ast.Ref:
    return ast.Ref(_id(r.name), _id(r.quantity) if r.quantity else None)


def _operand(v) -> ast.Operand:
    return _ref(v) if isinstance(v, ir.Ref) else _vec(v)


def _shape(s) -> ast.Shape:
    if isinstance(s, ir.Box):
        return ast.Box(_vec(s.lower), _vec(s.upper))
    return ast.Polygon(tuple(_vec(v) for v in s.vertices))


def _value(kind: catalog.Kind, v) -> ast.Value:
    if kind is catalog.Kind.POINT:
        return _operand(v)
    if kind in (catalog.Kind.INT, catalog.Kind.FLOAT) and not isinstance(v, str):
        return _num(v)  # a string is a number setting's word (`time_limit none`)
    if kind is catalog.Kind.FLOATS:
        return ast.ListVal(tuple(_num(x) for x in v))
    return ast.Ref(_id(str(v)))


def _params(specs, model) -> list[ast.Param]:
    out = []
    for spec in specs:
        v = getattr(model, spec.ir_field, None)
        if v is not None:
            out.append(ast.Param(_id(spec.key), _value(spec.kind, v)))
    return out


def _style(s: ir.Style) -> ast.Style:
    times = _num(s.times) if s.times != 1 else None
    if s.kind == "pass":
        return ast.PassStyle(_id(s.side.value), _id(s.obstacle), times)
    return ast.CircleStyle(_id(s.obstacle), times, _id(s.direction) if s.direction else None)


def _agent(a) -> ast.AgentDecl:
    items: list[ast.Item] = _params(catalog.MODALITY_PARAMS[a.modality], a)
    for ins in getattr(a, "instructions", []):
        items.append(ast.Instruction(tuple(_style(s) for s in ins.sequence)))
    return ast.AgentDecl(_id(a.name), _id(a.modality), tuple(items))


def _objective(o: ir.Objective) -> ast.Objective:
    if not o.terms:
        return ast.Objective("satisfy", ())  # nothing to minimize: any plan will do
    terms = []
    for i, t in enumerate(o.terms):
        w = t.weight
        sign = 1
        if i > 0 and w < 0:
            sign, w = -1, -w
        weight = None if w == 1 else _num(w)
        terms.append(ast.Term(sign, weight, _id(t.measure.value), tuple(_id(n) for n in t.agents)))
    return ast.Objective(o.sense, tuple(terms))


def mission_to_ast(m: ir.Mission) -> tuple[ast.Mission, list[bool]]:
    """The AST of an IR mission in canonical statement order, with paragraph breaks."""
    groups: list[list[ast.Statement]] = [
        [
            ast.Workspace(
                tuple(
                    ast.Interval(_num(a), _num(b))
                    for a, b in zip(m.workspace.lower, m.workspace.upper, strict=True)
                )
            )
        ],
        [ast.ObstacleDecl(_id(o.name), _shape(o.shape)) for o in m.obstacles]
        + [ast.ObjectDecl(_id(o.name), _shape(o.shape)) for o in m.objects],
        [
            ast.PointDecl(_id(p.name), _vec(p.position) if p.position is not None else None)
            for p in m.points
        ],
        *[[_agent(a)] for a in m.agents],
        [ast.Coupling(_ref(c.lhs), _operand(c.rhs)) for c in m.couplings]
        + [ast.Distance(_operand(d.a), _operand(d.b), d.sense, _num(d.bound)) for d in m.distances],
        [_objective(m.objective)] if m.objective is not None else [],
        [
            ast.SettingsBlock(kind, tuple(_params(catalog.SETTINGS_PARAMS[kind], block)))
            for kind, block in (("discretize", m.discretization), ("solve", m.solve))
            if block is not None
        ],
    ]
    statements: list[ast.Statement] = []
    breaks: list[bool] = []
    for g in groups:
        for i, s in enumerate(g):
            breaks.append(i == 0 and bool(statements))
            statements.append(s)
    return ast.Mission(tuple(statements)), breaks


def mission_to_text(m: ir.Mission) -> str:
    """Canonical mission text for an IR mission; parsing it gives the same IR."""
    tree, breaks = mission_to_ast(m)
    return format_mission(tree, breaks)

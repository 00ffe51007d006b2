"""Checker regressions: each case is a mission and the exact set of diagnostic codes it must give.

These came from reading the checker's output as a user would; the invalid corpus covers the
one-mistake missions, these cover interactions (couplings through shared points, follow-on errors).
"""

from __future__ import annotations

import pytest

from m3pdsl.compiler import run_front_end

W = "workspace [-3, 3] x [-3, 3]\n"
CUP = "object cup = polygon [(1, 1), (2, 1), (1.5, 2)]\n"
HAND = "agent hand : fingers { object cup count 2 friction 0.5 }\n"

CASES = {
    "bad workspace does not crash": (
        "workspace [3, -3] x [-3, 3]\nagent d : uav { start (-2, -2) goal (2, 2) }",
        {"E401"},
    ),
    "no workspace": ("agent d : uav { start (-2, -2) goal (2, 2) }", {"E305"}),
    "4D workspace": (
        "workspace [0, 1] x [0, 1] x [0, 1] x [0, 1]\nagent d : uav { start (0.1, 0.1) goal (0.9, 0.9) }",
        {"E302"},
    ),
    "goal coupled to coordinates": (W + "agent d : uav { start (-2, -2) }\nd.goal = (1, 1)", set()),
    "rejected coupling gives no E503": (
        W + CUP + HAND + "agent d : uav { start (-2, -2) }\nd.goal = hand.contact",
        {"E501"},
    ),
    "contact reaches a uav through a point": (
        W
        + CUP
        + HAND
        + "point p free\nagent d : uav { start (-2.5, -2.5) goal p }\nhand.contact = p",
        {"E501"},
    ),
    "contact to an arm target through a point": (
        W
        + CUP
        + HAND
        + "point p free\nagent arm : arm { links [1, 1, 1] base (0, 0) target p }\nhand.contact = p",
        set(),
    ),
    "two contacts coupled": (
        W
        + CUP
        + HAND
        + "agent hand2 : fingers { object cup count 2 friction 0.5 }\nhand.contact = hand2.contact",
        {"E501"},
    ),
    "objective names an obstacle": (
        W
        + "obstacle pole = box (0, 0) .. (1, 1)\nagent d : uav { start (-2, -2) goal (2, 2) }\nminimize smoothness(pole)",
        {"E207"},
    ),
    "arm has no measure": (
        W + "agent arm : arm { links [1, 1] base (0, 0) target (1, 1) }\nminimize smoothness(arm)",
        {"E702"},
    ),
    "biped in 3D reports once": (
        "workspace [-3, 3] x [-3, 3] x [0, 1]\nagent w : biped { left (-3, -3) right (-2, -3) goal (1, 1) }",
        {"E302"},
    ),
    "refixing a fixed point": (
        W + "point meet = (0, 2)\nagent d : uav { start (-2, -2) goal meet }\nmeet = (1, 1)",
        {"E502"},
    ),
    "distance between coupled ends": (
        W + "point p free\nagent d : uav { start (-2, -2) goal p }\ndistance(d.goal, p) >= 1",
        {"E504"},
    ),
    "bad quantity on a point still uses it": (
        W + "point meet free\nagent d : uav { start (-2, -2) goal meet.x }",
        {"E206"},
    ),
    "cw then ccw in one chain": (
        W
        + "obstacle pole = box (0, 0) .. (1, 1)\nagent d : uav { start (-2, -2) goal (2, 2) circle pole cw then circle pole ccw }",
        {"E602"},
    ),
    "repeated objective term": (
        W + "agent d : uav { start (-2, -2) goal (2, 2) }\nminimize smoothness(d) + smoothness(d)",
        {"W803"},
    ),
    "over-determined through two points": (
        W
        + "point a = (0, 0)\npoint b = (1, 1)\nagent d : uav { start a goal (2, 2) }\nd.start = b",
        {"E502"},
    ),
    "target on an obstacle boundary": (
        W
        + "obstacle top = box (-0.1, -0.2) .. (0.7, 0.7)\nagent arm : arm { links [1, 1] base (-0.5, -1) target (0.7, 0.3) }",
        {"E406"},
    ),
    "arm reach via a contact": (
        W
        + CUP
        + HAND
        + "agent arm : arm { links [0.5, 0.5] base (-2, -2) }\narm.target = hand.contact",
        {"E407"},
    ),
}


@pytest.mark.parametrize(("source", "codes"), list(CASES.values()), ids=list(CASES))
def test_codes(source, codes):
    res = run_front_end(source)
    assert {d.code for d in res.diagnostics} == codes, [
        (d.code, d.message) for d in res.diagnostics
    ]
    assert res.ok == (not any(c.startswith("E") for c in codes))


SYNTAX = {
    "second item pass without side": (
        W + "agent a : uav { start (0, 0) pass lower }",
        "`pass` needs a side",
    ),
    "colon after key": (W + "agent a : uav { goal (1, 1) start: (0, 0) }", "without `:` or `=`"),
    "negative first term": (W + "minimize -robustness(hand)", "cannot start with `-`"),
    "comma between terms": (W + "minimize smoothness(a), smoothness(b)", "joined by `+` or `-`"),
    "clockwise": (
        W + "agent a : uav { start (-2, -2)\n circle pole clockwise\n goal (2, 2) }",
        "`cw` or `ccw`",
    ),
    "weight without star": (W + "minimize 0.5 smoothness(drone)", "a weight needs `*`"),
    "unclosed block after items": (
        W + "agent a : uav { start (0, 0) goal (1, 1)\n",
        "block is not closed",
    ),
    "unicode times sign": ("workspace [-3, 3] × [-3, 3]", "expected `x`"),
}


@pytest.mark.parametrize(("source", "text"), list(SYNTAX.values()), ids=list(SYNTAX))
def test_syntax_messages(source, text):
    res = run_front_end(source)
    assert len(res.diagnostics) == 1
    d = res.diagnostics[0]
    assert d.code.startswith("E1")
    assert text in d.message + " " + (d.hint or "")

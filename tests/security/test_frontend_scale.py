"""The front end's cost grows with its input, not with its square: comment lines (each comment used
to count the newlines from the start of the source), and diagnostics on one long line (each used
to render the whole line: one line with 26,000 errors took 6 GB).

Timings are compared side by side within one run (a ratio), never against a wall-clock budget;
`benchmarks/fuzz.py --scale` prints the same table.
"""

from __future__ import annotations

import time

from m3pdsl.compiler import run_front_end
from m3pdsl.diagnostics import LINE_WINDOW, MAX_RENDERED, render_all, to_json_obj

MISSION = "workspace [0, 1] x [0, 1]\nagent d : uav { start (0, 0) goal (1, 1) }\n"


def commented(lines: int) -> str:
    return "# c\n" * lines + MISSION


def front_end_seconds(source: str, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        res = run_front_end(source)
        best = min(best, time.perf_counter() - t)
    assert res.ok and len(res.tree.comments) == source.count("#")
    return best


def test_front_end_is_linear_in_comment_lines():
    run_front_end(MISSION)  # the parser is built once, outside the timing
    small = front_end_seconds(commented(10_000), repeats=5)
    large = front_end_seconds(commented(100_000), repeats=2)
    # linear: about 10; quadratic (each comment counting lines from the start) was about 75
    assert large / small < 30, (small, large)


def test_comments_keep_their_positions():
    source = "workspace [0, 1] x [0, 1]  # first\n\n  # third\n" + MISSION
    comments = run_front_end(source).tree.comments
    assert [(c.line, c.column) for c in comments] == [(1, 28), (3, 3)]


def _one_line_of_errors(n: int) -> str:
    """One line declaring the same obstacle `n` times: n - 1 errors, each on that line."""
    return (
        "workspace [0, 100] x [0, 100] "
        + "obstacle a = box (1, 1) .. (2, 2) " * n
        + "agent d : uav { start (0, 0) goal (9, 9) }"
    )


def test_many_errors_on_one_long_line_render_in_bounded_size():
    source = _one_line_of_errors(999)
    res = run_front_end(source)
    assert sum(d.code == "E202" for d in res.diagnostics) == 998
    shown = render_all(res.diagnostics, source)
    # each diagnostic shows a window of the line, and only the first MAX_RENDERED are shown
    assert len(shown) < MAX_RENDERED * (2 * LINE_WINDOW + 400), len(shown)
    assert "... and 898 more (898 errors) not shown" in shown
    for d in res.diagnostics:
        assert len(to_json_obj(d, source)["source_line"]) <= LINE_WINDOW + 6


def test_rendering_grows_with_what_it_shows_not_with_the_line():
    short, long = _one_line_of_errors(100), _one_line_of_errors(900)
    sizes = [len(render_all(run_front_end(s).diagnostics, s)) for s in (short, long)]
    assert sizes[1] < 1.2 * sizes[0], sizes

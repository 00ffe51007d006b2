"""A route through the safe regions that meets a UAV's spatial instructions: the segment count
the lowering gives the UAV, and a region assignment the solver can start from.

The MIP decides the region of every Bezier segment; its style rows (`primitives.uav.add_ray_pass`,
`add_pass`, `add_circle`, `add_order`) only look at which region follows which. So a sequence of
regions, in which each region shares a point with the next, can be searched for directly: a
breadth-first search over (region, progress of every instruction). The shortest such sequence is
the fewest segments any trajectory can use, one segment per region visit, and a good default where
a fixed count per instruction is too few (two circles in a row need more segments than one circle
twice, since the route has to wrap two rings of small pieces). The search is a heuristic for the
solver, never a proof: the MIP and the verifier still decide. It follows the MIP's rows, so every
route it returns meets them.

Progress of a style counts the moves the MIP counts: a 2D `pass` the crossings of its ray (either
way), a 3D `pass` the entries into its side box from each end box and the exits to each, a
`circle` the net quarter turns around the obstacle's centre (counter-clockwise positive: from
quadrant q to q+1 is +1). Every style of every instruction counts every move (one move may count
for several). An instruction `a then b then c` is in one phase at a time: it moves on from a to b
once a is complete (as soon as it can: that only widens what may follow), and while it is in a,
b and c must not yet be complete in the verifier's sense (`may_be_done`: a circle at 4 `times` -
1 quarter turns may already have swept its angle).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

MAX_STATES = 200_000  # give up (no route) beyond this many search states
FORBIDDEN = object()  # what `event` returns for a move the MIP's rows forbid


@dataclass(frozen=True)
class CircleStyle:
    quadrant: np.ndarray  # quadrant (0..3) of every region around the obstacle's centre
    times: int
    direction: str | None  # "ccw", "cw" or None (either)

    def initial(self):
        return 0

    def event(self, r: int, s: int):
        """The quarter turn of a move from region r to s (+1 or -1), None within a quadrant, or
        FORBIDDEN for a jump to the opposite quadrant (which `add_circle_crossings` forbids)."""
        d = int(self.quadrant[s] - self.quadrant[r]) % 4
        return (None, 1, FORBIDDEN, -1)[d]

    def step(self, state, turn):
        u = state + turn
        return u if abs(u) <= 4 * self.times + 4 else None

    def _reached(self, state, need: int) -> bool:
        if self.direction == "ccw":
            return state >= need
        if self.direction == "cw":
            return state <= -need
        return abs(state) >= need

    def done(self, state) -> bool:
        return self._reached(state, 4 * self.times)

    def may_be_done(self, state) -> bool:
        return self._reached(state, 4 * self.times - 1)


@dataclass(frozen=True)
class RayStyle:
    """A 2D `pass`: the regions touching its ray from either side of the ray's line."""

    below: frozenset[int]
    above: frozenset[int]
    times: int

    def initial(self):
        return 0

    def event(self, r: int, s: int):
        if (r in self.below and s in self.above) or (r in self.above and s in self.below):
            return 1
        return None

    def step(self, state, _):
        return min(state + 1, self.times)  # crossings beyond `times` do no harm

    def done(self, state) -> bool:
        return state >= self.times

    may_be_done = done


@dataclass(frozen=True)
class PassStyle:
    """A 3D `pass`: the side box's region pieces and each end box's."""

    main: frozenset[int]
    ends: tuple[frozenset[int], frozenset[int]]
    times: int

    def initial(self):
        return (0, 0, 0, 0)  # entries from end 0, from end 1, exits to end 0, to end 1

    def event(self, r: int, s: int):
        """Which count a move from region r to s adds to (an index into the state), or None."""
        e0, e1 = self.ends
        if s in self.main and r not in self.main:
            return 0 if r in e0 else 1 if r in e1 else None
        if r in self.main and s not in self.main:
            return 2 if s in e0 else 3 if s in e1 else None
        return None

    def step(self, state, k):
        counts = list(state)
        counts[k] += 1
        i0, i1, o0, o1 = counts
        if i0 + i1 > self.times or o0 + o1 > self.times:
            return None
        if not 0 <= (i0 + i1) - (o0 + o1) <= 1 or o1 > i0 or o0 > i1:
            return None  # `add_pass`'s prefix rows: alternate, each exit through the other end
        return tuple(counts)

    def done(self, state) -> bool:
        i0, i1, o0, o1 = state
        return i0 + i1 == self.times and o0 + o1 == self.times and i0 == o1 and i1 == o0

    def may_be_done(self, state) -> bool:
        return state[0] + state[1] >= self.times


Style = CircleStyle | RayStyle | PassStyle


def shortest_route(
    touch: np.ndarray,
    starts: Sequence[int],
    goals: Sequence[int],
    instructions: Sequence[Sequence[Style]],
) -> list[int] | None:
    """The shortest sequence of regions from a region in `starts` to one in `goals`, each
    touching the next (`touch`, from `geometry.regions.adjacency`), along which every instruction
    (a sequence of styles, done in order) is met; None when there is none within `MAX_STATES`."""
    n = touch.shape[0]
    neighbours = [np.flatnonzero(touch[r] & (np.arange(n) != r)).tolist() for r in range(n)]
    goal_set = set(goals)
    init = tuple((0, tuple(st.initial() for st in seq)) for seq in instructions)

    def advance(phase: int, states, seq) -> int:
        while phase < len(seq) - 1 and seq[phase].done(states[phase]):
            phase += 1
        return phase

    def finished(progress) -> bool:
        for (phase, states), seq in zip(progress, instructions, strict=True):
            if advance(phase, states, seq) != len(seq) - 1:
                return False
            if not all(st.done(x) for st, x in zip(seq, states, strict=True)):
                return False
        return True

    def move(progress, r: int, s: int):
        out = []
        for (phase, states), seq in zip(progress, instructions, strict=True):
            phase = advance(phase, states, seq)
            new = []
            for style, state in zip(seq, states, strict=True):
                ev = style.event(r, s)
                if ev is FORBIDDEN:
                    return None
                if ev is not None:
                    state = style.step(state, ev)
                    if state is None:
                        return None
                new.append(state)
            if any(seq[k].may_be_done(new[k]) for k in range(phase + 1, len(seq))):
                return None
            out.append((phase, tuple(new)))
        return tuple(out)

    parent: dict = {}
    queue: deque = deque()
    for r in starts:
        key = (r, init)
        if key not in parent:
            parent[key] = None
            queue.append(key)
    while queue:
        key = queue.popleft()
        r, progress = key
        if r in goal_set and finished(progress):
            route = []
            while key is not None:
                route.append(key[0])
                key = parent[key]
            return route[::-1]
        for s in neighbours[r]:
            nxt = move(progress, r, s)
            if nxt is None:
                continue
            k2 = (s, nxt)
            if k2 in parent:
                continue
            parent[k2] = key
            if len(parent) > MAX_STATES:
                return None
            queue.append(k2)
    return None


def spread(route: Sequence[int], segments: int) -> np.ndarray:
    """The route stretched over `segments` segments (segments >= len(route)): each visit keeps
    at least one segment, the spare ones go to the visits in turn. Returns the region of each
    segment."""
    L = len(route)
    if segments < L:
        raise ValueError(f"{segments} segments cannot follow a route of {L} regions")
    reps = np.full(L, segments // L)
    reps[: segments % L] += 1
    return np.repeat(np.asarray(route, np.int64), reps)

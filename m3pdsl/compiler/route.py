"""A route through the safe regions that meets a UAV's spatial instructions: the segment count
the lowering gives the UAV, and a region assignment the solver can start from.

The MIP decides the region of every Bezier segment; its style rows (`primitives.uav.add_pass`,
`add_circle`, `add_order`) only look at which region follows which. So a sequence of regions, in
which each region shares a point with the next, can be searched for directly: a breadth-first
search over (region, progress of every instruction). The shortest such sequence is the fewest
segments any trajectory can use, one segment per region visit, and a good default where a fixed
count per instruction is too few (two circles in a row need more segments than one circle twice,
since the route has to wrap two rings of small pieces). The search is a heuristic for the
solver, never a proof: the MIP and the verifier still decide. It is deliberately stricter than
the MIP about order (no event of a style outside its turn), so every route it returns meets the
MIP's style rows.

Progress of a `circle` is the net number of quarter turns around the obstacle's centre
(counter-clockwise positive): crossing from quadrant q to q+1 is +1. Every ray is crossed
net `times` times exactly when that number reaches 4 * `times`. Progress of a `pass` is the
count of entries into the side box from each end box and exits to each, which the MIP bounds
the same way (`times` entries, `times` exits, each entry leaving through the other end).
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
        FORBIDDEN for a jump to the opposite quadrant (which `add_circle` forbids)."""
        d = int(self.quadrant[s] - self.quadrant[r]) % 4
        return (None, 1, FORBIDDEN, -1)[d]

    def step(self, state, turn):
        u = state + turn
        return u if abs(u) <= 4 * self.times + 4 else None

    def done(self, state) -> bool:
        need = 4 * self.times
        if self.direction == "ccw":
            return state >= need
        if self.direction == "cw":
            return state <= -need
        return abs(state) >= need


@dataclass(frozen=True)
class PassStyle:
    main: frozenset[int]  # the side box's region pieces
    ends: tuple[frozenset[int], frozenset[int]]  # each end box's pieces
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
        if counts[0] + counts[1] > self.times or counts[2] + counts[3] > self.times:
            return None
        return tuple(counts)

    def done(self, state) -> bool:
        i0, i1, o0, o1 = state
        return i0 + i1 == self.times and o0 + o1 == self.times and i0 == o1 and i1 == o0


Style = CircleStyle | PassStyle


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
    init = tuple((0, seq[0].initial()) for seq in instructions)

    def finished(progress) -> bool:
        return all(
            phase == len(seq) - 1 and seq[phase].done(state)
            for (phase, state), seq in zip(progress, instructions, strict=True)
        )

    def move(progress, r: int, s: int):
        out = []
        for (phase, state), seq in zip(progress, instructions, strict=True):
            hits = []
            for k, style in enumerate(seq):
                ev = style.event(r, s)
                if ev is FORBIDDEN:
                    return None
                if ev is not None:
                    hits.append((k, ev))
            if not hits:
                out.append((phase, state))
                continue
            if len(hits) > 1:
                return None  # one move may not count for two styles
            k, arg = hits[0]
            if k == phase:
                state = seq[k].step(state, arg)
            elif k == phase + 1 and seq[phase].done(state):
                phase, state = k, seq[k].step(seq[k].initial(), arg)
            else:
                return None
            if state is None:
                return None
            out.append((phase, state))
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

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

import itertools
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

MAX_STATES = 200_000  # give up (no route) beyond this many search states
_DONE = object()  # a route complete to the goal, in the search queue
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


class _Search:
    """The moves of the product graph of (region, progress of every instruction)."""

    def __init__(self, touch, goals, instructions):
        n = touch.shape[0]
        self.neighbours = [
            np.flatnonzero(touch[r] & (np.arange(n) != r)).tolist() for r in range(n)
        ]
        self.goal_set = set(goals)
        self.instructions = instructions
        self.init = tuple((0, tuple(st.initial() for st in seq)) for seq in instructions)

    @staticmethod
    def _advance(phase: int, states, seq) -> int:
        while phase < len(seq) - 1 and seq[phase].done(states[phase]):
            phase += 1
        return phase

    def finished(self, progress) -> bool:
        for (phase, states), seq in zip(progress, self.instructions, strict=True):
            if self._advance(phase, states, seq) != len(seq) - 1:
                return False
            if not all(st.done(x) for st, x in zip(seq, states, strict=True)):
                return False
        return True

    def successors(self, key):
        """The states one allowed move from `key` = (region, progress) leads to, with each
        move's region."""
        r, progress = key
        for s in self.neighbours[r]:
            nxt = self.move(progress, r, s)
            if nxt is not None:
                yield s, (s, nxt)

    def move(self, progress, r: int, s: int):
        out = []
        for (phase, states), seq in zip(progress, self.instructions, strict=True):
            phase = self._advance(phase, states, seq)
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


def _walk_back(parent: dict, key) -> list[int]:
    route = []
    while key is not None:
        route.append(key[0])
        key = parent[key]
    return route[::-1]


@dataclass
class RouteGeometry:
    """Where a route's legs run, for a route by length rather than by region count: the UAV's
    start and goal (None where a coupling leaves them free) and a point shared by each pair of
    touching regions (`portal`), from which a route's length is measured start to portal to
    portal to goal."""

    regions: Sequence
    start: np.ndarray | None = None
    goal: np.ndarray | None = None

    def __post_init__(self):
        self._portals: dict[tuple[int, int], np.ndarray] = {}
        self._centres: dict[int, np.ndarray] = {}

    def centre(self, r: int) -> np.ndarray:
        if r not in self._centres:
            self._centres[r] = np.asarray(self.regions[r].chebyshev_center()[0], float)
        return self._centres[r]

    def portal(self, r: int, s: int) -> np.ndarray:
        key = (min(r, s), max(r, s))
        if key not in self._portals:
            from m3pdsl.geometry.regions import Region

            a, b = self.regions[key[0]], self.regions[key[1]]
            both = Region(np.vstack([a.A, b.A]), np.concatenate([a.b, b.b]), "portal")
            c, radius = both.chebyshev_center()
            if not np.all(np.isfinite(c)) or radius < -1e-6:
                c = 0.5 * (self.centre(r) + self.centre(s))
            self._portals[key] = c
        return self._portals[key]

    def legs(self, route: Sequence[int]) -> np.ndarray:
        """The length of each visit of `route`: from where it enters a region to where it
        leaves it (the start and goal at the ends, the region's centre where they are free)."""
        pts = [self.start if self.start is not None else self.centre(route[0])]
        pts += [self.portal(a, b) for a, b in itertools.pairwise(route)]
        pts.append(self.goal if self.goal is not None else self.centre(route[-1]))
        P = np.asarray(pts, float)
        return np.linalg.norm(np.diff(P, axis=0), axis=1)


def shortest_route(
    touch: np.ndarray,
    starts: Sequence[int],
    goals: Sequence[int],
    instructions: Sequence[Sequence[Style]],
    geometry: RouteGeometry | None = None,
) -> list[int] | None:
    """The shortest sequence of regions from a region in `starts` to one in `goals`, each
    touching the next (`touch`, from `geometry.regions.adjacency`), along which every instruction
    (a sequence of styles, done in order) is met; None when there is none within `MAX_STATES`.

    Shortest is the fewest regions without `geometry` (a breadth-first search), else the
    shortest polyline from the start through a portal of each move to the goal: a Dijkstra
    search whose label carries the point where its region was entered (label-setting, so the
    length of a move depends on the best way found into its state: a heuristic where a later
    entry point would have been shorter, exact in the number of states it settles)."""
    if geometry is None:
        return _fewest_regions(touch, starts, goals, instructions)
    import heapq

    search = _Search(touch, goals, instructions)
    parent: dict = {}
    where: dict = {}
    best: dict = {}
    heap: list = []
    tie = 0
    for r in dict.fromkeys(starts):
        key = (r, search.init)
        p = geometry.start if geometry.start is not None else geometry.centre(r)
        best[key] = 0.0
        parent[key] = None
        where[key] = p
        heap.append((0.0, tie, key))
        tie += 1
    heapq.heapify(heap)
    settled: set = set()
    while heap:
        d, _, key = heapq.heappop(heap)
        if key[0] is _DONE:
            return _walk_back(parent, key[1])
        if key in settled:
            continue
        settled.add(key)
        r, progress = key
        here = where[key]
        if r in search.goal_set and search.finished(progress):
            # the last leg, to the goal, before the route counts as found
            last = 0.0 if geometry.goal is None else float(np.linalg.norm(geometry.goal - here))
            heapq.heappush(heap, (d + last, tie, (_DONE, key)))
            tie += 1
        for s, k2 in search.successors(key):
            if k2 in settled:
                continue
            portal = geometry.portal(r, s)
            d2 = d + float(np.linalg.norm(portal - here)) + 1e-9
            if d2 < best.get(k2, np.inf):
                best[k2] = d2
                parent[k2] = key
                where[k2] = portal
                heapq.heappush(heap, (d2, tie, k2))
                tie += 1
                if len(best) > MAX_STATES:
                    return None
    return None


def _fewest_regions(touch, starts, goals, instructions) -> list[int] | None:
    search = _Search(touch, goals, instructions)
    parent: dict = {}
    queue: deque = deque()
    for r in starts:
        key = (r, search.init)
        if key not in parent:
            parent[key] = None
            queue.append(key)
    while queue:
        key = queue.popleft()
        r, progress = key
        if r in search.goal_set and search.finished(progress):
            return _walk_back(parent, key)
        for _, k2 in search.successors(key):
            if k2 in parent:
                continue
            parent[k2] = key
            if len(parent) > MAX_STATES:
                return None
            queue.append(k2)
    return None


def product_graph(
    touch: np.ndarray,
    starts: Sequence[int],
    goals: Sequence[int],
    instructions: Sequence[Sequence[Style]],
    max_states: int = MAX_STATES,
):
    """The reachable part of the product graph the route search walks: (states, edges, sources,
    targets), a state being (region, progress), an edge a pair of state indices (a move between
    touching regions the instructions allow), sources the states at a start region with no
    progress, targets the states at a goal region with every instruction complete. States from
    which no target can be reached are dropped. None beyond `max_states` states."""
    search = _Search(touch, goals, instructions)
    index: dict = {}
    states: list = []
    edges: list[tuple[int, int]] = []
    queue: deque = deque()

    def add(key) -> int:
        if key not in index:
            index[key] = len(states)
            states.append(key)
            queue.append(key)
        return index[key]

    sources = [add((r, search.init)) for r in dict.fromkeys(starts)]
    while queue:
        key = queue.popleft()
        if len(states) > max_states:
            return None
        i = index[key]
        for _, k2 in search.successors(key):
            edges.append((i, add(k2)))
    targets = [
        i
        for i, (r, progress) in enumerate(states)
        if r in search.goal_set and search.finished(progress)
    ]
    # keep the states that lie on some source-to-target path
    back: list[list[int]] = [[] for _ in states]
    for a, b in edges:
        back[b].append(a)
    alive = np.zeros(len(states), bool)
    stack = list(targets)
    alive[targets] = True
    while stack:
        b = stack.pop()
        for a in back[b]:
            if not alive[a]:
                alive[a] = True
                stack.append(a)
    keep = np.flatnonzero(alive)
    new = -np.ones(len(states), np.int64)
    new[keep] = np.arange(keep.size)
    return (
        [states[i] for i in keep],
        [(int(new[a]), int(new[b])) for a, b in edges if alive[a] and alive[b]],
        [int(new[i]) for i in sources if alive[i]],
        [int(new[i]) for i in targets],
    )


def spread(route: Sequence[int], segments: int, legs: Sequence[float] | None = None) -> np.ndarray:
    """The route stretched over `segments` segments (segments >= len(route)): each visit keeps
    at least one segment; the spare ones go to the visits in turn, or, given each visit's
    length (`legs`, `RouteGeometry.legs`), to the longest visits first (largest remainder of
    their share of the length). Returns the region of each segment."""
    L = len(route)
    if segments < L:
        raise ValueError(f"{segments} segments cannot follow a route of {L} regions")
    if legs is None or L == 1 or not np.isfinite(legs).all() or float(np.sum(legs)) <= 0:
        reps = np.full(L, segments // L)
        reps[: segments % L] += 1
    else:
        w = np.asarray(legs, float)
        share = (segments - L) * w / w.sum()
        reps = 1 + np.floor(share).astype(np.int64)
        left = segments - int(reps.sum())
        reps[np.argsort(-(share - np.floor(share)), kind="stable")[:left]] += 1
    return np.repeat(np.asarray(route, np.int64), reps)

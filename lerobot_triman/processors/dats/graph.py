"""The episode-level subtask graph G_n = (V_n, E_n) of the paper (Sec. III-C).

A node v_j = (A_j, s̄_j, ē_j, P_j, y_j) is a `Segment`; edges are induced by the predecessor sets (`after`).
Arms and extra resources (a tool, a workspace region) are both exclusive resources for the scheduler; only arms
carry recorded streams.
"""

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property

from .ticks import end_tick, start_tick

DEFAULT_ARMS = ("L", "R", "O")


@dataclass(frozen=True)
class Segment:
    """One temporally localised subtask. Times in seconds on the episode's `timestamp` clock."""

    id: str
    arms: tuple[str, ...]
    start_s: float
    end_s: float
    after: tuple[str, ...] = ()
    label: str | None = None
    resources: tuple[str, ...] = ()

    @property
    def raw_start_tick(self) -> int:
        """ŝ_j = floor(s̄_j / Δt)."""
        return start_tick(self.start_s)

    @property
    def raw_end_tick(self) -> int:
        """ê_j = ceil(ē_j / Δt)."""
        return end_tick(self.end_s)

    @property
    def duration_ticks(self) -> int:
        """d_j = ê_j - ŝ_j, kept fixed by the scheduler."""
        return self.raw_end_tick - self.raw_start_tick

    @property
    def occupies(self) -> tuple[str, ...]:
        """Every exclusive resource the segment holds for its whole interval: its arms, then extra resources."""
        return self.arms + self.resources


@dataclass(frozen=True)
class EpisodeGraph:
    """The annotated graph of one episode. `resources` declares the extra resources its segments may use."""

    episode_index: int
    segments: tuple[Segment, ...]
    resources: tuple[str, ...] = ()
    fingerprint: Mapping[str, object] | None = field(default=None, compare=False)

    @cached_property
    def by_id(self) -> dict[str, Segment]:
        return {seg.id: seg for seg in self.segments}

    @cached_property
    def raw_order(self) -> tuple[Segment, ...]:
        """Segments by raw start, then raw end, then annotation order: the order ties are broken toward."""
        position = {seg.id: i for i, seg in enumerate(self.segments)}
        return tuple(sorted(self.segments, key=lambda s: (s.raw_start_tick, s.raw_end_tick, position[s.id])))

    @cached_property
    def descendants(self) -> dict[str, frozenset[str]]:
        """v_i ⇝ v_j: for each segment id, the ids reachable from it along dependency edges."""
        children = successors(self.segments)
        reach: dict[str, frozenset[str]] = {}
        for seg in reversed(topological_order(self.segments)):
            below: set[str] = set()
            for child in children[seg.id]:
                below.add(child)
                below |= reach[child]
            reach[seg.id] = frozenset(below)
        return reach

    def depends(self, a: str, b: str) -> bool:
        """True when a directed dependency path leads from segment `a` to segment `b`."""
        return b in self.descendants[a]


def successors(segments: Iterable[Segment]) -> dict[str, list[str]]:
    """Adjacency list of E_n: predecessor id -> ids of the segments that wait for it."""
    segments = list(segments)
    children: dict[str, list[str]] = {seg.id: [] for seg in segments}
    for seg in segments:
        for pred in seg.after:
            children[pred].append(seg.id)
    return children


def find_cycle(segments: Iterable[Segment]) -> list[str] | None:
    """A dependency cycle as a closed id path [a, b, ..., a] along edges, or None. Unknown ids are ignored."""
    segments = list(segments)
    known = {seg.id for seg in segments}
    children = {seg.id: [] for seg in segments}
    for seg in segments:
        for pred in seg.after:
            if pred in known:
                children[pred].append(seg.id)
    done: set[str] = set()
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        path.append(node)
        for child in children[node]:
            if child in path:
                return [*path[path.index(child) :], child]
            if child not in done and (found := visit(child)):
                return found
        path.pop()
        done.add(node)
        return None

    for seg in segments:
        if seg.id not in done and (found := visit(seg.id)):
            return found
    return None


def topological_order(segments: Iterable[Segment]) -> list[Segment]:
    """Predecessors before successors; among ready segments, the earliest in raw order first. Needs acyclic input."""
    segments = list(segments)
    graph = EpisodeGraph(0, tuple(segments))
    rank = {seg.id: i for i, seg in enumerate(graph.raw_order)}
    waiting = {seg.id: len(set(seg.after)) for seg in segments}
    children = successors(segments)
    ready = sorted((seg.id for seg in segments if waiting[seg.id] == 0), key=rank.__getitem__)
    order: list[Segment] = []
    while ready:
        current = ready.pop(0)
        order.append(graph.by_id[current])
        for child in dict.fromkeys(children[current]):
            waiting[child] -= 1
            if waiting[child] == 0:
                ready.append(child)
        ready.sort(key=rank.__getitem__)
    if len(order) != len(segments):
        raise ValueError(f"dependency cycle: {' -> '.join(find_cycle(segments) or [])}")
    return order

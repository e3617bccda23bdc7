"""Placements of segments on a supervision clock: Raw, Gap (paper, Sec. IV-C) and DATS (Sec. III-D/E).

A `Timeline` gives every segment a half-open tick interval [start, end) of its fixed duration d_j, and the
episode's length on that clock. The time maps that move recorded samples onto a timeline live here too.
"""

from dataclasses import dataclass

from .graph import EpisodeGraph
from .ticks import TICK_S, num_samples


@dataclass(frozen=True)
class Timeline:
    """Segment start ticks on one clock. `num_samples` is the episode's length in dataset samples on it."""

    name: str
    starts: dict[str, int]
    ends: dict[str, int]
    num_samples: int

    @property
    def duration_s(self) -> float:
        return 0.0 if not self.ends else max(self.ends.values()) * TICK_S


def placed(name: str, graph: EpisodeGraph, starts: dict[str, int], fps: int) -> Timeline:
    """A timeline whose episode lasts until its last segment ends (Gap and DATS)."""
    ends = {seg.id: starts[seg.id] + seg.duration_ticks for seg in graph.segments}
    return Timeline(name, dict(starts), ends, num_samples(max(ends.values(), default=0), fps))


def raw_timeline(graph: EpisodeGraph, recorded_samples: int) -> Timeline:
    """The recorded clock: segments at (ŝ_j, ê_j), the episode as long as it was recorded."""
    return Timeline(
        "raw",
        {seg.id: seg.raw_start_tick for seg in graph.segments},
        {seg.id: seg.raw_end_tick for seg in graph.segments},
        recorded_samples,
    )


@dataclass(frozen=True)
class ActiveRun:
    """A maximal raw tick interval [raw_start, raw_end) in which some segment is active, and where Gap puts it."""

    raw_start: int
    raw_end: int
    gap_start: int


def active_runs(graph: EpisodeGraph) -> list[ActiveRun]:
    """The Gap time map: maximal active intervals in raw order, packed back to back from tick 0."""
    runs: list[ActiveRun] = []
    removed = 0
    for seg in sorted(graph.segments, key=lambda s: s.raw_start_tick):
        start, end = seg.raw_start_tick, seg.raw_end_tick
        if runs and start <= runs[-1].raw_end:
            last = runs[-1]
            runs[-1] = ActiveRun(last.raw_start, max(last.raw_end, end), last.gap_start)
            continue
        removed += start - (runs[-1].raw_end if runs else 0)
        runs.append(ActiveRun(start, end, start - removed))
    return runs


def gap_timeline(graph: EpisodeGraph, fps: int) -> Timeline:
    """Raw order and overlaps kept, every maximal interval with no active segment removed."""
    runs = active_runs(graph)
    starts = {}
    for seg in graph.segments:
        run = next(r for r in runs if r.raw_start <= seg.raw_start_tick < r.raw_end)
        starts[seg.id] = seg.raw_start_tick - run.raw_start + run.gap_start
    return placed("gap", graph, starts, fps)

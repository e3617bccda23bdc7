"""The offline audit (paper, Sec. III-C and IV-C): eligible pairs C_n, co-window coverage ρ_n^X, durations.

Sample sets: a segment placed at ticks [s, e) on a timeline owns the samples k with k / fps in [s·Δt, e·Δt),
clipped to the episode's samples; padded indices past the end belong to no segment. A horizon-H target window
W_t = {t, ..., t+H-1} starts at any sample t of the episode.
"""

import statistics
from dataclasses import dataclass, field

from .graph import EpisodeGraph
from .schedule import Schedule
from .ticks import SNAP_S, TICK_S, sample_range
from .timeline import Timeline, gap_timeline, placed, raw_timeline

TIMELINES = ("raw", "gap", "dats")


def eligible_pairs(graph: EpisodeGraph) -> list[tuple[str, str]]:
    """C_n: raw-ordered pairs (ē_i <= s̄_j) with no dependency path either way and disjoint arm sets."""
    pairs = []
    for a in graph.raw_order:
        for b in graph.raw_order:
            if (
                a is not b
                and a.end_s <= b.start_s + SNAP_S
                and not set(a.arms) & set(b.arms)
                and not graph.depends(a.id, b.id)
                and not graph.depends(b.id, a.id)
            ):
                pairs.append((a.id, b.id))
    return pairs


def samples_of(timeline: Timeline, segment_id: str, fps: int) -> range:
    """Sample indices of one segment on a timeline, clipped to the episode."""
    owned = sample_range(timeline.starts[segment_id], timeline.ends[segment_id], fps)
    return range(min(owned.start, timeline.num_samples), min(owned.stop, timeline.num_samples))


def shared_windows(a: range, b: range, horizon: int) -> range:
    """The first samples t >= 0 of the windows W_t = {t, ..., t+H-1} that hold a sample of each range (empty when
    either range is): W_t meets a range r exactly when r.start - H + 1 <= t < r.stop."""
    if not a or not b:
        return range(0)
    return range(max(a.start, b.start, horizon - 1) - horizon + 1, min(a.stop, b.stop))


def pair_windows(timeline: Timeline, pair: tuple[str, str], fps: int, horizon: int) -> range:
    """`shared_windows` of an eligible pair's two segments on a timeline."""
    a, b = pair
    return shared_windows(samples_of(timeline, a, fps), samples_of(timeline, b, fps), horizon)


def coverage(timeline: Timeline, pairs: list[tuple[str, str]], fps: int, horizon: int) -> float | None:
    """ρ_n^X = |C_n^{H,X}| / |C_n|, or None when the episode has no eligible pair."""
    if not pairs:
        return None
    return sum(bool(pair_windows(timeline, pair, fps, horizon)) for pair in pairs) / len(pairs)


def best_window(timeline: Timeline, pairs: list[tuple[str, str]], fps: int, horizon: int) -> tuple[int, int]:
    """(t, count): the window W_t holding both segments of the most pairs, the earliest such t; (0, 0) if none.
    Each pair's starts form an interval, so some maximum lies at the first start of one of them."""
    spans = [w for w in (pair_windows(timeline, pair, fps, horizon) for pair in pairs) if w]
    counts = {t: sum(t in w for w in spans) for t in {w.start for w in spans}}
    return min(counts.items(), key=lambda item: (-item[1], item[0]), default=(0, 0))


@dataclass(frozen=True)
class SegmentPlacement:
    id: str
    arms: tuple[str, ...]
    raw_start_tick: int
    raw_end_tick: int
    gap_start_tick: int
    start_tick: int
    end_tick: int

    @property
    def earlier_than_raw_s(self) -> float:
        return (self.raw_start_tick - self.start_tick) * TICK_S

    @property
    def earlier_than_gap_s(self) -> float:
        return (self.gap_start_tick - self.start_tick) * TICK_S


@dataclass(frozen=True)
class EpisodeAudit:
    """One episode's Raw / Gap / DATS comparison. Durations in seconds; coverage a fraction or None."""

    graph: EpisodeGraph
    task: str
    schedule: Schedule
    durations_s: dict[str, float]
    eligible_pairs: list[tuple[str, str]]
    coverage: dict[str, float | None]
    segments: list[SegmentPlacement]
    timelines: dict[str, Timeline] = field(repr=False)

    @property
    def episode_index(self) -> int:
        return self.graph.episode_index


def audit_episode(
    graph: EpisodeGraph, sched: Schedule, *, task: str, fps: int, recorded_samples: int, horizon: int
) -> EpisodeAudit:
    """Build the three timelines of an episode and compare them."""
    timelines = {
        "raw": raw_timeline(graph, recorded_samples),
        "gap": gap_timeline(graph, fps),
        "dats": placed("dats", graph, sched.starts, fps),
    }
    pairs = eligible_pairs(graph)
    return EpisodeAudit(
        graph=graph,
        task=task,
        schedule=sched,
        durations_s={
            "raw": recorded_samples / fps,
            "gap": timelines["gap"].duration_s,
            "dats": sched.makespan * TICK_S,
        },
        eligible_pairs=pairs,
        coverage={name: coverage(tl, pairs, fps, horizon) for name, tl in timelines.items()},
        segments=[
            SegmentPlacement(
                seg.id,
                seg.arms,
                seg.raw_start_tick,
                seg.raw_end_tick,
                timelines["gap"].starts[seg.id],
                sched.starts[seg.id],
                timelines["dats"].ends[seg.id],
            )
            for seg in graph.segments
        ],
        timelines=timelines,
    )


@dataclass(frozen=True)
class MeanSD:
    """Mean and sample standard deviation (None below two values) of n values."""

    mean: float | None
    sd: float | None
    n: int

    @classmethod
    def of(cls, values: list[float]) -> "MeanSD":
        mean = statistics.fmean(values) if values else None
        sd = statistics.stdev(values) if len(values) > 1 else None
        return cls(mean, sd, len(values))


@dataclass(frozen=True)
class TaskSummary:
    """Per task, like the paper's Tables III (durations, s) and IV (coverage, fraction)."""

    task: str
    episodes: int
    durations_s: dict[str, MeanSD]  # raw, gap, dats and the paired gap_minus_dats
    coverage: dict[str, MeanSD]  # over the episodes that have eligible pairs
    eligible_pairs: int


def summarise_task(task: str, audits: list[EpisodeAudit]) -> TaskSummary:
    durations = {name: MeanSD.of([a.durations_s[name] for a in audits]) for name in TIMELINES}
    durations["gap_minus_dats"] = MeanSD.of([a.durations_s["gap"] - a.durations_s["dats"] for a in audits])
    with_pairs = [a for a in audits if a.eligible_pairs]
    return TaskSummary(
        task=task,
        episodes=len(audits),
        durations_s=durations,
        coverage={name: MeanSD.of([a.coverage[name] for a in with_pairs]) for name in TIMELINES},
        eligible_pairs=sum(len(a.eligible_pairs) for a in audits),
    )


def summarise(audits: list[EpisodeAudit]) -> tuple[list[TaskSummary], dict[str, float | None]]:
    """Per-task summaries in first-seen task order, and the unweighted macro-mean coverage over tasks."""
    tasks = list(dict.fromkeys(a.task for a in audits))
    summaries = [summarise_task(t, [a for a in audits if a.task == t]) for t in tasks]
    macro = {}
    for name in TIMELINES:
        means = [s.coverage[name].mean for s in summaries if s.coverage[name].mean is not None]
        macro[name] = statistics.fmean(means) if means else None
    return summaries, macro

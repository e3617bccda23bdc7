"""Constructing a retimed episode (paper, Sec. III-E): which raw frame every output frame takes, per stream group.

A *piece* is a raw interval [raw_start_s, raw_end_s) moved to start at tick `new_start`: every raw sample in it
moves by the same offset, Δt·new_start - raw_start_s (φ_{n,j}). For DATS the pieces of a group (one arm's
streams) are that arm's segments; for Gap they are the active runs, shared by every stream.

On the output clock (sample k at k / fps), inside a piece's new interval [new_start, new_end):
- observations (images, proprioception) take the piece's raw sample nearest to the mapped time (ties: the earlier);
- commands take the piece's latest raw sample at or before it (the value held before, if none yet);
- past the piece's last raw sample (tick rounding extends an interval by up to two ticks) its final value holds.
Before a group's first piece it shows the episode's initial values (raw sample 0), so a group with no piece shows
them throughout (`source.idle_arm_warnings` reports such arms); between pieces and after the last one the most
recent values hold. No value is ever synthesised.
"""

from dataclasses import dataclass

import numpy as np

from .graph import EpisodeGraph
from .ticks import SNAP_S, TICK_S, sample_range
from .timeline import active_runs

EPS = 1e-6  # in samples: snaps float noise so that half-sample ties always resolve to the earlier sample


@dataclass(frozen=True)
class Piece:
    raw_start_s: float
    raw_end_s: float
    new_start: int  # tick
    new_end: int  # tick; new_end - new_start >= (raw_end_s - raw_start_s) / Δt

    @property
    def offset_s(self) -> float:
        """φ_{n,j}(q) - q = Δt·new_start - raw_start_s: the shift of every raw sample in the piece (seconds)."""
        return self.new_start * TICK_S - self.raw_start_s

    def raw_samples(self, fps: int, raw_len: int) -> range:
        """The raw samples i with i / fps in [raw_start_s, raw_end_s) (within LeRobot's 1e-4 s tolerance)."""
        first = int(np.ceil(self.raw_start_s * fps - SNAP_S * fps))
        stop = int(np.ceil(self.raw_end_s * fps - SNAP_S * fps))
        return range(max(first, 0), min(max(stop, first), raw_len))


@dataclass(frozen=True)
class Resampling:
    """Raw sample index for each output sample of one stream group, under both sampling rules."""

    nearest: np.ndarray  # int64 (num_out,): observations
    latest: np.ndarray  # int64 (num_out,): commands
    seams: dict[str, int]  # raw samples skipped / output samples duplicated inside pieces (nearest rule)


def resample(pieces: list[Piece], fps: int, raw_len: int, num_out: int) -> Resampling:
    """Source raw sample of every output sample for one group whose pieces do not overlap on the new clock."""
    nearest = np.zeros(num_out, dtype=np.int64)
    latest = np.zeros(num_out, dtype=np.int64)
    held, skipped, duplicated, cursor = 0, 0, 0, 0
    for piece in sorted(pieces, key=lambda p: p.new_start):
        out = sample_range(piece.new_start, piece.new_end, fps)
        out = range(min(out.start, num_out), min(out.stop, num_out))
        nearest[cursor : out.start] = held
        latest[cursor : out.start] = held
        cursor = out.stop
        raw = piece.raw_samples(fps, raw_len)
        if not out:
            held = raw[-1] if raw else held
            continue
        if not raw:
            nearest[out.start : out.stop] = held
            latest[out.start : out.stop] = held
            continue
        x = np.arange(out.start, out.stop) - piece.offset_s * fps  # φ⁻¹ of output sample k, in raw samples
        near = np.clip(np.floor(x + 0.5 - EPS).astype(np.int64), raw.start, raw.stop - 1)
        last = np.floor(x + EPS).astype(np.int64)
        last = np.where(last < raw.start, held, np.minimum(last, raw.stop - 1))
        nearest[out.start : out.stop] = near
        latest[out.start : out.stop] = last
        used = np.unique(near)
        skipped += len(raw) - len(used)
        duplicated += len(near) - len(used)
        held = raw.stop - 1
    nearest[cursor:] = held
    latest[cursor:] = held
    return Resampling(nearest, latest, {"skipped": skipped, "duplicated": duplicated})


def dats_pieces(graph: EpisodeGraph, starts: dict[str, int], group: str) -> list[Piece]:
    """One arm's segments, moved to their scheduled starts (a multi-arm segment gives each of its arms the same
    offset)."""
    return [
        Piece(seg.start_s, seg.end_s, starts[seg.id], starts[seg.id] + seg.duration_ticks)
        for seg in graph.segments
        if group in seg.arms
    ]


def gap_pieces(graph: EpisodeGraph) -> list[Piece]:
    """The Gap time map as pieces: each maximal active run, packed back to back; one map for every stream."""
    return [
        Piece(r.raw_start * TICK_S, r.raw_end * TICK_S, r.gap_start, r.gap_start + r.raw_end - r.raw_start)
        for r in active_runs(graph)
    ]


ALL_STREAMS = "*"  # the one stream group of the Gap timeline: its time map moves every feature alike


def retime_episode(
    graph: EpisodeGraph,
    starts: dict[str, int],
    *,
    timeline: str,
    arms: tuple[str, ...],
    fps: int,
    raw_len: int,
    num_out: int,
) -> dict[str, Resampling]:
    """Resampling of every stream group of an episode: one per arm for "dats", `ALL_STREAMS` for "gap"."""
    if timeline == "gap":
        return {ALL_STREAMS: resample(gap_pieces(graph), fps, raw_len, num_out)}
    return {arm: resample(dats_pieces(graph, starts, arm), fps, raw_len, num_out) for arm in arms}

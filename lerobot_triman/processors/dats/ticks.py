"""The scheduling clock (paper, Sec. III-D): ticks of 0.01 s, and how ticks map to dataset samples.

Conventions: times are seconds on an episode's own `timestamp` clock; ticks are integers; a tick interval
`[start, end)` is half-open; sample `k` of an episode at `fps` frames per second sits at time `k / fps`.
"""

import math

TICKS_PER_SECOND = 100
TICK_S = 1.0 / TICKS_PER_SECOND

# Recorded timestamps are float32 and annotations are decimal text: a time within this many seconds of a tick
# boundary counts as on it (LeRobot's own timestamp tolerance), so 0.84 s is tick 84, not 83.
SNAP_S = 1e-4


def start_tick(t_s: float) -> int:
    """floor(t / Δt): the tick at or before a raw start time."""
    return math.floor(t_s * TICKS_PER_SECOND + SNAP_S * TICKS_PER_SECOND)


def end_tick(t_s: float) -> int:
    """ceil(t / Δt): the tick at or after a raw end time."""
    return math.ceil(t_s * TICKS_PER_SECOND - SNAP_S * TICKS_PER_SECOND)


def first_sample_at_or_after(tick: int, fps: int) -> int:
    """Smallest sample index k with k / fps >= tick * Δt (exact integer arithmetic)."""
    return -((-tick * fps) // TICKS_PER_SECOND)


def sample_range(start: int, end: int, fps: int) -> range:
    """Indices of the samples whose times fall in the tick interval [start, end)."""
    return range(first_sample_at_or_after(start, fps), first_sample_at_or_after(end, fps))


def num_samples(duration_ticks: int, fps: int) -> int:
    """Length in samples of an episode that lasts `duration_ticks`: the samples at k / fps before its end."""
    return first_sample_at_or_after(duration_ticks, fps)

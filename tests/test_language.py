"""LeRobot's language columns on the new clock (`processors/dats/language.py`): the rules, for all graphs and
schedules (hypothesis), read back with LeRobot's own resolver (`lerobot.datasets.language_render.active_at`)."""

import itertools
import math
from fractions import Fraction

from hypothesis import given, settings
from hypothesis import strategies as st
from lerobot.datasets.language_render import active_at

from lerobot_triman.processors.dats.graph import EpisodeGraph, Segment
from lerobot_triman.processors.dats.language import Clock, retime_language, subtask_rows
from lerobot_triman.processors.dats.ticks import TICK_S, TICKS_PER_SECOND, sample_range

ARMS = ("L", "R", "O")
FPS = 50


@st.composite
def clocks(draw) -> Clock:
    """1-3 segments per arm, back to back with rests on the raw clock (ticks), one multi-arm segment sometimes,
    scheduled anywhere (each arm's segments in order, apart): the rules do not need a feasible schedule."""
    segments, starts, tick = [], {}, {arm: 0 for arm in ARMS}
    raw = {arm: draw(st.integers(0, 50)) for arm in ARMS}
    for arm in ARMS:
        for n in range(draw(st.integers(1, 3))):
            length = draw(st.integers(5, 80))
            seg = Segment(f"{arm}{n}", (arm,), raw[arm] * TICK_S, (raw[arm] + length) * TICK_S, label=f"{arm} does {n}")
            raw[arm] += length + draw(st.integers(0, 40))
            tick[arm] += draw(st.integers(0, 40))
            segments.append(seg)
            starts[seg.id] = tick[arm]
            tick[arm] += length
    if draw(st.booleans()):  # L and R together, after everything else on both
        at, length = max(raw["L"], raw["R"]), draw(st.integers(5, 60))
        segments.append(Segment("LR", ("L", "R"), at * TICK_S, (at + length) * TICK_S, label="both lift"))
        starts["LR"] = max(tick["L"], tick["R"]) + draw(st.integers(0, 20))
        tick["L"] = tick["R"] = starts["LR"] + length
    end = max(starts[s.id] + s.duration_ticks for s in segments)
    return Clock(EpisodeGraph(0, tuple(segments)), starts, FPS, sample_range(0, end, FPS).stop)


def doing(clock: Clock, k: int) -> str:
    """What the arms do at output sample k, from the schedule alone."""
    active = [
        s
        for s in clock.graph.segments
        if k in sample_range(clock.starts[s.id], clock.starts[s.id] + s.duration_ticks, FPS)
    ]
    active.sort(key=lambda s: ARMS.index(s.arms[0]))
    return " | ".join(f"{'+'.join(s.arms)}: {s.label}" for s in active) or "no arm moves"


@settings(max_examples=60, deadline=None)
@given(clock=clocks())
def test_the_subtask_row_active_at_every_output_sample_names_what_each_arm_does_then(clock):
    rows = subtask_rows(clock, ARMS)
    assert rows[0]["timestamp"] == 0 and all(a["timestamp"] < b["timestamp"] for a, b in itertools.pairwise(rows))
    assert all(a["content"] != b["content"] for a, b in itertools.pairwise(rows))  # a row only where it changes
    for k in range(clock.num_out):
        assert active_at(k / FPS, persistent=rows, style="subtask")["content"] == doing(clock, k)


def row(style, t=None, camera=None, content="text"):
    out = {"role": "assistant", "content": content, "style": style, "camera": camera, "tool_calls": None}
    return out if t is None else {**out, "timestamp": t}


def expected_sample(clock: Clock, t_s: float, arm: str | None = None) -> int | None:
    """Where a raw moment lands, worked out here from the schedule alone (not with `Clock`): the segments holding
    `t_s` (start <= t < end; of `arm` if given) must all move it by the same number of ticks (new start minus raw
    start); then the output sample nearest the moved time, half-sample ties (within 1e-6) to the earlier, inside the
    episode. None where no segment holds it or they move it differently."""
    holding = [s for s in clock.graph.segments if s.start_s <= t_s < s.end_s and (arm is None or arm in s.arms)]
    shifts = {clock.starts[s.id] - round(s.start_s * TICKS_PER_SECOND) for s in holding}
    if len(shifts) != 1:
        return None
    moved = (Fraction(t_s) * TICKS_PER_SECOND + shifts.pop()) * FPS / TICKS_PER_SECOND  # in samples
    return min(max(math.ceil(moved - Fraction(1, 2) - Fraction(1, 10**6)), 0), clock.num_out - 1)


@settings(max_examples=60, deadline=None)
@given(clock=clocks(), data=st.data())
def test_every_source_row_is_kept_moved_with_its_arm_or_dropped_and_counted(clock, data):
    raw_end = max(s.end_s for s in clock.graph.segments)
    times = st.floats(0, raw_end, allow_nan=False)
    persistent = [row(style, data.draw(times)) for style in ("plan", "task_aug", "subtask", "motion", "memory")]
    events = {data.draw(st.integers(0, int(raw_end * FPS))): [row(style)] for style in ("interjection", None)}
    camera_arms = {"observation.images.left_wrist": "L"}
    events[data.draw(st.integers(0, int(raw_end * FPS)))] = [row("vqa", camera="observation.images.left_wrist")]
    out = retime_language(clock, ARMS, persistent, events, camera_arms)

    source = len(persistent) + sum(len(rows) for rows in events.values())
    counted = out.replaced + sum(out.kept.values()) + sum(out.moved.values()) + sum(out.dropped.values())
    assert counted == source and out.replaced == 1 and out.kept == {"plan": 1, "task_aug": 1}
    assert all(0 <= r["timestamp"] <= (clock.num_out - 1) / FPS for r in out.persistent)
    for source_row in persistent[3:]:  # motion, memory: at their arm's place, or gone
        moved = [r for r in out.persistent if r["style"] == source_row["style"]]
        k = expected_sample(clock, source_row["timestamp"])
        assert moved == ([] if k is None else [{**source_row, "timestamp": k / FPS}])
    for raw_sample, rows in events.items():
        for r in rows:
            arm = camera_arms.get(r["camera"])
            k = expected_sample(clock, raw_sample / FPS, arm)
            landed = [sample for sample, fired in out.events.items() if r in fired]
            assert landed == ([] if k is None else [k])


def test_a_moment_in_one_arms_segment_moves_by_that_segments_offset_and_a_wait_has_no_place():
    a = Segment("a", ("L",), 1.0, 2.0, label="reach")
    b = Segment("b", ("R",), 3.0, 4.0, label="grasp")
    clock = Clock(EpisodeGraph(0, (a, b)), {"a": 0, "b": 50}, FPS, 100)  # b moved from 3.0 s to 0.5 s
    assert clock.place(1.5) == 0.5 and clock.place(3.2) == 0.7
    assert clock.place(2.5) is None  # between the segments: nothing moves, so no arm's clock holds it
    c = Segment("c", ("O",), 3.0, 4.0, label="hold")
    clock = Clock(EpisodeGraph(0, (a, b, c)), {"a": 0, "b": 50, "c": 0}, FPS, 100)
    assert clock.place(3.2) is None and clock.place(3.2, "O") == 0.2  # R and O moved apart: a camera decides

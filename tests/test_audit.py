"""Ticks, the Gap timeline, eligible pairs and co-window coverage, on hand-computed examples and properties."""

from fractions import Fraction

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from lerobot_triman.processors.dats.audit import (
    audit_episode,
    best_window,
    coverage,
    eligible_pairs,
    shared_windows,
)
from lerobot_triman.processors.dats.construct import gap_pieces
from lerobot_triman.processors.dats.graph import EpisodeGraph, Segment
from lerobot_triman.processors.dats.schedule import schedule
from lerobot_triman.processors.dats.ticks import end_tick, num_samples, sample_range, start_tick
from lerobot_triman.processors.dats.timeline import Timeline, active_runs, gap_timeline


def test_tick_rounding_floor_start_ceil_end():
    assert (start_tick(0.84), end_tick(9.20)) == (
        84,
        920,
    )  # 0.84 / 0.01 is 83.999... in binary floating point
    assert (start_tick(float(np.float32(0.84))), end_tick(float(np.float32(9.2)))) == (84, 920)
    assert (start_tick(1.234), end_tick(1.234)) == (123, 124)
    assert (start_tick(0.005), end_tick(0.005)) == (0, 1)


@given(st.integers(0, 5000), st.integers(1, 500), st.sampled_from([10, 15, 30, 50, 60, 100]))
def test_sample_range_is_the_samples_inside_the_tick_interval(start, length, fps):
    """k / fps in [start·Δt, end·Δt), exactly."""
    end = start + length
    nearby = range(start * fps // 100 - 2, end * fps // 100 + 3)
    assert list(sample_range(start, end, fps)) == [k for k in nearby if start <= Fraction(k * 100, fps) < end]
    n = num_samples(end, fps)
    assert Fraction((n - 1) * 100, fps) < end <= Fraction(n * 100, fps)


@given(
    st.integers(0, 300),
    st.integers(0, 300),
    st.integers(0, 300),
    st.integers(0, 300),
    st.integers(1, 120),
    st.integers(1, 400),
)
def test_shared_windows_match_brute_force(a0, alen, b0, blen, horizon, n):
    a = range(min(a0, n), min(a0 + alen, n))
    b = range(min(b0, n), min(b0 + blen, n))
    brute = [t for t in range(n) if any(t <= k < t + horizon for k in a) and any(t <= k < t + horizon for k in b)]
    assert list(shared_windows(a, b, horizon)) == brute


@given(
    st.lists(st.tuples(st.integers(0, 300), st.integers(0, 120)), min_size=1, max_size=6),
    st.integers(1, 120),
    st.integers(1, 400),
)
def test_best_window_holds_the_most_pairs_by_brute_force(spans, horizon, n):
    """The plot's window: the earliest t whose window holds both segments of the most eligible pairs."""
    ids = [f"s{i}" for i in range(len(spans))]
    starts = {sid: 2 * first for sid, (first, _) in zip(ids, spans, strict=True)}  # 2 ticks a sample at 50 fps
    ends = {sid: 2 * (first + length) for sid, (first, length) in zip(ids, spans, strict=True)}
    tl = Timeline("x", starts, ends, n)
    pairs = [(a, b) for a in ids for b in ids if a < b]
    owned = {sid: set(range(min(s // 2, n), min(ends[sid] // 2, n))) for sid, s in starts.items()}
    held = []
    for t in range(n):
        window = set(range(t, t + horizon))
        held.append(sum(bool(window & owned[a]) and bool(window & owned[b]) for a, b in pairs))
    best = max(held)
    assert best_window(tl, pairs, 50, horizon) == ((held.index(best), best) if best else (0, 0))
    assert (best > 0) == bool(coverage(tl, pairs, 50, horizon))


def test_best_window_agrees_with_coverage_on_the_issue_example():
    """A on samples 0-199, B on 250-399, H = 100: covered, and the window starting at 151 holds both."""
    graph = EpisodeGraph(0, (_seg("a", "L", 0.0, 4.0), _seg("b", "R", 5.0, 8.0)))
    audit = audit_episode(graph, schedule(graph), task="t", fps=50, recorded_samples=400, horizon=100)
    assert audit.coverage["raw"] == 1.0
    assert best_window(audit.timelines["raw"], audit.eligible_pairs, 50, 100) == (151, 1)


def _seg(sid, arms, start, end, after=()):
    return Segment(sid, tuple(arms), start, end, tuple(after))


def test_gap_removes_every_idle_interval_and_keeps_raw_order_and_overlap():
    graph = EpisodeGraph(
        0,
        (
            _seg("a", "L", 1.00, 3.00),
            _seg("b", "R", 2.00, 4.00),  # overlaps a: same run
            _seg("c", "O", 6.50, 7.00),  # after 2.5 s of idle
            _seg("d", "L", 9.00, 9.50, ["c"]),
        ),
    )
    runs = active_runs(graph)
    assert [(r.raw_start, r.raw_end, r.gap_start) for r in runs] == [
        (100, 400, 0),
        (650, 700, 300),
        (900, 950, 350),
    ]
    gap = gap_timeline(graph, fps=50)
    assert gap.starts == {"a": 0, "b": 100, "c": 300, "d": 350}
    assert gap.ends == {"a": 200, "b": 300, "c": 350, "d": 400}
    assert gap.duration_s == 4.0 and gap.num_samples == 200
    assert [p.offset_s for p in gap_pieces(graph)] == [-1.0, -3.5, -5.5]


def test_eligible_pairs_follow_the_definition():
    graph = EpisodeGraph(
        0,
        (
            _seg("lid", "O", 0.84, 9.20),
            _seg("eraser_l", "L", 9.40, 13.10),
            _seg("place_l", "L", 13.10, 16.02, ["lid", "eraser_l"]),
            _seg("eraser_r", "R", 16.10, 19.00),
            _seg("both", "LR", 19.00, 20.00, ["place_l"]),
        ),
    )
    # lid->place_l and eraser_l->place_l are dependencies; place_l->both too, so lid ⇝ both; same-arm pairs and
    # pairs sharing an arm are out; eraser_r starts after place_l ends and nothing links them.
    assert eligible_pairs(graph) == [
        ("lid", "eraser_l"),
        ("lid", "eraser_r"),
        ("eraser_l", "eraser_r"),
        ("place_l", "eraser_r"),
    ]


def test_bag_tape_coverage_by_hand():
    """Paper, Fig. 3: in Raw the tape handling on R comes long after bag preparation on L and O; DATS moves it
    into the same window. Episode at 50 fps, H = 100 samples (2 s)."""
    graph = EpisodeGraph(
        0,
        (
            _seg("open_bag", "LO", 0.00, 6.00),
            _seg("pick_tape", "R", 9.00, 13.00),
            _seg("insert_tape", "R", 13.00, 16.00, ["open_bag", "pick_tape"]),
        ),
    )
    pairs = eligible_pairs(graph)
    assert pairs == [("open_bag", "pick_tape")]
    audit = audit_episode(graph, schedule(graph), task="bag", fps=50, recorded_samples=850, horizon=100)
    # Raw: open_bag owns samples 0-299, pick_tape 450-649: 151 samples apart, no 100-sample window holds both.
    # Gap: the 3 s idle goes, pick_tape starts at sample 300, right after open_bag: covered.
    # DATS: both start at 0: covered. insert_tape waits for open_bag (6 s), then takes 3 s: 9 s. Gap is 13 s.
    assert audit.coverage == {"raw": 0.0, "gap": 1.0, "dats": 1.0}
    assert audit.durations_s == {"raw": 17.0, "gap": 13.0, "dats": 9.0}
    assert audit.schedule.starts == {"open_bag": 0, "pick_tape": 0, "insert_tape": 600}
    assert [s.earlier_than_gap_s for s in audit.segments] == [0.0, 6.0, 4.0]


def test_coverage_window_boundary_and_padding():
    graph = EpisodeGraph(0, (_seg("a", "L", 0.0, 1.0), _seg("b", "R", 2.98, 3.0)))
    pairs = eligible_pairs(graph)
    # a owns samples 0-49, b owns 149: the window starting at 49 spans 49..148 (H=100) or 49..149 (H=101).
    tl = Timeline("x", {"a": 0, "b": 298}, {"a": 100, "b": 300}, 150)
    assert coverage(tl, pairs, 50, 100) == 0.0
    assert coverage(tl, pairs, 50, 101) == 1.0
    # b past the recorded end owns no samples (padding belongs to no segment).
    short = Timeline("x", {"a": 0, "b": 298}, {"a": 100, "b": 300}, 149)
    assert coverage(short, pairs, 50, 500) == 0.0
    assert coverage(tl, [], 50, 100) is None


def test_each_gantt_panel_shades_its_own_best_window_and_none_where_no_window_holds_a_pair():
    """A on 0-1 s, B on 4-5 s (L, R; no edge), H = 50 samples: no window holds both on Raw; DATS runs them at once."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgba

    from lerobot_triman.processors.dats.plots import WINDOW, gantt_figure

    graph = EpisodeGraph(0, (_seg("a", "L", 0.0, 1.0), _seg("b", "R", 4.0, 5.0)))
    audit = audit_episode(graph, schedule(graph), task="t", fps=50, recorded_samples=250, horizon=50)
    assert audit.coverage["raw"] == 0.0 and audit.coverage["dats"] == 1.0
    fig = gantt_figure(audit, "dats", 50, 50)
    shaded = [
        [p for p in ax.patches if p.get_facecolor()[:3] == to_rgba(WINDOW)[:3]] for ax in fig.axes
    ]  # axvspan's patches, by colour
    plt.close(fig)
    assert [len(s) for s in shaded] == [0, 1]
    raw, dats = (ax.get_title(loc="left") for ax in fig.axes)
    assert "shaded" not in raw and "holding 1 of them" in dats

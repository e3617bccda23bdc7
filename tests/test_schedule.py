"""The CP-SAT scheduler against an exhaustive search, and its determinism."""

import itertools

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lerobot_triman.processors.dats.graph import EpisodeGraph, Segment
from lerobot_triman.processors.dats.schedule import list_schedule, makespan_lower_bound, schedule

RESOURCES = ("L", "R", "O", "tool")


@st.composite
def graphs(draw, max_segments=7):
    """Random DAGs: arm sets over L/R/O (sometimes a tool), durations of 1-40 ticks, raw starts that may
    contradict the edges, edges drawn along a random order."""
    n = draw(st.integers(1, max_segments))
    order = draw(st.permutations(range(n)))
    segments = []
    for j in range(n):
        occupied = draw(st.sets(st.sampled_from(RESOURCES), min_size=1).filter(lambda s: s != {"tool"}))
        start = draw(st.integers(0, 150))
        duration = draw(st.integers(1, 40))
        earlier = [f"s{order[i]}" for i in range(order.index(j))]
        after = draw(st.sets(st.sampled_from(earlier), max_size=3)) if earlier else set()
        segments.append(
            Segment(
                f"s{j}",
                tuple(r for r in RESOURCES[:3] if r in occupied),
                start / 100,
                (start + duration) / 100,
                tuple(sorted(after)),
                resources=("tool",) if "tool" in occupied else (),
            )
        )
    return EpisodeGraph(0, tuple(segments), ("tool",))


def serial_sgs(graph: EpisodeGraph, order) -> dict[str, int]:
    """Place each segment, in list order, at the earliest tick its predecessors are done and all its resources
    are free for its whole duration (gaps allowed)."""
    starts, busy = {}, {r: [] for r in RESOURCES}
    for seg in order:
        d = seg.duration_ticks
        earliest = max([0] + [starts[p] + graph.by_id[p].duration_ticks for p in seg.after])
        candidates = sorted({earliest} | {e for r in seg.occupies for _, e in busy[r] if e >= earliest})
        t = next(c for c in candidates if all(c + d <= s or e <= c for r in seg.occupies for s, e in busy[r]))
        starts[seg.id] = t
        for r in seg.occupies:
            busy[r].append((t, t + d))
    return starts


def active_schedules(graph: EpisodeGraph):
    """Every active schedule: serial SGS over every precedence-feasible order (small graphs only)."""
    for order in itertools.permutations(graph.segments):
        if _feasible_order(order):
            yield serial_sgs(graph, order)


def _feasible_order(order) -> bool:
    done = set()
    for seg in order:
        if not set(seg.after) <= done:
            return False
        done.add(seg.id)
    return True


def makespan(graph, starts):
    return max(starts[s.id] + s.duration_ticks for s in graph.segments)


def assert_valid(graph: EpisodeGraph, starts: dict[str, int]):
    for seg in graph.segments:
        assert starts[seg.id] >= 0
        for p in seg.after:
            assert starts[p] + graph.by_id[p].duration_ticks <= starts[seg.id], (p, seg.id)
    for a, b in itertools.combinations(graph.segments, 2):
        if set(a.occupies) & set(b.occupies):
            assert starts[a.id] + a.duration_ticks <= starts[b.id] or starts[b.id] + b.duration_ticks <= starts[a.id], (
                a.id,
                b.id,
            )


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(graphs())
def test_schedule_is_optimal_valid_and_canonical(graph):
    result = schedule(graph)
    assert result.status == "OPTIMAL" and result.canonical
    assert_valid(graph, result.starts)
    assert result.makespan == makespan(graph, result.starts) == result.bound

    # The optimum over every active schedule; then the canonical tie-break, the earliest start of each segment in
    # raw order given those before it. That order is regular, so its exact answer is among the active schedules.
    candidates = list(active_schedules(graph))
    best = min(makespan(graph, s) for s in candidates)
    assert result.makespan == best
    expected = min(
        (s for s in candidates if makespan(graph, s) == best),
        key=lambda s: [s[seg.id] for seg in graph.raw_order],
    )
    assert result.starts == expected


@settings(max_examples=25, deadline=None)
@given(graphs(max_segments=10))
def test_same_schedule_whatever_seed_workers_or_run(graph):
    first = schedule(graph)
    for kwargs in ({}, {"seed": 12345}, {"num_workers": 1}, {"num_workers": 2, "seed": 7}):
        again = schedule(graph, **kwargs)
        assert (again.starts, again.makespan, again.status) == (first.starts, first.makespan, first.status)


@settings(max_examples=40, deadline=None)
@given(graphs(max_segments=10))
def test_never_longer_than_the_raw_schedule(graph):
    hint = list_schedule(graph)
    assert_valid(graph, hint)
    raw = {s.id: s.raw_start_tick for s in graph.segments}
    origin = min(raw.values())
    if _raw_is_feasible(graph, raw):
        assert hint == {k: v - origin for k, v in raw.items()}
    result = schedule(graph)
    assert makespan_lower_bound(graph) <= result.makespan <= makespan(graph, hint)


def _raw_is_feasible(graph, raw) -> bool:
    try:
        assert_valid(graph, raw)
    except AssertionError:
        return False
    return True


def test_time_limit_keeps_a_valid_schedule_no_worse_than_raw():
    """24 segments, a limit too short to prove anything: FEASIBLE, still valid, never worse than raw."""
    segs, t = [], 0
    for i in range(24):
        arms = [("L",), ("R",), ("O",), ("L", "O"), ("R", "O")][i % 5]
        after = (f"s{i - 3}",) if i >= 3 and i % 4 == 0 else ()
        segs.append(Segment(f"s{i}", arms, t / 100, (t + 30 + 7 * (i % 6)) / 100, after))
        t += 40
    graph = EpisodeGraph(0, tuple(segs))
    result = schedule(graph, time_limit_s=1e-4)
    assert result.status in ("OPTIMAL", "FEASIBLE")
    assert_valid(graph, result.starts)
    assert result.makespan <= makespan(graph, list_schedule(graph))
    assert result.bound <= result.makespan


def test_bag_tape_fragment():
    """Paper, Sec. III-D: bag opening on {L, O} precedes tape insertion on {R}; tape handling on R is independent
    of the bag and moves alongside it."""
    graph = EpisodeGraph(
        0,
        (
            Segment("grasp_bag", ("L", "O"), 0.50, 4.00),
            Segment("open_bag", ("L", "O"), 4.00, 9.00, ("grasp_bag",)),
            Segment("pick_tape", ("R",), 9.50, 14.00),
            Segment("insert_tape", ("R",), 14.00, 18.00, ("open_bag", "pick_tape")),
        ),
    )
    result = schedule(graph)
    assert result.starts == {"grasp_bag": 0, "open_bag": 350, "pick_tape": 0, "insert_tape": 850}
    assert result.makespan == 1250

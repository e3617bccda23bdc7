"""The CP-SAT scheduler against an exhaustive search, and its determinism."""

import itertools

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lerobot_triman.processors.dats.audit import audit_episode
from lerobot_triman.processors.dats.graph import EpisodeGraph, Segment
from lerobot_triman.processors.dats.report import build_report, render_markdown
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


# 14 segments on which one CP-SAT worker needs about 0.012 units of deterministic time to prove the optimum
# (988 ticks) while the precedence and load bound is 761: (id, arms, start s, end s, after).
HARD = [
    ("s0", "O", 0.00, 0.39, []),
    ("s1", "LO", 0.58, 1.51, []),
    ("s2", "L", 1.80, 2.88, ["s1"]),
    ("s3", "R", 2.89, 3.35, ["s2"]),
    ("s4", "LR", 3.60, 4.69, []),
    ("s5", "R", 4.79, 6.06, ["s1", "s3"]),
    ("s6", "RO", 6.13, 7.44, ["s5"]),
    ("s7", "O", 7.62, 8.32, ["s3", "s5"]),
    ("s8", "LO", 8.40, 9.16, ["s7"]),
    ("s9", "LR", 9.20, 10.18, ["s7"]),
    ("s10", "O", 10.44, 10.89, ["s2", "s5"]),
    ("s11", "LO", 10.93, 12.00, []),
    ("s12", "RO", 12.12, 12.73, ["s10"]),
    ("s13", "RO", 12.86, 14.25, ["s9"]),
]


def hard_graph() -> EpisodeGraph:
    return EpisodeGraph(0, tuple(Segment(i, tuple(arms), s, e, tuple(after)) for i, arms, s, e, after in HARD))


def test_a_limit_before_the_proof_gives_feasible_with_a_true_bound_and_no_canonical_claim():
    """A deterministic limit (one worker) stops the makespan search after it improved on the raw schedule but
    before its proof: FEASIBLE, valid, the solver's bound below the optimum, and not canonical."""
    graph = hard_graph()
    optimum = schedule(graph, num_workers=1)
    assert optimum.status == "OPTIMAL" and optimum.canonical
    result = schedule(graph, num_workers=1, deterministic_limit=1e-3)
    assert result.status == "FEASIBLE" and not result.canonical
    assert_valid(graph, result.starts)
    assert optimum.makespan < result.makespan < makespan(graph, list_schedule(graph))
    assert makespan_lower_bound(graph) < result.bound <= optimum.makespan  # CP-SAT's bound beats the cheap one
    again = schedule(graph, num_workers=1, deterministic_limit=1e-3)
    assert (again.starts, again.bound, again.status) == (result.starts, result.bound, result.status)

    # The report says what was proven: the status and the bound, and that the schedule is not canonical.
    audit = audit_episode(graph, result, task="t", fps=50, recorded_samples=713, horizon=100)
    (record,) = build_report([audit], fps=50, horizon=100, warnings=[])["episodes"]
    assert (record["status"], record["bound_ticks"], record["canonical"]) == ("FEASIBLE", result.bound, False)
    text = render_markdown(build_report([audit], fps=50, horizon=100, warnings=[]))
    assert f"| 0 | t | FEASIBLE (≥ {result.bound / 100:.2f} s) |" in text


def test_no_solution_in_time_is_unknown_and_keeps_the_repaired_raw_schedule():
    graph = hard_graph()
    result = schedule(graph, num_workers=1, deterministic_limit=0.0)
    assert (result.status, result.canonical) == ("UNKNOWN", False)
    assert result.starts == list_schedule(graph) and result.bound == makespan_lower_bound(graph)


def test_a_limit_during_the_tie_break_keeps_optimal_but_not_canonical():
    """L's load proves the raw makespan optimal without a solve; moving c earlier needs a tie-break solve."""
    graph = EpisodeGraph(
        0, (Segment("a", ("L",), 0.0, 1.0), Segment("b", ("L",), 1.0, 2.0), Segment("c", ("R",), 1.5, 1.7))
    )
    assert schedule(graph).starts == {"a": 0, "b": 100, "c": 0}
    result = schedule(graph, deterministic_limit=0.0)
    assert (result.status, result.makespan, result.bound, result.canonical) == ("OPTIMAL", 200, 200, False)
    assert result.starts == {"a": 0, "b": 100, "c": 150}
    audit = audit_episode(graph, result, task="t", fps=50, recorded_samples=100, horizon=100)
    assert "| 0 | t | OPTIMAL, not canonical |" in render_markdown(
        build_report([audit], fps=50, horizon=100, warnings=[])
    )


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

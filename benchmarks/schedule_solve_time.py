"""DATS solve time on random tri-arm episode graphs of 6, 12 and 24 segments.

Prints, per size, the median / p90 / max time of `schedule()` (makespan, then the canonical tie-break) and, as the
baseline measured in the same process, one plain CP-SAT makespan solve with default parameters (all cores, no
hint, no tie-break). Target: median <= 20 ms at 12 segments on a 2-core machine.

    python benchmarks/schedule_solve_time.py [--episodes 200] [--seed 0]
"""

import argparse
import random
import statistics
import time

from ortools.sat.python import cp_model

from lerobot_triman.processors.dats.graph import EpisodeGraph, Segment
from lerobot_triman.processors.dats.schedule import schedule

ARM_SETS = [("L",), ("R",), ("O",), ("L", "O"), ("R", "O"), ("L", "R")]


def random_episode(n: int, rng: random.Random) -> EpisodeGraph:
    """A pairwise-recorded episode: segments one after another (the interface serialises them), each waiting for
    the previous segment on its arms with probability 0.7, plus a few cross-arm prerequisites."""
    segments, t, last_on = [], rng.uniform(0.2, 1.5), {}
    for j in range(n):
        arms = rng.choices(ARM_SETS, weights=[3, 3, 3, 1, 1, 1])[0]
        duration = rng.uniform(1.0, 8.0)
        after = {last_on[a] for a in arms if a in last_on and rng.random() < 0.7}
        if j > 1 and rng.random() < 0.3:
            after.add(f"s{rng.randrange(j)}")
        segments.append(Segment(f"s{j}", arms, round(t, 3), round(t + duration, 3), tuple(sorted(after))))
        for a in arms:
            last_on[a] = f"s{j}"
        t += duration + rng.uniform(0.0, 1.0)
    return EpisodeGraph(0, tuple(segments))


def plain_makespan_solve(graph: EpisodeGraph) -> float:
    """The baseline: the textbook job-shop model, default CP-SAT parameters, one solve, no hint."""
    began = time.perf_counter()
    model = cp_model.CpModel()
    horizon = sum(s.duration_ticks for s in graph.segments)
    start, end, per_arm = {}, {}, {}
    for seg in graph.segments:
        start[seg.id] = model.new_int_var(0, horizon, seg.id)
        end[seg.id] = start[seg.id] + seg.duration_ticks
        interval = model.new_fixed_size_interval_var(start[seg.id], seg.duration_ticks, seg.id)
        for a in seg.occupies:
            per_arm.setdefault(a, []).append(interval)
    for seg in graph.segments:
        for p in seg.after:
            model.add(end[p] <= start[seg.id])
    for intervals in per_arm.values():
        model.add_no_overlap(intervals)
    makespan = model.new_int_var(0, horizon, "C")
    model.add_max_equality(makespan, list(end.values()))
    model.minimize(makespan)
    solver = cp_model.CpSolver()
    assert solver.solve(model) == cp_model.OPTIMAL
    return time.perf_counter() - began


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(
        f"{'segments':>8} {'episodes':>8} {'median ms':>10} {'p90 ms':>8} {'max ms':>8} {'optimal':>8} "
        f"{'baseline median ms':>19} {'ratio':>6}"
    )
    for n in (6, 12, 24):
        rng = random.Random(args.seed * 1000 + n)
        graphs = [random_episode(n, rng) for _ in range(args.episodes)]
        schedule(graphs[0])  # warm up imports and the solver library
        ours, base, optimal = [], [], 0
        for graph in graphs:
            began = time.perf_counter()
            result = schedule(graph)
            ours.append(time.perf_counter() - began)
            optimal += result.status == "OPTIMAL" and result.canonical
            base.append(plain_makespan_solve(graph))
        med, base_med = statistics.median(ours), statistics.median(base)
        print(
            f"{n:>8} {len(graphs):>8} {1e3 * med:>10.2f} {1e3 * percentile(ours, 0.9):>8.2f} "
            f"{1e3 * max(ours):>8.2f} {optimal:>8} {1e3 * base_med:>19.2f} {med / base_med:>6.2f}"
        )


if __name__ == "__main__":
    main()

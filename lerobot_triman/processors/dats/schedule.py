"""Dependency-Aware Tri-Arm Scheduling (paper, Sec. III-D), solved with OR-Tools CP-SAT.

    min C_max  s.t.  C_max >= e_j,  e_j = s_j + d_j,  e_p <= s_j for p in P_j,
                     NoOverlap(Q_α) for every arm and extra resource α,  s_j, e_j, C_max in Z>=0.

All quantities are ticks of 0.01 s. Among the optimal schedules one is returned canonically, so the result depends
only on the graph: with C_max fixed at C*, each start in raw order is made as early as possible (toward the raw
order), one at a time. The makespan is solved by CP-SAT's parallel portfolio (its proof of optimality is much
faster than one worker's on hard instances); the one-variable tie-break solves use a single worker.

Status of a schedule (what was proven):
- "OPTIMAL": C*_max is proven minimal;
- "FEASIBLE": a limit ended the search after it found a schedule; `bound` is the proven lower bound;
- "UNKNOWN" (CP-SAT's name): a limit ended the search before any solution; the result is the repaired raw
  schedule (`list_schedule`) and `bound` the cheap `makespan_lower_bound`.
Only an OPTIMAL schedule whose tie-break also finished is `canonical`.
"""

import time
from collections.abc import Iterable
from dataclasses import dataclass

from ortools.sat.python import cp_model

from .graph import EpisodeGraph, Segment, topological_order


@dataclass(frozen=True)
class Schedule:
    """A retiming map S*_n: scheduled start tick per segment id, with how it was obtained."""

    starts: dict[str, int]
    makespan: int  # C*_max, ticks
    status: str  # "OPTIMAL", "FEASIBLE" or "UNKNOWN" (module docstring)
    bound: int  # proven lower bound on the makespan, ticks
    solve_time_s: float
    canonical: bool  # the canonical tie-break of a proven optimum: depends only on the graph (else it may vary)


def list_schedule(graph: EpisodeGraph) -> dict[str, int]:
    """The raw schedule, repaired: segments in topological raw order, each at its raw start shifted so the episode
    begins at tick 0, or later if a predecessor or one of its resources is still busy. Equals the shifted raw
    schedule whenever that is feasible; always feasible. Used as the solver's hint and as its fallback."""
    origin = min(seg.raw_start_tick for seg in graph.segments)
    free: dict[str, int] = {}
    ends: dict[str, int] = {}
    starts: dict[str, int] = {}
    for seg in topological_order(graph.segments):
        start = max(
            [seg.raw_start_tick - origin] + [ends[p] for p in seg.after] + [free.get(r, 0) for r in seg.occupies]
        )
        starts[seg.id] = start
        ends[seg.id] = start + seg.duration_ticks
        for r in seg.occupies:
            free[r] = ends[seg.id]
    return starts


def earliest_starts(graph: EpisodeGraph, fixed: dict[str, int]) -> dict[str, int]:
    """Lower bounds from precedence alone: ES_j = max(0, ES_p + d_p over p in P_j); fixed starts are exact."""
    earliest: dict[str, int] = {}
    for seg in topological_order(graph.segments):
        bound = max([0] + [earliest[p] + graph.by_id[p].duration_ticks for p in seg.after])
        earliest[seg.id] = fixed.get(seg.id, bound)
    return earliest


def makespan_lower_bound(graph: EpisodeGraph) -> int:
    """max(critical path, busiest resource's total load): a cheap bound, not tight in general."""
    critical = max(start + graph.by_id[sid].duration_ticks for sid, start in earliest_starts(graph, {}).items())
    load: dict[str, int] = {}
    for seg in graph.segments:
        for r in seg.occupies:
            load[r] = load.get(r, 0) + seg.duration_ticks
    return max(critical, *load.values())


class _Model:
    """The CP-SAT model of one episode, re-solved with successive objectives."""

    def __init__(
        self, graph: EpisodeGraph, horizon: int, deadline: float, deterministic_limit: float | None, seed: int
    ):
        self.deadline, self.deterministic_left, self.seed = deadline, deterministic_limit, seed
        self.model = cp_model.CpModel()
        self.start = {}
        ends = {}
        by_resource: dict[str, list[cp_model.IntervalVar]] = {}
        for seg in graph.segments:
            d = seg.duration_ticks
            s = self.model.new_int_var(0, horizon - d, f"s[{seg.id}]")
            interval = self.model.new_fixed_size_interval_var(s, d, f"T[{seg.id}]")
            self.start[seg.id], ends[seg.id] = s, s + d
            for r in seg.occupies:
                by_resource.setdefault(r, []).append(interval)
        for seg in graph.segments:
            for p in seg.after:
                self.model.add(ends[p] <= self.start[seg.id])
        for intervals in by_resource.values():
            if len(intervals) > 1:
                self.model.add_no_overlap(intervals)
        self.makespan = self.model.new_int_var(0, horizon, "C_max")
        self.model.add_max_equality(self.makespan, list(ends.values()))

    def solve(
        self, objective, hint: dict[str, int], num_workers: int = 1
    ) -> tuple[str, int | None, int | None, dict[str, int]]:
        """Minimise `objective` from `hint`: (status name, objective value, bound, starts) or None values."""
        self.model.minimize(objective)
        self.model.clear_hints()
        for sid, var in self.start.items():
            self.model.add_hint(var, hint[sid])
        solver = cp_model.CpSolver()
        solver.parameters.num_workers = num_workers
        solver.parameters.random_seed = self.seed
        solver.parameters.max_time_in_seconds = max(self.deadline - time.perf_counter(), 1e-3)
        if self.deterministic_left is not None:
            solver.parameters.max_deterministic_time = self.deterministic_left
        status = solver.solve(self.model)
        if self.deterministic_left is not None:
            self.deterministic_left = max(self.deterministic_left - solver.response_proto.deterministic_time, 0.0)
        if status in (
            cp_model.INFEASIBLE,
            cp_model.MODEL_INVALID,
        ):  # the hint is feasible: a bug, not bad input
            raise RuntimeError(f"CP-SAT returned {solver.status_name(status)} for a feasible model")
        if status == cp_model.UNKNOWN:  # time limit before any solution
            return "UNKNOWN", None, None, {}
        starts = {sid: solver.value(var) for sid, var in self.start.items()}
        return (
            solver.status_name(status),
            round(solver.objective_value),
            round(solver.best_objective_bound),
            starts,
        )


def schedule(
    graph: EpisodeGraph,
    time_limit_s: float = 30.0,
    *,
    num_workers: int = 8,
    seed: int = 0,
    deterministic_limit: float | None = None,
) -> Schedule:
    """Solve DATS for one validated (acyclic, non-empty) episode graph within `time_limit_s` wall-clock seconds
    and, if given, `deterministic_limit` units of CP-SAT's deterministic time (`max_deterministic_time`, shared
    by all solves; with `num_workers=1` a run that hits it gives the same result on any machine). `num_workers`
    CP-SAT workers search the makespan. A canonical result does not depend on `num_workers` or `seed`."""
    began = time.perf_counter()
    hint = list_schedule(graph)
    hint_makespan = _makespan(graph, hint)
    lower = makespan_lower_bound(graph)
    model = _Model(graph, hint_makespan, began + time_limit_s, deterministic_limit, seed)

    best, makespan, bound, status = hint, hint_makespan, lower, "OPTIMAL"
    if hint_makespan > lower:
        status, value, solver_bound, starts = model.solve(model.makespan, hint, num_workers)
        if value is not None:  # never above the hint: the model's horizon is the hint's makespan
            best, makespan, bound = starts, value, max(lower, solver_bound)
    if status == "OPTIMAL":
        model.model.add(model.makespan <= makespan)
        canonical = _canonicalise(graph, model, best)
    else:
        canonical = None  # the tie-break of an unproven makespan would depend on the run that found it
    starts = best if canonical is None else canonical
    return Schedule(
        starts=starts,
        makespan=_makespan(graph, starts),
        status=status,
        bound=makespan if status == "OPTIMAL" else bound,
        solve_time_s=time.perf_counter() - began,
        canonical=canonical is not None,
    )


def _canonicalise(graph: EpisodeGraph, model: _Model, current: dict[str, int]) -> dict[str, int] | None:
    """Tie-break among schedules of the fixed makespan: the earliest start of each segment in raw order, given
    those before it. Returns None if the time limit ran out first. A start already at its precedence lower bound
    is minimal and needs no solve."""
    fixed: dict[str, int] = {}
    for seg in graph.raw_order:
        if not _all_at_lower_bound(graph, current, fixed, only=[seg]):
            status, _, _, starts = model.solve(model.start[seg.id], current)
            if status != "OPTIMAL":
                return None
            current = starts
        fixed[seg.id] = current[seg.id]
        model.model.add(model.start[seg.id] == current[seg.id])
        if _all_at_lower_bound(graph, current, fixed):
            break
    return current


def _all_at_lower_bound(
    graph: EpisodeGraph, starts: dict[str, int], fixed: dict[str, int], only: Iterable[Segment] | None = None
) -> bool:
    """True when every start (of `only`, else all) equals its precedence lower bound given the fixed starts:
    such starts are already minimal, so no solve can move them earlier."""
    earliest = earliest_starts(graph, fixed)
    return all(starts[seg.id] == earliest[seg.id] for seg in (only if only is not None else graph.segments))


def _makespan(graph: EpisodeGraph, starts: dict[str, int]) -> int:
    return max(starts[seg.id] + seg.duration_ticks for seg in graph.segments)

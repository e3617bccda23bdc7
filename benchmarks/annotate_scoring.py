"""Scoring a proposed sidecar line against the ground truth's: segments, boundaries, orderings, DATS, review edits.

Segments are paired one to one, best overlap first: a proposed and a true segment pair when they share an arm and
overlap for at least half their union. Boundary errors are taken on pairs with the same arms. Orderings are every
(a, b) with b waiting for a, directly or transitively. A reviewer's edits to reach the truth: one per missed or
spurious segment, per wrong arm set, per boundary more than REVIEW_TOL_S off, and per edge between paired segments
that differs in the transitively reduced graphs (a missed segment's edges come with adding it).
"""

import json
from dataclasses import dataclass, field, fields
from itertools import chain

import numpy as np

from lerobot_triman.processors.annotate.edges import closure
from lerobot_triman.processors.dats.annotations import parse_sidecar
from lerobot_triman.processors.dats.audit import audit_episode
from lerobot_triman.processors.dats.schedule import schedule

ARMS = ("L", "R", "O")
REVIEW_TOL_S = 0.1  # a boundary further off than this is one a reviewer moves
ARRAYS = ("segments", "order", "blends_flagged")  # Tally's fields that are counts (summed); the others are lists
CI_METRICS = ("boundary_median_s", "boundary_p95_s", "segment_precision", "segment_recall", "arm_sets_right")


def pair_segments(proposed: list[dict], truth: list[dict]) -> dict[str, str]:
    """True id -> proposed id, one to one, best overlap (share of the union) first."""
    candidates = []
    for g in truth:
        for p in proposed:
            overlap = min(g["end"], p["end"]) - max(g["start"], p["start"])
            union = max(g["end"], p["end"]) - min(g["start"], p["start"])
            if set(g["arms"]) & set(p["arms"]) and union > 0 and overlap >= 0.5 * union:
                candidates.append((overlap / union, g["id"], p["id"]))
    pairs, used = {}, set()
    for _, g, p in sorted(candidates, reverse=True):
        if g not in pairs and p not in used:
            pairs[g] = p
            used.add(p)
    return pairs


def orderings(segments: list[dict], rename: dict[str, str] | None = None) -> set[tuple[str, str]]:
    rename = rename or {}
    after = {rename.get(s["id"], s["id"]): [rename.get(p, p) for p in s["after"]] for s in segments}
    return closure(after)


def reduced(pairs: set[tuple[str, str]]) -> set[tuple[str, str]]:
    """The transitive reduction of a closed order."""
    return {
        (a, b) for a, b in pairs if not any((a, c) in pairs and (c, b) in pairs for _, c in pairs if c not in (a, b))
    }


def graph_of(line: dict):
    episodes, problems = parse_sidecar([json.dumps(line)], "benchmark", ARMS)
    assert episodes, [str(p) for p in problems]
    return episodes[0].graph


def makespan(line: dict, fps: int, samples: int) -> tuple[float, float | None]:
    """DATS duration (s) and co-window coverage of a line (H = 2 s)."""
    graph = graph_of(line)
    audit = audit_episode(
        graph, schedule(graph, num_workers=1), task="", fps=fps, recorded_samples=samples, horizon=2 * fps
    )
    return audit.durations_s["dats"], audit.coverage["dats"]


def with_truths_edges(proposed: list[dict], truth: list[dict], pairs: dict[str, str]) -> dict:
    """The proposed segments (paired ones only) with the truth's edges: a graph whose DATS timeline differs from the
    truth's only by the boundaries."""
    back = {p: g for g, p in pairs.items()}
    kept = [s for s in proposed if s["id"] in back]
    truth_after = {g["id"]: g["after"] for g in truth}
    ids = {s["id"] for s in kept}
    segments = []
    for s in kept:
        after = [pairs[a] for a in truth_after[back[s["id"]]] if a in pairs and pairs[a] in ids]
        segments.append({"id": s["id"], "arms": s["arms"], "start": s["start"], "end": s["end"], "after": after})
    return {"episode_index": 0, "status": "reviewed", "segments": segments}


@dataclass
class Tally:
    """Counts and errors summed over episodes."""

    boundary_s: list[float] = field(default_factory=list)
    segments: np.ndarray = field(default_factory=lambda: np.zeros(3))  # paired, proposed, true
    arms_right: list[bool] = field(default_factory=list)
    order: np.ndarray = field(default_factory=lambda: np.zeros(3))  # right, proposed, true
    makespan_error: list[float] = field(default_factory=list)  # proposal's graph vs the truth's, relative
    boundary_makespan_error: list[float] = field(default_factory=list)  # the truth's edges on proposed segments
    coverage_difference: list[float] = field(default_factory=list)
    flagged: list[bool] = field(default_factory=list)
    matched: list[bool] = field(default_factory=list)
    edits: list[int] = field(default_factory=list)
    blends_flagged: np.ndarray = field(default_factory=lambda: np.zeros(2))  # true blends proposed as flagged, all

    def add(self, proposal, truth: dict, fps: int, samples: int, blend_ids=frozenset(), dats: bool = True) -> None:
        proposed, true = proposal.line["segments"], truth["segments"]
        pairs = pair_segments(proposed, true)
        by_id = {s["id"]: s for s in proposed}
        self.segments += [len(pairs), len(proposed), len(true)]
        edits = len(true) - len(pairs) + len(proposed) - len(pairs)
        for g in true:
            p = by_id.get(pairs.get(g["id"]))
            if p is None:
                continue
            same = set(p["arms"]) == set(g["arms"])
            self.arms_right.append(same)
            edits += not same
            errors = [abs(p["start"] - g["start"]), abs(p["end"] - g["end"])]
            edits += sum(e > REVIEW_TOL_S for e in errors)
            if same:
                self.boundary_s += errors
            if g["id"] in blend_ids:
                self.blends_flagged += [p.get("confidence", 1.0) < 0.5, 1]
        back = {p: g for g, p in pairs.items()}
        found, real = orderings(proposed, back), orderings(true)
        self.order += [len(found & real), len(found), len(real)]
        kept = set(pairs)  # edges of a missed segment come with adding it
        edits += len({e for e in reduced(found) ^ reduced(real) if set(e) <= kept})
        self.edits.append(edits)
        self.flagged.append(proposal.flagged)
        self.matched.append(bool(proposal.matched))
        if proposed and dats:
            span, cover = makespan(proposal.line, fps, samples)
            span_true, cover_true = makespan(truth, fps, samples)
            self.makespan_error.append(span / span_true - 1)
            self.coverage_difference.append((cover or 0) - (cover_true or 0))
            if pairs:
                span_b, _ = makespan(with_truths_edges(proposed, true, pairs), fps, samples)
                self.boundary_makespan_error.append(span_b / span_true - 1)

    @classmethod
    def merged(cls, tallies: list["Tally"]) -> "Tally":
        """One tally of all of `tallies`' episodes."""
        out = cls()
        for f in fields(cls):
            parts = [getattr(t, f.name) for t in tallies]
            setattr(out, f.name, sum(parts, getattr(out, f.name)) if f.name in ARRAYS else list(chain(*parts)))
        return out

    def summary(self) -> dict:
        b = np.array(self.boundary_s) if self.boundary_s else np.array([np.nan])
        paired, proposed, true = self.segments
        right, found, real = self.order

        def median_abs(v):
            return float(np.median(np.abs(v))) if v else float("nan")

        return {
            "boundary_median_s": float(np.median(b)),
            "boundary_p95_s": float(np.percentile(b, 95)),
            "segment_precision": float(paired / max(proposed, 1)),
            "segment_recall": float(paired / max(true, 1)),
            "arm_sets_right": float(np.mean(self.arms_right)) if self.arms_right else float("nan"),
            "ordering_precision": float(right / max(found, 1)),
            "ordering_recall": float(right / max(real, 1)),
            "makespan_error_median": median_abs(self.makespan_error),
            "boundary_makespan_error_median": median_abs(self.boundary_makespan_error),
            "boundary_makespan_error_p95": float(np.percentile(np.abs(self.boundary_makespan_error), 95))
            if self.boundary_makespan_error
            else float("nan"),
            "coverage_difference_mean": float(np.mean(self.coverage_difference)) if self.coverage_difference else 0.0,
            "flagged": float(np.mean(self.flagged)),
            "matched_template": float(np.mean(self.matched)),
            "review_edits_per_episode": float(np.mean(self.edits)),
            "blends_flagged": float(self.blends_flagged[0] / self.blends_flagged[1])
            if self.blends_flagged[1]
            else None,
            "episodes": len(self.edits),
        }


def clustered_ci(groups: list[Tally], seed: int = 0, draws: int = 1000, metrics=CI_METRICS) -> dict[str, list[float]]:
    """95 % bootstrap intervals of `metrics`, resampling whole groups (the recordings of one task share its
    structure, so their errors are not independent)."""
    rng = np.random.default_rng(seed)
    draw = [rng.integers(len(groups), size=len(groups)) for _ in range(draws)]
    rows = [Tally.merged([groups[k] for k in ks]).summary() for ks in draw]
    return {m: [float(v) for v in np.percentile([r[m] for r in rows], [2.5, 97.5])] for m in metrics}

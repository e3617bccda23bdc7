"""One episode's proposed annotation: motions -> segments -> predecessors -> a sidecar line (no I/O).

Segments come from the commanded motion of each arm (`activity`), grouped into multi-arm segments (`grouping`) or
matched to a task template (`templates`); predecessors come from the template, else from the recording's order
(`edges`). What a person should look at is said in the line's `review` list: a template that did not match,
segments of low confidence, and the edges kept only because the recording had that order, with what DATS would
gain if they were removed.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from lerobot_triman.processors.dats.graph import EpisodeGraph, Segment
from lerobot_triman.processors.dats.schedule import schedule
from lerobot_triman.processors.dats.ticks import TICK_S

from .activity import Motion, Thresholds, arm_motions
from .edges import recorded_order, uncertain_edges
from .grouping import Coupling, Proposed, group_motions
from .templates import Template, match


@dataclass(frozen=True)
class ArmStream:
    """An arm's commanded positions (T, C) and which channels are the gripper (C,)."""

    command: np.ndarray
    is_gripper: np.ndarray


@dataclass(frozen=True)
class EpisodeData:
    index: int
    fps: int
    arms: Mapping[str, ArmStream]
    pairs: list[frozenset[str]] | None = None  # per sample, the arms the operator drove (the `teleop.mode` trace)
    fingerprint: Mapping[str, object] | None = None
    timestamps: np.ndarray | None = None  # (T,) s, the episode's clock; None: sample k is at k / fps


def on_uniform_clock(episode: EpisodeData) -> tuple[EpisodeData, float]:
    """The episode on the clock the detector works on, sample k at origin + k / fps, and that origin (s). Where
    frames were dropped (gaps in the timestamps) the commands are interpolated linearly across the gap and the
    mode trace keeps its last value; a clock already uniform is kept as it is."""
    t = episode.timestamps
    if t is None or len(t) < 2:
        return episode, float(t[0]) if t is not None and len(t) else 0.0
    if np.all(np.abs(np.diff(t) * episode.fps - 1) < 0.25):
        return episode, float(t[0])
    grid = t[0] + np.arange(round((t[-1] - t[0]) * episode.fps) + 1) / episode.fps
    arms = {
        arm: ArmStream(np.stack([np.interp(grid, t, c) for c in s.command.T], axis=1), s.is_gripper)
        for arm, s in episode.arms.items()
    }
    pairs = None
    if episode.pairs is not None:
        pairs = [episode.pairs[i] for i in np.searchsorted(t, grid + 1e-9, side="right") - 1]
    return EpisodeData(episode.index, episode.fps, arms, pairs, episode.fingerprint), float(t[0])


@dataclass(frozen=True)
class Settings:
    thresholds: Thresholds = field(default_factory=Thresholds)
    coupling: Coupling = field(default_factory=Coupling)
    low_confidence: float = 0.5  # segments below it are listed for review
    uncertain_s: float = 0.2  # a boundary this uncertain (s) has confidence 0
    solve_time_s: float = 5.0  # CP-SAT limit for the 'what DATS would gain' estimate
    look_shift_s: float = 0.2  # how far a doubtful boundary is moved to see what it changes


@dataclass(frozen=True)
class Proposal:
    line: dict  # the sidecar line
    motions: tuple[Motion, ...]
    matched: bool | None  # None: no template; False: the template did not match
    low_confidence: int  # segments below Settings.low_confidence
    uncertain: int  # edges kept from the recorded order
    makespan_s: float  # DATS on the proposed graph
    makespan_without_uncertain_s: float

    @property
    def flagged(self) -> bool:
        return bool(self.line.get("review"))


def episode_motions(
    episode: EpisodeData, thresholds: Thresholds, counts: Mapping[str, int] | None = None
) -> tuple[list[Motion], str | None]:
    """Every arm's motions (with `counts`, exactly that many per arm), or the reason that many cannot be found."""
    motions = []
    for arm, stream in episode.arms.items():
        allowed = None if episode.pairs is None else np.array([arm in pair for pair in episode.pairs])
        count = None if counts is None else counts[arm]
        found = arm_motions(arm, stream.command, stream.is_gripper, episode.fps, thresholds, allowed, count)
        if found is None:
            return [], f"arm {arm}: the template has {count} segments, but the arm did not move that many times"
        motions += found
    return motions, None


def confidence(segment: Proposed, fps: int, settings: Settings) -> float:
    """0-1: low for a faint motion (peak under twice `move_*`), for uncertain boundaries (noise, tremor), for
    arms coupled only loosely (their cores start and end far apart); under `low_confidence` for a blend's split or
    a count forced to fit a template, which a person should check."""
    score = min(1.0, min(m.peak for m in segment.motions) / 2)
    score = min(score, 1.0 - max(m.uncertainty_s for m in segment.motions) / settings.uncertain_s)
    if any(m.fitted or m.blended for m in segment.motions):
        score = min(score, settings.low_confidence / 2)
    if len(segment.motions) > 1:
        starts, ends = ([m.core[k] for m in segment.motions] for k in (0, 1))
        spread = max(starts) - min(starts) + max(ends) - min(ends)
        score = min(score, 1.0 - spread / (4 * settings.coupling.tolerance_s * fps))
    return round(min(1.0, max(0.0, score)), 2)


def reason(segment: Proposed, fps: int, origin: float = 0.0) -> str:
    parts = []
    for m in segment.motions:
        text = f"{m.arm}'s command moves {origin + m.start / fps:.2f}-{origin + m.end / fps:.2f} s"
        text += "".join(f", gripper {kind} at {origin + t / fps:.2f} s" for t, kind in m.gripper_events)
        if m.uncertainty_s >= 0.05:
            text += f" (boundaries +-{m.uncertainty_s * 1000:.0f} ms: noise {m.noise:.2f} deg)"
        if m.blended:
            text += " (blends into the next motion with no rest between: split at the speed minimum)"
        parts.append(text + (" (split or merged to match the template's count)" if m.fitted else ""))
    if len(segment.motions) > 1:
        parts.append("they start and stop together, so one segment")
    return "; ".join(parts)


def propose(episode: EpisodeData, settings: Settings = Settings(), template: Template | None = None) -> Proposal:
    """The proposed sidecar line of one episode, its times on the episode's own timestamp clock."""
    episode, origin = on_uniform_clock(episode)
    fps, arms = episode.fps, tuple(episode.arms)
    review: list[str] = []
    matched, ids, labels, after = None, None, {}, None
    if template is not None:
        counts = {arm: len(template.sequence(arm)) for arm in arms}
        motions, why = episode_motions(episode, settings.thresholds, counts)
        segments, why = match(template, motions, arms, fps) if why is None else ([], why)
        matched = why is None
        if matched:
            ids = [s.id for s in template.segments]
            labels = {s.id: s.label for s in template.segments if s.label}
            after = {s.id: list(s.after) for s in template.segments}
        else:
            review.append(f"does not match the template: {why}")
    if not matched:
        motions, _ = episode_motions(episode, settings.thresholds)
        segments = group_motions(motions, fps, settings.coupling)
    if not segments:
        return _empty(episode, motions, matched, review)
    ids = ids or _ids(segments)
    spans = [(sid, s.arms, s.start, s.end) for sid, s in zip(ids, segments, strict=True)]
    after = after or recorded_order(spans)
    uncertain = {sid: [] for sid in ids} if matched else uncertain_edges(spans, after)
    records, low = [], []
    for sid, segment in zip(ids, segments, strict=True):
        score = confidence(segment, fps, settings)
        record = {
            "id": sid,
            "arms": list(segment.arms),
            "start": round(origin + segment.start / fps, 6),
            "end": round(origin + segment.end / fps, 6),
            "after": after[sid],
        }
        if sid in labels:
            record["label"] = labels[sid]
        record |= {"confidence": score, "reason": reason(segment, fps, origin)}
        if uncertain[sid]:
            record["uncertain_after"] = uncertain[sid]
        if score < settings.low_confidence:
            low.append(sid)
        records.append(record)
    if low:
        review.append(f"low-confidence segments: {', '.join(low)}")
    full = _makespan(episode.index, records, settings.solve_time_s)
    relaxed = _makespan(episode.index, records, settings.solve_time_s, drop=_uncertain_pairs(records))
    look = look_first(episode.index, records, segments, full, settings)
    count = sum(len(v) for v in uncertain.values())
    if count:
        review.append(
            f"{count} cross-arm edges kept only from the recorded order (uncertain_after): removing them would take "
            f"the DATS timeline from {full:.2f} s to {relaxed:.2f} s"
        )
    line = {
        "episode_index": episode.index,
        "status": "proposed",
        "proposed_by": "template" if matched else "kinematic",
        "segments": records,
    }
    if review:
        line["review"] = review
    if look:
        line["look_first"] = look
    if episode.fingerprint is not None:
        line["fingerprint"] = dict(episode.fingerprint)
    return Proposal(line, tuple(motions), matched, len(low), count, full, relaxed)


def look_first(
    index: int, records: list[dict], segments: list[Proposed], base_s: float, settings: Settings
) -> list[dict]:
    """Where a person should look first, largest change of the DATS timeline first: each low-confidence segment's
    boundaries (the timeline with the segment widened by its boundary uncertainty, at least `look_shift_s`, on
    each side) and each uncertain edge (the timeline without it). Changes in s, signed. Every edge gets its own
    solve: with one segment per arm at a time, an edge with slack in one optimal schedule may still bind."""
    items = []
    for record, segment in zip(records, segments, strict=True):
        sid = record["id"]
        if record["confidence"] < settings.low_confidence:
            shift = max(settings.look_shift_s, *(m.uncertainty_s for m in segment.motions))
            changed = _makespan(index, records, settings.solve_time_s, widen={sid: shift})
            items.append(
                {
                    "segment": sid,
                    "at": "boundaries",
                    "time_s": record["start"],
                    "change_s": round(changed - base_s, 2),
                    "why": _doubt(segment),
                }
            )
        for pred in record.get("uncertain_after", []):
            changed = _makespan(index, records, settings.solve_time_s, drop={(pred, sid)})
            items.append(
                {
                    "segment": sid,
                    "at": "edge",
                    "after": pred,
                    "time_s": record["start"],
                    "change_s": round(changed - base_s, 2),
                    "why": f"does {sid} need {pred} finished? (recorded order only)",
                }
            )
    return sorted(items, key=lambda item: (-abs(item["change_s"]), item["time_s"]))


def _doubt(segment: Proposed) -> str:
    """Why a segment's confidence is low, in words."""
    m = max(segment.motions, key=lambda m: m.uncertainty_s)
    if any(m.fitted for m in segment.motions):
        return "split or merged to fit the template's count"
    if any(m.blended for m in segment.motions):
        return "blends into a neighbour with no rest between: split at the speed minimum"
    if m.uncertainty_s >= 0.05:
        return f"boundaries uncertain by {m.uncertainty_s * 1000:.0f} ms (noise {m.noise:.2f} deg)"
    if min(m.peak for m in segment.motions) < 2:
        return "a faint motion"
    return "its arms start or stop apart"


def _empty(episode: EpisodeData, motions, matched, review) -> Proposal:
    """No arm moved: a line a person must fill in (a sidecar line needs at least one segment, so a placeholder
    covering the whole episode on every arm would be a lie; the line has none and is flagged)."""
    line = {
        "episode_index": episode.index,
        "status": "proposed",
        "proposed_by": "kinematic",
        "segments": [],
        "review": [*review, "no arm moved: annotate this episode by hand, or delete it from the dataset"],
    }
    if episode.fingerprint is not None:
        line["fingerprint"] = dict(episode.fingerprint)
    return Proposal(line, tuple(motions), matched, 0, 0, 0.0, 0.0)


def _ids(segments: list[Proposed]) -> list[str]:
    """'L1', 'R1', 'LO1', ...: the arms and a count per arm set, in time order."""
    seen: dict[str, int] = {}
    ids = []
    for s in segments:
        key = "".join(s.arms)
        seen[key] = seen.get(key, 0) + 1
        ids.append(f"{key}{seen[key]}")
    return ids


def _uncertain_pairs(records: list[dict]) -> set[tuple[str, str]]:
    return {(p, r["id"]) for r in records for p in r.get("uncertain_after", [])}


def _makespan(index: int, records: list[dict], time_limit_s: float, drop=frozenset(), widen=None) -> float:
    """DATS makespan (s) on the proposed graph, without the edges `drop` ((predecessor, id) pairs) and with the
    segments in `widen` ({id: s}) widened by that much on each side."""
    widen = widen or {}
    segments = []
    for r in records:
        after = tuple(p for p in r["after"] if (p, r["id"]) not in drop)
        pad = widen.get(r["id"], 0.0)
        segments.append(Segment(r["id"], tuple(r["arms"]), max(0.0, r["start"] - pad), r["end"] + pad, after))
    graph = EpisodeGraph(index, tuple(segments))
    return round(schedule(graph, time_limit_s=time_limit_s, num_workers=1).makespan * TICK_S, 2)

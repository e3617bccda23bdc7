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


@dataclass(frozen=True)
class Settings:
    thresholds: Thresholds = field(default_factory=Thresholds)
    coupling: Coupling = field(default_factory=Coupling)
    low_confidence: float = 0.5  # segments below it are listed for review
    noisy_rest: float = 20.0  # rest noise (multiples of the settle tolerance) above which boundaries blur
    solve_time_s: float = 5.0  # CP-SAT limit for the 'what DATS would gain' estimate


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
    """0-1: low for a faint motion (peak under twice `move_*`), for noisy rests (boundaries blur by the noise),
    and for arms coupled only loosely (starts and ends far apart)."""
    score = min(1.0, min(m.peak for m in segment.motions) / 2)
    score = min(score, settings.noisy_rest / max(m.noise for m in segment.motions))
    if any(m.fitted for m in segment.motions):  # the template's count was forced: a person should look
        score = min(score, settings.low_confidence / 2)
    if len(segment.motions) > 1:
        spread = (
            max(m.start for m in segment.motions) - segment.start + segment.end - min(m.end for m in segment.motions)
        )
        score = min(score, 1.0 - spread / (4 * settings.coupling.tolerance_s * fps))
    return round(min(1.0, max(0.0, score)), 2)


def reason(segment: Proposed, fps: int) -> str:
    parts = []
    for m in segment.motions:
        text = f"{m.arm}'s command moves {m.start / fps:.2f}-{m.end / fps:.2f} s"
        text += "".join(f", gripper {kind} at {t / fps:.2f} s" for t, kind in m.gripper_events)
        text += f" (rest noise {m.noise:.1f}x the settle tolerance)" if m.noise > 1.5 else ""
        parts.append(text + (" (split or merged to match the template's count)" if m.fitted else ""))
    if len(segment.motions) > 1:
        parts.append("they start and stop together, so one segment")
    return "; ".join(parts)


def propose(episode: EpisodeData, settings: Settings = Settings(), template: Template | None = None) -> Proposal:
    """The proposed sidecar line of one episode."""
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
            "start": round(segment.start / fps, 6),
            "end": round(segment.end / fps, 6),
            "after": after[sid],
        }
        if sid in labels:
            record["label"] = labels[sid]
        record |= {"confidence": score, "reason": reason(segment, fps)}
        if uncertain[sid]:
            record["uncertain_after"] = uncertain[sid]
        if score < settings.low_confidence:
            low.append(sid)
        records.append(record)
    if low:
        review.append(f"low-confidence segments: {', '.join(low)}")
    full, relaxed = _makespans(episode.index, records, settings.solve_time_s)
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
    if episode.fingerprint is not None:
        line["fingerprint"] = dict(episode.fingerprint)
    return Proposal(line, tuple(motions), matched, len(low), count, full, relaxed)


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


def _makespans(index: int, records: list[dict], time_limit_s: float) -> tuple[float, float]:
    """DATS makespan (s) with every proposed edge and without the uncertain ones."""

    def graph(drop_uncertain: bool) -> EpisodeGraph:
        segs = []
        for r in records:
            after = [p for p in r["after"] if not (drop_uncertain and p in r.get("uncertain_after", []))]
            segs.append(Segment(r["id"], tuple(r["arms"]), r["start"], r["end"], tuple(after)))
        return EpisodeGraph(index, tuple(segs))

    full = schedule(graph(False), time_limit_s=time_limit_s, num_workers=1).makespan * TICK_S
    relaxed = schedule(graph(True), time_limit_s=time_limit_s, num_workers=1).makespan * TICK_S
    return round(full, 2), round(relaxed, 2)

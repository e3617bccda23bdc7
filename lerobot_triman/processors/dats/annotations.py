"""Annotation sidecar, format v1: parsing and validation into `EpisodeGraph`s (no file access here).

One JSON object per line, one line per annotated episode (see `annotations.schema.json` and the README):

    {"episode_index": 0, "segments": [
      {"id": "lid", "arms": ["O"], "start": 0.84, "end": 9.20, "after": [], "label": "O positions the lid"}]}

A tool's proposal says so: `"status": "proposed"` (a line without it counts as reviewed, as every hand-written v1
line is), `"proposed_by"`, `"review"` (why a person must look), `"look_first"` (where, ordered by how much each doubt
changes the DATS timeline), and per segment `"confidence"`, `"reason"` and
`"uncertain_after"` (predecessors kept only because the recording had that order).

Every problem is collected, never just the first, each naming the file, line, episode and segment and saying
how to fix it. Errors stop the pipeline; warnings (a predecessor edge the raw recording violates) do not.
"""

import json
import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from .graph import EpisodeGraph, Segment, find_cycle
from .ticks import SNAP_S, TICK_S

FORMAT_VERSION = 1
EPISODE_KEYS = {
    "episode_index",
    "segments",
    "resources",
    "fingerprint",
    "status",
    "proposed_by",
    "review",
    "look_first",
}
LOOK_KEYS = {"segment", "at", "after", "time_s", "change_s", "why"}
SEGMENT_KEYS = {"id", "arms", "start", "end", "after", "label", "resources", "confidence", "reason", "uncertain_after"}
STATUSES = ("proposed", "reviewed")
PROPOSERS = ("kinematic", "template", "vlm")
FINGERPRINT_KEYS = {"num_samples", "action_sha256"}
ROUNDING_OVERLAP_TICKS = 2  # floor/ceil tick rounding can make adjacent raw segments overlap by up to two ticks


@dataclass(frozen=True)
class Problem:
    """One validation finding, located as precisely as the input allows."""

    severity: str  # "error" or "warning"
    message: str
    fix: str
    source: str
    line: int | None = None
    episode: int | None = None
    segment: str | None = None

    def __str__(self) -> str:
        where = self.source + (f":{self.line}" if self.line is not None else "")
        what = [f"episode {self.episode}"] if self.episode is not None else []
        what += [f"segment '{self.segment}'"] if self.segment is not None else []
        context = f" ({', '.join(what)})" if what else ""
        return f"{where}{context}: {self.severity}: {self.message}. Fix: {self.fix}."


@dataclass(frozen=True)
class AnnotatedEpisode:
    graph: EpisodeGraph
    line: int
    status: str = "reviewed"  # "proposed": written by a tool, not yet checked by a person

    @property
    def proposed(self) -> bool:
        return self.status == "proposed"


@dataclass(frozen=True)
class EpisodeFacts:
    """What validation needs to know of a dataset episode."""

    num_samples: int
    fps: int

    @property
    def duration_s(self) -> float:
        return self.num_samples / self.fps


class _Report:
    """Collects problems for one source, filling in the location."""

    def __init__(self, source: str):
        self.source = source
        self.problems: list[Problem] = []

    def error(self, message: str, fix: str, **where) -> None:
        self.problems.append(Problem("error", message, fix, self.source, **where))

    def warning(self, message: str, fix: str, **where) -> None:
        self.problems.append(Problem("warning", message, fix, self.source, **where))


def errors(problems: Iterable[Problem]) -> list[Problem]:
    return [p for p in problems if p.severity == "error"]


def parse_sidecar(
    lines: Iterable[str], source: str, arms: Iterable[str]
) -> tuple[list[AnnotatedEpisode], list[Problem]]:
    """Parse and validate sidecar text lines (blank lines allowed). Returns the episodes that are free of errors
    and every problem found, in line order."""
    arms = tuple(arms)
    report = _Report(source)
    episodes: list[AnnotatedEpisode] = []
    first_line: dict[int, int] = {}
    for number, text in enumerate(lines, start=1):
        if not text.strip():
            continue
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            report.error(
                f"not valid JSON ({exc.msg} at column {exc.colno})",
                "write one JSON object per line",
                line=number,
            )
            continue
        before = len(errors(report.problems))
        graph = _parse_episode(obj, arms, report, number)
        if graph is None:
            continue
        if graph.episode_index in first_line:
            report.error(
                f"episode {graph.episode_index} is annotated twice (first on line {first_line[graph.episode_index]})",
                "keep one line per episode",
                line=number,
                episode=graph.episode_index,
            )
            continue
        first_line[graph.episode_index] = number
        if len(errors(report.problems)) == before:
            episodes.append(AnnotatedEpisode(graph, number, obj.get("status", "reviewed")))
    return episodes, report.problems


def _parse_episode(obj: object, arms: tuple[str, ...], report: _Report, line: int) -> EpisodeGraph | None:
    if not isinstance(obj, dict):
        report.error(f"expected a JSON object, got {_json_type(obj)}", "write one object per episode", line=line)
        return None
    episode = obj.get("episode_index")
    where = {"line": line, "episode": episode if _is_int(episode) else None}
    for key in sorted(set(obj) - EPISODE_KEYS):
        report.error(f"unknown field '{key}'", f"remove it; episode fields are {sorted(EPISODE_KEYS)}", **where)
    if "episode_index" not in obj:
        report.error("missing field 'episode_index'", "add the episode's index in the dataset", **where)
    elif not _is_int(episode) or episode < 0:
        report.error(f"'episode_index' must be an integer >= 0, got {episode!r}", "use the dataset's index", **where)
    resources = _string_list(obj.get("resources", []), "resources", report, where, allow_empty=True)
    for res in resources or []:
        if res in arms:
            report.error(f"resource '{res}' has the name of an arm", "give extra resources other names", **where)
    _check_fingerprint(obj.get("fingerprint"), report, where)
    _check_provenance(obj, report, where)
    raw_segments = obj.get("segments")
    if "segments" not in obj:
        report.error("missing field 'segments'", "add the list of annotated segments", **where)
        return None
    if raw_segments == [] and obj.get("status") == "proposed":
        report.error(
            "the proposal found no motion in this episode",
            "annotate its segments by hand (and set status 'reviewed'), or delete the episode from the dataset",
            **where,
        )
        return None
    if not isinstance(raw_segments, list) or not raw_segments:
        report.error("'segments' must be a non-empty list", "annotate at least one segment", **where)
        return None
    parsed = [_parse_segment(s, i, arms, set(resources or []), report, where) for i, s in enumerate(raw_segments)]
    segments = [s for s in parsed if s is not None]
    named = [s.get("id") for s in raw_segments if isinstance(s, dict) and isinstance(s.get("id"), str)]
    graph_ok = _check_graph(segments, named, report, where)
    if not graph_ok or len(segments) < len(parsed) or resources is None or where["episode"] is None:
        return None
    return EpisodeGraph(episode, tuple(segments), tuple(resources), obj.get("fingerprint"))


def _parse_segment(
    obj: object, position: int, arms: tuple[str, ...], resources: set[str], report: _Report, where: dict
) -> Segment | None:
    if not isinstance(obj, dict):
        report.error(f"segment #{position} must be a JSON object, got {_json_type(obj)}", "see the README", **where)
        return None
    sid = obj.get("id")
    at = {**where, "segment": sid if isinstance(sid, str) else f"#{position}"}
    ok = True
    for key in sorted(set(obj) - SEGMENT_KEYS):
        report.error(f"unknown field '{key}'", f"remove it; segment fields are {sorted(SEGMENT_KEYS)}", **at)
        ok = False
    for key in ("id", "arms", "start", "end"):
        if key not in obj:
            report.error(f"missing field '{key}'", "every segment needs id, arms, start and end", **at)
            ok = False
    if "id" in obj and (not isinstance(sid, str) or not sid):
        report.error(f"'id' must be a non-empty string, got {sid!r}", "name the segment", **at)
        ok = False
    seg_arms = _string_list(obj.get("arms", []), "arms", report, at, allow_empty=False) if "arms" in obj else None
    for arm in seg_arms or []:
        if arm not in arms:
            report.error(f"unknown arm '{arm}'", f"use arm ids {list(arms)} (or change the arm map)", **at)
            ok = False
    seg_res = _string_list(obj.get("resources", []), "resources", report, at, allow_empty=True)
    for res in seg_res or []:
        if res not in resources:
            report.error(f"unknown resource '{res}'", "declare it in the episode's 'resources' list", **at)
            ok = False
    after = _string_list(obj.get("after", []), "after", report, at, allow_empty=True)
    uncertain = _string_list(obj.get("uncertain_after", []), "uncertain_after", report, at, allow_empty=True)
    if after is not None and (extra := sorted(set(uncertain or []) - set(after))):
        report.error(f"'uncertain_after' lists {extra}, which are not in 'after'", "list only predecessors", **at)
        ok = False
    for key in ("label", "reason"):
        if key in obj and not isinstance(obj[key], str):
            report.error(f"'{key}' must be a string, got {_json_type(obj[key])}", f"quote the {key}", **at)
            ok = False
    confidence = obj.get("confidence", 0.0)
    if isinstance(confidence, bool) or not isinstance(confidence, int | float) or not 0 <= confidence <= 1:
        report.error(f"'confidence' must be a number from 0 to 1, got {json.dumps(confidence)}", "e.g. 0.8", **at)
        ok = False
    label = obj.get("label")
    start, end = (_time(obj, key, report, at) for key in ("start", "end"))
    if start is not None and start < 0:
        report.error(f"start {start} s is negative", "times are seconds on the episode's timestamp clock", **at)
        ok = False
    if start is not None and end is not None and start >= 0:
        if end <= start:
            report.error(f"end {end} s is not after start {start} s", "swap or correct the times", **at)
            ok = False
        elif Segment("", (), start, end).duration_ticks < 1:
            report.error(f"segment lasts {end - start:.6f} s, under one {TICK_S} s tick", "merge it", **at)
            ok = False
    if not ok or None in (seg_arms, seg_res, after, uncertain, start, end):
        return None
    return Segment(sid, tuple(seg_arms), float(start), float(end), tuple(after), label, tuple(seg_res))


def _check_graph(segments: list[Segment], named: list[str], report: _Report, where: dict) -> bool:
    """Ids and predecessors against every named segment (`named`, parsed or not); then cycles and raw occupancy
    of the segments that parsed."""
    ok = True
    for sid, count in Counter(named).items():
        if count > 1:
            report.error(
                f"duplicate segment id '{sid}'",
                "give every segment of an episode its own id",
                **where,
                segment=sid,
            )
            ok = False
    for seg in segments:
        for pred in seg.after:
            if pred == seg.id:
                report.error("segment lists itself in 'after'", "remove it", **where, segment=seg.id)
                ok = False
            elif pred not in named:
                report.error(
                    f"predecessor '{pred}' does not exist",
                    f"use one of {sorted(set(named))}",
                    **where,
                    segment=seg.id,
                )
                ok = False
    if not ok or len(segments) < len(named):
        return False
    if cycle := find_cycle(segments):
        report.error(
            f"dependency cycle {' -> '.join(cycle)}",
            "remove one of these 'after' edges",
            **where,
            segment=cycle[0],
        )
        return False
    by_id = {seg.id: seg for seg in segments}
    for i, a in enumerate(segments):
        for b in segments[i + 1 :]:
            shared = sorted(set(a.occupies) & set(b.occupies))
            overlap = min(a.raw_end_tick, b.raw_end_tick) - max(a.raw_start_tick, b.raw_start_tick)
            if shared and overlap > ROUNDING_OVERLAP_TICKS:
                report.error(
                    f"overlaps segment '{b.id}' on {', '.join(shared)} by {overlap * TICK_S:.2f} s in the raw "
                    "recording",
                    "one arm or resource can do one segment at a time: correct the times, or split the segment",
                    **where,
                    segment=a.id,
                )
                ok = False
    for seg in segments:
        for pred in seg.after:
            if by_id[pred].end_s > seg.start_s + SNAP_S:
                report.warning(
                    f"starts at {seg.start_s} s, before its predecessor '{pred}' ends ({by_id[pred].end_s} s) in "
                    "the raw recording; DATS will enforce the edge",
                    "nothing, if the edge is a real task requirement",
                    **where,
                    segment=seg.id,
                )
    return ok


def check_against_dataset(
    episodes: Iterable[AnnotatedEpisode], facts: Mapping[int, EpisodeFacts], source: str
) -> list[Problem]:
    """Problems between the annotations and the dataset: unknown episodes and times past an episode's end."""
    report = _Report(source)
    for ann in episodes:
        where = {"line": ann.line, "episode": ann.graph.episode_index}
        fact = facts.get(ann.graph.episode_index)
        if fact is None:
            report.error(
                f"episode {ann.graph.episode_index} is not in the dataset ({len(facts)} episodes)",
                "check the episode index, or annotate the right dataset",
                **where,
            )
            continue
        for seg in ann.graph.segments:
            if seg.end_s > fact.duration_s + TICK_S + SNAP_S:
                report.error(
                    f"ends at {seg.end_s} s, after the episode's end ({fact.duration_s:.2f} s)",
                    "times are seconds on the episode's own timestamp clock",
                    **where,
                    segment=seg.id,
                )
    return report.problems


def fingerprint_problem(ann: AnnotatedEpisode, actual: Mapping[str, object], source: str) -> Problem | None:
    """An error when the annotation's fingerprint no longer matches the episode it names."""
    expected = ann.graph.fingerprint
    if expected is None or all(expected.get(k) == actual.get(k) for k in FINGERPRINT_KEYS if k in expected):
        return None
    changed = [k for k in sorted(FINGERPRINT_KEYS) if k in expected and expected[k] != actual.get(k)]
    return Problem(
        "error",
        f"fingerprint does not match the dataset's episode ({', '.join(changed)} differ): the episode was "
        "changed, deleted or renumbered since it was annotated",
        "if episodes were deleted or renumbered (lerobot-edit-dataset), carry the lines over by fingerprint with "
        "`lerobot-dats-annotate --repo-id NEW --carry-from OLD_SIDECAR`; if the episode itself changed, re-annotate it",
        source,
        ann.line,
        ann.graph.episode_index,
    )


def _check_provenance(obj: dict, report: _Report, where: dict) -> None:
    """'status', 'proposed_by' and 'review': what wrote the line and whether a person has checked it."""
    if obj.get("status", "reviewed") not in STATUSES:
        report.error(f"'status' must be one of {list(STATUSES)}, got {json.dumps(obj['status'])}", "fix it", **where)
    if "proposed_by" in obj and obj["proposed_by"] not in PROPOSERS:
        report.error(
            f"'proposed_by' must be one of {list(PROPOSERS)}, got {json.dumps(obj['proposed_by'])}", "fix it", **where
        )
    if "review" in obj:
        _string_list(obj["review"], "review", report, where, allow_empty=True)
    look = obj.get("look_first", [])
    if not isinstance(look, list) or not all(_look_item(item) for item in look):
        report.error(
            "'look_first' must be a list of {segment, at: 'boundaries' | 'edge', [after], time_s, change_s, why}",
            "regenerate it with lerobot-dats-annotate, or remove it",
            **where,
        )


def _look_item(item: object) -> bool:
    return (
        isinstance(item, dict)
        and set(item) <= LOOK_KEYS
        and isinstance(item.get("segment"), str)
        and item.get("at") in ("boundaries", "edge")
        and all(
            isinstance(item.get(k), int | float) and not isinstance(item.get(k), bool) for k in ("time_s", "change_s")
        )
        and isinstance(item.get("why", ""), str)
        and isinstance(item.get("after", ""), str)
    )


def idle_arm_problem(ann: AnnotatedEpisode, arm: str, moved: tuple[str, float] | None, source: str) -> Problem:
    """A warning for an arm with recorded streams but no segment in the episode: on the DATS timeline it shows
    the episode's first frame throughout, so whatever it did is left out. `moved`: the arm's vector entry that
    moved furthest from frame 0 and how far (in that entry's units), or None when it has only cameras."""
    if moved is None:
        motion = "it has no vector entries to measure its motion by"
    elif moved[1] == 0:
        motion = "it did not move"
    else:
        motion = f"it moved up to {moved[1]:.4g} from frame 0 in {moved[0]}"
    return Problem(
        "warning",
        f"arm {arm} has no segment: the DATS output shows its first frame for the whole episode ({motion})",
        f"annotate what {arm} does, or ignore this if it only holds still",
        source,
        ann.line,
        ann.graph.episode_index,
    )


def _check_fingerprint(value: object, report: _Report, where: dict) -> None:
    if value is None:
        return
    if not isinstance(value, dict) or not value or set(value) - FINGERPRINT_KEYS:
        report.error(
            f"'fingerprint' must be an object with keys from {sorted(FINGERPRINT_KEYS)}",
            "regenerate it with lerobot-dats, or remove it",
            **where,
        )
        return
    if "num_samples" in value and not _is_int(value["num_samples"]):
        report.error("fingerprint 'num_samples' must be an integer", "regenerate the fingerprint", **where)
    if "action_sha256" in value and not (isinstance(value["action_sha256"], str) and len(value["action_sha256"]) == 64):
        report.error("fingerprint 'action_sha256' must be 64 hex digits", "regenerate the fingerprint", **where)


def _string_list(value: object, key: str, report: _Report, where: dict, *, allow_empty: bool) -> list[str] | None:
    if (
        not isinstance(value, list)
        or not all(isinstance(v, str) and v for v in value)
        or (not value and not allow_empty)
    ):
        need = "a list of non-empty strings" + ("" if allow_empty else ", at least one")
        report.error(f"'{key}' must be {need}, got {json.dumps(value)}", f'write e.g. "{key}": ["L"]', **where)
        return None
    if len(set(value)) != len(value):
        report.error(f"'{key}' repeats an entry: {json.dumps(value)}", "list each entry once", **where)
        return None
    return value


def _time(obj: dict, key: str, report: _Report, where: dict) -> float | None:
    value = obj.get(key)
    if key not in obj:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        report.error(f"'{key}' must be a number of seconds, got {json.dumps(value)}", "write e.g. 1.25", **where)
        return None
    return float(value)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _json_type(value: object) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null"}.get(
        type(value), "a number"
    )


def episode_json(
    graph: EpisodeGraph,
    episode_index: int,
    starts: Mapping[str, int] | None = None,
    ends: Mapping[str, int] | None = None,
    fingerprint: Mapping[str, object] | None = None,
) -> dict:
    """A sidecar line for `graph`, optionally moved to new tick intervals (a retimed episode's own clock)."""
    segments = []
    for seg in graph.segments:
        record = {
            "id": seg.id,
            "arms": list(seg.arms),
            "start": seg.start_s if starts is None else round(starts[seg.id] * TICK_S, 6),
            "end": seg.end_s if ends is None else round(ends[seg.id] * TICK_S, 6),
            "after": list(seg.after),
        }
        if seg.label is not None:
            record["label"] = seg.label
        if seg.resources:
            record["resources"] = list(seg.resources)
        segments.append(record)
    line: dict = {"episode_index": episode_index, "segments": segments}
    if graph.resources:
        line["resources"] = list(graph.resources)
    if fingerprint is not None:
        line["fingerprint"] = dict(fingerprint)
    return line

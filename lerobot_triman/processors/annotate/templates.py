"""Task templates: the structure of a task, which repeats across its episodes while the timing differs (no I/O).

A template file (`meta/dats/templates/<name>.json`) lists the task's segments, for each arm in the order that arm
performs them, with the finish-to-start edges between them:

    {"task": "Put both erasers in the box and close the lid",
     "segments": [{"id": "lid", "arms": ["O"], "label": "O positions the lid", "after": []},
                  {"id": "eraser_l", "arms": ["L"], "after": []}, ...]}

`task` is optional: an episode whose task string equals it uses the template without `--template`. Matching an
episode: per arm, its motions in time order are paired with the template's segments of that arm in list order;
a multi-arm template segment takes the paired motion of each of its arms. The episode then inherits the
template's ids, labels and edges. An episode whose motions do not match (a count per arm, arms that should move
together and did not) gets no forced match: the reason says what differs, and the proposal falls back to the
recording's order for a person to review.
"""

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from lerobot_triman.processors.dats.graph import EpisodeGraph, Segment, find_cycle

from .activity import Motion
from .grouping import Proposed


@dataclass(frozen=True)
class TemplateSegment:
    id: str
    arms: tuple[str, ...]
    after: tuple[str, ...] = ()
    label: str | None = None


@dataclass(frozen=True)
class Template:
    segments: tuple[TemplateSegment, ...]
    task: str | None = None

    def sequence(self, arm: str) -> list[TemplateSegment]:
        """The segments that use `arm`, in the order the arm performs them."""
        return [s for s in self.segments if arm in s.arms]


class TemplateError(ValueError):
    """A template that cannot be used; the message lists every problem."""


def parse_template(obj: object, source: str, arms: Sequence[str]) -> Template:
    """Validate a template's JSON; raises TemplateError naming every problem in `source` and its fix."""
    problems: list[str] = []
    if not isinstance(obj, dict) or not isinstance(obj.get("segments"), list) or not obj["segments"]:
        raise TemplateError(f"{source}: a template is an object with a non-empty 'segments' list (see the README)")
    if set(obj) - {"task", "segments"}:
        problems.append(f"unknown fields {sorted(set(obj) - {'task', 'segments'})}: remove them")
    task = obj.get("task")
    if task is not None and not isinstance(task, str):
        problems.append("'task' must be the episodes' task string")
    segments: list[TemplateSegment] = []
    for i, raw in enumerate(obj["segments"]):
        segment = _parse_segment(raw, i, arms, problems)
        if segment is not None:
            segments.append(segment)
    ids = [s.id for s in segments]
    named = [raw.get("id") for raw in obj["segments"] if isinstance(raw, dict) and isinstance(raw.get("id"), str)]
    if duplicates := sorted({i for i in named if named.count(i) > 1}):
        problems.append(f"duplicate segment ids {duplicates}: give each segment its own id")
    for s in segments:
        if unknown := sorted(set(s.after) - set(ids)):
            problems.append(f"segment '{s.id}': predecessors {unknown} do not exist")
    if not problems and (cycle := find_cycle(_as_segments(segments))):
        problems.append(f"dependency cycle {' -> '.join(cycle)}: remove one of these edges")
    if not problems:
        problems += _order_conflicts(Template(tuple(segments)), arms)
    if problems:
        raise TemplateError(f"{source}: " + "; ".join(problems))
    return Template(tuple(segments), task)


def _parse_segment(raw: object, i: int, arms: Sequence[str], problems: list[str]) -> TemplateSegment | None:
    if not isinstance(raw, dict) or not isinstance(raw.get("id"), str) or not raw["id"]:
        problems.append(f"segment #{i}: must be an object with a non-empty string 'id'")
        return None
    where = f"segment '{raw['id']}'"
    if extra := sorted(set(raw) - {"id", "arms", "after", "label"}):
        problems.append(f"{where}: unknown fields {extra} (segments have id, arms, after, label)")
    seg_arms, after = raw.get("arms"), raw.get("after", [])
    if not isinstance(seg_arms, list) or not seg_arms or any(a not in arms for a in seg_arms):
        problems.append(f"{where}: 'arms' must list arms of {list(arms)}, got {seg_arms!r}")
        return None
    if len(set(seg_arms)) < len(seg_arms):
        problems.append(f"{where}: 'arms' repeats an arm")
    if not isinstance(after, list) or not all(isinstance(a, str) for a in after):
        problems.append(f"{where}: 'after' must be a list of segment ids")
        return None
    label = raw.get("label")
    if label is not None and not isinstance(label, str):
        problems.append(f"{where}: 'label' must be a string")
    return TemplateSegment(raw["id"], tuple(seg_arms), tuple(after), label if isinstance(label, str) else None)


def _as_segments(segments: Iterable[TemplateSegment]) -> list[Segment]:
    return [Segment(s.id, s.arms, 0.0, 1.0, s.after) for s in segments]


def _order_conflicts(template: Template, arms: Sequence[str]) -> list[str]:
    """An edge that points backwards along one arm's list contradicts the order that arm performs them in."""
    problems = []
    for arm in arms:
        position = {s.id: k for k, s in enumerate(template.sequence(arm))}
        for s in template.sequence(arm):
            for p in s.after:
                if p in position and position[p] > position[s.id]:
                    problems.append(f"'{s.id}' waits for '{p}', which arm {arm} performs after it: reorder the list")
    return problems


def template_from_episode(graph: EpisodeGraph, task: str | None = None) -> Template:
    """A reviewed episode's structure as a template: its segments in raw order, with ids, labels and edges."""
    segments = [TemplateSegment(s.id, s.arms, s.after, s.label) for s in graph.raw_order]
    return Template(tuple(segments), task)


def template_json(template: Template) -> dict:
    segments = []
    for s in template.segments:
        record = {"id": s.id, "arms": list(s.arms), "after": list(s.after)}
        if s.label is not None:
            record["label"] = s.label
        segments.append(record)
    return {"task": template.task, "segments": segments} if template.task else {"segments": segments}


def match(
    template: Template, motions: Sequence[Motion], arms: Sequence[str], fps: int
) -> tuple[list[Proposed], str | None]:
    """Pair an episode's motions with the template, arm by arm in order: the template's segments made of the
    paired motions (in template order), or no segments and the reason they do not match."""
    by_arm = {arm: sorted((m for m in motions if m.arm == arm), key=lambda m: m.start) for arm in arms}
    reasons = [
        f"arm {arm}: {len(by_arm[arm])} motions found, the template has {len(template.sequence(arm))}"
        for arm in arms
        if len(by_arm[arm]) != len(template.sequence(arm))
    ]
    if reasons:
        return [], "; ".join(reasons)
    position = {arm: {s.id: k for k, s in enumerate(template.sequence(arm))} for arm in arms}
    matched = []
    for s in template.segments:
        parts = tuple(by_arm[arm][position[arm][s.id]] for arm in sorted(s.arms))
        if len(parts) > 1 and min(p.end for p in parts) <= max(p.start for p in parts):
            spans = ", ".join(f"{p.arm} {p.start / fps:.2f}-{p.end / fps:.2f} s" for p in parts)
            return [], f"template segment '{s.id}' needs {'+'.join(s.arms)} together, but they moved apart ({spans})"
        matched.append(Proposed(parts))
    for arm in arms:
        mine = sorted((p for p in matched if arm in p.arms), key=lambda p: p.start)
        for a, b in itertools.pairwise(mine):
            if a.end > b.start:
                return (
                    [],
                    f"arm {arm}: segments that move together overlap the arm's next motion at {b.start / fps:.2f} s",
                )
    return matched, None

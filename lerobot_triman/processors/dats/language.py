"""LeRobot's language columns on the new clock (`lerobot.datasets.language`: `language_persistent`, the episode's
timestamped rows, the same list on every frame; `language_events`, the rows that fire on that frame).

A moment t of the raw episode (seconds) lies in some segments; each moves it by its piece offset,
Δt·start_j - s̄_j (`construct.Piece`). Where the segments holding t agree (one arm moving, or a multi-arm
segment), or the row's camera names the arm whose segment holds t, t has a place on the new clock; elsewhere (no
segment moves, or two arms moved apart by the schedule) it has none. Then, per row:
- `subtask` rows are rebuilt from the graph: at every output sample where the set of active segments changes,
  one row saying what each arm does (`L: grasp the left eraser | O: hold the lid open`); the source's are replaced;
- rows whose meaning is per episode (`task_aug`, `plan`) are kept, moved to their moment's place or, without
  one, to the next segment start after it (when what they say takes effect);
- other timestamped rows (`motion`, `memory`, ...) and every event row move to their moment's place and are
  dropped, counted, without one.
Rows land on the output sample nearest their place (as stock `lerobot-annotate` snaps rows to frames), so a
timestamp is always a frame's.
Pure: rows in, rows and counts out; `rewrite` reads and writes the columns.
"""

from collections import Counter
from dataclasses import dataclass, field

from .graph import EpisodeGraph, Segment
from .ticks import TICK_S, sample_range

KEPT_STYLES = frozenset({"task_aug", "plan"})  # per episode: kept whatever their moment
REBUILT_STYLE = "subtask"
EPS = 1e-6  # in samples: half-sample ties go to the earlier sample, as the nearest rule of `construct`


@dataclass
class RetimedLanguage:
    """One output episode's language rows, and what became of the source's (counts by style; events without a
    style, such as speech tool calls, count as 'speech')."""

    persistent: list[dict]
    events: dict[int, list[dict]]  # output sample -> rows firing on it
    kept: Counter = field(default_factory=Counter)
    moved: Counter = field(default_factory=Counter)
    dropped: Counter = field(default_factory=Counter)
    replaced: int = 0

    def counts(self) -> dict:
        return {
            "subtask_rows": sum(r["style"] == REBUILT_STYLE for r in self.persistent),
            "replaced_subtask_rows": self.replaced,
            "kept": dict(self.kept),
            "moved": dict(self.moved),
            "dropped": dict(self.dropped),
        }


@dataclass(frozen=True)
class Clock:
    """Where the graph's segments sit on the new clock: `starts` in ticks (the schedule's), output at `fps`."""

    graph: EpisodeGraph
    starts: dict[str, int]
    fps: int
    num_out: int

    def output_samples(self, seg: Segment) -> range:
        start = self.starts[seg.id]
        out = sample_range(start, start + seg.duration_ticks, self.fps)
        return range(min(out.start, self.num_out), min(out.stop, self.num_out))

    def place(self, t_s: float, arm: str | None = None) -> float | None:
        """The new time (s) of raw moment `t_s`, or None where the segments holding it disagree or none does."""
        holding = [s for s in self.graph.segments if s.start_s <= t_s < s.end_s and (arm is None or arm in s.arms)]
        places = {round(t_s + self.starts[s.id] * TICK_S - s.start_s, 9) for s in holding}
        return places.pop() if len(places) == 1 else None

    def next_start(self, t_s: float) -> float:
        """The new time of the first segment starting at or after raw moment `t_s` (else the last output sample)."""
        later = [self.output_samples(s).start for s in self.graph.segments if s.start_s >= t_s]
        return min(later, default=self.num_out - 1) / self.fps

    def sample(self, t_s: float) -> int:
        """The output sample nearest new time `t_s` (ties: the earlier)."""
        return min(max(int(t_s * self.fps + 0.5 - EPS), 0), self.num_out - 1)


def subtask_rows(clock: Clock, arms: tuple[str, ...]) -> list[dict]:
    """A `subtask` row at every output sample where the set of active segments changes, naming each arm's."""
    spans = {s.id: clock.output_samples(s) for s in clock.graph.segments}
    changes = sorted({0, *(k for r in spans.values() for k in (r.start, r.stop) if k < clock.num_out)})
    rows, said = [], None
    for k in changes:
        active = sorted(
            (s for s in clock.graph.segments if k in spans[s.id]), key=lambda s: min(arms.index(a) for a in s.arms)
        )
        text = " | ".join(f"{'+'.join(s.arms)}: {s.label or s.id}" for s in active) or "no arm moves"
        if text != said:
            rows.append(persistent_row(REBUILT_STYLE, text, k / clock.fps))
            said = text
    return rows


def persistent_row(style: str, content: str, timestamp: float) -> dict:
    """A row in LeRobot's field order (`PERSISTENT_ROW_FIELDS`)."""
    return {
        "role": "assistant",
        "content": content,
        "style": style,
        "timestamp": timestamp,
        "camera": None,
        "tool_calls": None,
    }


def retime_language(
    clock: Clock,
    arms: tuple[str, ...],
    persistent: list[dict],
    events: dict[int, list[dict]],
    camera_arms: dict[str, str],
) -> RetimedLanguage:
    """The episode's rows on the new clock: `persistent` (the source's list), `events` by raw sample,
    `camera_arms` the arm of each camera feature (a row's `camera` names the arm whose moment it is)."""
    out = RetimedLanguage(subtask_rows(clock, arms), {})
    for row in persistent:
        style = row.get("style")
        if style == REBUILT_STYLE:
            out.replaced += 1
            continue
        t = float(row["timestamp"])
        place = clock.place(t, camera_arms.get(row.get("camera")))
        if style in KEPT_STYLES:
            at = clock.next_start(t) if place is None else clock.sample(place) / clock.fps
            out.persistent.append({**row, "timestamp": at})
            out.kept[style] += 1
        elif place is None:
            out.dropped[style] += 1
        else:
            out.persistent.append({**row, "timestamp": clock.sample(place) / clock.fps})
            out.moved[style] += 1
    out.persistent.sort(key=lambda r: (r["timestamp"], r.get("style") or "", r.get("role") or ""))
    for raw_sample, rows in sorted(events.items()):
        for row in rows:
            style = row.get("style") or "speech"
            place = clock.place(raw_sample / clock.fps, camera_arms.get(row.get("camera")))
            if place is None:
                out.dropped[style] += 1
                continue
            out.events.setdefault(clock.sample(place), []).append(row)
            out.moved[style] += 1
    return out


def language_totals(counts: list[dict]) -> dict:
    """The episodes' `RetimedLanguage.counts()` summed."""
    total = {"subtask_rows": 0, "replaced_subtask_rows": 0, "kept": Counter(), "moved": Counter(), "dropped": Counter()}
    for c in counts:
        for key, value in c.items():
            total[key] += Counter(value) if isinstance(value, dict) else value
    return {key: dict(v) if isinstance(v, Counter) else v for key, v in total.items()}

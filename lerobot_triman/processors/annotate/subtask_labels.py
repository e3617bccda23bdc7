"""LeRobot's `subtask` rows (`language_persistent`, as stock `lerobot-annotate` writes them) for annotation:
labels for proposed segments (a segment no template names takes the text of the subtask active at its middle,
resolved as LeRobot's renderer resolves it: `active_at`, the latest row at or before) and the spans the review
editor shows."""

import copy

from lerobot.datasets.language_render import active_at


def label_from_subtasks(line: dict, persistent: list[dict]) -> dict:
    """The proposed `line` with each unlabelled segment named by the subtask active at its middle (seconds on
    the episode's clock); unchanged where the episode has no subtask rows."""
    if not any(row.get("style") == "subtask" for row in persistent):
        return line
    out = copy.deepcopy(line)
    for segment in out["segments"]:
        if segment.get("label"):
            continue
        row = active_at((segment["start"] + segment["end"]) / 2, persistent=persistent, style="subtask")
        if row is not None and row.get("content"):
            segment["label"] = row["content"]
    return out


def subtask_spans(persistent: list[dict], end_s: float) -> list[dict]:
    """The subtask rows as spans {start, end, text} (seconds): each lasts until the next one, the last until
    `end_s` (the episode's end)."""
    rows = sorted((r for r in persistent if r.get("style") == "subtask"), key=lambda r: float(r["timestamp"]))
    ends = [float(r["timestamp"]) for r in rows[1:]] + [end_s]
    return [
        {"start": float(r["timestamp"]), "end": end, "text": r.get("content") or ""}
        for r, end in zip(rows, ends, strict=True)
    ]

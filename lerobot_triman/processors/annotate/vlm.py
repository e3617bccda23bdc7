"""The paper's VLM route (Sec. III-C), optional: labels and predecessor relations for the kinematic segments.

The model (any OpenAI-compatible chat endpoint, e.g. a local vLLM server; LeRobot's own `lerobot-annotate` client
is used) sees contact sheets of the cameras with each frame's time burnt in, and the segments found from the
commands (ids, arms, times), and answers JSON: {"segments": [{"id", "label", "after"}]}. The answer is checked like
any sidecar (known ids, no self-loops, no cycles) and never trusted blindly: an answer that fails is reported in
the line's review notes and the kinematic edges stay. The boundaries and arms are the kinematic ones: the model
only names what happened and what must wait for what.
"""

import json
from collections.abc import Sequence
from dataclasses import dataclass

from lerobot_triman.processors.dats.graph import Segment, find_cycle

from .edges import closure

PROMPT = """You annotate one demonstration of a three-arm robot (arms L = left, R = right, O = auxiliary) for a
scheduler that may run segments of different arms at the same time. Task: "{task}".
The demonstration was recorded two arms at a time, so segments that could overlap were done one after another.
These segments were found from the arms' commands (times in seconds; the images show each frame's time):
{segments}
For every segment give a short label (what the arm(s) do) and "after": the ids of the segments that must FINISH
before it can START for the task to succeed (an object must be in place, a support must be held, a lid must be
open). List only what the task requires, not what merely happened earlier. Reply with JSON only:
{{"segments": [{{"id": "...", "label": "...", "after": ["..."]}}]}}"""


@dataclass(frozen=True)
class VlmSettings:
    api_base: str | None = None  # e.g. http://localhost:8000/v1; None: no VLM
    model_id: str = "Qwen/Qwen2.5-VL-7B-Instruct"
    api_key: str = "EMPTY"
    frames_per_second: float = 2.0
    max_new_tokens: int = 1024
    temperature: float = 0.0


def make_client(settings: VlmSettings):
    """LeRobot's OpenAI-compatible client, talking to a server that is already running (none is spawned)."""
    from lerobot.annotations.steerable_pipeline.config import VlmConfig
    from lerobot.annotations.steerable_pipeline.vlm_client import make_vlm_client

    config = VlmConfig(
        backend="openai",
        model_id=settings.model_id,
        api_base=settings.api_base,
        api_key=settings.api_key,
        auto_serve=False,
        max_new_tokens=settings.max_new_tokens,
        temperature=settings.temperature,
    )
    return make_vlm_client(config)


def messages(task: str, line: dict, sheets: Sequence[tuple[str, list[dict]]]) -> list[dict]:
    """One chat: the contact sheets of each camera (name, image blocks), then the question."""
    listed = "\n".join(
        f"- {s['id']}: arms {'+'.join(s['arms'])}, {s['start']:.2f}-{s['end']:.2f} s" for s in line["segments"]
    )
    content: list[dict] = []
    for camera, blocks in sheets:
        content.append({"type": "text", "text": f"Camera {camera}:"})
        content += blocks
    content.append({"type": "text", "text": PROMPT.format(task=task, segments=listed)})
    return [{"role": "user", "content": content}]


def check_answer(answer: object, line: dict) -> tuple[dict[str, dict], list[str]]:
    """The answer's per-segment {label, after} for the line's ids, and every problem with it."""
    ids = [s["id"] for s in line["segments"]]
    if not isinstance(answer, dict) or not isinstance(answer.get("segments"), list):
        return {}, ['the answer is not {"segments": [...]}']
    problems, found = [], {}
    for item in answer["segments"]:
        if not isinstance(item, dict) or item.get("id") not in ids:
            problems.append(f"unknown segment {item.get('id') if isinstance(item, dict) else item!r}")
            continue
        after = item.get("after", [])
        label = item.get("label")
        if not isinstance(after, list) or any(p not in ids or p == item["id"] for p in after):
            problems.append(f"segment {item['id']}: 'after' must list other known ids, got {after!r}")
            continue
        if label is not None and not isinstance(label, str):
            problems.append(f"segment {item['id']}: 'label' must be a string")
            continue
        found[item["id"]] = {"label": label, "after": list(dict.fromkeys(after))}
    if missing := [i for i in ids if i not in found]:
        problems.append(f"no answer for segments {missing}")
    if not problems:
        segments = [Segment(i, ("L",), 0.0, 1.0, tuple(found[i]["after"])) for i in ids]
        if cycle := find_cycle(segments):
            problems.append(f"dependency cycle {' -> '.join(cycle)}")
    return found, problems


def apply_answer(line: dict, found: dict[str, dict]) -> tuple[dict, set[tuple[str, str]]]:
    """The line with the model's labels and edges, and the orderings the kinematic proposal had (directly or
    transitively) that the model's edges no longer imply: concurrency only the model claims."""
    out = json.loads(json.dumps(line))
    before = closure({s["id"]: s["after"] for s in line["segments"]})
    for segment in out["segments"]:
        answer = found[segment["id"]]
        segment["after"] = answer["after"]
        segment.pop("uncertain_after", None)
        if answer["label"]:
            segment["label"] = answer["label"]
    out["proposed_by"] = "vlm"
    return out, before - closure({s["id"]: s["after"] for s in out["segments"]})

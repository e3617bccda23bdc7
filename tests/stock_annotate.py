"""Stock `lerobot-annotate` on a test dataset, its VLM replaced by LeRobot's own `StubVlmClient`.

The stub recognises each prompt by parsing it with the template it was formatted from (LeRobot's
`steerable_pipeline/prompts/*.txt`) and answers from the template's fields alone (VQA boxes also from the frame's
size), so runs are deterministic.
"""

import os
import re
import string
from collections.abc import Callable
from pathlib import Path
from typing import Any
from unittest import mock

from lerobot.annotations.steerable_pipeline.config import AnnotationPipelineConfig, InterjectionsConfig, VlmConfig
from lerobot.annotations.steerable_pipeline.prompts import load as load_prompt
from lerobot.annotations.steerable_pipeline.vlm_client import StubVlmClient
from lerobot.scripts import lerobot_annotate

Fields = dict[str, str]
Messages = list[dict[str, Any]]

SUBTASKS = ("reach for the objects", "move the objects into place", "release them and retract")
PHRASINGS = (
    "please {}",
    "could you {}?",
    "{}, thanks",
    "go ahead and {}",
    "time to {}",
    "I need you to {}",
    "would you {}?",
    "{} now",
    "let's {}",
    "can you {}?",
)


def _subtasks(f: Fields, _: Messages) -> dict[str, Any]:
    """Equal spans over [0, duration]: as many as `min_subtask_seconds` allows, 2 to 3 (within `max_steps`)."""
    duration = float(f["episode_duration"])
    n = max(2, min(len(SUBTASKS), int(f["max_steps"]), int(duration // float(f["min_subtask_seconds"]))))
    bounds = [round(duration * i / n, 3) for i in range(n + 1)]
    return {"subtasks": [{"text": SUBTASKS[i], "start": bounds[i], "end": bounds[i + 1]} for i in range(n)]}


def _memory(f: Fields, _: Messages) -> dict[str, Any]:
    prior = "" if f["prior_memory"] == "(none)" else f["prior_memory"] + " "
    return {"memory": f"{prior}I finished: {f['completed_subtask']}."}


def _vqa(f: Fields, messages: Messages) -> dict[str, Any]:
    """A question of the asked type; boxes and points inside the frame it was shown."""
    w, h = next(b["image"] for m in messages for b in m["content"] if b.get("type") == "image").size
    question, answer = {
        "bbox": (
            "Where is the gripper?",
            {
                "detections": [
                    {"label": "gripper", "bbox_format": "xyxy", "bbox": [w // 4, h // 4, 3 * w // 4, 3 * h // 4]}
                ]
            },
        ),
        "keypoint": (
            "Where is the gripper tip?",
            {"label": "gripper tip", "point_format": "xy", "point": [w // 2, h // 2]},
        ),
        "count": ("How many grippers are visible?", {"label": "gripper", "count": 1}),
        "attribute": ("What colour is the table?", {"label": "table", "attribute": "color", "value": "gray"}),
        "spatial": (
            "Where is the gripper relative to the table?",
            {"subject": "gripper", "relation": "above", "object": "table"},
        ),
    }[f["question_type"]]
    return {"question": question, "answer": answer}


ANSWERS: dict[str, Callable[[Fields, Messages], dict[str, Any]]] = {
    "plan_video_task": lambda f, m: {"task": "carry out the demonstrated manipulation task"},
    "plan_task_rephrasings": lambda f, m: {"rephrasings": [p.format(f["base_task"]) for p in PHRASINGS[: int(f["n"])]]},
    "plan_subtask_describe": lambda f, m: {"description": f"The robot moves its arms to {f['episode_task']}."},
    "plan_subtasks": _subtasks,
    "plan_memory": _memory,
    "interjections_initial_speech": lambda f, m: {"text": "Got it."},
    "interjections_interjection": lambda f, m: {
        "interjection": f"Now {f['next_subtask']}, please.",
        "speech": "On it.",
    },
    "vqa": _vqa,
}


def _template_pattern(name: str) -> re.Pattern[str]:
    """A regex matching prompt `name` as the modules send it, with one group per placeholder. Braces match
    escaped or not: the placeholder-free `plan_video_task` is sent unformatted, its `{{` intact."""
    parts, seen = [], set()
    for literal, field, _, _ in string.Formatter().parse(load_prompt(name)):
        parts.append(re.escape(literal).replace(r"\{", r"\{\{?").replace(r"\}", r"\}\}?"))
        if field is not None:
            parts.append(f"(?P={field})" if field in seen else f"(?P<{field}>.*?)")
            seen.add(field)
    return re.compile("".join(parts), re.DOTALL)


def _responder() -> Callable[[Messages], dict[str, Any]]:
    patterns = {name: _template_pattern(name) for name in ANSWERS}

    def respond(messages: Messages) -> dict[str, Any]:
        text = "\n".join(b["text"] for m in messages for b in m["content"] if b.get("type") == "text")
        for name, pattern in patterns.items():
            if match := pattern.search(text):
                return ANSWERS[name](match.groupdict(), messages)
        raise ValueError(f"stub VLM: no template matches the prompt ...{text[-300:]!r}")

    return respond


def annotate_with_stub_vlm(root: Path, *, seed: int = 1729) -> None:
    """Run stock `lerobot-annotate` (lerobot.scripts.lerobot_annotate.annotate) in this process on the LeRobot
    dataset at `root`, with its VLM replaced at the network boundary by LeRobot's own StubVlmClient: every module
    on, offline, nothing pushed, no server started. Rewrites `root`'s data shards and meta/info.json in place and
    leaves LeRobot's staging tree in `root/.annotate_staging`."""
    cfg = AnnotationPipelineConfig(
        root=Path(root),
        seed=seed,
        vlm=VlmConfig(auto_serve=False),  # never reached (make_vlm_client is replaced); fail fast if it were
        # Interjections sit at subtask boundaries later than this (default 2 s, past the end of a 2 s episode).
        interjections=InterjectionsConfig(interjection_min_t=0.0),
    )
    stub = StubVlmClient(_responder())
    with (
        mock.patch.dict(os.environ, {"HF_HUB_OFFLINE": "1"}),
        mock.patch.object(lerobot_annotate, "make_vlm_client", return_value=stub) as make_vlm_client,
    ):
        lerobot_annotate.annotate(cfg)  # parser.wrap passes an AnnotationPipelineConfig straight through
    make_vlm_client.assert_called_once_with(cfg.vlm)

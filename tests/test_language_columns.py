"""A source annotated by stock `lerobot-annotate` (its VLM a stub, `tests/stock_annotate.py`) retimed by
lerobot-dats: its language columns on the new clock, checked against what each output frame shows (every arm's
state encodes its raw frame index), loaded by stock LeRobot and rendered by its message processor."""

import json

import numpy as np
import pytest
from lerobot.configs.recipe import MessageTurn, TrainingRecipe
from lerobot.datasets.language import LANGUAGE_EVENTS, LANGUAGE_PERSISTENT
from lerobot.datasets.language_render import active_at
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.lerobot_types import TransitionKey
from lerobot.processor.render_messages_processor import RenderMessagesStep

from .conftest import ARM_PREFIXES, JOINTS, lid_eraser_episode, run_dats, write_dataset, write_sidecar
from .stock_annotate import annotate_with_stub_vlm

FPS = 50
CAMERA_ARM = {f"observation.images.{p}wrist": arm for arm, p in ARM_PREFIXES.items()}


@pytest.fixture(scope="session")
def annotated(tmp_path_factory):
    """Two LidEraser episodes whose language columns stock lerobot-annotate wrote, and their DATS retiming."""
    root = tmp_path_factory.mktemp("language") / "raw"
    write_dataset(root, [400, 400])
    write_sidecar(root, [lid_eraser_episode(0), lid_eraser_episode(1)])
    annotate_with_stub_vlm(root)
    out = root.parent / "raw_dats"
    assert run_dats(root, out) == 0
    return root, out


def raw_index(state: np.ndarray, arm: str) -> int:
    """The raw frame an output frame shows of `arm` (conftest's `arm_value`: arm * 10000 + raw index)."""
    n = list(ARM_PREFIXES).index(arm)
    return round(float(state[n * len(JOINTS)])) - n * 10000


def frames(root):
    ds = LeRobotDataset("local/raw", root=root)
    return ds, [ds[k] for k in range(len(ds))]


def test_stock_lerobot_annotate_wrote_every_kind_of_row(annotated):
    """The fixture's premise: the source has subtask, plan and memory rows and events of several styles."""
    _, items = frames(annotated[0])
    styles = {r["style"] for r in items[0][LANGUAGE_PERSISTENT]}
    assert {"subtask", "plan", "memory"} <= styles
    assert {r["style"] for item in items for r in item[LANGUAGE_EVENTS]} >= {"interjection", "vqa"}


def test_the_subtask_at_every_output_frame_is_what_each_arm_shows_then(annotated):
    """At each output frame, each arm the subtask row names shows a raw frame inside that segment, and each arm it
    leaves out shows none inside any of its segments (one sample of slack at the boundaries)."""
    _, items = frames(annotated[1])
    segments = {s.get("label") or s["id"]: s for s in lid_eraser_episode()["segments"]}
    for item in items:
        row = active_at(float(item["timestamp"]), persistent=item[LANGUAGE_PERSISTENT], style="subtask")
        named = (
            dict(part.split(": ", 1) for part in row["content"].split(" | "))
            if row["content"] != "no arm moves"
            else {}
        )
        for arm in ARM_PREFIXES:
            shown = raw_index(item["observation.state"].numpy(), arm) / FPS
            inside = [s for s in segments.values() if arm in s["arms"] and s["start"] < shown < s["end"] - 1 / FPS]
            if arm in named:
                seg = segments[named[arm]]
                assert seg["start"] - 1 / FPS <= shown <= seg["end"] + 1 / FPS, (item["index"], arm, row)
            else:
                assert not inside, (item["index"], arm, row)


def test_events_move_with_the_frame_they_fire_on_and_the_rest_are_counted(annotated):
    source, out = annotated
    _, raw_items = frames(source)
    _, out_items = frames(out)
    fired = {}  # (episode, row) -> the raw frames it fires on (the stub repeats some answers)
    for item in raw_items:
        for r in item[LANGUAGE_EVENTS]:
            fired.setdefault((int(item["episode_index"]), json.dumps(r, sort_keys=True)), []).append(
                int(item["frame_index"])
            )
    moved = 0
    for item in out_items:
        for r in item[LANGUAGE_EVENTS]:
            raw = fired[(int(item["episode_index"]), json.dumps(r, sort_keys=True))]
            arms = [CAMERA_ARM[r["camera"]]] if r.get("camera") else list(ARM_PREFIXES)
            shown = [raw_index(item["observation.state"].numpy(), arm) for arm in arms]
            assert min(abs(s - i) for s in shown for i in raw) <= 1, (r, raw, shown)
            moved += 1
    report = json.loads((out / "meta/dats/report.json").read_text())["language"]
    events = sum(len(item[LANGUAGE_EVENTS]) for item in raw_items)
    assert moved + sum(n for s, n in report["dropped"].items() if s in ("interjection", "vqa", "speech")) == events
    assert report["kept"].get("plan", 0) >= 2  # one per episode at least
    assert report["replaced_subtask_rows"] > 0 and report["subtask_rows"] > 0


def test_stock_lerobot_renders_the_new_subtask_rows_into_messages(annotated):
    _, items = frames(annotated[1])
    recipe = TrainingRecipe(
        messages=[
            MessageTurn(role="user", content="${task}", stream="high_level"),
            MessageTurn(role="assistant", content="${subtask}", stream="high_level", target=True),
        ]
    )
    step = RenderMessagesStep(recipe)
    item = items[len(items) // 3]
    data = {k: item[k] for k in (LANGUAGE_PERSISTENT, LANGUAGE_EVENTS, "timestamp", "index", "task")}
    rendered = step({TransitionKey.COMPLEMENTARY_DATA: data})[TransitionKey.COMPLEMENTARY_DATA]
    expected = active_at(float(item["timestamp"]), persistent=item[LANGUAGE_PERSISTENT], style="subtask")["content"]
    assert [m["content"] for m in rendered["messages"]][-1] == expected
    assert ": " in expected  # an arm and what it does


def test_lerobot_dats_annotate_names_its_segments_by_the_subtask_rows(annotated, tmp_path):
    """Each proposed segment is named by the LeRobot subtask active at its middle (on the raw clock)."""
    from lerobot_triman.scripts.lerobot_dats_annotate import main as annotate

    source = annotated[0]
    proposed = tmp_path / "proposed.jsonl"
    assert annotate(["--repo-id", "local/raw", "--root", str(source), "--output", str(proposed)]) == 0
    _, items = frames(source)
    first = {int(item["episode_index"]): item for item in reversed(items)}  # each episode's first frame
    for line in map(json.loads, proposed.read_text().splitlines()):
        persistent = first[line["episode_index"]][LANGUAGE_PERSISTENT]
        for segment in line["segments"]:
            middle = (segment["start"] + segment["end"]) / 2
            assert segment["label"] == active_at(middle, persistent=persistent, style="subtask")["content"]
    assert {s["label"] for line in map(json.loads, proposed.read_text().splitlines()) for s in line["segments"]} <= {
        r["content"] for item in first.values() for r in item[LANGUAGE_PERSISTENT] if r["style"] == "subtask"
    }


def test_the_review_editor_gets_the_datasets_subtask_rows_as_spans(annotated):
    from lerobot_triman.processors.dats.arm_map import DEFAULT_ARM_MAP
    from lerobot_triman.processors.dats.source import open_source
    from lerobot_triman.review.session import ReviewSession

    root = annotated[0]
    session = ReviewSession(open_source("local/raw", root), root / "meta/dats/annotations.jsonl", DEFAULT_ARM_MAP)
    _, items = frames(root)
    rows = sorted((r for r in items[0][LANGUAGE_PERSISTENT] if r["style"] == "subtask"), key=lambda r: r["timestamp"])
    spans = session.episode(0)["subtasks"]
    assert [(s["start"], s["text"]) for s in spans] == [(pytest.approx(r["timestamp"]), r["content"]) for r in rows]
    assert [s["end"] for s in spans[:-1]] == [s["start"] for s in spans[1:]]
    assert spans[-1]["end"] == pytest.approx(session.episode(0)["num_samples"] / FPS, abs=1 / FPS)


def test_the_sources_tools_are_kept_with_one_worker_or_several(annotated):
    source, out = annotated
    tools = json.loads((source / "meta/info.json").read_text())["tools"]
    assert tools and json.loads((out / "meta/info.json").read_text())["tools"] == tools
    merged = out.parent / "raw_dats_2"
    assert run_dats(source, merged, "--num-workers", "2") == 0  # LeRobot's aggregate_datasets merges the shards
    assert json.loads((merged / "meta/info.json").read_text())["tools"] == tools
    _, items = frames(merged)
    assert {r["style"] for r in items[0][LANGUAGE_PERSISTENT]} >= {"subtask", "plan", "task_aug"}

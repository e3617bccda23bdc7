"""Sidecar validation: one test per rule, each asserting the message names the problem and where it is."""

import copy
import itertools
import json
from pathlib import Path

import jsonschema
import pytest

from lerobot_triman.processors.dats.annotations import (
    EpisodeFacts,
    check_against_dataset,
    errors,
    fingerprint_problem,
    parse_sidecar,
)
from lerobot_triman.processors.dats.source import actions_fingerprint

from .conftest import lid_eraser_episode

ARMS = ("L", "R", "O")
SCHEMA = json.loads((Path(__file__).parents[1] / "lerobot_triman/processors/dats/annotations.schema.json").read_text())


def parse(*episodes, raw_lines=()):
    lines = [json.dumps(e) for e in episodes] + list(raw_lines)
    return parse_sidecar(lines, "ann.jsonl", ARMS)


def only_error(*episodes, raw_lines=()):
    _, problems = parse(*episodes, raw_lines=raw_lines)
    errs = errors(problems)
    assert len(errs) == 1, [str(p) for p in problems]
    return errs[0]


def edited(change):
    episode = copy.deepcopy(lid_eraser_episode())
    change(episode, {s["id"]: s for s in episode["segments"]})
    return episode


def test_valid_sidecar_parses_into_graphs_and_matches_the_schema():
    episodes, problems = parse(lid_eraser_episode(0), lid_eraser_episode(1))
    assert problems == []
    graph = episodes[0].graph
    assert [s.id for s in graph.segments] == ["lid", "eraser_l", "eraser_r", "place_l", "place_r"]
    assert graph.by_id["lid"].raw_start_tick == 84 and graph.by_id["place_r"].after == (
        "lid",
        "eraser_r",
        "place_l",
    )
    assert episodes[1].line == 2
    jsonschema.validate(lid_eraser_episode(), SCHEMA)


def test_non_json_line():
    err = only_error(lid_eraser_episode(), raw_lines=['{"episode_index": 1, "segments": ['])
    assert err.line == 2 and "not valid JSON" in err.message
    assert str(err).startswith("ann.jsonl:2: error: not valid JSON")


def test_unknown_and_missing_fields():
    def change(ep, seg):
        ep["notes"] = "x"
        seg["lid"]["colour"] = "red"
        del seg["eraser_l"]["end"]

    _, problems = parse(edited(change))
    texts = [str(p) for p in errors(problems)]
    assert any("unknown field 'notes'" in t for t in texts)
    assert any("segment 'lid'" in t and "unknown field 'colour'" in t for t in texts)
    assert any("segment 'eraser_l'" in t and "missing field 'end'" in t for t in texts)
    assert len(texts) == 3  # every problem at once
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(edited(change), SCHEMA)


def test_missing_episode_index_and_segments():
    _, problems = parse({"segments": lid_eraser_episode()["segments"]}, {"episode_index": 3})
    texts = [str(p) for p in errors(problems)]
    assert any(t.startswith("ann.jsonl:1") and "missing field 'episode_index'" in t for t in texts)
    assert any(t.startswith("ann.jsonl:2 (episode 3)") and "missing field 'segments'" in t for t in texts)


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("arms", "L", "'arms' must be a list"),
        ("arms", [], "at least one"),
        ("start", "0.5", "'start' must be a number"),
        ("start", True, "'start' must be a number"),
        ("after", "lid", "'after' must be a list"),
        ("label", 3, "'label' must be a string"),
        ("id", "", "'id' must be a non-empty string"),
    ],
)
def test_wrong_types(field, value, expected):
    _, problems = parse(edited(lambda ep, seg: seg["eraser_l"].__setitem__(field, value)))
    (err,) = [p for p in problems if expected in p.message]
    assert err.line == 1 and err.episode == 0
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(edited(lambda ep, seg: seg["eraser_l"].__setitem__(field, value)), SCHEMA)


def test_wrong_episode_index_type():
    err = only_error({**lid_eraser_episode(), "episode_index": "0"})
    assert "'episode_index' must be an integer" in err.message


def test_duplicate_segment_ids():
    _, problems = parse(edited(lambda ep, seg: seg["eraser_r"].__setitem__("id", "eraser_l")))
    texts = [str(p) for p in errors(problems)]
    assert any("segment 'eraser_l'" in t and "duplicate segment id 'eraser_l'" in t for t in texts)
    assert any("segment 'place_r'" in t and "predecessor 'eraser_r' does not exist" in t for t in texts)


def test_unknown_arm_and_resource():
    def change(ep, seg):
        seg["lid"]["arms"] = ["X"]
        seg["eraser_l"]["resources"] = ["tool"]

    _, problems = parse(edited(change))
    texts = [str(p) for p in errors(problems)]
    assert any("segment 'lid'" in t and "unknown arm 'X'" in t for t in texts)
    assert any("segment 'eraser_l'" in t and "unknown resource 'tool'" in t for t in texts)


def test_declared_resource_is_accepted():
    def change(ep, seg):
        ep["resources"] = ["tool"]
        seg["eraser_l"]["resources"] = ["tool"]

    episodes, problems = parse(edited(change))
    assert problems == [] and episodes[0].graph.by_id["eraser_l"].occupies == ("L", "tool")


def test_negative_start():
    err = only_error(edited(lambda ep, seg: seg["lid"].__setitem__("start", -0.5)))
    assert err.segment == "lid" and "negative" in err.message


def test_end_not_after_start():
    err = only_error(edited(lambda ep, seg: seg["eraser_l"].__setitem__("end", 3.40)))
    assert err.segment == "eraser_l" and "end 3.4 s is not after start 3.4 s" in err.message


def test_missing_predecessor():
    err = only_error(edited(lambda ep, seg: seg["place_l"].__setitem__("after", ["lid", "eraser"])))
    assert err.segment == "place_l" and "predecessor 'eraser' does not exist" in err.message


def test_dependency_cycle_is_printed():
    def change(ep, seg):
        seg["lid"]["after"] = ["place_r"]

    err = only_error(edited(change))
    assert "dependency cycle" in err.message
    cycle = err.message.split("dependency cycle ")[1].split(" -> ")
    after = {s["id"]: s["after"] for s in edited(change)["segments"]}
    assert cycle[0] == cycle[-1] and len(cycle) > 2
    assert all(a in after[b] for a, b in itertools.pairwise(cycle))


def test_self_dependency():
    err = only_error(edited(lambda ep, seg: seg["lid"].__setitem__("after", ["lid"])))
    assert "lists itself" in err.message


def test_same_episode_twice():
    err = only_error(lid_eraser_episode(4), lid_eraser_episode(4))
    assert err.line == 2 and "episode 4 is annotated twice (first on line 1)" in err.message


def test_raw_overlap_on_one_arm_beyond_rounding():
    def change(ep, seg):
        seg["place_r"]["start"], seg["place_r"]["after"] = 5.0, []

    err = only_error(edited(change))
    assert err.segment == "eraser_r" and "overlaps segment 'place_r' on R by 0.60 s" in err.message


@pytest.mark.parametrize(("eraser_l_end", "overlap_ticks"), [(4.505, 2), (4.52, 3)])
def test_raw_overlap_on_one_arm_allows_two_ticks_of_rounding(eraser_l_end, overlap_ticks):
    """eraser_r, moved onto L, starts at 4.495 s (tick 449); eraser_l ends at tick 451 or 452."""

    def change(ep, seg):
        seg["eraser_l"]["end"] = eraser_l_end
        seg["eraser_r"]["start"] = 4.495
        seg["eraser_r"]["arms"] = ["L"]
        seg["place_r"]["arms"] = ["L"]
        seg["place_l"]["start"], seg["place_l"]["end"] = 7.5, 8.0

    _, problems = parse(edited(change))
    if overlap_ticks <= 2:
        assert errors(problems) == []
    else:
        (err,) = errors(problems)
        assert err.segment == "eraser_l" and "overlaps segment 'eraser_r' on L by 0.03 s" in err.message


def test_segment_that_rounds_to_no_tick():
    """[floor(start/Δt), ceil(end/Δt)) is empty only within LeRobot's 1e-4 s tolerance of one tick boundary; any
    longer segment inside a tick keeps that whole tick."""
    err = only_error(edited(lambda ep, seg: seg["eraser_l"].__setitem__("end", 3.40005)))
    assert err.segment == "eraser_l" and err.line == 1
    assert "segment lasts 0.000050 s, under one 0.01 s tick" in err.message and err.fix == "merge it"
    episodes, problems = parse(edited(lambda ep, seg: seg["eraser_l"].__setitem__("end", 3.403)))
    assert problems == [] and episodes[0].graph.by_id["eraser_l"].duration_ticks == 1


def test_edge_violated_by_the_raw_recording_is_a_warning():
    """The paper's ToteCards case: DATS enforces the edge even though the raw overlap violates it."""
    episodes, problems = parse(edited(lambda ep, seg: seg["eraser_r"].__setitem__("after", ["place_l"])))
    assert errors(problems) == [] and len(episodes) == 1
    (warning,) = problems
    assert warning.severity == "warning" and warning.segment == "eraser_r"
    assert "before its predecessor 'place_l' ends" in warning.message


def test_episode_not_in_dataset_and_end_beyond_duration():
    episodes, _ = parse(lid_eraser_episode(0), lid_eraser_episode(7))
    facts = {0: EpisodeFacts(num_samples=350, fps=50)}  # 7.0 s: place_r ends at 7.4 s
    problems = check_against_dataset(episodes, facts, "ann.jsonl")
    texts = [str(p) for p in problems]
    assert any("episode 7 is not in the dataset" in t and t.startswith("ann.jsonl:2") for t in texts)
    assert any("segment 'place_r'" in t and "after the episode's end (7.00 s)" in t for t in texts)
    assert len(texts) == 2


def test_end_one_tick_past_the_episode_is_allowed():
    episodes, _ = parse(lid_eraser_episode(0))  # place_r ends at 7.40 s
    assert check_against_dataset(episodes, {0: EpisodeFacts(num_samples=739, fps=100)}, "a") == []
    assert len(check_against_dataset(episodes, {0: EpisodeFacts(num_samples=738, fps=100)}, "a")) == 1


def test_fingerprint_mismatch_is_caught():
    import numpy as np

    actions = np.arange(42, dtype=np.float32).reshape(2, 21)
    fingerprint = actions_fingerprint(actions)
    episodes, problems = parse({**lid_eraser_episode(0), "fingerprint": fingerprint})
    assert problems == []
    assert fingerprint_problem(episodes[0], actions_fingerprint(actions), "a") is None
    problem = fingerprint_problem(episodes[0], actions_fingerprint(actions[:1]), "a")
    assert problem is not None and "num_samples" in problem.message and "action_sha256" in problem.message


def test_malformed_fingerprint():
    err = only_error({**lid_eraser_episode(0), "fingerprint": {"hash": "abc"}})
    assert "'fingerprint' must be an object" in err.message

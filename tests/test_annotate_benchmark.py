"""The annotation benchmark's own parts: the out-of-sample generator's ground truth and the scoring."""

import copy
import json
import sys
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from lerobot_triman.processors.dats.annotations import errors, parse_sidecar

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
import human_motion
from annotate_scoring import Tally, clustered_ci, pair_segments

QUIET = human_motion.Conditions(noise_deg=0, drift_deg_s=0, tremor_deg=0, jitter=0, drop=0, repeat=0)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000))
def test_the_truth_covers_every_motion_and_is_a_valid_sidecar(seed):
    """On the clean command, no arm moves (faster than 0.5 deg/s) outside its true segments, every segment moves,
    and the truth parses as a sidecar without error."""
    task = human_motion.random_task(np.random.default_rng(seed))
    ep = human_motion.episode(task, seed, QUIET)
    _, problems = parse_sidecar([json.dumps(ep.truth)], "truth", human_motion.ARMS)
    assert not errors(problems)
    t = ep.timestamps
    for arm in human_motion.ARMS:
        speed = np.abs(np.gradient(ep.commands[arm], t, axis=0)).max(axis=1)
        inside = np.zeros(len(t), bool)
        for s in ep.truth["segments"]:
            if arm in s["arms"]:
                span = (t >= s["start"]) & (t < s["end"])
                inside |= span
                assert speed[span].max() > 1.0
        assert speed[~inside].max(initial=0.0) <= 0.5


def test_dropped_frames_leave_gaps_and_blends_share_a_boundary():
    conditions = human_motion.Conditions(drop=0.05, blend=1.0)
    found_blend = False
    for seed in range(20):
        ep = human_motion.episode(human_motion.random_task(np.random.default_rng(seed)), seed, conditions)
        steps = np.round(np.diff(ep.timestamps) * 50).astype(int)
        assert steps.min() >= 1 and steps.max() >= 2 and len(ep.pairs) == len(ep.timestamps)
        by_id = {s["id"]: s for s in ep.truth["segments"]}
        ends = {by_id[b]["end"] for b in ep.blends} & {by_id[b]["start"] for b in ep.blends}
        found_blend |= bool(ends)
    assert found_blend


class Proposal:
    def __init__(self, line):
        self.line, self.matched = line, None

    @property
    def flagged(self):
        return bool(self.line.get("review"))


LINE = {
    "episode_index": 0,
    "segments": [
        {"id": "a", "arms": ["L"], "start": 1.0, "end": 2.0, "after": []},
        {"id": "b", "arms": ["R"], "start": 2.5, "end": 3.5, "after": ["a"]},
        {"id": "c", "arms": ["L", "O"], "start": 4.0, "end": 5.0, "after": ["b"]},
    ],
}


def score(proposed: dict) -> dict:
    tally = Tally()
    tally.add(Proposal(proposed), LINE, 50, 300)
    return tally.summary()


def test_scoring_counts_what_a_reviewer_must_change():
    exact = score(copy.deepcopy(LINE))
    assert (exact["segment_precision"], exact["segment_recall"], exact["arm_sets_right"]) == (1.0, 1.0, 1.0)
    assert exact["boundary_p95_s"] == 0 and exact["review_edits_per_episode"] == 0
    assert exact["boundary_makespan_error_median"] == 0 and exact["makespan_error_median"] == 0
    moved = copy.deepcopy(LINE)
    moved["segments"][0]["end"] = 2.3  # one boundary 0.3 s off
    moved["segments"][2]["arms"] = ["L"]  # one arm set wrong
    moved["segments"][2]["after"] = ["a", "b"]  # a -> c is implied by a -> b -> c: no edit
    result = score(moved)
    assert result["review_edits_per_episode"] == 2 and result["arm_sets_right"] == 2 / 3
    missing = copy.deepcopy(LINE)
    missing["segments"] = [*missing["segments"][:2], {"id": "x", "arms": ["R"], "start": 6, "end": 7, "after": []}]
    result = score(missing)
    assert (result["segment_precision"], result["segment_recall"]) == (2 / 3, 2 / 3)
    assert result["review_edits_per_episode"] == 2  # one segment to add, one to delete


@given(st.lists(st.floats(0.0, 0.5), min_size=3, max_size=3))
def test_pairing_is_one_to_one(shifts):
    proposed = copy.deepcopy(LINE["segments"])
    for segment, shift in zip(proposed, shifts, strict=True):
        segment["start"] += shift
    proposed.append({**proposed[0], "id": "twin"})  # a duplicate of a: it may pair, never twice
    pairs = pair_segments(proposed, LINE["segments"])
    assert len(set(pairs.values())) == len(pairs) and set(pairs) <= {"a", "b", "c"}


def test_merged_tallies_score_as_one_and_task_intervals_bracket_the_figure():
    moved = copy.deepcopy(LINE)
    moved["segments"][2]["arms"] = ["L"]
    one, parts = Tally(), [Tally(), Tally(), Tally()]
    for k, line in enumerate([LINE, moved, LINE]):
        one.add(Proposal(line), LINE, 50, 300, dats=False)
        parts[k].add(Proposal(line), LINE, 50, 300, dats=False)
    assert json.dumps(Tally.merged(parts).summary()) == json.dumps(one.summary())  # NaN where no DATS figures
    assert parts[0].summary()["episodes"] == 1  # merging copies, leaving its parts as they were
    lo, hi = clustered_ci(parts, draws=200)["arm_sets_right"]
    assert lo < one.summary()["arm_sets_right"] < hi == 1.0

"""The paper's staging and its operator: graphs the size of the paper's, two hands at once, a raw overlap that breaks
an order, one switch serving two segments; every episode's ground truth valid whatever the seed."""

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lerobot_triman.piper_spec import FEATURES
from lerobot_triman.processors.dats.annotations import errors, parse_sidecar
from lerobot_triman.processors.dats.audit import audit_episode
from lerobot_triman.processors.dats.schedule import schedule
from lerobot_triman.sim.tasks.base import HOME
from lerobot_triman.teleoperators.triman_pairwise.scripted import STYLES, ScriptedOperator
from lerobot_triman.teleoperators.triman_pairwise.task_scripts import TASKS, task_script

PAPER_SIX = ("towel_hang", "bin_towel", "tote_cards", "bag_tape", "lid_eraser", "tray_hold")


def perform(task: str, style: str, seed: int, staging: str = "paper", fps: int = 10) -> tuple[dict, list[str]]:
    """One episode of the operator alone (leaders read back as commanded): its sidecar line and mode per tick."""
    op = ScriptedOperator(task, fps, seed=seed, style=STYLES[style], script=task_script(task, staging))
    held = {arm: dict(zip(FEATURES, HOME.tolist(), strict=True)) for arm in "LRO"}
    modes = []
    while not op.over:
        modes.append(op.step(held)[0])
    return op.annotation(0), modes


def by_id(line: dict) -> dict[str, dict]:
    return {s["id"]: s for s in line["segments"]}


def test_the_paper_six_are_staged_as_the_papers_graphs():
    """6-12 segments and 6-12 direct predecessor relations each (the paper, Sec. IV-A)."""
    for task in PAPER_SIX:
        script = task_script(task, "paper")
        assert 6 <= len(script) <= 12 and 6 <= sum(len(s.after) for s in script) <= 12, task
    assert task_script("lid_eraser") is TASKS["lid_eraser"]  # the task's own script stays as it was


def test_two_hands_at_once_start_a_beat_apart_and_overlap():
    """The second hand joins 1.8-2.4 s (`join_s`) into the first hand's motion, or later while its leader is
    still being brought onto its arm (place_r, after a switch)."""
    line, _ = perform("lid_eraser", "paper", 4)
    segments = by_id(line)
    for first, second in (("eraser_l", "eraser_r"), ("turn_eraser", "reach_lid"), ("place_l", "place_r")):
        a, b = segments[first], segments[second]
        assert b["start"] - a["start"] >= 1.8 - 1e-9 and b["start"] < a["end"], (first, second)
    assert segments["eraser_r"]["start"] - segments["eraser_l"]["start"] <= 2.4 + 1e-9


def raw_audit(line: dict, fps: int = 10):
    """The DATS core's audit of one operator-only episode (its recorded length: the last segment's end)."""
    graph = parse_sidecar([json.dumps(line)], "paper", "LRO")[0][0].graph
    samples = round(max(s.end_s for s in graph.segments) * fps)
    return audit_episode(graph, schedule(graph, num_workers=1), task="t", fps=fps, recorded_samples=samples, horizon=20)


@settings(max_examples=12, deadline=None)
@given(task=st.sampled_from(PAPER_SIX), seed=st.integers(0, 10_000))
def test_the_paper_operator_is_never_still_for_a_chunk_and_keeps_other_arms_apart(task, seed):
    """Between its first and last motion no stretch of 2 s (the chunk) has no arm moving (supports aside), and its
    raw recording puts no eligible pair into one 2 s window: the hand that keeps its leader at a switch goes on,
    the other joins once its leader is on its arm."""
    line, _ = perform(task, "paper", seed)
    supports = {s.id for s in task_script(task, "paper") if s.until}
    spans = sorted((s["start"], s["end"]) for s in line["segments"] if s["id"] not in supports)
    reached = spans[0][1]
    for start, end in spans[1:]:
        assert start - reached < 2.0, (task, seed, start)
        reached = max(reached, end)
    assert raw_audit(line).coverage["raw"] in (0.0, None)


def test_the_tote_is_let_go_before_the_box_is_in_which_breaks_an_order_dats_restores():
    line, _ = perform("tote_cards", "paper", 2)
    release, box = by_id(line)["release_tote"], by_id(line)["insert_box"]
    assert box["end"] - release["start"] == pytest.approx(0.9)  # lead_s 0.3 at the operator's 3x, 10 Hz clock
    _, problems = parse_sidecar([json.dumps(line)], "tote", "LRO")
    warned = {(p.segment, p.message.split("'")[1]) for p in problems if "DATS will enforce the edge" in p.message}
    assert warned == {("release_tote", "insert_box"), ("release_tote", "hold_tote")} and not errors(problems)


def test_one_switch_serves_the_next_segment_too():
    """L smooths the towel in LO, the pair O hangs the hanger with next: one switch, not two."""
    for style, pair in (("paper", "LO"), ("person", "LR")):  # the person's style switches only when it must
        line, modes = perform("towel_hang", style, 1)
        smooth, rail = by_id(line)["smooth_towel"], by_id(line)["hang_on_rail"]
        assert modes[round(smooth["start"] * 10) + 1] == pair and modes[round(rail["start"] * 10)] == "LO"


@settings(max_examples=40, deadline=None)
@given(
    task=st.sampled_from(sorted(TASKS)),
    staging=st.sampled_from(["task", "paper"]),
    style=st.sampled_from(sorted(STYLES)),
    seed=st.integers(0, 10_000),
)
def test_every_episode_annotates_every_segment_validly(task, staging, style, seed):
    """Whatever the task, staging, style and seed: no arm does two segments at once, every segment is there, and
    an edge is broken in the raw recording only where the script overlaps two motions on purpose (lead_s)."""
    line, _ = perform(task, style, seed, staging)
    _, problems = parse_sidecar([json.dumps(line)], task, "LRO")
    assert not errors(problems)
    assert {s["id"] for s in line["segments"]} == {s.id for s in task_script(task, staging)}
    leading = {s.id for s in task_script(task, staging) if s.lead_s}
    assert {p.segment for p in problems} <= leading

"""Operator feedback of `triman_pairwise`: the status line, engage / release notices, terminal, log and rerun."""

import io
import logging
import sys
import types

from lerobot_triman.teleoperators.triman_pairwise.status import (
    RERUN_ENTITY,
    StatusReporter,
    arm_state,
    format_status,
    transitions,
)
from lerobot_triman.teleoperators.triman_pairwise.switching import ArmChannel

HELD = {"joint_2.pos": 10.0}


def arms(l_arm=None, r_arm=None, o_arm=None):
    return {"L": l_arm or ArmChannel(HELD), "R": r_arm or ArmChannel(HELD), "O": o_arm or ArmChannel(HELD)}


def following(leader):
    return ArmChannel(HELD, leader=leader, following=True)


def gated(leader, **off):
    return ArmChannel(HELD, leader=leader, waiting_for=off)


def test_arm_states_name_the_worst_joint_with_its_unit():
    assert arm_state(ArmChannel(HELD)) == "held"
    assert arm_state(following("A")) == "following"
    assert arm_state(gated("B", **{"joint_2.pos": 35.0, "joint_3.pos": -7.25})) == (
        "waiting for the gate (worst: joint_2.pos +35.0 deg)"
    )
    assert arm_state(gated("B", **{"joint_1.pos": 6.0, "gripper.pos": -22.0})) == (
        "waiting for the gate (worst: gripper.pos -22.0 mm)"
    )


def test_the_status_line_gives_the_pair_and_every_arm():
    line = format_status("LR", False, arms(following("A"), gated("B", **{"joint_2.pos": 35.0})))
    assert line == (
        "triman_pairwise LR | L following (A) | R waiting for the gate (worst: joint_2.pos +35.0 deg) (B) | O held"
    )
    assert format_status("RO", True, arms()) == "triman_pairwise HOLD (resume engages RO) | L held | R held | O held"
    assert format_status(None, False, arms()).startswith("triman_pairwise starting |")


def test_engage_and_release_notices():
    before = {"L": ("A", True), "R": ("B", False), "O": (None, False)}
    assert transitions(before, before) == []
    assert transitions(before, {**before, "R": ("B", True)}) == ["arm R engaged: it follows leader B"]
    # LR -> RO: L released, O gated (no notice until it follows), R keeps following B
    after = {"L": (None, False), "R": ("B", False), "O": ("A", False)}
    assert transitions(before, after) == ["arm L released from leader A: it holds its last command"]
    # LO -> RO: O moves from leader B to A, in offset mode following at once
    assert transitions({"O": ("B", True)}, {"O": ("A", True)}) == [
        "arm O released from leader B: it holds its last command",
        "arm O engaged: it follows leader A",
    ]


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_on_a_tty_one_line_is_rewritten_at_most_five_times_a_second():
    stream, clock = Tty(), Clock()
    reporter = StatusReporter(stream, clock=clock)
    for i in range(100):  # 2 s at 50 Hz, the text changing every tick
        clock.now = i * 0.02
        reporter.update("LR", False, arms(gated("A", **{"joint_2.pos": 40.0 - i * 0.1})))
    writes = stream.getvalue().split("\r")[1:]
    assert 9 <= len(writes) <= 11 and all(w.startswith("triman_pairwise LR |") for w in writes)
    assert "\n" not in stream.getvalue()
    reporter.close()
    assert stream.getvalue().endswith("\n")


def test_without_a_tty_the_line_is_logged_when_it_changes_throttled(caplog):
    clock = Clock()
    reporter = StatusReporter(io.StringIO(), clock=clock)
    with caplog.at_level(logging.INFO):
        for i in range(100):
            clock.now = i * 0.02
            reporter.update("LR", False, arms(following("A"), following("B")))  # the same text every tick
        for i in range(100, 200):
            clock.now = i * 0.02
            reporter.update("LR", False, arms(following("A"), gated("B", **{"joint_2.pos": 300 - i})))
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("triman_pairwise LR")]
    assert lines[0] == "triman_pairwise LR | L following (A) | R following (B) | O held"
    assert 2 <= len(lines) <= 4  # one for the steady state, then at most one a second while it changes
    notices = [r.getMessage() for r in caplog.records if "engaged" in r.getMessage()]
    assert notices == [
        "triman_pairwise: arm L engaged: it follows leader A",
        "triman_pairwise: arm R engaged: it follows leader B",
    ]


def test_a_notice_clears_the_tty_line_first():
    stream = Tty()
    reporter = StatusReporter(stream, clock=Clock())
    reporter.update("LR", False, arms())
    reporter.update("LR", False, arms(following("A")))
    assert stream.getvalue().endswith("\r\x1b[K")  # cleared for the log line; shown again once the throttle allows


def test_the_status_goes_to_an_active_rerun_recording(monkeypatch):
    logged = []
    rerun = types.SimpleNamespace(
        recording=None,
        get_global_data_recording=lambda: rerun.recording,
        TextLog=lambda text, level: (text, level),
        log=lambda entity, value: logged.append((entity, value)),
    )
    monkeypatch.setitem(sys.modules, "rerun", rerun)
    clock = Clock()
    reporter = StatusReporter(io.StringIO(), clock=clock)
    reporter.update("LR", False, arms())
    assert logged == []  # rerun imported but no recording: nothing
    rerun.recording = object()
    clock.now = 5.0
    reporter.update("LR", False, arms(following("A")))
    assert logged == [
        (RERUN_ENTITY, ("arm L engaged: it follows leader A", "INFO")),
        (RERUN_ENTITY, ("triman_pairwise LR | L following (A) | R held | O held", "DEBUG")),
    ]

"""Pairwise mode switching: mapping, hold, the no-jump gate and the slew limit, for all inputs."""

import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lerobot_triman.piper_spec import FEATURES, REST_POSE
from lerobot_triman.teleoperators.triman_pairwise.switching import MODES, EngageLimits, PairwiseSwitch

LIMITS = EngageLimits(
    tolerance={k: (10.0 if k == "gripper.pos" else 5.0) for k in FEATURES},
    max_step={k: (3.0 if k == "gripper.pos" else 2.0) for k in FEATURES},
)


def pose(**changes):
    return {**REST_POSE, **{f"{k}.pos": v for k, v in changes.items()}}


def start(engage="gate", mode="LR"):
    return PairwiseSwitch({arm: dict(REST_POSE) for arm in "LRO"}, LIMITS, mode=mode, engage=engage)


def test_default_mapping_and_hold():
    sw = start()
    out = sw.step({"A": pose(joint_1=1.0), "B": pose(joint_1=-1.0)})
    assert out["L"]["joint_1.pos"] == 1.0 and out["R"]["joint_1.pos"] == -1.0 and out["O"] == REST_POSE
    sw.request("LO")  # A -> L, B -> O; R holds its last command
    out = sw.step({"A": pose(joint_1=2.0), "B": pose(joint_1=1.5)})
    assert out["L"]["joint_1.pos"] == 2.0 and out["O"]["joint_1.pos"] == 1.5 and out["R"]["joint_1.pos"] == -1.0
    sw.request("RO")  # A -> O, B -> R: L holds
    out = sw.step({"A": pose(joint_1=3.5), "B": pose(joint_1=0.0)})
    assert out["O"]["joint_1.pos"] == 3.5 and out["R"]["joint_1.pos"] == 0.0 and out["L"]["joint_1.pos"] == 2.0


def test_gate_holds_until_the_leader_matches_and_says_what_is_off():
    sw = start()
    held = REST_POSE["joint_2.pos"]
    out = sw.step({"A": pose(joint_2=held + 30.0), "B": dict(REST_POSE)})
    assert out["L"] == REST_POSE  # gated: no motion at all
    assert sw.waiting() == {"L": {"joint_2.pos": 30.0}}
    out = sw.step({"A": pose(joint_2=held + 4.0), "B": dict(REST_POSE)})  # within 5 deg of the held pose
    assert out["L"]["joint_2.pos"] == held + 2.0 and sw.waiting() == {}  # follows, slew-limited to 2 deg


def test_offset_mode_follows_relative_to_the_switch():
    sw = start(engage="offset")
    held = REST_POSE["joint_2.pos"]
    out = sw.step({"A": pose(joint_2=40.0), "B": dict(REST_POSE)})
    assert out["L"] == REST_POSE  # the leader's pose at the switch maps onto the held pose
    out = sw.step({"A": pose(joint_2=41.0), "B": dict(REST_POSE)})
    assert out["L"]["joint_2.pos"] == pytest.approx(held + 1.0)


def test_hold_stops_every_arm_and_resume_re_engages_through_the_gate():
    sw = start()
    out = sw.step({"A": pose(joint_1=1.0), "B": pose(joint_1=-1.0)})
    sw.hold()
    held = sw.step({"A": pose(joint_1=4.0), "B": pose(joint_1=-4.0)})
    assert held == out and sw.on_hold and sw.mode == "LR"
    sw.request("RO")  # while held: the pair that resume engages
    assert sw.step({"A": pose(joint_1=30.0), "B": pose(joint_1=-30.0)}) == out and sw.on_hold
    sw.resume()
    far = sw.step({"A": pose(joint_1=30.0), "B": pose(joint_1=-30.0)})
    assert far == out and sw.mode == "RO" and not sw.on_hold  # O and R gated: their leaders are far off
    assert sw.waiting() == {"O": {"joint_1.pos": 30.0}, "R": {"joint_1.pos": pytest.approx(-29.0)}}
    near = sw.step({"A": pose(joint_1=3.0), "B": pose(joint_1=-1.0)})
    assert near["O"]["joint_1.pos"] == 2.0 and near["R"]["joint_1.pos"] == -1.0 and near["L"] == out["L"]


def test_the_held_poses_are_replaced_only_before_the_first_tick():
    sw = start()
    sw.set_held({arm: pose(joint_1=7.0) for arm in "LRO"})
    assert sw.held()["O"]["joint_1.pos"] == 7.0
    sw.step({"A": pose(joint_1=7.0), "B": pose(joint_1=7.0)})
    with pytest.raises(RuntimeError, match="before the first tick"):
        sw.set_held({arm: dict(REST_POSE) for arm in "LRO"})


def test_bad_configuration():
    with pytest.raises(ValueError, match="two different arms"):
        PairwiseSwitch({}, LIMITS, mapping={"LR": ("L", "L"), "LO": ("L", "O"), "RO": ("O", "R")})
    with pytest.raises(ValueError, match="mode must be one of"):
        start().request("LL")


EVENTS = (*MODES, "hold", "resume")


def apply(sw, event):
    if event == "hold":
        sw.hold()
    elif event == "resume":
        sw.resume()
    else:
        sw.request(event)


leader_poses = st.fixed_dictionaries({k: st.floats(-60, 60, allow_nan=False) for k in FEATURES})


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.sampled_from(EVENTS), leader_poses, leader_poses), max_size=40),
    st.sampled_from(["gate", "offset"]),
)
def test_no_engagement_switch_or_hold_ever_steps_past_the_limit(ticks, engage):
    sw = start(engage=engage)
    previous = {arm: dict(REST_POSE) for arm in "LRO"}
    for event, a, b in ticks:
        apply(sw, event)
        out = sw.step({"A": a, "B": b})
        engaged = set() if sw.on_hold else set(sw.mapping[sw.mode])
        for arm in "LRO":
            for k in FEATURES:
                assert abs(out[arm][k] - previous[arm][k]) <= LIMITS.max_step[k] + 1e-9
            if arm not in engaged:
                assert out[arm] == previous[arm]  # an unselected arm, or every arm while held, holds exactly
        previous = out


def test_requests_from_another_thread_never_break_the_invariants():
    sw = start()
    stop = threading.Event()

    def keys():
        i = 0
        while not stop.is_set():
            apply(sw, EVENTS[i % len(EVENTS)])
            i += 1

    thread = threading.Thread(target=keys)
    thread.start()
    try:
        previous = sw.held()
        for i in range(3000):
            a, b = pose(joint_1=(i % 50) * 0.5), pose(joint_1=-(i % 50) * 0.5)
            out = sw.step({"A": a, "B": b})
            engaged = set() if sw.on_hold else set(sw.mapping[sw.mode])
            for arm in "LRO":
                assert all(abs(out[arm][k] - previous[arm][k]) <= LIMITS.max_step[k] + 1e-9 for k in FEATURES)
                assert arm in engaged or out[arm] == previous[arm]
            previous = out
    finally:
        stop.set()
        thread.join()

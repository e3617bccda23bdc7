"""Pairwise mode switching: mapping, hold, the no-jump gate and the slew limit, for all inputs."""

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
    far = pose(joint_2=40.0)
    out = sw.step({"A": far, "B": dict(REST_POSE)})
    assert out["L"] == REST_POSE  # gated: no motion at all
    assert sw.waiting() == {"L": {"joint_2.pos": 30.0}}
    out = sw.step({"A": pose(joint_2=14.0), "B": dict(REST_POSE)})  # within 5 deg of the held 10 deg
    assert out["L"]["joint_2.pos"] == 12.0 and sw.waiting() == {}  # follows, slew-limited to 2 deg


def test_offset_mode_follows_relative_to_the_switch():
    sw = start(engage="offset")
    out = sw.step({"A": pose(joint_2=40.0), "B": dict(REST_POSE)})
    assert out["L"] == REST_POSE  # the leader's pose at the switch maps onto the held pose
    out = sw.step({"A": pose(joint_2=41.0), "B": dict(REST_POSE)})
    assert out["L"]["joint_2.pos"] == pytest.approx(11.0)


def test_bad_configuration():
    with pytest.raises(ValueError, match="two different arms"):
        PairwiseSwitch({}, LIMITS, mapping={"LR": ("L", "L"), "LO": ("L", "O"), "RO": ("O", "R")})
    with pytest.raises(ValueError, match="mode must be one of"):
        start().request("LL")


leader_poses = st.fixed_dictionaries({k: st.floats(-60, 60, allow_nan=False) for k in FEATURES})


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(st.sampled_from(MODES), leader_poses, leader_poses), min_size=1, max_size=40),
    st.sampled_from(["gate", "offset"]),
)
def test_no_engagement_or_switch_ever_steps_past_the_limit(ticks, engage):
    sw = start(engage=engage)
    previous = {arm: dict(REST_POSE) for arm in "LRO"}
    for mode, a, b in ticks:
        sw.request(mode)
        out = sw.step({"A": a, "B": b})
        engaged = set(sw.mapping[mode])
        for arm in "LRO":
            for k in FEATURES:
                assert abs(out[arm][k] - previous[arm][k]) <= LIMITS.max_step[k] + 1e-9
            if arm not in engaged:
                assert out[arm] == previous[arm]  # the unselected arm holds exactly
        previous = out

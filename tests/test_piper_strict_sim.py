"""The simulated Piper as strict as AgileX's documents, read pessimistically (issue 35): each rule on the arm
alone, frames in and out, no process or bus; and our reading of piper_sdk's own filters against the SDK's parser."""

import struct

import pytest
from can import Message
from hypothesis import given
from hypothesis import strategies as st

from lerobot_triman.piper_frames import GRIPPER_FRAME, JOINT_FRAMES, sdk_drops
from lerobot_triman.sim.piper_can import BOOT_POSE, SimulatedPiper

ON_THE_STOPS = (10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0)


def run(arm: SimulatedPiper, seconds: float) -> None:
    for _ in range(round(seconds / 0.005)):
        arm.step(0.005)


def status(arm: SimulatedPiper) -> tuple[int, ...]:
    """The status frame: ctrl mode, arm status, mode feed, teach status, motion status, trajectory, error word."""
    return struct.unpack(">BBBBBBH", dict(arm.feedback(1))[0x2A1])


def joints(arm, *degrees) -> None:
    """JointCtrl: the three joint frames, in 0.001 deg."""
    milli = [round(d * 1000) for d in degrees]
    for k, cid in enumerate((0x155, 0x156, 0x157)):
        arm.handle(cid, struct.pack(">ii", milli[2 * k], milli[2 * k + 1]))


def motion_ctrl_2(arm, ctrl=0x01, move=0x01, speed=50, mit=0x00) -> None:
    arm.handle(0x151, bytes([ctrl, move, speed, mit, 0, 0, 0, 0]))


def test_an_emergency_stop_lowers_the_arm_ignores_motion_until_a_reset_and_the_reset_drops_it():
    arm = SimulatedPiper()
    arm.handle(0x150, bytes([0x01, 0, 0]))
    assert status(arm)[1] == 0x01 and arm.state.enabled
    joints(arm, 0, 60, -60, 0, 0, 0)  # ignored
    run(arm, 0.5)
    assert arm.state.joints_deg[0] == BOOT_POSE[0]  # J1 did not follow
    assert 60 < arm.state.joints_deg[1] < BOOT_POSE[1] and arm.state.falls == 0  # J2 sinks, damped, 10 deg/s
    arm.handle(0x471, bytes([0xFF, 0x02]))  # enabling does nothing either
    arm.handle(0x150, bytes([0x02, 0, 0]))  # reset: motor power cut at once
    assert arm.state.falls == 1 and arm.state.power_cuts == 1 and not arm.state.enabled
    assert status(arm)[:2] == (0x00, 0x00)  # standby, errors cleared
    run(arm, 1.0)
    assert arm.state.joints_deg[1] == 0.0 and arm.state.joints_deg[2] == 0.0  # on its stops


def test_master_slave_config_takes_effect_only_after_a_power_cycle():
    arm = SimulatedPiper(boot_pose=ON_THE_STOPS)
    arm.handle(0x470, bytes([0xFA, 0, 0, 0]))
    assert status(arm)[0] == 0x01  # still a follower in CAN control
    arm.power_cycle()
    assert {cid for cid, _ in arm.feedback(0)} == {0x151, 0x155, 0x156, 0x157, 0x159} and arm.state.falls == 0
    arm.handle(0x470, bytes([0xFC, 0, 0, 0]))
    arm.power_cycle()
    assert status(arm)[0] == 0x00 and not arm.state.enabled  # a follower again, booted disabled in standby


def test_a_target_beyond_the_arms_own_limits_is_not_followed_and_says_so():
    arm = SimulatedPiper(angle_limits={"joint_1.pos": [-100.0, 100.0]})
    reply = arm.handle(0x472, bytes([1, 0x01]))[0][1]
    assert struct.unpack(">BhhH", reply[:7])[1:3] == (1000, -1000)  # it reports the limits it enforces
    joints(arm, 120, *BOOT_POSE[1:6])
    assert status(arm)[1] == 0x04
    run(arm, 0.3)
    assert arm.state.joints_deg[0] == BOOT_POSE[0]
    joints(arm, 90, *BOOT_POSE[1:6])
    assert status(arm)[1] == 0x00
    run(arm, 1.0)
    assert arm.state.joints_deg[0] == pytest.approx(90.0, abs=0.1)
    arm.handle(0x477, bytes([0x00, 0x02, 0, 0, 0x03]))  # every limit back to its default
    assert struct.unpack(">BhhH", arm.handle(0x472, bytes([1, 0x01]))[0][1][:7])[1:3] == (1500, -1500)


def test_motor_seven_is_the_gripper_and_0xff_is_every_motor():
    arm = SimulatedPiper(boot_pose=ON_THE_STOPS, boot_enabled=False)
    arm.handle(0x471, bytes([7, 0x02]))
    assert arm.state.gripper_enabled and not any(arm.state.motors_enabled)
    arm.handle(0x471, bytes([3, 0x02]))
    assert arm.state.motors_enabled == [False, False, True, False, False, False]
    arm.handle(0x471, bytes([0xFF, 0x02]))
    assert arm.state.enabled
    demo_reading = SimulatedPiper(boot_enabled=False, motor_7="all")  # what AgileX's demos assume
    demo_reading.handle(0x471, bytes([7, 0x02]))
    assert demo_reading.state.enabled and demo_reading.state.gripper_enabled


def test_one_fold_motor_disabled_off_its_stop_drops_that_joint():
    arm = SimulatedPiper()
    arm.handle(0x471, bytes([5, 0x01]))  # J5: the arm holds
    arm.handle(0x471, bytes([3, 0x01]))  # J3 off its stop: it falls
    run(arm, 1.0)
    assert arm.state.falls == 1 and arm.state.joints_deg[2] == 0.0 and arm.state.joints_deg[1] == BOOT_POSE[1]


def test_collision_levels_are_set_and_answered():
    arm = SimulatedPiper()
    assert arm.handle(0x477, bytes([0x02, 0, 0, 0, 0x03])) == [(0x47B, bytes([1] * 6 + [0, 0]))]
    arm.handle(0x47A, bytes([0, 0, 0, 0, 0, 0]))  # AgileX's piper_read_crash_protectation.py
    assert arm.handle(0x477, bytes([0x02, 0, 0, 0, 0x03]))[0][1][:6] == bytes(6)
    arm.handle(0x47A, bytes([9, 1, 1, 1, 1, 1]))  # 9 is out of range: ignored
    assert arm.state.collision_levels == [0] * 6


def test_mode_feed_is_the_move_mode_in_force_and_mit_mode_is_left_only_through_a_reset():
    arm = SimulatedPiper()
    assert status(arm)[2:4] == (0x01, 0x00)  # MOVE J, teach status off
    motion_ctrl_2(arm, move=0x04, mit=0xAD)  # MIT mode
    assert status(arm)[2] == 0x04
    motion_ctrl_2(arm, move=0x01, mit=0x00)
    assert status(arm)[2] == 0x04  # still MIT: it needs a reset
    joints(arm, 0, 0, 0, 0, 0, 0)
    run(arm, 0.2)
    assert arm.state.joints_deg[0] == BOOT_POSE[0]  # joint commands are not followed outside MOVE J
    arm.handle(0x150, bytes([0x02, 0, 0]))
    motion_ctrl_2(arm)
    assert status(arm)[:3] == (0x01, 0x00, 0x01)
    arm.state.teach_status = 0x01
    assert status(arm)[3] == 0x01


def test_high_follow_ignores_the_speed_setting():
    """MotionCtrl_2(CAN, MOVE J, 5 %, 0xAD): `double_piper.MD` says the speed ratio is invalid in high follow."""
    slow, follow = SimulatedPiper(), SimulatedPiper()
    motion_ctrl_2(slow, speed=5)
    motion_ctrl_2(follow, speed=5, mit=0xAD)
    for arm in (slow, follow):
        joints(arm, -35, *BOOT_POSE[1:6])
        run(arm, 0.2)
    assert abs(follow.state.joints_deg[0] - BOOT_POSE[0]) > 4 * abs(slow.state.joints_deg[0] - BOOT_POSE[0])


def test_a_gripper_fault_is_latched_until_cleared_with_code_0x02():
    arm = SimulatedPiper()
    arm.state.gripper_faults = 1 << 1
    arm.handle(0x159, struct.pack(">iHBB", 30000, 1000, 0x01, 0))
    run(arm, 0.3)
    assert arm.state.gripper_mm == BOOT_POSE[6]  # a faulted gripper does not move
    arm.handle(0x159, struct.pack(">iHBB", 20000, 1000, 0x02, 0))
    assert arm.state.gripper_faults == 0 and not arm.state.gripper_enabled


# piper_sdk's abnormal-data filter, read off its parser --------------------------------------------------------------
@pytest.fixture(scope="module")
def sdk():
    from piper_sdk import C_PiperInterface_V2

    return C_PiperInterface_V2("filter-check", judge_flag=False, can_auto_init=False)


def sdk_keeps(sdk, arbitration_id: int, data: bytes) -> bool:
    """Whether piper_sdk's parser stores this frame's values (first resetting them with a plausible frame)."""
    sdk.ParseCANFrame(Message(arbitration_id=arbitration_id, data=bytes(8), timestamp=1.0))
    sdk.ParseCANFrame(Message(arbitration_id=arbitration_id, data=data, timestamp=2.0))
    if arbitration_id == GRIPPER_FRAME:
        return sdk.GetArmGripperMsgs().gripper_state.grippers_angle == struct.unpack(">i", data[:4])[0]
    state = sdk.GetArmJointMsgs().joint_state
    first = 2 * JOINT_FRAMES.index(arbitration_id) + 1
    values = (getattr(state, f"joint_{first}"), getattr(state, f"joint_{first + 1}"))
    return values == struct.unpack(">ii", data[:8])


big = st.one_of(st.integers(-(2**31), 2**31 - 1), st.integers(2_999_990, 3_000_010), st.integers(149_990, 150_010))


@given(frame=st.sampled_from([*JOINT_FRAMES, GRIPPER_FRAME]), a=big, b=big)
def test_the_frames_counted_as_dropped_are_exactly_those_piper_sdk_drops(sdk, frame, a, b):
    data = struct.pack(">ii", a, b) if frame != GRIPPER_FRAME else struct.pack(">ihBB", a, 0, 0x40, 0)
    assert (sdk_drops(frame, data) is None) == sdk_keeps(sdk, frame, data)


def test_a_joint_reading_of_3000_deg_or_less_is_not_dropped_by_the_sdk(sdk):
    """Its comment says 300 degrees; its code says 3,000,000 x 0.001 deg."""
    reading = struct.pack(">ii", 400_000, 0)  # 400 deg: not a Piper's pose, but the SDK keeps it
    assert sdk_keeps(sdk, 0x2A5, reading) and sdk_drops(0x2A5, reading) is None

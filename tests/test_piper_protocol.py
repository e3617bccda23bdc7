"""The driver against Pipers that behave as AgileX documents them, read pessimistically where the documents are
silent (issue 20): the 0x473 speed unit, a target kept across disable, staged rest with an object in the hand,
old firmware, leaders that send control frames only, someone else's commands on a follower's bus, per-frame
freshness, and a new approach on every connect."""

import logging
import struct
import threading
import time

import can
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lerobot_triman.piper_spec import FEATURES
from lerobot_triman.robots.piper_arm import PiperArmError
from lerobot_triman.robots.piper_arm.speed_setting import (
    AGILEX_TOP_SPEED_DEG_S,
    approach_speed_setting,
    plausible_top_speeds,
)
from lerobot_triman.sim.piper_can import BOOT_POSE, SimulatedPiper
from lerobot_triman.sim.world import SimWorld
from lerobot_triman.teleoperators.triman_pairwise.leaders import LeaderError, PiperLeader

from .sim_robot import drive, kept, make
from .sim_trace import assert_first_motion_was_slow, load

ARMS = ("left", "right", "aux")
# Folded on the stops (J2 = J3 = 0, so a disabled arm does not fall) with the wrist turned by hand to 30 deg.
WRIST_TURNED = [0.0, 0.0, 0.0, 30.0, 0.0, 0.0, 20.0]


def pose_action(pose7, arms=ARMS) -> dict[str, float]:
    return {f"{p}_{k}": float(v) for p in arms for k, v in zip(FEATURES, pose7, strict=True)}


def boot(robot, **options):
    robot.world.config["arm"].update(options)


# 1. The arm's own speed setting ------------------------------------------------------------------------------------
@given(
    speed=st.floats(1.0, 100.0),
    replies=st.dictionaries(st.integers(1, 6), st.integers(0, 65535), max_size=6),
)
def test_the_speed_setting_holds_every_plausible_reading_of_the_replies_to_the_approach_speed(speed, replies):
    setting = approach_speed_setting(speed, replies)
    readings = [AGILEX_TOP_SPEED_DEG_S, *(v for raw in replies.values() for v in plausible_top_speeds(raw))]
    assert 1 <= setting.percent <= 100
    if setting.percent > 1:  # 1 % is the floor of the setting
        assert all(setting.percent / 100 * top <= speed + 1e-9 for top in readings)


def test_the_speed_setting_reads_the_reply_in_either_unit():
    assert approach_speed_setting(20.0, {}).percent == 11  # AgileX's 180 deg/s
    for raw in (314, 3142):  # 3.14 rad/s in 0.01 rad/s (AgileX support) and in 0.001 rad/s (the SDK's comment)
        assert approach_speed_setting(20.0, dict.fromkeys(range(1, 7), raw)).percent == 11
    assert approach_speed_setting(20.0, {1: 300}).percent == 11  # 3 rad/s, not 17 deg/s (today's 100 %)
    assert approach_speed_setting(20.0, {6: 600}).percent == 5  # 6 rad/s = 344 deg/s: a faster arm, a lower setting


def test_connect_sets_the_approach_speed_from_every_motors_own_reply_and_logs_it(caplog):
    """The simulator replies in 0.01 rad/s, and motor 2 is faster than the others: piper_sdk's parser would show
    every motor as motor 6's reply; the driver reads the replies off the bus."""
    r = make()
    boot(r, max_speed_deg_s=[180.0, 360.0, 180.0, 180.0, 180.0, 180.0])
    with caplog.at_level(logging.INFO, logger="lerobot_triman.robots.piper_arm.piper_arm"):
        r.connect()
    try:
        assert all(sim.state.speed_percent == 5 for sim in r.world.arms.values())  # 20 / 360 deg/s
        assert "max joint speed replies (0x473, raw, per motor) {1: 314, 2: 628, 3: 314" in caplog.text
        assert "top joint speed taken as 360 deg/s at 100 %" in caplog.text
        assert "approach speed setting 5 %" in caplog.text
    finally:
        r.disconnect()


def test_a_jittery_command_stream_never_bursts_a_joint_past_the_approach_speed(tmp_path):
    """Commands 5 ms then 60 ms apart: each ramp step is up to 40 ms worth, sent at once. The arm's own speed
    setting, not the ramp, holds the joints to 20 deg/s between two simulator steps."""
    trace = tmp_path / "trace.npz"
    r = make(sim_trace=str(trace))
    r.connect()
    far = pose_action([5.0, 50.0, -60.0, 25.0, -30.0, 40.0, 20.0])  # 30 deg from the boot pose
    end, k = time.monotonic() + 10.0, 0
    while time.monotonic() < end and not all(r.engaged.values()):
        r.send_action(far)
        time.sleep(0.005 if k % 2 else 0.06)
        k += 1
    r.disconnect()
    travelled = assert_first_motion_was_slow(trace, deg_s=20.0 * 1.05)
    assert min(travelled.values()) > 25


# 2. Enable order, and what a disabled arm keeps --------------------------------------------------------------------
def assert_still(trace, boot_pose, tolerance_deg=0.05):
    arms, _ = load(trace)
    for name, rows in arms.items():
        moved = np.abs(rows[:, 1:7] - np.asarray(boot_pose[:6])).max()
        assert moved <= tolerance_deg, f"arm {name} moved {moved:.2f} deg on connect"


def test_connect_moves_nothing_when_the_controller_kept_a_stale_target(tmp_path):
    """Disabled in CAN mode with the rest target still loaded and the wrist turned by hand since: enabling first
    would chase the old target at the speed the last session left (100 %)."""
    trace = tmp_path / "trace.npz"
    r = make(sim_trace=str(trace), sim_boot_pose=WRIST_TURNED)
    boot(r, boot_enabled=False, boot_target=[0.0] * 6, boot_speed_percent=100)
    r.connect()
    try:
        time.sleep(0.3)
        assert all(sim.state.enabled for sim in r.world.arms.values())
    finally:
        r.disconnect()
    assert_still(trace, WRIST_TURNED)


def test_rest_leaves_the_arm_in_standby_so_a_reconnect_after_a_hand_turned_wrist_moves_nothing(tmp_path):
    r = make(disconnect_mode="rest", sim_boot_pose=[10.0, 15.0, -10.0, 5.0, 0.0, 0.0, 20.0])
    world = kept(r)
    try:
        r.connect()
        r.disconnect()
        left = world.arms["left"].state
        assert not left.enabled and left.ctrl_mode == 0x00
        assert getattr(left, "target_deg", "kept") is None  # standby dropped the target
        world.arms["left"].hand_guide([0.0, 0.0, 0.0, 30.0, 0.0, 0.0], 10.0)  # wrist turned by hand meanwhile
        r.config.disconnect_mode = "hold"
        r.connect()
        time.sleep(0.3)
        np.testing.assert_allclose(world.arms["left"].state.joints_deg[3], 30.0, atol=0.05)
        r.disconnect()
    finally:
        world.stop_for_real()


# 3. Disconnect in rest mode ----------------------------------------------------------------------------------------
def test_a_fault_on_the_way_to_rest_stops_all_three_arms_where_they_are():
    r = make(disconnect_mode="rest", rest_timeout_s=10.0)
    world = kept(r)
    try:
        r.connect()
        drive(r, r.present_pose(), 0.1)
        raised = []

        def disconnect():
            try:
                r.disconnect()
            except PiperArmError as exc:
                raised.append(exc)

        going = threading.Thread(target=disconnect)
        going.start()
        time.sleep(1.0)  # all three on their way to rest
        moving = world.arms["right"].state.joints_deg
        world.arms["left"].set_driver_fault(3, 1 << 7)  # a stalled J3 on the left arm
        going.join()
        message = str(raised[0])
        assert message.startswith("arm left: motion stopped: joint 3: stall protection")
        assert "arms right, aux stopped where they were and stay enabled, holding" in message
        assert np.abs(moving - np.asarray(BOOT_POSE[:6])).max() > 5.0  # it had been on its way
        time.sleep(0.3)  # it comes to a stop (the motors' lag)
        before = {name: world.arms[name].state.joints_deg for name in ("right", "aux")}
        time.sleep(0.5)
        for name in ("right", "aux"):
            state = world.arms[name].state
            assert state.enabled and state.falls == 0
            np.testing.assert_allclose(state.joints_deg, before[name], atol=0.05)  # not moving on toward rest
    finally:
        world.stop_for_real()


def test_rest_folds_every_arm_before_any_j1_sweeps(tmp_path):
    """The aux arm has further to fold (J2 at 60 deg, not 30): no arm sweeps J1 before it is folded too."""
    trace = tmp_path / "trace.npz"
    r = make(  # at 60 deg/s, not 20: the order of the stages is checked here, not their speed
        disconnect_mode="rest",
        approach_speed_deg_s=60.0,
        sim_trace=str(trace),
        sim_boot_pose=[40.0, 30.0, -30.0, 0.0, 0.0, 0.0, 20.0],
    )
    r.world.config["per_arm"] = {"aux": {"boot_pose": [40.0, 60.0, -30.0, 0.0, 0.0, 0.0, 20.0]}}
    r.connect()
    r.disconnect()
    arms, _ = load(trace)
    aux = arms["aux"]
    all_folded = aux[np.flatnonzero((np.abs(aux[:, 2]) <= 1.0) & (np.abs(aux[:, 3]) <= 1.0))[0], 0]
    for name, rows in arms.items():
        before = rows[rows[:, 0] < all_folded]
        assert np.abs(before[:, 1] - 40.0).max() < 0.5, name  # J1 held while the arms folded
        assert abs(rows[-1, 1]) <= 1.0 and rows[-1, 8] == 0.0, name  # then J1 swept to 0; disabled


def test_an_object_in_the_hand_does_not_keep_the_arm_enabled_and_the_gripper_is_disabled_after_it():
    r = make(disconnect_mode="rest", rest_timeout_s=30.0, approach_speed_deg_s=60.0)  # about 3 s on an idle machine
    world = kept(r)
    try:
        r.connect()
        world.arms["left"].block_gripper(12.0)  # holding something 12 mm thick: the fingers stop there
        world.arms["right"].block_gripper(1.5)  # fingers that stall 1.5 mm short of closed
        r.disconnect()  # no error
        for name in ARMS:
            state = world.arms[name].state
            assert not state.enabled and not state.gripper_enabled and state.falls == 0, name
        assert world.arms["left"].state.gripper_mm == pytest.approx(12.0, abs=0.1)
    finally:
        world.stop_for_real()


# 4. Firmware versions ----------------------------------------------------------------------------------------------
def test_an_arm_on_old_firmware_connects_and_its_bits_read_as_that_firmware_defines_them(caplog):
    """Before V1.5-2 a healthy zeroed joint has driver bit 7 set, which newer firmware uses for stall protection."""
    r = make()
    r.world.config["per_arm"] = {"left": {"firmware": "S-V1.5-1"}}
    with caplog.at_level(logging.INFO, logger="lerobot_triman.robots.piper_arm.piper_arm"):
        r.connect()
    try:
        assert "arm left: firmware S-V1.5-1 (pre-2024-07-25 driver status bits" in caplog.text
        assert "arm right: firmware S-V1.6-3 (current driver status bits" in caplog.text
        drive(r, r.present_pose(), 0.1)
        r.world.arms["left"].set_driver_fault(2, 1 << 4)  # bit 4: the sensor status on this firmware
        with pytest.raises(PiperArmError, match=r"arm left: motion stopped: joint 2: sensor error .*Fix: "):
            drive(r, {}, 2.0)  # the driver frames come at 40 Hz
    finally:
        r.disconnect()


def test_an_arm_that_does_not_say_its_firmware_is_refused():
    r = make(enable_timeout_s=0.5)
    r.world.config["per_arm"] = {"aux": {"firmware": ""}}
    with pytest.raises(PiperArmError, match=r"arm aux: no firmware version reply \(0x4AF\)"):
        r.connect()


def test_the_simulated_arm_boots_as_either_firmware():
    new, old = SimulatedPiper(), SimulatedPiper(firmware="S-V1.5-1")
    assert new.handle(0x4AF, b"") == [(0x4AF, b"S-V1.6-3")]
    status = {arm: struct.unpack(">HhbBH", dict(arm.feedback(0))[0x261])[3] for arm in (new, old)}
    assert status[new] == 1 << 6 and status[old] == (1 << 6) | (1 << 7)  # enabled; and zeroed on old firmware


# 5. Leaders as they really are --------------------------------------------------------------------------------------
@pytest.fixture
def leader_world():
    world = SimWorld(("A", "follower"), teaching=("A",)).start()
    yield world
    world.stop()


def test_a_simulated_leader_sends_control_frames_only():
    leader = SimulatedPiper()
    leader.handle(0x470, bytes([0xFA, 0, 0, 0]))  # MasterSlaveConfig(0xFA): a leader after a power cycle
    assert 0x2A5 in {cid for cid, _ in leader.feedback(0)}  # not before
    leader.power_cycle()
    assert {cid for cid, _ in leader.feedback(0)} == {0x151, 0x155, 0x156, 0x157, 0x159}


def test_a_leader_reads_after_the_process_stalled(leader_world):
    """LeRobot's save_episode holds the GIL for ~0.4 s: the leader's frames queue, and the read catches up."""
    leader = PiperLeader("A", leader_world.channel("A"), bustype=leader_world.bustype, timeout_s=0.2)
    leader.connect()
    try:
        for _ in range(3):
            sum(range(40_000_000))  # one C call: no other thread of this process runs meanwhile
            assert set(leader.read()) == set(FEATURES)
    finally:
        leader.disconnect()


def test_a_node_that_reads_late_finds_what_a_socketcan_queue_keeps(leader_world):
    """A socketcan socket keeps about 300 frames (0.1 s of a Piper) and loses what comes while it is full: a
    process that was busy for 1.5 s finds only the oldest few hundred frames queued."""
    bus = can.Bus(channel=leader_world.channel("follower"), interface=leader_world.bustype, local_loopback=False)
    try:
        time.sleep(1.5)
        woke = time.time()
        received = [msg.timestamp for msg in iter(lambda: bus.recv(timeout=0.0), None)]
    finally:
        bus.shutdown()
    stamps = [stamp for stamp in received if stamp < woke]  # queued while asleep (more come while it reads)
    assert 100 < len(stamps) < 700  # 20 ticks (0.1 s) of 16-22 frames; the default buffer kept 167 ticks
    assert woke - stamps[0] > 1.2 and stamps[-1] - stamps[0] < 0.5  # the oldest frames are kept, as on CAN

    leader = PiperLeader("B", leader_world.channel("follower"), bustype=leader_world.bustype, timeout_s=0.2)
    with pytest.raises(LeaderError, match=r"leader B on .*: this is a follower \(it sends joint feedback\)"):
        leader.connect()


def test_a_silent_leader_is_told_how_an_arm_becomes_a_leader(leader_world):
    leader_world.arms["A"].stop_feedback()
    leader = PiperLeader("A", leader_world.channel("A"), bustype=leader_world.bustype, timeout_s=0.1)
    with pytest.raises(LeaderError, match=r"MasterSlaveConfig\(0xFA, 0, 0, 0\) and a power cycle \(its teach butt"):
        leader.connect()


def test_a_follower_config_pointed_at_a_leader_says_so():
    r = make(enable_timeout_s=0.5)
    r.world.config["teaching"] = ["right"]
    with pytest.raises(PiperArmError, match=r"arm right: .* carries a leader's commands .* this is a leader arm's"):
        r.connect()


class ForeignNode:
    """Another node on a follower's bus sending joint commands at 100 Hz: a leader wired to it, or a program."""

    def __init__(self, channel: str):
        self.bus = can.Bus(interface="triman_sim", channel=channel)  # local loopback on: a node on the wire
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.is_set():
            self.bus.send(can.Message(arbitration_id=0x155, data=bytes(8), is_extended_id=False))
            time.sleep(0.01)

    def close(self):
        self.stop.set()
        self.thread.join()
        self.bus.shutdown()


def test_a_follower_whose_bus_carries_someone_elses_commands_is_refused():
    r = make()
    world = kept(r)
    node = ForeignNode(world.channel("aux"))
    try:
        with pytest.raises(PiperArmError, match=r"arm aux: another node sends commands \(0x155\) on"):
            r.connect()
    finally:
        node.close()
        world.stop_for_real()


def test_the_drivers_own_commands_never_look_foreign():
    r = make()
    r.connect()
    try:
        drive(r, r.present_pose(), 0.3)
        arm = r.arms["left"]
        assert not any(cid in arm.frames.arrival for cid in (0x151, 0x155, 0x156, 0x157, 0x159))
    finally:
        r.disconnect()


# 6. Smaller --------------------------------------------------------------------------------------------------------
def test_every_connect_starts_a_new_approach():
    r = make()
    world = kept(r)
    try:
        r.connect()
        drive(r, r.present_pose(), 0.1)
        assert all(r.engaged.values())
        r.disconnect()
        r.connect()  # within command_pause_s of the last command
        assert not any(r.engaged.values())
        present = r.present_pose()
        sent = r.send_action({"left_joint_1.pos": present["left_joint_1.pos"] + 30})
        assert sent["left_joint_1.pos"] < present["left_joint_1.pos"] + 1.0  # creeping, not an 8 deg step
        r.disconnect()
    finally:
        world.stop_for_real()


@pytest.mark.parametrize(
    ("silent", "message"),
    [
        (0x2A7, r"not 0x2A7 \(joints 5-6\): its state cannot be read whole"),
        (0x2A8, r"not 0x2A8 \(gripper\): its state cannot be read whole"),
    ],
)
def test_connect_needs_every_feedback_frame_not_just_one(silent, message):
    """Without 0x2A7, J5 and J6 would read 0 and be commanded there; without 0x2A8 the gripper would be enabled at
    0 mm, which closes it."""
    r = make(enable_timeout_s=0.5)
    world = kept(r)
    world.arms["left"].silence(silent)
    try:
        with pytest.raises(PiperArmError, match=f"arm left: on .* the arm sends some feedback but {message}"):
            r.connect()
        state = world.arms["left"].state
        assert state.gripper_mm == pytest.approx(20.0, abs=0.01)
        np.testing.assert_allclose(state.joints_deg[4:], [-30.0, 40.0], atol=0.01)
    finally:
        world.stop_for_real()


def test_a_feedback_frame_that_stops_stops_the_arm():
    r = make()
    r.connect()
    try:
        drive(r, r.present_pose(), 0.1)
        r.world.arms["right"].silence(0x2A6)
        time.sleep(0.15)
        with pytest.raises(PiperArmError, match=r"arm right: no 0x2A6 \(joints 3-4\) for 0\.\d+ s \(limit 0\.1 s\)"):
            r.send_action({})
    finally:
        r.world.arms["right"].silence()
        r.disconnect()

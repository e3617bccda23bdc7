"""Piper leaders: fresh joint and gripper frames, and the gripper opening scaled onto the follower's."""

import struct
import threading
import time
import uuid

import can
import pytest

from lerobot_triman.teleoperators.triman_pairwise.leaders import LeaderError, PiperLeader, scale_gripper

JOINTS_MDEG = (1000, 20000, -30000, 4000, -5000, 6000)  # 0.001 deg


def test_scale_gripper_maps_linearly_and_clips_to_the_follower():
    assert scale_gripper(35.0, (0.0, 70.0), (0.0, 70.0)) == 35.0
    assert scale_gripper(50.0, (10.0, 90.0), (0.0, 40.0)) == pytest.approx(20.0)
    assert scale_gripper(0.0, (10.0, 90.0), (0.0, 40.0)) == 0.0  # below the leader's closed: clipped
    assert scale_gripper(120.0, (0.0, 70.0), (5.0, 60.0)) == 60.0
    assert scale_gripper(0.0, (0.0, 70.0), (5.0, 60.0)) == 5.0


class FakeLeaderArm:
    """A Piper leader at CAN level on a python-can virtual channel: it broadcasts 0x155-0x157 and, while
    `gripper` is set, 0x159 (opening in 0.001 mm), every 5 ms."""

    def __init__(self, gripper_mm: float | None):
        self.channel = f"triman-test-leader-{uuid.uuid4().hex[:8]}"
        self.gripper_mm = gripper_mm
        self.bus = can.Bus(channel=self.channel, interface="virtual")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            for i in range(3):
                data = struct.pack(">ii", JOINTS_MDEG[2 * i], JOINTS_MDEG[2 * i + 1])
                self.bus.send(can.Message(arbitration_id=0x155 + i, data=data, is_extended_id=False))
            if self.gripper_mm is not None:
                data = struct.pack(">iHBB", round(self.gripper_mm * 1000), 1000, 0x01, 0)
                self.bus.send(can.Message(arbitration_id=0x159, data=data, is_extended_id=False))
            time.sleep(0.005)

    def close(self):
        self._stop.set()
        self._thread.join()
        self.bus.shutdown()


@pytest.fixture
def arm_factory():
    arms = []

    def make(gripper_mm):
        arms.append(FakeLeaderArm(gripper_mm))
        return arms[-1]

    yield make
    for arm in arms:
        arm.close()


def test_a_leader_without_gripper_frames_is_refused(arm_factory):
    arm = arm_factory(gripper_mm=None)
    leader = PiperLeader("A", arm.channel, bustype="virtual", timeout_s=0.1)
    with pytest.raises(LeaderError, match=r"leader A on .* sends joint commands but no gripper command \(0x159\)"):
        leader.connect()
    assert leader.sdk is None


def test_a_leader_whose_gripper_frames_stop_fails_read_and_reads_are_scaled(arm_factory):
    arm = arm_factory(gripper_mm=50.0)
    leader = PiperLeader(
        "B", arm.channel, bustype="virtual", timeout_s=0.1, gripper_range_mm=(0, 100), follower_gripper_range_mm=(0, 70)
    )
    leader.connect()
    try:
        pose = leader.read()
        assert pose["joint_2.pos"] == 20.0 and pose["gripper.pos"] == pytest.approx(35.0)
        arm.gripper_mm = None  # the gripper frame stops, the joint frames go on
        time.sleep(0.3)
        with pytest.raises(LeaderError, match=r"leader B on .*: no gripper command for \d\.\d\d s \(timeout 0.1 s\)"):
            leader.read()
    finally:
        leader.disconnect()


def test_simulated_leaders_are_fresh_until_their_frames_stop():
    from lerobot_triman.sim.world import SimWorld

    world = SimWorld(("A", "B"), teaching=("A", "B")).start()
    try:
        leader = PiperLeader(
            "A", world.channel("A"), bustype=world.bustype, timeout_s=0.5, follower_gripper_range_mm=(0.0, 35.0)
        )
        leader.connect()
        world.arms["A"].hand_guide([0, 30, -40, 0, 10, 0], 40.0)
        deadline = time.monotonic() + 5
        while leader.read()["gripper.pos"] != pytest.approx(20.0, abs=1e-3) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert leader.read()["gripper.pos"] == pytest.approx(20.0, abs=1e-3)  # 40 of 70 mm -> 20 of 35 mm
        world.arms["A"].stop_feedback()
        time.sleep(0.8)
        with pytest.raises(LeaderError, match=r"leader A on .*: no joint command for .*no gripper command for"):
            leader.read()
        leader.disconnect()
    finally:
        world.stop()


def test_a_piper_leader_checks_its_can_interface_first():
    from lerobot_triman.robots.piper_arm.can_interface import CanInterfaceError
    from lerobot_triman.teleoperators.triman_pairwise.leaders import PiperLeader

    with pytest.raises(CanInterfaceError, match=r"leader A: CAN interface 'nocan9' not found"):
        PiperLeader("A", "nocan9").connect()

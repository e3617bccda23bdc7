"""Leader devices for `triman_pairwise`: anything that `connect()`s, `read()`s a per-arm pose and `disconnect()`s.

A pose is a dict of `joint_1.pos` ... `joint_6.pos` (degrees) and `gripper.pos` (millimetres), the follower's
feature names, so any LeRobot leader device with the same features can plug in.
"""

import math
import time
from typing import Protocol

from lerobot_triman.errors import FixableError
from lerobot_triman.piper_frames import (
    FEEDBACK_FRAMES,
    GRIPPER_COMMAND,
    JOINT_COMMANDS,
    FrameLog,
    ReaderBehind,
)
from lerobot_triman.piper_port import close_interface, open_interface
from lerobot_triman.piper_spec import GRIPPER, JOINTS

LEADER_FRAMES = (*JOINT_COMMANDS, GRIPPER_COMMAND)  # the pose a leader sends


class LeaderError(FixableError, RuntimeError):
    """A leader cannot be read; the message names it and what to do."""


class Leader(Protocol):
    name: str

    def connect(self) -> None: ...

    def read(self) -> dict[str, float]: ...

    def disconnect(self) -> None: ...


def scale_gripper(mm: float, leader_range: tuple[float, float], follower_range: tuple[float, float]) -> float:
    """A leader's gripper opening (mm) mapped linearly from its [closed, open] range onto the follower's, clipped
    to the follower's range."""
    (l0, l1), (f0, f1) = leader_range, follower_range
    return min(max(f0 + (mm - l0) * (f1 - f0) / (l1 - l0), f0), f1)


class PiperLeader:
    """A Piper leader (set with MasterSlaveConfig(0xFA, 0, 0, 0) and a power cycle) on its own CAN interface. A
    leader sends only control frames, the joint and gripper commands a follower would take (0x155-0x157, 0x159,
    and 0x151; `double_piper.MD` 2.1): no status, joint or gripper feedback. piper_sdk keeps the latest ones.
    Both must have arrived within `timeout_s`: a missing gripper frame must not read as a closed gripper. As the
    followers do, a read waits for a process that was busy (a GIL hold) to catch up with frames already queued."""

    def __init__(
        self,
        name: str,
        channel: str,
        *,
        bustype: str = "socketcan",
        timeout_s: float = 0.2,
        gripper_range_mm: tuple[float, float] = (0.0, 70.0),
        follower_gripper_range_mm: tuple[float, float] = (0.0, 70.0),
    ):
        self.name, self.channel, self.bustype, self.timeout_s = name, channel, bustype, timeout_s
        self.gripper_range_mm, self.follower_gripper_range_mm = (
            tuple(gripper_range_mm),
            tuple(follower_gripper_range_mm),
        )
        self.sdk = None
        self.frames: FrameLog | None = None

    @property
    def _where(self) -> str:
        return f"leader {self.name} on '{self.channel}'"

    def connect(self) -> None:
        if self.bustype == "socketcan":
            from lerobot_triman.robots.piper_arm.can_interface import check_can_interface

            check_can_interface(self.channel, role=f"leader {self.name}", fix_flag=self._flag)
        self.sdk, self.frames = open_interface(self.channel, self.bustype, piper_init=False)
        # Listen a whole window at least: a follower's feedback that has not come yet is not an absent one.
        opened = time.monotonic()
        deadline = opened + 10 * self.timeout_s
        while time.monotonic() < deadline and (
            self.frames.missing(LEADER_FRAMES, self.timeout_s) or time.monotonic() < opened + self.timeout_s
        ):
            time.sleep(0.005)
        try:
            self._check_connected()
        except LeaderError:
            self.disconnect()
            raise

    @property
    def _flag(self) -> str:
        return f"--teleop.leader_{self.name.lower()}_can_interface"

    def _check_connected(self) -> None:
        missing = self.frames.missing(LEADER_FRAMES, self.timeout_s)
        feedback = not self.frames.missing(FEEDBACK_FRAMES, self.timeout_s)
        if feedback and not set(JOINT_COMMANDS) & set(missing):
            raise LeaderError(
                f"{self._where}: a leader and a follower share this bus (joint commands 0x155-0x157 and joint "
                "feedback both arrive), and the leader drives the follower directly. Fix: give each arm its own "
                f"USB-CAN adapter and set {self._flag} to the leader's (`lerobot-triman-can doctor` shows what is "
                "on each interface)"
            )
        if feedback:
            raise LeaderError(
                f"{self._where}: this is a follower (it sends joint feedback), not a leader; a leader sends control "
                f"frames only. Fix: set {self._flag} to the leader's adapter (`lerobot-triman-can doctor` shows "
                "which arm is on which interface), or make this arm a leader: MasterSlaveConfig(0xFA, 0, 0, 0), "
                "then power-cycle it"
            )
        if set(JOINT_COMMANDS) & set(missing):
            raise LeaderError(
                f"{self._where} sends no joint commands (0x155-0x157). Fix: check the leader is powered and its CAN "
                "cable goes to this adapter; an arm that is not yet a leader becomes one with "
                "MasterSlaveConfig(0xFA, 0, 0, 0) and a power cycle (its teach button gives drag-teach mode, which "
                "is not a leader and sends nothing)"
            )
        if missing:
            raise LeaderError(
                f"{self._where} sends joint commands but no gripper command (0x159), so its gripper would read as "
                "closed: check that the leader's gripper (teaching handle) is attached and powered"
            )

    def read(self) -> dict[str, float]:
        try:
            # Fresh as of the moment of asking: frames parsed while catching up count, though by now they are older.
            age = self.frames.await_fresh(LEADER_FRAMES, self.timeout_s, self.timeout_s)
        except ReaderBehind as late:
            raise LeaderError(
                f"{self._where}: this process reads the leader's frames {late.age_s:.3f} s late and does not catch "
                "up. Fix: lower the machine's load (fewer cameras, slower image writers)"
            ) from late
        if age > self.timeout_s:
            stale = set(self.frames.missing(LEADER_FRAMES, self.timeout_s)) or set(LEADER_FRAMES)
            ages = []
            for kind, ids in (("joint", JOINT_COMMANDS), ("gripper", (GRIPPER_COMMAND,))):
                if set(ids) & stale:
                    age = self.frames.age_s(ids)
                    ages.append(f"no {kind} command " + ("ever" if math.isinf(age) else f"for {age:.2f} s"))
            raise LeaderError(f"{self._where}: {', '.join(ages)} (timeout {self.timeout_s} s)")
        ctrl = self.sdk.GetArmJointCtrl().joint_ctrl
        values = [ctrl.joint_1, ctrl.joint_2, ctrl.joint_3, ctrl.joint_4, ctrl.joint_5, ctrl.joint_6]
        pose = {key: v / 1000.0 for key, v in zip(JOINTS, values, strict=True)}
        opening = self.sdk.GetArmGripperCtrl().gripper_ctrl.grippers_angle / 1000.0
        pose[GRIPPER] = scale_gripper(opening, self.gripper_range_mm, self.follower_gripper_range_mm)
        return pose

    def disconnect(self) -> None:
        if self.sdk is not None:
            close_interface(self.sdk)
            self.sdk = None

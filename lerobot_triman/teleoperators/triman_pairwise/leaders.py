"""Leader devices for `triman_pairwise`: anything that `connect()`s, `read()`s a per-arm pose and `disconnect()`s.

A pose is a dict of `joint_1.pos` ... `joint_6.pos` (degrees) and `gripper.pos` (millimetres), the follower's
feature names, so any LeRobot leader device with the same features can plug in.
"""

import math
import time
from typing import Protocol

from lerobot_triman.piper_spec import GRIPPER, JOINTS

LINKAGE_TEACHING = 0x06


class LeaderError(RuntimeError):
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
    """A Piper in teaching (leader) mode on its own CAN interface. In that mode the arm broadcasts the joint and
    gripper commands (0x155-0x157, 0x159) a follower would take; piper_sdk keeps the latest ones. Both must be
    fresher than `timeout_s`: a missing gripper frame must not read as a closed gripper."""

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

    def connect(self) -> None:
        from piper_sdk import C_PiperInterface_V2

        if self.bustype == "socketcan":
            from lerobot_triman.robots.piper_arm.can_interface import check_can_interface

            flag = f"--teleop.leader_{self.name.lower()}_can_interface"
            check_can_interface(self.channel, role=f"leader {self.name}", fix_flag=flag)
        sdk = C_PiperInterface_V2(self.channel, judge_flag=False, can_auto_init=False)
        sdk.CreateCanBus(self.channel, bustype=self.bustype, judge_flag=False)
        sdk.ConnectPort(piper_init=False)
        self.sdk = sdk
        deadline = time.monotonic() + 10 * self.timeout_s
        while time.monotonic() < deadline and self._stale():
            time.sleep(0.005)
        if not (stale := self._stale()):
            return
        mode = int(sdk.GetArmStatus().arm_status.ctrl_mode)
        self.disconnect()
        if "joint" in stale:
            hint = "it is not in teaching mode: press its teach button" if mode != LINKAGE_TEACHING else "check it"
            raise LeaderError(f"leader {self.name} on '{self.channel}' sends no joint commands; {hint}")
        raise LeaderError(
            f"leader {self.name} on '{self.channel}' sends joint commands but no gripper command (0x159), so its "
            "gripper would read as closed: check that the leader's gripper (teaching handle) is attached and powered"
        )

    def _ages_s(self) -> dict[str, float]:
        stamps = {"joint": self.sdk.GetArmJointCtrl().time_stamp, "gripper": self.sdk.GetArmGripperCtrl().time_stamp}
        now = time.time()
        return {frame: math.inf if not stamp else now - stamp for frame, stamp in stamps.items()}

    def _stale(self) -> dict[str, float]:
        return {frame: age for frame, age in self._ages_s().items() if age > self.timeout_s}

    def read(self) -> dict[str, float]:
        if stale := self._stale():
            ages = ", ".join(
                f"no {frame} command " + ("ever" if math.isinf(age) else f"for {age:.2f} s")
                for frame, age in stale.items()
            )
            raise LeaderError(f"leader {self.name} on '{self.channel}': {ages} (timeout {self.timeout_s} s)")
        ctrl = self.sdk.GetArmJointCtrl().joint_ctrl
        values = [ctrl.joint_1, ctrl.joint_2, ctrl.joint_3, ctrl.joint_4, ctrl.joint_5, ctrl.joint_6]
        pose = {key: v / 1000.0 for key, v in zip(JOINTS, values, strict=True)}
        opening = self.sdk.GetArmGripperCtrl().gripper_ctrl.grippers_angle / 1000.0
        pose[GRIPPER] = scale_gripper(opening, self.gripper_range_mm, self.follower_gripper_range_mm)
        return pose

    def disconnect(self) -> None:
        if self.sdk is not None:
            self.sdk.DisconnectPort()
            self.sdk = None

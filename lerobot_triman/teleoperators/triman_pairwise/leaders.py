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


class PiperLeader:
    """A Piper in teaching (leader) mode on its own CAN interface. In that mode the arm broadcasts the joint and
    gripper commands (0x155-0x157, 0x159) a follower would take; piper_sdk keeps the latest ones."""

    def __init__(self, name: str, channel: str, *, bustype: str = "socketcan", timeout_s: float = 0.2):
        self.name, self.channel, self.bustype, self.timeout_s = name, channel, bustype, timeout_s
        self.sdk = None

    def connect(self) -> None:
        from piper_sdk import C_PiperInterface_V2

        sdk = C_PiperInterface_V2(self.channel, judge_flag=False, can_auto_init=False)
        sdk.CreateCanBus(self.channel, bustype=self.bustype, judge_flag=False)
        sdk.ConnectPort(piper_init=False)
        self.sdk = sdk
        deadline = time.monotonic() + 10 * self.timeout_s
        while time.monotonic() < deadline and self._age_s() > self.timeout_s:
            time.sleep(0.005)
        if self._age_s() > self.timeout_s:
            mode = int(sdk.GetArmStatus().arm_status.ctrl_mode)
            self.disconnect()
            hint = "it is not in teaching mode: press its teach button" if mode != LINKAGE_TEACHING else "check it"
            raise LeaderError(f"leader {self.name} on '{self.channel}' sends no joint commands; {hint}")

    def _age_s(self) -> float:
        stamp = self.sdk.GetArmJointCtrl().time_stamp
        return math.inf if not stamp else time.time() - stamp

    def read(self) -> dict[str, float]:
        if (age := self._age_s()) > self.timeout_s:
            raise LeaderError(f"leader {self.name} on '{self.channel}': no joint commands for {age:.2f} s")
        ctrl = self.sdk.GetArmJointCtrl().joint_ctrl
        values = [ctrl.joint_1, ctrl.joint_2, ctrl.joint_3, ctrl.joint_4, ctrl.joint_5, ctrl.joint_6]
        pose = {key: v / 1000.0 for key, v in zip(JOINTS, values, strict=True)}
        pose[GRIPPER] = self.sdk.GetArmGripperCtrl().gripper_ctrl.grippers_angle / 1000.0
        return pose

    def disconnect(self) -> None:
        if self.sdk is not None:
            self.sdk.DisconnectPort()
            self.sdk = None

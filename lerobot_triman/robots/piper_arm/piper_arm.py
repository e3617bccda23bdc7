"""One AgileX Piper arm through the real piper_sdk, with every command clamped, slew-limited and never invented.

Features: `joint_1.pos` ... `joint_6.pos` in degrees and `gripper.pos`, the gripper opening in millimetres
(piper_sdk works in 0.001 deg and 0.001 mm).
"""

import logging
import math
import os
import time
from dataclasses import dataclass

from lerobot.robots.utils import ensure_safe_goal_position

from lerobot_triman.piper_spec import FEATURES, GRIPPER, JOINTS, LIMITS

from .config_piper_arm import PiperArmConfig

logger = logging.getLogger(__name__)

CTRL_CAN, MOVE_J, LINKAGE_TEACHING = 0x01, 0x01, 0x06


class PiperArmError(RuntimeError):
    """A Piper cannot be used safely; the message names the arm and what to do."""


@dataclass(frozen=True)
class MotionSettings:
    speed_percent: int  # of the Piper's maximum joint speed, for normal operation
    connect_speed_percent: int  # while reaching the first command after connect, and while resting
    max_relative_target: float | None  # cap on |goal - present| per command (deg, and mm for the gripper)
    feedback_timeout_s: float  # joint feedback older than this stops the arm
    enable_timeout_s: float
    gripper_effort: int  # 0.001 N·m, 0..5000


def intersect_limits(own: dict[str, list[float]]) -> dict[str, tuple[float, float]]:
    """The Piper's limits, tightened by configured ones; ValueError for unknown features or empty ranges."""
    limits = dict(LIMITS)
    for key, (low, high) in own.items():
        if key not in limits:
            raise ValueError(f"limits: unknown feature '{key}' (one of {list(FEATURES)})")
        low, high = max(low, limits[key][0]), min(high, limits[key][1])
        if low > high:
            raise ValueError(f"limits: {key} [{low}, {high}] leaves no range inside the Piper's {limits[key]}")
        limits[key] = (low, high)
    return limits


class PiperArm:
    """A Piper follower. `bustype` is `socketcan` for hardware or `virtual` for the CAN simulator."""

    def __init__(self, name: str, config: PiperArmConfig, motion: MotionSettings, *, bustype: str, channel: str):
        self.name, self.config, self.motion = name, config, motion
        self.bustype, self.channel = bustype, channel
        self.limits = intersect_limits(config.limits)
        self.sdk = None
        self.last_command: dict[str, float] | None = None
        self.engaged = False  # True once the arm follows commands normally (after its slow approach)

    @property
    def is_connected(self) -> bool:
        return self.sdk is not None

    # Connecting ------------------------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the bus, check the arm is a healthy follower, enable it and hold where it stands. Never sends the
        reset / e-stop-resume frame (it cuts motor power) and never moves the arm."""
        from piper_sdk import C_PiperInterface_V2

        if self.bustype == "socketcan" and not os.path.exists(f"/sys/class/net/{self.channel}"):
            raise PiperArmError(
                f"arm {self.name}: CAN interface '{self.channel}' not found. Fix: plug in its USB-CAN adapter and "
                f"bring it up (`sudo ip link set {self.channel} up type can bitrate 1000000`), or set "
                f"--robot.{self.name}_arm.can_interface"
            )
        sdk = C_PiperInterface_V2(self.channel, judge_flag=False, can_auto_init=False)
        sdk.CreateCanBus(self.channel, bustype=self.bustype, judge_flag=False)
        sdk.ConnectPort(piper_init=True)
        self.sdk = sdk
        try:
            self._await_feedback()
            self._check_status()
            self._enable()
            present = self.read()
            self.last_command = dict(present)
            self._set_speed(self.motion.connect_speed_percent)
            self._send(present)  # the first command is where the arm already is
            self._set_speed(self.motion.speed_percent)
        except BaseException:
            self._close()
            raise

    def _await_feedback(self) -> None:
        deadline = time.monotonic() + self.motion.enable_timeout_s
        while time.monotonic() < deadline:
            if self._feedback_age_s() < self.motion.feedback_timeout_s:
                return
            time.sleep(0.005)
        raise PiperArmError(
            f"arm {self.name}: no joint feedback on '{self.channel}' within {self.motion.enable_timeout_s} s. "
            "Fix: check the arm is powered and its CAN cable and adapter are connected"
        )

    def _fault(self) -> str | None:
        """What makes the arm unusable according to its status frame, with the fix; None when healthy."""
        status = self.sdk.GetArmStatus().arm_status
        if int(status.ctrl_mode) == LINKAGE_TEACHING:
            return (
                "it is in teaching (leader) mode and would not follow commands. Fix: configure it as a follower "
                "(MasterSlaveConfig(0xFC, 0, 0, 0)) and power-cycle it"
            )
        if int(status.arm_status) != 0 or int(status.err_code) != 0:
            return (
                f"reports status {int(status.arm_status):#04x}, error bits {int(status.err_code):#06x}. Fix: clear the "
                "fault on the arm (check joint limits and collisions), then reconnect"
            )
        return None

    def _check_status(self) -> None:
        if fault := self._fault():
            raise PiperArmError(f"arm {self.name}: {fault}")

    def _enable(self) -> None:
        deadline = time.monotonic() + self.motion.enable_timeout_s
        while time.monotonic() < deadline:
            if self.sdk.EnablePiper():
                self.sdk.GripperCtrl(0, self.motion.gripper_effort, 0x01, 0)  # enable the gripper motor, no target
                return
            time.sleep(0.01)
        states = self.sdk.GetArmEnableStatus()
        off = [i + 1 for i, on in enumerate(states) if not on]
        raise PiperArmError(
            f"arm {self.name}: motors {off} did not enable within {self.motion.enable_timeout_s} s. Fix: check the "
            "arm's power supply and emergency stop, then reconnect"
        )

    # Reading ---------------------------------------------------------------------------------------------------
    def _feedback_age_s(self) -> float:
        stamp = self.sdk.GetArmJointMsgs().time_stamp
        return math.inf if not stamp else time.time() - stamp

    def check_health(self) -> None:
        """Raise if feedback is stale or the arm reports a fault: nothing may be sent then."""
        age = self._feedback_age_s()
        if age > self.motion.feedback_timeout_s:
            raise PiperArmError(
                f"arm {self.name}: no joint feedback for {age:.3f} s (limit {self.motion.feedback_timeout_s} s); "
                "motion stopped. Fix: check the CAN connection of this arm"
            )
        if fault := self._fault():
            raise PiperArmError(f"arm {self.name}: motion stopped: {fault}")

    def read(self) -> dict[str, float]:
        """Present joint angles (deg) and gripper opening (mm)."""
        self.check_health()
        joints = self.sdk.GetArmJointMsgs().joint_state
        gripper = self.sdk.GetArmGripperMsgs().gripper_state
        values = [joints.joint_1, joints.joint_2, joints.joint_3, joints.joint_4, joints.joint_5, joints.joint_6]
        present = {key: value / 1000.0 for key, value in zip(JOINTS, values, strict=True)}
        present[GRIPPER] = gripper.grippers_angle / 1000.0
        return present

    # Writing ---------------------------------------------------------------------------------------------------
    def safe_goal(self, action: dict[str, float], present: dict[str, float]) -> dict[str, float]:
        """Missing or non-finite entries hold the last command; then clamp to the limits, then cap the step."""
        goal = {}
        for key in FEATURES:
            value = action.get(key)
            if value is None or not math.isfinite(float(value)):
                value = self.last_command[key]
            low, high = self.limits[key]
            goal[key] = min(max(float(value), low), high)
        if self.motion.max_relative_target is not None:
            goal = ensure_safe_goal_position(
                {k: (goal[k], present[k]) for k in FEATURES}, float(self.motion.max_relative_target)
            )
            goal = {k: min(max(v, self.limits[k][0]), self.limits[k][1]) for k, v in goal.items()}
        return goal

    def write(self, action: dict[str, float]) -> dict[str, float]:
        """Send a (possibly partial) command; returns what was actually sent."""
        present = self.read()
        goal = self.safe_goal(action, present)
        self._send(goal)
        return goal

    def _send(self, goal: dict[str, float]) -> None:
        self.sdk.JointCtrl(*(round(goal[k] * 1000) for k in JOINTS))
        self.sdk.GripperCtrl(round(goal[GRIPPER] * 1000), self.motion.gripper_effort, 0x01, 0)
        self.last_command = dict(goal)

    def _set_speed(self, percent: int) -> None:
        self.sdk.MotionCtrl_2(CTRL_CAN, MOVE_J, int(percent), 0x00)

    # Disconnecting ---------------------------------------------------------------------------------------------
    def disconnect(self, mode: str, timeout_s: float = 10.0) -> None:
        """`hold`: stop sending; the enabled arm holds its last target. `rest`: move slowly to the rest pose, then
        disable the motors."""
        if self.sdk is None:
            return
        try:
            if mode == "rest":
                self._rest(timeout_s)
                self._disable()
        finally:
            self._close()

    def _rest(self, timeout_s: float) -> None:
        self._set_speed(self.motion.connect_speed_percent)
        target = {k: self.config.rest_pose.get(k, self.last_command[k]) for k in FEATURES}
        target = {k: min(max(v, self.limits[k][0]), self.limits[k][1]) for k, v in target.items()}
        self._send(target)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            present = self.read()
            if all(abs(present[k] - target[k]) < 0.5 for k in FEATURES):
                return
            time.sleep(0.02)
        logger.warning("arm %s did not reach its rest pose within %.1f s; disabling anyway", self.name, timeout_s)

    def _disable(self) -> None:
        """Disable all motors and wait until the drivers confirm it."""
        deadline = time.monotonic() + self.motion.enable_timeout_s
        while time.monotonic() < deadline:
            self.sdk.DisableArm(7)
            time.sleep(0.02)
            if not any(self.sdk.GetArmEnableStatus()):
                return
        logger.warning(
            "arm %s: motors did not confirm disabling within %.1f s", self.name, self.motion.enable_timeout_s
        )

    def _close(self) -> None:
        if self.sdk is not None:
            self.sdk.DisconnectPort()
            self.sdk = None

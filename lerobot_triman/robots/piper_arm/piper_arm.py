"""One AgileX Piper arm through the real piper_sdk, with every command clamped, slew-limited and never invented.

Features: `joint_1.pos` ... `joint_6.pos` in degrees and `gripper.pos`, the gripper opening in millimetres
(piper_sdk works in 0.001 deg and 0.001 mm).

The arm guards itself whatever drives it: after connect and after any pause in commands it approaches its
command slowly (`approach`), it checks on every read that the arm is still talking, in CAN control and free of
faults (`faults`), and it never sends the reset / e-stop-resume frame, which cuts motor power.
"""

import logging
import math
import select
import time
from dataclasses import dataclass

from lerobot.robots.utils import ensure_safe_goal_position

from lerobot_triman.piper_spec import FEATURES, GRIPPER, JOINTS, LIMITS

from .approach import Approach, ApproachSettings, worst_offset
from .config_piper_arm import PiperArmConfig
from .faults import CTRL_CAN, ArmReport, disabled_motors, faults, warnings

logger = logging.getLogger(__name__)

MOVE_J = 0x01
JOINT_FEEDBACK_IDS = (0x2A5, 0x2A6, 0x2A7)
FRESH_AFTER_PAUSE_S = 0.02  # the first command after a pause waits for feedback at most this old
CATCH_UP_S = 1.0  # longest wait for this process to read frames the arm has already sent
ASSUMED_MAX_JOINT_SPEED_DEG_S = 180.0  # when the arm has not answered its limit query
REST_TOLERANCE = 1.0  # deg / mm: the rest pose counts as reached


class PiperArmError(RuntimeError):
    """A Piper cannot be used safely; the message names the arm and what to do."""


@dataclass(frozen=True)
class MotionSettings:
    speed_percent: int  # of the Piper's maximum joint speed, once engaged
    approach: ApproachSettings
    max_relative_target: float | None  # cap on |goal - present| per command (deg, and mm for the gripper)
    feedback_timeout_s: float  # no joint feedback for this long stops the arm
    enable_timeout_s: float
    rest_timeout_s: float  # longest wait for the rest pose before disabling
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


class FeedbackClock:
    """When the arm's latest joint frame arrived on the bus (`Message.timestamp`: the kernel's arrival time on
    socketcan, the wire time on the simulator's link), not when this process got round to parsing it."""

    def __init__(self, sdk):
        self.arrival = 0.0
        port = sdk.GetCanBus()
        self._bus = port.recv_bus  # piper_sdk 0.6 reads and writes on separate buses
        parse = port.callback_function

        def on_frame(msg):
            parse(msg)
            if msg.arbitration_id in JOINT_FEEDBACK_IDS:
                self.arrival = msg.timestamp

        port.callback_function = on_frame

    def age_s(self) -> float:
        return time.time() - self.arrival if self.arrival else math.inf

    def backlog(self) -> bool:
        """Frames wait in the receive queue (the SDK's reader thread is behind)."""
        try:
            return bool(select.select([self._bus.fileno()], [], [], 0)[0])
        except (NotImplementedError, OSError, ValueError):
            return False


class PiperArm:
    """A Piper follower. `bustype` is `socketcan` for hardware or `triman_sim` for the simulator."""

    def __init__(self, name: str, config: PiperArmConfig, motion: MotionSettings, *, bustype: str, channel: str):
        self.name, self.config, self.motion = name, config, motion
        self.bustype, self.channel = bustype, channel
        self.limits = intersect_limits(config.limits)
        self.sdk = None
        self.clock: FeedbackClock | None = None
        self.approach = Approach(motion.approach)
        self.last_command: dict[str, float] | None = None
        self.on_engaged = None  # called with the arm's name when it engages (the sim marks it in its trace)
        self._warned: list[str] = []
        self._approach_percent = 1
        self._reported_s = -math.inf

    @property
    def is_connected(self) -> bool:
        return self.sdk is not None

    @property
    def engaged(self) -> bool:
        return self.approach.engaged

    # Connecting ------------------------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the bus, check the arm is a healthy follower, enable it where it stands (gripper included) and
        take CAN control at the approach speed. Never sends the reset / e-stop-resume frame."""
        from piper_sdk import C_PiperInterface_V2

        if self.bustype == "socketcan":
            from .can_interface import check_can_interface

            check_can_interface(
                self.channel, role=f"arm {self.name}", fix_flag=f"--robot.{self.name}_arm.can_interface"
            )
        sdk = C_PiperInterface_V2(self.channel, judge_flag=False, can_auto_init=False)
        sdk.CreateCanBus(self.channel, bustype=self.bustype, judge_flag=False)
        self.clock = FeedbackClock(sdk)
        sdk.ConnectPort(piper_init=True)
        self.sdk = sdk
        try:
            self._await_feedback()
            self._check(connected=False)
            self._enable()
            self._approach_percent = self._percent_for(self.motion.approach.speed_deg_s)
            self._take_can_control()
            present = self._present()
            self._send(present)  # hold where it stands
            logger.info("arm %s connected; it approaches its first command at %s", self.name, self._speeds())
        except BaseException:
            self._close()
            raise

    def _speeds(self) -> str:
        a = self.motion.approach
        return f"{a.speed_deg_s:g} deg/s, gripper {a.speed_mm_s:g} mm/s"

    def _await_feedback(self) -> None:
        deadline = time.monotonic() + self.motion.enable_timeout_s
        while time.monotonic() < deadline:
            if self.clock.age_s() < self.motion.feedback_timeout_s and self.sdk.GetArmStatus().time_stamp:
                return
            time.sleep(0.005)
        raise PiperArmError(
            f"arm {self.name}: no joint feedback on '{self.channel}' within {self.motion.enable_timeout_s} s. "
            "Fix: check the arm is powered and its CAN cable and adapter are connected"
        )

    def _enable(self) -> None:
        """Enable the joint motors, then the gripper at its present opening (GripperCtrl(0) would close it)."""
        deadline = time.monotonic() + self.motion.enable_timeout_s
        while time.monotonic() < deadline:
            if self.sdk.EnablePiper():
                opening = round(self.sdk.GetArmGripperMsgs().gripper_state.grippers_angle)
                self.sdk.GripperCtrl(opening, self.motion.gripper_effort, 0x01, 0)
                return
            time.sleep(0.01)
        off = disabled_motors(self._report())
        raise PiperArmError(
            f"arm {self.name}: motors {off} did not enable within {self.motion.enable_timeout_s} s. Fix: check the "
            "arm's power supply and emergency stop, then reconnect"
        )

    def _take_can_control(self) -> None:
        deadline = time.monotonic() + self.motion.enable_timeout_s
        while time.monotonic() < deadline:
            self._set_speed(self._approach_percent)
            time.sleep(0.02)
            if int(self.sdk.GetArmStatus().arm_status.ctrl_mode) == CTRL_CAN:
                return
        raise PiperArmError(
            f"arm {self.name}: did not enter CAN control within {self.motion.enable_timeout_s} s. Fix: check that "
            "nothing else (a teach pendant, another program) controls it, then reconnect"
        )

    def _percent_for(self, speed_deg_s: float) -> int:
        """The speed setting at which no joint exceeds `speed_deg_s`, from the arm's reported joint speeds."""
        motors = self.sdk.GetAllMotorAngleLimitMaxSpd().all_motor_angle_limit_max_spd.motor
        reported = [m.max_joint_spd / 1000 * 180 / math.pi for m in motors[1:7] if m.max_joint_spd > 0]
        fastest = max(reported) if len(reported) == 6 else ASSUMED_MAX_JOINT_SPEED_DEG_S
        return max(1, min(100, math.floor(100 * speed_deg_s / fastest)))

    # Health ----------------------------------------------------------------------------------------------------
    def _report(self) -> ArmReport:
        status = self.sdk.GetArmStatus().arm_status
        low = self.sdk.GetArmLowSpdInfoMsgs()
        motors = [getattr(low, f"motor_{i}") for i in range(1, 7)]
        gripper = self.sdk.GetArmGripperMsgs().gripper_state.foc_status
        return ArmReport(
            ctrl_mode=int(status.ctrl_mode),
            arm_status=int(status.arm_status),
            error_word=int(status.err_code),
            drivers=tuple(vars(m.foc_status) for m in motors),
            gripper=vars(gripper),
        )

    def _check(self, *, connected: bool) -> None:
        report = self._report()
        if found := faults(report, connected=connected):
            raise PiperArmError(f"arm {self.name}: motion stopped: {'; '.join(found)}")
        if connected and (off := disabled_motors(report)):
            raise PiperArmError(
                f"arm {self.name}: motion stopped: motors {off} lost their enable (power cut or emergency stop). "
                "Fix: check the arm's power and emergency stop, then reconnect"
            )
        news = warnings(report)
        for warning in news:
            if warning not in self._warned:
                logger.warning("arm %s: %s", self.name, warning)
        self._warned = news

    def _await_fresh(self, max_age_s: float) -> float:
        """The feedback's age, once it is at most `max_age_s` or the arm has proven silent.

        A busy process (a long GIL hold in LeRobot's save_episode, say) leaves frames queued for the SDK's reader
        thread: wait while it works through them, up to CATCH_UP_S. A receive queue that overflowed meanwhile
        (socketcan's, like ours, holds about 90 ms of a Piper's frames) leaves only old frames: then wait for a
        frame that arrives from now on, up to the feedback timeout. A silent arm sends none and is reported."""
        deadline = time.monotonic() + CATCH_UP_S
        age = self.clock.age_s()
        while age > max_age_s and self.clock.backlog():
            if time.monotonic() > deadline:
                raise PiperArmError(
                    f"arm {self.name}: this process reads the arm's feedback {age:.3f} s late and does not catch up; "
                    "motion stopped. Fix: lower the machine's load (fewer cameras, slower image writers)"
                )
            time.sleep(0.001)  # lets the SDK's reader thread take the GIL
            age = self.clock.age_s()
        asked, deadline = time.time(), time.monotonic() + self.motion.feedback_timeout_s
        while age > max_age_s and time.monotonic() < deadline:
            time.sleep(0.001)
            if self.clock.arrival >= asked:
                return self.clock.age_s()
        return age

    def check_health(self, max_age_s: float | None = None) -> None:
        """Raise if the arm stopped talking or reports a fault: nothing may be sent then."""
        age = self._await_fresh(self.motion.feedback_timeout_s if max_age_s is None else max_age_s)
        if age > self.motion.feedback_timeout_s:
            raise PiperArmError(
                f"arm {self.name}: no joint feedback for {age:.3f} s (limit {self.motion.feedback_timeout_s} s); "
                "motion stopped. Fix: check the CAN connection of this arm"
            )
        self._check(connected=True)

    def _present(self) -> dict[str, float]:
        joints = self.sdk.GetArmJointMsgs().joint_state
        gripper = self.sdk.GetArmGripperMsgs().gripper_state
        values = [joints.joint_1, joints.joint_2, joints.joint_3, joints.joint_4, joints.joint_5, joints.joint_6]
        present = {key: value / 1000.0 for key, value in zip(JOINTS, values, strict=True)}
        present[GRIPPER] = gripper.grippers_angle / 1000.0
        return present

    def read(self) -> dict[str, float]:
        """Present joint angles (deg) and gripper opening (mm)."""
        self.check_health()
        return self._present()

    # Writing ---------------------------------------------------------------------------------------------------
    def safe_goal(self, action: dict[str, float], present: dict[str, float]) -> dict[str, float]:
        """Missing or non-finite entries hold the last command, then clamp to the limits; before engagement the
        approach ramp; then cap the step from the present position."""
        target = {}
        for key in FEATURES:
            value = action.get(key)
            if value is None or not math.isfinite(float(value)):
                value = self.last_command[key]
            low, high = self.limits[key]
            target[key] = min(max(float(value), low), high)
        engaged = self.approach.engaged
        goal = self.approach.step(target, present, time.monotonic())
        if self.approach.engaged and not engaged:
            self._on_engaged()
        elif not self.approach.engaged:
            self._report_approach(target, present)
        if self.motion.max_relative_target is not None:
            goal = ensure_safe_goal_position(
                {k: (goal[k], present[k]) for k in FEATURES}, float(self.motion.max_relative_target)
            )
            goal = {k: min(max(v, self.limits[k][0]), self.limits[k][1]) for k, v in goal.items()}
        return goal

    def write(self, action: dict[str, float]) -> dict[str, float]:
        """Send a (possibly partial) command; returns what was actually sent."""
        now = time.monotonic()
        if self.approach.needs_restart(now):
            self.check_health(max_age_s=FRESH_AFTER_PAUSE_S)
            present = self._present()
            if self.approach.engaged:
                logger.info("arm %s: commands paused; approaching again at %s", self.name, self._speeds())
            self.approach.restart(present, now)
            self._set_speed(self._approach_percent)
        else:
            self.check_health()
            present = self._present()
        goal = self.safe_goal(action, present)
        self._send(goal)
        return goal

    def _on_engaged(self) -> None:
        if self.on_engaged is not None:  # first, so that the simulator's trace marks it before the arm speeds up
            self.on_engaged(self.name)
        self._set_speed(self.motion.speed_percent)
        logger.info("arm %s engaged: following its commands", self.name)

    def _report_approach(self, target: dict[str, float], present: dict[str, float]) -> None:
        now = time.monotonic()
        if now - self._reported_s >= 1.0:
            self._reported_s = now
            key, off = worst_offset(target, present, self.motion.approach)
            logger.info("arm %s approaching its command slowly: %s off by %+.1f", self.name, key, off)

    def _send(self, goal: dict[str, float]) -> None:
        self.sdk.JointCtrl(*(round(goal[k] * 1000) for k in JOINTS))
        self.sdk.GripperCtrl(round(goal[GRIPPER] * 1000), self.motion.gripper_effort, 0x01, 0)
        self.last_command = dict(goal)

    def _set_speed(self, percent: int) -> None:
        self.sdk.MotionCtrl_2(CTRL_CAN, MOVE_J, int(percent), 0x00)

    # Disconnecting ---------------------------------------------------------------------------------------------
    def rest_target(self) -> dict[str, float]:
        target = {k: self.config.rest_pose.get(k, self.last_command[k]) for k in FEATURES}
        return {k: min(max(v, self.limits[k][0]), self.limits[k][1]) for k, v in target.items()}

    def begin_rest(self) -> None:
        """Start moving to the rest pose at the approach speed (`rest_step` continues)."""
        self.approach.restart(self._present(), time.monotonic())
        self._set_speed(self._approach_percent)

    def rest_step(self) -> bool:
        """One step toward the rest pose; True once it is reached (within REST_TOLERANCE)."""
        self.check_health()
        target, present = self.rest_target(), self._present()
        if all(abs(present[k] - target[k]) <= REST_TOLERANCE for k in FEATURES):
            return True
        self._send(self.approach.step(target, present, time.monotonic()))
        return False

    def finish_rest(self, reached: bool) -> None:
        """Disable the motors if the rest pose was reached; otherwise hold where the arm is and raise, since a
        Piper without torque off its rests falls."""
        if reached:
            self._disable()
            return
        target, present = self.rest_target(), self._present()
        self._send(present)
        key, off = worst_offset(target, present, self.motion.approach)
        raise PiperArmError(
            f"arm {self.name}: did not reach its rest pose within {self.motion.rest_timeout_s} s ({key} off by "
            f"{off:+.1f}); left enabled and holding where it is, since without torque it would fall. Fix: support "
            "the arm or move it to rest by hand before powering it off"
        )

    def _disable(self) -> None:
        """Disable all motors and wait until the drivers confirm it."""
        deadline = time.monotonic() + self.motion.enable_timeout_s
        while time.monotonic() < deadline:
            self.sdk.DisableArm(7)
            time.sleep(0.02)
            if not any(self.sdk.GetArmEnableStatus()):
                logger.info("arm %s at rest and disabled", self.name)
                return
        logger.warning(
            "arm %s: motors did not confirm disabling within %.1f s", self.name, self.motion.enable_timeout_s
        )

    def close(self) -> None:
        """Stop talking to the arm; an enabled arm holds its last target."""
        self._close()

    def _close(self) -> None:
        if self.sdk is not None:
            self.sdk.DisconnectPort()
            self.sdk = None

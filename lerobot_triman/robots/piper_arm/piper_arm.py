"""One AgileX Piper arm through the real piper_sdk, with every command clamped, slew-limited and never invented.

Features: `joint_1.pos` ... `joint_6.pos` in degrees and `gripper.pos`, the gripper opening in millimetres
(piper_sdk works in 0.001 deg and 0.001 mm).

The arm guards itself whatever drives it: after connect and after any pause in commands it approaches its
command slowly (`approach`), it checks on every read that every frame it relies on is fresh and that the arm is
in CAN control, MOVE J and free of faults (`faults`), and it never sends the reset / e-stop-resume frame, which
cuts motor power. Motors are enabled and disabled one by one (0x471 motor 1-6: piper_sdk's documents disagree
on what motor 7 addresses), and each change counts only once the drivers' own frames confirm it.
"""

import logging
import math
import time
from dataclasses import dataclass

from lerobot_triman.errors import FixableError
from lerobot_triman.piper_frames import (
    COMMAND_FRAMES,
    DRIVER_FRAMES,
    FEEDBACK_FRAMES,
    GRIPPER_FRAME,
    SDK_GRIPPER_LIMIT,
    SDK_JOINT_LIMIT,
    STATUS_FRAME,
    FrameLog,
    ReaderBehind,
)
from lerobot_triman.piper_port import close_interface, open_interface
from lerobot_triman.piper_spec import FEATURES, GRIPPER, JOINTS, LIMITS

from .approach import Approach, ApproachSettings, cap_steps, worst_offset
from .arm_survey import arm_report
from .collision import await_collision_levels, collision_warning
from .config_piper_arm import PiperArmConfig
from .faults import (
    ARM_TARGET_BEYOND_LIMIT,
    CTRL_CAN,
    CTRL_STANDBY,
    MOVE_J,
    MOVE_M,
    POWER_CYCLE,
    SUPPORT,
    ArmReport,
    disabled_motors,
    enabled_motors,
    faults,
    gripper_faults,
    mode_fault,
    move_mode_fault,
    status_fault,
    warnings,
)
from .firmware import NEW_DRIVER_BITS_SINCE, ask_firmware, format_firmware, has_new_driver_bits, parse_firmware
from .limits import clamp, configured_limits, off_stops, reported_limits, restore_limits
from .polling import ask_until, await_condition
from .speed_setting import approach_speed_setting

logger = logging.getLogger(__name__)

FIRMWARE_RETRY_S = 0.25
LIMIT_REPLY_S = 0.5  # connect waits this long for the six 0x473 limit replies (asking again every 0.1 s)
COLLISION_REPLY_S = 0.3
LISTEN_FOR_COMMANDS_S = 0.1  # connect listens this long for another node's commands (a leader sends at 200 Hz)
FRESH_AFTER_PAUSE_S = 0.02  # the first command after a pause waits for feedback at most this old
REST_TOLERANCE = 1.0  # deg: a joint this close to its rest angle has reached it (the gripper does not count)
PLAUSIBLE_MARGIN = 10.0  # deg / mm: a reading this far outside the documented range is not a real pose
OWN_LIMITS_TOLERANCE_DEG = 1.0  # connect takes an arm this far outside its limits as on them (a joint on its stop)
REPORT_EVERY_S = 1.0  # approach progress and capped commands are logged at most this often
HEALTH_FRAMES = (*FEEDBACK_FRAMES, STATUS_FRAME)  # at 200 Hz; the driver frames come at 40 Hz
# `disconnect_mode=rest` in two stages: fold the arm in (J2, J3) while the other joints hold, then (once every arm
# of the robot is folded) sweep J1 and turn the wrist, so that an arm sweeps the least room beside its neighbours.
FOLD = ("joint_2.pos", "joint_3.pos")
FRAME_NAMES = {0x2A1: "status", 0x2A5: "joints 1-2", 0x2A6: "joints 3-4", 0x2A7: "joints 5-6", 0x2A8: "gripper"}


class PiperArmError(FixableError, RuntimeError):
    """A Piper cannot be used safely; the message names the arm and what to do."""


@dataclass(frozen=True)
class MotionSettings:
    speed_percent: int  # of the Piper's maximum joint speed, once engaged
    approach: ApproachSettings
    max_relative_target: float | None  # cap on |goal - present| per command (deg, and mm for the gripper)
    feedback_timeout_s: float  # joint, gripper or status frames older than this stop the arm
    driver_timeout_s: float  # joint driver frames older than this stop the arm
    enable_timeout_s: float
    rest_timeout_s: float  # longest wait for the rest pose before disabling
    gripper_effort: int  # 0.001 N·m, 0..5000


def describe_frames(ids) -> str:
    """E.g. `0x2A7 (joints 5-6), 0x2A8 (gripper)`."""
    return ", ".join(f"0x{i:03X} ({FRAME_NAMES.get(i) or f'joint {i - 0x260} driver'})" for i in ids)


def implausible(present: dict[str, float]) -> list[str]:
    """The readings no Piper can have (beyond its documented range by more than PLAUSIBLE_MARGIN)."""
    return [
        f"{key} = {value:.3f}"
        for key, value in present.items()
        if not LIMITS[key][0] - PLAUSIBLE_MARGIN <= value <= LIMITS[key][1] + PLAUSIBLE_MARGIN
    ]


class PiperArm:
    """A Piper follower. `bustype` is `socketcan` for hardware or `triman_sim` for the simulator."""

    def __init__(self, name: str, config: PiperArmConfig, motion: MotionSettings, *, bustype: str, channel: str):
        self.name, self.config, self.motion = name, config, motion
        self.bustype, self.channel = bustype, channel
        self.configured_limits, _ = configured_limits(config.limits)  # checked with the robot's config
        self.limits = dict(self.configured_limits)  # narrowed at connect by the arm's own limits
        self.arm_limits = dict(LIMITS)  # the arm's own limits (documented, narrowed by its 0x473 replies)
        self.sdk = None
        self.frames: FrameLog | None = None
        self.firmware: tuple[int, int, int] | None = None
        self.approach = Approach(motion.approach)
        self.last_command: dict[str, float] | None = None
        self._hold: dict[str, float] | None = None  # the pose `prepare` loaded as the target
        self.on_engaged = None  # called with the arm's name when it engages (the sim marks it in its trace)
        self._warned: list[str] = []
        self._approach_percent = 1
        self._reported_s = -math.inf
        self._capped_s = -math.inf
        self._opened_s = 0.0
        self._rest_from: dict[str, float] | None = None
        self.folded = False  # on the way to rest: J2 and J3 have reached it
        self._sweeping = False

    @property
    def is_connected(self) -> bool:
        return self.sdk is not None

    @property
    def engaged(self) -> bool:
        return self.approach.engaged

    # Connecting ------------------------------------------------------------------------------------------------
    def connect(self) -> None:
        """`open`, `prepare`, then `enable`."""
        self.open()
        self.prepare()
        self.enable()

    def open(self) -> None:
        """Check the kernel's CAN interface and open piper_sdk on it (its connect queries: limits, firmware); the
        arm starts a new approach. Nothing is commanded."""
        if self.bustype == "socketcan":
            from .can_interface import check_can_interface

            check_can_interface(self.channel, role=f"arm {self.name}", fix_flag=self._flag)
        self.sdk, self.frames = open_interface(self.channel, self.bustype, piper_init=True)
        self._opened_s = time.monotonic()
        self.approach = Approach(self.motion.approach)  # every connect starts with a slow approach

    def prepare(self) -> None:
        """After `open`, everything before the motors get torque: check the arm is a healthy follower alone on its
        bus, in a state CAN control may take over, standing inside its limits; read its own limits and collision
        levels; ask for CAN control in MOVE J at the approach speed, loading its present pose as the target (it
        replaces any target the controller kept, which it would chase when enabled), and confirm the arm took it
        (not in MIT mode, no target beyond a limit). Never sends the reset / e-stop-resume frame. On failure the
        bus is closed, and nothing was enabled."""
        try:
            self._await_feedback()
            self.firmware = self._await_firmware()
            self._check(connected=False, gripper=False)
            self._clear_gripper_fault()
            self._check(connected=False)
            self._read_limits()
            self._hold = self._present_inside_limits()
            self._read_collision_levels()
            self._approach_percent = self._speed_setting()
            self._load(self._hold)
            self._confirm_loaded()
        except BaseException:
            self._close()
            raise

    def enable(self) -> None:
        """After `prepare`: enable the motors one by one, then the gripper, each confirmed by its driver's frame;
        confirm CAN control and MOVE J from the arm's status; hold where it stands. On failure the bus is closed
        and the message says which motors were left enabled, holding (disabling them off the stops would drop
        the arm)."""
        try:
            self._enable(self._hold)
            self._take_can_control(self._hold)
            self._send(self._hold)  # hold where it stands
        except PiperArmError as failed:
            left = self._left_enabled()
            self._close()
            raise PiperArmError(f"{failed}{left}") from failed
        except BaseException:
            self._close()
            raise
        logger.info("arm %s connected; it approaches its first command at %s", self.name, self._speeds())

    def _left_enabled(self) -> str:
        """What to add to a message about the motors that are enabled (empty if none, or if it cannot be read)."""
        try:
            on = enabled_motors(self._report())
        except Exception:  # the bus that failed may not answer either
            return ""
        if not on:
            return ""
        return (
            f"; motors {on} were enabled and hold where the arm stands (disabling them off its stops would drop it): "
            "support the arm before switching it off"
        )

    @property
    def _flag(self) -> str:
        return f"--robot.{self.name}_arm.can_interface"

    def _speeds(self) -> str:
        a = self.motion.approach
        return f"{a.speed_deg_s:g} deg/s, gripper {a.speed_mm_s:g} mm/s"

    def _await_feedback(self) -> None:
        """Wait until every feedback frame (joints 1-2, 3-4, 5-6 and gripper) and the status frame are fresh, and
        every joint driver's status has come (the fault checks read it)."""
        limit = self.motion.feedback_timeout_s
        deadline = time.monotonic() + self.motion.enable_timeout_s
        while time.monotonic() < deadline:
            fresh = self.frames.await_fresh(HEALTH_FRAMES, limit, timeout_s=0.05) <= limit
            if fresh and not self.frames.missing(DRIVER_FRAMES, self.motion.driver_timeout_s):
                time.sleep(max(0.0, self._opened_s + LISTEN_FOR_COMMANDS_S - time.monotonic()))
                self._refuse_foreign_commands()
                return
        missing = self.frames.missing((*HEALTH_FRAMES, *DRIVER_FRAMES), limit)
        if set(HEALTH_FRAMES) <= set(missing) and self.frames.missing(COMMAND_FRAMES, limit) != list(COMMAND_FRAMES):
            raise PiperArmError(
                f"arm {self.name}: '{self.channel}' carries a leader's commands (0x151, 0x155-0x159) and no arm "
                f"feedback: this is a leader arm's interface. Fix: set {self._flag} to the follower's adapter "
                "(`lerobot-triman-can doctor` shows which arm is on which interface)"
            )
        if dropped := self._dropped(missing):
            raise PiperArmError(f"arm {self.name}: on '{self.channel}' {dropped}")
        if set(HEALTH_FRAMES) <= set(missing):
            raise PiperArmError(
                f"arm {self.name}: no feedback on '{self.channel}' within {self.motion.enable_timeout_s} s. "
                "Fix: check the arm is powered and its CAN cable and adapter are connected"
            )
        raise PiperArmError(
            f"arm {self.name}: on '{self.channel}' the arm sends some feedback but not {describe_frames(missing)}: "
            "its state cannot be read whole, so it is not commanded. Fix: check the arm's internal cabling (a "
            f"joint or gripper driver that does not report); {POWER_CYCLE}"
        )

    def _dropped(self, ids) -> str | None:
        """What to say of those of `ids` that arrive, but that piper_sdk drops as implausible (None: none)."""
        dropped = {i: self.frames.dropped[i] for i in ids if i in self.frames.dropped}
        recent = {i: values for i, (stamp, values) in dropped.items() if time.time() - stamp < 1.0}
        if not recent:
            return None
        raw = "; ".join(f"0x{i:03X} ({FRAME_NAMES[i]}) holds {list(values)}" for i, values in recent.items())
        return (
            f"the arm sends frames that piper_sdk drops as implausible ({raw}; it accepts joints up to "
            f"{SDK_JOINT_LIMIT} x 0.001 deg and the gripper up to {SDK_GRIPPER_LIMIT} x 0.001 mm), so those values "
            f"cannot be read and nothing is commanded. Fix: {POWER_CYCLE}; if it persists, a joint lost its zero or "
            "its encoder fails: re-zero it with AgileX's tools"
        )

    def _refuse_foreign_commands(self) -> None:
        """Refuse a bus on which another node sends commands: a leader wired to this follower (AgileX kits ship
        them on one bus, where the leader drives the follower directly), or another program. piper_sdk never
        receives its own frames on socketcan, so any fresh command frame is someone else's."""
        fresh = [f"0x{i:03X}" for i in COMMAND_FRAMES if i not in self.frames.missing((i,), 0.5)]
        if fresh:
            raise PiperArmError(
                f"arm {self.name}: another node sends commands ({', '.join(fresh)}) on '{self.channel}': a leader "
                "arm wired to this follower's bus, or another program driving it. Fix: give each leader its own "
                "USB-CAN adapter and stop other programs on this interface; an arm that followed a leader needs a "
                f"reset before CAN control (double_piper.MD 2.2): {POWER_CYCLE}, then reconnect"
            )

    def _await_firmware(self) -> tuple[int, int, int]:
        """The firmware version, which decides what the driver bits mean. piper_sdk 0.6.2 queries it at ConnectPort
        but loses a reply that comes back before its query returns (`firmware`): ask again at once with a query
        that keeps the reply, and every FIRMWARE_RETRY_S."""

        def reported():
            return parse_firmware(self.sdk.GetPiperFirmwareVersion())

        timeout = self.motion.enable_timeout_s
        if not ask_until(lambda: ask_firmware(self.sdk), lambda: reported() is not None, timeout, FIRMWARE_RETRY_S):
            raise PiperArmError(
                f"arm {self.name}: no firmware version reply (0x4AF) within {timeout} s, so its fault bits cannot "
                f"be read (their meaning changed with the firmware). Fix: {POWER_CYCLE}; check its firmware with "
                "AgileX's tools"
            )
        version = reported()
        bits = "current" if has_new_driver_bits(version) else "pre-2024-07-25"
        logger.info(
            "arm %s: firmware %s (%s driver status bits; new from %s)",
            self.name,
            format_firmware(version),
            bits,
            format_firmware(NEW_DRIVER_BITS_SINCE),
        )
        return version

    def _clear_gripper_fault(self) -> None:
        """Clear a latched gripper fault once, as AgileX's piper_ctrl_gripper.py does (GripperCtrl code 0x02:
        disable and clear errors, at the present opening); one that persists is refused by the checks after."""
        if not (found := gripper_faults(self._report())):
            return
        logger.warning("arm %s: %s; clearing it (GripperCtrl code 0x02)", self.name, "; ".join(found))
        sent = time.time()
        self._send_gripper(self._present()[GRIPPER], 0x02)
        await_condition(
            lambda: self.frames.since((GRIPPER_FRAME,), sent) and not gripper_faults(self._report()),
            self.motion.feedback_timeout_s * 3,
        )

    def _read_limits(self) -> None:
        """Narrow the limits by the arm's own (its 0x473 replies, asked for by ConnectPort and again if some are
        missing); refuse corrupted ones."""
        ask_until(
            self.sdk.SearchAllMotorMaxAngleSpd, lambda: len(self.frames.angle_limits_raw) >= 6, LIMIT_REPLY_S, 0.1
        )
        raw = dict(self.frames.angle_limits_raw)
        self.arm_limits, problems, narrowed = reported_limits(dict(LIMITS), raw, self.channel)
        if problems:
            raise PiperArmError(f"arm {self.name}: " + "; ".join(problems))
        self.limits, _, _ = reported_limits(self.configured_limits, raw, self.channel)
        if missing := [motor for motor in range(1, 7) if motor not in raw]:
            logger.warning("arm %s: no 0x473 limit reply from motor(s) %s: documented limits apply", self.name, missing)
        if narrowed:
            logger.info("arm %s: its own limits (0x473) are narrower: %s", self.name, ", ".join(narrowed))
        if excluded := [k for k, v in self.config.rest_pose.items() if clamp({k: v}, self.limits)[k] != v]:
            logger.warning(
                "arm %s: its own limits (0x473: %s) exclude its rest pose there: disconnect_mode=rest would leave it "
                "enabled and holding off its rest",
                self.name,
                self._limits_text(excluded),
            )

    def _present_inside_limits(self) -> dict[str, float]:
        """The present pose, moved inside the limits the arm enforces if it is at most OWN_LIMITS_TOLERANCE_DEG
        outside them (a reading on a stop); refused if it is further: the arm would not follow a target where it
        stands, and a target inside its limits would move it the moment it is enabled."""
        present = self._present()
        outside = [
            f"{k} = {present[k]:.1f} outside [{low:g}, {high:g}]"
            for k, (low, high) in ((k, self.arm_limits[k]) for k in JOINTS)
            if not low - OWN_LIMITS_TOLERANCE_DEG <= present[k] <= high + OWN_LIMITS_TOLERANCE_DEG
        ]
        if outside:
            raise PiperArmError(
                f"arm {self.name}: it stands at {', '.join(outside)}, its limits (the documented ones narrowed by its "
                "own 0x473 replies): it would not follow a target where it stands, and one inside them would move "
                f"it as soon as it is enabled, so it is not enabled. Fix: {SUPPORT}, then move it inside them by "
                f"hand, or restore its default limits ({restore_limits(self.channel)}) if its own are corrupted"
            )
        return clamp(present, self.arm_limits)

    def _read_collision_levels(self) -> None:
        """Warn about joints without collision detection (or an arm that does not say)."""
        levels = await_collision_levels(self.sdk, self.frames, COLLISION_REPLY_S)
        if warning := collision_warning(levels, self.channel):
            logger.warning("arm %s: %s", self.name, warning)

    def _speed_setting(self) -> int:
        """The speed percent of the approach (see `speed_setting`), logged with the replies it came from."""
        replies = dict(self.frames.max_speed_raw)
        setting = approach_speed_setting(self.motion.approach.speed_deg_s, replies)
        logger.info(
            "arm %s: max joint speed replies (0x473, raw, per motor) %s; top joint speed taken as %.0f deg/s at "
            "100 %% (%s); approach speed setting %d %%",
            self.name,
            replies or "none",
            setting.top_speed_deg_s,
            setting.why,
            setting.percent,
        )
        return setting.percent

    def _load(self, pose: dict[str, float]) -> None:
        """Ask for CAN control (MOVE J at the approach speed) and load `pose` as the joint target, which replaces
        any target the controller kept from before (one it would chase when enabled)."""
        self._set_speed(self._approach_percent)
        self._send_joints(pose)

    def _confirm_loaded(self) -> None:
        """Before any torque, once the MOVE J request and the target had `feedback_timeout_s` to take effect: an
        arm still in MIT mode (mode feed MOVE M) leaves it only through a reset, and one that reports the target
        beyond its limits (0x04) does not follow it."""
        sent = time.time()

        def taken() -> bool:
            status = self.sdk.GetArmStatus().arm_status
            loaded = int(status.mode_feed) != MOVE_M and int(status.arm_status) != ARM_TARGET_BEYOND_LIMIT
            return self.frames.since((STATUS_FRAME,), sent) and loaded

        if await_condition(taken, self.motion.feedback_timeout_s):
            return
        status = self.sdk.GetArmStatus().arm_status
        if int(status.mode_feed) == MOVE_M:
            raise PiperArmError(f"arm {self.name}: not enabled: {move_mode_fault(MOVE_M)}")
        if int(status.arm_status) == ARM_TARGET_BEYOND_LIMIT:
            raise PiperArmError(f"arm {self.name}: not enabled: {status_fault(ARM_TARGET_BEYOND_LIMIT)}")

    def _take_can_control(self, pose: dict[str, float]) -> None:
        """Take CAN control (MOVE J at the approach speed), each try loading `pose` as the target, until a status
        frame sent after the request shows CAN control and MOVE J."""
        sent = time.time()

        def in_control() -> bool:
            status = self.sdk.GetArmStatus().arm_status
            confirmed = int(status.ctrl_mode) == CTRL_CAN and int(status.mode_feed) == MOVE_J
            return confirmed and self.frames.since((STATUS_FRAME,), sent)

        if ask_until(lambda: self._load(pose), in_control, self.motion.enable_timeout_s, 0.02):
            return
        report = self._report()
        reason = mode_fault(report.ctrl_mode, connected=True) or move_mode_fault(report.mode_feed)
        raise PiperArmError(
            f"arm {self.name}: did not take CAN control in MOVE J within {self.motion.enable_timeout_s} s: "
            f"{reason or 'its status did not confirm it'}"
        )

    def _enable(self, pose: dict[str, float]) -> None:
        """Enable joint motors 1-6 (the target is already `pose`) until their driver frames confirm it, then the
        gripper at the opening of a gripper frame that arrived (GripperCtrl(0) would close it)."""
        if not self._switch_motors(on=True, reload=pose):
            off = disabled_motors(self._report())
            raise PiperArmError(
                f"arm {self.name}: motors {off} did not enable within {self.motion.enable_timeout_s} s. Fix: check "
                "the arm's power supply and emergency stop, then reconnect"
            )
        if not self._switch_gripper(pose[GRIPPER], on=True):
            raise PiperArmError(
                f"arm {self.name}: the gripper did not enable within {self.motion.enable_timeout_s} s (0x2A8 does not "
                "report it enabled). Fix: check the gripper's cable, then reconnect"
            )

    def _switch_motors(self, *, on: bool, reload: dict[str, float] | None = None) -> bool:
        """Enable (`on`) or disable joint motors 1-6, each by its own number, again every 60 ms (loading `reload`
        as the joint target first, if given), until every driver's frame sent after the first request confirms it;
        False after `enable_timeout_s`."""
        sent = time.time()

        def ask() -> None:
            if reload is not None:
                self._send_joints(reload)
            for motor in range(1, 7):
                (self.sdk.EnableArm if on else self.sdk.DisableArm)(motor)

        def confirmed() -> bool:
            switched = not (disabled_motors if on else enabled_motors)(self._report())
            return self.frames.since(DRIVER_FRAMES, sent) and switched

        return ask_until(ask, confirmed, self.motion.enable_timeout_s, 0.06)

    def _switch_gripper(self, opening_mm: float, *, on: bool) -> bool:
        """Enable the gripper at `opening_mm` (`on`; GripperCtrl code 0x01) or disable it there (0x00), again every
        60 ms, until a gripper frame sent after the first request confirms it; False after `enable_timeout_s`."""
        sent = time.time()

        def confirmed() -> bool:
            enabled = bool(self.sdk.GetArmGripperMsgs().gripper_state.foc_status.driver_enable_status)
            return self.frames.since((GRIPPER_FRAME,), sent) and enabled == on

        def ask() -> None:
            self._send_gripper(opening_mm, 0x01 if on else 0x00)

        return ask_until(ask, confirmed, self.motion.enable_timeout_s, 0.06)

    # Health ----------------------------------------------------------------------------------------------------
    def _report(self) -> ArmReport:
        return arm_report(self.sdk, self.firmware)

    def _check(self, *, connected: bool, gripper: bool = True) -> None:
        report = self._report()
        if found := faults(report, connected=connected, gripper=gripper):
            raise PiperArmError(f"arm {self.name}: motion stopped: {'; '.join(found)}")
        if connected and (off := disabled_motors(report)):
            raise PiperArmError(
                f"arm {self.name}: motion stopped: motors {off} lost their enable (power cut or emergency stop). "
                "Fix: support the arm, check its power and emergency stop, then reconnect"
            )
        if connected:
            self._refuse_foreign_commands()
        news = warnings(report)
        for warning in news:
            if warning not in self._warned:
                logger.warning("arm %s: %s", self.name, warning)
        self._warned = news

    def check_health(self, max_age_s: float | None = None) -> None:
        """Raise if any frame the safety checks read is stale (joints, gripper and status beyond
        `feedback_timeout_s`, the joint drivers' beyond `driver_timeout_s`) or the arm reports a fault: nothing
        may be sent then."""
        limit = self.motion.feedback_timeout_s
        try:
            age = self.frames.await_fresh(HEALTH_FRAMES, limit if max_age_s is None else max_age_s, limit)
        except ReaderBehind as late:
            raise PiperArmError(
                f"arm {self.name}: this process reads the arm's feedback {late.age_s:.3f} s late and does not catch "
                "up; motion stopped. Fix: lower the machine's load (fewer cameras, slower image writers)"
            ) from late
        if age > limit:
            stopped = self.frames.lagging(HEALTH_FRAMES, limit)
            if dropped := self._dropped(stopped or HEALTH_FRAMES):
                raise PiperArmError(f"arm {self.name}: motion stopped: {dropped}")
            what = describe_frames(stopped) if stopped else "joint feedback"
            raise PiperArmError(
                f"arm {self.name}: no {what} for {age:.3f} s (limit {limit} s); motion stopped. Fix: check the CAN "
                "connection of this arm"
            )
        driver_limit = self.motion.driver_timeout_s
        if (age := self.frames.await_fresh(DRIVER_FRAMES, driver_limit, driver_limit)) > driver_limit:
            stale = self.frames.missing(DRIVER_FRAMES, driver_limit)
            raise PiperArmError(
                f"arm {self.name}: no {describe_frames(stale)} for {age:.3f} s (limit {driver_limit} "
                "s), so whether those motors are enabled and free of faults cannot be read; motion stopped. Fix: "
                f"check the arm's internal cabling; {POWER_CYCLE}"
            )
        self._check(connected=True)

    def _present(self) -> dict[str, float]:
        joints = self.sdk.GetArmJointMsgs().joint_state
        gripper = self.sdk.GetArmGripperMsgs().gripper_state
        values = [joints.joint_1, joints.joint_2, joints.joint_3, joints.joint_4, joints.joint_5, joints.joint_6]
        present = {key: value / 1000.0 for key, value in zip(JOINTS, values, strict=True)}
        present[GRIPPER] = gripper.grippers_angle / 1000.0
        if bad := implausible(present):
            raise PiperArmError(
                f"arm {self.name}: it reads {', '.join(bad)}, beyond any pose a Piper can take (its documented "
                f"range, +-{PLAUSIBLE_MARGIN:g}); nothing is commanded from such a reading. Fix: {POWER_CYCLE}; if "
                "it persists, a joint lost its zero: re-zero it with AgileX's tools"
            )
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
            target[key] = float(value)
        target = clamp(target, self.limits)
        engaged = self.approach.engaged
        goal = self.approach.step(target, present, time.monotonic())
        if self.approach.engaged and not engaged:
            self._on_engaged()
        elif not self.approach.engaged:
            self._report_approach(target, present)
        return self._capped(goal, present, report=True)

    def _capped(self, goal: dict[str, float], present: dict[str, float], *, report: bool = False) -> dict[str, float]:
        """`goal` at most `max_relative_target` from `present` per feature, inside the arm's own limits. (Targets
        are clamped to the configured limits before: an arm that stands outside those creeps into them from where
        it is, it does not jump to their edge.)"""
        inside = clamp(goal, self.arm_limits)
        if self.motion.max_relative_target is None:
            return inside
        capped = cap_steps(inside, present, float(self.motion.max_relative_target))
        now = time.monotonic()
        if report and now - self._capped_s >= REPORT_EVERY_S and (over := worst_change(inside, capped)):
            self._capped_s = now
            logger.info(
                "arm %s: command capped to %g from the present position (%s asked %+.1f)",
                self.name,
                self.motion.max_relative_target,
                over,
                inside[over] - present[over],
            )
        return capped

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
        if now - self._reported_s >= REPORT_EVERY_S:
            self._reported_s = now
            key, off = worst_offset(target, present, self.motion.approach)
            logger.info("arm %s approaching its command slowly: %s off by %+.1f", self.name, key, off)

    def _send_joints(self, goal: dict[str, float]) -> None:
        self.sdk.JointCtrl(*(round(goal[k] * 1000) for k in JOINTS))

    def _send_gripper(self, opening_mm: float, code: int) -> None:
        """GripperCtrl: code 0x01 enables the gripper and sends it to `opening_mm`, 0x00 disables it there, 0x02
        disables it and clears its errors."""
        self.sdk.GripperCtrl(round(opening_mm * 1000), self.motion.gripper_effort, code, 0)

    def _send(self, goal: dict[str, float]) -> None:
        self._send_joints(goal)
        self._send_gripper(goal[GRIPPER], 0x01)
        self.last_command = dict(goal)

    def _set_speed(self, percent: int) -> None:
        self.sdk.MotionCtrl_2(CTRL_CAN, MOVE_J, int(percent), 0x00)

    # Disconnecting ---------------------------------------------------------------------------------------------
    def _rest_goal(self) -> dict[str, float]:
        """Where the arm goes now: J2 and J3 (all joints once sweeping) to rest, the others where they were when
        the rest began; the gripper toward its rest opening all along."""
        moving = set(JOINTS if self._sweeping else FOLD) | {GRIPPER}
        goal = {k: self.config.rest_pose[k] if k in moving else self._rest_from[k] for k in FEATURES}
        return clamp(goal, self.limits)

    def _at_rest(self, goal: dict[str, float], present: dict[str, float], joints) -> bool:
        return all(abs(present[k] - goal[k]) <= REST_TOLERANCE for k in joints)

    def begin_rest(self) -> None:
        """Start moving to the rest pose at the approach speed, folding first (`rest_step` continues)."""
        self.check_health()
        self._rest_from, self.folded, self._sweeping = self._present(), False, False
        self.approach.restart(self._rest_from, time.monotonic())
        self._set_speed(self._approach_percent)

    def rest_step(self, sweep: bool = True) -> bool:
        """One step toward the rest pose; True once every joint has reached it (within REST_TOLERANCE deg). Every
        command ramps at the approach speed from where the rest began and is capped to `max_relative_target` from
        the present pose, in both stages. The sweep (J1, the wrist) starts once the arm is folded and `sweep`
        allows it (every arm folded). The gripper does not count: an object in the hand, or fingers stalling
        short of closed, must not keep the arm enabled."""
        self.check_health()
        present = self._present()
        self.folded = self.folded or self._at_rest(self._rest_goal(), present, FOLD)
        self._sweeping = self._sweeping or (self.folded and sweep)
        goal = self._rest_goal()
        if self._sweeping and self._at_rest(goal, present, JOINTS):
            return True
        self._send(self._capped(self.approach.ramp(goal, time.monotonic()), present))
        return False

    def hold(self) -> None:
        """Command the present pose: the arm stays enabled and holds where it is."""
        self._send(clamp(self._present(), self.arm_limits))

    def finish_rest(self, reached: bool) -> None:
        """Disable the motors if the rest pose was reached and the arm's own feedback shows J2 and J3 on their
        stops, then the gripper; otherwise hold where the arm is and raise, since a Piper without torque off its
        stops falls."""
        self.check_health()
        present = self._present()
        off = off_stops(present)
        if reached and not off:
            self._disable()
            return
        self.hold()
        if reached:
            raise PiperArmError(
                f"arm {self.name}: at its rest pose its own feedback shows {', '.join(off)} off the mechanical stops, "
                "where disabling would drop it; left enabled and holding where it is. Fix: check that its limits "
                f"(configured, and its own 0x473 ones: {self._limits_text(FOLD)}) include the stops; support the arm "
                "or move it to rest by hand before powering it off"
            )
        goal = self._rest_goal()
        key, off_by = worst_offset(goal, present, self.motion.approach)
        raise PiperArmError(
            f"arm {self.name}: did not reach its rest pose within {self.motion.rest_timeout_s} s ({key} off by "
            f"{off_by:+.1f}); left enabled and holding where it is, since without torque it would fall. Fix: support "
            "the arm or move it to rest by hand before powering it off"
        )

    def _limits_text(self, keys) -> str:
        return ", ".join(f"{k} [{self.limits[k][0]:g}, {self.limits[k][1]:g}]" for k in keys)

    def _disable(self) -> None:
        """Disable joint motors 1-6 until every driver confirms it, then the gripper where it is (an object in the
        hand is no longer squeezed) until its frame confirms it, then put the controller in standby, which drops
        its target (so a later enable cannot chase it). Raises if the drivers do not confirm."""
        if not self._switch_motors(on=False):
            on = enabled_motors(self._report())
            raise PiperArmError(
                f"arm {self.name}: motors {on or 'some'} did not confirm disabling within "
                f"{self.motion.enable_timeout_s} s (their driver frames 0x261-0x266 still report them enabled, or "
                "stopped coming); the arm rests on its stops, so it does not fall, but it may hold torque. Fix: "
                "switch the arm off at its power supply; check the drivers' cabling"
            )
        if not self._switch_gripper(self._present()[GRIPPER], on=False):
            raise PiperArmError(
                f"arm {self.name}: the gripper did not confirm disabling within {self.motion.enable_timeout_s} s "
                "(0x2A8 still reports it enabled); the arm's joints are disabled, on their stops. Fix: switch the "
                "arm off at its power supply"
            )
        self.sdk.MotionCtrl_2(CTRL_STANDBY, MOVE_J, 0, 0x00)
        logger.info("arm %s at rest, disabled (gripper too) and in standby", self.name)

    def close(self) -> None:
        """Stop talking to the arm; an enabled arm holds its last target."""
        self._close()

    def _close(self) -> None:
        if self.sdk is not None:
            close_interface(self.sdk)
            self.sdk = None


def worst_change(asked: dict[str, float], sent: dict[str, float]) -> str | None:
    """The feature whose command changed most from what was asked (None: none changed)."""
    key = max(asked, key=lambda k: abs(asked[k] - sent[k]))
    return key if abs(asked[key] - sent[key]) > 1e-4 else None

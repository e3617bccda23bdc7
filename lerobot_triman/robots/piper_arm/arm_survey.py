"""What a Piper on one CAN interface says while nobody commands it: which frames it sends, how often, its firmware.

A follower broadcasts status (0x2A1), joint (0x2A5-0x2A7), gripper (0x2A8) and driver (0x261-0x266) feedback; a
leader (MasterSlaveConfig(0xFA) and a power cycle) sends only control frames, 0x151, 0x155-0x157 and 0x159
(AgileX's double_piper.MD 2.1). piper_sdk opens its socket without local loopback, and nothing here sends control
frames, so a control frame piper_sdk has read came from another node on the bus. Rates are piper_sdk's own frame
counters (frames per 0.1 s window, scaled to 1 s), averaged over the listening time.
"""

import time
from collections.abc import Callable
from dataclasses import dataclass

from .collision import ask_collision_levels, collision_levels, collision_warning
from .faults import (
    CTRL_CAN,
    CTRL_LINKAGE_TEACHING,
    CTRL_STANDBY,
    CTRL_TEACHING,
    OTHER_CONTROL,
    POWER_CYCLE,
    ArmReport,
    enabled_motors,
    faults,
    warnings,
)
from .firmware import ask_firmware, has_new_driver_bits, parse_firmware

SAMPLE_S = 0.1  # piper_sdk's frame-rate window
MIN_JOINT_HZ = 50.0  # a Piper sends its joint feedback at about 200 Hz; a quarter of it means trouble
FIRMWARE_EVERY_S = 0.2  # asked again until a reply is in (a frame can be lost on a busy bus)
FIRMWARE_QUERIES = 5
LEADER_SETTING = (
    "A leader is set with MasterSlaveConfig(0xFA, 0, 0, 0) and a power cycle (the teach button gives drag-teach "
    "mode, not leader mode)"
)
MODES = {
    CTRL_STANDBY: "standby",
    CTRL_CAN: "CAN control",
    CTRL_TEACHING: "drag-teach",
    CTRL_LINKAGE_TEACHING: "leader",
    **OTHER_CONTROL,
}


def heard_control_frames(sdk) -> bool:
    """Some node on the bus sent joint (0x155-0x157) or mode (0x151) control frames since `sdk` was opened."""
    return bool(sdk.GetArmJointCtrl().time_stamp or sdk.GetArmModeCtrl().time_stamp)


def arm_report(sdk, firmware: tuple[int, int, int] | None) -> ArmReport:
    """The status (0x2A1), driver (0x261-0x266) and gripper (0x2A8) flags piper_sdk has decoded, read for the
    arm's firmware (None: not known, read as current)."""
    status = sdk.GetArmStatus().arm_status
    low = sdk.GetArmLowSpdInfoMsgs()
    return ArmReport(
        ctrl_mode=int(status.ctrl_mode),
        arm_status=int(status.arm_status),
        error_word=int(status.err_code),
        mode_feed=int(status.mode_feed),
        teach_status=int(status.teach_status),
        drivers=tuple(vars(getattr(low, f"motor_{i}").foc_status) for i in range(1, 7)),
        gripper=vars(sdk.GetArmGripperMsgs().gripper_state.foc_status),
        new_driver_bits=firmware is None or has_new_driver_bits(firmware),
    )


@dataclass(frozen=True)
class ArmSurvey:
    """What one interface carried while it was listened to. Rates in frames per second."""

    joints_hz: float  # 0x2A5-0x2A7
    status_hz: float  # 0x2A1
    drivers_hz: float  # 0x261-0x266
    control_hz: float  # 0x155-0x157, from another node
    feedback: bool  # a status or joint frame arrived
    control: bool  # a control frame (0x151, 0x155-0x157) arrived
    firmware: tuple[int, int, int] | None
    report: ArmReport
    collision_levels: tuple[int, ...] | None = None  # joints 1..6, 0 = detection off; None: no reply

    @property
    def kind(self) -> str:
        """What is on the bus: "follower", "leader", "leader+follower" or "no arm"."""
        return {(True, False): "follower", (False, True): "leader", (True, True): "leader+follower"}.get(
            (self.feedback, self.control), "no arm"
        )

    def enabled_motors(self) -> list[int]:
        return enabled_motors(self.report)


def listen(sdks: dict[str, object], seconds: float, sleep: Callable[[float], None] = time.sleep) -> dict:
    """`{name: ArmSurvey}` of every connected piper_sdk interface in `sdks`, listened to together for `seconds`.
    The only frames sent are the firmware query (0x4AF) and the collision-level query (0x477, which changes
    nothing), each every `FIRMWARE_EVERY_S` until a reply is kept, at most `FIRMWARE_QUERIES` times."""
    rates = {name: [0.0, 0.0, 0.0, 0.0] for name in sdks}
    samples = max(1, round(seconds / SAMPLE_S))
    asked = {name: {"firmware": 0, "collision": 0} for name in sdks}
    for sample in range(samples):
        for name, sdk in sdks.items():
            due = sample % round(FIRMWARE_EVERY_S / SAMPLE_S) == 0
            queries = (
                ("firmware", parse_firmware(sdk.GetPiperFirmwareVersion()), ask_firmware),
                ("collision", collision_levels(sdk), ask_collision_levels),
            )
            for query, reply, ask in queries:
                if due and reply is None and asked[name][query] < FIRMWARE_QUERIES:
                    ask(sdk)
                    asked[name][query] += 1
        sleep(SAMPLE_S)
        for name, sdk in sdks.items():
            now = (sdk.GetArmJointMsgs().Hz, sdk.GetArmStatus().Hz, sdk.GetArmLowSpdInfoMsgs().Hz)
            for i, hz in enumerate((*now, sdk.GetArmJointCtrl().Hz)):
                rates[name][i] += hz / samples
    return {
        name: ArmSurvey(
            *rates[name],
            feedback=bool(sdk.GetArmStatus().time_stamp or sdk.GetArmJointMsgs().time_stamp),
            control=heard_control_frames(sdk),
            firmware=(firmware := parse_firmware(sdk.GetPiperFirmwareVersion())),
            report=arm_report(sdk, firmware),
            collision_levels=collision_levels(sdk),
        )
        for name, sdk in sdks.items()
    }


def survey_problems(survey: ArmSurvey, *, name: str, role: str, seconds: float) -> tuple[list[str], list[str]]:
    """The problems (each with its fix) and warnings of what `survey` heard on interface `name`, where a `role`
    ("follower" or "leader") should be."""
    kind = survey.kind
    if kind == "no arm":
        return [
            f"{name}: no arm answers: no frame in {seconds:g} s. Fix: check that the arm is powered, its emergency "
            f"stop released and its CAN cable in this adapter (`candump {name}` shows any frame)"
        ], []
    if kind == "leader+follower":
        return [
            f"{name}: a leader and a follower share this bus (control frames 0x151/0x155-0x157 and feedback both "
            "arrive): the leader drives the follower directly. Fix: give each arm its own USB-CAN adapter"
        ], []
    if kind != role and role == "follower":
        return [
            f"{name}: a leader is on this follower's interface (control frames only, no feedback). Fix: plug the "
            "follower's CAN cable into this adapter, or make this arm a follower: MasterSlaveConfig(0xFC, 0, 0, 0) "
            "and a power cycle"
        ], []
    if kind != role:
        return [
            f"{name}: a follower is on this leader's interface (feedback, no control frames). Fix: plug the leader's "
            f"CAN cable into this adapter, or make this arm a leader. {LEADER_SETTING}"
        ], []
    if kind == "leader":
        return [], []
    problems = [f"{name}: {fault}" for fault in faults(survey.report, connected=False)]
    if survey.joints_hz < MIN_JOINT_HZ:
        problems.append(
            f"{name}: joint feedback (0x2A5-0x2A7) at {survey.joints_hz:.0f} Hz; a Piper sends about 200 Hz. Fix: "
            "check the CAN cable and its 120 ohm termination, and that nothing else floods this bus"
        )
    if not survey.drivers_hz:
        problems.append(
            f"{name}: no driver frames (0x261-0x266), so nothing tells whether the motors are enabled. Fix: "
            f"{POWER_CYCLE}"
        )
    notes = [f"{name}: {warning}" for warning in warnings(survey.report)]
    if collision := collision_warning(survey.collision_levels, name):
        notes.append(f"{name}: {collision}")
    if survey.firmware is None:
        notes.append(f"{name}: no firmware reply to the 0x4AF query; driver bits read as on current firmware")
    return problems, notes


def mode_label(survey: ArmSurvey) -> str:
    if survey.kind == "leader":
        return "leader"
    if survey.kind == "no arm":
        return "-"
    mode = survey.report.ctrl_mode
    return MODES.get(mode, f"mode {mode:#04x}")

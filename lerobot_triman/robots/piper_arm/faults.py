"""What a Piper's status frames say, as plain logic: faults stop the arm, warnings are only reported.

Inputs are what piper_sdk decodes from the arm's frames: the status frame (0x2A1: control mode, arm status, mode
feed, teach status, error word), each joint driver's status flags (0x261-0x266) and the gripper driver's
(0x2A8). piper_sdk maps a code it does not know to 0xFF. A joint resting at its angle limit (error word bits
8-13, e.g. an arm folded on its stops) is a warning, not a fault. Driver bits 4 and 7 mean collision and stall
protection on current firmware, sensor status and "zeroed" before (`firmware`).

The advice is what is true on the hardware (AgileX `Q&A.MD`, `double_piper.MD` 2.2, `piper_ctrl_reset.py`,
piper_sdk issue 66): an emergency stop lowers the arm with damping and leaves it uncontrollable until a reset,
and a reset cuts motor power at once, as does leaving drag-teach, MIT or high-follow mode; so each says to
support the arm first.
"""

from dataclasses import dataclass

CTRL_STANDBY, CTRL_CAN, CTRL_TEACHING, CTRL_LINKAGE_TEACHING = 0x00, 0x01, 0x02, 0x06
MOVE_J, MOVE_M = 0x01, 0x04
ARM_TARGET_BEYOND_LIMIT = 0x04

SUPPORT = "support the arm (or let it settle on its stops)"  # a power cut or a reset drops an arm off its stops
POWER_CYCLE = f"{SUPPORT}, then power-cycle it"
RESET = (
    f"{SUPPORT}, then power-cycle it or reset it (MotionCtrl_1(0x02, 0, 0), piper_sdk's piper_ctrl_reset.py: it "
    "cuts motor power at once, so the arm drops)"
)
SUPPORT_AND_RESET = f"{RESET}, then reconnect"
ARM_STATUS = {
    0x01: (
        "emergency stop: the arm lowers itself with damping and takes no command until it is reset",
        SUPPORT_AND_RESET,
    ),
    0x02: ("no kinematic solution", "command a reachable pose, then reconnect"),
    0x03: ("singularity", "move away from the singular pose, then reconnect"),
    0x04: (
        "target angle beyond a limit: it does not follow it",
        "this driver commands only inside the arm's own limits (0x473), so another node sent it: stop that node, "
        "then reconnect (connect loads the present pose, which clears it)",
    ),
    0x05: ("joint communication error", f"check the arm's internal cabling; {POWER_CYCLE}"),
    0x06: ("joint brake not released", POWER_CYCLE),
    0x07: ("collision", "clear the obstruction, then reconnect"),
    0x08: ("overspeed while dragged in teaching mode", SUPPORT_AND_RESET),
    0x09: ("joint status error", POWER_CYCLE),
    0x0A: ("other error", POWER_CYCLE),
    0x0B: ("teach recording (drag-teach)", SUPPORT_AND_RESET),
    0x0C: ("executing a taught trajectory", f"let it finish or stop it; {SUPPORT_AND_RESET}"),
    0x0D: ("taught trajectory paused", SUPPORT_AND_RESET),
    0x0E: ("main controller over-temperature", "let the arm cool down, then reconnect"),
    0x0F: ("release resistor over-temperature", "let the arm cool down, then reconnect"),
}
# Control modes in which another controller, or no one, drives the arm.
OTHER_CONTROL = {
    0x03: "Ethernet control",
    0x04: "Wi-Fi control",
    0x05: "remote control",
    0x07: "offline trajectory",
}
TEACH_STATUS = {
    0x01: "teach recording",
    0x02: "teach recording ended",
    0x03: "executing a taught trajectory",
    0x04: "taught trajectory paused",
    0x05: "taught trajectory resumed",
    0x06: "taught trajectory terminated",
    0x07: "moving to a taught trajectory's start",
}
MOVE_MODES = {0x00: "MOVE P", 0x01: "MOVE J", 0x02: "MOVE L", 0x03: "MOVE C", 0x04: "MOVE M (MIT)", 0x05: "MOVE CPV"}

# Driver status flags (piper_sdk's names) that are faults, with what to do.
DRIVER_FAULTS = {
    "voltage_too_low": ("supply voltage too low", "check the arm's 24 V power supply"),
    "motor_overheating": ("motor over-temperature", "let the arm cool down and reduce its load"),
    "driver_overcurrent": ("driver over-current", "check for a blocked joint or an excessive load"),
    "driver_overheating": ("driver over-temperature", "let the arm cool down and reduce its load"),
    "collision_status": ("collision protection", "clear the obstruction, then reconnect"),
    "driver_error_status": ("driver error", POWER_CYCLE),
    "stall_status": ("stall protection", "free the blocked joint, then reconnect"),
}
GRIPPER_FAULTS = {k: v for k, v in DRIVER_FAULTS.items() if k not in ("collision_status", "stall_status")}
GRIPPER_FAULTS["sensor_status"] = ("gripper sensor error", POWER_CYCLE)
GRIPPER_CLEARED = (
    "connect clears a latched gripper fault once, as AgileX's piper_ctrl_gripper.py does (GripperCtrl code 0x02, "
    "disable and clear errors); one that is still reported after that persists"
)
# Firmware before the 2024-07-25 redefinition: piper_sdk's `collision_status` (bit 4) is the sensor status, and its
# `stall_status` (bit 7) is set once the joint has been zeroed.
OLD_DRIVER_FAULTS = {k: v for k, v in DRIVER_FAULTS.items() if k not in ("collision_status", "stall_status")}
OLD_DRIVER_FAULTS["collision_status"] = ("sensor error (driver bit 4 on this firmware)", POWER_CYCLE)
NOT_ZEROED = (
    "not zeroed (driver bit 7 clear on this firmware), so its angles mean nothing",
    "zero the joint with AgileX's tools (or update the firmware), then reconnect",
)


@dataclass(frozen=True)
class ArmReport:
    ctrl_mode: int
    arm_status: int
    error_word: int
    drivers: tuple[dict[str, bool], ...]  # per joint 1..6, piper_sdk's flag names
    gripper: dict[str, bool]
    new_driver_bits: bool = True  # firmware V1.5-2 or later (`firmware.has_new_driver_bits`)
    mode_feed: int = MOVE_J  # the move mode in force
    teach_status: int = 0


def mode_fault(ctrl_mode: int, *, connected: bool) -> str | None:
    """Why the arm would ignore commands in this control mode; before taking control, standby is fine."""
    if ctrl_mode == CTRL_LINKAGE_TEACHING:
        return (
            "it is in teaching (leader) mode and ignores commands. Fix: configure it as a follower "
            f"(MasterSlaveConfig(0xFC, 0, 0, 0)); {POWER_CYCLE}"
        )
    if ctrl_mode == CTRL_TEACHING:
        return (
            "it is in drag-teaching mode (its teach button), where it takes no command; leaving it needs a reset "
            f"before CAN control (piper_ctrl_reset.py). Fix: {SUPPORT_AND_RESET}"
        )
    if ctrl_mode in OTHER_CONTROL:
        return (
            f"it is in {OTHER_CONTROL[ctrl_mode]} mode (control mode {ctrl_mode:#04x}): another controller, not "
            f"CAN, drives it. Fix: stop that controller; {POWER_CYCLE} (it boots in standby), then reconnect"
        )
    if ctrl_mode not in (CTRL_STANDBY, CTRL_CAN):
        return (
            f"it reports a control mode this driver does not know ({ctrl_mode:#04x}; piper_sdk shows 0xFF for any "
            f"code it does not know), so what drives it is unknown. Fix: {POWER_CYCLE}, then reconnect"
        )
    if connected and ctrl_mode != CTRL_CAN:
        return (
            f"it left CAN control (control mode {ctrl_mode:#04x}: standby, after a reset or a power loss) and "
            "takes no command. Fix: check its power and emergency stop, then reconnect"
        )
    return None


def status_fault(arm_status: int, *, connected: bool = True) -> str | None:
    """Why the arm's status stops it; before connect has loaded its target, a target beyond the limits (0x04) is
    not one: the present pose connect loads clears it (and connect confirms it did)."""
    if arm_status == 0 or (arm_status == ARM_TARGET_BEYOND_LIMIT and not connected):
        return None
    if arm_status in ARM_STATUS:
        what, fix = ARM_STATUS[arm_status]
        return f"arm status {arm_status:#04x} ({what}). Fix: {fix}"
    return (
        f"arm status {arm_status:#04x}, which this driver does not know (piper_sdk shows 0xFF for any code it does "
        f"not know). Fix: {SUPPORT_AND_RESET}"
    )


def teach_fault(teach_status: int) -> str | None:
    if teach_status == 0:
        return None
    what = TEACH_STATUS.get(teach_status, f"unknown teach status {teach_status:#04x}")
    return f"teach status {teach_status:#04x} ({what}): a drag-teach session holds the arm. Fix: {SUPPORT_AND_RESET}"


def move_mode_fault(mode_feed: int) -> str | None:
    """Why the arm would not take joint commands as MOVE J position control."""
    if mode_feed == MOVE_J:
        return None
    if mode_feed == MOVE_M:
        return (
            "it is in MIT mode (mode feed 0x04, MOVE M), which it leaves only through a reset "
            f"(piper_ctrl_reset.py). Fix: {SUPPORT_AND_RESET}"
        )
    name = MOVE_MODES.get(mode_feed, f"unknown move mode {mode_feed:#04x}")
    return (
        f"it reports mode feed {mode_feed:#04x} ({name}), not MOVE J: another node switched it. Fix: stop that "
        "node, then reconnect (connect sets MOVE J and confirms it)"
    )


def faults(report: ArmReport, *, connected: bool, gripper: bool = True) -> list[str]:
    """Every fault the report shows, each with its fix; empty when the arm is usable. Before control is taken
    (`connected=False`) standby, any move mode and a target beyond the limits are fine: taking control sets MOVE J
    and loads the present pose, and connect confirms both. `gripper=False` leaves the gripper's faults out."""
    found = [mode_fault(report.ctrl_mode, connected=connected), status_fault(report.arm_status, connected=connected)]
    found += [teach_fault(report.teach_status), move_mode_fault(report.mode_feed) if connected else None]
    found = [f for f in found if f]
    comm = [i + 1 for i in range(6) if report.error_word & (1 << i)]
    if comm:
        found.append(f"communication fault on joint(s) {comm}. Fix: check the arm's internal cabling; {POWER_CYCLE}")
    found += driver_faults(report)
    found += gripper_faults(report) if gripper else []
    return found


def gripper_faults(report: ArmReport) -> list[str]:
    return [
        f"gripper: {what}. Fix: {fix} ({GRIPPER_CLEARED})"
        for k, (what, fix) in GRIPPER_FAULTS.items()
        if report.gripper.get(k)
    ]


def driver_faults(report: ArmReport) -> list[str]:
    """The joint drivers' faults, read as the arm's firmware defines the status bits."""
    table = DRIVER_FAULTS if report.new_driver_bits else OLD_DRIVER_FAULTS
    found = []
    for joint, flags in enumerate(report.drivers, start=1):
        found += [f"joint {joint}: {what}. Fix: {fix}" for k, (what, fix) in table.items() if flags.get(k)]
        if not report.new_driver_bits and not flags.get("stall_status"):
            found.append(f"joint {joint}: {NOT_ZEROED[0]}. Fix: {NOT_ZEROED[1]}")
    return found


def warnings(report: ArmReport) -> list[str]:
    """Conditions worth telling the operator that do not stop the arm."""
    at_limit = [i + 1 for i in range(6) if report.error_word & (1 << (8 + i))]
    return [f"joint(s) {at_limit} at their angle limit"] if at_limit else []


def disabled_motors(report: ArmReport) -> list[int]:
    return [i + 1 for i, flags in enumerate(report.drivers) if not flags.get("driver_enable_status")]


def enabled_motors(report: ArmReport) -> list[int]:
    return [i + 1 for i, flags in enumerate(report.drivers) if flags.get("driver_enable_status")]

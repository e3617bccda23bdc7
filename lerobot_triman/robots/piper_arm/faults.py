"""What a Piper's status frames say, as plain logic: faults stop the arm, warnings are only reported.

Inputs are what piper_sdk decodes from the arm's frames: the status frame (0x2A1: control mode, arm status,
error word), each joint driver's status flags (0x261-0x266) and the gripper driver's (0x2A8). A joint resting at
its angle limit (error word bits 8-13, e.g. an arm folded on its stops) is a warning, not a fault. Driver bits 4
and 7 mean collision and stall protection on current firmware, sensor status and "zeroed" before (`firmware`).
"""

from dataclasses import dataclass

CTRL_STANDBY, CTRL_CAN, CTRL_TEACHING, CTRL_LINKAGE_TEACHING = 0x00, 0x01, 0x02, 0x06

ARM_STATUS = {
    0x01: ("emergency stop", "release the emergency stop, then reconnect"),
    0x02: ("no kinematic solution", "command a reachable pose, then reconnect"),
    0x03: ("singularity", "move away from the singular pose, then reconnect"),
    0x04: ("target angle beyond a limit", "command poses inside the joint limits, then reconnect"),
    0x05: ("joint communication error", "check the arm's internal cabling and power-cycle it"),
    0x06: ("joint brake not released", "power-cycle the arm"),
    0x07: ("collision", "clear the obstruction, then reconnect"),
    0x08: ("overspeed while dragged in teaching mode", "move it more slowly, then reconnect"),
    0x09: ("joint status error", "power-cycle the arm"),
    0x0A: ("other error", "power-cycle the arm"),
    0x0E: ("main controller over-temperature", "let the arm cool down, then reconnect"),
    0x0F: ("release resistor over-temperature", "let the arm cool down, then reconnect"),
}

# Driver status flags (piper_sdk's names) that are faults, with what to do.
DRIVER_FAULTS = {
    "voltage_too_low": ("supply voltage too low", "check the arm's 24 V power supply"),
    "motor_overheating": ("motor over-temperature", "let the arm cool down and reduce its load"),
    "driver_overcurrent": ("driver over-current", "check for a blocked joint or an excessive load"),
    "driver_overheating": ("driver over-temperature", "let the arm cool down and reduce its load"),
    "collision_status": ("collision protection", "clear the obstruction, then reconnect"),
    "driver_error_status": ("driver error", "power-cycle the arm"),
    "stall_status": ("stall protection", "free the blocked joint, then reconnect"),
}
GRIPPER_FAULTS = {k: v for k, v in DRIVER_FAULTS.items() if k not in ("collision_status", "stall_status")}
GRIPPER_FAULTS["sensor_status"] = ("gripper sensor error", "power-cycle the arm")
# Firmware before the 2024-07-25 redefinition: piper_sdk's `collision_status` (bit 4) is the sensor status, and its
# `stall_status` (bit 7) is set once the joint has been zeroed.
OLD_DRIVER_FAULTS = {k: v for k, v in DRIVER_FAULTS.items() if k not in ("collision_status", "stall_status")}
OLD_DRIVER_FAULTS["collision_status"] = ("sensor error (driver bit 4 on this firmware)", "power-cycle the arm")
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


def mode_fault(ctrl_mode: int, *, connected: bool) -> str | None:
    """Why the arm would ignore commands in this control mode; before enabling, standby is fine."""
    if ctrl_mode == CTRL_LINKAGE_TEACHING:
        return (
            "it is in teaching (leader) mode and ignores commands. Fix: configure it as a follower "
            "(MasterSlaveConfig(0xFC, 0, 0, 0)) and power-cycle it"
        )
    if ctrl_mode == CTRL_TEACHING:
        return (
            "its teach button put it in drag-teaching mode, where it ignores commands. Fix: press the teach "
            "button again to leave teaching mode, then reconnect"
        )
    if connected and ctrl_mode != CTRL_CAN:
        return (
            f"it left CAN control (control mode {ctrl_mode:#04x}: standby after a reset or power loss) and ignores "
            "commands. Fix: check its power and emergency stop, then reconnect"
        )
    return None


def faults(report: ArmReport, *, connected: bool) -> list[str]:
    """Every fault the report shows, each with its fix; empty when the arm is usable."""
    found = [f] if (f := mode_fault(report.ctrl_mode, connected=connected)) else []
    if report.arm_status in ARM_STATUS:
        what, fix = ARM_STATUS[report.arm_status]
        found.append(f"arm status {report.arm_status:#04x} ({what}). Fix: {fix}")
    comm = [i + 1 for i in range(6) if report.error_word & (1 << i)]
    if comm:
        found.append(f"communication fault on joint(s) {comm}. Fix: check the arm's internal cabling, power-cycle it")
    found += driver_faults(report)
    found += [f"gripper: {what}. Fix: {fix}" for k, (what, fix) in GRIPPER_FAULTS.items() if report.gripper.get(k)]
    return found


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

"""lerobot-triman-can: find, name and check the USB-CAN adapters of the Piper arms (one adapter per arm).

    lerobot-triman-can list                                    # name, USB port, driver, up/down, bitrate (FD)
    sudo "$(command -v lerobot-triman-can)" setup --name can_left=1-2:1.0 --name can_right=1-3:1.0 \\
        --name can_aux=1-4:1.0 --name can_leader_a=1-5:1.0 --name can_leader_b=1-6:1.0 [--persist]
    lerobot-triman-can setup --name can_left=1-2:1.0 --persist --dry-run  # print the commands and files only
    sudo "$(command -v lerobot-triman-can)" setup --unpersist  # remove the udev rules --persist wrote
    lerobot-triman-can identify --interface can_left            # that arm's gripper opens/closes 10 mm, twice
    lerobot-triman-can doctor                                  # check can_left, can_right, can_aux, can_leader_a/b
    lerobot-triman-can doctor --follower can_left --leader can_leader_a

`setup` does what AgileX's can_activate.sh does: each adapter, found by its USB port, is brought up at 1 Mbit/s,
classic CAN (FD off), under the given name. The names last until the adapter is unplugged or the computer
restarts, unless `--persist` also writes a udev rule (/etc/udev/rules.d/90-lerobot-triman-can.rules) that names
each adapter by its USB port and brings it up whenever it appears; keep each adapter in its USB socket.

`identify` moves only the gripper, slowly, and back to where it was, checks from its feedback that it moved, and
prints every frame it sent; it sends nothing to a leader, an arm in drag-teach mode or a bus a leader shares.

`doctor` changes nothing and sends only two queries, firmware (0x4AF) and collision levels (0x477): for each
interface, the kernel side (present, up, 1 Mbit/s, FD off, not bus-off), then what is on the bus (a follower's
feedback or a leader's control frames), firmware, control mode, feedback rates, enabled motors, collision
protection levels, faults; one line per arm, then each problem with its fix and each warning (a level 0 is one).

Exit codes: 0 done (doctor: all well), 1 a command failed, the arm did not answer or doctor found a problem,
2 bad input (every problem is printed; nothing is changed).
"""

import argparse
import logging
import math
import os
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from lerobot_triman.files import write_text_atomic
from lerobot_triman.piper_port import close_interface, open_interface
from lerobot_triman.robots.piper_arm.arm_survey import (
    LEADER_SETTING,
    ArmSurvey,
    heard_control_frames,
    listen,
    mode_label,
    survey_problems,
)
from lerobot_triman.robots.piper_arm.can_interface import (
    PIPER_BITRATE,
    SETUP,
    CanAdapter,
    CanInterfaceError,
    check_can_interface,
    interface_problems,
    ip_details,
    list_can_interfaces,
    rename_and_up_commands,
)
from lerobot_triman.robots.piper_arm.faults import CTRL_LINKAGE_TEACHING, CTRL_TEACHING, RESET
from lerobot_triman.robots.piper_arm.firmware import format_firmware
from lerobot_triman.robots.piper_arm.udev import RELOAD, RULES_FILE, rules_text

EXIT_FAILED, EXIT_BAD_INPUT = 1, 2
IFNAMSIZ = 16  # kernel buffer for an interface name, with its NUL: at most 15 characters
CONTROL_LISTEN_S = 0.1  # after the first feedback: 20 frames of a leader's 200 Hz control stream
SETTLE_S = 0.5  # s the gripper is given to reach a swing's end before it is read
LAST_FRAME_S = 0.1  # s between the last frame and closing the port, which may drop frames still queued
DEFAULT_FOLLOWERS = ("can_left", "can_right", "can_aux")  # the triman_piper robot's arms
DEFAULT_LEADERS = ("can_leader_a", "can_leader_b")  # the triman_pairwise teleoperator's leaders
LISTEN_S = 1.0  # how long doctor listens to the arms
GRIPPER_RANGE_MM = (0.0, 70.0)
MAX_GRIPPER_SPEED_MM_S = 20.0

# What the command touches; tests replace these.
SYS_NET = Path("/sys/class/net")
UDEV_RULES = RULES_FILE
IP_PROGRAM = shutil.which("ip") or "/usr/sbin/ip"  # udev RUN needs an absolute path
ip_json = ip_details
run_command = subprocess.run
geteuid = os.geteuid


class IdentifyError(RuntimeError):
    """The arm cannot be identified; the message says why and what to do."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lerobot-triman-can",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n\n".join(__doc__.split("\n\n")[1:]),
    )
    sub = p.add_subparsers(dest="command", required=True)

    def command(name: str, summary: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=summary, description=summary)

    command("list", "The CAN adapters: name, USB port, driver, up/down, bitrate.")
    setup = command("setup", "Name each adapter by its USB port and bring it up at the bitrate (needs root).")
    setup.add_argument("--name", action="append", metavar="NAME=USB_PORT", help="e.g. can_left=1-2:1.0; repeat")
    setup.add_argument("--bitrate", type=int, default=PIPER_BITRATE, help=f"bit/s (default: {PIPER_BITRATE})")
    setup.add_argument(
        "--persist",
        action="store_true",
        help=f"also write {UDEV_RULES}: these names (by USB port) and the bitrate come back at boot and on replug",
    )
    setup.add_argument("--unpersist", action="store_true", help=f"remove {UDEV_RULES}, written by --persist")
    setup.add_argument(
        "--dry-run", action="store_true", help="print the commands and files, change nothing (no root needed)"
    )
    ident = command(
        "identify",
        "Open and close the gripper of the arm on one interface by 10 mm, twice, at 10 mm/s; no joint moves.",
    )
    ident.add_argument("--interface", required=True, help="CAN interface, e.g. can_left")
    ident.add_argument("--bustype", default="socketcan", help="python-can interface (default: socketcan)")
    doctor = command(
        "doctor",
        f"Check each CAN interface and the arm on it, read-only: listens {LISTEN_S:g} s and sends only the firmware "
        "query (0x4AF), no command.",
    )
    defaults = ", ".join(DEFAULT_FOLLOWERS)
    doctor.add_argument(
        "--follower",
        action="append",
        metavar="NAME",
        help=f"a follower's interface; repeat (default, with no --leader: {defaults})",
    )
    doctor.add_argument(
        "--leader",
        action="append",
        metavar="NAME",
        help=f"a leader's interface; repeat (default, with no --follower: {', '.join(DEFAULT_LEADERS)})",
    )
    doctor.add_argument("--bustype", default="socketcan", help="python-can interface (default: socketcan)")
    return p


# list -------------------------------------------------------------------------------------------------------------
def columns(rows: list[tuple[str, ...]]) -> str:
    """Rows of cells as left-aligned columns, two spaces apart."""
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip() for row in rows)


def render_table(adapters: list[CanAdapter]) -> str:
    rows = [("NAME", "USB PORT", "DRIVER", "STATE", "BITRATE")]
    for a in adapters:
        bitrate = f"{a.bitrate or '-'}{' FD' if a.fd else ''}"
        rows.append((a.name, a.usb_port or "-", a.driver or "-", "up" if a.is_up else "down", bitrate))
    return columns(rows)


def run_list() -> int:
    adapters = list_can_interfaces(SYS_NET, ip_json)
    if not adapters:
        print("No CAN interface found. Plug in the USB-CAN adapters (driver gs_usb: `sudo modprobe gs_usb`).")
        return 0
    print(render_table(adapters))
    return 0


# setup ------------------------------------------------------------------------------------------------------------
def name_problem(name: str) -> str | None:
    """Why the kernel would refuse `name` as an interface name (dev_valid_name), or None."""
    if not name or name in (".", ".."):
        return "an interface name cannot be empty, '.' or '..'"
    if len(name) >= IFNAMSIZ:
        return f"'{name}' has {len(name)} characters; interface names have at most {IFNAMSIZ - 1} (IFNAMSIZ)"
    if any(c in "/:" or c.isspace() for c in name):
        return f"'{name}' contains '/', ':' or a space, which interface names cannot"
    return None


def validate_setup(
    specs: list[str], bitrate: int, adapters: list[CanAdapter], taken: set[str], persist: bool = False
) -> tuple[dict, list]:
    """`{usb_port: name}` from the `--name NAME=USB_PORT` values, and every problem found (messages with the fix).
    `taken`: the names of all network interfaces now. With `persist`, a port with no adapter now is no problem:
    its udev rule names the adapter when it is plugged in."""
    problems, wanted, ports_of = [], {}, {}
    by_port = {a.usb_port: a for a in adapters if a.usb_port}
    present = ", ".join(f"{port} ({a.name})" for port, a in sorted(by_port.items())) or "none"
    if bitrate <= 0:
        problems.append(f"--bitrate {bitrate}: must be positive (the Piper uses {PIPER_BITRATE})")
    for spec in specs:
        name, sep, port = (part.strip() for part in spec.partition("="))
        if not sep or not port:
            problems.append(f"--name {spec}: expected NAME=USB_PORT, e.g. can_left=1-2:1.0")
            continue
        if problem := name_problem(name):
            problems.append(f"--name {spec}: {problem}")
        if port in wanted:
            problems.append(f"--name {spec}: USB port {port} is given twice ({wanted[port]}, {name})")
            continue
        if port not in by_port and not persist:
            problems.append(
                f"--name {spec}: no CAN adapter on USB port {port} (present: {present}). Fix: plug it in there, "
                "see the ports with `lerobot-triman-can list`, or add --persist to write its udev rule now"
            )
        wanted[port] = name
        ports_of.setdefault(name, []).append(port)
    problems += [
        f"--name: '{name}' is given to {len(ports)} USB ports ({', '.join(ports)}); each adapter needs its own name"
        for name, ports in ports_of.items()
        if len(ports) > 1
    ]
    renamed = {by_port[port].name for port in wanted if port in by_port}
    problems += [
        f"--name {name}={port}: another interface is already called '{name}'. Fix: choose another name, or add "
        "that interface's adapter to this setup"
        for port, name in wanted.items()
        if name in taken and name not in renamed
    ]
    return wanted, problems


def setup_commands(wanted: dict[str, str], adapters: list[CanAdapter], taken: set[str], bitrate: int) -> list:
    """The `ip` argv lists that give each USB port's adapter its name, up at `bitrate` (bit/s). Adapters already
    so are left alone; a name held by another adapter of the setup (a swap) is freed through a temporary name;
    ports with no adapter now are left to their udev rule."""
    by_port = {a.usb_port: a for a in adapters}
    wanted = {port: name for port, name in wanted.items() if port in by_port}
    avoid = set(taken) | set(wanted.values())
    taken = set(taken)
    pending = [
        (by_port[port].name, name)
        for port, name in wanted.items()
        if not (
            by_port[port].name == name
            and by_port[port].is_up
            and by_port[port].bitrate == bitrate
            and not by_port[port].fd
        )
    ]
    commands = []
    while pending:
        free = [i for i, (current, new) in enumerate(pending) if current == new or new not in taken]
        if not free:  # every new name is held by another adapter of the setup
            current, new = pending[0]
            temporary = next(f"cantmp{i}" for i in range(len(avoid) + 1) if f"cantmp{i}" not in avoid)
            commands += [["ip", "link", "set", current, "down"], ["ip", "link", "set", current, "name", temporary]]
            avoid.add(temporary)
            taken = (taken - {current}) | {temporary}
            pending[0] = (temporary, new)
            continue
        current, new = pending.pop(free[0])
        commands += rename_and_up_commands(current, new, bitrate)
        taken = (taken - {current}) | {new}
    return commands


def run_setup(args: argparse.Namespace) -> int:
    if args.unpersist:
        return run_unpersist(args)
    adapters = list_can_interfaces(SYS_NET, ip_json)
    taken = {dev.name for dev in SYS_NET.iterdir()} if SYS_NET.is_dir() else set()
    wanted, problems = validate_setup(args.name or [], args.bitrate, adapters, taken, persist=args.persist)
    if not args.name:
        problems.append("--name NAME=USB_PORT is required (repeat it for each adapter), or give --unpersist")
    if args.persist and not UDEV_RULES.parent.is_dir():
        problems.append(f"--persist: no udev rules folder {UDEV_RULES.parent}. Fix: `sudo apt install udev`")
    problems += root_problem(args)
    if problems:
        return refuse("setup", problems)
    commands = setup_commands(wanted, adapters, taken, args.bitrate)
    rules = rules_text(wanted, ip=IP_PROGRAM, bitrate=args.bitrate) if args.persist else None
    present = {a.usb_port for a in adapters}
    absent = {port: name for port, name in wanted.items() if port not in present}
    for port, name in absent.items():
        print(f"note: no adapter on USB port {port} now; its udev rule names it {name} when it is plugged in")
    if not commands and not absent:
        done = "; nothing to do." if rules is None else "."
        print(f"Every adapter already has its name and is up at {args.bitrate} bit/s{done}")
    if args.dry_run:
        print_plan(commands, rules)
        return 0
    if commands and not run_all(commands):
        return EXIT_FAILED
    if commands:
        names = set(wanted.values())
        print(render_table([a for a in list_can_interfaces(SYS_NET, ip_json) if a.name in names]))
    return persist(rules) if rules else 0


def root_problem(args: argparse.Namespace) -> list[str]:
    """The problem of running `setup` without root (none with --dry-run)."""
    if args.dry_run or geteuid() == 0:
        return []
    return [
        f"setup changes network interfaces and needs root: run `{SETUP} {shlex.join(setup_argv(args))}`, "
        "or add --dry-run to print the commands only"
    ]


def refuse(command: str, problems: list[str], outcome: str = "nothing was changed") -> int:
    for problem in problems:
        print(f"error: {problem}", file=sys.stderr)
    print(f"lerobot-triman-can {command}: {len(problems)} problem(s); {outcome}.", file=sys.stderr)
    return EXIT_BAD_INPUT


def print_plan(commands: list[list[str]], rules: str | None) -> None:
    """What setup would do, for --dry-run."""
    if commands:
        print("Would run (as root):")
        for command in commands:
            print(f"  {shlex.join(command)}")
    if rules is not None:
        print(f"Would write {UDEV_RULES}:")
        print("".join(f"  {line}\n" for line in rules.splitlines()), end="")
        print(f"Would then run (as root):\n  {shlex.join(RELOAD)}")
        print(undo_text())


def run_all(commands: list[list[str]]) -> bool:
    """Run each command, printed first; stop at the first failure (said, with the fix)."""
    for command in commands:
        print(f"+ {shlex.join(command)}", flush=True)
        try:
            run_command(command, check=True)
        except FileNotFoundError:
            package = "udev" if command[0] == "udevadm" else "iproute2"
            print(f"lerobot-triman-can: `{command[0]}` not found. Fix: `sudo apt install {package}`", file=sys.stderr)
            return False
        except subprocess.CalledProcessError as exc:
            print(
                f"lerobot-triman-can: `{shlex.join(command)}` failed (exit {exc.returncode}); the commands above it "
                "were applied. Fix the cause shown above, then run setup again",
                file=sys.stderr,
            )
            return False
    return True


def persist(rules: str) -> int:
    """Write the udev rules and make udev read them."""
    print(f"+ write {UDEV_RULES}", flush=True)
    write_text_atomic(UDEV_RULES, rules, mode=0o644)  # whole or nothing: udev never reads half a file
    if not run_all([RELOAD]):
        return EXIT_FAILED
    print(f"These names now come back at boot and on every replug, up at the bitrate. {undo_text()}")
    return 0


def undo_text() -> str:
    return (
        f"To undo: `{SETUP} --unpersist` (or `sudo rm {UDEV_RULES} && sudo udevadm control --reload`); the names "
        "then last until the next reboot or replug."
    )


def run_unpersist(args: argparse.Namespace) -> int:
    if args.name or args.persist:
        return refuse("setup", ["--unpersist takes no --name and no --persist: it only removes the udev rules"])
    if problems := root_problem(args):
        return refuse("setup", problems)
    if not UDEV_RULES.exists():
        print(f"No {UDEV_RULES}; nothing to undo.")
        return 0
    if args.dry_run:
        print(f"Would remove {UDEV_RULES}, then run (as root):\n  {shlex.join(RELOAD)}")
        return 0
    print(f"+ rm {UDEV_RULES}", flush=True)
    UDEV_RULES.unlink()
    if not run_all([RELOAD]):
        return EXIT_FAILED
    print("The names and bitrates set now last until the next reboot or replug.")
    return 0


def setup_argv(args: argparse.Namespace) -> list[str]:
    tail = [f"--name={spec}" for spec in args.name or []]
    tail += ["--persist"] if args.persist else []
    tail += ["--unpersist"] if args.unpersist else []
    return tail if args.bitrate == PIPER_BITRATE else [*tail, f"--bitrate={args.bitrate}"]


# identify ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GripperSwing:
    """What `identify_gripper` sent (0x159 GripperCtrl frames) and read back. Openings in mm."""

    home_mm: float
    away_mm: float
    moved_to_mm: float  # the gripper's reading after the first swing out
    effort: int  # 0.001 N·m
    frames: int
    cycles: int
    step_mm: float
    period_s: float
    disabled_after: bool  # a last frame with code 0x00 disabled the gripper again, as it was

    def describe(self, interface: str) -> str:
        last = f", then code 0x00 (disable, as it was before) at {self.home_mm:.1f} mm" if self.disabled_after else ""
        return (
            f"Sent to '{interface}': {self.frames} gripper frames (0x159 GripperCtrl, effort {self.effort} = "
            f"{self.effort / 1000:g} N·m): code 0x01 (enable) at {self.home_mm:.1f} mm, then {self.home_mm:.1f} -> "
            f"{self.away_mm:.1f} -> {self.home_mm:.1f} mm in {self.step_mm:g} mm steps every {self.period_s:g} s, "
            f"{self.cycles} time(s){last}. The gripper read {self.home_mm:.1f} mm before and "
            f"{self.moved_to_mm:.1f} mm after the first swing out. No joint command (0x155-0x157), mode command "
            "(0x151), enable or disable (0x471), reset or e-stop (0x150) was sent; besides these, piper_sdk's connect "
            "sent only its queries for joint limits (0x472) and firmware (0x4AF)."
        )


def refusal(sdk, interface: str, *, feedback: bool) -> str | None:
    """Why the arm behind `sdk` must not be sent gripper commands, or None. `feedback`: it sends joint feedback."""
    if heard_control_frames(sdk) and not feedback:
        return (
            f"the arm on '{interface}' is a leader: it sends control frames (0x151, 0x155-0x157) and no feedback, "
            f"and takes no commands, so nothing was sent. {LEADER_SETTING}. To see which leader it is, move it by "
            f"hand while `candump {interface}` prints its frames"
        )
    if heard_control_frames(sdk):
        return (
            f"another node on '{interface}' sends control frames (0x151, 0x155-0x157) beside this arm's feedback: a "
            "leader shares this follower's bus and drives it directly, so nothing was sent. Fix: give each arm its "
            "own USB-CAN adapter"
        )
    mode = int(sdk.GetArmStatus().arm_status.ctrl_mode)
    if mode == CTRL_TEACHING:
        return (
            f"the arm on '{interface}' is in drag-teach mode (its teach button) and takes no commands, so nothing "
            f"was sent. Fix: {RESET}, then run identify again"
        )
    if mode == CTRL_LINKAGE_TEACHING:
        return (
            f"the arm on '{interface}' reports leader (linkage teaching) mode and takes no commands, so nothing was "
            f"sent. Fix: make it a follower, MasterSlaveConfig(0xFC, 0, 0, 0) and a power cycle"
        )
    return None


def identify_gripper(
    sdk,
    sleep: Callable[[float], None],
    *,
    interface: str,
    swing_mm: float = 10.0,
    cycles: int = 2,
    step_mm: float = 0.5,
    period_s: float = 0.05,
    effort: int = 1000,
    feedback_timeout_s: float = 2.0,
) -> GripperSwing:
    """Move the gripper of the Piper behind `sdk` by `swing_mm` from its present opening and back, `cycles` times,
    in steps of `step_mm` every `period_s` (10 mm/s), inside 0..70 mm, and check from its feedback that it moved
    at least half the swing. Only the gripper is enabled (0x159, effort in 0.001 N·m, opening in 0.001 mm); no joint
    is enabled or moved, and no reset / e-stop (0x150) or arm disable (0x471) is sent. A gripper that was disabled
    before is disabled again (0x159 code 0) where it stopped. Leaders, drag-teach mode and a bus shared with a leader
    are refused before anything is sent."""
    if step_mm / period_s > MAX_GRIPPER_SPEED_MM_S:
        raise ValueError(f"{step_mm / period_s:.1f} mm/s is faster than {MAX_GRIPPER_SPEED_MM_S} mm/s")
    polls = math.ceil(feedback_timeout_s / 0.01)
    for _ in range(polls):
        if sdk.GetArmJointMsgs().time_stamp and sdk.GetArmGripperMsgs().time_stamp:
            break
        sleep(0.01)
    else:
        feedback = bool(sdk.GetArmJointMsgs().time_stamp)
        if problem := refusal(sdk, interface, feedback=feedback):
            raise IdentifyError(problem)
        if feedback:
            raise IdentifyError(f"the arm on '{interface}' sends no gripper feedback: is a Piper gripper fitted?")
        raise IdentifyError(
            f"no joint feedback from an arm on '{interface}' within {feedback_timeout_s} s. Fix: check that the arm "
            "is powered and that its CAN cable goes to this adapter"
        )
    sleep(CONTROL_LISTEN_S)
    if problem := refusal(sdk, interface, feedback=True):
        raise IdentifyError(problem)
    gripper = sdk.GetArmGripperMsgs().gripper_state
    was_enabled = bool(gripper.foc_status.driver_enable_status)
    low, high = GRIPPER_RANGE_MM
    present = gripper.grippers_angle / 1000
    if not low - 1 <= present <= high + 1:
        raise IdentifyError(f"the gripper on '{interface}' reads {present:.1f} mm, outside {low:g}..{high:g} mm")
    home = min(max(present, low), high)  # within 1 mm of the reading
    away = home + swing_mm if home + swing_mm <= high else max(home - swing_mm, low)
    sent, frames = home, 0

    def command(mm: float, code: int = 0x01) -> None:
        nonlocal frames
        sdk.GripperCtrl(round(mm * 1000), effort, code, 0)
        frames += 1

    def swing(start: float, end: float) -> None:
        nonlocal sent
        steps = max(1, math.ceil(abs(end - start) / step_mm))
        for k in range(1, steps + 1):
            sleep(period_s)
            sent = start + (end - start) * k / steps
            command(sent)

    command(home)  # enables the gripper where it is: never 0 as a placeholder, 0 means closed
    try:
        swing(home, away)
        sleep(SETTLE_S)
        moved_to = sdk.GetArmGripperMsgs().gripper_state.grippers_angle / 1000
        swing(away, home)
        if abs(moved_to - present) < swing_mm / 2:
            raise IdentifyError(not_moved(interface, present, moved_to, away))
        for _ in range(cycles - 1):
            swing(home, away)
            swing(away, home)
        sleep(SETTLE_S)  # let it settle at home
    finally:
        if not was_enabled:
            command(sent, 0x00)  # disable the gripper motor again, where it stopped
            sleep(LAST_FRAME_S)
    return GripperSwing(home, away, moved_to, effort, frames, cycles, step_mm, period_s, not was_enabled)


def not_moved(interface: str, before_mm: float, after_mm: float, commanded_mm: float) -> str:
    """The message for a gripper whose feedback did not follow a swing to `commanded_mm`."""
    what = (
        f"the gripper on '{interface}' did not move: it read {before_mm:.1f} mm before and {after_mm:.1f} mm after "
        f"being sent to {commanded_mm:.1f} mm"
    )
    if before_mm == after_mm == 0:
        return (
            f"{what}. A gripper whose stroke was never configured moves nothing and reads zero (AgileX Q&A.MD). Fix: "
            "set the stroke once: with the arm resting on its stops (disabling cuts motor power), run piper_sdk's "
            "demo/V2/V2_piper_set_gripper_param.py, i.e. GripperTeachingPendantParamConfig(100, 70, 1) (a 70 mm "
            "stroke), then run identify again"
        )
    return (
        f"{what}. Fix: check that nothing blocks the fingers and that the gripper's cable is seated; a disabled arm "
        "may not drive its gripper either (AgileX does not say): connect the robot once, which enables the arm, then "
        "run identify again"
    )


def open_sdk(interface: str, bustype: str, *, piper_init: bool = True):
    """A connected piper_sdk interface on `interface`, without the SDK's own port checks. `piper_init`: send the
    SDK's connect queries, joint limits (0x472) and firmware (0x4AF); without it, nothing is sent."""
    return open_interface(interface, bustype, piper_init=piper_init)[0]


def run_identify(args: argparse.Namespace) -> int:
    if args.bustype == "socketcan":
        check_can_interface(args.interface, role="identify", fix_flag="--interface", sys_net=SYS_NET, ip_json=ip_json)
    try:
        sdk = open_sdk(args.interface, args.bustype)
    except (ConnectionError, OSError, ValueError) as exc:
        print(f"lerobot-triman-can: cannot open '{args.interface}' ({args.bustype}): {exc}", file=sys.stderr)
        return EXIT_FAILED
    try:
        print(f"Watch the arms: the gripper of the arm on '{args.interface}' opens or closes by 10 mm and back, twice.")
        swing = identify_gripper(sdk, time.sleep, interface=args.interface)
    except IdentifyError as exc:
        print(f"lerobot-triman-can: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("lerobot-triman-can: interrupted; the gripper stays where it stopped.", file=sys.stderr)
        return EXIT_FAILED
    finally:
        close_interface(sdk)
    print(swing.describe(args.interface))
    print(f"Done: that arm is on '{args.interface}'.")
    return 0


# doctor -----------------------------------------------------------------------------------------------------------
def doctor_roles(args: argparse.Namespace) -> tuple[dict[str, str], list[str]]:
    """`{interface: "follower" | "leader"}` to check (the robot's defaults without --follower / --leader), and the
    problems of the choice."""
    followers, leaders = args.follower or [], args.leader or []
    if not followers and not leaders:
        followers, leaders = DEFAULT_FOLLOWERS, DEFAULT_LEADERS
    both = sorted(set(followers) & set(leaders))
    problems = [f"'{name}' is given as --follower and as --leader; an interface carries one arm" for name in both]
    return {**{name: "follower" for name in followers}, **{name: "leader" for name in leaders}}, problems


def survey_row(name: str, survey: ArmSurvey | None, problems: int) -> tuple[str, ...]:
    verdict = f"{problems} problem(s)" if problems else "ok"
    if survey is None or survey.kind == "no arm":
        return (name, "no arm" if survey else "-", "-", "-", "-", "-", "-", verdict)
    rates = []
    if survey.feedback:
        rates.append(
            f"joints {survey.joints_hz:.0f} Hz, status {survey.status_hz:.0f} Hz, drivers {survey.drivers_hz:.0f} Hz"
        )
    if survey.control:
        rates.append(f"control {survey.control_hz:.0f} Hz")
    enabled = survey.enabled_motors()
    motors = "motors off" if not enabled else "motors 1-6 enabled" if len(enabled) == 6 else f"motors {enabled} enabled"
    firmware = format_firmware(survey.firmware) if survey.firmware else "-"
    return (
        name,
        survey.kind,
        firmware,
        mode_label(survey),
        ", ".join(rates),
        motors if survey.feedback else "-",
        collision_label(survey.collision_levels) if survey.feedback else "-",
        verdict,
    )


def collision_label(levels: tuple[int, ...] | None) -> str:
    """E.g. `collision 1`, `collision 0,1,1,1,1,1` (0 = off), or `collision ?` without a reply."""
    if levels is None:
        return "collision ?"
    return f"collision {levels[0]}" if len(set(levels)) == 1 else "collision " + ",".join(map(str, levels))


def open_arms(roles: dict[str, str], bustype: str, problems: dict[str, list[str]], notes: list[str]) -> dict:
    """A piper_sdk interface, opened without sending anything, on each interface the kernel finds usable; the
    problems found go to `problems[name]`, the warnings to `notes`."""
    sdks = {}
    for name, role in roles.items():
        if bustype == "socketcan":
            found, warned = interface_problems(name, role=role, fix_flag=f"--{role}", sys_net=SYS_NET, ip_json=ip_json)
            problems[name] += found
            notes += warned
            if found:
                continue
        try:
            sdks[name] = open_sdk(name, bustype, piper_init=False)
        except (ConnectionError, OSError, ValueError) as exc:
            problems[name].append(
                f"{role}: cannot open '{name}' ({bustype}): {exc}. Fix: check it with `lerobot-triman-can list`"
            )
    return sdks


def run_doctor(args: argparse.Namespace) -> int:
    roles, bad = doctor_roles(args)
    if bad:
        return refuse("doctor", bad, "nothing was checked")
    problems, notes, sdks = {name: [] for name in roles}, [], {}
    try:
        sdks = open_arms(roles, args.bustype, problems, notes)
        surveys = listen(sdks, LISTEN_S) if sdks else {}
    finally:
        for sdk in sdks.values():
            close_interface(sdk)
    for name, survey in surveys.items():
        found, warned = survey_problems(survey, name=name, role=roles[name], seconds=LISTEN_S)
        problems[name] += found
        notes += warned
    print(columns([survey_row(name, surveys.get(name), len(problems[name])) for name in roles]))
    for problem in (p for name in roles for p in problems[name]):
        print(f"  problem: {problem}")
    for note in notes:
        print(f"  warning: {note}")
    total = sum(len(found) for found in problems.values())
    if total:
        print(f"lerobot-triman-can doctor: {total} problem(s) on {len(roles)} interface(s).")
        return EXIT_FAILED
    print(f"lerobot-triman-can doctor: {len(roles)} interface(s) ok.")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(format="lerobot-triman-can: %(levelname)s: %(message)s")
    try:
        if args.command == "list":
            return run_list()
        if args.command == "setup":
            return run_setup(args)
        if args.command == "doctor":
            return run_doctor(args)
        return run_identify(args)
    except CanInterfaceError as exc:
        print(f"lerobot-triman-can: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())

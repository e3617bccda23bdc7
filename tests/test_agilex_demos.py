"""AgileX's own demo scripts (piper_sdk's `demo/V2/`), a client we did not write, run unchanged but for the channel
(`tests/agilex_demo.py`) against the simulator, one arm each, at the same time: each gets the answers and the
motion a real arm gives, read pessimistically, not silence or defaults."""

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lerobot_triman.sim.world import SimWorld

from .sim_trace import load

ROOT = Path(__file__).resolve().parent.parent
ON_THE_STOPS = [10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0]
# The demos run until each has shown what it is checked for (`READY`), at most this long: on an idle machine about
# 3 s, but eleven piper_sdk processes each parse their arm's 3,040 frames a second in Python, so on a loaded one
# they start and loop slowly. piper_ctrl_joint.py and piper_ctrl_gripper.py change pose after 300 loops, so only
# their first pose is waited for.
DEADLINE_S = 45.0
DEMOS = {  # arm -> (demo script, the simulated arm's boot options)
    "firmware": ("piper_read_firmware.py", {}),
    "status": ("piper_read_status.py", {}),
    "limits": ("piper_read_arm_motor_max_angle_spd.py", {"angle_limits": {"joint_6.pos": [-100.0, 100.0]}}),
    "crash": ("piper_read_crash_protectation.py", {}),
    # 0x471's motor 7: the simulator reads it as the gripper alone unless told that it means every motor, as
    # AgileX's demos (EnablePiper sends EnableArm(7)) assume
    "enable": ("piper_ctrl_enable.py", {"boot_enabled": False, "motor_7": "all"}),
    "enable_7_gripper": ("piper_ctrl_enable.py", {"boot_enabled": False}),
    "disable": ("piper_ctrl_disable.py", {"boot_pose": ON_THE_STOPS, "motor_7": "all"}),
    "joint": ("piper_ctrl_joint.py", {"boot_enabled": False, "motor_7": "all"}),
    "gripper": ("piper_ctrl_gripper.py", {"boot_enabled": False, "motor_7": "all"}),
    "stop": ("piper_ctrl_stop.py", {}),
    "reset": ("piper_ctrl_reset.py", {}),
}


def answers(output: str) -> list[str]:
    """The whole messages a reading demo printed that hold a reply (piper_sdk prints its defaults, time stamp 0,
    before the first; the last message may be cut off)."""
    return [block for block in output.split("time stamp:")[1:-1] if not block.startswith("0\n")]


LIMIT_REPLY = re.compile(
    r"motor_num: (\d)\n  max_angle_limit: (-?\d+)\n  min_angle_limit: (-?\d+)\n  max_joint_spd: (\d+)\n"
)
LIMITS_01_DEG = {1: (1500, -1500), 2: (1800, 0), 3: (0, -1700), 4: (1000, -1000), 5: (700, -700), 6: (1000, -1000)}


def limit_replies(output: str) -> set[tuple[int, ...]]:
    """The (motor, max, min, max speed) replies the limits demo printed, its defaults (motor 0) left out. piper_sdk
    0.6.2 shows all six motors as whichever reply it parsed last, so which motors appear depends on timing."""
    return {tuple(map(int, m)) for m in LIMIT_REPLY.findall(output) if m[0] != "0"}


READY = {  # arm -> (its demo's output, its arm's state) -> it has shown what it is checked for
    "status": lambda out, state: any("Control Mode: CAN_CTRL(0x1)" in b for b in answers(out)),
    "limits": lambda out, state: bool(limit_replies(out)),
    "crash": lambda out, state: any("joint_6_protection_level: 0" in b for b in answers(out)),
    "enable_7_gripper": lambda out, state: state.gripper_enabled,
    "joint": lambda out, state: bool(np.abs(state.joints_deg).max() < 1.0),
    "gripper": lambda out, state: state.gripper_mm < 1.0,
}
# A demo that runs once has exited before a starved simulator may have taken in its last frames: it is done once
# the arm shows them too (its state checked by the tests below).
APPLIED = {
    "stop": lambda state: state.emergency_stopped,
    "reset": lambda state: state.power_cuts >= 1,
}


def start(world: SimWorld, arm: str, out: Path) -> subprocess.Popen:
    """Start `arm`'s demo on its channel, writing to a file (a full pipe would stall a looping demo)."""
    with open(out / f"{arm}.txt", "w") as stdout:
        return subprocess.Popen(
            [sys.executable, "-u", "-m", "tests.agilex_demo", world.channel(arm), DEMOS[arm][0]],
            cwd=ROOT,
            stdout=stdout,
            stderr=subprocess.STDOUT,
        )


def finish(process: subprocess.Popen, arm: str, out: Path, timeout_s: float | None = None) -> tuple:
    """(exit code, or None for a demo still running, which is killed; its output)."""
    try:
        code = process.wait(timeout=timeout_s) if timeout_s else process.poll()
    except subprocess.TimeoutExpired:
        code = None
    if code is None:
        process.kill()
        process.wait()
    return code, (out / f"{arm}.txt").read_text()


def read_firmware(world: SimWorld, out: Path, tries: int = 5) -> tuple:
    """piper_read_firmware.py prints the version 30 ms after connecting, and piper_sdk's query empties the reply
    buffer after sending (so a reply quicker than that is lost, `robots/piper_arm/firmware.py`): on a loaded
    machine it may print -1199 (-0x4AF, no reply). Run it again then, up to `tries` times."""
    for _ in range(tries):
        result = finish(start(world, "firmware", out), "firmware", out, timeout_s=30)
        if result[1] != "-1199\n":
            return result
    return result


def ready(world: SimWorld, arm: str, process: subprocess.Popen, out: Path) -> bool:
    """The demo exited (one that runs once) and its arm took in what it sent (`APPLIED`), or it has shown what it
    is checked for (`READY`)."""
    if arm not in READY:
        return process.poll() is not None and APPLIED.get(arm, lambda state: True)(world.arms[arm].state)
    return READY[arm]((out / f"{arm}.txt").read_text(), world.arms[arm].state)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """Every demo's (exit code or None if it ran until killed, output), each arm's state afterwards, and the
    simulator's trace. The firmware demo runs first, alone (`read_firmware`)."""
    out = tmp_path_factory.mktemp("demos")
    world = SimWorld(
        tuple(DEMOS), per_arm={arm: options for arm, (_, options) in DEMOS.items()}, trace=str(out / "trace.npz")
    )
    world.start()
    try:
        results = {"firmware": read_firmware(world, out)}
        running = {arm: start(world, arm, out) for arm in DEMOS if arm != "firmware"}
        deadline = time.monotonic() + DEADLINE_S
        while time.monotonic() < deadline and not all(ready(world, arm, running[arm], out) for arm in running):
            time.sleep(0.2)
        time.sleep(0.5)  # a little longer: more of the loops, and the demo that waits for ever still waits
        results.update({arm: finish(process, arm, out) for arm, process in running.items()})
        states = {arm: world.arms[arm].state for arm in DEMOS}
    finally:
        world.stop()
    arms, _ = load(out / "trace.npz")
    return results, states, arms


def test_the_read_demos_get_the_arms_answers(demos):
    results, states, _ = demos
    assert results["firmware"] == (0, "S-V1.6-3\n")
    status = answers(results["status"][1])[-1]
    assert "Control Mode: CAN_CTRL(0x1)" in status and "Mode Feed: MOVE_J(0x1)" in status
    assert "Arm Status: NORMAL(0x0)" in status and "Teach Status: DISABLED(0x0)" in status
    replies = limit_replies(results["limits"][1])  # J6 narrowed from +-120 deg; 314: 180 deg/s in 0.01 rad/s
    assert replies and all((high, low, speed) == (*LIMITS_01_DEG[m], 314) for m, high, low, speed in replies)
    levels = answers(results["crash"][1])[-1]
    assert all(f"joint_{j}_protection_level: 0" in levels for j in range(1, 7)), levels
    assert states["crash"].collision_levels == [0] * 6  # the demo set every joint to 0 (detection off) first


def test_the_enable_and_disable_demos_change_what_the_drivers_report(demos):
    results, states, _ = demos
    assert results["enable"][0] == 0 and states["enable"].enabled
    # motor 7 read as the gripper: EnablePiper never sees joints 1-6 enabled, and the demo keeps waiting
    assert results["enable_7_gripper"][0] is None
    assert not any(states["enable_7_gripper"].motors_enabled) and states["enable_7_gripper"].gripper_enabled
    assert results["disable"][0] == 0 and not states["disable"].enabled and states["disable"].falls == 0


def test_the_joint_and_gripper_demos_move_the_arm_as_commanded(demos):
    """piper_ctrl_joint.py sends every joint to 0, then (after 300 loops) to (0.2, 0.2, -0.2, 0.3, -0.2, 0.5) rad,
    and back; piper_ctrl_gripper.py closes the gripper, then opens it to 50 mm, and back."""
    _, states, arms = demos
    rows = arms["joint"]  # booted disabled at (35, 70, -80, 25, -30, 40) deg
    zero = np.flatnonzero(np.abs(rows[:, 1:7]).max(axis=1) < 1.0)
    assert len(zero) and states["joint"].enabled
    second = np.degrees([0.2, 0.2, -0.2, 0.3, -0.2, 0.5])
    low, high = np.minimum(second, 0) - 1.0, np.maximum(second, 0) + 1.0
    assert ((rows[zero[0] :, 1:7] >= low) & (rows[zero[0] :, 1:7] <= high)).all()  # between its two poses only
    speed = np.abs(np.diff(rows[:, 1:7], axis=0)).max(axis=1) / np.diff(rows[:, 0])
    assert states["joint"].speed_percent == 100 and 120 < speed.max() <= 180 * 1.02  # its 100 %: 180 deg/s
    gripper = arms["gripper"][:, 7]
    closed = np.flatnonzero(gripper < 1.0)
    assert gripper[0] == pytest.approx(20.0) and len(closed) and gripper[closed[0] :].max() <= 51.0


def test_stop_stops_the_arm_and_reset_drops_it(demos):
    results, states, _ = demos
    assert results["stop"][0] == 0 and states["stop"].emergency_stopped and states["stop"].arm_status == 0x01
    assert results["reset"][0] == 0 and states["reset"].power_cuts == 1 and states["reset"].falls == 1
    assert not states["reset"].enabled and states["reset"].ctrl_mode == 0x00

"""Stock lerobot-teleoperate on a machine without the robot's hardware: the plugin's error is what it prints."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

TELEOPERATE = str(Path(sys.executable).with_name("lerobot-teleoperate"))
ROBOT = ["--robot.type=triman_piper", "--robot.id=bench", "--teleop.type=triman_pairwise", "--teleop.id=op"]


def teleoperate(*flags: str, **env: str) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "TRIMAN_TRACEBACK")}
    return subprocess.run(
        [TELEOPERATE, *ROBOT, *flags], capture_output=True, text=True, timeout=120, env={**environ, **env}
    )


@pytest.mark.parametrize(
    ("leader", "message", "fix"),
    [
        ("scripted", "lerobot-teleoperate: error: arm left: CAN interface 'can_left' not found", "Fix: give"),
        ("piper", "lerobot-teleoperate: error: triman_pairwise: no keyboard for the mode keys", "pip install evdev"),
    ],
)
def test_a_missing_device_is_one_message_without_a_traceback(leader, message, fix):
    """No CAN adapter (the robot's arms), no keyboard (the mode keys of the piper leaders): exit status 1, the
    message and its fix as the last lines, no traceback above them."""
    run = teleoperate(f"--teleop.leader={leader}")
    assert run.returncode == 1
    assert "Traceback" not in run.stderr and message in run.stderr and fix in run.stderr.split(message)[1]


def test_the_traceback_is_there_on_request():
    run = teleoperate("--teleop.leader=scripted", TRIMAN_TRACEBACK="1")
    assert run.returncode == 1 and "Traceback" in run.stderr and "CanInterfaceError" in run.stderr


def test_a_config_the_robot_refuses_is_one_message_though_draccus_wraps_it(capsys):
    """draccus raises its own ParsingError from the config's error (as for stock lerobot-teleoperate's
    `--robot.*` flags): the hook prints the config's message alone, every problem in it."""
    import draccus

    from lerobot_triman.errors import short_excepthook
    from lerobot_triman.robots import TriManPiperConfig

    args = ["--left_arm.rest_pose={joint_2.pos: 30}", "--gripper_effort=6000"]
    with pytest.raises(draccus.utils.ParsingError) as raised:
        draccus.parse(TriManPiperConfig, args=args)
    short_excepthook(raised.type, raised.value, raised.tb)
    err = capsys.readouterr().err
    assert "Traceback" not in err and "ParsingError" not in err
    assert ": error: triman_piper: --robot.gripper_effort must be an integer within 0..5000" in err.splitlines()[0]
    assert "; --robot.left_arm.rest_pose: joint_2.pos = 30 is off its mechanical stop (0)" in err.splitlines()[0]

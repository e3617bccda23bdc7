"""Stock LeRobot finds the plugin: its own discovery, in a fresh interpreter."""

import subprocess
import sys
from pathlib import Path


def test_register_third_party_plugins_imports_the_plugin():
    code = (
        "import sys\n"
        "from lerobot.utils.import_utils import register_third_party_plugins\n"
        "assert 'lerobot_triman' not in sys.modules\n"
        "register_third_party_plugins()\n"
        "from lerobot.cameras.configs import CameraConfig\n"
        "from lerobot.robots.config import RobotConfig\n"
        "from lerobot.teleoperators.config import TeleoperatorConfig\n"
        "from lerobot.configs.policies import PreTrainedConfig\n"
        "teleops = TeleoperatorConfig.get_known_choices()\n"
        "print('lerobot_robot_triman' in sys.modules, 'triman_piper' in RobotConfig.get_known_choices(),\n"
        "      'triman_scripted' in teleops, 'triman_pairwise' in teleops,\n"
        "      'triman_sim' in CameraConfig.get_known_choices(),\n"
        "      'act_siglip2' in PreTrainedConfig.get_known_choices())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True"] * 6, out.stderr


def test_console_script_is_installed():
    script = Path(sys.executable).parent / "lerobot-dats"
    out = subprocess.run([str(script), "--help"], capture_output=True, text=True, check=True)
    assert "--dry-run" in out.stdout and "--repo-id" in out.stdout

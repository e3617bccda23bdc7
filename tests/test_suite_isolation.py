"""The suite's own state: it never reads or writes a developer's LeRobot folders."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parents[1]


def test_the_suite_never_uses_a_developers_lerobot_folders(tmp_path):
    """With HF_LEROBOT_HOME and HF_LEROBOT_CALIBRATION set by the developer, the suite's LeRobot (which reads them
    once, at import) still works in a temporary folder of the suite's own."""
    mine = tmp_path / "developer"
    probe = (
        "import json, tests.conftest\n"
        "from lerobot.utils import constants\n"
        "print(json.dumps([str(constants.HF_LEROBOT_HOME), str(constants.HF_LEROBOT_CALIBRATION)]))"
    )
    env = {**os.environ, "HF_LEROBOT_HOME": str(mine / "home"), "HF_LEROBOT_CALIBRATION": str(mine / "calibration")}
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    home, calibration = json.loads(done.stdout.strip().splitlines()[-1])
    assert str(mine) not in home and str(mine) not in calibration
    assert Path(home).parent == Path(calibration).parent and Path(home).parent.name.startswith("triman-tests-")

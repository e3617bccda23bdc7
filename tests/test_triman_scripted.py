"""The scripted stand-in operator sways every arm clear of the Piper's limits and starts without a jump."""

import numpy as np
import pytest

from lerobot_triman.piper_spec import LIMITS
from lerobot_triman.teleoperators.triman_scripted import TriManScripted, TriManScriptedConfig


def actions_over(teleop: TriManScripted, seconds: float, fps: int = 50) -> list[dict[str, float]]:
    """The actions at each tick of `seconds`, on a clock the test sets (the teleop reads time since connect)."""
    teleop.connect()
    began = teleop._t0
    out = []
    for k in range(int(seconds * fps)):
        teleop._t0 = began - k / fps  # as if k ticks had passed
        out.append(teleop.get_action())
    return out


def test_the_default_sway_stays_5_degrees_inside_every_limit_and_ramps_in():
    config = TriManScriptedConfig()
    actions = actions_over(TriManScripted(config), 3 * config.period_s)
    for key, value in actions[0].items():  # the first command is the base pose: the sway ramps in
        assert value == pytest.approx(config.base_pose[key.split("_", 1)[1]], abs=1e-3) or "gripper" in key, key
    for key in actions[0]:
        low, high = LIMITS[key.split("_", 1)[1]]
        values = np.array([a[key] for a in actions])
        assert values.min() >= low + 5 or key.endswith("gripper.pos"), (key, values.min())
        assert values.max() <= high - 5, (key, values.max())
    assert all(np.ptp([a[f"{arm}_joint_1.pos"] for a in actions]) > 20 for arm in ("left", "right", "aux"))

"""The scripted stand-in operator sways every arm clear of the Piper's limits, starts without a jump, and holds its
start pose until the followers in its process are engaged."""

import time
from types import SimpleNamespace

import numpy as np
import pytest

from lerobot_triman.piper_spec import LIMITS
from lerobot_triman.teleoperators import followers
from lerobot_triman.teleoperators.triman_scripted import TriManScripted, TriManScriptedConfig


def test_the_default_sway_stays_5_degrees_inside_every_limit_and_ramps_in():
    config = TriManScriptedConfig()
    teleop = TriManScripted(config)
    actions = [teleop.pose_at(k / 50) for k in range(int(3 * config.period_s * 50))]
    for key, value in actions[0].items():  # the first command is the base pose: the sway ramps in
        assert value == pytest.approx(config.base_pose[key.split("_", 1)[1]], abs=1e-3) or "gripper" in key, key
    for key in actions[0]:
        low, high = LIMITS[key.split("_", 1)[1]]
        values = np.array([a[key] for a in actions])
        assert values.min() >= low + 5 or key.endswith("gripper.pos"), (key, values.min())
        assert values.max() <= high - 5, (key, values.max())
    assert all(np.ptp([a[f"{arm}_joint_1.pos"] for a in actions]) > 20 for arm in ("left", "right", "aux"))


def test_it_holds_the_start_pose_until_every_follower_is_engaged(monkeypatch):
    robot = SimpleNamespace(engaged={"left": True, "right": False, "aux": True})
    monkeypatch.setattr(followers, "follower_robot", lambda: robot)
    teleop = TriManScripted(TriManScriptedConfig(period_s=0.05))  # a sway that would move within a tick
    teleop.connect()
    start = teleop.pose_at(0.0)
    for _ in range(3):
        assert teleop.get_action() == start
        time.sleep(0.03)
    robot.engaged["right"] = True
    assert teleop.get_action() == pytest.approx(start, abs=0.05)  # its clock starts now: no jump
    time.sleep(0.03)
    assert teleop.get_action() != pytest.approx(start, abs=1e-3)


def test_without_a_triman_piper_in_the_process_it_sways_at_once(monkeypatch):
    monkeypatch.setattr(followers, "follower_robot", lambda: None)
    teleop = TriManScripted(TriManScriptedConfig(period_s=0.05))
    teleop.connect()
    start = teleop.get_action()
    time.sleep(0.03)
    assert teleop.get_action() != pytest.approx(start, abs=1e-3)

"""`triman_piper` on the sim backend, for tests: build it, keep its simulator across connects, drive and engage it."""

import time

from lerobot_triman.robots import TriManPiper, TriManPiperConfig
from lerobot_triman.sim.world import SimWorld


def make(**kwargs) -> TriManPiper:
    return TriManPiper(TriManPiperConfig(**{"backend": "sim", "id": "test", **kwargs}))


def kept(robot: TriManPiper) -> SimWorld:
    """The robot's simulator, started now and left running by connect and disconnect (for a reconnect or a look
    afterwards); `world.stop_for_real()` ends it."""
    world = robot.world
    world.start()
    world.start, world.stop_for_real, world.stop = (lambda: world), world.stop, (lambda: None)
    return world


def drive(robot, action, seconds: float, period: float = 0.02) -> dict:
    """Send `action` every `period` for `seconds`; returns the last command sent."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        sent = robot.send_action(action)
        time.sleep(period)
    return sent


def engage(robot, timeout_s: float = 10.0) -> None:
    """Send the present pose (at least once, so that no pause in commands follows) until every arm has engaged (a
    few ticks; bounded, for a loaded machine)."""
    present = robot.present_pose()
    robot.send_action(present)
    end = time.monotonic() + timeout_s
    while not all(robot.engaged.values()) and time.monotonic() < end:
        robot.send_action(present)
        time.sleep(0.02)
    assert all(robot.engaged.values()), f"not engaged after {timeout_s} s: {robot.engaged}"

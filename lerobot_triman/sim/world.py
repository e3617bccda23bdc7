"""The simulated scene behind `--robot.backend=sim`: three Piper arms on virtual CAN channels and their cameras.

A task world (objects, success checks, better rendering) subclasses `SimWorld` and overrides `render`; the robot
keeps talking CAN to the same simulators and reading the same cameras.
"""

import uuid

import numpy as np

from .arm_view import render_arm_view
from .piper_can import PiperCanSimulator

TINTS = {"left": (70, 110, 190), "right": (190, 110, 70), "aux": (80, 160, 90)}


class SimWorld:
    """One simulated Piper per arm name, each on its own uniquely named virtual channel."""

    bustype = "virtual"  # the python-can interface that reaches the simulated arms' channels

    def __init__(self, arm_names, **simulator_kwargs):
        tag = uuid.uuid4().hex[:8]
        self.arms = {name: PiperCanSimulator(f"triman-sim-{tag}-{name}", **simulator_kwargs) for name in arm_names}

    def channel(self, arm: str) -> str:
        return self.arms[arm].channel

    def start(self) -> "SimWorld":
        for sim in self.arms.values():
            sim.start()
        return self

    def stop(self) -> None:
        for sim in self.arms.values():
            sim.stop()

    def render(self, arm: str, height: int, width: int) -> np.ndarray:
        """The arm's wrist-camera view (H, W, 3 uint8 RGB) of the current state."""
        joints, gripper = self.arms[arm].snapshot()
        return render_arm_view(joints, gripper, height, width, TINTS.get(arm, (120, 120, 120)))

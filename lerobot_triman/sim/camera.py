"""A LeRobot camera that shows a simulated arm: `--robot.left_arm.cameras='{wrist: {type: triman_sim}}'`."""

from dataclasses import dataclass

import numpy as np
from lerobot.cameras.camera import Camera
from lerobot.cameras.configs import CameraConfig

from .world import SimWorld


@CameraConfig.register_subclass("triman_sim")
@dataclass
class SimArmCameraConfig(CameraConfig):
    """A synthetic wrist camera of the sim backend (RGB, `height` x `width`)."""

    fps: int | None = 50
    width: int | None = 128
    height: int | None = 96


class SimArmCamera(Camera):
    """Renders one arm of a `SimWorld` on every read."""

    def __init__(self, config: SimArmCameraConfig, world: SimWorld, arm: str):
        super().__init__(config)
        self.world, self.arm = world, arm
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    @staticmethod
    def find_cameras() -> list[dict]:
        return []

    def connect(self, warmup: bool = True) -> None:
        self._connected = True

    def read(self) -> np.ndarray:
        return self.world.render(self.arm, self.height, self.width)

    def async_read(self, timeout_ms: float = 200) -> np.ndarray:
        return self.read()

    def read_latest(self, max_age_ms: int = 500) -> np.ndarray:
        return self.read()

    def disconnect(self) -> None:
        self._connected = False

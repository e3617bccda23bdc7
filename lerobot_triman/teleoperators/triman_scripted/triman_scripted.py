"""A scripted stand-in for an operator: every arm sways around a base pose, out of phase with the others."""

import math
import time
from functools import cached_property

from lerobot.teleoperators.teleoperator import Teleoperator

from .config_triman_scripted import TriManScriptedConfig

PREFIXES = ("left", "right", "aux")


class TriManScripted(Teleoperator):
    config_class = TriManScriptedConfig
    name = "triman_scripted"

    def __init__(self, config: TriManScriptedConfig):
        super().__init__(config)
        self.config = config
        self._t0: float | None = None

    @cached_property
    def action_features(self) -> dict[str, type]:
        return {f"{p}_{key}": float for p in PREFIXES for key in self.config.base_pose}

    @cached_property
    def feedback_features(self) -> dict[str, type]:
        return {}

    @property
    def is_connected(self) -> bool:
        return self._t0 is not None

    @property
    def is_calibrated(self) -> bool:
        return True

    def connect(self, calibrate: bool = True) -> None:
        self._t0 = time.perf_counter()

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def get_action(self) -> dict[str, float]:
        """The pose at the time elapsed since connect: J1, J2 and J5 sway, the gripper opens and closes."""
        t = time.perf_counter() - self._t0
        low, high = self.config.gripper_range_mm
        action = {}
        for n, prefix in enumerate(PREFIXES):
            phase = 2 * math.pi * (t / self.config.period_s + n / len(PREFIXES))
            sway = math.sin(phase) * min(1.0, t / self.config.period_s)  # ramps in: no jump at the start
            for key, base in self.config.base_pose.items():
                if key in ("joint_1.pos", "joint_5.pos"):
                    value = base + self.config.amplitude_deg * sway
                elif key == "joint_2.pos":
                    value = base + self.config.amplitude_deg * abs(sway)
                elif key == "gripper.pos":
                    value = low + (high - low) * abs(sway)
                else:
                    value = base
                action[f"{prefix}_{key}"] = value
        return action

    def send_feedback(self, feedback: dict) -> None:
        pass

    def disconnect(self) -> None:
        self._t0 = None

"""A scripted stand-in for an operator: every arm sways around a base pose, out of phase with the others.

Like a person who holds the leaders still until the followers have caught up, it sends the sway's start pose
until every arm of the `triman_piper` connected in this process is engaged (at once, if none is), and only then
starts the sway's clock: the sway moves faster than the arms' slow approach, which could otherwise never meet it.
"""

import math
import time
from functools import cached_property

from lerobot.teleoperators.teleoperator import Teleoperator

from lerobot_triman.teleoperators import followers

from .config_triman_scripted import TriManScriptedConfig

PREFIXES = ("left", "right", "aux")


class TriManScripted(Teleoperator):
    config_class = TriManScriptedConfig
    name = "triman_scripted"

    def __init__(self, config: TriManScriptedConfig):
        super().__init__(config)
        self.config = config
        self._connected = False
        self._t0: float | None = None  # when the sway began (perf_counter s); None while it waits

    @cached_property
    def action_features(self) -> dict[str, type]:
        return {f"{p}_{key}": float for p in PREFIXES for key in self.config.base_pose}

    @cached_property
    def feedback_features(self) -> dict[str, type]:
        return {}

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def is_calibrated(self) -> bool:
        return True

    def connect(self, calibrate: bool = True) -> None:
        self._connected, self._t0 = True, None

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def get_action(self) -> dict[str, float]:
        """The pose at the time elapsed since the sway began: J1, J2 and J5 sway, the gripper opens and closes."""
        if self._t0 is None and followers.followers_engaged():
            self._t0 = time.perf_counter()
        return self.pose_at(0.0 if self._t0 is None else time.perf_counter() - self._t0)

    def pose_at(self, t: float) -> dict[str, float]:
        """The pose `t` seconds into the sway (at 0: the base pose, the gripper at the low end of its range)."""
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
        self._connected, self._t0 = False, None

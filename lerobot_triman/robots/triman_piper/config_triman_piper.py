"""Configuration of `triman_piper`: three AgileX Piper arms, L (`left_`), R (`right_`) and the auxiliary O (`aux_`)."""

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots.config import RobotConfig

from ..piper_arm.config_piper_arm import PiperArmConfig

BACKENDS = ("piper", "sim")
DISCONNECT_MODES = ("hold", "rest")


@RobotConfig.register_subclass("triman_piper")
@dataclass
class TriManPiperConfig(RobotConfig):
    """`--robot.type=triman_piper`. Joint features in degrees, gripper openings in millimetres.

    `backend=piper` drives real arms over socketcan; `backend=sim` runs the same piper_sdk code against three
    simulated arms on virtual CAN channels (no hardware needed), with synthetic wrist cameras."""

    left_arm: PiperArmConfig = field(default_factory=lambda: PiperArmConfig(can_interface="can_left"))
    right_arm: PiperArmConfig = field(default_factory=lambda: PiperArmConfig(can_interface="can_right"))
    aux_arm: PiperArmConfig = field(default_factory=lambda: PiperArmConfig(can_interface="can_aux"))
    backend: str = "piper"
    # Cameras of the scene, not carried by an arm (their keys are kept as they are).
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    speed_percent: int = 60  # of the Piper's maximum joint speed
    connect_speed_percent: int = 10  # reaching the first command after connect, and going to rest
    # Largest |goal - present| one command may ask for: deg for joints, mm for the gripper. None: no cap.
    max_relative_target: float | None = 8.0
    feedback_timeout_s: float = 0.1
    enable_timeout_s: float = 3.0
    gripper_effort: int = 1000  # 0.001 N·m
    disconnect_mode: str = "hold"  # "hold": stop commanding, motors stay enabled; "rest": go to rest pose, disable

    def __post_init__(self):
        super().__post_init__()
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got '{self.backend}'")
        if self.disconnect_mode not in DISCONNECT_MODES:
            raise ValueError(f"disconnect_mode must be one of {DISCONNECT_MODES}, got '{self.disconnect_mode}'")
        if not 1 <= self.connect_speed_percent <= self.speed_percent <= 100:
            raise ValueError("need 1 <= connect_speed_percent <= speed_percent <= 100")
        if self.max_relative_target is not None and self.max_relative_target <= 0:
            raise ValueError("max_relative_target must be positive (or None)")

    @property
    def arms(self) -> dict[str, PiperArmConfig]:
        """Arm configs by feature prefix."""
        return {"left": self.left_arm, "right": self.right_arm, "aux": self.aux_arm}

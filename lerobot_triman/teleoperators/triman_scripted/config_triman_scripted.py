from dataclasses import dataclass, field

from lerobot.teleoperators.config import TeleoperatorConfig


@TeleoperatorConfig.register_subclass("triman_scripted")
@dataclass
class TriManScriptedConfig(TeleoperatorConfig):
    """`--teleop.type=triman_scripted`: a smooth scripted motion of all three arms, for trying `triman_piper`
    (e.g. with `--robot.backend=sim`) without leader arms. Angles in degrees, openings in millimetres."""

    amplitude_deg: float = 15.0
    period_s: float = 4.0
    gripper_range_mm: tuple[float, float] = (5.0, 40.0)
    base_pose: dict[str, float] = field(
        default_factory=lambda: {
            "joint_1.pos": 0.0,
            "joint_2.pos": 10.0,
            "joint_3.pos": -20.0,
            "joint_4.pos": 0.0,
            "joint_5.pos": -15.0,
            "joint_6.pos": 0.0,
            "gripper.pos": 5.0,
        }
    )

from dataclasses import dataclass, field

from lerobot.teleoperators.config import TeleoperatorConfig

from lerobot_triman.piper_spec import REST_POSE


@TeleoperatorConfig.register_subclass("triman_scripted")
@dataclass
class TriManScriptedConfig(TeleoperatorConfig):
    """`--teleop.type=triman_scripted`: a smooth scripted motion of all three arms, for trying `triman_piper`
    (e.g. with `--robot.backend=sim`) without leader arms. Angles in degrees, openings in millimetres. The base
    pose is the rest pose lifted off its stops (J2 and J3 30 deg in), so that no joint sways into a limit. It holds
    the sway's start pose until the arms of the `triman_piper` in its process are engaged."""

    amplitude_deg: float = 15.0
    period_s: float = 4.0
    gripper_range_mm: tuple[float, float] = (5.0, 40.0)
    base_pose: dict[str, float] = field(
        default_factory=lambda: {**REST_POSE, "joint_2.pos": 30.0, "joint_3.pos": -30.0}
    )

"""Configuration of one AgileX Piper arm (a part of `triman_piper`)."""

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig

from .limits import configured_limits, rest_pose, rest_pose_problems


@dataclass
class PiperArmConfig:
    """One Piper on its own CAN interface. Units: degrees for joints, millimetres for the gripper opening."""

    can_interface: str = "can0"
    # Cameras carried by this arm, e.g. {"wrist": OpenCVCameraConfig(...)}; keys get the arm's prefix
    # (`left_wrist`). With the sim backend an arm without cameras gets a synthetic `wrist` camera.
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    # Tighter limits than the Piper's own, per feature: {"joint_1.pos": [-90, 90], "gripper.pos": [0, 50]}.
    limits: dict[str, list[float]] = field(default_factory=dict)
    # Where `disconnect_mode=rest` takes the arm before disabling it (deg / mm), per feature, merged over the
    # default (every joint 0, gripper 0 mm): J2 and J3 must stay on their mechanical stops (0), since a disabled
    # Piper anywhere else falls, e.g. {"joint_1.pos": 30} for an arm that should not sweep J1 to 0.
    rest_pose: dict[str, float] = field(default_factory=dict)

    def __post_init__(self):
        self.rest_pose = rest_pose(self.rest_pose)

    def problems(self, flag: str) -> list[str]:
        """Every problem of this arm's limits and rest pose, each naming `flag` (`--robot.left_arm`) and the fix."""
        limits, problems = configured_limits(self.limits)
        problems += rest_pose_problems(self.rest_pose, limits)
        return [f"{flag}.{problem}" for problem in problems]

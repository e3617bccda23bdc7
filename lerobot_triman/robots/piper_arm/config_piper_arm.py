"""Configuration of one AgileX Piper arm (a part of `triman_piper`)."""

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig

from lerobot_triman.piper_spec import REST_POSE


@dataclass
class PiperArmConfig:
    """One Piper on its own CAN interface. Units: degrees for joints, millimetres for the gripper opening."""

    can_interface: str = "can0"
    # Cameras carried by this arm, e.g. {"wrist": OpenCVCameraConfig(...)}; keys get the arm's prefix
    # (`left_wrist`). With the sim backend an arm without cameras gets a synthetic `wrist` camera.
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    # Tighter limits than the Piper's own, per feature: {"joint_1.pos": [-90, 90], "gripper.pos": [0, 50]}.
    limits: dict[str, list[float]] = field(default_factory=dict)
    # Where `disconnect_mode=rest` takes the arm before disabling it (deg / mm), per feature: a pose resting on the
    # mechanical stops (J2 = 0, J3 = 0), since a disabled Piper anywhere else falls.
    rest_pose: dict[str, float] = field(default_factory=lambda: dict(REST_POSE))

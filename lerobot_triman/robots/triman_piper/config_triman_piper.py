"""Configuration of `triman_piper`: three AgileX Piper arms, L (`left_`), R (`right_`) and the auxiliary O (`aux_`)."""

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots.config import RobotConfig

from lerobot_triman.errors import FixableError
from lerobot_triman.sim.tasks import TASK_WORLDS

from ..piper_arm.config_piper_arm import PiperArmConfig

BACKENDS = ("piper", "sim")
SIM_TASKS = tuple(TASK_WORLDS)
DISCONNECT_MODES = ("hold", "rest")


class TriManPiperConfigError(FixableError, ValueError):
    """A `triman_piper` configuration that cannot be used; the message lists every problem with its fix."""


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
    speed_percent: int = 60  # of the Piper's maximum joint speed, once an arm is engaged
    # First motion: after connect and after any pause in commands longer than `command_pause_s`, each arm moves
    # toward its command at no more than these speeds until the command is within the tolerance of its present
    # pose (then it is engaged and follows normally). Going to rest uses the same speeds.
    approach_speed_deg_s: float = 20.0
    approach_speed_mm_s: float = 20.0
    engage_tolerance_deg: float = 2.0
    engage_tolerance_mm: float = 2.0
    command_pause_s: float = 0.5
    # Largest |goal - present| one command may ask for: deg for joints, mm for the gripper. None: no cap.
    max_relative_target: float | None = 8.0
    feedback_timeout_s: float = 0.1  # joint, gripper or status frames older than this stop the arm (200 Hz)
    driver_timeout_s: float = 0.2  # joint driver frames (0x261-0x266, 40 Hz) older than this stop the arm
    enable_timeout_s: float = 3.0
    rest_timeout_s: float = 20.0  # `disconnect_mode=rest`: longest wait for the rest pose
    gripper_effort: int = 1000  # 0.001 N·m, 0..5000
    disconnect_mode: str = "hold"  # "hold": stop commanding, motors stay enabled; "rest": go to rest pose, disable
    # Sim backend only: the arms' boot pose (J1..J6 deg, gripper mm; default far from the rest pose, enabled, as
    # a previous session's `hold` leaves them) and a .npz file where the simulator saves its own trajectory.
    sim_boot_pose: list[float] | None = None
    sim_trace: str | None = None
    # Sim backend only: a task world the arms work in (one of `sim.choices.TASKS`; see `sim.tasks`): the
    # wrist cameras show its parts, and the arms boot at its home pose unless `sim_boot_pose` says otherwise.
    sim_task: str | None = None

    def __post_init__(self):
        super().__post_init__()
        if problems := self.problems():
            raise TriManPiperConfigError("triman_piper: " + "; ".join(problems))

    def problems(self) -> list[str]:
        """Every problem of the configuration, each naming the option and how to fix it."""
        problems = []
        if self.backend not in BACKENDS:
            problems.append(f"--robot.backend must be one of {BACKENDS}, got '{self.backend}'")
        if self.disconnect_mode not in DISCONNECT_MODES:
            problems.append(f"--robot.disconnect_mode must be one of {DISCONNECT_MODES}, got '{self.disconnect_mode}'")
        if not 1 <= self.speed_percent <= 100:
            problems.append(f"--robot.speed_percent must be within 1..100, got {self.speed_percent}")
        positive = ("approach_speed_deg_s", "approach_speed_mm_s", "engage_tolerance_deg", "engage_tolerance_mm")
        for name in (*positive, "feedback_timeout_s", "driver_timeout_s", "enable_timeout_s", "rest_timeout_s"):
            if not getattr(self, name) > 0:
                problems.append(f"--robot.{name} must be positive, got {getattr(self, name)}")
        if not (isinstance(self.gripper_effort, int) and 0 <= self.gripper_effort <= 5000):
            problems.append(
                f"--robot.gripper_effort must be an integer within 0..5000 (0.001 N·m, piper_sdk's range), got "
                f"{self.gripper_effort!r}"
            )
        if self.sim_boot_pose is not None and len(self.sim_boot_pose) != 7:
            problems.append("--robot.sim_boot_pose needs 7 values: J1..J6 in degrees and the gripper opening in mm")
        if self.sim_task is not None and self.sim_task not in SIM_TASKS:
            problems.append(f"--robot.sim_task must be one of {', '.join(SIM_TASKS)} (or None), got '{self.sim_task}'")
        if self.max_relative_target is not None and self.max_relative_target <= 0:
            problems.append("--robot.max_relative_target must be positive (or None)")
        for prefix, arm in self.arms.items():
            problems += arm.problems(f"--robot.{prefix}_arm")
        return problems

    @property
    def arms(self) -> dict[str, PiperArmConfig]:
        """Arm configs by feature prefix."""
        return {"left": self.left_arm, "right": self.right_arm, "aux": self.aux_arm}

from dataclasses import dataclass, field

from lerobot.teleoperators.config import TeleoperatorConfig

from lerobot_triman.piper_spec import REST_POSE

LEADERS = ("piper", "sim", "scripted")
KEYBOARDS = ("auto", "pynput", "evdev", "none")


@TeleoperatorConfig.register_subclass("triman_pairwise")
@dataclass
class TriManPairwiseConfig(TeleoperatorConfig):
    """`--teleop.type=triman_pairwise`: one operator, two leaders (A: left hand, B: right hand), three followers.

    Modes map the two leaders onto an arm pair; the third arm holds. Angles in degrees, openings in millimetres."""

    # "piper": two Piper leaders in teaching mode over socketcan; "sim": two simulated Piper leaders (tests);
    # "scripted": the scripted operator performing `script` (for the simulator).
    leader: str = "piper"
    leader_a_can_interface: str = "can_leader_a"
    leader_b_can_interface: str = "can_leader_b"
    leader_timeout_s: float = 0.2  # a leader silent for longer stops teleoperation with an error
    script: str = "lid_eraser"  # lid_eraser, bag_tape or tray_wipe
    seed: int = 0  # the scripted operator's timing noise
    fps: int = 50  # ticks per second of the record loop (the scripted operator's clock)
    mode: str = "LR"  # the pair engaged at start
    # mode -> [arm driven by A, arm driven by B]
    mapping: dict[str, list[str]] = field(
        default_factory=lambda: {"LR": ["L", "R"], "LO": ["L", "O"], "RO": ["O", "R"]}
    )
    keys: dict[str, str] = field(default_factory=lambda: {"1": "LR", "2": "LO", "3": "RO"})
    keyboard: str = "auto"  # pynput where a display exists, else evdev, else none (programmatic switching only)
    engage: str = "gate"  # "gate": wait until the leader matches the held arm; "offset": relative mapping
    tolerance_deg: float = 5.0
    tolerance_mm: float = 10.0
    max_step_deg: float = 2.0  # slew limit per tick
    max_step_mm: float = 3.0
    # Each follower's command until it is first engaged (or until `send_feedback` reports the real pose).
    initial_pose: dict[str, float] = field(default_factory=lambda: dict(REST_POSE))

    def __post_init__(self):
        if self.leader not in LEADERS:
            raise ValueError(f"leader must be one of {LEADERS}, got '{self.leader}'")
        if self.keyboard not in KEYBOARDS:
            raise ValueError(f"keyboard must be one of {KEYBOARDS}, got '{self.keyboard}'")

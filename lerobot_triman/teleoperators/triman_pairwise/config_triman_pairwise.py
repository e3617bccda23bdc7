import math
from dataclasses import dataclass, field

from lerobot.teleoperators.config import TeleoperatorConfig

from lerobot_triman.piper_spec import FEATURES, GRIPPER

from .keys import KEY_NAMES
from .scripted import STYLES
from .switching import MODES, EngageLimits

LEADERS = ("piper", "sim", "scripted")
KEYBOARDS = ("auto", "pynput", "evdev", "none")
KEY_ACTIONS = (*MODES, "hold", "resume")
ENGAGES = ("gate", "offset")


@TeleoperatorConfig.register_subclass("triman_pairwise")
@dataclass
class TriManPairwiseConfig(TeleoperatorConfig):
    """`--teleop.type=triman_pairwise`: one operator, two leaders (A: left hand, B: right hand), three followers.

    Modes map the two leaders onto an arm pair; the third arm holds. Angles in degrees, openings in millimetres."""

    # "piper": two Piper leaders (MasterSlaveConfig(0xFA) and a power cycle) over socketcan; "sim": two simulated
    # Piper leaders (tests); "scripted": the scripted operator performing `script` (for the simulator).
    leader: str = "piper"
    leader_a_can_interface: str = "can_leader_a"
    leader_b_can_interface: str = "can_leader_b"
    leader_timeout_s: float = 0.2  # a leader whose joint or gripper frames are older stops teleoperation
    # A leader's gripper opening [closed, open] (mm) maps linearly onto the follower's, clipped to the latter.
    leader_gripper_range_mm: list[float] = field(default_factory=lambda: [0.0, 70.0])
    follower_gripper_range_mm: list[float] = field(default_factory=lambda: [0.0, 70.0])
    script: str = "lid_eraser"  # a task of `task_scripts.TASKS` (its own script, not the paper staging)
    seed: int = 0  # the scripted operator's timing noise
    style: str = "kind"  # how the scripted operator works the leaders: kind, hands, person or paper (scripted.py)
    fps: int = 50  # ticks per second of the record loop (the scripted operator's clock)
    mode: str = "LR"  # the pair engaged at start
    # mode -> [arm driven by A, arm driven by B]; the arms of each mode in either order
    mapping: dict[str, list[str]] = field(
        default_factory=lambda: {"LR": ["L", "R"], "LO": ["L", "O"], "RO": ["O", "R"]}
    )
    # key -> LR, LO, RO, hold (every arm holds where it is) or resume (the current pair re-engages through the
    # gate). A key is one character (letters match either case) or one of: space, enter, tab, esc, up, down,
    # left, right, home, end, f1 ... f12. Every mode needs a key; hold and resume are optional.
    keys: dict[str, str] = field(default_factory=lambda: {"1": "LR", "2": "LO", "3": "RO", "h": "hold", "r": "resume"})
    # pynput where a display exists, else evdev; "none": no mode keys (switch with TriManPairwise.set_mode()).
    # With piper leaders, connect fails when no backend works (set "none" to run without keys).
    keyboard: str = "auto"
    engage: str = "gate"  # "gate": wait until the leader matches the held arm; "offset": relative mapping
    tolerance_deg: float = 5.0
    tolerance_mm: float = 10.0
    max_step_deg: float = 2.0  # slew limit per tick
    max_step_mm: float = 3.0
    # Only a fallback: every arm's held pose before it is first engaged is the present pose of the triman_piper
    # connected in this process, else the followers' pose from `send_feedback`, else this (every feature, deg /
    # mm, one pose for all three arms); with none of them the first action is refused, never made up.
    initial_pose: dict[str, float] | None = None

    def __post_init__(self):
        _one_of("leader", self.leader, LEADERS)
        _one_of("keyboard", self.keyboard, KEYBOARDS)
        _one_of("engage", self.engage, ENGAGES)
        _one_of("mode", self.mode, MODES)
        _one_of("style", self.style, tuple(STYLES))
        self.keys = _check_keys(self.keys)
        _check_mapping(self.mapping)
        for name in ("leader_timeout_s", "tolerance_deg", "tolerance_mm", "max_step_deg", "max_step_mm", "fps"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"--teleop.{name} must be a positive number, got {value!r}")
        for name in ("leader_gripper_range_mm", "follower_gripper_range_mm"):
            _check_range(name, getattr(self, name))
        if self.initial_pose is not None and sorted(self.initial_pose) != sorted(FEATURES):
            raise ValueError(
                f"--teleop.initial_pose needs every feature, {', '.join(FEATURES)}; got {sorted(self.initial_pose)}"
            )

    def engage_limits(self) -> EngageLimits:
        """The engagement gate's tolerances and the slew limit per tick, per feature."""
        return EngageLimits(
            tolerance={k: self.tolerance_mm if k == GRIPPER else self.tolerance_deg for k in FEATURES},
            max_step={k: self.max_step_mm if k == GRIPPER else self.max_step_deg for k in FEATURES},
        )


def _one_of(name: str, value, allowed: tuple) -> None:
    if value not in allowed:
        raise ValueError(f"--teleop.{name} must be one of {', '.join(allowed)}; got {value!r}")


def _check_keys(keys: dict) -> dict[str, str]:
    """The key map with keys normalised (letters lower case); every problem names the entry and the fix."""
    normalised: dict[str, str] = {}
    for key, action in keys.items():
        key = str(key)
        name = key.lower()
        if len(name) != 1 and name not in KEY_NAMES:
            raise ValueError(
                f"--teleop.keys: {key!r} is not a key: use one character (e.g. '1', 'h') or one of "
                f"{', '.join(KEY_NAMES)}"
            )
        if action not in KEY_ACTIONS:
            raise ValueError(f"--teleop.keys: {key!r} maps to {action!r}; use one of {', '.join(KEY_ACTIONS)}")
        if name in normalised:
            raise ValueError(
                f"--teleop.keys: {key!r} collides with another entry for the same key "
                f"({normalised[name]!r} and {action!r}; letters match either case): keep one"
            )
        normalised[name] = action
    missing = [mode for mode in MODES if mode not in normalised.values()]
    if missing:
        raise ValueError(
            f"--teleop.keys gives no key for {', '.join(missing)}: every mode needs one (the map replaces the "
            "default as a whole), e.g. --teleop.keys='{1: LR, 2: LO, 3: RO, h: hold, r: resume}'"
        )
    return normalised


def _check_mapping(mapping: dict) -> None:
    for mode in mapping:
        if mode not in MODES:
            raise ValueError(f"--teleop.mapping: unknown mode {mode!r}; the modes are {', '.join(MODES)}")
    for mode in MODES:
        arms = mapping.get(mode)
        if arms is None:
            raise ValueError(f"--teleop.mapping gives no arms for {mode}: add e.g. {mode}: [{mode[0]}, {mode[1]}]")
        if sorted(arms) != sorted(mode):
            raise ValueError(
                f"--teleop.mapping: {mode} -> {list(arms)} must be the two arms {mode[0]} and {mode[1]} in either "
                f"order (the arm leader A drives first), e.g. [{mode[0]}, {mode[1]}] or [{mode[1]}, {mode[0]}]"
            )


def _check_range(name: str, bounds) -> None:
    if not (
        len(bounds) == 2
        and all(isinstance(v, int | float) and math.isfinite(v) for v in bounds)
        and 0 <= bounds[0] < bounds[1]
    ):
        raise ValueError(f"--teleop.{name} must be [closed, open] in mm with 0 <= closed < open; got {bounds!r}")

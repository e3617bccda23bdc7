"""`triman_pairwise`: two leader channels driving three followers through pairwise mode switching.

Every tick it emits a command for all three follower arms (`left_`, `right_`, `aux_` features), so stock
`lerobot-record` works with it; the unselected arm repeats its last command.
"""

import logging
from functools import cached_property

from lerobot.teleoperators.teleoperator import Teleoperator

from lerobot_triman.errors import FixableError
from lerobot_triman.piper_spec import FEATURES, REST_POSE
from lerobot_triman.teleoperators import followers

from .config_triman_pairwise import TriManPairwiseConfig
from .keys import NoKeyboardError, start_key_listener
from .leaders import PiperLeader
from .scripted import STYLES, ScriptedOperator
from .status import StatusReporter
from .switching import MODE_INDEX, PairwiseSwitch

logger = logging.getLogger(__name__)


PREFIX = {"L": "left", "R": "right", "O": "aux"}
ACTIVE: list["TriManPairwise"] = []  # connected instances, for `lerobot-triman-record`'s mode trace
KEYBOARD_FIX = (
    "Run in a desktop session (pynput needs a display); on a headless Linux box `pip install evdev` and add this "
    "user to the 'input' group (sudo usermod -aG input $USER, then log in again); or pass --teleop.keyboard=none "
    "to run without mode keys (switch with TriManPairwise.set_mode() in code)."
)


class NoModeKeysError(FixableError, ConnectionError):
    """The piper leaders need the mode keys, and no keyboard backend could start."""


class NoStartPoseError(FixableError, RuntimeError):
    """Nothing says where the followers stand, so no first command can be given."""


class TriManPairwise(Teleoperator):
    config_class = TriManPairwiseConfig
    name = "triman_pairwise"

    def __init__(self, config: TriManPairwiseConfig):
        super().__init__(config)
        self.config = config
        self.mapping = {mode: tuple(arms) for mode, arms in config.mapping.items()}
        self.limits = config.engage_limits()
        self.switch = PairwiseSwitch(
            {arm: dict(config.initial_pose or REST_POSE) for arm in PREFIX},  # replaced by `_start_pose`
            self.limits,
            mapping=self.mapping,
            mode=config.mode,
            engage=config.engage,
        )
        self.operator = (
            ScriptedOperator(
                config.script, config.fps, mapping=self.mapping, seed=config.seed, style=STYLES[config.style]
            )
            if config.leader == "scripted"
            else None
        )
        self.status = StatusReporter()
        self.sim_leaders = None
        self.leaders = {}
        self._stop_keys = None
        self._connected = False
        self._started = False  # the held poses are set at the first get_action
        self._feedback: dict[str, float] | None = None

    @cached_property
    def action_features(self) -> dict[str, type]:
        return {f"{prefix}_{key}": float for prefix in PREFIX.values() for key in FEATURES}

    @cached_property
    def feedback_features(self) -> dict[str, type]:
        return dict(self.action_features)  # the followers' present pose, to start holding where they are

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def connect(self, calibrate: bool = True) -> None:
        if self.operator is None:
            self._stop_keys = self._start_keys()
        try:
            if self.config.leader in ("piper", "sim"):
                self._connect_leaders()
        except BaseException:
            self._release()
            raise
        self._connected = True
        ACTIVE.append(self)

    def _start_keys(self):
        try:
            return start_key_listener(self.config.keyboard, self._on_key)
        except NoKeyboardError as exc:
            if self.config.leader == "piper":
                raise NoModeKeysError(
                    f"triman_pairwise: no keyboard for the mode keys ({exc}). {KEYBOARD_FIX}"
                ) from exc
            logger.warning("triman_pairwise: no keyboard for the mode keys (%s); use TriManPairwise.set_mode()", exc)
            return None

    def _connect_leaders(self) -> None:
        bustype = "socketcan"
        channels = {"A": self.config.leader_a_can_interface, "B": self.config.leader_b_can_interface}
        if self.config.leader == "sim":
            from lerobot_triman.sim.world import SimWorld

            self.sim_leaders = SimWorld(("A", "B"), teaching=("A", "B")).start()
            channels, bustype = {c: self.sim_leaders.channel(c) for c in "AB"}, self.sim_leaders.bustype
        for c, channel in channels.items():
            leader = PiperLeader(
                c,
                channel,
                bustype=bustype,
                timeout_s=self.config.leader_timeout_s,
                gripper_range_mm=tuple(self.config.leader_gripper_range_mm),
                follower_gripper_range_mm=tuple(self.config.follower_gripper_range_mm),
            )
            leader.connect()
            self.leaders[c] = leader

    def _on_key(self, key: str) -> None:
        action = self.config.keys.get(key.lower())
        if action == "hold":
            self.hold()
        elif action == "resume":
            self.resume()
        elif action is not None:
            self.set_mode(action)

    def set_mode(self, mode: str) -> None:
        """Switch the engaged pair (LR, LO or RO) from the next tick on (while on hold: the pair resume engages)."""
        self.switch.request(mode)
        logger.info("triman_pairwise: mode %s requested", mode)

    def hold(self) -> None:
        """From the next tick, all three arms hold where they are; nothing follows until `resume()`."""
        self.switch.hold()
        logger.info("triman_pairwise: hold requested: every arm holds where it is until resume")

    def resume(self) -> None:
        """End a hold: the current pair re-engages through the gate (or offset) from the next tick, so no jump."""
        self.switch.resume()
        logger.info("triman_pairwise: resume requested")

    @property
    def mode(self) -> str | None:
        """The pair in use at the last tick."""
        return self.switch.mode

    @property
    def mode_index(self) -> int:
        return MODE_INDEX[self.switch.mode or self.config.mode]

    def send_feedback(self, feedback: dict[str, float]) -> None:
        """The followers' present pose. Before the first tick it is the held poses' source unless a triman_piper
        is connected in this process (its present pose wins); later it is ignored (a held arm repeats its last
        command)."""
        if not self._started:
            self._feedback = {k: float(feedback[k]) for k in self.action_features}

    def _start_pose(self) -> None:
        """Set the held poses to the followers' present pose, from the best source there is."""
        robot = followers.follower_robot()
        if robot is not None:
            pose, source = robot.present_pose(), "the present pose of the triman_piper connected in this process"
        elif self._feedback is not None:
            pose, source = self._feedback, "the followers' pose given by send_feedback"
        elif self.config.initial_pose is not None:
            pose = {f"{p}_{k}": v for p in PREFIX.values() for k, v in self.config.initial_pose.items()}
            source = "--teleop.initial_pose (no triman_piper connected in this process, no feedback)"
        else:
            raise NoStartPoseError(
                "triman_pairwise: where the followers stand is unknown (no triman_piper is connected in this process "
                "and the robot gave no feedback), so the held arms would be commanded to a made-up pose. Fix: drive "
                "the robot from the same command (stock lerobot-record and lerobot-teleoperate with "
                "--robot.type=triman_piper do), or give the followers' present pose, every feature: "
                "--teleop.initial_pose='{joint_1.pos: 0, ..., gripper.pos: 0}'"
            )
        self.switch.set_held({arm: {k: float(pose[f"{p}_{k}"]) for k in FEATURES} for arm, p in PREFIX.items()})
        logger.info("triman_pairwise: the arms start holding %s", source)
        self._started = True

    def get_action(self) -> dict[str, float]:
        if not self._started:
            self._start_pose()
        if self.operator is not None:
            engaged = not self.operator.waiting or followers.followers_engaged()
            mode, poses = self.operator.step(self.switch.held(), engaged)
            self.switch.request(mode)
        else:
            poses = {c: leader.read() for c, leader in self.leaders.items()}
        commands = self.switch.step(poses)
        self.status.update(self.switch.mode, self.switch.on_hold, self.switch.arms)
        return {f"{PREFIX[arm]}_{k}": v for arm, pose in commands.items() for k, v in pose.items()}

    def begin_episode(self, tick: int = 0) -> None:
        """Restart the scripted operator's task for a new episode (no-op for human leaders)."""
        if self.operator is not None:
            self.operator.begin_episode(tick)

    @property
    def script_over(self) -> bool:
        """With the scripted leader, whether this episode's script has run and the arms have settled."""
        return self.operator is not None and self.operator.over

    def episode_annotation(self, episode_index: int) -> dict | None:
        """The scripted operator's ground-truth sidecar line for the episode just recorded, else None."""
        return None if self.operator is None else self.operator.annotation(episode_index)

    def _release(self) -> None:
        if self._stop_keys is not None:
            self._stop_keys()
            self._stop_keys = None
        for leader in self.leaders.values():
            leader.disconnect()
        self.leaders = {}
        if self.sim_leaders is not None:
            self.sim_leaders.stop()
            self.sim_leaders = None

    def disconnect(self) -> None:
        self.status.close()
        self._release()
        self._connected = False
        if self in ACTIVE:
            ACTIVE.remove(self)

"""`triman_pairwise`: two leader channels driving three followers through pairwise mode switching.

Every tick it emits a command for all three follower arms (`left_`, `right_`, `aux_` features), so stock
`lerobot-record` works with it; the unselected arm repeats its last command.
"""

import logging
import time
from functools import cached_property

from lerobot.teleoperators.teleoperator import Teleoperator

from lerobot_triman.piper_spec import FEATURES, GRIPPER

from .config_triman_pairwise import TriManPairwiseConfig
from .keys import start_key_listener
from .leaders import PiperLeader
from .scripted import ScriptedOperator
from .switching import MODE_INDEX, EngageLimits, PairwiseSwitch

logger = logging.getLogger(__name__)

PREFIX = {"L": "left", "R": "right", "O": "aux"}
ACTIVE: list["TriManPairwise"] = []  # connected instances, for `lerobot-triman-record`'s mode trace


class TriManPairwise(Teleoperator):
    config_class = TriManPairwiseConfig
    name = "triman_pairwise"

    def __init__(self, config: TriManPairwiseConfig):
        super().__init__(config)
        self.config = config
        self.mapping = {mode: tuple(arms) for mode, arms in config.mapping.items()}
        self.limits = EngageLimits(
            tolerance={k: config.tolerance_mm if k == GRIPPER else config.tolerance_deg for k in FEATURES},
            max_step={k: config.max_step_mm if k == GRIPPER else config.max_step_deg for k in FEATURES},
        )
        self.switch = self._new_switch({arm: dict(config.initial_pose) for arm in PREFIX})
        self.operator = (
            ScriptedOperator(config.script, config.fps, mapping=self.mapping, seed=config.seed)
            if config.leader == "scripted"
            else None
        )
        self.sim_leaders = None
        self.leaders = {}
        self._stop_keys = None
        self._connected = False
        self._last_report = 0.0

    def _new_switch(self, poses: dict[str, dict[str, float]]) -> PairwiseSwitch:
        return PairwiseSwitch(
            poses, self.limits, mapping=self.mapping, mode=self.config.mode, engage=self.config.engage
        )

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
        if self.config.leader in ("piper", "sim"):
            bustype = "socketcan"
            channels = {"A": self.config.leader_a_can_interface, "B": self.config.leader_b_can_interface}
            if self.config.leader == "sim":
                from lerobot_triman.sim.world import SimWorld

                self.sim_leaders = SimWorld(("A", "B")).start()
                for sim in self.sim_leaders.arms.values():
                    sim.set_teaching_mode(True)
                channels, bustype = {c: self.sim_leaders.channel(c) for c in "AB"}, "virtual"
            self.leaders = {
                c: PiperLeader(c, ch, bustype=bustype, timeout_s=self.config.leader_timeout_s)
                for c, ch in channels.items()
            }
            for leader in self.leaders.values():
                leader.connect()
        if self.operator is None:
            self._stop_keys = start_key_listener(self.config.keyboard, self._on_key)
        self._connected = True
        ACTIVE.append(self)

    def _on_key(self, char: str) -> None:
        if mode := self.config.keys.get(char):
            self.set_mode(mode)

    def set_mode(self, mode: str) -> None:
        """Switch the engaged pair (LR, LO or RO) from the next tick on."""
        self.switch.request(mode)
        logger.info("triman_pairwise: mode %s requested", mode)

    @property
    def mode(self) -> str | None:
        """The pair in use at the last tick."""
        return self.switch.mode

    @property
    def mode_index(self) -> int:
        return MODE_INDEX[self.switch.mode or self.config.mode]

    def send_feedback(self, feedback: dict[str, float]) -> None:
        """The followers' present pose. Before the first command it becomes every arm's held pose, so nothing
        moves on the first tick; later it is ignored (a held arm repeats its last command)."""
        if self.switch.mode is None:
            self.switch = self._new_switch(
                {arm: {k: float(feedback[f"{p}_{k}"]) for k in FEATURES} for arm, p in PREFIX.items()}
            )

    def get_action(self) -> dict[str, float]:
        if self.operator is not None:
            mode, poses = self.operator.step()
            self.switch.request(mode)
        else:
            poses = {c: leader.read() for c, leader in self.leaders.items()}
        commands = self.switch.step(poses)
        self._report_waiting()
        return {f"{PREFIX[arm]}_{k}": v for arm, pose in commands.items() for k, v in pose.items()}

    def _report_waiting(self) -> None:
        waiting = self.switch.waiting()
        if waiting and time.monotonic() - self._last_report > 1.0:
            self._last_report = time.monotonic()
            for arm, off in waiting.items():
                joints = ", ".join(f"{k} {v:+.1f}" for k, v in off.items())
                logger.warning("arm %s waits for its leader to match its held pose: %s", PREFIX[arm], joints)

    def begin_episode(self, tick: int = 0) -> None:
        """Restart the scripted operator's task for a new episode (no-op for human leaders)."""
        if self.operator is not None:
            self.operator.begin_episode(tick)

    def episode_annotation(self, episode_index: int) -> dict | None:
        """The scripted operator's ground-truth sidecar line for the episode just recorded, else None."""
        return None if self.operator is None else self.operator.annotation(episode_index)

    def disconnect(self) -> None:
        if self._stop_keys is not None:
            self._stop_keys()
        for leader in self.leaders.values():
            leader.disconnect()
        if self.sim_leaders is not None:
            self.sim_leaders.stop()
        self._connected = False
        if self in ACTIVE:
            ACTIVE.remove(self)

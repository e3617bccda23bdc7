"""Pairwise mode switching (paper, Sec. III-B) as plain logic: two leader channels, three follower arms.

At each moment the operator's two channels, A (left hand) and B (right hand), drive one arm pair of
{LR, LO, RO}; the third arm holds its last command. Changing the pair is a discrete switch. An arm that becomes
engaged never jumps to its leader:
- `gate` (default): it keeps holding until its leader comes within a tolerance of the held pose (the operator is
  told which joints are off and by how much), then follows, each step capped at a slew limit;
- `offset`: it follows at once, relative to where the leader was at the switch, again slew-limited.
A hold stops all three arms where they are until resume, which re-engages the current pair the same way.
Poses are dicts of per-arm features (`joint_1.pos` ... in degrees, `gripper.pos` in millimetres).
"""

import threading
from dataclasses import dataclass, field

MODES = ("LR", "LO", "RO")
MODE_INDEX = {mode: i for i, mode in enumerate(MODES)}  # the `teleop.mode` values: 0 = LR, 1 = LO, 2 = RO
MODE_FEATURE = "teleop.mode"  # the dataset feature of the active pair per frame (outside `observation.`/`action`)
MODE_SPEC = {"dtype": "int64", "shape": (1,), "names": None}
DEFAULT_MAPPING = {"LR": ("L", "R"), "LO": ("L", "O"), "RO": ("O", "R")}  # mode -> (arm of A, arm of B)


@dataclass
class EngageLimits:
    tolerance: dict[str, float]  # |leader - held| allowed to engage, per feature
    max_step: dict[str, float]  # largest change of one arm's command per tick, per feature


@dataclass
class ArmChannel:
    """One follower arm's command state."""

    held: dict[str, float]
    leader: str | None = None  # "A", "B" or None (holding)
    following: bool = False
    offset: dict[str, float] = field(default_factory=dict)
    waiting_for: dict[str, float] = field(default_factory=dict)  # feature -> how far off, while gated


class PairwiseSwitch:
    """Turns the two leader poses into commands for all three arms, tick by tick. `request`, `hold` and `resume`
    take effect at the next `step` and are safe to call from another thread (a key listener)."""

    def __init__(
        self,
        initial: dict[str, dict[str, float]],
        limits: EngageLimits,
        *,
        mapping: dict[str, tuple[str, str]] | None = None,
        mode: str = "LR",
        engage: str = "gate",
    ):
        self.mapping = dict(mapping or DEFAULT_MAPPING)
        if set(self.mapping) != set(MODES) or any(a == b for a, b in self.mapping.values()):
            raise ValueError(f"mapping must give two different arms for each of {MODES}")
        if engage not in ("gate", "offset"):
            raise ValueError("engage must be 'gate' or 'offset'")
        self.limits, self.engage = limits, engage
        self.arms = {arm: ArmChannel(dict(pose)) for arm, pose in initial.items()}
        self.mode: str | None = None  # the pair in use at the last tick (kept while on hold)
        self.on_hold = False  # True: every arm holds, nothing follows until `resume`
        self._lock = threading.Lock()
        self._pending = (mode, False)  # (mode, hold) for the next tick

    def request(self, mode: str) -> None:
        """Switch to `mode` at the next tick (while on hold: the pair that engages on resume)."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        with self._lock:
            self._pending = (mode, self._pending[1])

    def hold(self) -> None:
        """From the next tick, all three arms hold their last command until `resume`."""
        with self._lock:
            self._pending = (self._pending[0], True)

    def resume(self) -> None:
        """End a hold: the current pair re-engages at the next tick, through the gate (or offset), so no jump."""
        with self._lock:
            self._pending = (self._pending[0], False)

    def set_held(self, poses: dict[str, dict[str, float]]) -> None:
        """Replace every arm's held pose (e.g. with the followers' present pose); only before the first tick."""
        if self.mode is not None:
            raise RuntimeError("the held poses can only be replaced before the first tick")
        self.arms = {arm: ArmChannel(dict(pose)) for arm, pose in poses.items()}

    def held(self) -> dict[str, dict[str, float]]:
        """Every arm's current command (the last tick's output)."""
        return {arm: dict(channel.held) for arm, channel in self.arms.items()}

    def _switch(self, mode: str, hold: bool, leaders: dict[str, dict[str, float]]) -> None:
        engaged = {} if hold else dict(zip(("A", "B"), self.mapping[mode], strict=True))  # channel -> arm
        for arm, channel in self.arms.items():
            leader = next((c for c, a in engaged.items() if a == arm), None)
            if leader == channel.leader:
                continue
            channel.leader, channel.waiting_for = leader, {}
            channel.following = leader is not None and self.engage == "offset"
            channel.offset = (
                {k: channel.held[k] - leaders[leader][k] for k in channel.held} if channel.following else {}
            )
        self.mode, self.on_hold = mode, hold

    def step(self, leaders: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
        """One tick: the leaders' poses (channel -> pose) in, every arm's command out."""
        with self._lock:
            mode, hold = self._pending
        if (mode, hold) != (self.mode, self.on_hold):
            self._switch(mode, hold, leaders)
        for channel in self.arms.values():
            if channel.leader is None:
                continue
            target = {k: leaders[channel.leader][k] + channel.offset.get(k, 0.0) for k in channel.held}
            if not channel.following:
                off = {
                    k: target[k] - channel.held[k]
                    for k in channel.held
                    if abs(target[k] - channel.held[k]) > self.limits.tolerance[k]
                }
                channel.waiting_for = off
                if off:
                    continue
                channel.following = True
            step = self.limits.max_step
            channel.held = {
                k: channel.held[k] + min(max(target[k] - channel.held[k], -step[k]), step[k]) for k in target
            }
        return self.held()

    def waiting(self) -> dict[str, dict[str, float]]:
        """Engaged arms still gated: arm -> {feature: leader minus held}, for telling the operator."""
        return {arm: dict(c.waiting_for) for arm, c in self.arms.items() if c.leader and not c.following}

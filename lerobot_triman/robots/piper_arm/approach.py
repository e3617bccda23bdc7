"""First motion, as plain logic: after connect or a pause, an arm creeps toward its command, then follows.

Until it is engaged, the command sent to the arm moves from the arm's present pose toward the requested target
at the approach speed (deg/s for joints, mm/s for the gripper), by wall-clock time between commands, at most
`MAX_STEP_S` worth per command (a stalled loop never makes a step bigger). The arm is engaged once the target is
within the tolerance of its present pose; from then on the target is sent as it is. The same ramp, without ever
engaging, takes an arm to rest. `cap_steps` is the second layer on every command: no feature more than
`max_relative_target` from where the arm is. Poses are dicts of `joint_1.pos` ... (deg) and `gripper.pos` (mm).
"""

from dataclasses import dataclass

from lerobot_triman.piper_spec import FEATURES, GRIPPER

MAX_STEP_S = 0.04


@dataclass(frozen=True)
class ApproachSettings:
    speed_deg_s: float = 20.0
    speed_mm_s: float = 20.0
    tolerance_deg: float = 2.0
    tolerance_mm: float = 2.0
    pause_s: float = 0.5  # a gap between commands longer than this starts a new approach

    def speed(self, key: str) -> float:
        return self.speed_mm_s if key == GRIPPER else self.speed_deg_s

    def tolerance(self, key: str) -> float:
        return self.tolerance_mm if key == GRIPPER else self.tolerance_deg


def cap_steps(goal: dict[str, float], present: dict[str, float], cap: float) -> dict[str, float]:
    """`goal` with every feature at most `cap` (deg, mm) from `present`."""
    return {k: min(max(v, present[k] - cap), present[k] + cap) for k, v in goal.items()}


def worst_offset(target: dict[str, float], present: dict[str, float], settings: ApproachSettings):
    """(feature, target - present) with the largest error relative to its tolerance."""
    key = max(FEATURES, key=lambda k: abs(target[k] - present[k]) / settings.tolerance(k))
    return key, target[key] - present[key]


class Approach:
    """The first-motion state of one arm."""

    def __init__(self, settings: ApproachSettings):
        self.settings = settings
        self.engaged = False
        self._ramp: dict[str, float] | None = None
        self._last_s: float | None = None

    def needs_restart(self, now_s: float) -> bool:
        """True on the first command, or after a pause longer than `pause_s`."""
        return self._last_s is None or now_s - self._last_s > self.settings.pause_s

    def restart(self, present: dict[str, float], now_s: float) -> None:
        """Begin a new approach from the arm's present pose."""
        self.engaged, self._ramp, self._last_s = False, dict(present), now_s

    def step(self, target: dict[str, float], present: dict[str, float], now_s: float) -> dict[str, float]:
        """The command to send now for `target`; sets `engaged` once the target is within tolerance."""
        if not self.engaged and all(abs(target[k] - present[k]) <= self.settings.tolerance(k) for k in FEATURES):
            self.engaged = True
        if self.engaged:
            self._last_s = now_s
            return dict(target)
        return self.ramp(target, now_s)

    def ramp(self, target: dict[str, float], now_s: float) -> dict[str, float]:
        """The command moved toward `target` at the approach speed for the time since the last one (at most
        `MAX_STEP_S`); it never engages (going to rest moves this way all along)."""
        dt = min(max(now_s - self._last_s, 0.0), MAX_STEP_S)
        self._last_s = now_s
        for k in FEATURES:
            limit = self.settings.speed(k) * dt
            self._ramp[k] += min(max(target[k] - self._ramp[k], -limit), limit)
        return dict(self._ramp)

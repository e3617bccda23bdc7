"""A scripted operator for the simulator: task scripts performed two arms at a time, the way one person must.

A task script lists per-arm motion segments with the dependencies between them. The operator works through them
in script order, one segment at a time, switching the arm pair when the next segment needs an arm that is not
engaged (with a pause for the switch), with some timing noise. Its leaders start at the followers' held poses,
so every engagement gate opens at once wherever the arms are, and its script clock starts only once the robot's
arms are engaged. It keeps the ground truth: when each segment ran, on the episode's clock, in the
annotation-sidecar format.
"""

import logging
from dataclasses import dataclass

import numpy as np

from lerobot_triman.piper_spec import FEATURES

from .switching import DEFAULT_MAPPING, MODES

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ScriptSegment:
    id: str
    arms: tuple[str, ...]
    duration_s: float
    after: tuple[str, ...]
    label: str
    offset: tuple[float, ...]  # pose change at the motion's peak (deg x6, mm), from the arm's pose at its start
    hold: bool = False  # True: the arm stays at the peak (a support pose) instead of coming back


def seg(sid, arms, duration, after, label, offset, hold=False) -> ScriptSegment:
    return ScriptSegment(sid, tuple(arms), duration, tuple(after), label, tuple(offset), hold)


# Modelled on the paper's tasks: a support held by one or two arms while another works; fetches the interface
# serialises although nothing orders them.
TASKS = {
    "lid_eraser": [
        seg("lid", "O", 3.0, [], "O positions the lid", [25, 40, -35, 10, 25, 0, 45]),
        seg("eraser_l", "L", 2.0, [], "L picks up its eraser", [-30, 45, -45, 0, 20, 15, 40]),
        seg("eraser_r", "R", 2.0, [], "R picks up its eraser", [30, 45, -45, 0, 20, -15, 40]),
        seg("place_l", "L", 1.8, ["lid", "eraser_l"], "L places its eraser in the box", [10, 35, -40, 0, 30, 0, 35]),
        seg(
            "place_r",
            "R",
            1.8,
            ["lid", "eraser_r", "place_l"],
            "R places its eraser in the box",
            [-10, 35, -40, 0, 30, 0, 35],
        ),
        seg("close", "O", 2.0, ["place_l", "place_r"], "O closes the lid", [-20, 30, -25, 0, 20, 0, -3]),
    ],
    "bag_tape": [
        seg("grasp_bag", "LO", 2.2, [], "L and O grasp the bag rims", [15, 35, -30, 0, 20, 0, -3], hold=True),
        seg("open_bag", "LO", 2.5, ["grasp_bag"], "L and O pull the bag open", [-10, 10, -10, 0, 5, 0, 0], hold=True),
        seg("pick_tape", "R", 2.2, [], "R picks up the tape", [-25, 45, -40, 0, 25, 10, 40]),
        seg(
            "insert_tape",
            "R",
            2.0,
            ["open_bag", "pick_tape"],
            "R drops the tape into the bag",
            [10, 40, -35, 0, 30, 0, 30],
        ),
    ],
    "tray_wipe": [
        seg("lift_tray", "LO", 2.5, [], "L and O lift and hold the tray", [0, 30, -25, 0, 20, 0, -3], hold=True),
        seg("pick_towel", "R", 2.2, [], "R picks up the towel", [25, 45, -45, 0, 20, 0, 40]),
        seg("wipe", "R", 3.0, ["lift_tray", "pick_towel"], "R wipes the tray's underside", [0, 50, -30, 0, 35, 30, 5]),
        seg("lower_tray", "LO", 2.2, ["wipe"], "L and O lower the tray", [0, -30, 25, 0, -20, 0, 3], hold=True),
    ],
}


def min_jerk(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def min_jerk_motion(u: float, hold: bool) -> float:
    """The share of a segment's pose change at progress u in [0, 1]: out and back (a reach), or out and stay (a
    support pose) when `hold`."""
    return min_jerk(u) if hold else min_jerk(2 * u) - min_jerk(2 * u - 1)


class ScriptedOperator:
    """Leader poses for channels A and B, and the mode, tick by tick, for one episode of a task script.

    `tick` is the episode's clock (frames since the episode began). The script starts from the followers' held
    poses and only once the robot's arms are engaged; the ticks spent waiting count on the episode's clock, so
    the annotation times are the frames at which each segment really ran. `profile(u, hold)` shapes each
    motion (default: minimum jerk); `script` replaces the task's segments (e.g. reordered, to test a task world)."""

    LEAD_IN_S = 0.5

    def __init__(self, task: str, fps: int, *, mapping=None, seed: int = 0, profile=min_jerk_motion, script=None):
        if task not in TASKS:
            raise ValueError(f"unknown task script '{task}': one of {sorted(TASKS)}")
        self.task, self.fps, self.profile = task, fps, profile
        self.script = tuple(TASKS[task] if script is None else script)
        self.mapping = dict(mapping or DEFAULT_MAPPING)
        self.rng = np.random.default_rng(seed)
        self.begin_episode()

    def begin_episode(self, tick: int = 0) -> None:
        """Start the script again; `tick` is the current tick on the episode's clock."""
        self.tick = tick
        self.start_tick: int | None = None  # the episode tick at which the script clock started
        self.poses: dict[str, np.ndarray] = {}
        self.plan = self._plan()
        self.done: list[dict] = []

    def _plan(self) -> list[tuple]:
        """(kind, first tick, last tick, payload) steps on the script's clock: `switch` to a mode, or `move` a
        segment."""
        steps, mode, t = [], MODES[0], round(self.LEAD_IN_S * self.fps)
        for segment in self.script:
            if not set(segment.arms) <= set(self.mapping[mode]):
                mode = next(m for m in MODES if set(segment.arms) <= set(self.mapping[m]))
                pause = round(self.rng.uniform(0.6, 1.0) * self.fps)
                steps.append(("switch", t, t + pause, mode))
                t += pause
            length = round(segment.duration_s * self.rng.uniform(0.9, 1.1) * self.fps)
            steps.append(("move", t, t + length, segment))
            t += length + round(self.rng.uniform(0.2, 0.5) * self.fps)
        return steps

    @property
    def waiting(self) -> bool:
        """True until the script clock starts (the robot's arms are not all engaged yet)."""
        return self.start_tick is None

    @property
    def finished_tick(self) -> int:
        """The episode tick at which the script ends (counting from now while it still waits)."""
        return (self.tick if self.start_tick is None else self.start_tick) + self.plan[-1][2]

    def mode_now(self) -> str:
        """The pair the script uses at the current tick (its first pair while it waits)."""
        mode = MODES[0]
        if self.start_tick is not None:
            for kind, first, _last, payload in self.plan:
                if kind == "switch" and first <= self.tick - self.start_tick:
                    mode = payload
        return mode

    def step(self, held: dict[str, dict[str, float]], engaged: bool = True) -> tuple[str, dict[str, dict[str, float]]]:
        """Advance the episode's clock one tick: the mode and the two leader poses (A, B). `held` is every arm's
        command (the followers' held pose); `engaged` whether all the robot's arms follow normally. Until then
        the leaders rest at the held poses and the script clock waits."""
        if self.start_tick is None:
            self.poses = {arm: np.array([held[arm][k] for k in FEATURES]) for arm in "LRO"}
            if engaged:
                self.start_tick = self.tick
                logger.info("scripted operator: '%s' starts at tick %d", self.task, self.tick)
        if self.start_tick is not None:
            self._move(self.tick - self.start_tick)
        mode = self.mode_now()
        a, b = self.mapping[mode]
        leaders = {c: dict(zip(FEATURES, self.poses[arm].tolist(), strict=True)) for c, arm in (("A", a), ("B", b))}
        self.tick += 1
        return mode, leaders

    def _move(self, now: int) -> None:
        """The segments' motion at script tick `now`; a segment ending records itself on the episode's clock."""
        for kind, first, last, payload in self.plan:
            if kind != "move" or not first <= now <= last:
                continue
            if now == first:
                self._start = {arm: self.poses[arm].copy() for arm in payload.arms}
            u = (now - first) / max(last - first, 1)
            shape = self.profile(u, payload.hold)
            for arm in payload.arms:
                self.poses[arm] = self._start[arm] + shape * np.asarray(payload.offset)
            if now == last:
                self.done.append(
                    {
                        "id": payload.id,
                        "arms": list(payload.arms),
                        "start": round((self.start_tick + first) / self.fps, 4),
                        "end": round((self.start_tick + last + 1) / self.fps, 4),
                        "after": list(payload.after),
                        "label": payload.label,
                    }
                )

    def annotation(self, episode_index: int) -> dict:
        """The segments completed so far, as a sidecar line (times on the episode's clock). An episode cut short
        (episode_time_s shorter than the script) keeps only its completed segments and the edges among them."""
        done = {s["id"] for s in self.done}
        if len(done) < len(self.script):
            logger.warning(
                "episode %d ended before the '%s' script finished (%.1f s needed): %d of %d segments annotated",
                episode_index,
                self.task,
                self.finished_tick / self.fps,
                len(done),
                len(self.script),
            )
        segments = [{**s, "after": [p for p in s["after"] if p in done]} for s in self.done]
        return {"episode_index": episode_index, "segments": segments}

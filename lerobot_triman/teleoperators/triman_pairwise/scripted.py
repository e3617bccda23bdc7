"""A scripted operator for the simulator: task scripts performed two arms at a time, the way one person must.

A task script lists per-arm motion segments with the dependencies between them. The operator works through them
in script order, one segment at a time, switching the arm pair when the next segment needs an arm that is not
engaged, with some timing noise; its script clock starts only once the robot's arms are engaged. It keeps the
ground truth: when each segment ran, on the episode's clock, in the annotation-sidecar format.

How it works the leaders is its `OperatorStyle`:
- `KIND` (the default): it starts in LR, a switch is a fixed pause, and its leaders are always at the engaged
  arms' held poses, so every engagement gate opens at once and commands carry no noise.
- `HANDS`: `KIND`, with leaders that read what a person's do (a hand's tremor, encoder noise, 0.001 deg
  resolution), so recordings look like real ones (`--teleop.style=hands`; the built-in example records with it).
- `PERSON`: it starts in the first segment's pair; its two leaders stay where its hands left them, so after a
  switch a channel that now drives another arm holds (the gate) until the operator has moved that leader onto
  the arm's held pose, at hand speed after a reaction time; engaged leaders carry physiological tremor; segments
  take longer and the operator pauses between them (see `PERSON` for the figures assumed).
"""

import logging
from dataclasses import dataclass

import numpy as np

from lerobot_triman.piper_spec import FEATURES

from .switching import DEFAULT_MAPPING, MODES
from .task_scripts import TASKS, ScriptSegment

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class OperatorStyle:
    """How the scripted operator works the leaders (module docstring). Times in s, speeds in deg/s (mm/s for the
    gripper), ranges drawn uniformly per occurrence."""

    first_pair: bool = False  # start in the first segment's pair (else LR)
    realign: bool = False  # after a switch, move a channel's leader onto its new arm's held pose
    hand_speed: float = 60.0  # how fast a hand moves a leader while re-aligning it (each joint)
    reaction_s: tuple[float, float] = (0.3, 0.6)  # before re-aligning starts
    switch_s: tuple[float, float] = (0.6, 1.0)  # the pause of a switch, re-aligning aside
    gap_s: tuple[float, float] = (0.2, 0.5)  # between one segment's end and the next one's start
    time_scale: float = 1.0  # segment durations, x the script's
    tremor: float = 0.0  # standard deviation of the tremor on an engaged leader (deg; mm for the gripper)
    tremor_s: float = 0.1  # its correlation time (first-order)
    tremor_hz: float = 0.0  # > 0: physiological tremor instead, narrow-band (2 Hz wide) around this frequency
    encoder_noise: float = 0.0  # standard deviation of the white noise on every leader reading (deg; mm)
    leader_offset: float = 0.0  # at the start each leader is off its arm's pose by up to this, per joint
    start_pause_s: tuple[float, float] | None = None  # with `realign`, before the first motion (None: switch_s)
    plan_ahead: bool = False  # switch to a pair that also holds the next segment's arms, when one does
    keep_going: bool = False  # with `realign`, after a switch the hand still on its arm's leader goes on after
    # the reaction; only the arm whose leader is re-aligned waits for it
    join_s: tuple[float, float] | None = None  # the beat after which a `with_previous` motion joins (None: gap_s)


KIND = OperatorStyle()
# A person's signals on the leaders, as assumed here: physiological tremor of 0.1 deg / 0.1 mm RMS at 9 Hz
# (8-10 Hz), 0.02 deg / 0.02 mm of encoder noise, readings in AgileX's 0.001 deg / 0.001 mm units.
HANDS = OperatorStyle(tremor=0.1, tremor_hz=9.0, encoder_noise=0.02)
# A person at the leaders, as assumed here: a hand moves a leader at 60 deg/s per joint after a 0.3-0.6 s reaction;
# segments take 1.5x the script's time, with 2.1-3.0 s between them (a look, a re-grip), so that, as in the paper's
# raw data, segments of different arms are rarely within one 2 s window; tremor 0.3 deg / 0.3 mm with 0.1 s
# correlation (physiological tremor is 0.1-1 deg at the wrist; it swamps the encoder noise, left out); the leaders
# start up to 10 deg per joint off the followers (where the last session left them).
PERSON = OperatorStyle(
    first_pair=True,
    realign=True,
    switch_s=(0.2, 0.4),
    gap_s=(2.1, 3.0),
    time_scale=1.5,
    tremor=0.3,
    leader_offset=10.0,
)
# The paper's operator, as its Tables III-IV read: slow, careful segments (3x the script's time; its demonstrations
# last 48-95 s) with 0.7-1.3 s between them; at a switch of pair a 0.2-0.4 s reaction, the leader brought onto its
# new arm at 150 deg/s and a 0.5-0.9 s pause, except that the hand still on its leader goes on after the reaction
# (`keep_going`) and another motion joins it 1.8-2.4 s later (`join_s`). So no arm is still for a whole 2 s chunk
# while segments of other arms either side of a switch are rarely within one 2 s window (its Raw coverage is
# 0-9.5 %); a hand's signals as HANDS'; the leaders start up to 10 deg off.
PAPER = OperatorStyle(
    first_pair=True,
    realign=True,
    hand_speed=150.0,
    reaction_s=(0.2, 0.4),
    switch_s=(0.5, 0.9),
    gap_s=(0.7, 1.3),
    time_scale=3.0,
    tremor=0.1,
    tremor_hz=9.0,
    encoder_noise=0.02,
    leader_offset=10.0,
    start_pause_s=(0.1, 0.3),
    plan_ahead=True,
    keep_going=True,
    join_s=(1.8, 2.4),
)
STYLES = {"kind": KIND, "hands": HANDS, "person": PERSON, "paper": PAPER}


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
    motion (default: minimum jerk); `script` replaces the task's segments (e.g. reordered, to test a task world,
    or shifted to an episode's object layout); `style` is how the leaders are worked (module docstring)."""

    LEAD_IN_S = 0.5
    SETTLE_S = 0.5  # recorded after the script's last motion, for the arms to come to rest

    def __init__(
        self,
        task: str,
        fps: int,
        *,
        mapping=None,
        seed: int = 0,
        profile=min_jerk_motion,
        script=None,
        style: OperatorStyle = KIND,
    ):
        if task not in TASKS:
            raise ValueError(f"unknown task script '{task}': one of {sorted(TASKS)}")
        self.task, self.fps, self.profile, self.style = task, fps, profile, style
        self.script = tuple(TASKS[task] if script is None else script)
        self.mapping = dict(mapping or DEFAULT_MAPPING)
        self.rng = np.random.default_rng(seed)
        self.hand_rng = np.random.default_rng([seed, 1])  # leader offsets and tremor: the plan's draws stay as KIND's
        self.encoder_rng = np.random.default_rng([seed, 2])
        self.begin_episode()

    @property
    def first_mode(self) -> str:
        """The pair engaged when the episode starts."""
        first = next(s for s in self.script if s.until is None)
        return self._mode_for(first.arms) if self.style.first_pair else MODES[0]

    def _mode_for(self, arms) -> str:
        return next(m for m in MODES if set(arms) <= set(self.mapping[m]))

    def begin_episode(self, tick: int = 0) -> None:
        """Start the script again; `tick` is the current tick on the episode's clock."""
        self.tick = tick
        self.start_tick: int | None = None  # the episode tick at which the script clock started
        self.poses: dict[str, np.ndarray] = {}  # each arm's pose as the script has it (the leader's, once aligned)
        self._starts: dict[str, dict[str, np.ndarray]] = {}  # segment id -> its arms' poses when it began
        self.tremor = np.zeros((2, len(FEATURES)))
        self.tremor_before = np.zeros((2, len(FEATURES)))
        self.plan_seed = int(self.rng.integers(1 << 31)) if self.style.realign else None
        self.plan = self._plan(None)
        self.done: list[dict] = []

    def _plan(self, poses: dict[str, np.ndarray] | None) -> list[tuple]:
        """(kind, first tick, last tick, payload) steps on the script's clock: `switch` to a mode (payload: the mode
        and, with `realign`, the channels re-aligned: channel -> (from pose, arm)), `move` a segment, or `support`
        (annotated, no motion). `poses`: every arm's pose when the script starts (None: not known yet; re-aligning
        then takes its reaction time only)."""
        style = self.style
        rng = self.rng if self.plan_seed is None else np.random.default_rng(self.plan_seed)
        arm_pose = {arm: None if poses is None else poses[arm].copy() for arm in "LRO"}
        mode = self.first_mode
        hands = {c: (None if poses is None else self._leader_start(poses[a]), a) for c, a in self._channels(mode)}
        steps, t, ends = [], round(self.LEAD_IN_S * self.fps), {}
        ready = dict.fromkeys("LRO", 0)  # the first tick each arm's leader is in hand after the last switch
        if style.realign:  # the hands bring the leaders onto the arms first (instead of a lead-in)
            t = self._realign(steps, 0, mode, hands, arm_pose, rng, dict(hands), style.start_pause_s)
        moves = [s for s in self.script if s.until is None]
        for segment in self.script:
            if segment.until is not None:
                steps.append(("support", max([0, *(ends[p] + 1 for p in segment.after)]), None, segment))
                continue
            following = moves[moves.index(segment) + 1] if segment is not moves[-1] else None
            needed = {*segment.arms, *(following.arms if following and following.with_previous else ())}
            ahead = needed | set(following.arms if following else ())
            if style.plan_ahead and not segment.with_previous and any(ahead <= set(a) for a in self.mapping.values()):
                needed = ahead  # one switch now serves the next segment too
            if not needed <= set(self.mapping[mode]):
                mode = self._mode_for(needed)
                if style.realign:
                    moved = {c: (hands[c][0], a) for c, a in self._channels(mode) if hands[c][1] != a}
                    if style.keep_going:  # the switch is the pause after the last motion
                        t = max(ends.values(), default=t)
                    switched, t = t, self._realign(steps, t, mode, hands, arm_pose, rng, moved)
                    ready = dict.fromkeys("LRO", t)
                    if style.keep_going:  # the hand that kept its leader goes on after its reaction
                        reaction = next(iter(steps[-1][3][1].values()))[2]
                        kept = set(self.mapping[mode]) - {a for _, a in moved.values()}
                        ready |= dict.fromkeys(kept, switched + reaction)
                        t = min(ready[a] for a in segment.arms)
                else:
                    pause = round(rng.uniform(*style.switch_s) * self.fps)
                    steps.append(("switch", t, t + pause, (mode, {})))
                    t += pause
            length = round(segment.duration_s * style.time_scale * rng.uniform(0.9, 1.1) * self.fps)
            if segment.lead_s or segment.with_previous:
                t = self._overlap_start(steps, segment, rng)
            t = max([t, *(ready[a] for a in segment.arms)])
            steps.append(("move", t, t + length, segment))
            ends[segment.id] = t + length
            for arm in segment.arms:
                if segment.hold and arm_pose[arm] is not None:
                    arm_pose[arm] = arm_pose[arm] + np.asarray(segment.offset_of(arm))
            for c, a in self._channels(mode):
                hands[c] = (None if arm_pose[a] is None else arm_pose[a].copy(), a)
            t = max(ends.values())  # after every motion so far (one started with another may end first)
            t += round(rng.uniform(*style.gap_s) * self.fps)
        return [
            (kind, first, ends[payload.until] if kind == "support" else last, payload)
            for kind, first, last, payload in steps
        ]

    def _overlap_start(self, steps: list[tuple], segment: ScriptSegment, rng) -> int:
        """The first tick of a segment that overlaps the motion just before it (no switch between; other arms, both
        in the engaged pair): with it, a beat (`join_s`, else `gap_s`) after it started, or `lead_s` before it ends."""
        previous = next((step for step in reversed(steps) if step[0] != "support"), None)
        if previous is None or previous[0] != "move" or set(previous[3].arms) & set(segment.arms):
            raise ValueError(f"'{segment.id}' can only overlap a motion of other arms just before it, in its pair")
        if segment.with_previous:
            return previous[1] + round(rng.uniform(*(self.style.join_s or self.style.gap_s)) * self.fps)
        return previous[2] + 1 - round(segment.lead_s * self.style.time_scale * self.fps)

    def _channels(self, mode: str) -> tuple[tuple[str, str], ...]:
        return tuple(zip(("A", "B"), self.mapping[mode], strict=True))

    def _leader_start(self, pose: np.ndarray) -> np.ndarray:
        """Where a leader rests when the episode starts: off its arm's pose by up to `leader_offset` per joint."""
        off = self.hand_rng.uniform(-1, 1, len(FEATURES)) * self.style.leader_offset
        off[-1] = 0.0
        return pose + off

    def _realign(self, steps, t, mode, hands, arm_pose, rng, moved, pause_s=None) -> int:
        """A switch to `mode` whose `moved` channels (channel -> (leader pose, new arm)) are brought onto their arms'
        poses: a reaction time, then a minimum-jerk move at hand speed over the largest joint distance, then a pause
        (`pause_s`, default the style's `switch_s`)."""
        distance = max(
            [0.0] + [float(np.max(np.abs(arm_pose[a] - pose))) for pose, a in moved.values() if pose is not None]
        )
        reaction = round(rng.uniform(*self.style.reaction_s) * self.fps)
        move = round(distance / self.style.hand_speed * self.fps)
        pause = round(rng.uniform(*(pause_s or self.style.switch_s)) * self.fps)
        channels = {c: (pose, a, reaction, move) for c, (pose, a) in moved.items()}
        steps.append(("switch", t, t + reaction + move + pause, (mode, channels)))
        for c, (_pose, a) in moved.items():
            hands[c] = (None if arm_pose[a] is None else arm_pose[a].copy(), a)
        return t + reaction + move + pause

    @property
    def waiting(self) -> bool:
        """True until the script clock starts (the robot's arms are not all engaged yet)."""
        return self.start_tick is None

    @property
    def finished_tick(self) -> int:
        """The episode tick at which the script ends (counting from now while it still waits)."""
        last = max(step[2] for step in self.plan)
        return (self.tick if self.start_tick is None else self.start_tick) + last

    @property
    def over(self) -> bool:
        """The script's motions are over and the arms had `SETTLE_S` to come to rest."""
        return not self.waiting and self.tick > self.finished_tick + round(self.SETTLE_S * self.fps)

    def mode_now(self) -> str:
        """The pair the script uses at the current tick (its first pair while it waits)."""
        mode = self.first_mode
        if self.start_tick is not None:
            for kind, first, _last, payload in self.plan:
                if kind == "switch" and first <= self.tick - self.start_tick:
                    mode = payload[0]
        return mode

    def step(self, held: dict[str, dict[str, float]], engaged: bool = True) -> tuple[str, dict[str, dict[str, float]]]:
        """Advance the episode's clock one tick: the mode and the two leader poses (A, B). `held` is every arm's
        command (the followers' held pose); `engaged` whether all the robot's arms follow normally. Until then
        the leaders rest and the script clock waits."""
        if self.start_tick is None:
            self.poses = {arm: np.array([held[arm][k] for k in FEATURES]) for arm in "LRO"}
            if engaged:
                self.start_tick = self.tick
                if self.style.realign:
                    self.plan = self._plan(self.poses)
                logger.info("scripted operator: '%s' starts at tick %d", self.task, self.tick)
        if self.start_tick is not None:
            self._move(self.tick - self.start_tick)
        mode = self.mode_now()
        leaders = {c: dict(zip(FEATURES, self._leader(c, a).tolist(), strict=True)) for c, a in self._channels(mode)}
        self.tick += 1
        return mode, leaders

    def _leader(self, channel: str, arm: str) -> np.ndarray:
        """Where the operator holds `channel`'s leader now: on its arm's pose, or on the way to it while
        re-aligning after a switch (KIND: always on it), plus tremor."""
        pose = self.poses[arm]
        now = None if self.start_tick is None else self.tick - self.start_tick
        for kind, first, _last, payload in self.plan if now is not None else ():
            if kind == "switch" and channel in payload[1] and first <= now:
                start, _arm, reaction, move = payload[1][channel]
                if now < first + reaction + move and start is not None:
                    pose = start + min_jerk((now - first - reaction) / max(move, 1)) * (pose - start)
        if self.style.tremor > 0:
            pose = pose + self._tremor("AB".index(channel))
        if self.style.encoder_noise > 0:
            pose = pose + self.encoder_rng.normal(0, self.style.encoder_noise, len(FEATURES))
            pose = np.round(pose, 3)  # the leader reports 0.001 deg / 0.001 mm
        return pose

    def _tremor(self, i: int) -> np.ndarray:
        """The next tremor sample of hand `i` (deg; mm), of RMS `tremor`: first-order with `tremor_s` correlation,
        or, with `tremor_hz`, a resonator 2 Hz wide at that frequency."""
        if not self.style.tremor_hz:
            keep = np.exp(-1 / (self.style.tremor_s * self.fps))
            noise = self.hand_rng.normal(0, self.style.tremor, len(FEATURES))
            self.tremor[i] = keep * self.tremor[i] + np.sqrt(1 - keep**2) * noise
            return self.tremor[i].copy()
        noise = self.hand_rng.normal(0, 1, len(FEATURES))
        r = np.exp(-np.pi * 2.0 / self.fps)
        a1, a2 = 2 * r * np.cos(2 * np.pi * self.style.tremor_hz / self.fps), -(r**2)
        variance = (1 - a2) / ((1 + a2) * ((1 - a2) ** 2 - a1**2))  # of the AR(2) process for unit noise
        state = a1 * self.tremor[i] + a2 * self.tremor_before[i] + self.style.tremor / np.sqrt(variance) * noise
        self.tremor_before[i], self.tremor[i] = self.tremor[i], state
        return state

    def _move(self, now: int) -> None:
        """The segments' motion at script tick `now`; a segment ending records itself on the episode's clock."""
        for kind, first, last, payload in self.plan:
            if kind == "switch" or not first <= now <= last:
                continue
            if kind == "support":
                if now == last:
                    self._record(payload, first, last)
                continue
            if now == first:
                self._starts[payload.id] = {arm: self.poses[arm].copy() for arm in payload.arms}
            u = (now - first) / max(last - first, 1)
            shape = self.profile(u, payload.hold)
            for arm in payload.arms:
                self.poses[arm] = self._starts[payload.id][arm] + shape * np.asarray(payload.offset_of(arm))
            if now == last:
                self._record(payload, first, last)

    def _record(self, segment: ScriptSegment, first: int, last: int) -> None:
        self.done.append(
            {
                "id": segment.id,
                "arms": list(segment.arms),
                "start": round((self.start_tick + first) / self.fps, 4),
                "end": round((self.start_tick + last + 1) / self.fps, 4),
                "after": list(segment.after),
                "label": segment.label,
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

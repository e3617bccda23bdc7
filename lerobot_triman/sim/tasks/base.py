"""What every task world shares: the arms' layout on the table, their tips, the script's poses, grasp and release.

Units: joints in degrees and gripper openings in millimetres (as `triman_piper`), world positions in metres.
World frame: x forward from L's and R's bases, y to R's side, z up from the bases' mounting plane. By default
(`FACING`) L's and R's bases stand side by side and O's across the table facing them; a task whose supports
need L and O to move as one (a tray carried by both) sets them up in a row (`ROW`). An arm's tip is its flange
(piper_sdk's forward kinematics of the Piper) in that frame.

Sites are where the scripted operator's motions take the tips (`script_tip`, `crossing`), all from `HOME`, so
the script's demonstrations solve the tasks and nothing else is tuned to them.

Rules shared by the tasks:
- grasp: an arm holding nothing whose gripper closes through a loose object's width (opening from >= width to
  below it) with its tip within `CAPTURE_M` of the object takes it; the object then moves with the tip;
- release: the holding gripper opening through the width plus `RELEASE_MM` lets go (the object holds the fingers
  at its width, so a hand's tremor on the trigger, or averaged commands near the width, do not drop it); the
  object falls `DROP_M` below the tip (out of the gripper's reach) and the task decides what it landed in or on
  (`on_release`);
- pinch (rims, handles): a tip within `CAPTURE_M` of the part with the gripper at most `PINCH_MM` open.

Wrist view (`wrist_view()`, named by `wrist_view_names`): what each arm's wrist sees, owned by that arm the way
its wrist camera is, so `lerobot-dats` retimes it with the arm. Per arm (names start `left_`, `right_`, `aux_`),
each of the task's parts (`parts()`: loose objects, handles, rims) relative to the arm's tip (m, world axes) while
it is within `VIEW_M` of the tip, else 0 (out of view), `grasping` (1 while the arm holds an object or pinches a
part, else 0) and what the task shows on its parts (`marks()`, each in [0, 1], e.g. how much of the tray's
underside is wiped) while one of the parts it is on (`mark_parts`) is in view, else 0. A wrist sees what is
near its gripper, not the whole task: what another arm does elsewhere stays out of it, so a view retimed with
its arm does not show the other arms' objects as they were at its own source time.
"""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from lerobot_triman.piper_spec import FEATURES, LIMITS
from lerobot_triman.sim.piper_model import end_pose
from lerobot_triman.teleoperators.triman_pairwise.task_scripts import TASKS, ScriptSegment, task_script

ARMS = ("L", "R", "O")
# Base position (m) and heading about z (deg) in the world frame, per arm.
FACING = {"L": ((0.0, -0.25, 0.0), 0.0), "R": ((0.0, 0.25, 0.0), 0.0), "O": ((0.75, 0.0, 0.0), 180.0)}
ROW = {"L": ((0.0, -0.35, 0.0), 0.0), "R": ((0.0, 0.0, 0.0), 0.0), "O": ((0.0, 0.35, 0.0), 0.0)}
HOME = np.array([0.0, 60.0, -70.0, 0.0, 30.0, 0.0, 10.0])  # J1..J6 (deg), gripper (mm): every arm's start
CAPTURE_M = 0.04
DROP_M = 0.08
RELEASE_MM = 1.5
PINCH_MM = 15.0
VIEW_M = 0.15  # a wrist's field of view: the parts within this of its tip (m)
PREFIXES = {"L": "left", "R": "right", "O": "aux"}
LOW = np.array([LIMITS[k][0] for k in FEATURES])
HIGH = np.array([LIMITS[k][1] for k in FEATURES])


def in_view(position, tip: np.ndarray) -> bool:
    """Whether a part at `position` is in the field of view of a wrist at `tip` (within `VIEW_M`)."""
    return float(np.linalg.norm(np.asarray(position, np.float64) - tip)) <= VIEW_M


def tip(arm: str, pose, bases=FACING) -> np.ndarray:
    """The arm's tip (m, world frame) at `pose` (J1..J6 deg, the gripper ignored) with the arms at `bases`."""
    (bx, by, bz), heading = bases[arm]
    x, y, z = np.asarray(end_pose(pose)[:3]) / 1000
    c, s = np.cos(np.radians(heading)), np.sin(np.radians(heading))
    return np.array([bx + c * x - s * y, by + s * x + c * y, bz + z])


def segments(script) -> tuple[ScriptSegment, ...]:
    """A script's segments: `script` is a task name (its nominal script) or the segments themselves."""
    return tuple(TASKS[script]) if isinstance(script, str) else tuple(script)


def script_pose(script, arm: str, segment_id: str, share: float, start=None) -> np.ndarray:
    """The arm's pose `share` (0..1) of the way to the peak of the script's segment, from `HOME` (or `start`:
    arm -> pose) plus the support poses (`hold` segments) the arm took before it in script order. `script`: as
    `segments`."""
    pose = np.array(HOME if start is None else start[arm], dtype=np.float64)
    for segment in segments(script):
        if segment.id == segment_id:
            return np.clip(pose + share * np.asarray(segment.offset_of(arm)), LOW, HIGH)
        if arm in segment.arms and segment.hold:
            pose = pose + np.asarray(segment.offset_of(arm))
    raise ValueError(f"the script has no segment '{segment_id}'")


def script_tip(script, arm: str, segment_id: str, share: float = 1.0, bases=FACING) -> np.ndarray:
    return tip(arm, script_pose(script, arm, segment_id, share), bases)


def crossing(script, arm: str, segment_id: str, width_mm: float, bases=FACING) -> np.ndarray:
    """Where the arm's tip is when its gripper opening passes `width_mm` in the script's segment (it passes
    twice in a reach, at the same place)."""
    start = script_pose(script, arm, segment_id, 0.0)[-1]
    segment = next(s for s in segments(script) if s.id == segment_id)
    share = (width_mm - start) / segment.offset_of(arm)[-1]
    if not 0 < share <= 1:
        raise ValueError(f"'{segment_id}' never opens {arm}'s gripper through {width_mm} mm")
    return script_tip(script, arm, segment_id, share, bases)


@dataclass
class Loose:
    """An object a gripper can take: where it is (m), its width (mm), who holds it, where it landed."""

    name: str
    position: np.ndarray
    width_mm: float
    held_by: str | None = None
    landed: str = "table"  # what it rests in or on once let go ("table", "box", "lid", "bag", ...)


class TaskWorld:
    """One task's objects and rules. `reset(script)`, then `step(poses, dt)` with every arm's present pose after
    each control step; `success`, `state()` (float32, named by `state_names`) and `flags` read it. Subclasses
    define `task`, `episode_s`, `description`, `objects`, `_layout` (the sites, from `self.script`), `_reset`,
    `_update` and `flags`, and may override `on_release`, `parts` (default: the loose objects), `grasping`,
    `marks` and `milestone_flags`.

    `objects`: name -> the script's places that touch it, [(segment id, arm, width mm or None)] (`layout`: an
    episode's objects are moved with these). `reset(script)` lays the world out from that script (default: the
    task's script in `staging`, "task" or "paper": `task_script`), as the scripted operator performs it."""

    task: str
    episode_s: float  # default episode length (s): the slowest scripted run with a margin, at the script's pace
    paper_episode_s: float  # the same for the paper's staging at the paper operator's pace
    description: str
    bases = FACING
    objects: ClassVar[dict[str, list[tuple[str, str, float | None]]]] = {}

    def __init__(self, staging: str = "task"):
        self.staging = staging
        self.reset()

    def reset(self, script=None) -> None:
        self.script = segments(task_script(self.task, self.staging) if script is None else script)
        self._layout()
        self.time_s = 0.0
        self.poses = dict.fromkeys(ARMS, HOME)
        self.tips = {arm: tip(arm, HOME, self.bases) for arm in ARMS}
        self.openings = {arm: float(HOME[-1]) for arm in ARMS}
        self.loose: dict[str, Loose] = {}
        self._reset()

    def step(self, poses: dict[str, np.ndarray], dt: float) -> None:
        """Advance the world after the arms moved to `poses` (arm -> J1..J6 deg, gripper mm) over `dt` s."""
        before = self.openings
        self.poses = poses
        self.tips = {arm: tip(arm, poses[arm], self.bases) for arm in ARMS}
        self.openings = {arm: float(poses[arm][-1]) for arm in ARMS}
        for obj in self.loose.values():
            if obj.held_by is not None:
                obj.position = self.tips[obj.held_by].copy()
                if before[obj.held_by] < obj.width_mm + RELEASE_MM <= self.openings[obj.held_by]:
                    obj.position[2] -= DROP_M
                    obj.held_by, obj.landed = None, self.on_release(obj)
            else:
                for arm in ARMS:
                    near = np.linalg.norm(self.tips[arm] - obj.position) < CAPTURE_M
                    closing = before[arm] >= obj.width_mm > self.openings[arm]
                    if near and closing and self.holding(arm) is None:
                        obj.held_by, obj.landed = arm, "gripper"
                        break
        self._update(dt)
        self.time_s += dt

    def holding(self, arm: str) -> Loose | None:
        return next((o for o in self.loose.values() if o.held_by == arm), None)

    def pinches(self, arm: str, point: np.ndarray) -> bool:
        return np.linalg.norm(self.tips[arm] - point) < CAPTURE_M and self.openings[arm] <= PINCH_MM

    def on_release(self, obj: Loose) -> str:
        return "table"

    @property
    def state_names(self) -> tuple[str, ...]:
        loose = [f"{name}.{k}" for name in self.loose for k in ("x", "y", "z", "held")]
        return (*loose, *self.flags)

    def state(self) -> np.ndarray:
        loose = [(*o.position, float(o.held_by is not None)) for o in self.loose.values()]
        return np.array([v for row in loose for v in row] + [float(v) for v in self.flags.values()], np.float32)

    def parts(self) -> dict[str, np.ndarray]:
        """Where the parts an arm's wrist can see are now (m): the loose objects and the task's own."""
        return {name: obj.position for name, obj in self.loose.items()}

    def grasping(self, arm: str) -> bool:
        """Whether `arm` holds an object or pinches a part now."""
        return self.holding(arm) is not None

    def marks(self) -> dict[str, float]:
        """What the parts show that their places do not (each in [0, 1]); default none."""
        return {}

    mark_parts: ClassVar[dict[str, tuple[str, ...]]] = {}  # each mark -> the parts it shows on (`parts` names)

    @property
    def wrist_view_names(self) -> tuple[str, ...]:
        parts = [f"{name}.{k}" for name in self.parts() for k in ("dx", "dy", "dz")]
        return tuple(f"{PREFIXES[arm]}_{n}" for arm in ARMS for n in (*parts, "grasping", *self.marks()))

    def wrist_view(self) -> np.ndarray:
        """Every arm's view of the parts (float32, named by `wrist_view_names`; see the module's docstring)."""
        parts, rows = self.parts(), []
        for arm in ARMS:
            seen = {name: in_view(position, self.tips[arm]) for name, position in parts.items()}
            for name, position in parts.items():
                rows += list(np.asarray(position, np.float64) - self.tips[arm]) if seen[name] else [0.0] * 3
            marks = [value * any(seen[p] for p in self.mark_parts[mark]) for mark, value in self.marks().items()]
            rows += [float(self.grasping(arm)), *marks]
        return np.array(rows, np.float32)

    @property
    def flags(self) -> dict[str, float]:
        """The task's flags and progress, each in [0, 1] (ends with `success`)."""
        raise NotImplementedError

    @property
    def success(self) -> bool:
        return bool(self.flags["success"])

    milestone_flags: tuple[str, ...] = ()  # the `flags` whose every new value (to 0.1) is progress

    def milestones(self) -> set[tuple]:
        """What the task has reached now, as events (see `progress`): each milestone flag's value to 0.1, what each
        loose object rests in or on, and which arm holds it."""
        flags = self.flags
        events = {(name, round(float(flags[name]), 1)) for name in (*self.milestone_flags, "success")}
        return events | {(o.name, o.landed, o.held_by) for o in self.loose.values()}

    def _layout(self) -> None:
        raise NotImplementedError

    def _reset(self) -> None:
        raise NotImplementedError

    def _update(self, dt: float) -> None:
        raise NotImplementedError

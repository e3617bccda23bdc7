"""Task worlds of the simulated tri-arm suite: objects, grasp and release, supports and success checks.

Pure and deterministic (no I/O): `make_task_world(task)` then `reset()` / `step(poses, dt)`. See `base` for the
frame, units and shared rules, and each task's module for its own.
"""

from .bag_tape import BagTape
from .base import ARMS, HOME, TaskWorld, tip
from .lid_eraser import LidEraser
from .tray_wipe import TrayHold, TrayWipe

TASK_WORLDS: dict[str, type[TaskWorld]] = {w.task: w for w in (LidEraser, BagTape, TrayWipe, TrayHold)}


def make_task_world(task: str) -> TaskWorld:
    if task not in TASK_WORLDS:
        raise ValueError(f"unknown task '{task}': one of {', '.join(TASK_WORLDS)}")
    return TASK_WORLDS[task]()


__all__ = ["ARMS", "HOME", "TASK_WORLDS", "TaskWorld", "make_task_world", "tip"]

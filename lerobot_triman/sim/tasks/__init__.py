"""Task worlds of the simulated tri-arm suite: objects, grasp and release, supports and success checks.

Pure and deterministic (no I/O): `make_task_world(task)` then `reset()` / `step(poses, dt)`. See `base` for the
frame, units and shared rules, and each task's module for its own.
"""

from .bag_tape import BagTape
from .base import ARMS, HOME, TaskWorld, tip
from .bin_towel import BinTowel
from .lid_eraser import LidEraser
from .tote_cards import ToteCards
from .towel_hang import TowelHang
from .tray_wipe import TrayHold, TrayWipe

WORLDS = (LidEraser, BagTape, TrayWipe, TrayHold, TowelHang, BinTowel, ToteCards)
TASK_WORLDS: dict[str, type[TaskWorld]] = {w.task: w for w in WORLDS}


def make_task_world(task: str, staging: str = "task") -> TaskWorld:
    """The world of `task`, laid out for its script in `staging` ("task" or "paper": `task_script`)."""
    if task not in TASK_WORLDS:
        raise ValueError(f"unknown task '{task}': one of {', '.join(TASK_WORLDS)}")
    return TASK_WORLDS[task](staging)


__all__ = ["ARMS", "HOME", "TASK_WORLDS", "TaskWorld", "make_task_world", "tip"]

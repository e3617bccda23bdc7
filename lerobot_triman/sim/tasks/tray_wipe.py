"""TrayWipe: L and O lift a tray off its rack and hold it while R wipes its underside with a towel.

The arms stand in a row (`ROW`: L, R, O), the tray's handles at L's and O's tips at `HOME`, R between them.

- The tray moves only while both L and O pinch its handles (one arm cannot carry it): it then moves with the
  mean of their tips' displacements since they took hold. A handle whose arm no longer pinches it (where it
  took it) is let go; a tray let go while lifted falls back onto its rack and is `dropped` (the task fails).
- The tray is lifted once it is `LIFT_M` or more from its rack. Only then is its underside reachable: R wipes
  while it holds the towel with its tip within `CAPTURE_M` of the underside spot (which moves with the tray).
- Success: wiped for `WIPE_S` in all, the tray back on its rack (within `DOWN_M`), never dropped.

`TrayHold` is the paper's TrayWipe regime on the same tray (its class docstring).
"""

from typing import ClassVar

import numpy as np

from .base import CAPTURE_M, HOME, ROW, Loose, TaskWorld, crossing, script_pose, script_tip, tip

TASK = "tray_wipe"
HANDLE_ARMS = ("L", "O")
TOWEL_MM = 42.0
LIFT_M = 0.05
DOWN_M = 0.01
WIPE_S = 0.5


class TrayWipe(TaskWorld):
    task = TASK
    episode_s = 20.0
    paper_episode_s = 60.0
    description = "Lift the tray with L and O, wipe its underside with R, put it back"
    bases = ROW
    objects: ClassVar[dict] = {"towel": [("pick_towel", "R", TOWEL_MM)]}  # the rack stays at L's and O's start
    milestone_flags = ("lifted", "wiped")
    mark_parts: ClassVar[dict] = {"underside_wiped": ("underside",)}

    def _layout(self) -> None:
        script = self.script
        self.handle_sites = {arm: tip(arm, HOME, ROW) for arm in HANDLE_ARMS}
        held = {arm: script_pose(script, arm, "wipe", 0.0) for arm in HANDLE_ARMS}  # where they hold it for the wipe
        lifted = np.mean([tip(arm, held[arm], ROW) - self.handle_sites[arm] for arm in HANDLE_ARMS], 0)
        self.underside_site = script_tip(script, "R", "wipe", bases=ROW) - lifted  # with the tray on its rack
        self.towel_site = crossing(script, "R", "pick_towel", TOWEL_MM, ROW)

    def _reset(self) -> None:
        self.loose = {"towel": Loose("towel", self.towel_site.copy(), TOWEL_MM)}
        self.offset = np.zeros(3)  # the tray's displacement from its rack (m)
        self.grips: dict[str, np.ndarray] | None = None  # while carried: each gripper's place on its handle (m)
        self.dropped = False
        self.wiped_s = 0.0

    @property
    def lifted(self) -> bool:
        return bool(np.linalg.norm(self.offset) >= LIFT_M)

    def parts(self) -> dict[str, np.ndarray]:
        handles = {f"handle_{arm.lower()}": site + self.offset for arm, site in self.handle_sites.items()}
        return {**super().parts(), **handles, "underside": self.underside_site + self.offset}

    def grasping(self, arm: str) -> bool:
        handle = self.handle_sites.get(arm)
        return super().grasping(arm) or (handle is not None and self.pinches(arm, handle + self.offset))

    def marks(self) -> dict[str, float]:
        return {"underside_wiped": min(self.wiped_s / WIPE_S, 1.0)}

    def _update(self, dt: float) -> None:
        grips = self.grips or dict.fromkeys(HANDLE_ARMS, np.zeros(3))  # a handle is held where it was taken
        held = [self.pinches(arm, self.handle_sites[arm] + self.offset + grips[arm]) for arm in HANDLE_ARMS]
        if all(held):
            if self.grips is None:  # where on its handle each gripper closed
                self.grips = {arm: self.tips[arm] - self.handle_sites[arm] - self.offset for arm in HANDLE_ARMS}
            moved = [self.tips[arm] - self.grips[arm] - self.handle_sites[arm] for arm in HANDLE_ARMS]
            self.offset = np.mean(moved, axis=0)
        else:
            self.grips = None
            if self.lifted:
                self.offset, self.dropped = np.zeros(3), True
        towel = self.holding("R")
        at_spot = np.linalg.norm(self.tips["R"] - (self.underside_site + self.offset)) < CAPTURE_M
        if towel is not None and towel.name == "towel" and self.lifted and at_spot:
            self.wiped_s += dt

    @property
    def flags(self) -> dict[str, float]:
        wiped = self.wiped_s >= WIPE_S
        down = np.linalg.norm(self.offset) < DOWN_M
        return {
            "tray_dx": float(self.offset[0]),
            "tray_dy": float(self.offset[1]),
            "tray_dz": float(self.offset[2]),
            "lifted": float(self.lifted),
            "dropped": float(self.dropped),
            "wiped": min(self.wiped_s / WIPE_S, 1.0),
            "success": float(wiped and down and not self.dropped),
        }


class TrayHold(TrayWipe):
    """TrayHold, the paper's TrayWipe regime: as TrayWipe, but L and O hold the tray steady (an annotated
    support) until R has wiped it, and success is the wipe done (`WIPE_S`) with the tray never dropped, lowered or
    not. R fetches and folds the towel first; nothing ties that to the lift, so retiming moves it into the
    support while the support, on the critical path, keeps its length."""

    task = "tray_hold"
    episode_s = 40.0
    paper_episode_s = 60.0
    description = "Lift the tray with L and O and hold it steady while R folds the towel and wipes its underside"

    @property
    def flags(self) -> dict[str, float]:
        return {**super().flags, "success": float(self.wiped_s >= WIPE_S and not self.dropped)}

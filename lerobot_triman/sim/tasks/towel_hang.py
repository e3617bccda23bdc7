"""TowelHang: O holds a hanger while L and R fold a towel and hang it on it; O hangs the hanger on the rear rail.

- The towel is held by its two corners: a corner is held while its arm pinches it (see `base`) and moves with the
  tip. It is folded once both corners are held within `FOLD_M` of each other.
- The hanger is a loose object O takes off its stand. When the last corner is let go, the towel hangs on the
  hanger if it is folded, O holds the hanger and the towel's middle is within `HANG_M` of it; it then moves with
  the hanger. Otherwise it falls back onto the table, unfolded.
- The hanger let go within `RAIL_M` (horizontally) of the rail hangs on it; elsewhere it lands on the table.
- Success: the folded towel on the hanger, the hanger on the rail.
"""

from typing import ClassVar

import numpy as np

from .base import Loose, TaskWorld, crossing, script_tip

HANGER_MM = 30.0
PINCH_RELEASE_MM = 15.0  # where the corners' contact is placed on `hang_towel`: the pinch opens there
FOLD_M = 0.10
HANG_M = 0.05
RAIL_M = 0.05
CORNERS = ("L", "R")


class TowelHang(TaskWorld):
    task = "towel_hang"
    episode_s = 35.0
    paper_episode_s = 80.0
    description = "Fold the towel with L and R and hang it on the hanger O holds, then O hangs it on the rail"
    objects: ClassVar[dict] = {
        "towel": [("grasp_towel", "L", None), ("grasp_towel", "R", None)],
        "hanger": [("pick_hanger", "O", HANGER_MM)],
        "hanging_spot": [
            ("carry_hanger", "O", None),
            ("hang_towel", "L", PINCH_RELEASE_MM),
            ("hang_towel", "R", PINCH_RELEASE_MM),
        ],
        "rail": [("hang_on_rail", "O", HANGER_MM)],
    }
    milestone_flags = ("folded", "hung")
    mark_parts: ClassVar[dict] = {"towel_folded": ("corner_l", "corner_r"), "towel_hung": ("corner_l", "corner_r")}

    def _layout(self) -> None:
        script = self.script
        self.corner_sites = {arm: script_tip(script, arm, "grasp_towel") for arm in CORNERS}
        self.hanger_site = crossing(script, "O", "pick_hanger", HANGER_MM)
        self.rail_site = crossing(script, "O", "hang_on_rail", HANGER_MM)

    def _reset(self) -> None:
        self.loose = {"hanger": Loose("hanger", self.hanger_site.copy(), HANGER_MM)}
        self.corners = {arm: site.copy() for arm, site in self.corner_sites.items()}
        self.corner_held = dict.fromkeys(CORNERS, False)
        self.folded = self.hung = False
        self.on_hanger: dict[str, np.ndarray] = {}  # while hung: each corner's place relative to the hanger (m)

    def on_release(self, obj: Loose) -> str:
        return "rail" if np.linalg.norm(obj.position[:2] - self.rail_site[:2]) < RAIL_M else "table"

    def parts(self) -> dict[str, np.ndarray]:
        corners = {f"corner_{arm.lower()}": self.corners[arm] for arm in CORNERS}
        return {**super().parts(), **corners, "rail": self.rail_site}

    def grasping(self, arm: str) -> bool:
        return super().grasping(arm) or self.corner_held.get(arm, False)

    def marks(self) -> dict[str, float]:
        return {"towel_folded": float(self.folded), "towel_hung": float(self.hung)}

    def _update(self, dt: float) -> None:
        hanger = self.loose["hanger"]
        if self.hung:
            self.corners = {arm: hanger.position + offset for arm, offset in self.on_hanger.items()}
            return
        was_held = any(self.corner_held.values())
        for arm in CORNERS:
            self.corner_held[arm] = self.pinches(arm, self.corners[arm])
            if self.corner_held[arm]:
                self.corners[arm] = self.tips[arm].copy()
        if all(self.corner_held.values()):
            self.folded = self.folded or np.linalg.norm(self.corners["L"] - self.corners["R"]) < FOLD_M
        if was_held and not any(self.corner_held.values()):
            self._let_go(hanger)

    def _let_go(self, hanger: Loose) -> None:
        """The last corner was let go: the towel hangs on the hanger, or falls back onto the table unfolded."""
        middle = np.mean(list(self.corners.values()), axis=0)
        over = np.linalg.norm(middle - hanger.position) < HANG_M
        if self.folded and hanger.held_by == "O" and over:
            self.hung = True
            self.on_hanger = {arm: corner - hanger.position for arm, corner in self.corners.items()}
        else:
            self.folded = False
            self.corners = {arm: site.copy() for arm, site in self.corner_sites.items()}

    @property
    def flags(self) -> dict[str, float]:
        on_rail = self.loose["hanger"].landed == "rail"
        return {
            "folded": float(self.folded),
            "hung": float(self.hung),
            "hanger_on_rail": float(on_rail),
            "success": float(self.hung and on_rail),
        }

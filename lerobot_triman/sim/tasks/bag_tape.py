"""BagTape: L and O hold a bag open by its rims while R drops a roll of tape into it.

- A rim is held while its arm pinches it (see `base`); a held rim moves with the tip, a rim let go falls back to
  where it lay (`rim_sites`).
- The bag is open only while both rims are held and pulled apart to their open positions (`open_sites`, within
  `CAPTURE_M`): one arm alone, or the rims not pulled apart, leaves it shut.
- The tape let go within `MOUTH_M` (horizontally) of the bag's mouth falls in only while the bag is open;
  otherwise it lands on the table.
- Success: the tape in the bag.
"""

from typing import ClassVar

import numpy as np

from .base import CAPTURE_M, Loose, TaskWorld, crossing, script_tip

TASK = "bag_tape"
RIM_ARMS = ("L", "O")
TAPE_MM = 36.0
MOUTH_M = 0.05


class BagTape(TaskWorld):
    task = TASK
    episode_s = 18.0
    description = "Hold the bag open with L and O, drop the tape into it with R"
    objects: ClassVar[dict] = {
        "tape": [("pick_tape", "R", TAPE_MM)],
        "bag": [("grasp_bag", "L", None), ("grasp_bag", "O", None), ("insert_tape", "R", TAPE_MM)],
    }
    milestone_flags = ("rim_l_held", "rim_o_held", "bag_open")

    def _layout(self) -> None:
        script = self.script
        self.rim_sites = {arm: script_tip(script, arm, "grasp_bag") for arm in RIM_ARMS}
        self.open_sites = {arm: script_tip(script, arm, "open_bag") for arm in RIM_ARMS}
        self.tape_site = crossing(script, "R", "pick_tape", TAPE_MM)
        self.mouth = crossing(script, "R", "insert_tape", TAPE_MM)

    def _reset(self) -> None:
        self.loose = {"tape": Loose("tape", self.tape_site.copy(), TAPE_MM)}
        self.rims = {arm: site.copy() for arm, site in self.rim_sites.items()}
        self.rim_held = dict.fromkeys(RIM_ARMS, False)

    @property
    def bag_open(self) -> bool:
        return all(
            self.rim_held[arm] and np.linalg.norm(self.rims[arm] - self.open_sites[arm]) < CAPTURE_M for arm in RIM_ARMS
        )

    def on_release(self, obj: Loose) -> str:
        into = np.linalg.norm(obj.position[:2] - self.mouth[:2]) < MOUTH_M and self.bag_open
        return "bag" if into else "table"

    def parts(self) -> dict[str, np.ndarray]:
        return {**super().parts(), "rim_l": self.rims["L"], "rim_o": self.rims["O"]}

    def grasping(self, arm: str) -> bool:
        return super().grasping(arm) or self.rim_held.get(arm, False)

    def _update(self, dt: float) -> None:
        for arm in RIM_ARMS:
            self.rim_held[arm] = self.pinches(arm, self.rims[arm])
            self.rims[arm] = self.tips[arm].copy() if self.rim_held[arm] else self.rim_sites[arm].copy()

    @property
    def flags(self) -> dict[str, float]:
        return {
            "rim_l_held": float(self.rim_held["L"]),
            "rim_o_held": float(self.rim_held["O"]),
            "bag_open": float(self.bag_open),
            "success": float(self.loose["tape"].landed == "bag"),
        }

"""A container two arms hold open by its rims while the third drops an item into it (BagTape, ToteCards).

- A rim is held while its arm pinches it (see `base`); a held rim moves with the tip, a rim let go falls back to
  where it lay (`rim_sites`).
- The container is open only while both rims are held and pulled apart to their open positions (`open_sites`,
  within `CAPTURE_M`): one arm alone, or the rims not pulled apart, leaves it shut.
- The item let go within `MOUTH_M` (horizontally) of the mouth falls in only while the container is open;
  otherwise it lands on the table.
- Success: the item in the container (it stays in once the rims are let go).

A subclass names its container, item and arms, and the script's segments that touch them (`GRASP`, `OPEN`,
`PICK`, `INSERT`: the rims' sites are where `GRASP` ends, the open positions where `OPEN` ends).
"""

from typing import ClassVar

import numpy as np

from .base import CAPTURE_M, Loose, TaskWorld, crossing, script_tip

MOUTH_M = 0.05


class HeldOpen(TaskWorld):
    CONTAINER: ClassVar[str]
    ITEM: ClassVar[str]
    ITEM_MM: ClassVar[float]
    RIM_ARMS: ClassVar[tuple[str, str]]
    ITEM_ARM: ClassVar[str]
    GRASP: ClassVar[str]
    OPEN: ClassVar[str]
    PICK: ClassVar[str]
    INSERT: ClassVar[str]

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        rims = [(cls.GRASP, arm, None) for arm in cls.RIM_ARMS]
        cls.objects = {
            cls.ITEM: [(cls.PICK, cls.ITEM_ARM, cls.ITEM_MM)],
            cls.CONTAINER: [*rims, (cls.INSERT, cls.ITEM_ARM, cls.ITEM_MM)],
        }
        cls.milestone_flags = (*(f"rim_{arm.lower()}_held" for arm in cls.RIM_ARMS), f"{cls.CONTAINER}_open")

    def _layout(self) -> None:
        script = self.script
        self.rim_sites = {arm: script_tip(script, arm, self.GRASP, bases=self.bases) for arm in self.RIM_ARMS}
        self.open_sites = {arm: script_tip(script, arm, self.OPEN, bases=self.bases) for arm in self.RIM_ARMS}
        self.item_site = crossing(script, self.ITEM_ARM, self.PICK, self.ITEM_MM, self.bases)
        self.mouth = crossing(script, self.ITEM_ARM, self.INSERT, self.ITEM_MM, self.bases)

    def _reset(self) -> None:
        self.loose = {self.ITEM: Loose(self.ITEM, self.item_site.copy(), self.ITEM_MM)}
        self.rims = {arm: site.copy() for arm, site in self.rim_sites.items()}
        self.rim_held = dict.fromkeys(self.RIM_ARMS, False)

    @property
    def is_open(self) -> bool:
        return all(
            self.rim_held[arm] and np.linalg.norm(self.rims[arm] - self.open_sites[arm]) < CAPTURE_M
            for arm in self.RIM_ARMS
        )

    def on_release(self, obj: Loose) -> str:
        into = np.linalg.norm(obj.position[:2] - self.mouth[:2]) < MOUTH_M and self.is_open
        return self.CONTAINER if into else "table"

    def parts(self) -> dict[str, np.ndarray]:
        return {**super().parts(), **{f"rim_{arm.lower()}": self.rims[arm] for arm in self.RIM_ARMS}}

    def grasping(self, arm: str) -> bool:
        return super().grasping(arm) or self.rim_held.get(arm, False)

    def _update(self, dt: float) -> None:
        for arm in self.RIM_ARMS:
            self.rim_held[arm] = self.pinches(arm, self.rims[arm])
            self.rims[arm] = self.tips[arm].copy() if self.rim_held[arm] else self.rim_sites[arm].copy()

    @property
    def flags(self) -> dict[str, float]:
        return {
            **{f"rim_{arm.lower()}_held": float(self.rim_held[arm]) for arm in self.RIM_ARMS},
            f"{self.CONTAINER}_open": float(self.is_open),
            "success": float(self.loose[self.ITEM].landed == self.CONTAINER),
        }

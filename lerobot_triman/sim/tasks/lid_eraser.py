"""LidEraser: O opens a box's lid, L and R each put an eraser in the box, O closes the lid.

- The lid opens when O's tip reaches its handle (`lid_closed_handle`) and stays open (a hinge detent) until O's
  tip reaches the handle in its open position (`lid_open_handle`), which closes it.
- An eraser let go over the box (its footprint: both placing points, 5 cm margin) falls in only while the lid
  is open; over the closed lid it stays on the lid (and slides off when the lid opens).
- Success: both erasers in the box and the lid closed.
"""

from typing import ClassVar

import numpy as np

from .base import CAPTURE_M, Loose, TaskWorld, crossing, script_tip

TASK = "lid_eraser"
ERASER_MM = 42.0
BOX_MARGIN_M = 0.05


class LidEraser(TaskWorld):
    task = TASK
    episode_s = 25.0
    paper_episode_s = 70.0
    description = "Open the box, put both erasers in it, close the lid"
    objects: ClassVar[dict] = {
        "eraser_l": [("eraser_l", "L", ERASER_MM)],
        "eraser_r": [("eraser_r", "R", ERASER_MM)],
        "box": [("lid", "O", None), ("place_l", "L", ERASER_MM), ("place_r", "R", ERASER_MM), ("close", "O", None)],
    }
    milestone_flags = ("lid_open", "erasers_in_box")

    def _layout(self) -> None:
        script = self.script
        self.eraser_sites = {
            "eraser_l": crossing(script, "L", "eraser_l", ERASER_MM),
            "eraser_r": crossing(script, "R", "eraser_r", ERASER_MM),
        }
        drops = np.stack([crossing(script, "L", "place_l", ERASER_MM), crossing(script, "R", "place_r", ERASER_MM)])
        self.box = (drops[:, :2].min(axis=0) - BOX_MARGIN_M, drops[:, :2].max(axis=0) + BOX_MARGIN_M)  # x, y
        self.lid_closed_handle = script_tip(script, "O", "lid")
        self.lid_open_handle = script_tip(script, "O", "close")

    def _reset(self) -> None:
        self.loose = {name: Loose(name, site.copy(), ERASER_MM) for name, site in self.eraser_sites.items()}
        self.lid_open = False

    def over_box(self, point: np.ndarray) -> bool:
        return bool(np.all(self.box[0] <= point[:2]) and np.all(point[:2] <= self.box[1]))

    def on_release(self, obj: Loose) -> str:
        if not self.over_box(obj.position):
            return "table"
        return "box" if self.lid_open else "lid"

    def parts(self) -> dict[str, np.ndarray]:
        handle = self.lid_open_handle if self.lid_open else self.lid_closed_handle
        return {**super().parts(), "lid_handle": handle}

    def _update(self, dt: float) -> None:
        handle = self.lid_open_handle if self.lid_open else self.lid_closed_handle
        if np.linalg.norm(self.tips["O"] - handle) < CAPTURE_M:
            self.lid_open = not self.lid_open
            for obj in self.loose.values():
                if obj.landed == "lid":
                    obj.landed = "table"

    @property
    def flags(self) -> dict[str, float]:
        inside = [obj.landed == "box" for obj in self.loose.values()]
        return {
            "lid_open": float(self.lid_open),
            "erasers_in_box": sum(inside) / len(inside),
            "success": float(all(inside) and not self.lid_open),
        }

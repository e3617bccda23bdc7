"""BinTowel: O stages a green bin on a white one while L and R transfer towels into it.

- One towel starts inside the white bin (L takes it out), the other on the table beside R. A towel is folded once
  its arm has turned its wrist (J6) by `FOLD_DEG` or more since it took it.
- The green bin (a loose object O carries) let go within `ON_M` (horizontally) of the white bin lands on it only
  while the white bin is empty; otherwise it lands on the table.
- A towel let go within `INTO_M` (horizontally) of the green bin falls in only while the green bin is on the white
  one and the towel is folded; otherwise it lands on the table.
- Success: the green bin on the white one, both towels in it.
"""

from typing import ClassVar

import numpy as np

from .base import Loose, TaskWorld, crossing

TOWEL_MM = 30.0
GREEN_MM = 45.0
FOLD_DEG = 45.0
ON_M = 0.05
INTO_M = 0.07
TOWELS = {"towel_l": "L", "towel_r": "R"}  # towel -> the arm that takes it


class BinTowel(TaskWorld):
    task = "bin_towel"
    episode_s = 30.0
    paper_episode_s = 80.0
    description = "Stage the green bin on the white one with O, put both towels into it with L and R"
    objects: ClassVar[dict] = {
        "white_bin": [
            ("take_towels", "L", TOWEL_MM),
            ("stage_green", "O", GREEN_MM),
            ("drop_towels", "L", TOWEL_MM),
            ("drop_towels", "R", TOWEL_MM),
        ],
        "green_bin": [("pick_green", "O", GREEN_MM)],
        "towel_r": [("take_towels", "R", TOWEL_MM)],
    }
    milestone_flags = ("white_empty", "green_on_white", "towels_in_green")
    mark_parts: ClassVar[dict] = {f"{name}_folded": (name,) for name in TOWELS}

    def _layout(self) -> None:
        script = self.script
        self.towel_sites = {name: crossing(script, arm, "take_towels", TOWEL_MM) for name, arm in TOWELS.items()}
        self.green_site = crossing(script, "O", "pick_green", GREEN_MM)
        self.white_site = crossing(script, "O", "stage_green", GREEN_MM)  # where O lets the green bin go over it

    def _reset(self) -> None:
        self.loose = {name: Loose(name, site.copy(), TOWEL_MM) for name, site in self.towel_sites.items()}
        self.loose["towel_l"].landed = "white_bin"
        self.loose["green_bin"] = Loose("green_bin", self.green_site.copy(), GREEN_MM)
        self.taken_at: dict[str, float] = {}  # towel -> its holder's J6 when it took it (deg)
        self.folded = dict.fromkeys(TOWELS, False)

    def near(self, point: np.ndarray, target: np.ndarray, radius: float) -> bool:
        return bool(np.linalg.norm(point[:2] - target[:2]) < radius)

    def on_release(self, obj: Loose) -> str:
        if obj.name == "green_bin":
            empty = all(o.landed != "white_bin" for o in self.loose.values())
            return "white_bin" if empty and self.near(obj.position, self.white_site, ON_M) else "table"
        green = self.loose["green_bin"]
        into = green.landed == "white_bin" and self.folded[obj.name] and self.near(obj.position, green.position, INTO_M)
        return "green_bin" if into else "table"

    def parts(self) -> dict[str, np.ndarray]:
        return {**super().parts(), "white_bin": self.white_site}

    def marks(self) -> dict[str, float]:
        return {f"{name}_folded": float(done) for name, done in self.folded.items()}

    def _update(self, dt: float) -> None:
        for name in TOWELS:
            holder = self.loose[name].held_by
            if holder is None:
                self.taken_at.pop(name, None)
                continue
            wrist = float(self.poses[holder][5])
            taken = self.taken_at.setdefault(name, wrist)
            self.folded[name] = self.folded[name] or abs(wrist - taken) >= FOLD_DEG

    @property
    def flags(self) -> dict[str, float]:
        towels = [self.loose[name].landed == "green_bin" for name in TOWELS]
        green_on_white = self.loose["green_bin"].landed == "white_bin"
        return {
            "white_empty": float(self.loose["towel_l"].landed != "white_bin"),
            "green_on_white": float(green_on_white),
            "towels_in_green": sum(towels) / len(towels),
            "success": float(green_on_white and all(towels)),
        }

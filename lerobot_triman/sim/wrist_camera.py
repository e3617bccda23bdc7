"""A wrist camera drawn from a task world: what one arm's wrist sees of the task's parts, for image policies.

The picture looks down along the arm's tip: the image centre is the tip, right is world +y, up is world +x, the
edges are `VIEW_M` away (a farther part is out of view and not drawn, as in the wrist view's numbers). Each
part is a disc in its own colour, larger the higher it is above the tip; the two gripper fingers are drawn
apart by the opening (mm), and filled in white while the arm grasps something.
"""

import cv2
import numpy as np

from .tasks.base import VIEW_M, in_view

PALETTE = ((240, 200, 40), (60, 200, 240), (230, 80, 200), (120, 230, 90), (250, 130, 60))  # RGB, by part index


def render_wrist_camera(world, arm: str, height: int, width: int, tint: tuple) -> np.ndarray:
    """An (height, width, 3) uint8 RGB picture of `world`'s parts from `arm`'s wrist (see the module)."""
    image = np.empty((height, width, 3), np.uint8)
    image[:] = (np.asarray(tint, np.float64) * 0.35).astype(np.uint8)
    centre, scale = np.array([width / 2, height / 2]), min(height, width) / 2 / VIEW_M
    for index, position in enumerate(world.parts().values()):
        if not in_view(position, world.tips[arm]):
            continue
        offset = np.asarray(position, np.float64) - world.tips[arm]
        u, v = centre + scale * np.array([offset[1], -offset[0]])
        radius = max(2, round(min(height, width) / 16 * (1 + float(np.clip(offset[2] / VIEW_M, -0.8, 1.0)))))
        cv2.circle(image, (round(u), round(v)), radius, PALETTE[index % len(PALETTE)], -1, cv2.LINE_AA)
    spread = 2 + float(np.clip(world.openings[arm], 0, 80)) / 80 * width / 6
    color = (255, 255, 255) if world.grasping(arm) else (30, 30, 30)
    for side in (-1, 1):
        x = round(centre[0] + side * spread)
        cv2.line(image, (x, round(centre[1] - height / 10)), (x, round(centre[1] + height / 10)), color, 2)
    return image

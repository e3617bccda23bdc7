"""A synthetic arm-centric camera image drawn from an arm's joint state, so videos show the arm's motion.

Convention: joints in degrees (Piper J1..J6), gripper opening in millimetres. The picture is a side view of a
planar chain (J2, J3, J5 bend it; J1 swings the backdrop; J4 and J6 rotate a wrist marker) with the two gripper
fingers drawn apart by the opening.
"""

import cv2
import numpy as np

LINKS = (0.36, 0.30, 0.14)  # of the image height


def render_arm_view(joints_deg: np.ndarray, gripper_mm: float, height: int, width: int, tint: tuple) -> np.ndarray:
    """An (height, width, 3) uint8 RGB picture of one arm's pose."""
    j = np.radians(np.asarray(joints_deg, dtype=np.float64))
    image = np.empty((height, width, 3), dtype=np.uint8)
    shade = 0.55 + 0.25 * np.cos(j[0])
    image[:] = (np.asarray(tint, dtype=np.float64) * shade).astype(np.uint8)
    x, y = width * 0.5, height * 0.92
    angle = -np.pi / 2
    points = [(x, y)]
    for length, bend in zip(LINKS, (j[1] - np.pi / 4, j[2] + np.pi / 3, j[4]), strict=True):
        angle += bend
        x += length * height * np.cos(angle)
        y += length * height * np.sin(angle)
        points.append((x, y))
    pts = np.round(points).astype(np.int32)
    cv2.polylines(image, [pts], False, (240, 240, 240), max(1, height // 40), cv2.LINE_AA)
    for px, py in pts:
        cv2.circle(image, (int(px), int(py)), max(1, height // 50), (30, 30, 30), -1, cv2.LINE_AA)
    tip, normal = pts[-1].astype(np.float64), np.array([-np.sin(angle), np.cos(angle)])
    spread = (2 + float(np.clip(gripper_mm, 0, 80)) / 80 * 0.12 * height) * normal
    for side in (-1, 1):
        root = tip + side * spread
        end = root + 0.07 * height * np.array([np.cos(angle), np.sin(angle)])
        cv2.line(
            image,
            tuple(np.round(root).astype(int)),
            tuple(np.round(end).astype(int)),
            (250, 200, 40),
            max(1, height // 60),
            cv2.LINE_AA,
        )
    wrist = (int(width * 0.12), int(height * 0.12))
    marker = (int(wrist[0] + 0.08 * height * np.cos(j[3] + j[5])), int(wrist[1] + 0.08 * height * np.sin(j[3] + j[5])))
    cv2.line(image, wrist, marker, (255, 255, 255), max(1, height // 60), cv2.LINE_AA)
    return image

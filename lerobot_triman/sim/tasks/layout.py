"""Object layouts drawn per episode: each of a task's objects moved by a few centimetres, and the script's motions
moved with it, so the scripted operator still reaches every object where it now lies (and, from wherever the arms
start, `aimed`: the operator looks at the objects).

A task names, per object, the places of the script that touch it (`TaskWorld.objects`): a segment, an arm and
where along the segment the contact is (its peak, or where the gripper opening passes an object's width). An
object moved by `delta` (m, world frame) moves each of its places by `delta`: that arm's offset of that segment
changes in J1..J3 (inverse kinematics: Gauss-Newton on the Piper's forward kinematics). The task world then
derives every site from the shifted script, as it does from the nominal one.
"""

import dataclasses

import numpy as np

from .base import HIGH, LOW, script_pose, tip

IK_JOINTS = slice(0, 3)
IK_STEP_DEG = 1e-3


def reach(arm: str, pose: np.ndarray, target: np.ndarray, bases, iterations: int = 8) -> np.ndarray:
    """`pose` (J1..J6 deg, gripper mm) with J1..J3 changed so the arm's tip is at `target` (m); the other joints
    kept. Raises ValueError when the target is out of reach (residual above 1 mm)."""
    pose = np.asarray(pose, dtype=np.float64).copy()
    for _ in range(iterations):
        error = target - tip(arm, pose, bases)
        if np.linalg.norm(error) < 1e-5:
            break
        jacobian = np.empty((3, 3))
        for j in range(3):
            nudged = pose.copy()
            nudged[j] += IK_STEP_DEG
            jacobian[:, j] = (tip(arm, nudged, bases) - tip(arm, pose, bases)) / IK_STEP_DEG
        pose[IK_JOINTS] += np.linalg.lstsq(jacobian, error, rcond=None)[0]
    if np.linalg.norm(target - tip(arm, pose, bases)) > 1e-3 or np.any(pose < LOW) or np.any(pose > HIGH):
        raise ValueError(f"{arm}'s tip cannot reach {np.round(target, 3).tolist()} m")
    return pose


def contact_share(script, arm: str, segment_id: str, width_mm: float | None, start=None) -> float:
    """How far (0..1] along the segment's pose change its contact is: 1 at the peak, else where the gripper
    opening passes `width_mm`."""
    if width_mm is None:
        return 1.0
    segment = next(s for s in script if s.id == segment_id)
    opening = script_pose(script, arm, segment_id, 0.0, start)[-1]
    return (width_mm - opening) / segment.offset_of(arm)[-1]


def contact(script, arm: str, segment_id: str, width_mm: float | None, bases, start=None) -> np.ndarray:
    """Where the arm's tip touches the object in that segment (m), the arms starting at `start` (default HOME)."""
    share = contact_share(script, arm, segment_id, width_mm, start)
    return tip(arm, script_pose(script, arm, segment_id, share, start), bases)


def move_contact(script, arm, segment_id, width_mm, target: np.ndarray, bases, start=None) -> tuple:
    """The script with one contact at `target` (m): that arm's offset of that segment changed in J1..J3."""
    share = contact_share(script, arm, segment_id, width_mm, start)
    at = script_pose(script, arm, segment_id, share, start)
    moved = reach(arm, at, target, bases)
    segment = next(s for s in script if s.id == segment_id)
    offset = np.asarray(segment.offset_of(arm), dtype=np.float64)
    offset[IK_JOINTS] += (moved - at)[IK_JOINTS] / share
    offsets = {**dict(segment.arm_offsets), arm: tuple(offset.tolist())}
    changed = dataclasses.replace(segment, arm_offsets=tuple(sorted(offsets.items())))
    return tuple(changed if s.id == segment_id else s for s in script)


def shifted_script(script, objects: dict, deltas: dict[str, np.ndarray], bases, start=None) -> tuple:
    """`script` with each object's contacts (`objects`: name -> [(segment id, arm, width mm or None)]) at their
    places in `script` (from `HOME`) plus that object's delta (m), performed from `start` (default `HOME`).
    Contacts are moved in script order: a later segment starts from the moved pose of an earlier support, and is
    solved from there."""
    order = {s.id: i for i, s in enumerate(script)}
    moves = []
    for name, places in objects.items():
        for segment_id, arm, width_mm in places:
            target = contact(script, arm, segment_id, width_mm, bases) + deltas[name]
            moves.append((order[segment_id], segment_id, arm, width_mm, target))
    for _, segment_id, arm, width_mm, target in sorted(moves, key=lambda move: move[0]):
        script = move_contact(script, arm, segment_id, width_mm, target, bases, start)
    return tuple(script)


def aimed(script, objects: dict, bases, start: dict[str, np.ndarray]) -> tuple:
    """`script` as performed from the arms' `start` poses (arm -> pose) instead of `HOME`, its contacts solved to
    stay where `script` puts them: what an operator who sees the objects does."""
    return shifted_script(script, objects, dict.fromkeys(objects, np.zeros(3)), bases, start)


def draw_deltas(objects, rng: np.random.Generator, jitter_m: float) -> dict[str, np.ndarray]:
    """Each object's displacement on the table: x and y uniform within ±`jitter_m` (m), z unchanged."""
    return {name: np.array([*rng.uniform(-jitter_m, jitter_m, 2), 0.0]) for name in objects}

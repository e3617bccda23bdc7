"""Reading what a proposal needs from a LeRobotDataset: each arm's commands, the mode trace, fingerprints, frames.

Each arm's channels are the `action` entries the arm map gives it (`left_joint_1.pos` ... `left_gripper.pos`);
entries whose name contains "gripper" are millimetres, the others degrees, as `triman_piper` records them. The
`teleop.mode` trace (0 = LR, 1 = LO, 2 = RO, written by `lerobot-triman-record`) is used where present.
"""

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_triman.processors.dats.arm_map import ArmMap, assign_arms
from lerobot_triman.processors.dats.source import (
    Source,
    actions_fingerprint,
    episode_fingerprint,
    episode_rows,
    source_dataset,
)
from lerobot_triman.teleoperators.triman_pairwise.switching import MODE_FEATURE, MODES

from .propose import ArmStream, EpisodeData


class RecordingError(ValueError):
    """The dataset lacks what a proposal needs; the message says what and how to fix it."""


@dataclass(frozen=True)
class Channels:
    """Which `action` entries belong to each arm, and which of those are grippers."""

    columns: dict[str, np.ndarray]
    is_gripper: dict[str, np.ndarray]


def arm_channels(source: Source, arm_map: ArmMap) -> Channels:
    spec = source.meta.features.get("action")
    if spec is None:
        raise RecordingError("the dataset has no 'action' feature: the proposal reads each arm's commands from it")
    arms_of = assign_arms({"action": spec}, arm_map).vectors["action"]
    names = spec.get("names") or []
    columns, grippers, missing = {}, {}, []
    for arm in arm_map.arms:
        index = np.array([i for i, a in enumerate(arms_of) if a == arm], dtype=int)
        if not index.size:
            missing.append(arm)
            continue
        columns[arm] = index
        grippers[arm] = np.array(["gripper" in str(names[i]) if i < len(names) else False for i in index])
    if missing:
        raise RecordingError(
            f"no 'action' entries for arm(s) {missing} (entries: {names[:6]}...). Fix: give --arm-map with the "
            "prefixes your robot's feature names use, e.g. L=left_,R=right_,O=aux_"
        )
    return Channels(columns, grippers)


def read_episodes(source: Source, arm_map: ArmMap, episodes: list[int]) -> Iterator[EpisodeData]:
    """The selected episodes' commands per arm, mode trace and fingerprint, one at a time (a caller that keeps
    only what it derives from each holds one episode's arrays at once, whatever the dataset's size)."""
    channels = arm_channels(source, arm_map)
    dataset = source_dataset(source)
    has_mode = MODE_FEATURE in source.meta.features
    for index in episodes:
        rows = episode_rows(dataset, index)
        action = np.asarray(rows["action"], dtype=np.float64)
        pairs = None
        if has_mode:
            pairs = [frozenset(MODES[int(m)]) for m in np.asarray(rows[MODE_FEATURE]).reshape(-1)]
        arms = {arm: ArmStream(action[:, channels.columns[arm]], channels.is_gripper[arm]) for arm in arm_map.arms}
        fingerprint = actions_fingerprint(np.asarray(rows["action"]))
        timestamps = np.asarray(rows["timestamp"], dtype=np.float64).reshape(-1)
        yield EpisodeData(index, source.fps, arms, pairs, fingerprint, timestamps)


def fingerprints(source: Source) -> dict[int, dict[str, object]]:
    """Every episode's fingerprint, by episode index."""
    dataset = source_dataset(source)
    return {index: episode_fingerprint(dataset, index) for index in source.facts}


def contact_sheets(source: Source, index: int, frames_per_second: float) -> list[tuple[str, list[dict]]]:
    """Per camera, LeRobot's contact-sheet image blocks of one episode at `frames_per_second`, times burnt in."""
    import torch
    from lerobot.annotations.steerable_pipeline.frames import to_contact_sheet_blocks

    cameras = source.meta.camera_keys
    if not cameras:
        return []
    dataset = LeRobotDataset(source.meta.repo_id, root=source.meta.root, episodes=[index], video_backend="pyav")
    step = max(1, round(source.fps / frames_per_second))
    samples = range(0, source.facts[index].num_samples, step)
    frames: dict[str, list] = {camera: [] for camera in cameras}
    for k in samples:
        item = dataset[k]
        for camera in cameras:
            frames[camera].append((item[camera] * 255).round().to(torch.uint8))
    times = [k / source.fps for k in samples]
    return [(camera, to_contact_sheet_blocks(frames[camera], times)) for camera in cameras]

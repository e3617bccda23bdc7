"""Test settings: offline, no user caches touched; small datasets written with LeRobot's own writer."""

import os
import tempfile

_HOME = tempfile.mkdtemp(prefix="triman-tests-")
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ.setdefault("HF_LEROBOT_HOME", os.path.join(_HOME, "lerobot"))
os.environ.setdefault("HF_LEROBOT_CALIBRATION", os.path.join(_HOME, "calibration"))
os.environ.setdefault("WANDB_MODE", "disabled")

import json  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

ARM_PREFIXES = {"L": "left_", "R": "right_", "O": "aux_"}
JOINTS = [f"joint_{i}.pos" for i in range(1, 7)] + ["gripper.pos"]
STATE_NAMES = [prefix + j for prefix in ARM_PREFIXES.values() for j in JOINTS]


def tri_arm_features(image_shape=(24, 32, 3), cameras=("left_wrist", "right_wrist", "aux_wrist"), extra=None):
    features = {
        "observation.state": {"dtype": "float32", "shape": (21,), "names": STATE_NAMES},
        "action": {"dtype": "float32", "shape": (21,), "names": STATE_NAMES},
    }
    for cam in cameras:
        features[f"observation.images.{cam}"] = {
            "dtype": "video",
            "shape": image_shape,
            "names": ["height", "width", "channels"],
        }
    features.update(extra or {})
    return features


def write_dataset(root: Path, lengths, *, fps=50, tasks=None, features=None, repo_id="local/raw"):
    """A LeRobotDataset with one episode per entry of `lengths` (frames). Values encode (episode, arm, frame)."""
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = features or tri_arm_features()
    ds = LeRobotDataset.create(
        repo_id,
        fps,
        features,
        root=root,
        robot_type="triman_piper",
        rgb_encoder=RGBEncoderConfig(vcodec="h264", preset="ultrafast"),
    )
    for ep, length in enumerate(lengths):
        task = (tasks or ["lid eraser"])[ep % len(tasks or ["lid eraser"])]
        for t in range(length):
            frame = {"task": task}
            for key, spec in features.items():
                if spec["dtype"] == "video":
                    frame[key] = np.full(spec["shape"], (t * 3 + ep) % 256, dtype=np.uint8)
                elif spec["dtype"] == "float32":
                    frame[key] = np.arange(spec["shape"][0], dtype=np.float32) * 1000 + t + ep * 1e5
                else:
                    frame[key] = np.zeros(spec["shape"], dtype=spec["dtype"])
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    return root


def write_sidecar(root: Path, episodes: list[dict]) -> Path:
    path = root / "meta" / "dats" / "annotations.jsonl"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(e) + "\n" for e in episodes), encoding="utf-8")
    return path


def lid_eraser_episode(index=0):
    """The README's LidEraser example: O positions the lid while L and R fetch erasers, then they place them."""
    return {
        "episode_index": index,
        "segments": [
            {
                "id": "lid",
                "arms": ["O"],
                "start": 0.84,
                "end": 3.20,
                "after": [],
                "label": "O positions the lid",
            },
            {"id": "eraser_l", "arms": ["L"], "start": 3.40, "end": 4.50, "after": []},
            {"id": "eraser_r", "arms": ["R"], "start": 4.50, "end": 5.60, "after": []},
            {"id": "place_l", "arms": ["L"], "start": 5.60, "end": 6.50, "after": ["lid", "eraser_l"]},
            {
                "id": "place_r",
                "arms": ["R"],
                "start": 6.50,
                "end": 7.40,
                "after": ["lid", "eraser_r", "place_l"],
            },
        ],
    }


@pytest.fixture(scope="session")
def raw_dataset(tmp_path_factory):
    """Three 8 s episodes (400 frames at 50 fps), two tasks, annotated."""
    root = tmp_path_factory.mktemp("datasets") / "raw"
    write_dataset(root, [400, 400, 400], tasks=["lid eraser", "lid eraser", "bag tape"])
    write_sidecar(root, [lid_eraser_episode(i) for i in range(3)])
    return root

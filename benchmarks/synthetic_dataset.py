"""A synthetic LidEraser-shaped dataset for the benchmarks, written directly with LeRobot's writer (recording 640x480
cameras in real time would not keep 50 Hz on a small machine): smooth per-arm motions on the recorded segments,
cameras drawn from the poses, and the annotation sidecar with fingerprints. `cached` keeps generated datasets
under a key of this code."""

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scaling
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_triman.piper_spec import FEATURES, REST_POSE
from lerobot_triman.processors.dats.rewrite import wait_for_encoder_room
from lerobot_triman.processors.dats.source import SIDECAR_RELPATH, actions_fingerprint
from lerobot_triman.sim import arm_view
from lerobot_triman.sim.world import TINTS

FPS = 50
IMAGE = (96, 128, 3)
ARMS = {"L": "left_", "R": "right_", "O": "aux_"}
TASK = "Put both erasers in the box and close the lid"
REST = np.array([REST_POSE[f] for f in FEATURES])
# id, arms, raw start / end (s), predecessors, label, pose offset at the segment's middle (deg / mm)
SEGMENTS = [
    ("lid", "O", 0.6, 4.2, [], "O lifts and positions the lid", [25, 45, -40, 10, 30, 0, 50]),
    ("eraser_l", "L", 6.5, 8.6, [], "L picks up its eraser", [-30, 50, -50, 0, 20, 15, 45]),
    ("eraser_r", "R", 8.8, 10.8, [], "R picks up its eraser", [30, 50, -50, 0, 20, -15, 45]),
    ("place_l", "L", 11.1, 12.8, ["lid", "eraser_l"], "L places its eraser in the box", [10, 40, -45, 0, 35, 0, 40]),
    (
        "place_r",
        "R",
        13.1,
        14.9,
        ["lid", "eraser_r", "place_l"],
        "R places its eraser in the box",
        [-10, 40, -45, 0, 35, 0, 40],
    ),
    ("close", "O", 17.1, 19.1, ["place_l", "place_r"], "O closes the lid", [-20, 35, -30, 0, 25, 0, -5]),
]
EPISODE_S = 20.0


def features(image: tuple = IMAGE) -> dict:
    names = [prefix + j for prefix in ARMS.values() for j in FEATURES]
    spec = {
        "observation.state": {"dtype": "float32", "shape": (21,), "names": names},
        "action": {"dtype": "float32", "shape": (21,), "names": names},
    }
    for prefix in ARMS.values():
        spec[f"observation.images.{prefix}wrist"] = {
            "dtype": "video",
            "shape": image,
            "names": ["height", "width", "channels"],
        }
    return spec


def min_jerk(u: np.ndarray) -> np.ndarray:
    return u**3 * (10 - 15 * u + 6 * u**2)


def episode_plan(rng: np.random.Generator, stretch: float = 1.0) -> list[dict]:
    """Segment times (scaled by `stretch`) with operator timing noise: nobody repeats a demonstration exactly."""
    shift, plan = 0.0, []
    for sid, arms, start, end, after, label, _ in SEGMENTS:
        shift += rng.uniform(-0.1, 0.1)
        plan.append(
            {
                "id": sid,
                "arms": list(arms),
                "start": round(start * stretch + shift, 2),
                "end": round(end * stretch + shift + rng.uniform(-0.2, 0.2), 2),
                "after": after,
                "label": label,
            }
        )
    return plan


def trajectories(plan: list[dict], num_frames: int, rng: np.random.Generator) -> np.ndarray:
    """Commanded joints (num_frames, 3 arms, 7): each segment goes out to its pose and back, held in between."""
    t = np.arange(num_frames) / FPS
    command = np.tile(REST, (num_frames, 3, 1))
    for (_, arms, *_, offset), seg in zip(SEGMENTS, plan, strict=True):
        arm = list(ARMS).index(arms)
        phase = np.clip((t - seg["start"]) / (seg["end"] - seg["start"]), 0, 1)
        bump = min_jerk(np.clip(2 * phase, 0, 1)) - min_jerk(np.clip(2 * phase - 1, 0, 1))
        command[:, arm, :] += bump[:, None] * (np.asarray(offset) * rng.uniform(0.85, 1.15))
    return command


def write_synthetic_dataset(
    root: Path,
    repo_id: str,
    episodes: int = 4,
    seed: int = 0,
    image: tuple = IMAGE,
    stretch: float = 1.0,
    noise: float = 0.0,
) -> Path:
    """Write the example dataset and its annotation sidecar (with fingerprints) to `root`. `stretch` lengthens
    the episodes (the benchmarks use 30 s ones); `noise` adds Gaussian sensor noise (SD in 8-bit levels) to every
    camera frame, so the video's bitrate is a real camera's rather than a drawing's."""
    rng = np.random.default_rng(seed)
    # Sensor noise from a bank of frames (drawing it afresh for every frame costs more than encoding it); 97
    # frames, so no camera repeats the pattern of a recent frame.
    bank = np.random.default_rng(seed + 1).normal(0, noise, (97, *image)).astype(np.float32) if noise else None
    dataset = LeRobotDataset.create(
        repo_id,
        FPS,
        features(image),
        root=root,
        robot_type="triman_piper",
        video_backend="pyav",
        streaming_encoding=True,
        encoder_queue_maxsize=64,
    )
    lines = []
    num_frames = int(EPISODE_S * stretch * FPS)
    for episode in range(episodes):
        plan = episode_plan(rng, stretch)
        command = trajectories(plan, num_frames, rng)
        state = np.concatenate([command[:1].repeat(2, axis=0), command[:-2]])  # the arms follow 40 ms behind
        for k in range(num_frames):
            frame = {
                "observation.state": state[k].reshape(-1).astype(np.float32),
                "action": command[k].reshape(-1).astype(np.float32),
                "task": TASK,
            }
            for arm, prefix in enumerate(ARMS.values()):
                tint = TINTS[prefix[:-1]]
                view = arm_view.render_arm_view(state[k, arm, :6], state[k, arm, 6], image[0], image[1], tint)
                if bank is not None:
                    view = np.clip(view + bank[(3 * k + arm) % len(bank)], 0, 255).astype(np.uint8)
                frame[f"observation.images.{prefix}wrist"] = view
            wait_for_encoder_room(dataset)
            dataset.add_frame(frame)
        dataset.save_episode()
        fingerprint = actions_fingerprint(command.reshape(num_frames, -1).astype(np.float32))
        lines.append(json.dumps({"episode_index": episode, "segments": plan, "fingerprint": fingerprint}))
    dataset.finalize()
    sidecar = root / SIDECAR_RELPATH
    sidecar.parent.mkdir(parents=True, exist_ok=True)
    sidecar.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return root


def cached(workdir: Path, name: str, write: Callable[[Path], None], *code: Path | str) -> Path:
    """`scaling.cached` keyed by this generator and the camera drawing as well as `code`."""
    return scaling.cached(workdir, name, write, Path(__file__), Path(arm_view.__file__), *code)

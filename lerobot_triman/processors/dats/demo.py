"""The built-in example (`lerobot-dats --demo`): a small LidEraser dataset recorded the pairwise way, annotated.

Modelled on the paper's LidEraser task. O positions the lid while, in the raw recording, L and R wait for the
operator to switch pairs; then L and R fetch their erasers one at a time, place them one after the other (the box
is a shared workspace) and O closes the lid. The fetches need not wait for the lid: DATS overlaps them.
50 fps, three 96x128 wrist cameras drawn from each arm's pose, a 21-value state and action (degrees,
millimetres) named like `triman_piper`'s features.
"""

import argparse
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_triman.piper_spec import FEATURES, REST_POSE
from lerobot_triman.sim.arm_view import render_arm_view
from lerobot_triman.sim.world import TINTS

from .rewrite import wait_for_encoder_room
from .source import SIDECAR_RELPATH, actions_fingerprint

FPS = 50
IMAGE = (96, 128, 3)
ARMS = {"L": "left_", "R": "right_", "O": "aux_"}
TASK = "Put both erasers in the box and close the lid"
REST = np.array([REST_POSE[f] for f in FEATURES])
MARKER = ".lerobot-dats-demo"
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


def write_demo_dataset(
    root: Path, repo_id: str, episodes: int = 4, seed: int = 0, image: tuple = IMAGE, stretch: float = 1.0
) -> Path:
    """Write the example dataset and its annotation sidecar (with fingerprints) to `root`. `stretch` lengthens
    the episodes (the benchmarks use 30 s ones)."""
    rng = np.random.default_rng(seed)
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
                frame[f"observation.images.{prefix}wrist"] = render_arm_view(
                    state[k, arm, :6], state[k, arm, 6], image[0], image[1], TINTS[prefix[:-1]]
                )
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


def run_demo(args: argparse.Namespace, run: Callable[[argparse.Namespace], int]) -> int:
    """Build the example under `--output-root` (default ./outputs/dats_demo) and run the whole pipeline on it."""
    folder = Path(args.output_root or "outputs/dats_demo")
    if folder.exists():
        if not (folder / MARKER).exists() and any(folder.iterdir()) and not args.overwrite:
            print(f"lerobot-dats: {folder} exists and is not a demo folder: choose another --output-root")
            return 2
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    (folder / MARKER).write_text("Made by lerobot-dats --demo; rebuilt on every run.\n")
    print(f"Building the LidEraser example dataset in {folder / 'raw'} ...")
    write_demo_dataset(folder / "raw", "local/lid_eraser")
    args.repo_id, args.root, args.annotations = "local/lid_eraser", folder / "raw", None
    args.output_repo_id = f"local/lid_eraser_{args.timeline}"
    args.output_root = folder / f"lid_eraser_{args.timeline}"
    args.overwrite = True
    return run(args)

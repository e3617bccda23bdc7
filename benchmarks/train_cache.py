"""`act_siglip2` training on cached tower features (`--policy.cache_tower_features=true`) against the tower and
against stock ACT/ResNet18, in one process on one machine.

A synthetic LeRobotDataset (--frames frames, three --height x --width cameras at 50 fps, LeRobot's default AV1
encoding) and a base-size SigLIP 2 tower (Base-Patch16-256 architecture, random weights: nothing is downloaded;
saved to a temporary folder so `lerobot-train` can load it as `--policy.siglip2_model`), ACT at the paper's
configuration (dim 512, chunk 100). Prints:

1. the one-off cost of filling the cache (every frame read once in batches of --batch, as a first epoch does:
   frames/s, and hours of it per hour of 3-camera 50 fps data) and its size on disk (measured, and per hour of
   3-camera 50 fps data) for float16 and int8;
2. the loss impact of the storage (training loss and its L1 term, fp16/int8 tokens against the tower's fp32);
3. the training step (forward, backward, optimizer; median of --repeats) on the same batch: tower, cache,
   stock ACT/ResNet18; goal: the cached step within 1.5x of stock ACT's;
4. `lerobot-train` runs of --train-steps steps each way (`--num_workers=0`): per-step update and data-loading
   time from LeRobot's log (first step left out), steps/s. data_s is the dataset's video decoding, which the
   cached path still pays (stock lerobot-train builds the dataset before the policy).

    python benchmarks/train_cache.py [--frames 100] [--batch 8] [--repeats 3] [--train-steps 6] [--train-batch 4]
"""

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.factory import make_policy, make_pre_post_processors
from policy_latency import BASE
from torch.utils.data import default_collate
from transformers import Siglip2VisionModel

from lerobot_triman.policies.act_siglip2 import ACTSiglip2Config
from lerobot_triman.policies.act_siglip2.tower_cache import bytes_per_frame, dequantize, human, open_or_create, quantize

FPS = 50
CAMERAS = ("left_wrist", "right_wrist", "aux_wrist")
HOUR_IMAGES = 3600 * FPS * len(CAMERAS)


def write_dataset(root: Path, frames: int, height: int, width: int) -> Path:
    """Two episodes; smooth moving colour fields (video-like, not noise), a 21-value state and action."""
    features = {
        "observation.state": {"dtype": "float32", "shape": (21,), "names": None},
        "action": {"dtype": "float32", "shape": (21,), "names": None},
    }
    for cam in CAMERAS:
        features[f"observation.images.{cam}"] = {
            "dtype": "video",
            "shape": (height, width, 3),
            "names": ["height", "width", "channels"],
        }
    ds = LeRobotDataset.create("bench/cache", FPS, features, root=root, video_backend="pyav")
    y, x = np.mgrid[0:height, 0:width] / max(height, width)
    rng = np.random.default_rng(0)
    for length in (frames // 2, frames - frames // 2):
        for t in range(length):
            frame = {"task": "bench", "observation.state": rng.standard_normal(21, dtype=np.float32)}
            frame["action"] = rng.standard_normal(21, dtype=np.float32)
            for c, cam in enumerate(CAMERAS):
                phase = t / FPS + c
                rgb = [np.sin(6 * x + phase + k) * np.cos(5 * y - phase * (k + 1)) for k in range(3)]
                frame[f"observation.images.{cam}"] = ((np.stack(rgb, -1) + 1) * 127.5).astype(np.uint8)
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    return root


def save_base_tower(path: Path) -> Path:
    torch.manual_seed(0)
    Siglip2VisionModel(BASE).save_pretrained(path)
    return path


def tiny_batch(policy, meta, root: Path, b: int) -> dict:
    """`b` frames spread over the dataset, through the policy's preprocessor, as lerobot-train feeds them."""
    dataset = LeRobotDataset(
        meta.repo_id,
        root=root,
        delta_timestamps={"action": [i / FPS for i in range(policy.config.chunk_size)]},
        video_backend="pyav",
    )
    preprocessor, _ = make_pre_post_processors(policy.config, dataset_stats=meta.stats)
    picks = np.linspace(0, len(dataset) - 1, b).astype(int)
    return preprocessor(default_collate([dataset[int(i)] for i in picks]))


def step_fn(policy, batch):
    """One training step (forward, backward, AdamW) of `policy` on `batch`."""
    policy.train()
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-5)

    def step():
        loss, _ = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    return step


def interleaved(steps: dict, repeats: int) -> dict[str, float]:
    """Median ms per step of each of `steps`, run in turns (one warm-up turn) so that load drift hits all alike."""
    times = {kind: [] for kind in steps}
    for turn in range(repeats + 1):
        for kind, step in steps.items():
            began = time.perf_counter()
            step()
            if turn:
                times[kind].append(time.perf_counter() - began)
    return {kind: statistics.median(t) * 1e3 for kind, t in times.items()}


def losses_with(policy, batch, tokens: dict | None) -> tuple[float, float]:
    """Training loss and L1 term with the images' places taken by `tokens` (None: the images, the tower)."""
    policy.train()
    fed = dict(batch)
    if tokens is not None:
        fed.update(tokens)
    saved, policy.tower_cache = policy.tower_cache, None
    torch.manual_seed(0)
    with torch.no_grad():
        loss, info = policy.forward(fed)
    policy.tower_cache = saved
    return loss.item(), info["l1_loss"]


def lerobot_train(kind: str, root: Path, tower: Path, home: Path, steps: int, batch: int, cache_dir: Path) -> dict:
    policy = {
        "act": ["--policy.type=act", "--policy.pretrained_backbone_weights=null"],
        "act_siglip2": ["--policy.type=act_siglip2", f"--policy.siglip2_model={tower}"],
        "act_siglip2 cached": [
            "--policy.type=act_siglip2",
            f"--policy.siglip2_model={tower}",
            "--policy.cache_tower_features=true",
            f"--policy.tower_cache_dir={cache_dir}",
        ],
    }[kind]
    cmd = [
        str(Path(sys.executable).parent / "lerobot-train"),
        "--dataset.repo_id=bench/cache",
        f"--dataset.root={root}",
        "--dataset.video_backend=pyav",
        *policy,
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        f"--batch_size={batch}",
        f"--steps={steps}",
        "--num_workers=0",
        "--log_freq=1",
        f"--save_freq={10 * steps}",
        "--wandb.enable=false",
        f"--output_dir={home / 'train' / kind.replace(' ', '_')}",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(home)}
    began = time.perf_counter()
    result = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - began
    if result.returncode:
        raise RuntimeError(result.stderr[-3000:])
    log = result.stdout + result.stderr
    updt = [float(v) for v in re.findall(r"updt_s:(\S+)", log)][1:]
    data = [float(v) for v in re.findall(r"data_s:(\S+)", log)][1:]
    u, d = statistics.mean(updt), statistics.mean(data)
    return {"updt": u, "data": d, "steps_s": 1 / (u + d), "wall": wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=100, help="dataset frames (two episodes)")
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--batch", type=int, default=8, help="batch of the in-process step timing")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--train-steps", type=int, default=6, help="steps of each lerobot-train run (0: none)")
    parser.add_argument("--train-batch", type=int, default=4)
    args = parser.parse_args()
    print(f"CPU, {torch.get_num_threads()} threads; load average {os.getloadavg()[0]:.1f} at start")
    work = Path(tempfile.mkdtemp(prefix="train-cache-bench-"))
    root = write_dataset(work / "data", args.frames, args.height, args.width)
    tower = save_base_tower(work / "tower")
    meta = LeRobotDatasetMetadata("bench/cache", root=root)
    policy = make_policy(ACTSiglip2Config(siglip2_model=str(tower), device="cpu"), ds_meta=meta)

    # 1. Fill cost and size.
    caches = {}
    print(f"\n1. cache fill ({args.frames} frames x 3 cameras {args.height}x{args.width}, base tower)")
    cams = list(policy.config.image_features)
    for dtype in ("float16", "int8"):
        policy.config.tower_cache_dtype, policy.config.tower_cache_dir = dtype, str(work / "cache")
        began = time.perf_counter()
        caches[dtype] = open_or_create(policy.model.backbone, meta, cams, policy.config)
        for batch in torch.utils.data.DataLoader(LeRobotDataset(meta.repo_id, root=root), batch_size=args.batch):
            caches[dtype].features(batch["index"], {c: batch[c] for c in cams}, policy.model.backbone.tokens)
        seconds = time.perf_counter() - began
        assert caches[dtype].filled.all()
        disk = sum(f.stat().st_blocks * 512 for f in caches[dtype].folder.iterdir())  # sparse files: blocks used
        per_hour = bytes_per_frame(256, 768, dtype) * HOUR_IMAGES
        rate = args.frames * len(CAMERAS) / seconds
        print(
            f"   {dtype:8}: {seconds:6.1f} s, {rate:5.1f} images/s ({HOUR_IMAGES / rate / 3600:5.1f} h per hour of "
            f"data); {human(disk)} on disk = {disk / (args.frames * 3):,.0f} B/image; per hour of 3-camera 50 fps "
            f"data {human(per_hour)}"
        )

    # 2. Loss impact of the storage.
    batch = tiny_batch(policy, meta, root, args.batch)
    with torch.no_grad():
        exact = {cam: policy.model.backbone.tokens(batch[cam]) for cam in cams}
    reference = losses_with(policy, batch, exact)
    assert reference == losses_with(policy, batch, None)
    print(f"\n2. loss impact (batch {args.batch}): fp32 tokens loss {reference[0]:.5f}, L1 {reference[1]:.5f}")
    for dtype in ("float16", "int8"):
        stored = {cam: dequantize(*quantize(exact[cam], dtype)) for cam in cams}
        err = max(((stored[c] - exact[c]).norm() / exact[c].norm()).item() for c in cams)
        loss, l1 = losses_with(policy, batch, stored)
        print(
            f"   {dtype:8}: token relative error {err:.1e}; loss {loss:.5f} ({(loss / reference[0] - 1):+.1e}), "
            f"L1 {l1:.5f} ({(l1 / reference[1] - 1):+.1e})"
        )

    # 3. Training step, same batch, same process.
    act_config = ACTConfig(device="cpu", pretrained_backbone_weights=None)
    act = make_policy(act_config, ds_meta=meta)
    inputs = {k: v for k, v in batch.items() if k in policy.config.input_features or k.startswith(("action", "index"))}
    cached_policy = make_policy(ACTSiglip2Config(siglip2_model=str(tower), device="cpu"), ds_meta=meta)
    cached_policy.tower_cache = caches["float16"]
    policy.tower_cache = None
    ms = interleaved(
        {"act": step_fn(act, inputs), "tower": step_fn(policy, inputs), "cached": step_fn(cached_policy, inputs)},
        args.repeats,
    )
    stock, uncached, cached = ms["act"], ms["tower"], ms["cached"]
    print(f"\n3. training step, batch {args.batch}, median of {args.repeats} (ms)")
    print(f"   stock ACT/ResNet18 {stock:8.0f}")
    print(f"   act_siglip2 tower  {uncached:8.0f}  ({uncached / stock:.2f}x ACT)")
    print(f"   act_siglip2 cached {cached:8.0f}  ({cached / stock:.2f}x ACT; tower/cached {uncached / cached:.1f}x)")

    # 4. lerobot-train, each way.
    if args.train_steps:
        print(f"\n4. lerobot-train, {args.train_steps} steps, batch {args.train_batch}, num_workers 0 (s per step)")
        runs = {}
        for kind in ("act", "act_siglip2", "act_siglip2 cached"):
            runs[kind] = r = lerobot_train(
                kind, root, tower, work / "home", args.train_steps, args.train_batch, work / "cache"
            )
            print(
                f"   {kind:18} updt_s {r['updt']:6.3f}  data_s {r['data']:6.3f}  {r['steps_s']:5.2f} steps/s  "
                f"(command {r['wall']:.0f} s)"
            )
        base = runs["act"]["steps_s"]
        print(
            "   steps/s against stock ACT: tower "
            f"{runs['act_siglip2']['steps_s'] / base:.2f}x, cached {runs['act_siglip2 cached']['steps_s'] / base:.2f}x"
        )
    print(f"\nload average {os.getloadavg()[0]:.1f} at the end; work folder {work}")


if __name__ == "__main__":
    main()

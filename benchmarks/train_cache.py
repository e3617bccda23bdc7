"""`act_siglip2` training on cached tower features (`--policy.cache_tower_features=true`) against the tower and
against stock ACT/ResNet18, in one process on one machine, at each camera resolution of --resolutions.

For each resolution, a synthetic LeRobotDataset (--frames frames, three cameras at 50 fps, LeRobot's default AV1
encoding); one base-size SigLIP 2 tower (Base-Patch16-256 architecture, random weights, seed 0: nothing is
downloaded; saved to a temporary folder so `lerobot-train` can load it as `--policy.siglip2_model`), ACT at the
paper's configuration (dim 512, chunk 100). Which comparison is fair: the tower resizes every camera to 256x256,
stock ACT's ResNet18 runs on the camera's own pixels; at 256x256 both see the same input (the towers compared
alone), at 640x480 (the paper's cameras) ACT pays for 4.7x the pixels (what a user of each would run). Prints:

1. the one-off cost of filling the cache (every frame read once in batches of --batch, as a first epoch does:
   images/s, and hours of it per hour of 3-camera 50 fps data) and its size on disk, float16 and int8;
2. the loss impact of the storage (training loss and its L1 term, stored tokens against the tower's fp32), on
   the random tower and on the same tower given outlier channels like a trained SigLIP's: --outliers channels of
   its final LayerNorm scaled by --outlier-gain, so those channels of every token are that many times larger
   than the rest (trained ViTs carry a few such channels, 10-100x the median); int8 as stored (a scale per image
   and channel) and, for comparison, with a scale per token, the former storage;
3. the training step (forward, backward, optimizer; median of --repeats, the three run in turns) on one batch:
   tower, cache, stock ACT/ResNet18; goal: the cached step within 1.5x of stock ACT's;
4. `lerobot-train` runs of --train-steps steps each way (`--num_workers=0`), --train-rounds rounds in turns
   (ACT, tower, cached, ACT, ...) so that load drift hits all alike: per-step update and data-loading time from
   LeRobot's log (first step left out), median over rounds, steps/s. data_s is the dataset's video decoding,
   which the cached path still pays (stock lerobot-train builds the dataset before the policy).

Figures go to --results (default `benchmarks/results/train_cache.json`) with the configuration, seeds and git
revision.

    python benchmarks/train_cache.py [--resolutions 480x640,256x256] [--frames 40] [--batch 4] [--repeats 3]
        [--train-steps 4] [--train-rounds 2] [--train-batch 4]
"""

import argparse
import json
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
from torch import Tensor
from torch.utils.data import default_collate
from transformers import Siglip2VisionModel

from lerobot_triman.policies.act_siglip2 import ACTSiglip2Config
from lerobot_triman.policies.act_siglip2.tower_cache import (
    DTYPES,
    bytes_per_frame,
    dequantize,
    human,
    open_or_create,
    quantize,
)

FPS = 50
CAMERAS = ("left_wrist", "right_wrist", "aux_wrist")
HOUR_IMAGES = 3600 * FPS * len(CAMERAS)
SEEDS = {"dataset": 0, "tower": 0, "outlier_channels": 0, "loss": 0}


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


def lerobot_train(
    kind: str, root: Path, tower: Path, home: Path, steps: int, batch: int, cache_dir: Path, turn: int
) -> dict:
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
        f"--output_dir={home / 'train' / f'{kind.replace(" ", "_")}-{turn}'}",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(home)}
    began = time.perf_counter()
    result = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - began
    if result.returncode:
        raise RuntimeError(result.stderr[-3000:])
    log = result.stdout + result.stderr
    if kind.endswith("cached"):  # section 1 filled it: the run must only look up (no tower)
        stored = re.search(r"\((\d+) of (\d+) frames stored", log)
        assert stored and stored[1] == stored[2], f"the cache was not filled before training: {stored}"
    updt = [float(v) for v in re.findall(r"updt_s:(\S+)", log)][1:]
    data = [float(v) for v in re.findall(r"data_s:(\S+)", log)][1:]
    u, d = statistics.mean(updt), statistics.mean(data)
    return {"updt": u, "data": d, "steps_s": 1 / (u + d), "wall": wall}


def per_token_int8(tokens: Tensor) -> Tensor:
    """Tokens through int8 with a symmetric scale per token (the cache's former storage), for comparison."""
    scale = (tokens.abs().amax(-1, keepdim=True) / 127).clamp_min(2**-14).half().float()
    return torch.round(tokens / scale).clamp(-127, 127) * scale


def with_outlier_channels(policy, channels: int, gain: float) -> list[int]:
    """Scale `channels` channels (seed 0) of the tower's final LayerNorm by `gain`: every token then carries them
    `gain` times larger than the rest, as a trained SigLIP's tokens carry a few outlier channels."""
    norm = policy.model.backbone.tower.vision_model.post_layernorm
    picked = torch.randperm(norm.weight.numel(), generator=torch.Generator().manual_seed(0))[:channels]
    with torch.no_grad():
        norm.weight[picked] *= gain
    return sorted(picked.tolist())


def fill(policy, meta, root: Path, cams: list[str], batch: int, frames: int, work: Path) -> dict:
    """Section 1: fill a cache of each storage type; its rate and size on disk."""
    figures = {}
    for dtype in DTYPES:
        policy.config.tower_cache_dtype, policy.config.tower_cache_dir = dtype, str(work / "cache")
        began = time.perf_counter()
        cache = open_or_create(policy.model.backbone, meta, cams, policy.config)
        for b in torch.utils.data.DataLoader(LeRobotDataset(meta.repo_id, root=root), batch_size=batch):
            cache.features(b["index"], {c: b[c] for c in cams}, policy.model.backbone.tokens)
        seconds = time.perf_counter() - began
        assert cache.filled.all()
        disk = sum(f.stat().st_blocks * 512 for f in cache.folder.iterdir())  # sparse files: blocks used
        rate = frames * len(CAMERAS) / seconds
        figures[dtype] = {
            "seconds": seconds,
            "images_per_s": rate,
            "hours_per_data_hour": HOUR_IMAGES / rate / 3600,
            "disk_bytes_per_image": disk / (frames * len(CAMERAS)),
            "bytes_per_data_hour": bytes_per_frame(256, 768, dtype) * HOUR_IMAGES,
        }
        print(
            f"   {dtype:8}: {seconds:6.1f} s, {rate:5.1f} images/s ({figures[dtype]['hours_per_data_hour']:5.1f} h "
            f"per hour of data); {figures[dtype]['disk_bytes_per_image']:,.0f} B/image on disk; per hour of "
            f"3-camera 50 fps data {human(figures[dtype]['bytes_per_data_hour'])}"
        )
    policy.config.tower_cache_dtype = "float16"
    return figures


def loss_impact(policy, batch: dict, cams: list[str]) -> dict:
    """Section 2 for `policy`'s tower: loss and L1 term with each storage's tokens, relative to fp32 tokens."""
    with torch.no_grad():
        exact = {cam: policy.model.backbone.tokens(batch[cam]) for cam in cams}
    reference = losses_with(policy, batch, exact)
    assert reference == losses_with(policy, batch, None)
    channel_max = torch.cat([exact[c].abs().amax((0, 1)) for c in cams])
    figures = {
        "loss": reference[0],
        "l1": reference[1],
        "channel_max_over_median": (channel_max.max() / channel_max.median()).item(),
    }
    print(
        f"   fp32 tokens: loss {reference[0]:.5f}, L1 {reference[1]:.5f}; largest channel "
        f"{figures['channel_max_over_median']:.0f}x the median channel's |max|"
    )
    storages = {
        "float16": lambda t: dequantize(*quantize(t, "float16")),
        "int8": lambda t: dequantize(*quantize(t, "int8")),
        "int8 per token (former)": per_token_int8,
    }
    for name, storage in storages.items():
        stored = {cam: storage(exact[cam]) for cam in cams}
        err = max(((stored[c] - exact[c]).norm() / exact[c].norm()).item() for c in cams)
        loss, l1 = losses_with(policy, batch, stored)
        figures[name] = {"token_rel_error": err, "loss_rel": loss / reference[0] - 1, "l1_rel": l1 / reference[1] - 1}
        print(
            f"   {name:24}: token relative error {err:.1e}; loss {loss:.5f} ({(loss / reference[0] - 1):+.1e}), "
            f"L1 {l1:.5f} ({(l1 / reference[1] - 1):+.1e})"
        )
    return figures


def training_steps(policy, tower: Path, meta, root: Path, cache, args) -> dict:
    """Section 3: the three training steps on one batch, in turns."""
    batch = tiny_batch(policy, meta, root, args.batch)
    act = make_policy(ACTConfig(device="cpu", pretrained_backbone_weights=None), ds_meta=meta)
    inputs = {k: v for k, v in batch.items() if k in policy.config.input_features or k.startswith(("action", "index"))}
    cached_policy = make_policy(ACTSiglip2Config(siglip2_model=str(tower), device="cpu"), ds_meta=meta)
    cached_policy.tower_cache = cache
    policy.tower_cache = None
    ms = interleaved(
        {"act": step_fn(act, inputs), "tower": step_fn(policy, inputs), "cached": step_fn(cached_policy, inputs)},
        args.repeats,
    )
    print(f"   stock ACT/ResNet18 {ms['act']:8.0f}")
    print(f"   act_siglip2 tower  {ms['tower']:8.0f}  ({ms['tower'] / ms['act']:.2f}x ACT)")
    print(
        f"   act_siglip2 cached {ms['cached']:8.0f}  ({ms['cached'] / ms['act']:.2f}x ACT; tower/cached "
        f"{ms['tower'] / ms['cached']:.1f}x)"
    )
    return {"ms": ms, "cached_over_act": ms["cached"] / ms["act"], "tower_over_act": ms["tower"] / ms["act"]}


def train_runs(root: Path, tower: Path, work: Path, args) -> dict:
    """Section 4: --train-rounds rounds of the three `lerobot-train` runs in turns; medians over rounds."""
    kinds = ("act", "act_siglip2", "act_siglip2 cached")
    rounds = {kind: [] for kind in kinds}
    for turn in range(args.train_rounds):
        for kind in kinds:
            rounds[kind].append(
                lerobot_train(
                    kind, root, tower, work / "home", args.train_steps, args.train_batch, work / "cache", turn
                )
            )
    runs = {}
    for kind, each in rounds.items():
        runs[kind] = r = {key: statistics.median(run[key] for run in each) for key in each[0]}
        r["rounds"] = each
        print(
            f"   {kind:18} updt_s {r['updt']:6.3f}  data_s {r['data']:6.3f}  {r['steps_s']:5.2f} steps/s  "
            f"(command {r['wall']:.0f} s; rounds' steps/s {', '.join(f'{x["steps_s"]:.3f}' for x in each)})"
        )
    base = runs["act"]["steps_s"]
    runs["tower_over_act"] = runs["act_siglip2"]["steps_s"] / base
    runs["cached_over_act"] = runs["act_siglip2 cached"]["steps_s"] / base
    print(f"   steps/s against stock ACT: tower {runs['tower_over_act']:.2f}x, cached {runs['cached_over_act']:.2f}x")
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--resolutions", default="480x640,256x256", help="camera HEIGHTxWIDTH, comma-separated")
    parser.add_argument("--frames", type=int, default=40, help="dataset frames (two episodes)")
    parser.add_argument("--batch", type=int, default=4, help="batch of the fill and the in-process step timing")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--outliers", type=int, default=8, help="outlier channels of section 2's second tower")
    parser.add_argument("--outlier-gain", type=float, default=50.0)
    parser.add_argument("--train-steps", type=int, default=4, help="steps of each lerobot-train run (0: none)")
    parser.add_argument("--train-rounds", type=int, default=2)
    parser.add_argument("--train-batch", type=int, default=4)
    parser.add_argument("--results", type=Path, default=Path(__file__).parent / "results/train_cache.json")
    args = parser.parse_args()
    from provenance import git_revision

    stored = {"revision": git_revision(), "config": vars(args) | {"results": str(args.results)}, "seeds": SEEDS}
    stored["load_average_start"] = os.getloadavg()[0]
    print(f"CPU, {torch.get_num_threads()} threads; load average {stored['load_average_start']:.1f} at start")
    work = Path(tempfile.mkdtemp(prefix="train-cache-bench-"))
    tower = save_base_tower(work / "tower")
    stored["resolutions"] = {}
    for n, resolution in enumerate(args.resolutions.split(",")):
        height, width = map(int, resolution.split("x"))
        here = work / resolution
        root = write_dataset(here / "data", args.frames, height, width)
        meta = LeRobotDatasetMetadata("bench/cache", root=root)
        policy = make_policy(ACTSiglip2Config(siglip2_model=str(tower), device="cpu"), ds_meta=meta)
        cams = list(policy.config.image_features)
        figures = stored["resolutions"][resolution] = {}
        print(f"\n== cameras {height}x{width} ==\n1. cache fill ({args.frames} frames x 3 cameras, base tower)")
        figures["fill"] = fill(policy, meta, root, cams, args.batch, args.frames, here)
        cache = open_or_create(policy.model.backbone, meta, cams, policy.config)
        if n == 0:  # the tokens are of 256x256 images whatever the cameras: once is enough
            batch = tiny_batch(policy, meta, root, args.batch)
            print(f"\n2. loss impact of the storage (batch {args.batch}), random tower")
            stored["loss_impact"] = {"random tower": loss_impact(policy, batch, cams)}
            outlier = make_policy(ACTSiglip2Config(siglip2_model=str(tower), device="cpu"), ds_meta=meta)
            picked = with_outlier_channels(outlier, args.outliers, args.outlier_gain)
            print(f"   the same tower with channels {picked} of its final LayerNorm x{args.outlier_gain:g}")
            stored["loss_impact"]["outlier channels"] = loss_impact(outlier, batch, cams) | {"channels": picked}
        print(f"\n3. training step, batch {args.batch}, median of {args.repeats} (ms)")
        figures["step"] = training_steps(policy, tower, meta, root, cache, args)
        if args.train_steps:
            print(
                f"\n4. lerobot-train, {args.train_steps} steps, batch {args.train_batch}, num_workers 0, "
                f"{args.train_rounds} rounds in turns (s per step)"
            )
            figures["lerobot_train"] = train_runs(root, tower, here, args)
    stored["load_average_end"] = os.getloadavg()[0]
    print(f"\nload average {stored['load_average_end']:.1f} at the end; work folder {work}")
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps(stored, indent=1) + "\n")
    print(f"stored in {args.results}")


if __name__ == "__main__":
    main()

"""A disk cache of the frozen SigLIP 2 tower's patch tokens, one row per dataset frame and camera, filled as
training first reads each frame.

With the tower frozen and no image augmentation, the tower maps a frame to the same tokens every epoch: the first
time a training batch holds a frame, the tower runs on it and its tokens are stored compactly under LeRobot's cache
folder (never in the dataset); every later read looks them up by the frame's absolute `index`, which every
training batch carries. Only the frames training reads are ever computed (`--dataset.episodes` selecting a few
episodes computes those), and in a multi-process launch each process fills the frames its own batches hold. The
folder is named by a fingerprint of everything the tokens depend on (the dataset's files, the cameras and their
shapes, the tower's architecture and weights, the resize/normalise settings, the storage dtype), so a changed
dataset or tower gets a new cache and a stale one is never read. Each row also keeps an 8x8 thumbnail of its
frame: every training step checks the batch's images against them, so images that are not the stored frames
(augmentation, another decoder) stop the run instead of training on wrong features.

Layout of `<root>/<fingerprint>/`: `manifest.json` (written last when the folder is created: a folder without it
is incomplete), `filled.npy` (frames,) uint8, 1 once a frame's rows are stored, `<camera>.tokens.npy` (frames,
tokens, hidden) float16 or int8, `<camera>.scales.npy` (frames, hidden) float16 for int8 (symmetric scale per
frame and channel), `<camera>.thumbs.npy` (frames, 3, 8, 8) float16. The arrays are sparse files: unfilled rows
take no disk.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

CACHE_FORMAT = 3  # 2: filled as training reads (`filled.npy`); 3: int8 scales per channel
THUMB = 8  # thumbnail side, pixels
THUMB_TOLERANCE = 1e-2  # max |difference| of a thumbnail pixel in [0, 1] (fp16 storage: 5e-4)
HASH_WHOLE_BELOW = 64 * 2**20  # files smaller than this (bytes) are hashed whole, larger ones by size/mtime/ends
HASH_ENDS = 2**20  # bytes hashed at each end of a large file
DTYPES = ("float16", "int8")
CHECKED_STORES = 3  # stores whose first frame is checked against the dataset's own images
FP16_TINY = 2**-14  # smallest normal float16, the least int8 scale: a channel under 8e-3 keeps steps of 6e-5


def default_cache_root() -> Path:
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return HF_LEROBOT_HOME / "cache" / "act_siglip2_tower"


def bytes_per_frame(tokens: int, hidden: int, dtype: str) -> int:
    """Storage of one camera-frame: tokens, int8 scales, thumbnail (bytes)."""
    body = tokens * hidden * (2 if dtype == "float16" else 1)
    return body + (hidden * 2 if dtype == "int8" else 0) + 3 * THUMB * THUMB * 2


def human(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError


def ensure_space(needed: int, where: Path) -> None:
    """Refuse (OSError) when the file system holding `where` has less than `needed` bytes free (+1 %)."""
    probe = where
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if needed * 1.01 > free:
        raise OSError(
            f"act_siglip2 tower cache: {human(needed)} needed, only {human(free)} free on the disk holding {where}. "
            "Free space, point --policy.tower_cache_dir at a larger disk, use --policy.tower_cache_dtype=int8 "
            "(about half the size), or train without --policy.cache_tower_features."
        )


def files_digest(root: Path) -> str:
    """Fingerprint of a dataset's files: path and content of every small file (meta/, data/), path, size,
    modification time and first and last MiB of every large one (videos)."""
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and not p.name.startswith(".")):
        rel = path.relative_to(root).as_posix()
        if rel.startswith(("images/", ".cache/")):
            continue  # LeRobot's temporary PNGs and the hub's download bookkeeping are not the dataset
        stat = path.stat()
        h.update(f"{rel}\0{stat.st_size}\0".encode())
        with path.open("rb") as f:
            if stat.st_size < HASH_WHOLE_BELOW:
                h.update(f.read())
            else:
                h.update(str(stat.st_mtime_ns).encode() + f.read(HASH_ENDS))
                f.seek(-HASH_ENDS, os.SEEK_END)
                h.update(f.read())
    return h.hexdigest()


def tower_digest(tower: torch.nn.Module) -> str:
    """Fingerprint of a tower: its architecture and every weight."""
    h = hashlib.sha256(tower.config.to_json_string(use_diff=False).encode())
    for name, tensor in sorted(tower.state_dict().items()):
        h.update(name.encode() + str(tensor.dtype).encode() + str(tuple(tensor.shape)).encode())
        h.update(tensor.detach().cpu().contiguous().view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def thumbnails(images: Tensor) -> Tensor:
    """(B, 3, H, W) images in [0, 1] -> (B, 3, 8, 8) float32 area averages."""
    return F.adaptive_avg_pool2d(images.float(), THUMB)


def quantize(tokens: Tensor, dtype: str) -> tuple[np.ndarray, np.ndarray | None]:
    """(B, N, C) float32 -> stored rows, and for int8 a symmetric scale per image and channel (B, C) float16.

    Per channel, not per token: a trained tower's tokens carry a few channels far larger than the rest, and a
    per-token scale set by them would round the other channels away (`benchmarks/train_cache.py` measures it)."""
    if dtype == "float16":
        return tokens.half().cpu().numpy(), None
    scale = (tokens.abs().amax(-2, keepdim=True) / 127).clamp_min(FP16_TINY).half().float()  # as stored
    rows = torch.round(tokens / scale).clamp(-127, 127).to(torch.int8)
    return rows.cpu().numpy(), scale.squeeze(-2).half().cpu().numpy()


def dequantize(rows: np.ndarray, scales: np.ndarray | None) -> Tensor:
    out = torch.from_numpy(np.ascontiguousarray(rows)).float()
    if scales is not None:
        out *= torch.from_numpy(np.ascontiguousarray(scales)).float().unsqueeze(-2)
    return out


@dataclass
class TowerCache:
    """An opened cache: `features` gives the tokens of a batch's frames per camera, computing and storing those of
    frames no batch held before."""

    folder: Path
    cameras: list[str]
    dtype: str
    filled: np.ndarray
    tokens: dict[str, np.ndarray]
    scales: dict[str, np.ndarray | None]
    thumbs: dict[str, np.ndarray]
    reference: Callable[[int], dict[str, Tensor]]  # frame index -> its images as the dataset stores them
    checks_left: int = CHECKED_STORES

    @classmethod
    def open(cls, folder: Path, reference: Callable[[int], dict[str, Tensor]]) -> TowerCache:
        manifest = json.loads((folder / "manifest.json").read_text())
        cams, dtype = manifest["cameras"], manifest["dtype"]

        def load(name: str) -> np.ndarray:
            return np.load(folder / f"{name}.npy", mmap_mode="r+")

        return cls(
            folder,
            cams,
            dtype,
            filled=load("filled"),
            tokens={c: load(f"{c}.tokens") for c in cams},
            scales={c: load(f"{c}.scales") if dtype == "int8" else None for c in cams},
            thumbs={c: load(f"{c}.thumbs") for c in cams},
            reference=reference,
        )

    def features(
        self, index: Tensor, images: dict[str, Tensor], encode: Callable[[Tensor], Tensor]
    ) -> dict[str, Tensor]:
        """Tokens (B, N, C) float32 per camera of frames `index` (B,), whose images (B, 3, H, W) in [0, 1] are
        `images`: frames not stored yet are stored first, their tokens `encode(images)` (the tower), so a first
        read returns what every later read will (the stored precision)."""
        rows = index.cpu().numpy()
        new = self.filled[rows] == 0
        if new.any():
            mask = torch.from_numpy(new)
            self.store(rows[new], {cam: images[cam][mask.to(images[cam].device)] for cam in self.cameras}, encode)
        return {cam: self.lookup(cam, index, images[cam]) for cam in self.cameras}

    def store(self, rows: np.ndarray, images: dict[str, Tensor], encode: Callable[[Tensor], Tensor]) -> None:
        """Store every camera's tokens and thumbnails of frames `rows`, then mark them filled (so a reader in
        another process never takes a frame whose rows are not written yet). The first `CHECKED_STORES` times,
        one frame's images are checked against the dataset's own (so augmentation stops the run at once)."""
        if self.checks_left > 0:
            self.checks_left -= 1
            stored = self.reference(int(rows[0]))
            for cam in self.cameras:
                check_frames(cam, thumbnails(stored[cam][None].float()), thumbnails(images[cam][:1]).cpu())
        with torch.no_grad():
            for cam in self.cameras:
                tokens, scales = quantize(encode(images[cam]).float(), self.dtype)
                self.tokens[cam][rows] = tokens
                if scales is not None:
                    self.scales[cam][rows] = scales
                self.thumbs[cam][rows] = thumbnails(images[cam]).half().cpu().numpy()
        self.filled[rows] = 1

    def lookup(self, camera: str, index: Tensor, images: Tensor) -> Tensor:
        """Stored tokens (B, N, C) float32 of frames `index` (B,), on `images`' device, after checking that
        `images` (B, 3, H, W) are those frames."""
        rows = index.cpu().numpy()
        order = np.argsort(rows)  # sorted reads from the memory map
        stored = torch.from_numpy(self.thumbs[camera][rows[order]].astype(np.float32))[np.argsort(order)]
        check_frames(camera, stored, thumbnails(images).cpu())
        tokens = self.tokens[camera][rows[order]]
        scales = self.scales[camera][rows[order]] if self.scales[camera] is not None else None
        return dequantize(tokens, scales)[np.argsort(order)].to(images.device, non_blocking=True)


def check_frames(camera: str, stored: Tensor, seen: Tensor) -> None:
    """Refuse (RuntimeError) a batch whose images' thumbnails `seen` are not those of the frames, `stored`."""
    if (difference := (stored - seen).abs().amax()) > THUMB_TOLERANCE:
        raise RuntimeError(
            f"act_siglip2 tower cache: the batch's {camera} images are not the frames the cache holds "
            f"(thumbnails differ by up to {difference:.3f}). Image augmentation "
            "(--dataset.image_transforms.enable=true) cannot be used with --policy.cache_tower_features: the "
            "frozen tower would see other images than those cached. Train without one of the two."
        )


def dataset_frames(ds_meta, cameras: list[str]) -> Callable[[int], dict[str, Tensor]]:
    """Frame index -> its cameras' images (3, H, W) in [0, 1], read as lerobot-train's dataset reads them (same
    reader, default decoder, no transforms); the dataset is opened at the first call."""
    from functools import cache

    @cache
    def dataset():
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
        from lerobot.utils.import_utils import get_safe_default_video_backend

        return LeRobotDataset(ds_meta.repo_id, root=ds_meta.root, video_backend=get_safe_default_video_backend())

    def frame(index: int) -> dict[str, Tensor]:
        item = dataset()[index]
        return {cam: item[cam] for cam in cameras}

    return frame


def open_or_create(backbone, ds_meta, cameras: list[str], config) -> TowerCache:
    """The cache for this dataset, tower and settings: opened if it exists, else created empty (after checking
    that the disk could hold every frame)."""
    if config.tower_cache_dtype not in DTYPES:
        raise ValueError(f"--policy.tower_cache_dtype must be one of {DTYPES}, not {config.tower_cache_dtype!r}")
    root = Path(config.tower_cache_dir) if config.tower_cache_dir else default_cache_root()
    key = {
        "format": CACHE_FORMAT,
        "dataset": files_digest(Path(ds_meta.root)),
        "cameras": {cam: list(ds_meta.features[cam]["shape"]) for cam in cameras},
        "tower": tower_digest(backbone.tower),
        "preprocess": backbone.preprocess_settings(),
        "dtype": config.tower_cache_dtype,
    }
    fingerprint = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:32]
    folder = root / fingerprint
    reference = dataset_frames(ds_meta, cameras)
    if (folder / "manifest.json").is_file():
        cache = TowerCache.open(folder, reference)
        message = (
            f"act_siglip2: training on cached tower features from {folder} ({int(cache.filled.sum())} of "
            f"{len(cache.filled)} frames stored; the rest are computed when training first reads them)"
        )
        logging.info(message)
        print(message, flush=True)
        return cache
    if not builds_here():
        return wait_for(folder, reference)
    frames = ds_meta.total_frames
    per_frame = bytes_per_frame(backbone.grid**2, backbone.hidden_size, config.tower_cache_dtype)
    size = frames * len(cameras) * per_frame
    message = (
        f"act_siglip2: creating the tower cache for {ds_meta.repo_id} in {folder}: up to {frames} frames x "
        f"{len(cameras)} cameras, {human(size)} ({config.tower_cache_dtype}), filled as training reads them"
    )
    logging.info(message)
    print(message, flush=True)
    ensure_space(size, root)
    create(folder, key, frames, cameras, (backbone.grid**2, backbone.hidden_size), config.tower_cache_dtype)
    return TowerCache.open(folder, reference)


def builds_here() -> bool:
    """Whether this process creates a missing cache: in a multi-process launch (accelerate, torchrun: LOCAL_RANK
    set) only the first process of each machine does, and the others wait for it; a lone process always does."""
    return int(os.environ.get("LOCAL_RANK", "0")) == 0


def wait_for(folder: Path, reference: Callable[[int], dict[str, Tensor]], poll_s: float = 1.0) -> TowerCache:
    """The cache at `folder` once this machine's first process has created it (its manifest appears). A process
    that fails stops the launch (accelerate and torchrun end every process when one fails)."""
    message = f"act_siglip2: waiting for this machine's first process to create the tower cache in {folder}"
    logging.info(message)
    print(message, flush=True)
    while not (folder / "manifest.json").is_file():
        time.sleep(poll_s)
    return TowerCache.open(folder, reference)


def create(folder: Path, key: dict, frames: int, cameras: list[str], grid: tuple[int, int], dtype: str) -> None:
    """An empty cache of `frames` rows per camera (sparse arrays), `grid` = (tokens, hidden) a row, made beside
    `folder` and renamed into place with its manifest."""
    partial = folder.with_name(f".{folder.name}.partial-{os.getpid()}")
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    shapes = {"tokens": (np.dtype(dtype), (frames, *grid)), "thumbs": (np.float16, (frames, 3, THUMB, THUMB))}
    if dtype == "int8":
        shapes["scales"] = (np.float16, (frames, grid[1]))
    arrays = {"filled": (np.uint8, (frames,))}
    arrays |= {f"{cam}.{kind}": spec for cam in cameras for kind, spec in shapes.items()}
    for name, (array_dtype, shape) in arrays.items():
        np.lib.format.open_memmap(partial / f"{name}.npy", "w+", array_dtype, shape).flush()
    manifest = {"cameras": cameras, "dtype": dtype, "frames": frames, "key": key}
    (partial / "manifest.json").write_text(json.dumps(manifest, indent=1))
    try:
        partial.rename(folder)
    except OSError:  # another process created the same cache first
        if not (folder / "manifest.json").is_file():
            raise
        shutil.rmtree(partial, ignore_errors=True)

"""act_siglip2's tower cache, in process: the same loss as the tower on the same batch, only the frames training
reads computed, keyed so that a changed dataset or tower gets a new cache, refusals where cached features would be
wrong."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.transforms import ImageTransforms, ImageTransformsConfig
from torch.utils.data import default_collate

from lerobot_triman.policies.act_siglip2 import ACTSiglip2Config
from lerobot_triman.policies.act_siglip2.tower_cache import dequantize, ensure_space, quantize

from .conftest import TINY_ACT, free_port, write_dataset

FRAMES = (3, 41, 66, 99)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Two short episodes (60 and 40 frames, three 24x32 cameras)."""
    return write_dataset(tmp_path_factory.mktemp("cache_data") / "raw", [60, 40])


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    """One cache folder for the module: tests on the same dataset and tower share (and so reuse) one cache."""
    return tmp_path_factory.mktemp("tower_cache")


def cached_policy(tower, root, cache_dir, **kwargs):
    """The policy as lerobot-train makes it (make_policy with the dataset's metadata), its cache in `cache_dir`."""
    config = ACTSiglip2Config(
        siglip2_model=str(tower),
        cache_tower_features=True,
        tower_cache_dir=str(cache_dir),
        **{**TINY_ACT, **kwargs},
    )
    meta = LeRobotDatasetMetadata("local/raw", root=root)
    torch.manual_seed(0)
    return make_policy(config, ds_meta=meta), meta


def training_batch(policy, meta, root, image_transforms=None):
    dataset = LeRobotDataset(
        "local/raw",
        root=root,
        delta_timestamps={"action": [i / meta.fps for i in range(policy.config.chunk_size)]},
        image_transforms=image_transforms,
        video_backend="pyav",
    )
    preprocessor, _ = make_pre_post_processors(policy.config, dataset_stats=meta.stats)
    return preprocessor(default_collate([dataset[i] for i in FRAMES]))


def loss(policy, batch, seed=0) -> tuple[float, float]:
    """The training loss and its L1 term (the only one the images reach: ACT's VAE encoder sees no image)."""
    torch.manual_seed(seed)  # ACT's latent sample and dropout
    total, info = policy.forward(batch)
    return total.item(), info["l1_loss"]


# Measured on this tiny tower: relative loss change 0 (fp16) and 1e-6 (int8), L1 term 1.5e-6 and 6.7e-5.
@pytest.mark.parametrize(("dtype", "rel"), [("float16", 1e-5), ("int8", 5e-4)])
def test_cached_loss_is_the_towers_on_the_same_batch(dataset, tiny_tower, tmp_path, dtype, rel):
    """The first step on a frame runs the tower once and stores its tokens; that step and every later one train
    on the stored tokens, within the storage's precision of the tower's loss; only the batch's frames are stored."""
    policy, meta = cached_policy(tiny_tower, dataset, tmp_path / "cache", tower_cache_dtype=dtype)
    policy.train()
    cache = policy.tower_cache
    assert not cache.filled.any()  # created empty: nothing computed before training reads it
    batch = training_batch(policy, meta, dataset)
    calls = []
    policy.model.backbone.tower.register_forward_hook(lambda *_: calls.append(1))

    first = loss(policy, batch)
    cameras = len(policy.config.image_features)
    assert len(calls) == cameras  # the frames were new: the tower ran once per camera to store them
    assert cache.filled.nonzero()[0].tolist() == list(FRAMES)  # those frames and no other
    assert loss(policy, batch) == first and len(calls) == cameras  # a later read: no tower, the same loss
    policy.tower_cache = None
    uncached = loss(policy, batch)
    assert len(calls) == 2 * cameras
    assert first == pytest.approx(uncached, rel=rel)
    assert loss(policy, batch, seed=1)[1] != pytest.approx(uncached[1], rel=rel)  # the tolerance tells runs apart

    # The stored tokens are the tower's, to the storage's precision.
    cam = next(iter(policy.config.image_features))
    with torch.no_grad():
        exact = policy.model.backbone.tokens(batch[cam])
    stored = cache.lookup(cam, batch["index"], batch[cam])
    assert torch.allclose(stored, exact, atol=(1e-2 if dtype == "float16" else 5e-2) * exact.abs().max())


@settings(max_examples=50, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    outliers=st.integers(0, 4),
    gain=st.floats(1, 200),
    tokens=st.integers(1, 16),
)
def test_int8_keeps_every_channel_to_half_a_step_of_its_own_range(seed, outliers, gain, tokens):
    """Each value comes back within half a step of its channel's range (|x| max / 127 per image and channel) plus
    float16 rounding of the scale, so a few channels `gain` times larger than the rest (a trained tower's outlier
    channels) cost the other channels nothing: they keep 1 % relative error. A per-token scale fails this."""
    generator = torch.Generator().manual_seed(seed)
    x = torch.randn(2, tokens, 32, generator=generator)
    x[..., :outliers] *= gain
    back = dequantize(*quantize(x, "int8"))
    step = x.abs().amax(-2, keepdim=True) / 127
    assert ((back - x).abs() <= step / 2 * (1 + 2e-3) + 1e-4).all()
    normal = x[..., outliers:]
    assert (back[..., outliers:] - normal).norm() <= 1e-2 * normal.norm()


def test_a_cache_is_reused_and_never_stale(dataset, tiny_tower, tmp_path, capsys):
    root = tmp_path / "data"
    shutil.copytree(dataset, root)
    policy, meta = cached_policy(tiny_tower, root, tmp_path / "cache")
    first = policy.tower_cache.folder
    assert "creating the tower cache" in capsys.readouterr().out
    policy.forward(training_batch(policy, meta, root))
    again = cached_policy(tiny_tower, root, tmp_path / "cache")[0].tower_cache
    assert again.folder == first and "creating" not in (out := capsys.readouterr().out)  # reused, not recreated
    assert f"({len(FRAMES)} of {meta.total_frames} frames stored" in out and again.filled.sum() == len(FRAMES)

    info = root / "meta" / "info.json"
    info.write_text(info.read_text() + "\n")  # any change to the dataset's files
    changed_data = cached_policy(tiny_tower, root, tmp_path / "cache")[0].tower_cache.folder
    other = tmp_path / "tower"
    shutil.copytree(tiny_tower, other)
    from safetensors.torch import load_file, save_file

    weights = load_file(other / "model.safetensors")
    key = next(k for k in weights if k.endswith("post_layernorm.bias"))
    weights[key] = weights[key] + 1e-3
    save_file(weights, other / "model.safetensors", metadata={"format": "pt"})
    changed_tower = cached_policy(other, root, tmp_path / "cache")[0].tower_cache.folder
    assert len({first, changed_data, changed_tower}) == 3


def test_augmented_images_are_refused(dataset, tiny_tower, tmp_path):
    """lerobot-train's `--dataset.image_transforms.enable=true` builds exactly these transforms. On a new cache
    (nothing stored to compare with) the first store's check against the dataset's own frames refuses them."""
    policy, meta = cached_policy(tiny_tower, dataset, tmp_path / "cache")
    augment = ImageTransforms(ImageTransformsConfig(enable=True))
    batch = training_batch(policy, meta, dataset, image_transforms=augment)
    with pytest.raises(RuntimeError, match=r"image_transforms\.enable=true"):
        policy.forward(batch)
    assert not policy.tower_cache.filled.any()  # refused before anything was stored


def test_an_unfrozen_tower_and_a_full_disk_are_refused(tmp_path):
    with pytest.raises(ValueError, match="needs a frozen tower"):
        ACTSiglip2Config(cache_tower_features=True, freeze_backbone=False)
    free = shutil.disk_usage(tmp_path).free
    with pytest.raises(OSError, match="tower_cache_dir"):
        ensure_space(2 * free, tmp_path / "not" / "yet")
    ensure_space(1, tmp_path / "not" / "yet")


def test_in_a_two_process_launch_one_process_creates_and_the_other_waits(dataset, tiny_tower, tmp_path):
    """`accelerate launch --multi_gpu` of two processes making the policy, as lerobot-train does on each (with no
    GPU here, accelerate's launcher, torchrun, still starts both, LOCAL_RANK 0 and 1): the first creates the cache
    once; the second, started first (the first comes 3 s late), waits and opens it only after the manifest (written
    last) appeared. Each then stores the frames of its own batches (here: one distinct frame each) into the one
    cache."""
    launch = Path(sys.executable).parent / "accelerate"
    script = Path(__file__).parent / "tower_cache_rank.py"
    config = json.dumps(TINY_ACT)
    cmd = [
        str(launch),
        "launch",
        "--multi_gpu",
        "--num_processes",
        "2",
        "--num_machines",
        "1",
        "--mixed_precision",
        "no",
    ]
    cmd += ["--dynamo_backend", "no", "--main_process_port", str(free_port())]
    cmd += [str(script), str(tiny_tower), str(dataset), str(tmp_path / "cache"), config]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    assert out.count("creating the tower cache") == 1
    assert out.count("waiting for this machine's first process") == 1  # the second, started first, waited
    rows = [json.loads(line.split("OPENED ", 1)[1]) for line in out.splitlines() if "OPENED " in line]
    opened = {r["local_rank"]: r for r in rows}
    assert set(opened) == {0, 1} and opened[0]["folder"] == opened[1]["folder"]
    manifest = Path(opened[0]["folder"]) / "manifest.json"
    assert all(r["at"] >= manifest.stat().st_mtime for r in rows)  # neither began to open it before it was whole
    assert len(list((tmp_path / "cache").iterdir())) == 1  # one folder: no second one, no partial left
    filled = np.load(manifest.parent / "filled.npy")
    assert filled.nonzero()[0].tolist() == sorted(r["frame"] for r in rows)  # both processes' frames


def test_forward_feeds_the_tokens_of_the_batchs_own_frames(dataset, tiny_tower, cache_dir):
    """The backbone's input on the cached path is, camera by camera, the tower's tokens of the batch's frames (in
    the batch's order); the same images under other frames' indices are refused (their thumbnails differ) rather
    than trained on with the wrong tokens."""
    policy, meta = cached_policy(tiny_tower, dataset, cache_dir)
    policy.train()
    batch = training_batch(policy, meta, dataset)
    seen = []
    policy.model.backbone.register_forward_pre_hook(lambda _, args: seen.append(args[0].detach().clone()))
    loss(policy, batch)
    cameras = list(policy.config.image_features)
    assert len(seen) == len(cameras)
    with torch.inference_mode():
        for cam, fed in zip(cameras, seen, strict=True):
            exact = policy.model.backbone.tokens(batch[cam].float())
            assert fed.shape == exact.shape
            assert (fed - exact).abs().max() <= 1e-2 * exact.abs().max()  # float16 storage
    shuffled = dict(batch, index=batch["index"].roll(1))  # each image paired with another frame's tokens
    with pytest.raises(RuntimeError, match="not the frames the cache holds"):
        policy.forward(shuffled)

"""`act_siglip2`: ACT with a frozen SigLIP 2 tower, built tiny from a config (nothing is downloaded)."""

import re
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
from lerobot.policies.act.modeling_act import ACTTemporalEnsembler
from safetensors.torch import load_file
from transformers import Siglip2VisionConfig, Siglip2VisionModel

from lerobot_triman.policies.act_siglip2 import ACTSiglip2Config
from lerobot_triman.policies.act_siglip2.modeling_act_siglip2 import ACTSiglip2Policy

from .conftest import TINY_ACT, TINY_SIGLIP2, lerobot_train

CAMERAS = [f"observation.images.{p}_wrist" for p in ("left", "right", "aux")]
TINY = TINY_SIGLIP2


def make_config(tower: Path, **kwargs) -> ACTSiglip2Config:
    features = {cam: PolicyFeature(type=FeatureType.VISUAL, shape=(3, 24, 32)) for cam in CAMERAS}
    features["observation.state"] = PolicyFeature(type=FeatureType.STATE, shape=(21,))
    return ACTSiglip2Config(
        siglip2_model=str(tower),
        input_features=features,
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(21,))},
        **{**TINY_ACT, **kwargs},
    )


def batch(b=2, chunk=10):
    out = {cam: torch.rand(b, 3, 24, 32) for cam in CAMERAS}
    out["observation.state"] = torch.randn(b, 21)
    out["action"] = torch.randn(b, chunk, 21)
    out["action_is_pad"] = torch.zeros(b, chunk, dtype=torch.bool)
    return out


def test_forward_backward_reaches_everything_but_the_frozen_tower(tiny_tower):
    policy = ACTSiglip2Policy(make_config(tiny_tower))
    policy.train()
    loss, info = policy.forward(batch())
    loss.backward()
    tower = policy.model.backbone.tower
    assert not tower.training  # frozen: stays in eval mode
    assert all(p.grad is None and not p.requires_grad for p in tower.parameters())
    assert policy.model.encoder_img_feat_input_proj.weight.grad is not None
    assert policy.model.action_head.weight.grad is not None and "l1_loss" in info
    optimised = {id(p) for group in policy.get_optim_params() for p in group["params"]}
    assert not optimised & {id(p) for p in tower.parameters()}  # the optimizer does not hold the tower


def test_feature_map_has_one_token_per_patch(tiny_tower):
    policy = ACTSiglip2Policy(make_config(tiny_tower))
    out = policy.model.backbone(torch.rand(2, 3, 24, 32))
    assert out["feature_map"].shape == (2, 32, 4, 4)


def test_select_action_with_temporal_ensembling_is_acts(tiny_tower):
    """Each action is ACT's ensemble of the chunks predicted so far: with w_i = exp(-0.01 i), the oldest chunk
    weighted w_0, step t averages chunk_j[t - j] over j <= t."""
    policy = ACTSiglip2Policy(make_config(tiny_tower, n_action_steps=1, temporal_ensemble_coeff=0.01))
    policy.eval()
    reference = ACTTemporalEnsembler(0.01, chunk_size=10)
    torch.manual_seed(1)
    chunks, actions = [], []
    for _ in range(4):
        obs = {k: v[:1] for k, v in batch().items() if not k.startswith("action")}  # a new observation each step
        chunks.append(policy.predict_action_chunk(obs))
        actions.append(policy.select_action(obs))
        assert actions[-1].shape == (1, 21)
        assert torch.allclose(actions[-1], reference.update(chunks[-1]), atol=1e-6)
    weights = torch.exp(-0.01 * torch.arange(4))
    by_hand = sum(w * chunk[:, 3 - j] for j, (w, chunk) in enumerate(zip(weights, chunks, strict=True)))
    assert torch.allclose(actions[-1], by_hand / weights.sum(), atol=1e-6)
    assert not torch.allclose(actions[-1], chunks[-1][:, 0], atol=1e-3)  # not simply the newest prediction


def test_save_and_reload_without_the_tower_source(tiny_tower, tmp_path):
    """A checkpoint rebuilds the tower from its saved architecture and weights: the source is not needed."""
    source = tmp_path / "tower"
    Siglip2VisionModel(Siglip2VisionConfig(**TINY)).save_pretrained(source)
    policy = ACTSiglip2Policy(make_config(source))
    assert policy.config.siglip2_vision_config["hidden_size"] == 32
    policy.save_pretrained(tmp_path / "ckpt")
    for f in source.iterdir():
        f.unlink()
    source.rmdir()
    again = ACTSiglip2Policy.from_pretrained(tmp_path / "ckpt")
    for (name, a), (_, b) in zip(policy.state_dict().items(), again.state_dict().items(), strict=True):
        assert torch.equal(a, b), name


def test_stock_lerobot_train_trains_act_siglip2_and_the_tower_stays_frozen(dats_output, tiny_tower, tmp_path):
    """Also with the tower cache (`--policy.cache_tower_features=true`, a DataLoader worker), on one episode of
    the dataset (`--dataset.episodes`): the run makes the cache itself and stores only frames its batches read, logs
    the same losses as the uncached run step by step (fp16 tokens) and saves an ordinary checkpoint that acts with
    no cache."""
    episode = 1
    policy = ["--policy.type=act_siglip2", f"--policy.siglip2_model={tiny_tower}", f"--dataset.episodes=[{episode}]"]
    checkpoint, log = lerobot_train(dats_output, tmp_path / "train", tmp_path / "home", policy, steps=3)
    cache = [*policy, "--policy.cache_tower_features=true"]
    cached, cached_log = lerobot_train(dats_output, tmp_path / "cached", tmp_path / "home", cache, 3, num_workers=1)
    assert "creating the tower cache" in cached_log and "creating the tower cache" not in log
    (manifest,) = (tmp_path / "home" / "cache" / "act_siglip2_tower").glob("*/manifest.json")
    stored = set(np.load(manifest.parent / "filled.npy").nonzero()[0].tolist())
    row = LeRobotDatasetMetadata("local/raw_dats", root=dats_output).episodes[episode]
    assert stored and stored <= set(range(row["dataset_from_index"], row["dataset_to_index"]))
    assert len(stored) <= 3 * 2  # at most the 3 steps' batches of 2 frames
    losses, cached_losses = (
        [float(v) for v in re.findall(r"step:\S+ .*?\bloss:(\S+)", text)] for text in (log, cached_log)
    )
    assert len(losses) == 3 and cached_losses == pytest.approx(losses, rel=2e-3), (losses, cached_losses)

    # Frozen means frozen: after three optimizer steps the tower's weights are the pretrained ones.
    trained = load_file(checkpoint / "model.safetensors")
    pretrained = load_file(tiny_tower / "model.safetensors")
    tower = {k.removeprefix("model.backbone.tower."): v for k, v in trained.items() if ".backbone.tower." in k}
    assert tower and all(torch.equal(tower[k], pretrained[k]) for k in pretrained)
    cached_weights = load_file(cached / "model.safetensors")
    assert cached_weights.keys() == trained.keys()  # nothing of the cache in the checkpoint
    assert all(torch.allclose(cached_weights[k], v, atol=1e-4) for k, v in trained.items())

    # LeRobot's usual loading gives a policy that returns 21-value actions for triman_piper, with or without the
    # cache option in its config (a loaded policy has no dataset, so it runs its tower).
    from lerobot.policies.factory import get_policy_class

    for path in (checkpoint, cached):
        policy = get_policy_class("act_siglip2").from_pretrained(path)
        assert policy.tower_cache is None and policy.config.cache_tower_features == (path == cached)
        policy.eval()
        obs = {k: v[:1] for k, v in batch().items() if not k.startswith("action")}
        assert policy.select_action(obs).shape == (1, 21)

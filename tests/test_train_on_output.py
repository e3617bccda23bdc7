"""Stock `lerobot-train` trains LeRobot's ACT on a DATS output dataset, and the saved policy acts."""

import math
import re

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.factory import make_pre_post_processors

from .conftest import lerobot_train

STEPS = 20


def test_lerobot_train_act_on_a_dats_dataset(dats_output, tmp_path):
    policy = ["--policy.type=act", "--policy.pretrained_backbone_weights=null", "--policy.optimizer_lr=1e-3"]
    checkpoint, log = lerobot_train(dats_output, tmp_path / "train", tmp_path / "home", policy, steps=STEPS)
    assert (checkpoint / "model.safetensors").is_file() and (checkpoint / "config.json").is_file()

    # LeRobot logs every step ("step:7 smpl:14 ... loss:3.141 ..."): finite, and falling over the run. Batches of
    # two make single steps noisy (without learning the mean moves a few percent): the last five steps' mean must
    # be under half the first five's (measured: about a sixth).
    losses = [float(v) for v in re.findall(r"step:\S+ .*?\bloss:(\S+)", log)]
    assert len(losses) == STEPS and all(math.isfinite(v) for v in losses), losses
    assert sum(losses[-5:]) < 0.5 * sum(losses[:5]), losses

    # The checkpoint loads with its processors, as lerobot-rollout loads it, and acts on a retimed frame.
    policy = ACTPolicy.from_pretrained(checkpoint)
    preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=checkpoint)
    dataset = LeRobotDataset("local/raw_dats", root=dats_output, video_backend="pyav")
    frame = dataset[len(dataset) // 2]
    observation = {k: v for k, v in frame.items() if k.startswith("observation.")}
    action = postprocessor(policy.select_action(preprocessor(observation)))
    assert action.shape == (1, 21) and torch.isfinite(action).all()

"""The study's trainer feeds ACT the batches stock lerobot-train would: LeRobotDataset's own items with the
action chunk of `delta_timestamps`, padding included."""

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from benchmarks.closed_loop_train import Frames
from lerobot_triman.envs.triman_sim.demonstrations import record_demonstrations

FPS, CHUNK = 25, 50


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("frames") / "bag_tape"
    record_demonstrations("bag_tape", 2, "local/bag_tape", root, fps=FPS, obs_type="wrist_view_agent_pos")
    return root


def test_in_memory_batches_equal_lerobot_datasets_items(dataset):
    stock = LeRobotDataset("local/bag_tape", root=dataset, delta_timestamps={"action": [i / FPS for i in range(CHUNK)]})
    frames = Frames(LeRobotDataset("local/bag_tape", root=dataset), CHUNK)
    assert len(frames) == len(stock) and frames.keys == ("observation.state", "observation.environment_state")
    last = len(stock) - 1
    first_end = int(stock.meta.episodes["dataset_to_index"][0]) - 1  # the first episode's last frame
    rows = np.array([0, 7, first_end - CHUNK, first_end - 3, first_end, first_end + 1, last - 10, last])
    batch = frames.batch(rows)
    for i, row in enumerate(rows):
        item = stock[int(row)]
        for key in (*frames.keys, "action", "action_is_pad"):
            torch.testing.assert_close(batch[key][i], item[key], msg=f"{key} of frame {row}")
    assert batch["action_is_pad"][4].sum() == CHUNK - 1 and not batch["action_is_pad"][5].any()


def study_act():
    """The closed-loop study's ACT config, from its fields as closed_loop_train.py receives them (JSON)."""
    import json

    from lerobot.configs.policies import PreTrainedConfig

    from benchmarks import closed_loop

    fields = json.loads(json.dumps(closed_loop.policy_fields(closed_loop.parse_args(["--observation=wrist_view"]))))
    return PreTrainedConfig.get_choice_class(fields.pop("type"))(device="cpu", **fields)


def act_siglip2():
    from lerobot_triman.policies.act_siglip2.configuration_act_siglip2 import ACTSiglip2Config

    return ACTSiglip2Config(device="cpu")


@pytest.mark.parametrize("make_config", [study_act, act_siglip2])
def test_the_policy_sees_the_wrist_view_standardised(dataset, make_config):
    """ACT's own default leaves `observation.environment_state` in metres; the study's ACT and act_siglip2
    standardise it as they do the joints, so a rim's offset of a few centimetres is a change of order one at the
    network's input."""
    from lerobot.configs.types import FeatureType
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.utils.feature_utils import dataset_to_policy_features

    config = make_config()
    data = LeRobotDataset("local/bag_tape", root=dataset)
    features = dataset_to_policy_features(data.meta.features)  # as make_policy fills the config's features
    config.input_features = {k: f for k, f in features.items() if f.type is not FeatureType.ACTION}
    config.output_features = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
    preprocessor, _ = make_pre_post_processors(config, dataset_stats=data.meta.stats)
    frames = Frames(data, config.chunk_size)
    view = preprocessor(frames.batch(np.arange(len(frames))))["observation.environment_state"]
    varied = torch.from_numpy(np.asarray(data.meta.stats["observation.environment_state"]["std"]) > 1e-6)
    torch.testing.assert_close(view[:, varied].mean(0), torch.zeros(int(varied.sum())), atol=1e-3, rtol=0)
    torch.testing.assert_close(view[:, varied].std(0), torch.ones(int(varied.sum())), atol=1e-2, rtol=0)

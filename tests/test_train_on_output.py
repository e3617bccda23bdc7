"""Stock `lerobot-train` trains LeRobot's ACT on a DATS output dataset."""

from .conftest import lerobot_train


def test_lerobot_train_act_on_a_dats_dataset(dats_output, tmp_path):
    policy = ["--policy.type=act", "--policy.pretrained_backbone_weights=null"]
    checkpoint = lerobot_train(dats_output, tmp_path / "train", tmp_path / "home", policy)
    assert (checkpoint / "model.safetensors").is_file() and (checkpoint / "config.json").is_file()

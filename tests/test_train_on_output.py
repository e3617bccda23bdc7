"""Stock `lerobot-train` trains LeRobot's ACT on a DATS output dataset."""

import os
import subprocess
import sys
from pathlib import Path


def test_lerobot_train_act_on_a_dats_dataset(dats_output, tmp_path):
    train = Path(sys.executable).parent / "lerobot-train"
    out = tmp_path / "train"
    cmd = [
        str(train),
        "--dataset.repo_id=local/raw_dats",
        f"--dataset.root={dats_output}",
        "--dataset.video_backend=pyav",
        "--policy.type=act",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.pretrained_backbone_weights=null",
        "--policy.dim_model=32",
        "--policy.n_heads=2",
        "--policy.dim_feedforward=64",
        "--policy.n_encoder_layers=1",
        "--policy.n_vae_encoder_layers=1",
        "--policy.chunk_size=10",
        "--policy.n_action_steps=10",
        "--batch_size=2",
        "--steps=2",
        "--num_workers=0",
        "--log_freq=1",
        "--save_freq=2",
        "--wandb.enable=false",
        f"--output_dir={out}",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(tmp_path / "home")}
    result = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    checkpoint = out / "checkpoints" / "000002" / "pretrained_model"
    assert (checkpoint / "model.safetensors").is_file() and (checkpoint / "config.json").is_file()

"""Stock `lerobot-record` records `triman_piper` on the sim backend, no hardware anywhere."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from .conftest import STATE_NAMES


def test_lerobot_record_writes_a_tri_arm_dataset(tmp_path):
    record = Path(sys.executable).parent / "lerobot-record"
    root = tmp_path / "rec"
    cmd = [
        str(record),
        "--robot.type=triman_piper",
        "--robot.backend=sim",
        "--robot.id=sim",
        "--teleop.type=triman_scripted",
        "--dataset.repo_id=local/rec",
        f"--dataset.root={root}",
        "--dataset.fps=50",
        "--dataset.num_episodes=1",
        "--dataset.episode_time_s=2",
        "--dataset.reset_time_s=0",
        "--dataset.push_to_hub=false",
        "--dataset.single_task=Sway all three arms",
        "--display_data=false",
        "--play_sounds=false",
        "--robot.feedback_timeout_s=2.0",  # the simulated arms share this process: a loaded machine stalls them
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_CALIBRATION": str(tmp_path / "calibration")}
    result = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]

    ds = LeRobotDataset("local/rec", root=root, video_backend="pyav")
    assert ds.meta.robot_type == "triman_piper" and ds.num_episodes == 1
    assert ds.meta.features["observation.state"]["names"] == STATE_NAMES
    assert ds.meta.features["action"]["names"] == STATE_NAMES
    assert ds.meta.video_keys == [f"observation.images.{p}_wrist" for p in ("left", "right", "aux")]
    assert 80 <= ds.num_frames <= 101  # 2 s at 50 fps
    state = np.asarray(ds.hf_dataset["observation.state"])
    assert np.ptp(state[:, 0]) > 1.0  # the scripted operator moved the left arm's first joint
    frame = ds[ds.num_frames - 1]["observation.images.left_wrist"]
    assert tuple(frame.shape) == (3, 96, 128)

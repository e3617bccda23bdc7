"""Stock LeRobot commands drive `triman_piper` on the sim backend, no hardware anywhere, with the defaults: the
simulated arms boot enabled far from where the commands start, and the robot's own first-motion guard is all
that keeps them slow (measured from the simulator's own trace)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from .conftest import STATE_NAMES, save_untrained_act
from .sim_trace import assert_first_motion_was_slow

BIN = Path(sys.executable).parent
ARMS = ("left", "right", "aux")
# The feedback watchdog (its own test: test_triman_piper) at 0.5 s: beside the rest of the suite on 2 cores the
# simulator's frames can arrive 0.25 s late, which stops the arm as it should, and these tests are about the rest.
SIM_ROBOT = ["--robot.type=triman_piper", "--robot.backend=sim", "--robot.id=sim", "--robot.feedback_timeout_s=0.5"]


def run(command: str, args: list[str], tmp_path: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_CALIBRATION": str(tmp_path / "calibration")}
    result = subprocess.run([str(BIN / command), *args], capture_output=True, text=True, env=env, timeout=timeout)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def test_lerobot_record_writes_a_tri_arm_dataset_and_first_motion_is_slow(tmp_path):
    root, trace = tmp_path / "rec", tmp_path / "trace.npz"
    run(
        "lerobot-record",
        [
            *SIM_ROBOT,
            f"--robot.sim_trace={trace}",
            "--teleop.type=triman_scripted",  # holds a pose 50 deg (J3) from the boot pose until engaged, then sways
            "--dataset.repo_id=local/rec",
            f"--dataset.root={root}",
            "--dataset.fps=50",
            "--dataset.num_episodes=1",
            "--dataset.episode_time_s=12",  # the approach from the boot pose (2.5 s) has room on a loaded machine
            "--dataset.reset_time_s=0",
            "--dataset.push_to_hub=false",
            "--dataset.single_task=Sway all three arms",
            "--display_data=false",
            "--play_sounds=false",
        ],
        tmp_path,
    )
    travelled = assert_first_motion_was_slow(trace)
    assert min(travelled.values()) > 40  # they came all the way from the boot pose, slowly

    ds = LeRobotDataset("local/rec", root=root, video_backend="pyav")
    assert ds.meta.robot_type == "triman_piper" and ds.num_episodes == 1
    assert ds.meta.features["observation.state"]["names"] == STATE_NAMES
    assert ds.meta.features["action"]["names"] == STATE_NAMES
    assert ds.meta.video_keys == [f"observation.images.{p}_wrist" for p in ("left", "right", "aux")]
    assert 300 <= ds.num_frames <= 601  # 12 s at 50 fps; LeRobot's record loop drops ticks on a loaded machine
    state = np.asarray(ds.hf_dataset["observation.state"])
    assert np.ptp(state[:, 0]) > 1.0  # the scripted operator moved the left arm's first joint
    frame = ds[ds.num_frames - 1]["observation.images.left_wrist"]
    assert tuple(frame.shape) == (3, 96, 128)


def test_lerobot_teleoperate_first_motion_is_slow(tmp_path):
    trace = tmp_path / "trace.npz"
    run(
        "lerobot-teleoperate",
        [*SIM_ROBOT, f"--robot.sim_trace={trace}", "--teleop.type=triman_scripted", "--teleop_time_s=12", "--fps=50"],
        tmp_path,
    )
    assert_first_motion_was_slow(trace)


@pytest.fixture(scope="session")
def random_act_checkpoint(tmp_path_factory) -> Path:
    """An untrained ACT for triman_piper's features: its actions are anywhere within +-3 std of the stats."""
    from lerobot.configs.types import FeatureType, PolicyFeature

    cameras = {f"observation.images.{p}_wrist": PolicyFeature(FeatureType.VISUAL, (3, 96, 128)) for p in ARMS}
    vector = {"mean": torch.zeros(21), "std": torch.full((21,), 30.0)}
    image = {"mean": torch.full((3, 1, 1), 0.5), "std": torch.full((3, 1, 1), 0.25)}
    stats = {"observation.state": vector, "action": vector, **dict.fromkeys(cameras, image)}
    inputs = {"observation.state": PolicyFeature(FeatureType.STATE, (21,)), **cameras}
    return save_untrained_act(tmp_path_factory.mktemp("policy") / "random_act", inputs, stats)


def test_a_policy_rollout_first_motion_is_slow(tmp_path, random_act_checkpoint):
    trace = tmp_path / "trace.npz"
    run(
        "lerobot-rollout",
        [
            "--strategy.type=base",
            f"--policy.path={random_act_checkpoint}",
            "--policy.device=cpu",
            *SIM_ROBOT,
            f"--robot.sim_trace={trace}",
            "--task=anything",
            "--duration=5",
            "--fps=30",
        ],
        tmp_path,
    )
    # An untrained policy's commands jump around: the arms creep toward them and may never engage.
    assert_first_motion_was_slow(trace, require_engaged=False)

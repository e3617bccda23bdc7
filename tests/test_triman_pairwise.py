"""`triman_pairwise`: Piper leaders over CAN (simulated), keys, the scripted operator and the mode trace."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_triman.piper_spec import FEATURES, REST_POSE
from lerobot_triman.processors.dats.annotations import errors, parse_sidecar
from lerobot_triman.processors.dats.audit import audit_episode
from lerobot_triman.processors.dats.schedule import schedule
from lerobot_triman.scripts.lerobot_dats import main as lerobot_dats
from lerobot_triman.teleoperators import TriManPairwise, TriManPairwiseConfig
from lerobot_triman.teleoperators.triman_pairwise.leaders import LeaderError
from lerobot_triman.teleoperators.triman_pairwise.scripted import TASKS, ScriptedOperator


def rest_with(**changes):
    joints = [REST_POSE[f"joint_{i}.pos"] for i in range(1, 7)]
    for k, v in changes.items():
        joints[int(k[-1]) - 1] = v
    return joints


@pytest.fixture
def teleop():
    t = TriManPairwise(TriManPairwiseConfig(leader="sim", keyboard="none", leader_timeout_s=0.5))
    t.connect()
    time.sleep(0.1)
    yield t
    t.disconnect()


def settle():
    time.sleep(0.05)  # a few 200 Hz leader frames


def test_every_tick_commands_all_three_arms_and_the_unselected_one_holds(teleop):
    action = teleop.get_action()
    assert set(action) == {f"{p}_{k}" for p in ("left", "right", "aux") for k in FEATURES}
    assert teleop.mode == "LR"
    teleop.sim_leaders.arms["B"].hand_guide(rest_with(j1=1.5), 5.0)
    settle()
    action = teleop.get_action()
    assert action["right_joint_1.pos"] == pytest.approx(1.5, abs=1e-3) and action["aux_joint_1.pos"] == 0.0


def test_engaging_an_arm_waits_for_its_leader_and_never_jumps(teleop):
    teleop.get_action()
    a = teleop.sim_leaders.arms["A"]
    a.hand_guide(rest_with(j2=45.0), 5.0)  # leader A far from the aux arm's held pose
    settle()
    teleop.set_mode("RO")  # A now drives O
    action = teleop.get_action()
    assert action["aux_joint_2.pos"] == REST_POSE["joint_2.pos"]  # gated: held
    assert teleop.switch.waiting() == {"O": {"joint_2.pos": pytest.approx(35.0, abs=1e-3)}}
    assert action["left_joint_2.pos"] == REST_POSE["joint_2.pos"]  # L, released, holds its last command
    a.hand_guide(rest_with(j2=13.0), 5.0)
    settle()
    steps = []
    for _ in range(3):
        before = action["aux_joint_2.pos"]
        action = teleop.get_action()
        steps.append(action["aux_joint_2.pos"] - before)
    assert steps == pytest.approx([2.0, 1.0, 0.0])  # follows, slew-limited to 2 deg per tick


def test_keys_switch_modes(teleop):
    teleop._on_key("2")
    teleop.get_action()
    assert teleop.mode == "LO" and teleop.mode_index == 1
    teleop._on_key("x")  # not a mode key
    teleop.get_action()
    assert teleop.mode == "LO"


def test_a_leader_not_in_teaching_mode_is_refused(monkeypatch):
    from lerobot_triman.sim.piper_can import PiperCanSimulator

    monkeypatch.setattr(PiperCanSimulator, "set_teaching_mode", lambda self, on=True: None)
    t = TriManPairwise(TriManPairwiseConfig(leader="sim", keyboard="none"))
    with pytest.raises(LeaderError, match=r"leader A on .* sends no joint commands; it is not in teaching mode"):
        t.connect()
    t.sim_leaders.stop()


@pytest.mark.parametrize("task", sorted(TASKS))
def test_scripted_annotations_validate_and_dats_shortens_them(task):
    """Run a whole scripted episode through the real switching path; its ground truth must schedule shorter."""
    t = TriManPairwise(TriManPairwiseConfig(leader="scripted", script=task, seed=3))
    t.connect()
    previous = t.get_action()
    modes = set()
    while t.operator.tick <= t.operator.finished_tick + 5:
        action = t.get_action()
        modes.add(t.mode)
        assert max(abs(action[k] - previous[k]) for k in action) <= 3.0 + 1e-9  # never a jump
        previous = action
    t.disconnect()
    line = t.episode_annotation(0)
    episodes, problems = parse_sidecar([json.dumps(line)], task, ("L", "R", "O"))
    assert errors(problems) == [] and len(line["segments"]) == len(TASKS[task])
    graph = episodes[0].graph
    frames = t.operator.tick
    audit = audit_episode(graph, schedule(graph), task=task, fps=50, recorded_samples=frames, horizon=100)
    assert audit.durations_s["dats"] < audit.durations_s["gap"] < audit.durations_s["raw"]
    assert audit.coverage["dats"] >= audit.coverage["raw"] and len(modes) >= 2


def test_the_operator_restarts_its_script_each_episode():
    op = ScriptedOperator("bag_tape", 50, seed=1)
    for _ in range(op.finished_tick + 1):
        op.step()
    assert len(op.done) == 4
    op.begin_episode(tick=1)
    assert op.done == [] and op.tick == 1 and op.annotation(1) == {"episode_index": 1, "segments": []}


def test_record_in_sim_then_retime_then_load(tmp_path):
    """lerobot-triman-record (scripted operator) -> lerobot-dats -> LeRobotDataset; stock lerobot-record works too."""
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_CALIBRATION": str(tmp_path / "calibration")}
    common = [
        "--robot.type=triman_piper",
        "--robot.backend=sim",
        "--robot.id=sim",
        "--robot.feedback_timeout_s=2.0",
        "--teleop.type=triman_pairwise",
        "--teleop.leader=scripted",
        "--teleop.script=bag_tape",
        "--dataset.fps=50",
        "--dataset.num_episodes=1",
        "--dataset.reset_time_s=0",
        "--dataset.push_to_hub=false",
        "--dataset.single_task=Tape into the bag",
        "--display_data=false",
        "--play_sounds=false",
    ]

    def record(command: str, repo_id: str, root: Path, seconds: float) -> None:
        cmd = [
            str(bin_dir / command),
            *common,
            f"--dataset.repo_id={repo_id}",
            f"--dataset.root={root}",
            f"--dataset.episode_time_s={seconds}",
        ]
        result = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
        assert result.returncode == 0, result.stderr[-3000:]

    raw = tmp_path / "raw"
    record("lerobot-triman-record", "local/raw", raw, 14)

    ds = LeRobotDataset("local/raw", root=raw, video_backend="pyav")
    assert ds.meta.features["teleop.mode"]["dtype"] == "int64"
    modes = np.asarray(ds.hf_dataset["teleop.mode"]).reshape(-1)
    assert set(np.unique(modes)) <= {0, 1, 2} and len(np.unique(modes)) >= 2  # the operator switched pairs
    (line,) = (raw / "meta/dats/annotations.jsonl").read_text().splitlines()
    assert len(json.loads(line)["segments"]) == 4 and "fingerprint" in json.loads(line)

    out = tmp_path / "dats"
    assert lerobot_dats(["--repo-id", "local/raw", "--root", str(raw), "--output-root", str(out)]) == 0
    retimed = LeRobotDataset("local/raw_dats", root=out, video_backend="pyav")
    assert "teleop.mode" not in retimed.meta.features  # cannot be retimed: dropped
    report = json.loads((out / "meta/dats/report.json").read_text())
    episode = report["episodes"][0]
    assert episode["durations_s"]["dats"] < episode["durations_s"]["raw"]
    assert episode["coverage"]["dats"] > episode["coverage"]["raw"]
    assert retimed[len(retimed) - 1]["observation.images.aux_wrist"].shape == (3, 96, 128)

    stock = tmp_path / "stock"
    record("lerobot-record", "local/stock", stock, 1)
    assert "teleop.mode" not in LeRobotDataset("local/stock", root=stock, video_backend="pyav").meta.features

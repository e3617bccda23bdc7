"""`triman_pairwise`: Piper leaders over CAN (simulated), keys, the scripted operator and the mode trace."""

import json
import logging
import time

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_triman.piper_spec import FEATURES, REST_POSE
from lerobot_triman.processors.dats.annotations import errors, parse_sidecar
from lerobot_triman.processors.dats.audit import audit_episode
from lerobot_triman.processors.dats.schedule import schedule
from lerobot_triman.scripts.lerobot_dats import main as lerobot_dats
from lerobot_triman.teleoperators import TriManPairwise, TriManPairwiseConfig, followers
from lerobot_triman.teleoperators.triman_pairwise.leaders import LeaderError
from lerobot_triman.teleoperators.triman_pairwise.scripted import TASKS, ScriptedOperator
from lerobot_triman.teleoperators.triman_pairwise.triman_pairwise import NoStartPoseError

from .conftest import record_sim


def rest_with(**changes):
    joints = [REST_POSE[f"joint_{i}.pos"] for i in range(1, 7)]
    for k, v in changes.items():
        joints[int(k[-1]) - 1] = v
    return joints


J2 = REST_POSE["joint_2.pos"]


@pytest.fixture
def teleop():
    # no robot in this process: the followers' start pose is given
    config = TriManPairwiseConfig(leader="sim", keyboard="none", leader_timeout_s=0.5, initial_pose=dict(REST_POSE))
    t = TriManPairwise(config)
    t.connect()
    yield t
    t.disconnect()


def guide(teleop, channel, joints, gripper_mm=5.0):
    """Move a simulated leader by hand and wait until its frames say so."""
    teleop.sim_leaders.arms[channel].hand_guide(joints, gripper_mm)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        pose = teleop.leaders[channel].read()
        if all(abs(pose[f"joint_{i + 1}.pos"] - v) < 1e-6 for i, v in enumerate(joints)):
            return
        time.sleep(0.01)
    raise AssertionError(f"leader {channel} never reached {joints}")


def test_every_tick_commands_all_three_arms_and_the_unselected_one_holds(teleop):
    action = teleop.get_action()
    assert set(action) == {f"{p}_{k}" for p in ("left", "right", "aux") for k in FEATURES}
    assert teleop.mode == "LR"
    guide(teleop, "B", rest_with(j1=1.5), REST_POSE["gripper.pos"])
    action = teleop.get_action()
    assert action["right_joint_1.pos"] == pytest.approx(1.5, abs=1e-3) and action["aux_joint_1.pos"] == 0.0


def test_engaging_an_arm_waits_for_its_leader_and_never_jumps(teleop, caplog):
    for channel in "AB":  # the simulated leaders boot far from the held pose
        guide(teleop, channel, rest_with(), REST_POSE["gripper.pos"])
    with caplog.at_level(logging.INFO):
        teleop.get_action()
    assert "arm L engaged: it follows leader A" in caplog.text
    guide(teleop, "A", rest_with(j2=J2 + 35.0))  # leader A far from the aux arm's held pose
    caplog.clear()
    teleop.set_mode("RO")  # A now drives O
    with caplog.at_level(logging.INFO):
        action = teleop.get_action()
    assert "arm L released from leader A: it holds its last command" in caplog.text
    assert action["aux_joint_2.pos"] == J2  # gated: held
    assert teleop.switch.waiting() == {"O": {"joint_2.pos": pytest.approx(35.0, abs=1e-3)}}
    assert action["left_joint_2.pos"] == J2  # L, released, holds its last command
    guide(teleop, "A", rest_with(j2=J2 + 3.0))
    steps = []
    for _ in range(3):
        before = action["aux_joint_2.pos"]
        action = teleop.get_action()
        steps.append(action["aux_joint_2.pos"] - before)
    assert steps == pytest.approx([2.0, 1.0, 0.0])  # follows, slew-limited to 2 deg per tick


def test_hold_freezes_every_arm_and_resume_re_engages_through_the_gate(teleop):
    for channel in "AB":
        guide(teleop, channel, rest_with(), REST_POSE["gripper.pos"])
    held = teleop.get_action()
    teleop._on_key("h")
    guide(teleop, "A", rest_with(j1=1.0))
    assert teleop.get_action() == held and teleop.switch.on_hold
    teleop._on_key("r")  # L's leader is off by 1 deg: within the gate, it follows again
    assert teleop.get_action()["left_joint_1.pos"] == pytest.approx(1.0, abs=1e-3)


def test_a_leader_whose_frames_stop_stops_teleoperation(teleop):
    teleop.get_action()
    teleop.sim_leaders.arms["B"].stop_feedback()
    time.sleep(0.8)
    with pytest.raises(LeaderError, match="leader B on"):
        teleop.get_action()


def test_keys_switch_modes(teleop):
    teleop._on_key("2")
    teleop.get_action()
    assert teleop.mode == "LO" and teleop.mode_index == 1
    teleop._on_key("x")  # not a mode key
    teleop.get_action()
    assert teleop.mode == "LO"


def test_a_leader_that_is_a_follower_is_refused(monkeypatch):
    from lerobot_triman.sim import world

    class UntaughtWorld(world.SimWorld):
        def __init__(self, names, **options):
            super().__init__(names, **{**options, "teaching": ()})  # never set as leaders: followers

    monkeypatch.setattr(world, "SimWorld", UntaughtWorld)
    t = TriManPairwise(TriManPairwiseConfig(leader="sim", keyboard="none"))
    with pytest.raises(LeaderError, match=r"leader A on .*: this is a follower \(it sends joint feedback\), not a"):
        t.connect()
    assert t.sim_leaders is None and not t.is_connected  # the simulated leaders were stopped


class FakeRobot:
    """What a teleoperator sees of a connected triman_piper: its present pose and per-arm engagement."""

    def __init__(self, pose):
        self.pose, self.engaged = pose, {"left": False, "right": False, "aux": False}

    def present_pose(self):
        return dict(self.pose)


def robot_pose(j1=35.0, j2=70.0):
    return {
        f"{p}_{k}": v
        for p in ("left", "right", "aux")
        for k, v in {**REST_POSE, "joint_1.pos": j1, "joint_2.pos": j2}.items()
    }


def scripted(monkeypatch, robot, **config):
    monkeypatch.setattr(followers, "follower_robot", lambda: robot)
    t = TriManPairwise(TriManPairwiseConfig(leader="scripted", **config))
    t.connect()
    return t


def test_the_held_poses_start_at_the_connected_robots_pose(monkeypatch, caplog):
    t = scripted(monkeypatch, FakeRobot(robot_pose()))
    t.send_feedback(robot_pose(j1=-10.0))  # the robot in this process wins
    with caplog.at_level(logging.INFO):
        assert t.get_action() == robot_pose()
    assert "start holding the present pose of the triman_piper connected in this process" in caplog.text
    t.disconnect()


def test_the_held_poses_start_at_the_feedback_else_at_initial_pose(monkeypatch, caplog):
    t = scripted(monkeypatch, None)
    t.send_feedback(robot_pose(j1=-10.0))
    with caplog.at_level(logging.INFO):
        assert t.get_action() == robot_pose(j1=-10.0)
    assert "start holding the followers' pose given by send_feedback" in caplog.text
    t.disconnect()
    t = scripted(monkeypatch, None, initial_pose={**REST_POSE, "joint_1.pos": 12.0})
    caplog.clear()
    with caplog.at_level(logging.INFO):
        assert t.get_action() == robot_pose(j1=12.0, j2=J2)
    assert "start holding --teleop.initial_pose (no triman_piper connected in this process" in caplog.text
    t.disconnect()
    t = scripted(monkeypatch, None)  # nothing says where the followers stand: no made-up first command
    with pytest.raises(NoStartPoseError, match=r"where the followers stand is unknown .* Fix: drive the robot from"):
        t.get_action()
    t.disconnect()


def test_the_scripted_operator_waits_for_engagement_and_annotates_the_ticks_it_moved(monkeypatch):
    robot = FakeRobot(robot_pose())
    t = scripted(monkeypatch, robot, script="lid_eraser", seed=2, max_step_deg=1000.0, max_step_mm=1000.0)
    engage_at = 37
    actions = []
    for _ in range(engage_at):
        actions.append(t.get_action())
        assert actions[-1] == robot_pose() and t.operator.waiting and t.switch.waiting() == {}
    robot.engaged = {"left": True, "right": True, "aux": True}
    while t.operator.tick <= t.operator.finished_tick + 5:
        actions.append(t.get_action())
        assert t.switch.waiting() == {}  # every gate opens at once: the leaders start at the held poses
    assert t.operator.start_tick == engage_at
    line = t.episode_annotation(0)
    assert len(line["segments"]) == len(TASKS["lid_eraser"])
    windows = {arm: [] for arm in "LRO"}
    for s in line["segments"]:
        first, end = round(s["start"] * 50), round(s["end"] * 50)
        for arm in s["arms"]:
            windows[arm].append((first, end))
    assert min(first for w in windows.values() for first, _ in w) > engage_at
    prefixes = {"L": "left_", "R": "right_", "O": "aux_"}
    for arm, spans in windows.items():
        moved = [
            i
            for i in range(1, len(actions))
            if any(actions[i][k] != actions[i - 1][k] for k in actions[i] if k.startswith(prefixes[arm]))
        ]
        assert all(any(first < i < end for first, end in spans) for i in moved)  # moves only inside its segments
        for first, end in spans:  # and every segment moves from its first tick on, and ends by its end
            inside = [i for i in moved if first < i < end]
            assert inside[0] == first + 1 and inside[-1] <= end - 1
    t.disconnect()


def test_with_the_sim_robot_the_script_starts_where_the_arms_boot_once_engaged():
    from lerobot_triman.robots import TriManPiper, TriManPiperConfig

    robot = TriManPiper(TriManPiperConfig(backend="sim", id="sim", feedback_timeout_s=2.0))
    robot.connect()
    t = TriManPairwise(TriManPairwiseConfig(leader="scripted", script="bag_tape"))
    t.connect()
    try:
        boot = robot.present_pose()
        assert max(abs(boot[k] - REST_POSE[k.split("_", 1)[1]]) for k in boot) > 10  # far from the built-in pose
        action, engaged = t.get_action(), False
        for _ in range(250):
            if not t.operator.waiting:
                break
            assert action == pytest.approx(boot, abs=0.01)  # nothing moves while the robot approaches
            robot.send_action(action)
            time.sleep(0.02)
            engaged = all(robot.engaged.values())
            action = t.get_action()
        assert engaged and not t.operator.waiting and t.switch.waiting() == {}
    finally:
        t.disconnect()
        robot.disconnect()


@pytest.mark.parametrize("task", sorted(TASKS))
def test_scripted_annotations_validate_and_dats_shortens_them(task):
    """Run a whole scripted episode through the real switching path; its ground truth must schedule shorter."""
    t = TriManPairwise(TriManPairwiseConfig(leader="scripted", script=task, seed=3, initial_pose=dict(REST_POSE)))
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
    durations = audit.durations_s
    assert durations["gap"] < durations["raw"]
    if task == "tray_hold":  # the support is the critical path: DATS moves R's stream into it, no shorter
        assert durations["dats"] == pytest.approx(durations["gap"], abs=0.03)
    elif task == "tote_cards":  # the raw overlap breaks an order DATS restores: longer than Gap by the overlap
        overlap = [p for p in problems if "DATS will enforce the edge" in p.message]
        release, box = (next(s for s in line["segments"] if s["id"] == sid) for sid in ("release_tote", "insert_box"))
        assert overlap and durations["dats"] == pytest.approx(
            durations["gap"] + box["end"] - release["start"], abs=0.03
        )
    else:
        assert durations["dats"] < durations["gap"]
    assert audit.coverage["dats"] >= audit.coverage["raw"] and len(modes) >= 2


def test_the_operator_restarts_its_script_each_episode():
    op = ScriptedOperator("bag_tape", 50, seed=1)
    held = {arm: dict(REST_POSE) for arm in "LRO"}
    for _ in range(op.finished_tick + 1):
        op.step(held)
    assert len(op.done) == 4
    op.begin_episode(tick=1)
    assert op.done == [] and op.tick == 1 and op.annotation(1) == {"episode_index": 1, "segments": []}
    assert op.waiting  # the script clock starts again at the next engaged tick


def test_record_in_sim_then_retime_then_load(bag_tape_recording, tmp_path):
    """lerobot-triman-record (scripted operator) -> lerobot-dats -> LeRobotDataset; stock lerobot-record works too."""
    raw = bag_tape_recording

    ds = LeRobotDataset("local/raw", root=raw, video_backend="pyav")
    assert ds.meta.features["teleop.mode"]["dtype"] == "int64"
    modes = np.asarray(ds.hf_dataset["teleop.mode"]).reshape(-1)
    assert set(np.unique(modes)) <= {0, 1, 2} and len(np.unique(modes)) >= 2  # the operator switched pairs
    (line,) = (raw / "meta/dats/annotations.jsonl").read_text().splitlines()
    assert len(json.loads(line)["segments"]) == 4 and "fingerprint" in json.loads(line)
    # The episode ended with its script, the arms given SETTLE_S to settle, not at --dataset.episode_time_s=18.
    script_end_s = max(segment["end"] for segment in json.loads(line)["segments"]) + ScriptedOperator.SETTLE_S
    assert abs(ds.num_frames - script_end_s * 50) <= 2 and script_end_s < 17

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
    record_sim("lerobot-record", "local/stock", stock, 1)
    assert "teleop.mode" not in LeRobotDataset("local/stock", root=stock, video_backend="pyav").meta.features

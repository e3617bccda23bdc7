"""`triman_piper` on the sim backend: the real piper_sdk talking CAN frames to three simulated Pipers."""

import math
import time

import numpy as np
import pytest

from lerobot_triman.piper_spec import FEATURES, REST_POSE
from lerobot_triman.robots import TriManPiper, TriManPiperConfig
from lerobot_triman.robots.piper_arm import PiperArmConfig, PiperArmError


def make(**kwargs) -> TriManPiper:
    # The simulated arms share this process, and a loaded 2-core machine can stall them for far more than the
    # default 0.1 s: allow 2 s of silence here (the stale-feedback test waits past it).
    return TriManPiper(TriManPiperConfig(**{"backend": "sim", "id": "test", "feedback_timeout_s": 2.0, **kwargs}))


@pytest.fixture
def robot():
    r = make()
    r.connect()
    yield r
    if r.is_connected:
        r.disconnect()


def test_features_are_named_for_dats_and_work_disconnected():
    r = make()
    names = [f"{p}_{f}" for p in ("left", "right", "aux") for f in FEATURES]
    assert list(r.action_features) == names and len(names) == 21
    assert r.observation_features["left_wrist"] == (96, 128, 3)
    assert set(r.observation_features) == {*names, "left_wrist", "right_wrist", "aux_wrist"}
    assert not r.is_connected


def test_connect_enables_without_moving_or_cutting_power(robot):
    before = {name: sim.snapshot()[0] for name, sim in robot.world.arms.items()}
    time.sleep(0.2)
    obs = robot.get_observation()
    for name, sim in robot.world.arms.items():
        assert sim.state.enabled and sim.state.ctrl_mode == 0x01
        assert 0x150 not in sim.received  # never the reset / e-stop-resume frame
        assert sim.state.power_cuts == 0
        np.testing.assert_allclose(sim.snapshot()[0], before[name], atol=1e-3)  # connect did not move the arm
        assert robot.arms[name].last_command == pytest.approx({k: obs[f"{name}_{k}"] for k in FEATURES}, abs=1e-3)
    assert obs["aux_wrist"].shape == (96, 128, 3) and obs["aux_wrist"].dtype == np.uint8


def test_commands_follow_and_missing_keys_hold_the_last_command(robot):
    for _ in range(150):
        robot.send_action({"left_joint_1.pos": 20.0, "right_gripper.pos": 30.0})
        time.sleep(0.005)
    obs = robot.get_observation()
    assert obs["left_joint_1.pos"] == pytest.approx(20.0, abs=0.5)
    assert obs["right_gripper.pos"] == pytest.approx(30.0, abs=0.5)
    sent = robot.send_action({})  # nothing given: every joint holds, nothing becomes 0
    assert sent["left_joint_1.pos"] == 20.0 and sent["right_gripper.pos"] == 30.0
    assert sent["aux_joint_2.pos"] == pytest.approx(REST_POSE["joint_2.pos"], abs=1e-3)
    sent = robot.send_action({"left_joint_1.pos": math.nan})
    assert sent["left_joint_1.pos"] == 20.0


def test_each_command_is_capped_relative_to_the_present_position(robot):
    present = robot.get_observation()
    sent = robot.send_action({"left_joint_1.pos": 90.0, "aux_gripper.pos": 60.0})
    assert sent["left_joint_1.pos"] == pytest.approx(present["left_joint_1.pos"] + 8.0, abs=1e-6)
    assert sent["aux_gripper.pos"] == pytest.approx(present["aux_gripper.pos"] + 8.0, abs=1e-6)


def test_commands_are_clamped_to_piper_and_configured_limits():
    r = make(max_relative_target=None, left_arm=PiperArmConfig(limits={"joint_1.pos": [-30.0, 40.0]}))
    r.connect()
    try:
        sent = r.send_action(
            {
                "left_joint_1.pos": 100.0,
                "left_joint_2.pos": 500.0,
                "right_joint_3.pos": 10.0,
                "aux_gripper.pos": -5.0,
                "right_gripper.pos": 99.0,
            }
        )
        assert sent["left_joint_1.pos"] == 40.0 and sent["left_joint_2.pos"] == 180.0
        assert sent["right_joint_3.pos"] == 0.0 and sent["aux_gripper.pos"] == 0.0 and sent["right_gripper.pos"] == 70.0
    finally:
        r.disconnect()


def test_configured_limits_are_checked():
    with pytest.raises(ValueError, match="leaves no range"):
        make(left_arm=PiperArmConfig(limits={"joint_2.pos": [-50.0, -10.0]}))
    with pytest.raises(ValueError, match="unknown feature"):
        make(left_arm=PiperArmConfig(limits={"elbow": [0.0, 1.0]}))


def test_stale_feedback_stops_motion_and_names_the_arm(robot):
    sim = robot.world.arms["right"]
    sim.stop_feedback()
    time.sleep(2.2)
    sent_before = sim.received.count(0x155)
    with pytest.raises(PiperArmError, match="arm right: no joint feedback for"):
        robot.send_action({"right_joint_1.pos": 5.0})
    time.sleep(0.05)
    assert sim.received.count(0x155) == sent_before  # nothing more was sent to it


def test_error_status_stops_motion(robot):
    robot.world.arms["aux"].set_error(0x0004)
    time.sleep(0.05)
    with pytest.raises(PiperArmError, match=r"arm aux: motion stopped: reports status 0x08, error bits 0x0004"):
        robot.send_action({"aux_joint_1.pos": 5.0})


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        (lambda sim: sim.set_teaching_mode(True), "arm left: it is in teaching \\(leader\\) mode"),
        (lambda sim: setattr(sim, "refuse_enable", True), "arm left: motors \\[1, 2, 3, 4, 5, 6\\] did not enable"),
        (lambda sim: sim.stop_feedback(), "arm left: no joint feedback on"),
    ],
)
def test_connect_refuses_an_unusable_arm(fault, message):
    r = make(enable_timeout_s=0.6, feedback_timeout_s=0.3)
    fault(r.world.arms["left"])
    with pytest.raises(PiperArmError, match=message):
        r.connect()
    assert not r.is_connected
    assert all(not sim._thread.is_alive() for sim in r.world.arms.values())  # the sim world was stopped


def test_missing_can_interface_is_a_clear_error():
    r = TriManPiper(TriManPiperConfig(id="hw", left_arm=PiperArmConfig(can_interface="nocan7")))
    with pytest.raises(PiperArmError, match="arm left: CAN interface 'nocan7' not found"):
        r.connect()


def test_disconnect_rest_goes_to_rest_then_disables():
    r = make(disconnect_mode="rest")
    r.connect()
    for _ in range(60):
        r.send_action({"left_joint_1.pos": 25.0})
        time.sleep(0.005)
    sims = r.world.arms
    r.disconnect()
    joints, _ = sims["left"].snapshot()
    assert joints[0] == pytest.approx(0.0, abs=0.6) and not sims["left"].state.enabled


def test_disconnect_hold_leaves_motors_enabled():
    r = make()
    r.connect()
    sims = r.world.arms
    r.disconnect()
    assert all(sim.state.enabled for sim in sims.values())


def test_config_is_validated():
    with pytest.raises(ValueError, match="backend must be one of"):
        TriManPiperConfig(backend="gazebo")
    with pytest.raises(ValueError, match="disconnect_mode"):
        TriManPiperConfig(disconnect_mode="drop")

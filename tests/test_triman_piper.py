"""`triman_piper` on the sim backend: the real piper_sdk talking CAN frames to three simulated Pipers, which run in
a simulator process of their own and boot enabled, far from the rest pose."""

import math
import re
import time

import numpy as np
import pytest

from lerobot_triman.piper_spec import FEATURES
from lerobot_triman.robots import TriManPiper, TriManPiperConfig
from lerobot_triman.robots.piper_arm import PiperArmConfig, PiperArmError
from lerobot_triman.robots.piper_arm.can_interface import CanInterfaceError
from lerobot_triman.sim.piper_can import BOOT_POSE, SimulatedPiper

from .sim_robot import drive, engage, make
from .sim_trace import assert_first_motion_was_slow

ON_THE_STOPS = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0]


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


def test_connect_enables_where_the_arm_stands_gripper_included(robot):
    time.sleep(0.2)
    obs = robot.get_observation()
    for name, sim in robot.world.arms.items():
        state = sim.state
        assert state.enabled and state.gripper_enabled and state.ctrl_mode == 0x01
        assert 0x150 not in state.received and state.power_cuts == 0  # never the reset / e-stop-resume frame
        np.testing.assert_allclose(state.joints_deg, BOOT_POSE[:6], atol=1e-3)  # connect did not move it
        assert state.gripper_mm == pytest.approx(BOOT_POSE[6], abs=1e-3)  # the gripper was not closed
        assert obs[f"{name}_gripper.pos"] == pytest.approx(BOOT_POSE[6], abs=1e-2)
    assert obs["aux_wrist"].shape == (96, 128, 3) and obs["aux_wrist"].dtype == np.uint8
    assert not any(robot.engaged.values())


def test_first_motion_is_slow_whatever_the_command(tmp_path):
    trace = tmp_path / "trace.npz"
    r = make(sim_trace=str(trace))
    r.connect()
    far = {f"{p}_{k}": v for p in ("left", "right", "aux") for k, v in zip(FEATURES, ON_THE_STOPS, strict=True)}
    far["left_joint_1.pos"] = -40.0  # 75 deg from where the arm boots
    drive(r, far, 5.0)
    assert all(r.engaged.values())
    assert r.get_observation()["left_joint_1.pos"] == pytest.approx(-40.0, abs=2.0)
    r.disconnect()
    travelled = assert_first_motion_was_slow(trace)
    assert travelled["left"] > 70  # it really went the whole way slowly


def test_a_pause_in_commands_starts_a_new_approach(robot):
    engage(robot)
    time.sleep(0.7)  # longer than command_pause_s
    robot.send_action({"left_joint_1.pos": BOOT_POSE[0] + 30})
    assert not robot.engaged["left"]
    assert robot.arms["left"].last_command["joint_1.pos"] < BOOT_POSE[0] + 1.0  # creeping, not jumping


def test_commands_follow_and_missing_keys_hold_the_last_command(robot):
    engage(robot)
    sent = drive(robot, {"left_joint_1.pos": 40.0, "right_gripper.pos": 25.0}, 1.0)
    obs = robot.get_observation()
    assert obs["left_joint_1.pos"] == pytest.approx(40.0, abs=0.5)
    assert obs["right_gripper.pos"] == pytest.approx(25.0, abs=0.5)
    sent = robot.send_action({})  # nothing given: every joint holds, nothing becomes 0
    assert sent["left_joint_1.pos"] == 40.0 and sent["right_gripper.pos"] == 25.0
    assert sent["aux_joint_2.pos"] == pytest.approx(BOOT_POSE[1], abs=1e-2)
    assert robot.send_action({"left_joint_1.pos": math.nan})["left_joint_1.pos"] == 40.0


def test_each_command_is_capped_relative_to_the_present_position(robot):
    engage(robot)
    present = robot.get_observation()
    sent = robot.send_action({"left_joint_1.pos": 90.0})
    assert robot.engaged["left"]  # already engaged: the step cap applies, not the approach
    assert sent["left_joint_1.pos"] == pytest.approx(present["left_joint_1.pos"] + 8.0, abs=0.05)


def test_commands_are_clamped_to_piper_and_configured_limits():
    r = make(max_relative_target=None, left_arm=PiperArmConfig(limits={"joint_1.pos": [-30.0, 40.0]}))
    r.connect()
    try:
        engage(r)
        sent = r.send_action({"left_joint_1.pos": 100.0, "left_joint_2.pos": 500.0, "right_joint_3.pos": 10.0})
        assert sent["left_joint_1.pos"] == 40.0 and sent["left_joint_2.pos"] == 180.0
        assert sent["right_joint_3.pos"] == 0.0
    finally:
        r.disconnect()


def test_configured_limits_are_checked():
    with pytest.raises(ValueError, match="leaves no range"):
        make(left_arm=PiperArmConfig(limits={"joint_2.pos": [-50.0, -10.0]}))
    with pytest.raises(ValueError, match="unknown feature"):
        make(left_arm=PiperArmConfig(limits={"elbow": [0.0, 1.0]}))


def test_a_silent_arm_stops_within_the_feedback_limit(robot):
    engage(robot)
    sim = robot.world.arms["right"]
    sim.stop_feedback()
    time.sleep(0.12)  # past the default 0.1 s (longer on a loaded machine: the age is read from the message)
    sent_before = sim.received(0x155)
    began = time.monotonic()
    with pytest.raises(PiperArmError, match=r"arm right: no joint feedback for (\d+\.\d+) s \(limit 0\.1 s\)") as e:
        robot.send_action({"right_joint_1.pos": 5.0})
    waited = time.monotonic() - began
    age = float(re.search(r"for (\d+\.\d+) s", str(e.value)).group(1))
    assert age >= 0.1 and waited < 0.5  # at most one more limit for a frame (and slack for a loaded machine)
    time.sleep(0.05)
    assert sim.received(0x155) == sent_before  # nothing more was sent to it


def test_a_starved_process_is_not_a_silent_arm(robot):
    """The robot's process holding the GIL for 0.4 s (as LeRobot's save_episode does) queues the arms' frames;
    they arrived on time, so the next command goes through: sent as asked, it reaches every arm, which moves there."""
    engage(robot)
    before = {name: sim.received(0x155) for name, sim in robot.world.arms.items()}
    sum(range(40_000_000))  # one C call: no other thread of this process runs meanwhile
    asked = robot.present_pose()
    for prefix in ("left", "right", "aux"):
        asked[f"{prefix}_joint_1.pos"] += 1.5
    sent = robot.send_action(asked)
    assert sent == pytest.approx(asked, abs=1e-6)  # neither held nor capped
    deadline = time.monotonic() + 2.0
    for name, sim in robot.world.arms.items():
        assert sim.received(0x155) > before[name], f"arm {name}: no joint command arrived"
        while abs(sim.state.joints_deg[0] - asked[f"{name}_joint_1.pos"]) > 0.1 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert sim.state.joints_deg[0] == pytest.approx(asked[f"{name}_joint_1.pos"], abs=0.1), name


@pytest.mark.parametrize(
    ("inject", "message"),
    [
        (lambda s: s.set_ctrl_mode(0x02), r"drag-teaching mode \(its teach button\).*leaving it needs a reset"),
        # a power loss: standby and motors off (on a starved machine a pause in commands lets the driver ask for CAN
        # control again before it reads the standby; the motors it cannot enable that way)
        (lambda s: s.power_cycle(), r"(left CAN control \(control mode 0x00|motors \[1, 2, 3, 4, 5, 6\] lost their)"),
        (lambda s: s.set_arm_status(0x07), r"arm status 0x07 \(collision\)"),
        (lambda s: s.set_error(0b100), r"communication fault on joint\(s\) \[3\]"),
        (lambda s: s.set_driver_fault(2, 1 << 1), "joint 2: motor over-temperature"),
        (lambda s: s.set_driver_fault(4, 1 << 2), "joint 4: driver over-current"),
        (lambda s: s.set_driver_fault(1, 1 << 4), "joint 1: collision protection"),
        (lambda s: s.set_driver_fault(6, 1 << 7), "joint 6: stall protection"),
        (lambda s: s.set_gripper_fault(1 << 1), "gripper: motor over-temperature"),
    ],
)
def test_each_fault_stops_motion_naming_the_arm_the_fault_and_the_fix(robot, inject, message):
    engage(robot)
    inject(robot.world.arms["aux"])
    with pytest.raises(PiperArmError, match=f"arm aux: motion stopped: .*{message}.*Fix: "):
        drive(robot, {}, 2.0)  # the driver frames come at 40 Hz, and a loaded machine reads them late


def test_an_arm_resting_on_its_stops_connects_with_a_warning(caplog):
    r = make(sim_boot_pose=ON_THE_STOPS)
    with caplog.at_level("WARNING"):
        r.connect()
    try:
        assert "arm left: joint(s) [2, 3] at their angle limit" in caplog.text
        engage(r)
    finally:
        r.disconnect()


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        (lambda sim: sim.set_teaching_mode(True), "arm left: .* carries a leader's commands .* and no arm feedback"),
        (lambda sim: sim.refuse_enable(), "arm left: motors \\[1, 2, 3, 4, 5, 6\\] did not enable"),
        (lambda sim: sim.stop_feedback(), "arm left: no feedback on"),
    ],
)
def test_connect_refuses_an_unusable_arm(fault, message):
    r = make(enable_timeout_s=0.6, sim_boot_pose=ON_THE_STOPS)
    r.world.config["arm"]["boot_enabled"] = False  # powered up, resting, motors off
    r.world.start()  # start the simulator early to inject the fault before connect
    fault(r.world.arms["left"])
    r.world.start = lambda: r.world  # connect must use this running world
    with pytest.raises(PiperArmError, match=message):
        r.connect()
    assert not r.is_connected and r.world.folder is None  # the simulator was stopped


def test_missing_can_interface_is_a_clear_error():
    r = TriManPiper(TriManPiperConfig(id="hw", left_arm=PiperArmConfig(can_interface="nocan7")))
    with pytest.raises(CanInterfaceError, match=r"arm left: CAN interface 'nocan7'"):
        r.connect()


def test_disconnect_rest_brings_every_arm_to_its_stops_then_disables():
    r = make(disconnect_mode="rest", approach_speed_deg_s=60.0)  # the pose is checked here, not the speed
    r.connect()
    world = r.world
    world.start = lambda: world
    world.stop, stop = (lambda: None), world.stop  # keep the simulator to inspect it
    r.disconnect()
    for sim in world.arms.values():
        state = sim.state
        assert not state.enabled and state.falls == 0
        np.testing.assert_allclose(state.joints_deg[:3], [0.0, 0.0, 0.0], atol=1.1)
    stop()


def test_disconnect_rest_with_a_faulted_arm_keeps_every_arm_enabled_and_holding():
    r = make(disconnect_mode="rest", rest_timeout_s=6.0)
    r.connect()
    world = r.world
    world.stop, stop = (lambda: None), world.stop
    engage(r)
    world.arms["left"].set_driver_fault(3, 1 << 7)  # a stalled J3: the left arm cannot reach its rest
    with pytest.raises(PiperArmError, match="arm left: motion stopped: joint 3: stall protection"):
        r.disconnect()
    assert world.arms["left"].state.enabled  # not dropped
    for name in ("right", "aux"):
        assert world.arms[name].state.enabled  # no arm moves on to rest, or is disabled, next to a faulted one
    assert all(sim.state.falls == 0 for sim in world.arms.values())
    stop()


def test_disconnect_hold_leaves_motors_enabled():
    r = make()
    r.connect()
    world = r.world
    world.stop, stop = (lambda: None), world.stop
    r.disconnect()
    assert all(sim.state.enabled for sim in world.arms.values())
    stop()


def test_the_simulated_arm_falls_when_disabled_off_its_rests():
    arm = SimulatedPiper()
    arm.handle(0x471, bytes([0xFF, 0x01]))  # disable all motors at the boot pose
    for _ in range(400):
        arm.step(0.005)
    assert arm.state.falls == 1
    assert arm.state.joints_deg[1] == 0.0 and arm.state.joints_deg[2] == 0.0  # dropped onto the stops
    resting = SimulatedPiper(boot_pose=ON_THE_STOPS)
    resting.handle(0x471, bytes([7, 0x01]))
    assert resting.state.falls == 0


def test_the_simulated_gripper_obeys_gripper_commands():
    arm = SimulatedPiper()
    arm.handle(0x159, (0).to_bytes(4, "big", signed=True) + bytes([0x03, 0xE8, 0x01, 0]))  # enable, go to 0 mm
    for _ in range(200):
        arm.step(0.005)
    assert arm.state.gripper_mm == pytest.approx(0.0, abs=0.1)  # GripperCtrl(0, ..., 0x01) closes it


def test_config_is_validated():
    with pytest.raises(ValueError, match="backend must be one of"):
        TriManPiperConfig(backend="gazebo")
    with pytest.raises(ValueError, match="disconnect_mode"):
        TriManPiperConfig(disconnect_mode="drop")
    with pytest.raises(ValueError, match="approach_speed_deg_s must be positive"):
        TriManPiperConfig(approach_speed_deg_s=0)
    with pytest.raises(ValueError, match="sim_boot_pose needs 7 values"):
        TriManPiperConfig(sim_boot_pose=[0.0])


def test_a_task_world_behind_the_sim_backend():
    """`--robot.sim_task=lid_eraser`: the arms boot at the task's home pose, the wrist cameras show the task's parts,
    and O's tip reaching the lid's handle over CAN opens the lid in the robot's world."""
    from lerobot_triman.sim.tasks import HOME, make_task_world
    from lerobot_triman.sim.tasks.base import script_pose
    from lerobot_triman.sim.world import TINTS
    from lerobot_triman.sim.wrist_camera import render_wrist_camera

    with pytest.raises(ValueError, match="sim_task must be one of lid_eraser"):
        TriManPiperConfig(backend="sim", sim_task="pour_tea")
    r = make(sim_task="lid_eraser")
    r.connect()
    try:
        home = make_task_world("lid_eraser")
        home.step(dict.fromkeys("LRO", HOME), 0.0)
        image = r.get_observation()["aux_wrist"]
        np.testing.assert_array_equal(image, render_wrist_camera(home, "O", *image.shape[:2], TINTS["aux"]))
        engage(r)
        handle = script_pose("lid_eraser", "O", "lid", 1.0)
        action = {f"aux_{key}": float(v) for key, v in zip(FEATURES, handle, strict=True)}
        with r.world.task_world() as task:
            assert not task.lid_open
        end = time.monotonic() + 10
        while time.monotonic() < end:
            r.send_action(action)
            with r.world.task_world() as task:
                if task.lid_open:
                    break
            time.sleep(0.02)
        with r.world.task_world() as task:
            assert task.lid_open and not task.success
        assert not np.array_equal(r.get_observation()["aux_wrist"], image)
    finally:
        r.disconnect()

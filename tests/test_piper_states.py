"""The driver against Pipers as strict as AgileX's documents (issue 35): a rest that cannot drop an arm, both limit
layers on every rest command, every state the arm reports read fresh and handled, the arm's own limits and
collision levels, feedback piper_sdk drops, and advice that is true on the hardware."""

import logging
import threading
import time

import can
import numpy as np
import pytest

from lerobot_triman.piper_spec import REST_POSE
from lerobot_triman.robots import TriManPiperConfig
from lerobot_triman.robots.piper_arm import PiperArmConfig, PiperArmError
from lerobot_triman.robots.piper_arm.faults import ArmReport, faults
from lerobot_triman.robots.piper_arm.limits import reported_limits
from lerobot_triman.robots.triman_piper.config_triman_piper import TriManPiperConfigError
from lerobot_triman.sim.piper_can import BOOT_POSE
from lerobot_triman.sim.world import SimWorld
from lerobot_triman.teleoperators.triman_pairwise.leaders import LeaderError, PiperLeader

from .sim_robot import drive, engage, kept, make
from .sim_trace import load

ARMS = ("left", "right", "aux")
LOGGER = "lerobot_triman.robots.piper_arm.piper_arm"
SUPPORT = r"Fix: support the arm \(or let it settle on its stops\), then power-cycle it or reset it"


# 1. A rest pose that cannot drop an arm, refused when the config is built --------------------------------------
def test_a_rest_pose_is_merged_over_the_default_and_one_off_the_stops_is_refused_with_every_problem():
    config = TriManPiperConfig(left_arm=PiperArmConfig(rest_pose={"joint_1.pos": 30.0}))
    assert config.left_arm.rest_pose == {**REST_POSE, "joint_1.pos": 30.0}  # J2 / J3 stay on the stops
    with pytest.raises(TriManPiperConfigError) as refused:
        TriManPiperConfig(
            left_arm=PiperArmConfig(rest_pose={"joint_2.pos": 30.0}),
            right_arm=PiperArmConfig(limits={"joint_2.pos": [10.0, 180.0]}),
            gripper_effort=6000,
        )
    message = str(refused.value)
    assert "--robot.left_arm.rest_pose: joint_2.pos = 30 is off its mechanical stop (0)" in message
    assert "Fix: leave joint_2.pos out (it defaults to 0) or set it to 0" in message
    assert "--robot.right_arm.rest_pose: joint_2.pos = 0 lies outside the limits [10, 180]" in message
    assert "gripper_effort must be an integer within 0..5000 (0.001 N·m, piper_sdk's range), got 6000" in message


# 2. Both limit layers on every rest command; no disable without the arm's own word that it is on its stops -----
class Commands:
    """Every JointCtrl each arm's piper_sdk interface sends (wall time, J1..J6 deg), recorded at the SDK's door."""

    def __init__(self, robot):
        self.sent = {name: [] for name in robot.arms}
        for name, arm in robot.arms.items():
            arm.sdk.JointCtrl = self._recorder(name, arm.sdk.JointCtrl)

    def _recorder(self, name, send):
        def joint_ctrl(*milli):
            self.sent[name].append((time.time(), *(m / 1000 for m in milli)))
            send(*milli)

        return joint_ctrl


def test_rest_ramps_and_caps_every_command_and_never_disables_an_arm_off_its_stops_or_unconfirmed(tmp_path):
    """At 200 deg/s and a 3 deg cap from boot poses 35-80 deg from rest: every command steps at most the ramp's
    40 ms worth (8 deg), stays within 3 deg of where the arm is, and J1 sweeps as slowly as J2 folds. The left arm's
    own limits keep J2 10 deg off its stop: it reaches that "rest" and stays enabled; the aux arm's drivers do not
    confirm disabling: it raises; only the right arm is disabled."""
    trace = tmp_path / "trace.npz"
    r = make(
        disconnect_mode="rest",
        approach_speed_deg_s=200.0,
        approach_speed_mm_s=200.0,
        max_relative_target=3.0,
        enable_timeout_s=1.0,
        sim_trace=str(trace),
    )
    r.world.config["per_arm"] = {"left": {"angle_limits": {"joint_2.pos": [10.0, 180.0]}}}
    world = kept(r)
    try:
        r.connect()
        world.arms["aux"].refuse_disable()
        commands = Commands(r)
        with pytest.raises(PiperArmError) as raised:
            r.disconnect()
        states = {name: world.arms[name].state for name in ARMS}
    finally:
        world.stop_for_real()
    message = str(raised.value)
    assert (
        "arm left: at its rest pose its own feedback shows joint_2.pos = 10.0 (stop 0) off the mechanical stops"
        in message
    )
    assert "arm aux: motors [1, 2, 3, 4, 5, 6] did not confirm disabling within 1.0 s" in message
    assert states["left"].enabled and states["aux"].enabled and not states["right"].enabled
    assert all(state.falls == 0 for state in states.values())
    arms, _ = load(trace)
    for name in ARMS:
        sent = np.asarray(commands.sent[name])
        assert len(sent) > 20, name
        steps = np.abs(np.diff(sent[:, 1:], axis=0)).max(axis=0)
        assert steps.max() <= 8.0 + 2.0, f"arm {name}: a command stepped {steps.max():.1f} deg"
        rows = arms[name]
        where = rows[np.searchsorted(rows[:, 0], sent[:, 0]) - 1, 1:7]  # the arm's own pose when it was sent
        assert np.abs(sent[:, 1:] - where).max() <= 3.0 + 2.0, name
    assert abs(commands.sent["right"][-1][1]) <= 1.0  # the sweep did reach J1 = 0


# 3. Every state the arm reports, read fresh, each handled -----------------------------------------------------
@pytest.fixture(scope="module")
def robot():
    """Three arms connected for the tests below; the right one reports narrower J1 limits (-100..100 deg)."""
    r = make()
    r.world.config["per_arm"] = {"right": {"angle_limits": {"joint_1.pos": [-100.0, 100.0]}}}
    world = kept(r)
    r.connect()
    yield r
    r.disconnect()
    world.stop_for_real()


def test_the_status_and_driver_frames_have_an_age_limit_too(robot):
    engage(robot)
    for arm, frame, message in (
        ("left", 0x2A1, r"arm left: no 0x2A1 \(status\) for \d+\.\d+ s \(limit 0\.1 s\); motion stopped"),
        ("aux", 0x263, r"arm aux: no 0x263 \(joint 3 driver\) for \d+\.\d+ s \(limit 0\.2 s\), so whether"),
    ):
        robot.world.arms[arm].silence(frame)
        try:
            with pytest.raises(PiperArmError, match=message):
                drive(robot, {}, 2.0)
        finally:
            robot.world.arms[arm].silence()
        engage(robot)


@pytest.mark.parametrize(
    ("inject", "message", "clear"),
    [
        (("set_arm_status", 0x0B), r"arm status 0x0b \(teach recording \(drag-teach\)\)", ("set_arm_status", 0)),
        (("set_arm_status", 0x0C), r"arm status 0x0c \(executing a taught trajectory\)", ("set_arm_status", 0)),
        (("set_arm_status", 0x0D), r"arm status 0x0d \(taught trajectory paused\)", ("set_arm_status", 0)),
        (("set_arm_status", 0x10), r"arm status 0xff, which this driver does not know", ("set_arm_status", 0)),
        (("set_teach_status", 0x01), r"teach status 0x01 \(teach recording\)", ("set_teach_status", 0)),
        (("set_ctrl_mode", 0x07), r"offline trajectory mode \(control mode 0x07\)", ("set_ctrl_mode", 0x01)),
        (("send", 0x151, bytes([1, 0x02, 50, 0])), r"mode feed 0x02 \(MOVE L\)", ("send", 0x151, bytes([1, 1, 50, 0]))),
    ],
)
def test_every_state_the_arm_reports_stops_it_and_is_named(robot, inject, message, clear):
    engage(robot)
    arm = robot.world.arms["aux"]
    getattr(arm, inject[0])(*inject[1:])
    try:
        with pytest.raises(PiperArmError, match=f"arm aux: motion stopped: .*{message}.*Fix: "):
            drive(robot, {}, 2.0)
    finally:
        getattr(arm, clear[0])(*clear[1:])
    end = time.monotonic() + 5.0  # until the status frames say it is cleared
    while True:
        try:
            engage(robot)
            break
        except PiperArmError:
            if time.monotonic() > end:
                raise
            time.sleep(0.02)


def test_commands_stay_inside_the_limits_the_arm_reports(robot):
    engage(robot)
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        sent = robot.send_action({"right_joint_1.pos": 130.0})
        if robot.get_observation()["right_joint_1.pos"] > 99.0:
            break
        time.sleep(0.02)
    assert sent["right_joint_1.pos"] == 100.0  # not 130, not the documented 150: its own 100
    assert robot.world.arms["right"].state.arm_status == 0  # never a target beyond them
    robot.send_action({"right_joint_1.pos": BOOT_POSE[0]})


def test_an_arm_outside_its_configured_limits_creeps_into_them_without_a_jump():
    """J1 boots at 35 deg; the configured limits end at 20: the first commands start from 35, not 20."""
    r = make(left_arm=PiperArmConfig(limits={"joint_1.pos": [-30.0, 20.0]}))
    r.connect()
    try:
        sent = [r.send_action({"left_joint_1.pos": 0.0})["left_joint_1.pos"] for _ in range(5)]
        assert sent[0] == pytest.approx(BOOT_POSE[0], abs=1.0) and sent == sorted(sent, reverse=True)
    finally:
        r.disconnect()


@pytest.mark.parametrize(
    ("state", "expected"),
    [
        ({"ctrl_mode": 0x01}, []),
        ({"ctrl_mode": 0x00}, ["left CAN control"]),
        ({"ctrl_mode": 0x03}, ["Ethernet control mode"]),
        ({"ctrl_mode": 0x04}, ["Wi-Fi control mode"]),
        ({"ctrl_mode": 0x05}, ["remote control mode"]),
        ({"ctrl_mode": 0xFF}, ["control mode this driver does not know (0xff"]),
        ({"arm_status": 0x01}, ["emergency stop: the arm lowers itself with damping"]),
        ({"mode_feed": 0x04}, ["MIT mode (mode feed 0x04, MOVE M)"]),
        ({"teach_status": 0x07}, ["teach status 0x07 (moving to a taught trajectory's start)"]),
    ],
)
def test_each_control_mode_and_state_is_a_fault_once_connected(state, expected):
    report = ArmReport(
        **{"ctrl_mode": 0x01, "arm_status": 0, "error_word": 0, "drivers": ({},) * 6, "gripper": {}, **state}
    )
    found = faults(report, connected=True)
    assert len(found) == len(expected) and all(e in f for e, f in zip(expected, found, strict=True)), found


def test_corrupted_limit_replies_are_refused_and_wider_ones_ignored():
    limits = {"joint_1.pos": (-150.0, 150.0), "joint_2.pos": (0.0, 180.0)}
    narrowed, problems, notes = reported_limits(limits, {1: (-1000, 1000), 2: (0, 2000)}, "can_left")
    assert narrowed == {"joint_1.pos": (-100.0, 100.0), "joint_2.pos": (0.0, 180.0)} and problems == []
    assert notes == ["joint_1.pos [-100, 100]"]
    _, problems, _ = reported_limits(limits, {2: (1200, -300)}, "can_left")
    assert problems[0].startswith("it reports joint_2.pos limits [120, -30] deg (0x473), which leave no range")
    assert "C_PiperInterface_V2('can_left').ArmParamEnquiryAndConfig(0x00, 0x02, 0x00, 0x00, 0x03)" in problems[0]


# At connect: modes CAN must not take over, MOVE J confirmed, implausible readings, collision levels ----------
def connect_refused(robot, match: str) -> None:
    with pytest.raises(PiperArmError, match=match):
        robot.connect()
    assert not robot.is_connected


def test_connect_refuses_what_it_must_not_take_over_names_the_state_and_enables_no_arm_before_all_pass(caplog):
    """Booted disabled on the stops in standby, J1 at 10 deg; the left arm's own limits hold J1 within 5 deg. Each
    refusal, whichever arm and phase it comes from, leaves every motor of every arm disabled."""
    r = make(enable_timeout_s=0.5, sim_boot_pose=[10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0])
    r.world.config["arm"]["boot_enabled"] = False
    r.world.config["per_arm"] = {"left": {"angle_limits": {"joint_1.pos": [-5.0, 5.0]}}}
    world = kept(r)

    def refused(match: str) -> None:
        connect_refused(r, match)
        assert not any(on for name in ARMS for on in world.arms[name].state.motors_enabled)

    try:
        world.arms["left"].set_ctrl_mode(0x07)
        refused(r"arm left: motion stopped: it is in offline trajectory mode \(control mode 0x07\)")
        world.arms["left"].set_ctrl_mode(0x00)
        refused(r"arm left: it stands at joint_1.pos = 10.0 outside \[-5, 5\], its limits \(the documented ones n")
        world.arms["left"].hand_guide([4.5, 0.0, 0.0, 0.0, 0.0, 0.0], 10.0)  # inside them: it connects below
        world.arms["right"].send(0x151, bytes([0x01, 0x04, 10, 0xAD]))  # MIT mode, left only through a reset
        refused(rf"arm right: not enabled: it is in MIT mode \(mode feed 0x04, MOVE M\).*{SUPPORT}")
        world.arms["right"].send(0x150, bytes([0x02, 0, 0]))  # the reset (the arm rests on its stops)
        world.arms["aux"].emergency_stop()
        refused(rf"arm aux: motion stopped: arm status 0x01 \(emergency stop.*{SUPPORT}")
        world.arms["aux"].send(0x150, bytes([0x02, 0, 0]))
        world.arms["right"].set_arm_status(0x04)  # a target beyond a limit, left by another node: connect clears it
        world.arms["aux"].set_gripper_fault(1 << 1)  # latched: connect clears it once
        world.arms["aux"].set_collision_levels([0] * 6)
        with caplog.at_level(logging.INFO, logger=LOGGER):
            r.connect()
        try:
            assert world.arms["right"].state.arm_status == 0
            assert "arm aux: gripper: motor over-temperature. Fix: " in caplog.text and "clearing it" in caplog.text
            assert world.arms["aux"].state.gripper_faults == 0
            assert "arm aux: collision protection is off on joint(s) [1, 2, 3, 4, 5, 6] (level 0)" in caplog.text
            engage(r)
            world.arms["aux"].emergency_stop()
            with pytest.raises(
                PiperArmError, match=rf"arm aux: motion stopped: arm status 0x01 \(emergency stop.*{SUPPORT}"
            ):
                drive(r, {}, 2.0)
        finally:
            r.disconnect()
        assert all(world.arms[name].state.falls == 0 for name in ARMS)
    finally:
        world.stop_for_real()


def test_feedback_piper_sdk_drops_or_no_piper_can_read_is_never_commanded():
    """J1 at 3500 deg: piper_sdk drops the frame and would show J1 = J2 = 0 (the arm chased toward 0 on enable);
    J1 at 400 deg: the SDK keeps it, but no Piper can stand there."""
    r = make(enable_timeout_s=1.5)  # the dropped frames keep the first connect waiting that long
    world = kept(r)
    try:
        world.arms["left"].hand_guide([3500.0, *BOOT_POSE[1:6]], BOOT_POSE[6])
        connect_refused(r, r"arm left: on .* the arm sends frames that piper_sdk drops as implausible \(0x2A5 \(joi")
        world.arms["left"].hand_guide([400.0, *BOOT_POSE[1:6]], BOOT_POSE[6])
        connect_refused(r, r"arm left: it reads joint_1.pos = 400.000, beyond any pose a Piper can take")
        state = world.arms["left"].state
        assert state.received.get(0x155, 0) == 0 and state.received.get(0x471, 0) == 0  # nothing commanded
    finally:
        world.stop_for_real()


# 4. Leaders as they are ----------------------------------------------------------------------------------------
def test_a_leader_interface_shared_with_a_follower_is_named_as_such():
    world = SimWorld(("follower",)).start()
    stop = threading.Event()

    def leader_node():
        with can.Bus(interface=world.bustype, channel=world.channel("follower")) as bus:
            while not stop.wait(0.005):
                for cid in (0x155, 0x156, 0x157, 0x159):
                    bus.send(can.Message(arbitration_id=cid, data=bytes(8), is_extended_id=False))

    node = threading.Thread(target=leader_node, daemon=True)
    node.start()
    try:
        leader = PiperLeader("A", world.channel("follower"), bustype=world.bustype, timeout_s=0.2)
        with pytest.raises(LeaderError, match=r"leader A on .*: a leader and a follower share this bus .*own USB-CAN"):
            leader.connect()
    finally:
        stop.set()
        node.join()
        world.stop()

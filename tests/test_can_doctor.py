"""`lerobot-triman-can doctor`: the real piper_sdk listening to simulated Pipers (followers, leaders, an old
firmware, a faulted arm, a leader where a follower belongs, a leader node sharing a follower's bus), and a fake
sysfs with a fake `ip` for the kernel side. Every channel is opened once: piper_sdk keeps one object per name."""

import threading
import time
from dataclasses import fields, replace

import can
import pytest
from piper_sdk.interface.piper_interface_v2 import C_STD_CAN  # the class piper_sdk 0.6 connects with

from lerobot_triman.piper_port import close_interface
from lerobot_triman.robots.piper_arm.firmware import ask_firmware, parse_firmware
from lerobot_triman.scripts import lerobot_triman_can as cli
from lerobot_triman.sim.world import SimWorld
from tests.test_can_interface import FakeIp, SysNet


def doctor(world, capsys, *, followers=(), leaders=()) -> tuple[int, list[str], dict[str, str]]:
    """Run doctor on the world's channels: exit code, output lines with each channel shown as its arm's name, and
    each arm's row."""
    argv = ["doctor", "--bustype", world.bustype]
    argv += [f"--follower={world.channel(arm)}" for arm in followers]
    argv += [f"--leader={world.channel(arm)}" for arm in leaders]
    code = cli.main(argv)
    out = capsys.readouterr().out
    for arm in world.names:
        out = out.replace(world.channel(arm), arm)
    lines = out.splitlines()
    rows = {line.split()[0]: " ".join(line.split()[1:]) for line in lines if not line.startswith(("  ", "lerobot"))}
    return code, lines, rows


def test_doctor_reports_followers_and_leaders_and_sends_only_its_two_queries(capsys):
    world = SimWorld(("left", "right", "leader_a"), teaching=("leader_a",)).start()
    try:
        world.arms["right"].set_collision_levels([0, 1, 1, 1, 1, 1])  # as AgileX's read demo leaves joint 1
        code, lines, rows = doctor(world, capsys, followers=("left", "right"), leaders=("leader_a",))
        received = {arm: world.arms[arm].state.received for arm in world.names}
    finally:
        world.stop()
    assert code == 0, lines
    for arm, levels in (("left", "1"), ("right", "0,1,1,1,1,1")):
        assert rows[arm].startswith("follower S-V1.6-3 CAN control joints ") and rows[arm].endswith(
            f"motors 1-6 enabled collision {levels} ok"
        )
        joints, status, drivers = (float(part.split()[-1]) for part in rows[arm].split(" Hz")[:3])
        assert joints > 50 and status > 50 and drivers > 5  # the simulator sends 200, 200, 40 Hz when not starved
    assert [line for line in lines if line.startswith("  warning: ")] == [
        "  warning: right: collision protection is off on joint(s) [1] (level 0): three arms share one workspace, "
        "and a collision between them would go undetected. Fix: set a level once, 1 (the most sensitive) to 8, "
        'with piper_sdk: python -c "from piper_sdk import C_PiperInterface_V2; '
        "C_PiperInterface_V2('right').CrashProtectionConfig(1, 1, 1, 1, 1, 1)\""
    ]
    assert rows["leader_a"].startswith("leader S-V1.6-3 leader control ") and rows["leader_a"].endswith("- ok")
    assert lines[-1] == "lerobot-triman-can doctor: 3 interface(s) ok."
    for arm in world.names:  # on the wire: no 0x150, 0x151, 0x155-0x159, 0x471: the firmware and collision queries
        assert set(received[arm]) == {0x4AF, 0x477} and received[arm][0x4AF] <= 5 and received[arm][0x477] <= 5


def test_doctor_finds_misplaced_arms_faults_and_reads_old_firmware_right(capsys):
    world = SimWorld(
        ("left", "right", "aux", "leader_b"),
        teaching=("left",),
        per_arm={"aux": {"firmware": "S-V1.5-1"}},  # a healthy arm: its driver bit 7 means "zeroed" there
    ).start()
    try:
        world.arms["right"].set_driver_fault(2, 1 << 1)  # motor over-temperature
        code, lines, rows = doctor(world, capsys, followers=("left", "right", "aux"), leaders=("leader_b",))
    finally:
        world.stop()
    assert code == 1
    assert rows["left"] == "leader S-V1.6-3 leader control " + rows["left"].split("control ")[1]
    assert rows["left"].endswith("- 1 problem(s)") and rows["right"].endswith("1 problem(s)")
    assert rows["aux"].startswith("follower S-V1.5-1 CAN control") and rows["aux"].endswith("ok")
    assert rows["leader_b"].startswith("follower S-V1.6-3") and rows["leader_b"].endswith("1 problem(s)")
    assert [line for line in lines if line.startswith("  ")] == [
        "  problem: left: a leader is on this follower's interface (control frames only, no feedback). Fix: plug "
        "the follower's CAN cable into this adapter, or make this arm a follower: MasterSlaveConfig(0xFC, 0, 0, 0) "
        "and a power cycle",
        "  problem: right: joint 2: motor over-temperature. Fix: let the arm cool down and reduce its load",
        "  problem: leader_b: a follower is on this leader's interface (feedback, no control frames). Fix: plug the "
        "leader's CAN cable into this adapter, or make this arm a leader. A leader is set with "
        "MasterSlaveConfig(0xFA, 0, 0, 0) and a power cycle (the teach button gives drag-teach mode, not leader "
        "mode)",
    ]
    assert lines[-1] == "lerobot-triman-can doctor: 3 problem(s) on 4 interface(s)."


def leader_node(channel: str, stop: threading.Event) -> None:
    """A leader's control frames at 100 Hz from another node on `channel`: 0x151 (CAN control, MOVE J, 100 %, high
    follow) and the joint targets 0x155-0x157 of the pose the follower holds, as a leader on its bus would drive it."""
    frames = [(0x151, bytes([0x01, 0x01, 100, 0xAD]))] + [(cid, bytes(8)) for cid in (0x155, 0x156, 0x157)]
    with can.Bus(interface=SimWorld.bustype, channel=channel) as bus:
        while not stop.wait(0.01):
            for cid, data in frames:
                bus.send(can.Message(arbitration_id=cid, data=data, is_extended_id=False))


def test_a_firmware_reply_that_comes_back_before_the_query_returns_is_kept(monkeypatch):
    """A process descheduled right after sending the query (here until the whole reply is in, 5 s at most; a
    starved machine) lets the reply in first: piper_sdk's SearchPiperFirmwareVersion then empties it away,
    `ask_firmware` keeps it."""
    send = C_STD_CAN.SendCanMessage

    def descheduled(self, arbitration_id, data):
        send(self, arbitration_id, data)
        sdk, deadline = owner[id(self)], time.monotonic() + 5.0
        while parse_firmware(sdk.GetPiperFirmwareVersion()) is None and time.monotonic() < deadline:
            time.sleep(0.01)

    world = SimWorld(("left", "right")).start()
    sdks = {arm: cli.open_sdk(world.channel(arm), world.bustype, piper_init=False) for arm in world.names}
    owner = {id(sdk.GetCanBus()): sdk for sdk in sdks.values()}
    try:
        monkeypatch.setattr(C_STD_CAN, "SendCanMessage", descheduled)
        sdks["left"].SearchPiperFirmwareVersion()
        ask_firmware(sdks["right"])
        monkeypatch.undo()
        versions = {arm: parse_firmware(sdk.GetPiperFirmwareVersion()) for arm, sdk in sdks.items()}
    finally:
        for sdk in sdks.values():
            close_interface(sdk)
        world.stop()
    assert versions == {"left": None, "right": (1, 6, 3)}


def test_doctor_finds_a_shared_bus_drag_teach_and_a_silent_arm(capsys):
    world = SimWorld(("left", "right", "aux"), per_arm={"right": {"boot_ctrl_mode": 0x02}}).start()
    stop = threading.Event()
    node = threading.Thread(target=leader_node, args=(world.channel("left"), stop), daemon=True)
    try:
        world.arms["aux"].stop_feedback()
        node.start()
        code, lines, rows = doctor(world, capsys, followers=("left", "right", "aux"))
    finally:
        stop.set()
        node.join()
        world.stop()
    assert code == 1
    assert rows["left"].startswith("leader+follower S-V1.6-3 CAN control joints ")
    assert rows["right"].startswith("follower S-V1.6-3 drag-teach joints ")
    assert rows["aux"].startswith("no arm ") and rows["aux"].endswith("1 problem(s)")
    problems = [line for line in lines if line.startswith("  problem: ")]
    assert problems[0].startswith("  problem: left: a leader and a follower share this bus (control frames")
    assert problems[0].endswith("Fix: give each arm its own USB-CAN adapter")
    assert problems[1].startswith("  problem: right: it is in drag-teaching mode (its teach button)")
    assert "Fix: support the arm" in problems[1] and "teach button again" not in problems[1]
    assert problems[2].startswith("  problem: aux: no arm answers: no frame in 1 s. Fix: check that the arm is")
    assert len(problems) == 3


def test_doctor_checks_the_kernel_side_of_every_default_interface_first(tmp_path, monkeypatch, capsys):
    """Followers and leaders by default; an interface with a problem is not opened."""
    net = SysNet(tmp_path / "sys")
    net.add("can_right", usb="1-3:1.0").add("can_aux", usb="1-4:1.0")
    net.add("can_leader_a", usb="1-5:1.0", up=False).add("can_leader_b", usb="1-6:1.0")
    bitrates = {"can_right": 1_000_000, "can_aux": 500_000, "can_leader_b": 1_000_000}
    ip = FakeIp(net, bitrates, fd=frozenset({"can_right", "can_leader_b"}))
    monkeypatch.setattr(cli, "SYS_NET", net.net)
    monkeypatch.setattr(cli, "ip_json", ip.json)
    monkeypatch.setattr(cli, "open_sdk", lambda *a, **k: pytest.fail("an interface with a problem was opened"))
    assert cli.main(["doctor"]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines[:5]] == [*cli.DEFAULT_FOLLOWERS, *cli.DEFAULT_LEADERS]
    assert all(line.split()[1:] == ["-", "-", "-", "-", "-", "-", "1", "problem(s)"] for line in lines[:5])
    fix = "Fix: `sudo ip link set {0} down && sudo ip link set {0} type can bitrate 1000000 fd off && sudo ip link "
    assert lines[5].startswith("  problem: follower: CAN interface 'can_left' not found; CAN interfaces present:")
    assert lines[6] == (
        "  problem: follower: CAN interface 'can_right' has CAN FD on; the Piper speaks classic CAN only. "
        + fix.format("can_right")
        + "set can_right up`"
    )
    assert lines[7].startswith("  problem: follower: CAN interface 'can_aux' runs at 500000 bit/s")
    assert lines[8] == (
        "  problem: leader: CAN interface 'can_leader_a' is down. Fix: `sudo ip link set can_leader_a up type can "
        "bitrate 1000000 fd off`"
    )
    assert lines[9].startswith("  problem: leader: CAN interface 'can_leader_b' has CAN FD on")
    assert lines[-1] == "lerobot-triman-can doctor: 5 problem(s) on 5 interface(s)."


def test_doctor_defaults_are_the_robot_and_teleoperator_defaults():
    from lerobot_triman.robots.triman_piper.config_triman_piper import TriManPiperConfig
    from lerobot_triman.teleoperators.triman_pairwise.config_triman_pairwise import TriManPairwiseConfig

    arms = {f.name: f.default_factory() for f in fields(TriManPiperConfig) if f.name.endswith("_arm")}
    assert tuple(arm.can_interface for arm in arms.values()) == cli.DEFAULT_FOLLOWERS
    leaders = {f.name: f.default for f in fields(TriManPairwiseConfig) if f.name.endswith("_can_interface")}
    assert tuple(leaders.values()) == cli.DEFAULT_LEADERS


def test_doctor_refuses_an_interface_given_both_roles(capsys):
    assert cli.main(["doctor", "--follower", "can_left", "--leader", "can_left"]) == 2
    assert "'can_left' is given as --follower and as --leader" in capsys.readouterr().err


def test_doctor_reads_driver_bits_4_and_7_for_the_firmware():
    from lerobot_triman.robots.piper_arm.faults import ArmReport, faults

    zeroed = {"stall_status": True, "driver_enable_status": True}
    drivers = (zeroed, zeroed, {**zeroed, "collision_status": True}, zeroed, zeroed, zeroed)
    old = ArmReport(ctrl_mode=0x01, arm_status=0, error_word=0, drivers=drivers, gripper={}, new_driver_bits=False)
    assert faults(old, connected=False) == [
        "joint 3: sensor error (driver bit 4 on this firmware). Fix: support the arm (or let it settle on its stops), "
        "then power-cycle it"
    ]
    new = faults(replace(old, new_driver_bits=True), connected=False)
    assert "joint 3: collision protection. Fix: clear the obstruction, then reconnect" in new
    assert sum("stall protection" in fault for fault in new) == 6

"""CAN interface tooling on fixtures: sysfs trees shaped like /sys/class/net, `ip -details -json` dicts, a fake `ip`
that keeps the kernel's rules, and a fake piper_sdk for `identify`. No hardware, no root, nothing really run."""

import logging
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from lerobot_triman.robots.piper_arm.can_interface import (
    CanAdapter,
    CanInterfaceError,
    check_can_interface,
    interface_problems,
    list_can_interfaces,
    rename_and_up_commands,
)
from lerobot_triman.scripts import lerobot_triman_can as cli

UP, DOWN = "0x400c1", "0x40080"  # IFF_UP|RUNNING|NOARP|ECHO, and NOARP|ECHO


def ip_link(
    name: str, *, up: bool = True, bitrate: int | None = 1_000_000, state: str | None = None, usb=None, fd=False
):
    """An `ip -details -json link show NAME` entry of a gs_usb adapter (candleLight, 48 MHz clock); `fd`: CAN FD on,
    as iproute2 prints it (`ctrlmode`, a list of the modes switched on, absent when none is)."""
    info_data = {
        **({"ctrlmode": ["FD"]} if fd else {}),
        "state": state or ("ERROR-ACTIVE" if up else "STOPPED"),
        "restart_ms": 0,
        "bittiming_const": {
            "name": "gs_usb",
            "tseg1": {"min": 1, "max": 16},
            "tseg2": {"min": 1, "max": 8},
            "sjw": {"min": 1, "max": 4},
            "brp": {"min": 1, "max": 1024},
            "brp_inc": 1,
        },
        "clock": 48000000,
    }
    if bitrate:
        info_data["bittiming"] = {
            "bitrate": bitrate,
            "sample_point": "0.750",
            "tq": 125,
            "prop_seg": 2,
            "phase_seg1": 3,
            "phase_seg2": 2,
            "sjw": 1,
            "brp": 6,
        }
    return {
        "ifindex": 5,
        "ifname": name,
        "flags": ["NOARP", "UP", "LOWER_UP", "ECHO"] if up else ["NOARP", "ECHO"],
        "mtu": 16,
        "qdisc": "pfifo_fast",
        "operstate": "UP" if up else "DOWN",
        "linkmode": "DEFAULT",
        "group": "default",
        "txqlen": 10,
        "link_type": "can",
        "promiscuity": 0,
        "linkinfo": {"info_kind": "can", "info_data": info_data},
        "num_tx_queues": 1,
        "num_rx_queues": 1,
        "parentbus": "usb",
        "parentdev": usb or "1-2:1.0",
    }


class SysNet:
    """A temp tree like /sys: class/net/NAME -> devices/.../usb1/1-2/1-2:1.0/net/NAME, whose `device` links to
    the USB interface 1-2:1.0 and `device/driver` to bus/usb/drivers/gs_usb."""

    def __init__(self, root: Path):
        self.root, self.net = root, root / "class/net"
        self.net.mkdir(parents=True)

    def add(self, name, *, usb="1-2:1.0", driver="gs_usb", kind=280, up=True, operstate=None, virtual=False):
        if virtual:
            dev = self.root / "devices/virtual/net" / name
        else:
            parent = self.root / "devices/pci0000:00/0000:00:14.0/usb1" / usb.split(":")[0] / usb
            dev = parent / "net" / name
            drivers = self.root / "bus/usb/drivers" / driver
            drivers.mkdir(parents=True, exist_ok=True)
            parent.mkdir(parents=True, exist_ok=True)
            if not (parent / "driver").is_symlink():
                (parent / "driver").symlink_to(os.path.relpath(drivers, parent))
        dev.mkdir(parents=True)
        if not virtual:
            (dev / "device").symlink_to("../../../" + usb)  # relative, as the kernel makes it
        (dev / "type").write_text(f"{kind}\n")
        (dev / "flags").write_text(f"{UP if up else DOWN}\n")
        (dev / "operstate").write_text(f"{operstate or ('up' if up else 'down')}\n")
        (self.net / name).symlink_to(os.path.relpath(dev, self.net))
        return self


class FakeIp:
    """`ip link` on a SysNet: shows links as JSON and runs `set` commands with the kernel's rules (a device must be
    down to change its bitrate or name; names are unique)."""

    def __init__(self, sys_net: SysNet, bitrates: dict[str, int | None], fd: frozenset = frozenset()):
        self.sys, self.bitrates, self.fd, self.ran = sys_net, dict(bitrates), set(fd), []

    def json(self, name: str) -> dict | None:
        dev = self.sys.net / name
        if not dev.exists():
            return None
        if (dev / "type").read_text().strip() != "280":
            return {"ifname": name, "link_type": "ether"}
        up = int((dev / "flags").read_text(), 16) & 1
        usb = (dev / "device").resolve().name if (dev / "device").is_symlink() else None
        return ip_link(name, up=bool(up), bitrate=self.bitrates.get(name), usb=usb, fd=name in self.fd)

    def run(self, argv, check):
        assert check and argv[:3] == ["ip", "link", "set"]
        self.ran.append(argv)
        name, rest = argv[3], argv[4:]
        dev = self.sys.net / name
        up = int((dev / "flags").read_text(), 16) & 1 if dev.exists() else None

        def fail():
            raise subprocess.CalledProcessError(2, argv)

        if up is None:
            fail()
        if rest in (["up"], ["down"]):
            (dev / "flags").write_text(f"{UP if rest == ['up'] else DOWN}\n")
            (dev / "operstate").write_text(f"{rest[0]}\n")
        elif rest[:3] == ["type", "can", "bitrate"]:
            if up:
                fail()  # RTNETLINK answers: Device or resource busy
            self.bitrates[name] = int(rest[3])
            if rest[4:] == ["fd", "off"]:
                self.fd.discard(name)
        elif rest[0] == "name":
            if up or (self.sys.net / rest[1]).exists():
                fail()
            target = dev.resolve()
            renamed = target.parent / rest[1]
            target.rename(renamed)
            dev.unlink()
            (self.sys.net / rest[1]).symlink_to(os.path.relpath(renamed, self.sys.net))
            self.bitrates[rest[1]] = self.bitrates.pop(name, None)
        else:
            fail()
        return subprocess.CompletedProcess(argv, 0)


@pytest.fixture
def three(tmp_path):
    """Three gs_usb adapters as plugged in (can0..can2, can2 down and unconfigured), an Ethernet card, a vcan."""
    net = SysNet(tmp_path / "sys")
    net.add("can0", usb="1-2:1.0").add("can1", usb="1-3:1.0").add("can2", usb="1-4:1.0", up=False)
    net.add("eth0", usb="0000:00:1f.6", driver="e1000e", kind=1).add("vcan0", virtual=True, operstate="unknown")
    return net, FakeIp(net, {"can0": 1_000_000, "can1": 500_000, "can2": None})


def check(net, ip, name, **kw):
    check_can_interface(name, role="arm left", fix_flag="--robot.left_arm.can_interface", sys_net=net.net, **kw)


# check_can_interface ----------------------------------------------------------------------------------------------
def test_a_good_interface_passes_silently(three, caplog):
    net, ip = three
    with caplog.at_level(logging.WARNING):
        check(net, ip, "can0", ip_json=ip.json)
        check(net, ip, "vcan0", ip_json=lambda n: {"linkinfo": {"info_kind": "vcan"}})  # no bit timing to check
    assert caplog.records == []


def test_missing_interface_lists_the_adapters_and_the_fixes(three):
    net, ip = three
    with pytest.raises(CanInterfaceError) as err:
        check(net, ip, "can_left", ip_json=ip.json)
    msg = str(err.value)
    assert msg.startswith("arm left: CAN interface 'can_left' not found")
    assert "can0 (USB 1-2:1.0, gs_usb, up at 1000000 bit/s)" in msg and "can2 (USB 1-4:1.0, gs_usb, down)" in msg
    assert "vcan0 (virtual, no driver, up)" in msg and "eth0" not in msg
    assert 'sudo "$(command -v lerobot-triman-can)" setup --name can_left=<USB port>' in msg
    assert "--robot.left_arm.can_interface=NAME" in msg


def test_missing_interface_with_one_adapter_names_its_port(tmp_path):
    net = SysNet(tmp_path / "sys").add("can0", usb="3-1.2:1.0")
    with pytest.raises(CanInterfaceError, match=r"setup --name can_left=3-1\.2:1\.0`"):
        check(net, None, "can_left", ip_json=lambda n: None)
    empty = SysNet(tmp_path / "empty")
    with pytest.raises(CanInterfaceError, match="no CAN interface is present: plug in the USB-CAN adapter"):
        check(empty, None, "can_left", ip_json=lambda n: None)


def test_not_a_can_interface(three):
    net, ip = three
    with pytest.raises(CanInterfaceError) as err:
        check(net, ip, "eth0", ip_json=ip.json)
    assert str(err.value) == (
        "arm left: 'eth0' is not a CAN interface (type 1, CAN is 280). Fix: choose the CAN interface of this arm "
        "with --robot.left_arm.can_interface=NAME (`lerobot-triman-can list` shows them)"
    )


def test_down_interface_says_how_to_bring_it_up(three):
    net, ip = three
    with pytest.raises(CanInterfaceError) as err:
        check(net, ip, "can2", ip_json=ip.json)
    assert str(err.value) == (
        "arm left: CAN interface 'can2' is down. Fix: `sudo ip link set can2 up type can bitrate 1000000 fd off`"
    )


def test_flags_decide_up_not_operstate(tmp_path):
    net = SysNet(tmp_path / "sys").add("can0", up=False, operstate="unknown")
    with pytest.raises(CanInterfaceError, match="is down"):
        check(net, None, "can0", ip_json=lambda n: ip_link(n))


def test_wrong_or_missing_bitrate_says_how_to_set_it(three):
    net, ip = three
    fix = (
        "Fix: `sudo ip link set can1 down && sudo ip link set can1 type can bitrate 1000000 fd off && "
        "sudo ip link set can1 up`"
    )
    with pytest.raises(CanInterfaceError) as err:
        check(net, ip, "can1", ip_json=ip.json)
    assert str(err.value) == f"arm left: CAN interface 'can1' runs at 500000 bit/s; the Piper needs 1000000. {fix}"
    with pytest.raises(CanInterfaceError, match="'can1' has no bitrate set; the Piper needs 1000000"):
        check(net, ip, "can1", ip_json=lambda n: ip_link(n, bitrate=None))


def test_can_fd_on_is_refused_with_the_fix_and_every_problem_is_told(three):
    net, _ = three
    with pytest.raises(CanInterfaceError) as err:
        check(net, None, "can0", ip_json=lambda n: ip_link(n, fd=True))
    fix = "`sudo ip link set can0 down && sudo ip link set can0 type can bitrate 1000000 fd off && "
    fix += "sudo ip link set can0 up`"
    assert str(err.value) == (
        f"arm left: CAN interface 'can0' has CAN FD on; the Piper speaks classic CAN only. Fix: {fix}"
    )
    problems, warnings = interface_problems(
        "can0", role="arm left", fix_flag="-", sys_net=net.net, ip_json=lambda n: ip_link(n, fd=True, bitrate=500_000)
    )
    assert [p.split(";")[0] for p in problems] == [
        "arm left: CAN interface 'can0' runs at 500000 bit/s",
        "arm left: CAN interface 'can0' has CAN FD on",
    ] and warnings == []


def test_without_ip_the_bitrate_is_not_checked_but_said(three, caplog):
    net, _ = three
    with caplog.at_level(logging.WARNING):
        check(net, None, "can1", ip_json=lambda n: None)
    assert "arm left: could not check the bitrate of 'can1'" in caplog.text


def test_bus_off_fails_and_error_passive_warns(three, caplog):
    net, _ = three
    with pytest.raises(CanInterfaceError, match=r"bus-off .* check the arm's power and CAN cable"):
        check(net, None, "can0", ip_json=lambda n: ip_link(n, state="BUS-OFF"))
    with caplog.at_level(logging.WARNING):
        check(net, None, "can0", ip_json=lambda n: ip_link(n, state="ERROR-PASSIVE"))
    assert "reports ERROR-PASSIVE" in caplog.text


def test_ip_details_runs_ip_and_returns_none_without_it(monkeypatch):
    from lerobot_triman.robots.piper_arm import can_interface

    if shutil.which("ip"):
        assert can_interface.ip_details("lo")["ifname"] == "lo"
        assert can_interface.ip_details("no_such_if0") is None

    def no_ip(*args, **kwargs):
        raise FileNotFoundError("ip")

    monkeypatch.setattr(can_interface.subprocess, "run", no_ip)
    assert can_interface.ip_details("lo") is None


# list -------------------------------------------------------------------------------------------------------------
def test_list_reads_port_driver_state_and_bitrate(three):
    net, ip = three
    assert list_can_interfaces(net.net, ip.json) == [
        CanAdapter("can0", "1-2:1.0", "gs_usb", True, 1_000_000),
        CanAdapter("can1", "1-3:1.0", "gs_usb", True, 500_000),
        CanAdapter("can2", "1-4:1.0", "gs_usb", False, None),
        CanAdapter("vcan0", None, None, True, None),
    ]
    assert list_can_interfaces(net.net, lambda n: None)[0].bitrate is None
    assert list_can_interfaces(net.root / "nowhere", ip.json) == []


def test_list_command_prints_a_table(three, monkeypatch, capsys):
    net, ip = three
    monkeypatch.setattr(cli, "SYS_NET", net.net)
    monkeypatch.setattr(cli, "ip_json", ip.json)
    assert cli.main(["list"]) == 0
    assert capsys.readouterr().out.splitlines() == [
        "NAME   USB PORT  DRIVER  STATE  BITRATE",
        "can0   1-2:1.0   gs_usb  up     1000000",
        "can1   1-3:1.0   gs_usb  up     500000",
        "can2   1-4:1.0   gs_usb  down   -",
        "vcan0  -         -       up     -",
    ]


# setup ------------------------------------------------------------------------------------------------------------
def test_rename_and_up_commands_are_can_activate_sh():
    assert rename_and_up_commands("can0", "can_left") == [
        ["ip", "link", "set", "can0", "down"],
        ["ip", "link", "set", "can0", "type", "can", "bitrate", "1000000", "fd", "off"],
        ["ip", "link", "set", "can0", "name", "can_left"],
        ["ip", "link", "set", "can_left", "up"],
    ]
    assert rename_and_up_commands("can_left", "can_left", 500_000) == [
        ["ip", "link", "set", "can_left", "down"],
        ["ip", "link", "set", "can_left", "type", "can", "bitrate", "500000", "fd", "off"],
        ["ip", "link", "set", "can_left", "up"],
    ]


@pytest.fixture
def as_user(three, monkeypatch):
    net, ip = three
    monkeypatch.setattr(cli, "SYS_NET", net.net)
    monkeypatch.setattr(cli, "ip_json", ip.json)
    monkeypatch.setattr(cli, "run_command", ip.run)
    monkeypatch.setattr(cli, "geteuid", lambda: 1000)
    return net, ip


def test_setup_reports_every_problem_before_running_anything(as_user, capsys):
    net, ip = as_user
    names = ["can_left=1-2:1.0", "can_right=1-2:1.0", "can_aux=1-9:1.0", "can_left=1-3:1.0", "eth0=1-4:1.0"]
    names += ["a_very_long_name=1-5:1.0", "bad name=1-6:1.0", "nonsense"]
    code = cli.main(["setup", *(f"--name={n}" for n in names), "--bitrate", "0"])
    err = capsys.readouterr().err
    assert code == 2 and ip.ran == []
    problems = [line.removeprefix("error: ") for line in err.splitlines() if line.startswith("error: ")]
    present = "(present: 1-2:1.0 (can0), 1-3:1.0 (can1), 1-4:1.0 (can2))"
    expected = [
        "--bitrate 0: must be positive",
        "--name can_right=1-2:1.0: USB port 1-2:1.0 is given twice (can_left, can_right)",
        f"--name can_aux=1-9:1.0: no CAN adapter on USB port 1-9:1.0 {present}",
        "--name a_very_long_name=1-5:1.0: 'a_very_long_name' has 16 characters; interface names have at most 15",
        "--name a_very_long_name=1-5:1.0: no CAN adapter on USB port 1-5:1.0",
        "--name bad name=1-6:1.0: 'bad name' contains '/', ':' or a space",
        "--name bad name=1-6:1.0: no CAN adapter on USB port 1-6:1.0",
        "--name nonsense: expected NAME=USB_PORT, e.g. can_left=1-2:1.0",
        "--name: 'can_left' is given to 2 USB ports (1-2:1.0, 1-3:1.0); each adapter needs its own name",
        "--name eth0=1-4:1.0: another interface is already called 'eth0'. Fix: choose another name",
        'setup changes network interfaces and needs root: run `sudo "$(command -v lerobot-triman-can)" setup '
        "--name=can_left=1-2:1.0 --name=can_right=1-2:1.0",
    ]
    assert len(problems) == len(expected)
    for problem, start in zip(problems, expected, strict=True):
        assert problem.startswith(start), (problem, start)
    assert problems[-1].endswith("--bitrate=0`, or add --dry-run to print the commands only")
    assert err.splitlines()[-1] == "lerobot-triman-can setup: 11 problem(s); nothing was changed."
    assert sorted(p.name for p in net.net.iterdir()) == ["can0", "can1", "can2", "eth0", "vcan0"]


def test_setup_dry_run_prints_the_exact_commands(as_user, capsys):
    _, ip = as_user
    code = cli.main(["setup", "--dry-run", "--name", "can_left=1-2:1.0", "--name", "can_right=1-3:1.0"])
    assert code == 0 and ip.ran == []
    assert capsys.readouterr().out.splitlines() == [
        "Would run (as root):",
        "  ip link set can0 down",
        "  ip link set can0 type can bitrate 1000000 fd off",
        "  ip link set can0 name can_left",
        "  ip link set can_left up",
        "  ip link set can1 down",
        "  ip link set can1 type can bitrate 1000000 fd off",
        "  ip link set can1 name can_right",
        "  ip link set can_right up",
    ]


def test_setup_names_brings_up_and_then_checks_clean(as_user, monkeypatch, capsys):
    net, ip = as_user
    monkeypatch.setattr(cli, "geteuid", lambda: 0)
    names = ["can_left=1-2:1.0", "can_right=1-3:1.0", "can_aux=1-4:1.0"]
    assert cli.main(["setup", *(f"--name={n}" for n in names)]) == 0
    out = capsys.readouterr().out
    assert "+ ip link set can2 type can bitrate 1000000 fd off" in out
    assert "can_aux    1-4:1.0   gs_usb  up     1000000" in out
    for name in ("can_left", "can_right", "can_aux"):
        check(net, ip, name, ip_json=ip.json)
    assert [a.usb_port for a in list_can_interfaces(net.net, ip.json) if a.name.startswith("can_")] == [
        "1-4:1.0",
        "1-2:1.0",
        "1-3:1.0",
    ]
    ip.ran.clear()  # again: every adapter is already right, nothing is touched
    assert cli.main(["setup", *(f"--name={n}" for n in names)]) == 0 and ip.ran == []
    assert "nothing to do" in capsys.readouterr().out


def test_setup_switches_can_fd_off_even_when_name_and_bitrate_are_right(three, monkeypatch, capsys):
    net, _ = three
    ip = FakeIp(net, {"can0": 1_000_000}, fd=frozenset({"can0"}))  # left in FD by LeRobot's lerobot-setup-can
    for name, value in (("SYS_NET", net.net), ("ip_json", ip.json), ("run_command", ip.run), ("geteuid", lambda: 0)):
        monkeypatch.setattr(cli, name, value)
    assert cli.main(["list"]) == 0 and "can0   1-2:1.0   gs_usb  up     1000000 FD" in capsys.readouterr().out
    assert cli.main(["setup", "--name", "can0=1-2:1.0"]) == 0
    assert ip.ran[1] == ["ip", "link", "set", "can0", "type", "can", "bitrate", "1000000", "fd", "off"]
    check(net, ip, "can0", ip_json=ip.json)


def test_setup_swaps_two_names_through_a_temporary_one(as_user, monkeypatch):
    net, ip = as_user
    monkeypatch.setattr(cli, "geteuid", lambda: 0)
    assert cli.main(["setup", "--name", "can_left=1-2:1.0", "--name", "can_right=1-3:1.0"]) == 0
    assert cli.main(["setup", "--name", "can_left=1-3:1.0", "--name", "can_right=1-2:1.0"]) == 0  # swapped
    ports = {a.name: a.usb_port for a in list_can_interfaces(net.net, ip.json)}
    assert ports["can_left"] == "1-3:1.0" and ports["can_right"] == "1-2:1.0" and "cantmp0" not in ports


def test_setup_stops_at_a_failing_command(as_user, monkeypatch, capsys):
    monkeypatch.setattr(cli, "geteuid", lambda: 0)

    def failing(argv, check):
        raise subprocess.CalledProcessError(2, argv)

    monkeypatch.setattr(cli, "run_command", failing)
    assert cli.main(["setup", "--name", "can_left=1-2:1.0"]) == 1
    assert "`ip link set can0 down` failed (exit 2)" in capsys.readouterr().err


# setup --persist --------------------------------------------------------------------------------------------------
UDEV_ASSIGNMENT = re.compile(r'(?P<key>[A-Z]+(?:\{[a-z_]+\})?)(?P<op>==|!=|\+=|=)"(?P<value>[^"]*)"')


def udev_keys(line: str) -> list[tuple[str, str, str]]:
    """A udev rule line as (key, operator, value), checked against udev's grammar: `KEY op "value"`, comma-separated."""
    parts = [UDEV_ASSIGNMENT.fullmatch(part) for part in line.split(", ")]
    assert all(parts), line
    return [(m["key"], m["op"], m["value"]) for m in parts]


@pytest.fixture
def rules(as_user, tmp_path, monkeypatch):
    """setup's udev rules file in tmp_path; `ran`: every command setup runs (ip through the fake, udevadm recorded)."""
    net, ip = as_user
    path = tmp_path / "etc/udev/rules.d/90-lerobot-triman-can.rules"
    path.parent.mkdir(parents=True)
    ran = []

    def run(argv, check):
        ran.append(argv)
        return ip.run(argv, check) if argv[0] == "ip" else subprocess.CompletedProcess(argv, 0)

    monkeypatch.setattr(cli, "UDEV_RULES", path)
    monkeypatch.setattr(cli, "IP_PROGRAM", "/usr/sbin/ip")
    monkeypatch.setattr(cli, "run_command", run)
    return SimpleNamespace(path=path, ran=ran, net=net, ip=ip)


PERSIST = ["setup", "--persist", "--name", "can_right=1-3:1.0", "--name", "can_left=1-2:1.0"]
RULES = [
    "# Written by `lerobot-triman-can setup --persist`; undo with `lerobot-triman-can setup --unpersist`.",
    "# One line per USB-CAN adapter: named by its USB port, up at 1000000 bit/s, CAN FD off.",
    'SUBSYSTEM=="net", ACTION=="add", ATTR{type}=="280", KERNELS=="1-2:1.0", NAME="can_left", '
    'RUN+="/usr/sbin/ip link set can_left up type can bitrate 1000000 fd off"',
    'SUBSYSTEM=="net", ACTION=="add", ATTR{type}=="280", KERNELS=="1-3:1.0", NAME="can_right", '
    'RUN+="/usr/sbin/ip link set can_right up type can bitrate 1000000 fd off"',
]


def test_setup_persist_dry_run_prints_the_files_and_commands_and_changes_nothing(rules, capsys):
    assert cli.main([*PERSIST, "--dry-run"]) == 0  # as a user: no root needed
    out = capsys.readouterr().out.splitlines()
    assert rules.ran == [] and not rules.path.exists()
    assert out[out.index(f"Would write {rules.path}:") + 1 :] == [
        *(f"  {line}" for line in RULES),
        "Would then run (as root):",
        "  udevadm control --reload",
        f'To undo: `sudo "$(command -v lerobot-triman-can)" setup --unpersist` (or `sudo rm {rules.path} && sudo '
        "udevadm control --reload`); the names then last until the next reboot or replug.",
    ]
    assert "  ip link set can1 name can_right" in out


def test_udev_rules_keep_udev_grammar_match_the_usb_interface_and_assign_name_and_run():
    for line in cli.rules_text({"1-2:1.0": "can_left"}, ip="/usr/sbin/ip", bitrate=1_000_000).splitlines()[2:]:
        keys = udev_keys(line)
        matches = {key: value for key, op, value in keys if op == "=="}
        assert matches == {"SUBSYSTEM": "net", "ACTION": "add", "ATTR{type}": "280", "KERNELS": "1-2:1.0"}
        assert [(k, op) for k, op, _ in keys if op != "=="] == [("NAME", "="), ("RUN", "+=")]


def test_setup_persist_refuses_every_problem_before_writing(rules, capsys):
    rules.path.parent.rmdir()
    assert cli.main([*PERSIST, "--name", "can_aux=1-9", "--bitrate", "0"]) == 2  # as a user
    err = capsys.readouterr().err
    assert "--name can_aux=1-9: no CAN adapter" not in err  # its udev rule would name it once plugged in
    assert "--bitrate 0: must be positive" in err
    assert f"--persist: no udev rules folder {rules.path.parent}. Fix: `sudo apt install udev`" in err
    assert 'needs root: run `sudo "$(command -v lerobot-triman-can)" setup --name=can_right=1-3:1.0 ' in err
    assert "--name=can_aux=1-9 --persist --bitrate=0`" in err and "3 problem(s); nothing was changed" in err
    assert rules.ran == [] and not rules.path.parent.exists()


def test_setup_persist_dry_run_before_the_adapters_are_plugged_in(rules, capsys):
    """The rules can be planned (and written) before any adapter is plugged in: those absent get their rule and
    a note, and only present adapters get `ip` commands. Without --persist an absent adapter is refused."""
    for name in ("can0", "can1", "can2"):
        (rules.net.net / name).unlink()  # unplugged
    assert cli.main([*PERSIST, "--dry-run"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "Would run (as root):" not in out  # nothing to rename or bring up
    assert out[: out.index(f"Would write {rules.path}:")] == [
        "note: no adapter on USB port 1-3:1.0 now; its udev rule names it can_right when it is plugged in",
        "note: no adapter on USB port 1-2:1.0 now; its udev rule names it can_left when it is plugged in",
    ]
    assert [f"  {line}" for line in RULES] == out[out.index(f"Would write {rules.path}:") + 1 :][: len(RULES)]
    assert cli.main(["setup", "--dry-run", "--name", "can_left=1-2:1.0"]) == 2
    assert "or add --persist to write its udev rule now" in capsys.readouterr().err


def test_setup_persist_writes_the_rules_atomically_and_unpersist_removes_them(rules, monkeypatch, capsys):
    monkeypatch.setattr(cli, "geteuid", lambda: 0)
    rules.path.write_text("# an older file\n")
    assert cli.main(PERSIST) == 0
    out = capsys.readouterr().out
    assert rules.path.read_text().splitlines() == RULES and rules.path.stat().st_mode & 0o777 == 0o644
    assert list(rules.path.parent.iterdir()) == [rules.path]  # no temporary file left
    assert rules.ran[-1] == ["udevadm", "control", "--reload"] and f"+ write {rules.path}" in out
    assert "setup --unpersist` (or `sudo rm " in out
    rules.ran.clear()  # the names are set already: only the rules are written again
    assert cli.main(PERSIST) == 0 and rules.ran == [["udevadm", "control", "--reload"]]
    assert cli.main(["setup", "--unpersist"]) == 0 and not rules.path.exists()
    assert rules.ran[-1] == ["udevadm", "control", "--reload"]
    assert cli.main(["setup", "--unpersist"]) == 0 and "nothing to undo" in capsys.readouterr().out


# identify ---------------------------------------------------------------------------------------------------------
class FakePiper:
    """The piper_sdk calls identify may use; any other SDK call is recorded in `other` (and must not happen). Its
    gripper reads the opening last commanded (`moves`), or never changes (an unconfigured stroke, or blocked);
    `control`: control frames from a leader were heard."""

    def __init__(
        self, opening_mm=30.0, *, enabled=False, ctrl_mode=0x00, joints=True, gripper=True, control=False, moves=True
    ):
        self.now, self.sent, self.other, self.moves = 0.0, [], [], moves
        foc = SimpleNamespace(driver_enable_status=enabled)
        self.state = SimpleNamespace(grippers_angle=round(opening_mm * 1000), foc_status=foc)
        self.gripper = SimpleNamespace(time_stamp=1.0 if gripper else 0, gripper_state=self.state)
        self.joints = SimpleNamespace(time_stamp=1.0 if joints else 0)
        self.control = SimpleNamespace(time_stamp=1.0 if control else 0)
        self.status = SimpleNamespace(arm_status=SimpleNamespace(ctrl_mode=ctrl_mode))

    def sleep(self, seconds):
        assert seconds > 0
        self.now += seconds

    def GetArmJointMsgs(self):
        return self.joints

    def GetArmGripperMsgs(self):
        return self.gripper

    def GetArmStatus(self):
        return self.status

    def GetArmJointCtrl(self):
        return self.control

    def GetArmModeCtrl(self):
        return self.control

    def GripperCtrl(self, angle, effort, code, set_zero):
        assert isinstance(angle, int) and (effort, set_zero) == (1000, 0)
        self.sent.append((self.now, angle / 1000, code))
        if self.moves and code == 0x01:
            self.state.grippers_angle = angle

    def __getattr__(self, name):
        def record(*args, **kwargs):
            self.other.append(name)

        return record


@pytest.mark.parametrize(("start", "far"), [(30.0, 40.0), (65.0, 55.0), (0.0, 10.0), (70.4, 60.0)])
def test_identify_moves_only_the_gripper_slowly_and_back(start, far):
    sdk = FakePiper(start)
    swing = cli.identify_gripper(sdk, sdk.sleep, interface="can_left")
    assert sdk.other == []  # no JointCtrl, MotionCtrl, EnableArm/EnablePiper, DisableArm, EmergencyStop, ResetPiper
    home = min(start, 70.0)
    _, mm, codes = zip(*sdk.sent, strict=True)
    assert mm[0] == home and codes[0] == 0x01  # enabled where it is
    assert all(0.0 <= x <= 70.0 for x in mm) and max(abs(x - home) for x in mm) == pytest.approx(10.0)
    assert {round(x, 3) for x in mm} >= {home, far}
    reversals = sum(1 for a, b, c in zip(mm, mm[1:], mm[2:], strict=False) if (b - a) * (c - b) < 0)
    assert reversals == 3  # out and back, twice
    for (t0, a, _), (t1, b, _) in zip(sdk.sent[:-1], sdk.sent[1:], strict=True):
        assert abs(b - a) <= 0.5 + 1e-9 and (a == b or abs(b - a) / (t1 - t0) <= 20.0)
    assert mm[-1] == home and codes[-1] == 0x00 and codes[-2] == 0x01  # back home, gripper disabled as it was
    assert sdk.now < 6.0
    assert swing.frames == len(sdk.sent) and (swing.home_mm, swing.away_mm, swing.moved_to_mm) == (home, far, far)


def test_identify_leaves_an_enabled_gripper_enabled():
    sdk = FakePiper(20.0, enabled=True)
    cli.identify_gripper(sdk, sdk.sleep, interface="can_left")
    assert all(code == 0x01 for _, _, code in sdk.sent) and sdk.sent[-1][1] == 20.0 and sdk.other == []


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"joints": False}, "no joint feedback from an arm on 'can_left' within 2.0 s. Fix: check that the arm"),
        ({"gripper": False}, "sends no gripper feedback: is a Piper gripper fitted"),
        ({"ctrl_mode": 0x06}, "reports leader \\(linkage teaching\\) mode and takes no commands, so nothing was"),
        ({"ctrl_mode": 0x02}, "is in drag-teach mode \\(its teach button\\) and takes no commands, so nothing was"),
        ({"joints": False, "gripper": False, "control": True}, "is a leader: it sends control frames"),
        ({"control": True}, "a leader shares this follower's bus and drives it directly, so nothing was sent"),
        ({"opening_mm": 90.0}, "reads 90.0 mm, outside 0..70 mm"),
    ],
)
def test_identify_refuses_without_sending(kwargs, message):
    sdk = FakePiper(**kwargs)
    with pytest.raises(cli.IdentifyError, match=message):
        cli.identify_gripper(sdk, sdk.sleep, interface="can_left")
    assert sdk.sent == [] and sdk.other == []
    assert sdk.now <= 2.11


@pytest.mark.parametrize(("opening_mm", "message"), [(0.0, "GripperTeachingPendantParamConfig"), (30.0, "blocks")])
def test_identify_says_when_the_gripper_did_not_move_and_returns_it(opening_mm, message):
    sdk = FakePiper(opening_mm, moves=False)
    with pytest.raises(cli.IdentifyError, match=f"did not move: it read {opening_mm:.1f} mm before .*{message}"):
        cli.identify_gripper(sdk, sdk.sleep, interface="can_left")
    _, mm, codes = zip(*sdk.sent, strict=True)
    assert mm[-1] == opening_mm and codes[-1] == 0x00 and max(mm) == opening_mm + 10  # one swing, back, disabled
    assert sdk.other == []


def test_identify_command_checks_the_interface_then_uses_the_sdk(three, monkeypatch, capsys):
    net, ip = three
    monkeypatch.setattr(cli, "SYS_NET", net.net)
    monkeypatch.setattr(cli, "ip_json", ip.json)
    opened = []

    def open_sdk(interface, bustype):
        opened.append((interface, bustype))
        return FakePiper(10.0)

    monkeypatch.setattr(cli, "open_sdk", open_sdk)
    monkeypatch.setattr(cli.time, "sleep", lambda s: None)
    assert cli.main(["identify", "--interface", "can1"]) == 2 and opened == []  # 500 kbit/s
    assert "identify: CAN interface 'can1' runs at 500000 bit/s" in capsys.readouterr().err
    assert cli.main(["identify", "--interface", "can0"]) == 0 and opened == [("can0", "socketcan")]
    assert cli.main(["identify", "--interface", "sim_left", "--bustype", "virtual"]) == 0  # no kernel check


def test_open_sdk_uses_the_real_piper_sdk_without_its_port_checks():
    sdk = cli.open_sdk("triman_can_test", "virtual")
    try:
        assert sdk.GetArmJointMsgs().time_stamp == 0  # nobody on this bus
        with pytest.raises(cli.IdentifyError, match="no joint feedback"):
            cli.identify_gripper(sdk, lambda s: None, interface="triman_can_test", feedback_timeout_s=0.05)
    finally:
        sdk.DisconnectPort()


@pytest.fixture(scope="module")
def sim_arms():
    """Simulated Pipers, each on its own channel: an enabled follower, one in drag-teach mode (teach button), a
    leader (control frames only) and a disabled follower whose gripper stroke was never configured."""
    from lerobot_triman.sim.world import SimWorld

    world = SimWorld(
        ("follower", "drag", "leader", "stroke"),
        per_arm={
            "drag": {"boot_ctrl_mode": 0x02},
            "stroke": {"gripper_stroke_configured": False, "boot_enabled": False},
        },
        teaching=("leader",),
    ).start()
    yield world
    world.stop()


def identify_sim(world, arm: str, capsys, frames: int | None = None) -> tuple[int, str, SimpleNamespace]:
    """`lerobot-triman-can identify` on a simulated arm: exit code, output, and the arm's state once it has taken
    `frames` gripper frames (its CAN channel and the state query travel on different sockets)."""
    code = cli.main(["identify", "--interface", world.channel(arm), "--bustype", world.bustype])
    out = capsys.readouterr()
    deadline = time.monotonic() + 2
    while frames and world.arms[arm].received(0x159) < frames and time.monotonic() < deadline:
        time.sleep(0.01)
    return code, out.out + out.err, world.arms[arm].state


def test_identify_a_follower_through_the_real_piper_sdk(sim_arms, capsys):
    home = sim_arms.arms["follower"].state.gripper_mm
    code, out, state = identify_sim(sim_arms, "follower", capsys, frames=81)  # 1 + 4 swings of 20
    assert code == 0, out
    assert set(state.received) == {0x159, 0x472, 0x4AF}  # on the wire: gripper, and the SDK's connect queries
    assert state.gripper_mm == pytest.approx(home, abs=0.5) and state.gripper_enabled  # back, enabled as it was
    frames = state.received[0x159]
    assert f"Sent to '{sim_arms.channel('follower')}': {frames} gripper frames (0x159 GripperCtrl" in out
    assert f"then {home:.1f} -> {home + 10:.1f} -> {home:.1f} mm in 0.5 mm steps every 0.05 s, 2 time(s)" in out
    assert "time(s). The gripper read" in out and "No joint command (0x155-0x157)" in out
    moved = float(out.split(" mm after the first swing out")[0].rsplit(" ", 1)[1])
    assert moved == pytest.approx(home + 10, abs=1.0)  # read back from the gripper's feedback


@pytest.mark.parametrize(
    ("arm", "message"),
    [
        ("drag", "is in drag-teach mode (its teach button) and takes no commands, so nothing was sent. Fix: support"),
        ("leader", "is a leader: it sends control frames (0x151, 0x155-0x157) and no feedback"),
    ],
)
def test_identify_refuses_drag_teach_and_leaders_sending_nothing(sim_arms, capsys, arm, message):
    code, out, state = identify_sim(sim_arms, arm, capsys)
    assert code == 1 and message in out
    assert set(state.received) == {0x472, 0x4AF}  # the SDK's connect queries only
    if arm == "leader":
        assert "MasterSlaveConfig(0xFA, 0, 0, 0) and a power cycle (the teach button gives drag-teach" in out


def test_identify_tells_an_unconfigured_gripper_stroke_and_disables_it_again(sim_arms, capsys):
    code, out, state = identify_sim(sim_arms, "stroke", capsys, frames=42)
    assert code == 1 and "did not move: it read 0.0 mm before and 0.0 mm after being sent to 10.0 mm" in out
    assert "GripperTeachingPendantParamConfig(100, 70, 1)" in out
    assert state.gripper_mm == 0.0 and not state.gripper_enabled and state.received[0x159] == 42  # 1 + 20 + 20 + 1


def test_console_script_is_installed():
    script = Path(sys.executable).parent / "lerobot-triman-can"
    out = subprocess.run([str(script), "setup", "--help"], capture_output=True, text=True, check=True)
    assert "--name NAME=USB_PORT" in out.stdout and "--dry-run" in out.stdout

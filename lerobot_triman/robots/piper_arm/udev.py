"""CAN names that survive a reboot: one udev rule per USB-CAN adapter, pinned to its USB port.

Each rule names the adapter's network interface when it appears (`NAME=`) and brings it up at 1 Mbit/s, classic
CAN (`RUN+=` of `ip`, absolute path as udev requires); udev runs RUN programs after the rename. udev alone was
chosen because the rule fires whenever the adapter appears, at boot and on every replug, with no service to enable:
systemd-networkd's `[CAN] BitRate=` needs networkd running (desktops leave networking to NetworkManager), and a
oneshot boot service misses a replug.

The match is the USB interface the adapter is plugged into, `KERNELS=="1-2:1.0"` (what `lerobot-triman-can list`
calls the USB port, the sysfs parent of the interface), so identical adapters with no unique serial keep their
names as long as each stays in its socket. The alternative, for adapters with a unique serial (candleLight / gs_usb
firmware reports the MCU's unique id as the USB serial), is `ATTRS{serial}=="<serial>"` (`udevadm info -a -p
/sys/class/net/NAME` shows it): the name then follows the adapter to any socket.
"""

from pathlib import Path

RULES_FILE = Path("/etc/udev/rules.d/90-lerobot-triman-can.rules")
RELOAD = ["udevadm", "control", "--reload"]
HEADER = (
    "# Written by `lerobot-triman-can setup --persist`; undo with `lerobot-triman-can setup --unpersist`.\n"
    "# One line per USB-CAN adapter: named by its USB port, up at {bitrate} bit/s, CAN FD off.\n"
)


def rule(name: str, usb_port: str, *, ip: str, bitrate: int) -> str:
    """The udev rule that names the CAN adapter on `usb_port` `name` and brings it up at `bitrate` (bit/s)."""
    return (
        f'SUBSYSTEM=="net", ACTION=="add", ATTR{{type}}=="280", KERNELS=="{usb_port}", NAME="{name}", '
        f'RUN+="{ip} link set {name} up type can bitrate {bitrate} fd off"'
    )


def rules_text(names_by_port: dict[str, str], *, ip: str, bitrate: int) -> str:
    """The rules file for `{usb_port: name}`, sorted by name."""
    by_name = sorted(names_by_port.items(), key=lambda item: item[1])
    return HEADER.format(bitrate=bitrate) + "".join(f"{rule(n, p, ip=ip, bitrate=bitrate)}\n" for p, n in by_name)
